"""The process's memory policy for a run: numpy's transparent huge pages turned off.

numpy asks the kernel for transparent huge pages (madvise MADV_HUGEPAGE) on every array of 4 MB
or more. Where the kernel's THP defrag setting is "madvise" (the default of most Linux
distributions), the first touch of each 2 MB page of such an array may stall in direct
compaction. A contact rebuild allocates its pairs' histories, contributions and bound rows anew
(some 300 MB at 10^5 blocks), so a rebuild spent 40% of its time in the kernel: at 10^5 blocks
on 1 rank 498 to 568 ms a rebuild, 200 to 230 ms of it system time, against 313 ms (20 ms
system) with the huge pages off; on 2 ranks 267 to 280 ms against 175 ms. Steps that allocate
nothing large ran as fast either way (docs/performance.md, "Huge pages").

PARRBSM_HUGEPAGES=1 in the environment keeps numpy's choice.
"""

import os

import numpy as np


def _madvise_switch():
    core = getattr(np, "_core", None) or getattr(np, "core", None)
    return getattr(getattr(core, "multiarray", None), "_set_madvise_hugepage", None)


def prefer_small_pages():
    """Turn numpy's huge-page requests off for this process (unless PARRBSM_HUGEPAGES=1);
    returns whether they are off. A process-wide setting: the arrays allocated after it."""
    switch = _madvise_switch()
    if switch is None or os.environ.get("PARRBSM_HUGEPAGES") == "1":
        return False
    switch(False)
    return True
