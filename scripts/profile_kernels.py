#!/usr/bin/env python
"""Where the time loop's numba kernels spend their time, for `perf`; and which kernels count
references.

    perf record -F 999 -o perf.data python scripts/profile_kernels.py CASE --steps 500
    perf report -i perf.data --no-children --sort sym

runs CASE (a case file or a shipped case's name) for --warm steps, writes /tmp/perf-PID.map (the
address and size of every compiled parrbsm kernel, which `perf report` reads to name the samples
in JIT code), then runs --steps more. A kernel's entry runs up to the next one's, so a named sample
may lie in code linked between them (a callee's copy, a wrapper). Samples that stay unnamed fall
outside every kernel: a
disassembly of their page (`--dump-pages DIR` writes this process's small executable anonymous
pages there, named by address, for `objdump -D -b binary -m i386:x86-64`) tells what they are;
numba's NRT_incref / NRT_decref are a `lock incq` / `lock decq` each.

    python scripts/profile_kernels.py CASE --refcounts

compiles afresh (a temporary NUMBA_CACHE_DIR), runs a few steps and prints, for each kernel that
ran, the NRT_incref calls in its LLVM, its callees' included. A count in a loop costs an atomic
add per pass (docs/developing.md, "Write a time-loop kernel").
"""

import argparse
import ctypes
import importlib
import os
import pkgutil
import shutil
import sys
import tempfile
from pathlib import Path


def kernels():
    """(module.name, dispatcher) of every numba kernel in parrbsm's modules, each once."""
    import numba

    import parrbsm

    seen = set()
    for m in pkgutil.walk_packages(parrbsm.__path__, "parrbsm."):
        if m.name.endswith(("__main__", ".cli")):
            continue
        mod = importlib.import_module(m.name)
        for name, obj in vars(mod).items():
            if isinstance(obj, numba.core.registry.CPUDispatcher) and id(obj) not in seen:
                seen.add(id(obj))
                yield f"{obj.py_func.__module__}.{obj.py_func.__name__}", obj


def write_perf_map():
    """/tmp/perf-PID.map from the compiled kernels' entry points (each one's size up to the next)."""
    entries = set()
    for name, disp in kernels():
        for cres in disp.overloads.values():
            try:
                entries.add((cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name), name))
            except Exception:  # noqa: BLE001 - a kernel loaded without a symbol is left unnamed
                continue
    entries = sorted(e for e in entries if e[0])
    path = Path(f"/tmp/perf-{os.getpid()}.map")
    with open(path, "w") as f:
        for i, (addr, name) in enumerate(entries):
            size = min(entries[i + 1][0] - addr if i + 1 < len(entries) else 1 << 16, 1 << 20)
            f.write(f"{addr:x} {size:x} {name}\n")
    print(f"{path}: {len(entries)} kernels", file=sys.stderr)


def dump_pages(folder):
    """This process's small executable anonymous pages (JIT code and numba's runtime helpers)."""
    os.makedirs(folder, exist_ok=True)
    n = 0
    for line in open(f"/proc/{os.getpid()}/maps"):
        f = line.split()
        if f[1] == "r-xp" and len(f) == 5:
            lo, hi = (int(x, 16) for x in f[0].split("-"))
            if hi - lo <= 1 << 16:
                Path(folder, f"{lo:x}.bin").write_bytes(ctypes.string_at(lo, hi - lo))
                n += 1
    print(f"{folder}: {n} pages", file=sys.stderr)


def refcounts():
    """(NRT_incref calls, name) of every kernel compiled in this process, most first."""
    rows = []
    for name, disp in kernels():
        for ir in disp.inspect_llvm().values():
            rows.append((ir.count("call void @NRT_incref"), name))
    return sorted(rows, reverse=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("case")
    p.add_argument("--warm", type=int, default=20, help="steps before the map is written (compiles the kernels)")
    p.add_argument("--steps", type=int, default=500, help="steps after it, the ones to profile")
    p.add_argument("--dump-pages", metavar="DIR")
    p.add_argument("--refcounts", action="store_true")
    a = p.parse_args(argv)
    if a.refcounts:  # before numba is imported: fresh compilation, whose LLVM can be inspected
        cache = tempfile.mkdtemp(prefix="parrbsm-numba-")
        os.environ["NUMBA_CACHE_DIR"] = cache
    from parrbsm.model.case import load_case
    from parrbsm.model.cases import find_case
    from parrbsm.run.simulation import RunOptions, Simulation

    sim = Simulation(load_case(find_case(a.case)), options=RunOptions(out=False))
    warm = 3 if a.refcounts else a.warm
    for n in range(warm):
        sim.step(n)
    if a.refcounts:
        for count, name in refcounts():
            print(f"{count:5d}  {name}")
        shutil.rmtree(cache, ignore_errors=True)
        return
    write_perf_map()
    for n in range(warm, warm + a.steps):
        sim.step(n)
    if a.dump_pages:
        dump_pages(a.dump_pages)


if __name__ == "__main__":
    main()
