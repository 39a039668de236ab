"""A restart takes over the frames of the chain of runs it continues, so that a chain of
interruptions ends in one output holding every frame (issue 15, defect 5).

The sources of a chain's frames are the master at the output path, when the chain wrote it, and
every parts folder NAME.h5.parts/RUN/ whose rank files carry the chain: the folder of a run that
closed (files rank-RRRR.h5) or of one that was killed (rank-RRRR.h5.part). A killed run's files
were flushed at its last checkpoint, and a restart starts at a checkpoint, so every frame up to it
is in some source. Frames are deterministic: a step found in several sources holds the same bytes
in each, and the first source that has it is read. The sources may have been written on another
rank count than the restart's: block, vertex and bond ranges are read across the old ranks' files.
"""

from pathlib import Path

import h5py
import numpy as np

from .schedule import multiples

SERIES = {"position": "blocks", "rotation": "blocks", "velocity": "blocks", "rank": "blocks",
          "strain": "blocks", "vertices": "vertices", "traction": "bonds", "intact": "bonds", "damage": "bonds"}
CONTACT_FIELDS = ("blocks", "point", "normal", "normal_force", "shear_force")
BATCH = 64  # frames read and written at a time: the adopted history never has to fit in memory


def _text(a):
    return a.decode() if isinstance(a, bytes) else str(a)


class MasterSource:
    """A closed run's master: its frame datasets read as global arrays (virtual over its parts)."""

    def __init__(self, h5):
        self.h5, self.label = h5, h5.filename
        self.steps = h5["frames/step"][()]
        self.frame_every = h5.attrs.get("frame_every")
        self.frame_interval = h5.attrs.get("frame_interval")
        self.has_contacts = "contacts" in h5

    def times(self, idx):
        return self.h5["frames/time"][idx]

    def series(self, name, idx, lo, hi):
        ds = self.h5["frames"].get(name)
        return None if ds is None else ds[idx, lo:hi]

    def contacts(self, idx):
        c = self.h5["contacts"]
        off = c["offset"][()]
        return [[c[k][off[i]:off[i + 1]] for k in CONTACT_FIELDS] for i in idx]

    def rows(self, group):
        e = self.h5.get(group)
        return None if e is None else {k: e[k][()] for k in e}


class PartsSource:
    """A parts folder: one file per rank of the run that wrote it, each holding that rank's block
    and bond ranges. Only the frames every file holds in full are offered (a killed run's ranks
    may have flushed different numbers)."""

    def __init__(self, files, offsets):
        self.files, self.offsets, self.label = files, offsets, str(Path(files[0].filename).parent)
        f0 = files[0]
        self.frame_every = f0.attrs.get("frame_every")
        self.frame_interval = f0.attrs.get("frame_interval")
        n = min(ds.shape[0] for f in files for ds in f["frames"].values())
        for f in files:
            if "contacts" in f:
                n = min(n, f["contacts/offset"].shape[0] - 1)
        self.steps = f0["frames/step"][:n]
        self.has_contacts = any("contacts" in f for f in files)

    def times(self, idx):
        return self.files[0]["frames/time"][idx]

    def _range(self, f, kind):
        blo, bhi = (int(x) for x in f.attrs["blocks"])
        if kind == "blocks":
            return blo, bhi
        if kind == "vertices":  # parts say it; older ones are read with the whole model's offsets
            if "vertices" in f.attrs:
                return tuple(int(x) for x in f.attrs["vertices"])
            if self.offsets is None:
                raise KeyError("an older part without its vertex range")
            return int(self.offsets[blo]), int(self.offsets[bhi])
        return tuple(int(x) for x in f.attrs["bonds"])

    def series(self, name, idx, lo, hi):
        pieces = []
        for f in self.files:
            flo, fhi = self._range(f, SERIES[name])
            a, b = max(lo, flo), min(hi, fhi)
            if b > a:
                if name not in f["frames"]:
                    return None
                pieces.append((a, f["frames"][name][idx, a - flo:b - flo]))
        if not pieces:
            return None
        out = np.empty((len(idx), hi - lo) + pieces[0][1].shape[2:], pieces[0][1].dtype)
        for a, arr in pieces:
            out[:, a - lo:a - lo + arr.shape[1]] = arr
        return out

    def contacts(self, idx):
        have = [f["contacts"] for f in self.files if "contacts" in f]
        offs = [c["offset"][()] for c in have]
        return [[np.concatenate([c[k][o[i]:o[i + 1]] for c, o in zip(have, offs)]) for k in CONTACT_FIELDS]
                for i in idx]

    def rows(self, group):
        e = self.files[0].get(group)
        return None if e is None else {k: e[k][()] for k in e}


def chain_sources(path, parts_root, own, chain, offsets):
    """Open the sources of `chain` (the master first, then its parts folders by age); returns
    (sources, files to close, folders that could not be read)."""
    sources, opened, unreadable = [], [], []
    try:
        m = h5py.File(path, "r") if Path(path).is_file() else None
    except OSError:
        m = None
    if m is not None:
        opened.append(m)
        if _text(m.attrs.get("chain", "")) == chain and "frames/step" in m:
            sources.append(MasterSource(m))
    folders = sorted((d for d in Path(parts_root).iterdir() if d.is_dir() and d != own),
                     key=lambda d: d.stat().st_mtime) if Path(parts_root).is_dir() else []
    for d in folders:
        files = {}
        try:
            for p in d.iterdir():
                if p.name.startswith("rank-") and p.name.endswith((".h5", ".h5.part")):
                    f = h5py.File(p, "r")
                    opened.append(f)
                    files[int(f.attrs["rank"])] = f
            if not files or _text(files[min(files)].attrs.get("chain", "")) != chain:
                continue
            ranks = int(files[min(files)].attrs["ranks"])
            if sorted(files) != list(range(ranks)):
                raise OSError(f"{ranks - len(files)} of its {ranks} rank files are missing")
            sources.append(PartsSource([files[r] for r in range(ranks)], offsets))
        except (OSError, KeyError, ValueError):
            unreadable.append(d)
    return sources, opened, unreadable


def adopt_frames(writer, step, time, dt):
    """Into the writer's own part file: every frame of the chain up to `step` (each rank its own
    ranges; the merged contacts to rank 0) and the energy rows before `time`. Returns (adopted,
    missing, unreadable): the frame count taken over, the steps of the frame schedule none of the
    sources held, and the parts folders that could not be read."""
    own = writer.h5["frames"]
    sources, opened, unreadable = chain_sources(writer.path, writer.parts_root, writer.parts,
                                                str(writer.meta["chain"]),
                                                writer.model.offsets if writer.model.gid is None else None)
    try:
        pick = {}  # step -> (source, index in it); the first source holding a step is read
        for s in sources:
            for i, st in enumerate(s.steps):
                if st <= step and int(st) not in pick:
                    pick[int(st)] = (s, i)
        steps = np.array(sorted(pick), np.int64)
        rng = {"blocks": (writer.blo, writer.bhi), "vertices": (writer.vlo, writer.vhi),
               "bonds": (writer.ilo, writer.ihi)}
        names = [n for n in own if n in SERIES]
        for n in list(own):
            own[n].resize(len(steps), axis=0)
        with_contacts = any(s.has_contacts for s in sources)
        for b0 in range(0, len(steps), BATCH):
            batch = steps[b0:b0 + BATCH]
            by_source = {}
            for j, st in enumerate(batch):
                s, i = pick[int(st)]
                _, js, idx = by_source.setdefault(id(s), (s, [], []))
                js.append(j)
                idx.append(i)
            times = np.empty(len(batch))
            frame_contacts = [_no_contacts() for _ in batch]
            buffers = {n: np.empty((len(batch),) + own[n].shape[1:], own[n].dtype) for n in names}
            for s, js, idx in by_source.values():
                times[js] = s.times(idx)
                for n in names:
                    lo, hi = rng[SERIES[n]]
                    data = s.series(n, idx, lo, hi)
                    if data is None:
                        raise OSError(f"{s.label} has no frames/{n}")
                    buffers[n][js] = data
                if with_contacts and writer.is_master and s.has_contacts:
                    for j, row in zip(js, s.contacts(idx)):
                        frame_contacts[j] = row
            for n in names:
                own[n][b0:b0 + len(batch)] = buffers[n]
            own["step"][b0:b0 + len(batch)] = batch
            own["time"][b0:b0 + len(batch)] = times
            if with_contacts:  # the merged contacts become rank 0's; the other ranks had none
                writer._append_contacts(frame_contacts)
        writer.frames = len(steps)
        for group in ("energy", "supports"):
            if group in writer.h5:
                _adopt_rows(writer.h5[group], sources, group, time - 0.5 * dt)
    finally:
        for f in opened:
            f.close()
    every, interval = writer.meta.get("frame_every"), writer.meta.get("frame_interval")
    if any((s.frame_every is not None and s.frame_every != every)
           or (s.frame_interval is not None and s.frame_interval != interval) for s in sources):
        return len(steps), [], unreadable  # the chain changed its output schedule: none to check against
    if every:
        missing = sorted(set(range(0, step + 1, every)) - set(int(x) for x in steps))
    elif interval:  # frame k lies at t in [kT, kT + dt): the multiples of T up to the restart
        have = {multiples(t, interval) for t in own["time"][()]}
        missing = [k * interval for k in range(0, multiples(time, interval) + 1) if k not in have]
    else:
        missing = []
    return len(steps), missing, unreadable


def _no_contacts():
    return [np.zeros((0, 2), np.int64), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0)]


def _adopt_rows(own, sources, group, before):
    """Rows of the group (energy, supports) with time < before, the union over the sources (one
    row per time)."""
    rows = {}
    for s in sources:
        e = s.rows(group)
        if e is None or "time" not in e:
            continue
        for i, t in enumerate(e["time"]):
            if t < before and float(t) not in rows:
                rows[float(t)] = {k: e[k][i] for k in own}
    order = sorted(rows)
    for k in own:
        own[k].resize(len(order), axis=0)
        own[k][:] = np.array([rows[t][k] for t in order], dtype=own[k].dtype).reshape((len(order),) + own[k].shape[1:])
