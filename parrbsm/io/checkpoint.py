"""Checkpoints: the whole state of a run between two steps, in one HDF5 file, for a restart on any
number of ranks.

What is in it is what the stages, the contact rebuilds and the run declare through the
stage-state protocol (physics/stage.py), gathered to global order (parallel/state.py): for each
name, /states/NAME/blocks/F (k, nblocks), /bonds/F (nbonds, ...), /pairs/keys, nslot and
/pairs/slots/F, /values/F (with how the ranks combine it); plus step, time and dt. There is no
random state: nothing in the time loop draws random numbers (Voronoi seeds are in the case). The
partition is not stored: it is derived at load for the new rank count, and results do not depend
on it.

Rank 0 writes NAME.part and renames it over NAME when whole, so the previous checkpoint is
there until the new one is complete. A restart builds the model from its case file, which must be
the case the checkpoint was written by (the case text stored in the checkpoint is compared), and
the checkpoint must pass its SHA-256 over everything a restart reads.
"""

import hashlib
import os
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..errors import CaseError, OutputError
from .paths import ensure_space, write_failure

FORMAT = 4  # 3: the contacts' ledger history per slot and the run's largest |balance error|; 4: the
            # run's clock (dt_prev, the epoch of dt) and the step work of dt's changes
from ..physics.stage import PairState, State


def state_digest(states, scalars):
    """SHA-256 of everything a restart reads (names, dtypes, shapes, bytes, in a fixed order)."""
    h = hashlib.sha256()

    def add(label, a):
        a = np.ascontiguousarray(a)
        h.update(f"{label}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())

    for k in sorted(scalars):
        add(f"scalar/{k}", np.asarray(scalars[k], dtype=float))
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


# the run's clock: dt now, the last step's and the epoch where dt last changed (t = t_e + (n - n_e) dt)
# and the output's schedule in steps, which a restart keeps
SCALARS = ("step", "time", "dt", "dt_prev", "dt_auto", "dt_unsafe", "dt_min", "dt_max", "dt_changes", "epoch_step",
           "epoch_time", "frame_every", "frame_interval", "energy_every")


def write_checkpoint(path, states, scalars, case, comm, chain=""):
    """Rank 0 writes PATH.part and renames it over PATH (the previous one stays until then).
    states: {name: State} in global order (the same on every rank); scalars: step, time, dt."""
    if comm.rank != 0:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    ensure_space(part, _state_bytes(states) + 2 * len(case["text"]))
    try:
        _write(part, states, scalars, case, comm, chain)
    except OSError as exc:
        part.unlink(missing_ok=True)
        raise OutputError(part, write_failure(exc)) from None
    os.replace(part, path)


def _state_bytes(states):
    n = 0
    for s in states.values():
        n += sum(a.nbytes for a in s.blocks.values()) + sum(a.nbytes for a in s.bonds.values())
        n += sum(np.asarray(a).nbytes for a, _ in s.values.values())
        if s.pairs is not None:
            n += s.pairs.keys.nbytes + s.pairs.nslot.nbytes + sum(a.nbytes for a in s.pairs.slots.values())
    return n


def _write(part, states, scalars, case, comm, chain):
    with h5py.File(part, "w") as h5:
        h5.attrs.update({"parrbsm_checkpoint": FORMAT, "version": __version__, "case_text": case["text"],
                         "case_name": case["name"], "ranks": comm.size, **scalars,
                         "sha256": state_digest(states, scalars), "chain": chain})
        root = h5.create_group("states")
        for name, s in states.items():
            g = root.create_group(name)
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
        h5.flush()
        os.fsync(h5.id.get_vfd_handle())


def read_checkpoint(path, case):
    """({name: State} in global order, {step, time, dt}, ranks) of a checkpoint file, checked
    against the case it restarts."""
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
                raise CaseError("command line", "--restart", f"{path} was written by a different case "
                                f"({h5.attrs['case_name']}); restart it with the case file it ran")
            states = {}
            for name, g in h5["states"].items():
                s = State(blocks={f: a[()] for f, a in g["blocks"].items()},
                          bonds={f: a[()] for f, a in g["bonds"].items()},
                          values={f: (a[()], a.attrs["how"]) for f, a in g["values"].items()})
                if "pairs" in g:
                    p = g["pairs"]
                    s.pairs = PairState(p["keys"][()], p["nslot"][()], {f: a[()] for f, a in p["slots"].items()})
                states[name] = s
            scalars = {k: h5.attrs[k] for k in SCALARS if k in h5.attrs}
            chain = h5.attrs.get("chain", "")
            chain = chain.decode() if isinstance(chain, bytes) else str(chain)
            ranks = int(h5.attrs["ranks"])
            stored = h5.attrs.get("sha256")
            stored = stored.decode() if isinstance(stored, bytes) else stored
    except (OSError, KeyError) as exc:
        raise CaseError("command line", "--restart", f"cannot read {path}: {exc}") from None
    if stored != state_digest(states, scalars):
        raise CaseError("command line", "--restart", f"{path} fails its checksum: it was changed or damaged since "
                        "it was written; restart from an earlier checkpoint")
    return states, dict(scalars, chain=chain), ranks


def pairs_of(states, nblocks):
    """The candidate pairs (lo, hi) the checkpoint's states hold (sorted by key), or None."""
    keys = [s.pairs.keys for s in states.values() if s.pairs is not None]
    if not keys:
        return None
    keys = np.unique(np.concatenate(keys))
    return keys // nblocks, keys % nblocks
