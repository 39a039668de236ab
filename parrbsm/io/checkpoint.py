"""Checkpoints: the whole state of a run between two steps, for a restart on any number of ranks,
written by every rank at once, like the output: no rank holds the whole state to write it. A
restart of a scene built by region (model/region.py) reads on each rank the parts that hold its
share of the ids, and of those only its share's blocks, bonds and pairs; one built whole reads
every part on every rank.

What is in it is what the stages, the contact rebuilds and the run declare through the
stage-state protocol (physics/stage.py). Before a checkpoint the states move (parallel/migration,
the run's save_checkpoint) to the rank whose fixed range of block ids holds their blocks, so part
K holds, in global order, the blocks of range K, the bonds whose block a is in it and the pairs
whose lower-id block is in it:
    NAME.parts/LABEL/rank-K.h5   /ids (n,), /bond_ids (m,), /states/S/blocks/F (k, n),
                                 /states/S/bonds/F (m, ...), /states/S/pairs/keys, nslot, slots/F
    NAME                         the master: case text, step, time, dt and the run's clock, the
                                 values (/states/S/values/F, combined over the ranks as each
                                 declares), the parts' label and the SHA-256 of each part
There is no random state: nothing in the time loop draws random numbers (Voronoi seeds are in the
case). The partition is not stored: it is derived at load for the new rank count, and results do
not depend on it.

Each rank writes its part as rank-K.h5.part and renames it when whole; then rank 0 writes the
master as NAME.part and renames it over NAME, and only then removes the previous checkpoint's
parts. So the previous checkpoint is whole until the new one is. A restart builds the model from
its case file, which must be the case the checkpoint was written by (the case text stored in the
master is compared), and every part must pass its SHA-256 (the master's own covers the rest).
"""

import hashlib
import os
import shutil
from pathlib import Path

import h5py
import numpy as np
from mpi4py import MPI

from .. import __version__
from ..errors import CaseError, OutputError
from ..physics.stage import PairState, State
from .paths import ensure_space, write_failure

FORMAT = 5  # 4: the run's clock (dt_prev, the epoch of dt) and the step work of dt's changes; 5: a part per rank

# the run's clock: dt now, the last step's and the epoch where dt last changed (t = t_e + (n - n_e) dt)
# and the output's schedule in steps, which a restart keeps
SCALARS = ("step", "time", "dt", "dt_prev", "dt_auto", "dt_unsafe", "dt_min", "dt_max", "dt_changes", "epoch_step",
           "epoch_time", "frame_every", "frame_interval", "energy_every")


def parts_folder(path):
    """The folder of a checkpoint's parts (one sub-folder per checkpoint written)."""
    path = Path(path)
    return path.with_name(path.name + ".parts")


def state_digest(states, extra):
    """SHA-256 of everything a restart reads (names, dtypes, shapes, bytes, in a fixed order):
    the states and the named arrays or scalars `extra`."""
    h = hashlib.sha256()

    def add(label, a):
        a = np.ascontiguousarray(a)
        h.update(f"{label}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())

    for k in sorted(extra):
        add(f"extra/{k}", np.asarray(extra[k]))
    for name in sorted(states):
        s = states[name]
        for kind in ("blocks", "bonds"):
            for f in sorted(getattr(s, kind)):
                add(f"{name}/{kind}/{f}", getattr(s, kind)[f])
        for f in sorted(s.values):
            a, how = s.values[f]
            add(f"{name}/values/{f}/{how}", a)
        if s.pairs is not None:
            add(f"{name}/pairs/keys", s.pairs.keys)
            add(f"{name}/pairs/nslot", s.pairs.nslot)
            for f in sorted(s.pairs.slots):
                add(f"{name}/pairs/slots/{f}", s.pairs.slots[f])
    return h.hexdigest()


def _bytes(states):
    n = 0
    for s in states.values():
        n += sum(a.nbytes for a in s.blocks.values()) + sum(a.nbytes for a in s.bonds.values())
        n += sum(np.asarray(a).nbytes for a, _ in s.values.values())
        if s.pairs is not None:
            n += s.pairs.keys.nbytes + s.pairs.nslot.nbytes + sum(a.nbytes for a in s.pairs.slots.values())
    return n


def _write_states(group, states):
    for name, s in states.items():
        g = group.create_group(name)
        for kind in ("blocks", "bonds"):
            sub = g.create_group(kind)
            for f, a in getattr(s, kind).items():
                sub[f] = a
        vals = g.create_group("values")
        for f, (a, how) in s.values.items():
            vals[f] = a
            vals[f].attrs["how"] = how
        if s.pairs is not None:
            p = g.create_group("pairs")
            p["keys"], p["nslot"] = s.pairs.keys, s.pairs.nslot
            sl = p.create_group("slots")
            for f, a in s.pairs.slots.items():
                sl[f] = a


def _read_states(group):
    states = {}
    for name, g in group.items():
        s = State(blocks={f: a[()] for f, a in g["blocks"].items()},
                  bonds={f: a[()] for f, a in g["bonds"].items()},
                  values={f: (a[()], a.attrs["how"]) for f, a in g["values"].items()})
        if "pairs" in g:
            p = g["pairs"]
            s.pairs = PairState(p["keys"][()], p["nslot"][()], {f: a[()] for f, a in p["slots"].items()})
        states[name] = s
    return states


def _fsync(h5):
    h5.flush()
    os.fsync(h5.id.get_vfd_handle())


def _fsync_folder(folder):
    """Make the renames in folder durable before anything relies on them."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _agree(comm, error):
    """Collective: raise on every rank when any rank's write failed (error: its OutputError)."""
    failed = np.array([comm.rank if error is not None else comm.size], np.int64)
    first = np.empty_like(failed)
    comm.Allreduce(failed, first, op=MPI.MIN)
    if int(first[0]) < comm.size:
        if error is not None:
            raise error
        raise OutputError(f"rank {int(first[0])}'s checkpoint part", "that rank could not write it (its own "
                          "message names the cause)")


def _attempt(tmp, write):
    """Run write() (which writes tmp and renames it); on any failure remove tmp and return the
    failure as an OutputError (every rank must learn it, or the others wait for ever), else None."""
    try:
        write()
    except Exception as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OutputError):
            return exc
        return OutputError(tmp, write_failure(exc) if isinstance(exc, OSError) else f"{type(exc).__name__}: {exc}")
    return None


def write_checkpoint(path, label, ids, bond_ids, part, values, scalars, case, comm, chain=""):
    """Collective. Every rank writes its part (ids: the blocks of its id range, bond_ids: the
    bonds whose block a is in it, part: {name: State} of these, values left out), then rank 0
    the master with the values ({name: {field: (array, how)}}, combined over the ranks) and
    scalars, renamed over PATH; the previous checkpoint's parts go last."""
    path = Path(path)
    folder = parts_folder(path) / label
    name = folder / f"rank-{comm.rank:04d}.h5"
    tmp = name.with_name(name.name + ".part")

    def write_part():
        folder.mkdir(parents=True, exist_ok=True)
        ensure_space(tmp, _bytes(part) + ids.nbytes + bond_ids.nbytes)
        with h5py.File(tmp, "w") as h5:
            h5.attrs["parrbsm_checkpoint_part"] = FORMAT
            h5["ids"], h5["bond_ids"] = ids, bond_ids
            _write_states(h5.create_group("states"), part)
            _fsync(h5)
        os.replace(tmp, name)
        _fsync_folder(folder)

    _agree(comm, _attempt(tmp, write_part))
    digest = np.frombuffer(state_digest(part, {"ids": ids, "bond_ids": bond_ids}).encode(), np.uint8).copy()
    digests = np.empty((comm.size, digest.size), np.uint8) if comm.rank == 0 else None
    comm.Gather(digest, digests, root=0)
    master = path.with_name(path.name + ".part")

    def write_master():
        shell = {n: State(values=v) for n, v in values.items()}
        hexes = np.array([bytes(d).decode() for d in digests], dtype="S64")
        ensure_space(master, _bytes(shell) + 2 * len(case["text"]))
        with h5py.File(master, "w") as h5:
            h5.attrs.update({"parrbsm_checkpoint": FORMAT, "version": __version__, "case_text": case["text"],
                             "case_name": case["name"], "ranks": comm.size, **scalars, "label": label,
                             "sha256": state_digest(shell, {**scalars, "parts": hexes}), "chain": chain})
            h5["parts"] = hexes
            _write_states(h5.create_group("states"), shell)
            _fsync(h5)
        os.replace(master, path)
        _fsync_folder(path.parent)
        for old in parts_folder(path).iterdir():  # the checkpoints this one replaces
            if old.name != label and old.is_dir():
                shutil.rmtree(old, ignore_errors=True)

    _agree(comm, _attempt(master, write_master) if comm.rank == 0 else None)


def read_checkpoint(path, case, nblocks, nbonds, ids=None, bond_ids=None):
    """({name: State} in global order, {step, time, dt, ...}, ranks) of a checkpoint, its parts
    joined (blocks (k, nblocks), bonds (nbonds, ...), pairs by key), checked against the case it
    restarts and against every part's checksum. ids, bond_ids (ascending): only these blocks
    (k, len(ids)) and bonds, read from the parts that hold them (a region's restart,
    model/region.py: a part holds its writer's id range, io/frames.ranges, and the bonds of its
    blocks a, and a region's bonds have their a among its blocks; and the pairs whose lower-id
    block is among ids, each in the part of that block)."""
    path = Path(path)
    if not path.exists():
        raise CaseError("command line", "--restart", f"no checkpoint {path}")
    try:
        with h5py.File(path, "r") as h5:
            if h5.attrs.get("parrbsm_checkpoint") != FORMAT:
                raise CaseError("command line", "--restart", f"{path} is not a parrbsm checkpoint "
                                "(or one of an older version)")
            text = h5.attrs["case_text"]
            text = text.decode() if isinstance(text, bytes) else text
            if text != case["text"]:
                there, here = text.splitlines(), case["text"].splitlines()
                at = next((i for i, (a, b) in enumerate(zip(there, here)) if a != b), min(len(there), len(here)))
                line = lambda ls: repr(ls[at].strip()) if at < len(ls) else "the end of the file"  # noqa: E731
                raise CaseError("command line", "--restart", f"{path} was written by another case text (case "
                                f"{_text(h5.attrs['case_name'])}): its line {at + 1} is {line(there)}, this case "
                                f"file's is {line(here)}; restart it with the case file it ran")
            shell = _read_states(h5["states"])
            scalars = {k: h5.attrs[k] for k in SCALARS if k in h5.attrs}
            chain = _text(h5.attrs.get("chain", ""))
            label = _text(h5.attrs["label"])
            ranks = int(h5.attrs["ranks"])
            hexes = h5["parts"][()]
            stored = _text(h5.attrs.get("sha256"))
    except (OSError, KeyError) as exc:
        raise CaseError("command line", "--restart", f"cannot read {path}: {exc}") from None
    if stored != state_digest(shell, {**scalars, "parts": hexes}):
        raise CaseError("command line", "--restart", f"{path} fails its checksum: it was changed or damaged since "
                        "it was written; restart from an earlier checkpoint")
    folder = parts_folder(path) / label
    parts = []
    holders = range(ranks)
    if ids is not None:
        bounds = (np.arange(ranks + 1, dtype=np.int64) * nblocks) // ranks  # io/frames.ranges
        holders = np.unique(np.searchsorted(bounds, ids, side="right") - 1)
    for k in holders:
        name = folder / f"rank-{k:04d}.h5"
        try:
            with h5py.File(name, "r") as h5:
                part_ids, part_bonds = h5["ids"][()], h5["bond_ids"][()]
                part = _read_states(h5["states"])
        except (OSError, KeyError) as exc:
            raise CaseError("command line", "--restart", f"cannot read {name}, part {k} of {path}: {exc}") from None
        if state_digest(part, {"ids": part_ids, "bond_ids": part_bonds}) != _text(hexes[k]):
            raise CaseError("command line", "--restart", f"{name} (part {k} of {path}) fails its checksum: it was "
                            "changed or damaged since it was written; restart from an earlier checkpoint")
        parts.append((part_ids, part_bonds, part))
    if ids is not None:
        return _selected(shell, parts, ids, bond_ids, nblocks, path), dict(scalars, chain=chain), ranks
    return _joined(shell, parts, nblocks, nbonds), dict(scalars, chain=chain), ranks


def _text(x):
    return x.decode() if isinstance(x, bytes) else str(x)


def _joined(shell, parts, nblocks, nbonds):
    """The parts' states in global order, with the master's values."""
    out = {}
    for name, s in shell.items():
        g = State(values=s.values)
        first = parts[0][2][name]
        for f, a in first.blocks.items():
            glob = np.zeros((a.shape[0], nblocks), a.dtype)
            for ids, _, p in parts:
                glob[:, ids] = p[name].blocks[f]
            g.blocks[f] = glob
        for f, a in first.bonds.items():
            glob = np.zeros((nbonds,) + a.shape[1:], a.dtype)
            for _, bids, p in parts:
                glob[bids] = p[name].bonds[f]
            g.bonds[f] = glob
        if first.pairs is not None:  # ranges in order: the keys are sorted already
            g.pairs = PairState.joined([p[name].pairs for _, _, p in parts])
        out[name] = g
    return out


def _selected(shell, parts, ids, bond_ids, nblocks, path):
    """The states of blocks ids and bonds bond_ids, and of the pairs whose lower-id block is
    among ids (sorted by key), from the parts that hold them."""
    out = {}
    for name, s in shell.items():
        g = State(values=s.values)
        first = parts[0][2][name]
        for kind, want in (("blocks", ids), ("bonds", bond_ids)):
            for f, a in getattr(first, kind).items():
                shape = (a.shape[0], len(want)) if kind == "blocks" else (len(want),) + a.shape[1:]
                arr = np.zeros(shape, a.dtype)
                found = 0
                for pid, pbid, p in parts:
                    have = pid if kind == "blocks" else pbid
                    sel = np.flatnonzero(np.isin(have, want))
                    pos = np.searchsorted(want, have[sel])
                    src = getattr(p[name], kind)[f]
                    if kind == "blocks":
                        arr[:, pos] = src[:, sel]
                    else:
                        arr[pos] = src[sel]
                    found += sel.size
                if found != len(want):
                    raise CaseError("command line", "--restart", f"{path} lacks {len(want) - found} of this rank's "
                                    f"{kind}: it was written by another case")
                getattr(g, kind)[f] = arr
        if first.pairs is not None:
            g.pairs = _pairs_of_blocks([p[name].pairs for _, _, p in parts], ids, nblocks)
        out[name] = g
    return out


def _pairs_of_blocks(pairs, ids, nblocks):
    """The pairs of the parts' PairStates `pairs` whose lower-id block is among ids, with their
    slots: sorted by key, as the parts' id ranges ascend."""
    return PairState.joined([p.subset(np.flatnonzero(np.isin(p.keys // nblocks, ids))) for p in pairs])
