"""Running a case: set-up on every rank, the time loop over the pipeline, the end of the run.

Simulation(case, comm, options) does the set-up (model, a restart's state, the first domain, dt,
output, the pipeline); run() runs the time loop and returns a RunSummary. Contact scenes rebuild
their candidate pairs (and the decomposition) through parallel/rebuild.py on any rank count;
checkpoints and restarts carry the state every stage declares (physics/stage.py).
"""

import math
import os
import sys
import time as _time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mpi4py import MPI

from ..errors import CaseError, InstabilityError, OutputError, raised_together
from ..io.checkpoint import read_checkpoint, write_checkpoint
from ..io.output import ResultsWriter, break_rows
from ..io.paths import OutputLock, check_target, companion, same_chain, write_failure
from ..io.schedule import passes_multiple
from ..model.build import build_model
from ..model.on_disk import map_to_disk
from ..model.region import build_region_model, regional
from ..parallel.domain import Domain
from ..parallel.migration import migrate
from ..parallel.rebuild import ContactRebuild
from ..parallel.state import DOMAIN, combined_values, gather_columns, local_states, rank_values, restore, stage_states
from ..parallel.store import bonds_of_rows
from ..physics.stage import State, drop_spares, pairs_of
from .checks import MISSED, StabilityCheck, characteristic_energy, missed_overlap, round_off_energy, too_deep, too_fast
from .dt import TimeStep
from .output_stage import OutputStage
from .pipeline import Pipeline, build_pipeline
from .signals import Interrupted, StopSignals, agreed_signal
from .summary import RunSummary
from .timing import AFTER_LOOP, PhaseTimer, timing_table

# set per process by a launcher (Open MPI's, Hydra/PMI, PMIx); SLURM_NTASKS is not one of them,
# since a serial step inside a multi-task allocation is legitimate
_LAUNCH_VARS = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE")


def world():
    """COMM_WORLD, refusing the launcher mismatch where every rank thinks it is alone."""
    comm = MPI.COMM_WORLD
    if comm.size == 1:
        for var in _LAUNCH_VARS:
            val = os.environ.get(var)
            if val and val.isdigit() and int(val) > 1:
                raise CaseError("mpirun", None, f"the launcher started {val} processes ({var}) but MPI "
                                "sees 1: mpi4py was launched by a different MPI's mpirun; use the mpirun of "
                                "the environment parrbsm is installed in (see docs/cluster.md)")
    return comm


# beyond this many median block sizes from the origin, float64 positions are a noise the
# springs feel (Simulation._warn_far_from_origin)
FAR_FROM_ORIGIN = 1e5


@dataclass
class Context:
    """What the stages of one step share: time, the energy ledger, and the run's flags."""
    step: int = 0
    time: float = 0.0
    dt: float = 0.0           # this step's, t^n -> t^{n+1}
    dt_prev: float = 0.0      # the last step's, t^{n-1} -> t^n (work over the last step: dt_prev v^{n-1/2})
    dt_carry: float = 0.0     # the second half of a dt change's booking, for the next step (physics/integrate.py)
    first_step: int = 0
    ledger: np.ndarray = field(default_factory=lambda: np.zeros(3))   # ek, es, ek_plain (local)
    # work done so far (local): external, damping, supports, contacts (friction and dashpots), fracture,
    # and the energy the time step's changes moved (physics/integrate.py)
    work: np.ndarray = field(default_factory=lambda: np.zeros(6))
    failure: object = None
    stop: bool = False        # a stop signal reached some rank (set by the checks' reduction)
    penetration: float = 0.0  # deepest contact overlap so far / the smaller block's size (local)
    deepest: float = 0.0      # this step's deepest overlap (local)
    unresisted: float = 0.0   # this step's largest polygon overlap no contact resists (local)
    max_unresisted: float = 0.0  # and its largest so far
    rebuild_requested: bool = False  # a bond retired: new contact pairs at the next step
    # the acting contacts' bound (omega^2, lambda_C) over own blocks, last step (physics/contact/bound.py),
    # and 1 once a step has computed it
    contact_rows: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dt_may_rise: bool = True  # the next step's dt may rise (after the set-up and after each rebuild)
    vertex_step: float = 0.0  # the largest vertex move of a step since the last rebuild, over the ranks
    bound_due: bool = True    # the contacts' bound is evaluated at the next step (after the set-up, a rebuild)
    reactions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # per support group (local, this step)

    name = "run"

    def pack(self):
        """The run's own state: work done so far (per-rank sums), the rebuild request and the
        contact checks' running maxima (the run's deepest contact and largest unresisted overlap,
        which its output and summary report over the whole run, restarts included)."""
        return State(values={"work": (self.work.copy(), "sum"), "dt_carry": (np.array([self.dt_carry]), "sum"),
                "penetration": (np.array([self.penetration]), "max"),
                "max_unresisted": (np.array([self.max_unresisted]), "max"),
                             "rebuild_requested": (np.array([int(self.rebuild_requested)]), "max"),
                "contact_rows": (self.contact_rows.copy(), "max"),
                "dt_may_rise": (np.array([int(self.dt_may_rise)]), "max"),
                "vertex_step": (np.array([self.vertex_step]), "max"),
                "bound_due": (np.array([int(self.bound_due)]), "max")})

    def unpack(self, state):
        self.work[:] = state.values["work"]
        self.dt_carry = float(state.values["dt_carry"][0])
        self.rebuild_requested = bool(state.values["rebuild_requested"][0])
        if "contact_rows" in state.values:  # a checkpoint of before 2026-12-13 has none: dt waits for a step
            self.contact_rows[:] = state.values["contact_rows"]
            self.dt_may_rise = bool(state.values["dt_may_rise"][0])
            self.vertex_step = float(state.values["vertex_step"][0])
            self.bound_due = bool(state.values["bound_due"][0])
        if "penetration" in state.values:  # a checkpoint of before 2026-12-14's third session has none
            self.penetration = float(state.values["penetration"][0])
            self.max_unresisted = float(state.values["max_unresisted"][0])


@dataclass
class RunOptions:
    """What the command line (or a script) asks of a run beyond its case file."""
    out: object = None               # output file; None: [output] file or NAME.h5; False: none
    end_time: float = None
    steps: int = None
    dt: float = None
    unsafe_dt: bool = False
    quiet: bool = True               # no progress bar
    checkpoint: object = None        # checkpoint file (default NAME.ckpt.h5 beside the output)
    checkpoint_every: tuple = None   # ("steps", n) or ("time", t)
    restart: object = None           # a checkpoint to continue from (any rank count)
    timing: bool = False             # per-phase timers
    overwrite: bool = False          # replace an existing result


class Simulation:
    """One run of a case on this rank (every rank builds one; they work collectively)."""

    def __init__(self, case, comm=None, options=None):
        self.case = case
        self.comm = comm or world()
        self.opts = options or RunOptions()
        t0 = _time.perf_counter()
        self.lock = self._claim_outputs()
        try:
            self._set_up(t0)
        except BaseException:
            self.lock.release()
            raise

    def _set_up(self, t0):
        case = self.case
        # a scene of generated blocks, bonded or loose, is built by region: no rank builds the whole
        self.model = build_region_model(case, self.comm) \
            if regional(case, self.comm.size) else None
        if self.model is None:
            self.model = build_model(case)
        self._warn_far_from_origin()
        restart = self._read_restart() if self.opts.restart is not None else None
        # this run's id (its parts folder), and the chain of restarts it belongs to
        self.run_id = self.comm.bcast(uuid.uuid4().hex[:16] if self.comm.rank == 0 else None, root=0) \
            if self.comm.size > 1 else uuid.uuid4().hex[:16]
        self.chain = str(restart[1].get("chain", self.run_id)) if restart is not None else self.run_id
        self.rebuild = ContactRebuild(self.model, self.comm) if self.model.contacts is not None else None
        self.dom = self._first_domain(restart)
        self.timestep = TimeStep(case, self.model, self.dom, self.comm, self.opts.dt, self.opts.unsafe_dt,
                                 resuming=restart is not None)
        if restart is None:
            self.dt = self.timestep.first(self._contact_bounds())
            self.dt_last = self.dt
            self.epoch = (0, 0.0)  # (step, time) where the current dt began: t^n = t_e + (n - n_e) dt
        else:
            sc = restart[1]
            self.dt = self.timestep.resume(sc, self._contact_bounds())
            self.dt_last = float(sc["dt_prev"])
            self.epoch = (int(sc["epoch_step"]), float(sc["epoch_time"]))
        self.nsteps = self._steps()
        if restart is not None and int(restart[1]["step"]) >= self.nsteps:  # before any file is made
            raise CaseError("command line", "--restart", f"the checkpoint is at step {int(restart[1]['step'])}, at or "
                            f"past the run's {self.nsteps} steps: give a later --end-time or more --steps")
        self.ctx = Context(dt=self.dt, dt_prev=self.dt_last, reactions=np.zeros((len(self.model.support_names), 3)))
        self.signals = StopSignals()
        self.timer = PhaseTimer() if self.opts.timing else None
        # below it: round-off, not instability
        self.energy_floor = max(1e-9 * characteristic_energy(self.model, self.comm),
                                round_off_energy(self.model, self.comm))
        self.writer = self._writer(restart)
        self.pipeline = Pipeline(self._stages(self.dom))
        if self.rebuild is not None and self.rebuild.regional:  # the store holds what the steps read
            self.model.forget_derived()
            if self.writer is not None:  # only the output reads the set-up model's blocks and bonds now
                self._map_to_disk()
        self.start = self._restore(restart) if restart is not None else 0
        self.ckpt_path = self._checkpoint_path()
        self.checkpoints = 0  # written by this run (their parts' labels)
        self.ckpt_every = None  # ("steps", N) or ("time", T): where t passes a multiple of T (dt may change)
        if self.opts.checkpoint_every is not None:
            kind, value = self.opts.checkpoint_every
            self.ckpt_every = (kind, int(value) if kind == "steps" else float(value))
        self.setup_time = _time.perf_counter() - t0

    # -- set-up ------------------------------------------------------------------------------------

    def _map_to_disk(self):
        """Collective: the set-up model's arrays to its folder in the run's parts (model/on_disk.py);
        where a rank cannot write them, every rank stops with that rank's OutputError."""
        folder = self.writer.model_folder

        def mapped():
            try:
                map_to_disk(self.model, folder)
            except OSError as exc:
                raise OutputError(folder, write_failure(exc)) from None

        raised_together(self.comm, mapped)

    def _read_restart(self):
        """The checkpoint's states: of all blocks, or of the region's (which reads only the parts
        that hold them, so a part one rank cannot read must stop every rank)."""
        m = self.model
        return raised_together(self.comm, lambda: read_checkpoint(
            self.opts.restart, self.case, m.n_global, m.nbonds_global, ids=m.gid,
            bond_ids=None if m.gid is None else m.bonds.gid))

    def _checkpoint_path(self):
        return Path(self.opts.checkpoint) if self.opts.checkpoint else companion(self._out_path(), ".ckpt.h5")

    def _claim_outputs(self):
        """Collective, before any computing: rank 0 checks the output and checkpoint targets
        (io/paths.py) and locks the output; every rank gets its verdict."""
        lock = OutputLock(self._out_path())
        problem = None
        if self.comm.rank == 0:
            case_file = self.case["source"] if self.case["source"] != "<case>" else None
            try:
                ckpt = self._checkpoint_path()
                if self.opts.out is not False:
                    out = self._out_path()
                    by_case = not self.opts.out and case_file is not None and self.case["output"]["file"]
                    given = (case_file, "output.file") if by_case else ("command line", "--out")
                    check_target(out, given[1], case_file, other=ckpt, source=given[0],
                                 must_be_new=not self.opts.overwrite and self.opts.restart is None)
                    if self.opts.restart is not None and not self.opts.overwrite:
                        same_chain(out, self.opts.restart)
                    lock.acquire()
                check_target(ckpt, "--checkpoint", case_file)
            except CaseError as exc:
                lock.release()
                problem = (exc.source, exc.key, exc.message)
        if self.comm.size > 1:
            problem = self.comm.bcast(problem, root=0)
        if problem is not None:
            raise CaseError(*problem)
        return lock

    def _first_domain(self, restart):
        """The model's partition, or at a restart the checkpoint's kinematics partitioned for this
        rank count (with its contact pairs)."""
        model, comm = self.model, self.comm
        if restart is None:
            if self.rebuild is None:
                return Domain(model, comm.rank, comm.size)
            # the first broad phase: its pairs give the first dt (the step-0 rebuild it replaces)
            dom = self.rebuild.start(*model.reference_state())
            self.rebuild.count = 1
            return dom
        states = restart[0]
        q, v = states[DOMAIN].blocks["q"], states[DOMAIN].blocks["v"]
        if self.rebuild is None:  # the checkpoint's arrays: of all blocks, or of the region's (model.gid)
            return Domain(model, comm.rank, comm.size, state=(q, v), ids=model.gid)
        if self.rebuild.regional:  # the share's states go with its blocks to their regions' ranks
            return self.rebuild.start(q, v, carried=self._share_states(states))
        holds = states[self.rebuild.name].bonds.get("holds") if self.rebuild.name in states else None
        return self.rebuild.start(q, v, pairs_from=pairs_of(states, model.n_global), holds=holds)

    def _share_states(self, states):
        """A region's checkpoint states (of its rows: the share and, in a bonded scene, the bond
        partners around it) cut to those its share carries: its blocks, the bonds of which they
        are block a, and the pairs whose lower-id block is among them; values as this rank
        restores them."""
        m, rank = self.model, self.comm.rank
        share = self.rebuild.share
        whole = share.size == m.nblocks
        bonds = bonds_of_rows(m, share)
        gids = m.gid[share]
        out = {}
        for name, s in states.items():
            if name == DOMAIN:
                continue
            pairs = s.pairs
            if pairs is not None and not whole:
                pairs = pairs.subset(np.flatnonzero(np.isin(pairs.keys // m.n_global, gids)))
            out[name] = State(blocks=s.blocks if whole else {f: a[:, share] for f, a in s.blocks.items()},
                              bonds={f: a[bonds] for f, a in s.bonds.items()}, pairs=pairs,
                              values=rank_values(s.values, rank))
        return out

    def _contact_bounds(self):
        """The contacts' (omega_max^2, lambda_C) bounds for the pairs of the last broad phase ((0, 0)
        without)."""
        return (0.0, 0.0) if self.rebuild is None else self.rebuild.contact_bounds()

    def _end_time(self):
        """The run's end time, or None where it runs a number of steps."""
        tm = self.case["time"]
        if self.opts.steps is not None:
            return None
        if self.opts.end_time is not None:
            return self.opts.end_time
        return tm["end_time"] if tm["steps"] is None else None

    def _steps(self):
        """The last step: the given count, or the first step at or past end_time with the
        current dt from its epoch (recounted whenever dt changes)."""
        end_time = self._end_time()
        if end_time is None:
            return int(self.opts.steps if self.opts.steps is not None else self.case["time"]["steps"])
        n0, t0 = self.epoch
        return max(n0 + 1, n0 + int(math.ceil((end_time - t0) / self.dt - 1e-9)))

    def time_at(self, n):
        """t^n = t_e + (n - n_e) dt within the current dt's epoch (n dt exactly while dt never changed)."""
        n0, t0 = self.epoch
        return t0 + (n - n0) * self.dt

    def _out_path(self):
        oc = self.case["output"]
        return Path(self.opts.out) if self.opts.out else Path(oc["file"] or f"{self.case['name']}.h5")

    def _writer(self, restart):
        if self.opts.out is False:
            return None
        oc = self.case["output"]
        if restart is not None and int(restart[1]["energy_every"]) > 0:  # the chain's schedule goes on
            sc = restart[1]
            self.frame_every, self.frame_interval = int(sc["frame_every"]), float(sc["frame_interval"])
            self.energy_every = int(sc["energy_every"])
        else:  # frames every N steps, or every T seconds (where t crosses a multiple of T; dt may change)
            end = self._end_time()
            self.frame_every, self.frame_interval = 0, 0.0
            if oc["every"]:
                self.frame_every = oc["every"]
            elif oc["interval"]:
                self.frame_interval = float(oc["interval"])
            elif end is not None:
                self.frame_interval = end / 100.0
            else:
                self.frame_every = max(1, self.nsteps // 100)
            self.energy_every = oc["energy_every"] or max(1, self.nsteps // 2000)
        meta = {"case_text": self.case["text"], "case_name": self.case["name"], "run_id": self.run_id,
                "chain": self.chain, "dt": self.dt,
                "dt_bound": self.timestep.bound, "dt_source": self.timestep.source, "steps_planned": self.nsteps,
                "thickness": self.case["model"]["thickness"], "frame_every": self.frame_every,
                "frame_interval": self.frame_interval,
                "model_built": "by region" if self.model.gid is not None else "whole on every rank"}
        writer = ResultsWriter(self._out_path(), self.model, oc, self.comm, self.comm.size, meta)
        if restart is not None:  # the frames before the restart come from the chain's earlier runs
            _, missing, unreadable = writer.adopt(int(restart[1]["step"]), float(restart[1]["time"]), self.dt_last)
            if self.comm.rank == 0 and (missing or unreadable):
                at = f"steps {missing[0]}..{missing[-1]}" if self.frame_every else f"t = {missing[0]:g}..{missing[-1]:g} s"
                lost = f"{len(missing)} frames ({at})" if missing else "no frames"
                why = f"; unreadable: {', '.join(str(d) for d in unreadable)}" if unreadable else ""
                print(f"parrbsm: warning: the chain's earlier runs left {lost} missing from {writer.path.name}{why}",
                      file=sys.stderr, flush=True)
        return writer

    def _stages(self, dom, good=None, plan=None):
        """The stage list on domain dom: the physics, then the checks and the output (plan: the
        frame plan to keep, OutputStage)."""
        physics = build_pipeline(self._store(), dom, self.comm)
        chk = self.case["checks"]
        check = StabilityCheck(self.comm, dom, chk["energy_tolerance"], chk["growth_factor"],
                               floor=self.energy_floor, stop_requested=self.signals.received,
                               supports=len(self.model.support_names),
                               reporters=[s for s in physics if hasattr(s, "strongest")], good=good)
        stages = physics + [check]
        if self.writer is not None:
            stages.append(OutputStage(self.writer, self.comm, dom, self.model, check,
                                      (self.frame_every, self.frame_interval),
                                      self.energy_every, self.case["output"]["energies"],
                                      contacts=next((s for s in physics if hasattr(s, "snapshot")), None),
                                      fracture=next((s for s in physics if hasattr(s, "intact")), None),
                                      plan=plan))
        return stages

    def _store(self):
        """The model of the blocks this rank holds now: the rebuild's store where blocks carry
        their rows (a contact scene built by region, parallel/store.py), else the set-up's."""
        return self.rebuild.store if self.rebuild is not None else self.model

    def _stateful(self):
        """Everything whose state a checkpoint carries: the stages, the rebuilds, the run."""
        return self.pipeline.stages + ([self.rebuild] if self.rebuild is not None else []) + [self.ctx]

    def _restore(self, restart):
        states, scalars, _ = restart
        start = int(scalars["step"])
        m = self.model
        if self.rebuild is not None and self.rebuild.regional:  # they came with their blocks (_first_domain)
            states, self.rebuild.carried = self.rebuild.carried, None
        else:
            states = local_states(states, self.dom, self.comm.rank, ids=m.gid,
                                  bond_ids=None if m.gid is None else m.bonds.gid)
        restore(self._stateful(), states)
        return start

    # -- the time loop -------------------------------------------------------------------------

    def run(self):
        """The time loop, then the end of the run (collective); returns a RunSummary."""
        bar = self._progress_bar()
        status = "complete"
        wall0 = _time.perf_counter()
        try:
            with self.signals:
                if self.writer is not None and self.start == 0:
                    self._timed("output", lambda: self._output().frame(0, 0.0))
                self._loop(bar)
        except Interrupted as exc:
            self._close_interrupted(exc)
            raise
        except InstabilityError as exc:
            status = "unstable"
            self._close_unstable(exc)
            raise
        finally:
            self.pipeline.close()
            drop_spares()  # the rebuilds' spare arrays (physics/stage.spare_array) outlive no run
            self.lock.release()
            if bar is not None:
                if status == "complete":
                    bar.n = self.nsteps
                bar.close()
        wall = _time.perf_counter() - wall0
        self._timed(AFTER_LOOP + "output", lambda: self._close_complete(wall))  # joins the parts: not in the loop's wall
        return self._summary(wall, status)

    def step(self, n):
        """Step n (from t = n dt to (n + 1) dt): rebuild the contacts if due, then the pipeline."""
        ctx = self.ctx
        ctx.step = n
        ctx.time = self.time_at(n)
        ctx.dt, ctx.dt_prev = self.dt, self.dt_last
        ctx.ledger[:] = 0.0
        if self.rebuild is not None:
            self._watch_contacts()
        self.pipeline.run(ctx, self.timer)
        self.dt_last = ctx.dt
        if ctx.failure is not None:
            raise InstabilityError(ctx.failure[0], step=n, blocks=ctx.failure[1])

    def _loop(self, bar):
        ctx = self.ctx
        last_tick = _time.perf_counter()
        n = self.start
        while n < self.nsteps:  # nsteps is recounted when dt changes
            self.step(n)
            if ctx.stop:  # every rank has seen the signal (the checks' reduction carries it)
                self._timed("checkpoint", lambda: self.save_checkpoint(n + 1))
                raise Interrupted(agreed_signal(self.comm, self.signals), n + 1, str(self.ckpt_path))
            if self.ckpt_every and self._checkpoint_due(n) and n + 1 < self.nsteps:
                self._timed("checkpoint", lambda: self.save_checkpoint(n + 1))
            if bar is not None and (n & 63) == 0:
                now = _time.perf_counter()
                if now - last_tick > 0.2:
                    bar.n = n + 1
                    bar.total = self.nsteps
                    bar.set_postfix_str(f"t = {ctx.time + ctx.dt:.4g} s")
                    last_tick = now
            n += 1
        ctx.step = self.nsteps

    def _checkpoint_due(self, n):
        """Whether a checkpoint follows step n: every N steps, or where t passes a multiple of T."""
        kind, every = self.ckpt_every
        if kind == "steps":
            return (n + 1) % every == 0
        return passes_multiple(self.ctx.time, self.ctx.time + self.ctx.dt, every)

    def _pair_named(self, which, mine):
        """Collective: the contact stage's pair `which` (deep_pair, missed_pair) from the rank where
        the maximum was found (mine), or None."""
        pair = getattr(self.pipeline.stage("contacts"), which) if mine else None
        pairs = self.comm.allgather(pair) if self.comm.size > 1 else [pair]
        return next((p for p in pairs if p), None)

    def _contact_extremes(self):
        """Collective: the run's deepest contact and largest unresisted overlap (fractions of the
        smaller block's size), maxima over the ranks."""
        found = (self.ctx.penetration, self.ctx.max_unresisted)
        return tuple(self.comm.allreduce(x, op=MPI.MAX) for x in found) if self.comm.size > 1 else found

    def _watch_contacts(self):
        """Contact scenes, each step (one collective reduction): stop on a block outrunning the
        margin or a contact too deep, set dt from the contacts that acted last step, and rebuild
        the pairs when due."""
        ctx, margin = self.ctx, self.model.contact_margin
        w = self.rebuild.watch(self.dom, ctx)
        ctx.vertex_step = max(ctx.vertex_step, w.step)
        if w.contacts[2] > 0:  # a step has computed the bound
            self._set_dt(self.timestep.after_step(w.contacts[:2], ctx.step, ctx.time, ctx.dt_may_rise))
            ctx.dt_may_rise = False
        if w.step > 0.5 * margin:
            raise too_fast(w.step, margin, ctx)
        limit = self.case["checks"]["penetration"]
        if w.deepest > limit:  # last step's forces; the deepest pair's rank names it
            raise too_deep(w.deepest, self._pair_named("deep_pair", ctx.deepest == w.deepest), limit, ctx)
        if w.unresisted > MISSED * limit:
            raise missed_overlap(w.unresisted, self._pair_named("missed_pair", ctx.unresisted == w.unresisted),
                                 MISSED * limit, ctx)
        if w.due(margin):
            t0 = _time.perf_counter()
            broad0 = self.rebuild.time_broad
            self.pipeline.close()

            def build(d):  # the state now is the last good one of the new checks
                keep = self._output().plan if self.writer is not None and not self.rebuild.moved else None
                return self._stages(d, good=(ctx.step, ctx.time, d.q[:, :d.n_own].copy(), d.v[:, :d.n_own].copy()),
                                    plan=keep)

            self.dom, stages = self.rebuild.rebuild(self.dom, self.pipeline.stages, build)
            self.pipeline = Pipeline(stages)
            ctx.rebuild_requested = False
            ctx.dt_may_rise = True  # once the new pairs' bound is in, at the next step
            ctx.vertex_step = w.step
            ctx.bound_due = True
            if self.timer is not None:
                broad = self.rebuild.time_broad - broad0
                self.timer.add("rebuild: broad phase", broad)
                self.timer.add("rebuild: exchange and set-up", _time.perf_counter() - t0 - broad)

    def _set_dt(self, dt):
        if dt != self.dt:  # a new epoch from this step on
            self.epoch = (self.ctx.step, self.ctx.time)
            self.dt = self.ctx.dt = dt
            self.nsteps = self._steps()

    def _output(self):
        return self.pipeline.stage("output")

    def _warn_far_from_origin(self):
        """Collective: a warning (rank 0, stderr) where the scene lies more than FAR_FROM_ORIGIN
        median block sizes from the origin. Positions are float64 in absolute coordinates, so there
        they round at 2.2e-16 |x|, and the bonds' and contacts' relative displacements carry that
        as noise (an outside trial 1e6 m away: bond tractions 2.6e-4 and rotations 3% off, another
        crack path)."""
        m = self.model
        far = float(np.abs(m.centroid).max()) if m.nblocks else 0.0
        if self.comm.size > 1:
            far = self.comm.allreduce(far, op=MPI.MAX)
        if far > FAR_FROM_ORIGIN * m.size and self.comm.rank == 0:
            print(f"parrbsm: warning: {self.case['source']}: blocks lie up to {far:.3g} m from the origin, "
                  f"{far / m.size:.2g} times the median block size {m.size:.3g} m: positions round at "
                  f"{np.finfo(float).eps * far:.2g} m there, noise of {np.finfo(float).eps * far / m.size:.1g} "
                  "of a block in every relative displacement; move the scene near the origin ([geometry] "
                  "origin, or the coordinates of its blocks or mesh)", file=sys.stderr, flush=True)

    def _timed(self, phase, fn):
        t0 = _time.perf_counter()
        out = fn()
        if self.timer is not None:
            self.timer.add(phase, _time.perf_counter() - t0)
        return out

    def _progress_bar(self):
        """tqdm on stderr on rank 0, only where stderr is a terminal (logs stay clean)."""
        if self.comm.rank != 0 or self.opts.quiet or not sys.stderr.isatty():
            return None
        from tqdm import tqdm
        return tqdm(total=self.nsteps, initial=self.start, unit="step", dynamic_ncols=True, leave=False,
                    file=sys.stderr,
                    bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}] {postfix}")

    def save_checkpoint(self, step):
        """Collective: the whole state between steps `step - 1` and `step` into the checkpoint:
        the states move to the ranks of their blocks' id ranges (point to point, as in a
        migration), each rank writes its part, rank 0 the master (io/checkpoint.py)."""
        if self.writer is not None:
            self.writer.flush()
        self.ctx.step, self.ctx.time = step, self.time_at(step)
        comm, model, dom = self.comm, self.model, self.dom
        states = stage_states(dom, self._stateful())
        values = combined_values(comm, states)
        bounds = (np.arange(comm.size + 1, dtype=np.int64) * model.n_global) // comm.size  # io/frames.ranges
        dest = np.searchsorted(bounds, dom.gid[:dom.n_own], side="right") - 1
        ids, bond_ids, part, _ = migrate(comm, self._store(), dom, states, dest)
        part = {name: State(blocks=s.blocks, bonds=s.bonds, pairs=s.pairs) for name, s in part.items()}
        self.checkpoints += 1
        write_checkpoint(self.ckpt_path, f"{self.run_id}-{step:010d}-{self.checkpoints}", ids, bond_ids, part, values,
                         {"step": step, "time": self.time_at(step), "dt": self.dt,
                          "dt_prev": self.dt_last, "epoch_step": self.epoch[0],
                          "epoch_time": self.epoch[1],
                          **self.timestep.state(),
                          "frame_every": self.frame_every if self.writer else 0,
                          "frame_interval": self.frame_interval if self.writer else 0.0,
                          "energy_every": self.energy_every if self.writer else 0},
                         self.case, comm, chain=self.chain)

    # -- the end -------------------------------------------------------------------------------

    def _close_interrupted(self, exc):
        if self.writer is not None:
            self.writer.close("interrupted", failure=str(exc), last_step=exc.step)
            exc.output = str(self.writer.path)

    def _close_unstable(self, exc):
        if self.writer is None:
            return
        good = self.pipeline.stage("checks").good
        if good is not None:
            own = self.dom.gid[:self.dom.n_own]
            q = gather_columns(self.comm, good[2], own, self.model.n_global)  # on the master only
            v = gather_columns(self.comm, good[3], own, self.model.n_global)
            if self.writer.is_master:
                self.writer.write_last_good(good[0], good[1], q, v)
        fracture = self._output().fracture
        if fracture is not None:  # the breaks up to the last good state (the failing step's may be the blow-up's)
            upto = good[1] if good is not None else -math.inf
            self.writer.write_breaks(break_rows(self.comm, self.model, [b for b in fracture.breaks if b[0] <= upto]))
        self.writer.close("unstable", failure=str(exc), last_good_step=good[0] if good else -1)
        exc.output = str(self.writer.path)
        exc.last_good = good is not None

    def _close_complete(self, wall):
        if self.writer is None:
            return
        output = self._output()
        ctx = self.ctx  # its time and dt are the last step's
        if not output.due(self.nsteps - 1, ctx.time, ctx.time + ctx.dt):
            output.frame(self.nsteps, self.time_at(self.nsteps))
        fracture = output.fracture
        if fracture is not None:
            self.writer.write_breaks(break_rows(self.comm, self.model, fracture.breaks))
        deepest, unresisted = self._contact_extremes()
        ts = self.timestep
        self.writer.close("complete", wall_time=wall, setup_time=self.setup_time, steps=self.nsteps,
                          dt_min=ts.low, dt_max=ts.high, dt_changes=ts.changes, dt_last=self.dt,
                          balance_error=self.pipeline.stage("checks").balance_error, max_penetration=deepest,
                          max_unresisted_overlap=unresisted)

    def _summary(self, wall, status):
        penetration, unresisted = self._contact_extremes()
        check = self.pipeline.stage("checks")
        reb = self.rebuild
        timing = timing_table(self.comm, self.timer, wall) if self.timer is not None else None
        ts = self.timestep
        return RunSummary(name=self.case["name"], steps=self.nsteps, dt=self.dt, dt_bound=ts.bound, wall=wall,
                          blocks=self.model.n_global, bonds=self.model.nbonds_global, ranks=self.comm.size,
                          balance_error=check.balance_error, output=str(self.writer.path) if self.writer else None,
                          status=status, energies=check.values, pipeline=self.pipeline,
                          migrations=reb.migrations if reb else 0, rebalances=reb.rebalances if reb else 0,
                          decomposition_time=reb.time if reb else 0.0, dt_source=ts.source,
                          dt_range=(ts.low, ts.high), dt_changes=ts.changes,
                          max_penetration=penetration, setup_time=self.setup_time, timing=timing,
                          phases=dict(self.timer.seconds) if self.timer is not None else None,
                          rebuilds=reb.count if reb else 0, rebuild_bytes=reb.received if reb else 0.0,
                          free_edges=self.model.nvertices_global - 2 * self.model.nbonds_global,
                          max_unresisted=unresisted, contacts=self.rebuild is not None)


def run_case(case, comm=None, **options):
    """Run a validated case (options: see RunOptions); returns a RunSummary (rank 0 has the full
    figures). A SIGTERM or SIGINT writes a checkpoint, closes the output and raises Interrupted."""
    return Simulation(case, comm, RunOptions(**options)).run()


def scene_pipeline(case, comm=None):
    """The pipeline a case would run with (for printing and tests), without running it."""
    sim = Simulation(case, comm, RunOptions(out=False))
    sim.pipeline.close()
    sim.lock.release()
    sim.pipeline.time_step = sim.timestep.describe()
    m = sim.model
    sim.pipeline.model_line = (f"model: built by region, rank {sim.comm.rank}: {sim.dom.n_own} own blocks and "
                               f"{sim.dom.n_local - sim.dom.n_own} around them of {m.n_global} (model/region.py"
                               f"{', their static rows travel with them: parallel/store.py' if sim.rebuild else ''})"
                               if m.gid is not None else f"model: built whole on every rank ({m.n_global} blocks)")
    return sim.pipeline
