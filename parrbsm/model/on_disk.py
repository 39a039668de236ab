"""A region's set-up model, once the store holds what the steps read: its large arrays on disk.

In a contact scene built by region the time loop reads the store (parallel/store.py), which holds
the same block and bond rows again; the set-up model's copies are read only by the output, a
little at each frame (its range's vertices) and whole at the close (the range's block stresses
and damage, the breaks' points). So they go to files and come back as memory maps: the same
numbers, paged in from the page cache where a reader needs them, and not in the process's own
memory in between (at 10^6 blocks on 2 ranks, about 400 MB a rank; docs/performance.md).
"""

import shutil
from pathlib import Path

import numpy as np

LEAST = 4096  # bytes, a page: a smaller array stays (mapped, it would take a whole page)


def map_to_disk(model, folder, least=LEAST):
    """Write every array of at least `least` bytes that the model holds (its fields and cached
    values, and those of its bonds, strength, element, loads, boundary, groups and scene) to
    folder/NAME.npy, and put its memory map in its place: copy on write, so the arrays keep
    their type and flags for every reader and kernel (numba's signatures included), and the file
    is never changed. Each file is unlinked once mapped and the folder goes last (the maps keep
    their pages, in the page cache or on the disk), so nothing is left behind however the run
    ends. The folder must be new. Returns the count of bytes moved."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=False)
    moved = [0]

    def mapped(name, a):
        if a.size == 0 or a.nbytes < least or a.dtype == object or isinstance(a.base, np.memmap):
            return a
        path = folder / f"{name}.npy"
        np.save(path, a, allow_pickle=False)
        out = np.asarray(np.load(path, mmap_mode="c", allow_pickle=False))  # a plain ndarray, as before
        path.unlink()
        moved[0] += a.nbytes
        return out

    def held(name, value):
        if isinstance(value, np.ndarray):
            return mapped(name, value)
        if type(value) is tuple:  # the bonds' strength
            return tuple(held(f"{name}.{i}", x) for i, x in enumerate(value))
        if isinstance(value, dict):  # groups, the scene's counts and ranges
            for k in list(value):
                value[k] = held(f"{name}.{k}", value[k])
        elif hasattr(value, "__dict__") and not isinstance(value, type) and type(value).__module__.startswith("parrbsm"):
            for k, x in list(vars(value).items()):  # its fields and cached values
                value.__dict__[k] = held(f"{name}.{k}", x)
        return value

    try:
        for k, x in list(vars(model).items()):
            if k != "case":
                model.__dict__[k] = held(k, x)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return moved[0]
