"""Stages and the stage-state protocol.

A simulation is an explicit sequence of stages (YADE's engine list); `stage(ctx)` does one stage's
work for one step on this rank's domain. A stage that carries state from one step to the next
declares it with `pack()` and takes it back with `unpack(state)`, and the parallel layer moves it
when blocks change rank, when a run is re-balanced and when a checkpoint is written or restarted on
another rank count (the idea of LAMMPS's pack_exchange / pack_restart). Migration and checkpoints
loop over the stages and never look inside one. A State has four parts, each with owners the
parallel layer knows:

    blocks  {name: (k, n_own) float array}   a column per own block (domain order: dom.gid[:n_own])
    bonds   {name: (n_bonds, ...) array}     a row per bond this rank owns (order: dom.bond_gid)
    pairs   PairState or None                 interaction pairs by global key, with per-slot arrays
                                              (unpack may get a list of disjoint PairStates: those
                                              kept on the rank and those that arrived with blocks)
    values  {name: (array, how)}              the rest, with how the ranks' values combine:
              "same"  identical on every rank (any rank's is the value)
              "max"   the largest over the ranks
              "sum"   partial sums: the total, restored on rank 0 (zeros elsewhere)
              "rows"  each rank's rows (n, k): all of them, restored on rank 0 (none elsewhere)

A few optional capabilities, asked for by name where a stage has them:
    holding()       bonds: a bool per bond this rank owns, True where it still holds its two blocks
                    together (no contact between them); the contact rebuild reads it
    strongest(gids) (force, label) of the most loaded interfaces of the blocks gids (instability reports)
    snapshot()      contacts: the active contacts of own pairs, for output frames
    intact          bonds that break: intact Gauss points per bond, for output frames
"""

from dataclasses import dataclass, field

import numpy as np

HOW = ("same", "max", "sum", "rows")


@dataclass
class PairState:
    """Pairs (global keys lo * N + hi, sorted) with nslot[p] slots each and per-slot arrays."""
    keys: np.ndarray
    nslot: np.ndarray
    slots: dict = field(default_factory=dict)

    @property
    def starts(self):
        return np.concatenate([[0], np.cumsum(self.nslot)[:-1]]).astype(np.int64)

    def subset(self, sel):
        """The pairs at indices sel (in that order), with their slots."""
        sel = np.asarray(sel, np.int64)
        take = np.repeat(self.starts[sel], self.nslot[sel]) + slot_ranges(self.nslot[sel])
        return PairState(self.keys[sel], self.nslot[sel], {f: a[take] for f, a in self.slots.items()})

    @staticmethod
    def joined(parts):
        """PairStates one after the other (sorted where their key ranges ascend)."""
        return PairState(np.concatenate([p.keys for p in parts]), np.concatenate([p.nslot for p in parts]),
                         {f: np.concatenate([p.slots[f] for p in parts]) for f in parts[0].slots})


def pairs_of(states, nblocks, own=None):
    """The candidate pairs (lo, hi) that the states ({name: State}) hold, sorted by key, or None
    where none holds pairs. A state's pairs may be a list of PairStates (migration's, kept and
    arrived: a superset); own (sorted ids) keeps the pairs whose lower-id block is among them."""
    keys = [p.keys for s in states.values() if s.pairs is not None
            for p in (s.pairs if isinstance(s.pairs, list) else [s.pairs])]
    if not keys:
        return None
    keys = np.unique(np.concatenate(keys))
    if own is not None:
        keys = keys[np.isin(keys // nblocks, own)]
    return keys // nblocks, keys % nblocks


_SPARE = {}  # name -> an array that no stage or domain reads any more (give_back)


def spare_array(name, shape, dtype=np.float64, fill=0):
    """A C-contiguous array of `shape` filled with `fill`, made from the array last given back
    under `name` where that is large enough, else fresh with a quarter more room. Contact rebuilds
    make their domain and stages anew, and writing pages the process has never touched costs far
    more than filling touched ones: on the machine of docs/performance.md, half a rebuild. Each
    name holds one array, so a new stage and the old one it restores from never share one.
    fill=None leaves the values as they are, for an array whose every element its users write
    before any is read (tests/test_spare.py runs them poisoned with NaN)."""
    n = int(np.prod(shape))
    base = _SPARE.get(name)
    if base is not None and n <= base.size <= 2 * n + 1024 and base.dtype == np.dtype(dtype):
        del _SPARE[name]  # handed out once
    else:  # none, or not one to pin behind a much smaller view: fresh
        base = np.empty(n + n // 4 + 16, dtype)
    out = base[:n].reshape(shape)
    if fill is not None:
        out.fill(fill)
    return out


def give_back(name, array):
    """Leave `array` (no longer read by anyone) to the next spare_array(name)."""
    if array is not None:
        _SPARE[name] = array if array.base is None else array.base


def drop_spares():
    """Let the spare arrays go (a run's end: the next run's sizes are another's)."""
    _SPARE.clear()


def slot_ranges(lens):
    """Concatenated aranges 0..len-1 for each length (the slots of each pair, say)."""
    lens = np.asarray(lens, np.int64)
    if lens.size == 0:
        return np.zeros(0, np.int64)
    starts = np.cumsum(lens) - lens
    return np.arange(lens.sum()) - np.repeat(starts, lens)


@dataclass
class State:
    blocks: dict = field(default_factory=dict)
    bonds: dict = field(default_factory=dict)
    pairs: object = None
    values: dict = field(default_factory=dict)


class Stage:
    """Base of the stages: a name, a line for the printed pipeline, the step, and no state."""
    name = ""

    def describe(self):
        return self.name

    def __call__(self, ctx):
        raise NotImplementedError

    def pack(self):
        """This stage's state (a State), or None if it has none."""
        return None

    def unpack(self, state):
        """Take a State of the form pack() gives, for this stage's domain."""

    def close(self):
        """Release what the stage holds outside Python (persistent MPI requests)."""
