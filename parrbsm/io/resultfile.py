"""One frame at a time from a run's output: slices of the master file, never the whole run.

ResultFile(path) opens a master file (refusing, as bad input, what is not a parrbsm result) and
reads a frame's vertices, velocities, contacts, bond state by slicing its datasets, so a frame of
10^6 blocks costs the memory of that frame only. The same reads serve any rank count (the
master's virtual datasets join the ranks' parts in global order).
"""

from pathlib import Path

import h5py
import numpy as np

from ..errors import CaseError


class ResultFile:
    def __init__(self, path):
        self.path = Path(path)
        if not self.path.exists():
            raise CaseError(self.path, None, "no such result file")
        try:
            self.h5 = h5py.File(self.path, "r")
        except OSError as exc:
            raise CaseError(self.path, None, f"is not an HDF5 file ({exc})") from None
        h5 = self.h5
        if "case_name" not in h5.attrs or "frames" not in h5 or "mesh" not in h5:
            self.h5.close()
            raise CaseError(self.path, None, "is not a parrbsm result (no case name, frames or mesh in it)")
        self.attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h5.attrs.items()}
        self.time = h5["frames/time"][()]
        self.step = h5["frames/step"][()]
        self.offsets = h5["mesh/offsets"][()]
        self.nblocks = len(self.offsets) - 1
        self.material = h5["blocks/material"][()]
        names = h5["blocks"].attrs.get("material_names", "")
        self.material_names = (names.decode() if isinstance(names, bytes) else names).split(",")
        self.centroid0 = h5["blocks/centroid0"][()]
        self.interface_blocks = h5["interfaces/blocks"][()]
        self.interface_normal = h5["interfaces/normal"][()]
        self.interface_length = h5["interfaces/length"][()]
        self.interface_midpoint = h5["interfaces/midpoint"][()]
        v0 = h5["mesh/vertices0"][()]
        owner = np.repeat(np.arange(self.nblocks), np.diff(self.offsets))
        self.radius = np.zeros(self.nblocks)  # bounding radius of each block about its centroid
        np.maximum.at(self.radius, owner, np.hypot(*(v0 - self.centroid0[owner]).T))

    def close(self):
        self.h5.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def name(self):
        return self.attrs["case_name"]

    @property
    def frames(self):
        return len(self.time)

    def has(self, dataset):
        return dataset in self.h5["frames"]

    def frame_at(self, time=None, frame=None):
        """The frame index for --time T (the frame nearest to T) or --frame N (negative: from the
        end); the last frame by default. Out of the run: a CaseError."""
        n = self.frames
        if n == 0:
            raise CaseError(self.path, None, "holds no frames")
        if frame is not None:
            if not -n <= frame < n:
                raise CaseError("command line", "--frame", f"must be in 0 .. {n - 1}, or -{n} .. -1 from the end (the result has {n} frames), "
                                f"got {frame}")
            return frame % n
        if time is not None:
            t0, t1 = float(self.time[0]), float(self.time[-1])
            half = 0.5 * (t1 - t0) / max(n - 1, 1)
            if not (t0 - half <= time <= t1 + half):
                raise CaseError("command line", "--time", f"t = {time:g} s is outside the run ({t0:g} .. {t1:g} s)")
            return int(np.argmin(np.abs(self.time - time)))
        return n - 1

    def frame(self, name, f):
        """Frame f of a frame dataset (a slice of it), or None if the output has none."""
        return self.h5["frames"][name][f] if self.has(name) else None

    def contacts(self, f):
        """(blocks (n, 2), point, normal, normal force) of frame f, or None without contacts."""
        if "contacts" not in self.h5:
            return None
        c = self.h5["contacts"]
        lo, hi = c["offset"][f], c["offset"][f + 1]
        return c["blocks"][lo:hi], c["point"][lo:hi], c["normal"][lo:hi], c["normal_force"][lo:hi]

    def energy(self):
        """{field: array} of the energy ledger, empty without one."""
        return {k: v[()] for k, v in self.h5["energy"].items()} if "energy" in self.h5 else {}

    def breaks(self):
        """Number of Gauss-point failures over the run (0 without fracture)."""
        return int(self.h5["fracture/time"].shape[0]) if "fracture" in self.h5 else 0
