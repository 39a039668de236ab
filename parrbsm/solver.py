"""Running a case: set-up on every rank, the time loop over the pipeline, output on rank 0."""

import math
import os
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .checks import StabilityCheck, characteristic_energy
from .domain import Domain
from .errors import CaseError, InstabilityError
from .output import ENERGY_FIELDS, ResultsWriter
from .frames import FramePlan, sorted_contacts
from .pipeline import Pipeline, build_pipeline
from .scene import build_model
from .timestep import critical_dt, impact_penetration, omega_max_bound, speed_bound

# set per process by a launcher (Open MPI's, Hydra/PMI, PMIx); SLURM_NTASKS is not one of them,
# since a serial step inside a multi-task allocation is legitimate
_LAUNCH_VARS = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE")


def world():
    """COMM_WORLD, refusing the launcher mismatch where every rank thinks it is alone."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    if comm.size == 1:
        for var in _LAUNCH_VARS:
            val = os.environ.get(var)
            if val and val.isdigit() and int(val) > 1:
                raise CaseError("mpirun", None, f"the launcher started {val} processes ({var}) but MPI "
                                "sees 1: mpi4py was launched by a different MPI's mpirun; use the mpirun of "
                                "the environment parrbsm is installed in (see README, 'Cluster MPI')")
    return comm


@dataclass
class Context:
    step: int = 0
    time: float = 0.0
    dt: float = 0.0
    first_step: int = 0
    ledger: np.ndarray = field(default_factory=lambda: np.zeros(3))   # ek, es, ek_plain (local)
    work: np.ndarray = field(default_factory=lambda: np.zeros(3))     # external, damping, supports
    failure: object = None
    stop: bool = False        # a stop signal reached some rank (set by the checks' reduction)
    penetration: float = 0.0  # deepest contact overlap so far / the smaller block's size (local)


@dataclass
class RunSummary:
    name: str
    steps: int
    dt: float
    dt_bound: float
    wall: float
    blocks: int
    bonds: int
    ranks: int
    balance_error: float
    output: object
    status: str
    energies: tuple = ()
    pipeline: object = None
    migrations: int = 0
    rebalances: int = 0
    decomposition_time: float = 0.0
    dt_source: str = ""          # what set dt: "bonds", "contacts", "velocity" or "user"
    max_penetration: float = 0.0  # deepest contact overlap / the smaller block's size, over the run

    @property
    def block_steps_per_s(self):
        return self.blocks * self.steps / self.wall if self.wall > 0 else float("nan")

    def line(self):
        out = f" -> {self.output}" if self.output else ""
        moved = f", {self.migrations} block migrations" if self.migrations else ""
        return (f"parrbsm {self.name}: {self.status}, {self.steps} steps, dt = {self.dt:.4g} s "
                f"(bound {self.dt_bound:.4g} s), wall {self.wall:.2f} s, "
                f"{self.block_steps_per_s:.3g} block-steps/s, {self.blocks} blocks, {self.bonds} bonds, "
                f"{self.ranks} rank{'s' if self.ranks > 1 else ''}, energy balance error "
                f"{self.balance_error:.2e}{moved}{out}")


def choose_dt(case, model, dom, comm, dt_override=None, unsafe=False):
    """(dt, bound, source): the automatic dt is safety * bound, the stiffness bound from the bonds
    or the contacts, or less where the a priori speed bound would move a vertex more than a
    quarter of the contact margin per step (source "velocity"); a user dt above the stiffness
    bound is refused."""
    from mpi4py import MPI

    own = dom.gid[:dom.n_own]
    local = np.array(omega_max_bound(model, own, parts=True))
    if comm.size > 1:
        glob = np.empty(3)
        comm.Allreduce(local, glob, op=MPI.MAX)
        local = glob
    w, w_bonds, w_contacts = local
    xi_c = float(model.contacts.xi.max()) if model.contacts is not None else 0.0
    bound = critical_dt(w, case["damping"]["mass"], case["damping"]["local"], xi_c)
    source = "contacts" if w_contacts > w_bonds else "bonds"
    dt = dt_override if dt_override is not None else case["time"]["dt"]
    src = case["source"]
    if dt == "auto":
        if not math.isfinite(bound):
            raise CaseError(src, "time.dt", "nothing in the scene bounds the time step (no bonds, no contacts): "
                            "give dt in seconds")
        dt = case["time"]["safety"] * bound
        if model.contacts is not None:
            frac, blk, v, delta = impact_penetration(model)
            limit = case["checks"]["penetration"]
            if frac > limit:
                raise CaseError(src, "initial_velocity", (
                    f"block {blk} reaches {v:.4g} m/s (its initial speed and fall): even its stiffest contact "
                    f"would let it overlap what it hits by about {delta:.3g} m, {frac:.2g} of its size, beyond "
                    f"[checks] penetration = {limit:g}; make the contact {(frac / limit) ** 2:.3g} times stiffer "
                    "([contact] kn or penalty, or the blocks' E), or lower the speed"))
            vmax = speed_bound(model)
            margin = model.contacts.margin if model.contacts.margin is not None else 0.2 * model.size
            if vmax > 0 and 0.25 * margin / vmax < dt:
                dt, source = 0.25 * margin / vmax, "velocity"
        return dt, bound, source
    if dt > bound and not unsafe:
        why = (f"contact stiffness ([contact] kn/ks or the blocks' E) alone limits it to "
               f"{critical_dt(w_contacts):.6g} s" if w_contacts >= w_bonds and w_contacts > 0
               else f"the bonds alone limit it to {critical_dt(w_bonds):.6g} s")
        raise CaseError(src, "time.dt", f"dt = {dt:.6g} s exceeds the stability bound {bound:.6g} s "
                        f"(2/omega_max, omega_max <= {w:.6g} rad/s; {why}); use dt <= {bound:.6g} "
                        "or \"auto\", or soften the contacts")
    return float(dt), bound, "user"


class Gatherer:
    """Collects own-block arrays onto rank 0 in global order (Gatherv, no pickling): only for the
    last good state when a run stops unstable; frames go through FramePlan, rank by rank."""

    def __init__(self, comm, dom, model):
        self.comm = comm
        self.dom = dom
        self.nb = model.nblocks
        self.bcounts = None  # the plan is made when first needed (collectively), not per rebuild

    def blocks(self, arr):
        """Collective: arr (3, n_own) -> (3, nb) on rank 0 (None elsewhere)."""
        comm, dom = self.comm, self.dom
        if comm.size > 1 and self.bcounts is None:
            self.bcounts = np.array(comm.allgather(dom.n_own))
            gids_all = comm.gather(dom.gid[:dom.n_own], root=0)
            if comm.rank == 0:
                self.block_order = np.concatenate(gids_all)
        arr = np.ascontiguousarray(arr[:, :self.dom.n_own])
        if self.comm.size == 1:
            return arr
        send = np.ascontiguousarray(arr.T)
        recv = np.empty((self.nb, 3)) if self.comm.rank == 0 else None
        self.comm.Gatherv(send, [recv, self.bcounts * 3] if recv is not None else None, root=0)
        if self.comm.rank != 0:
            return None
        out = np.empty((3, self.nb))
        out[:, self.block_order] = recv.T
        return out

class OutputStage:
    name = "output"

    def __init__(self, writer, gatherer, dom, check, frame_every, energy_every, energies):
        self.writer, self.gatherer, self.dom, self.check = writer, gatherer, dom, check
        self.frame_every, self.energy_every, self.energies = frame_every, energy_every, energies

    def describe(self):
        parts = [f"frames every {self.frame_every} steps"]
        if self.energies:
            parts.append(f"energies every {self.energy_every} steps")
        return "output: " + ", ".join(parts) + f" -> {self.writer.path.name}"

    def bind(self, pipeline):
        """Find the stages whose state goes into frames (contacts, breaking bonds)."""
        self.contacts = next((s for s in pipeline if s.name == "contacts"), None)
        self.fracture = next((s for s in pipeline if hasattr(s, "breaks")), None)

    contacts = fracture = None

    def frame(self, step, time):
        """Collective: every rank writes its output range (FramePlan) and its own contacts."""
        d, plan = self.dom, self.plan
        q, v = plan.kinematics(d.q), plan.kinematics(d.v)
        tr = plan.bond_rows(d.traction)
        intact = None
        if self.fracture is not None:
            intact = plan.bond_rows(self.fracture.intact.astype(float)).astype(np.int8)
        contacts = sorted_contacts(self.contacts.snapshot()) if self.contacts is not None else None
        self.writer.write_frame(step, time, q, v, tr, intact, contacts)

    def __call__(self, ctx):
        if self.energies and ctx.step % self.energy_every == 0 and self.writer.is_master:
            self.writer.write_energy(ctx.time, self.check.values)
        if (ctx.step + 1) % self.frame_every == 0:
            self.frame(ctx.step + 1, ctx.time + ctx.dt)


def run_case(case, comm=None, out=None, end_time=None, steps=None, dt=None, quiet=True, unsafe_dt=False,
             progress=None, checkpoint=None, checkpoint_every=None, restart=None):
    """Run a validated case; returns a RunSummary (rank 0 has the full figures).

    checkpoint: the checkpoint file (default NAME.ckpt.h5 beside the output); checkpoint_every:
    ("steps", n) or ("time", t); restart: a checkpoint to continue from (on any rank count). A
    SIGTERM or SIGINT writes a checkpoint, closes the output and raises Interrupted."""
    comm = comm or world()
    t_setup = _time.perf_counter()
    model = build_model(case)
    state = None
    if restart is not None:
        from .checkpoint import read_checkpoint
        state = read_checkpoint(restart, case)
    dom, redecomposition = _initial_domain(model, comm, state)
    dt, bound, dt_source = choose_dt(case, model, dom, comm, dt, unsafe_dt)
    if state is not None:
        dt, dt_source = float(state["scalars"]["dt"]), "checkpoint"
    tm = case["time"]
    if steps is None and end_time is None:
        steps, end_time = tm["steps"], tm["end_time"]
    nsteps = int(steps) if steps is not None else max(1, int(math.ceil(end_time / dt - 1e-9)))

    oc = case["output"]
    write = out is not False
    check = StabilityCheck(comm, dom, case["checks"]["energy_tolerance"], case["checks"]["growth_factor"],
                           floor=1e-9 * characteristic_energy(model))
    extra = [check]
    writer = None
    if write:
        path = Path(out) if out else Path(oc["file"] or f"{case['name']}.h5")
        if oc["every"]:
            every = oc["every"]
        elif oc["interval"]:
            every = max(1, int(round(oc["interval"] / dt)))
        else:
            every = max(1, nsteps // 100)
        energy_every = oc["energy_every"] or max(1, nsteps // 2000)
        meta = {"case_text": case["text"], "case_name": case["name"], "dt": dt, "dt_bound": bound,
                "steps_planned": nsteps, "thickness": case["model"]["thickness"]}
        writer = ResultsWriter(path, model, oc, comm, comm.size, meta)
        if state is not None:  # the frames before the restart come from the interrupted run's output
            writer.adopt(int(state["scalars"]["step"]), float(state["scalars"]["time"]), dt)
        gatherer = Gatherer(comm, dom, model)
        output = OutputStage(writer, gatherer, dom, check, every, energy_every, oc["energies"])
        output.plan = FramePlan(comm, dom, model)
        extra.append(output)
    pipeline = build_pipeline(model, dom, comm, extra, dt)
    check.bind(pipeline)
    if writer is not None:
        output.bind(pipeline)
    ctx = Context(dt=dt)
    start = 0
    if state is not None:
        from .checkpoint import restore_stages
        restore_stages(state, model, dom, list(pipeline), ctx, check, comm)
        start = int(state["scalars"]["step"])
        if start > nsteps:
            raise CaseError("command line", "--restart", f"the checkpoint is at step {start}, past the run's "
                            f"{nsteps} steps: give a later --end-time or more --steps")
    ckpt_path = Path(checkpoint) if checkpoint else (
        (Path(out) if out else Path(oc["file"] or f"{case['name']}.h5")).with_suffix(".ckpt.h5"))
    ckpt_every = None
    if checkpoint_every is not None:
        kind, value = checkpoint_every
        ckpt_every = int(value) if kind == "steps" else max(1, int(round(value / dt)))

    def rebuild_domain(new):
        """The pipeline of a new decomposition; the checks and output follow the new domain."""
        check.dom = new
        pipe = build_pipeline(model, new, comm, extra, dt)
        check.bind(pipe)
        if writer is not None:
            output.dom = new
            output.gatherer = Gatherer(comm, new, model)
            output.plan = FramePlan(comm, new, model)
            output.bind(pipe)
        return pipe

    if writer is not None and state is None:
        output.frame(0, 0.0)
    bar = None
    if comm.rank == 0 and not quiet:
        from tqdm import tqdm
        bar = tqdm(total=nsteps, initial=start, unit="step", dynamic_ncols=True, leave=False,
                   bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}] {postfix}")
    stages = list(pipeline)
    contact = next((st for st in stages if st.name == "contacts"), None)
    wall0 = _time.perf_counter()
    last_tick = wall0
    status = "complete"
    stop = _StopSignals()
    check.stop_requested = stop.received

    def save_checkpoint(step):
        from .checkpoint import gather_state, write_checkpoint
        if writer is not None:
            writer.flush()
        ctx.step, ctx.time = step, step * dt
        write_checkpoint(ckpt_path, gather_state(comm, model, dom, stages, ctx, check), case, comm, comm.size)

    try:
        for n in range(start, nsteps):
            ctx.step = n
            ctx.time = n * dt
            ctx.ledger[:] = 0.0
            if redecomposition is not None and redecomposition.due(dom, contact, ctx):
                pipeline.close()
                dom, stages = redecomposition.rebuild(dom, stages, lambda d: list(rebuild_domain(d)))
                pipeline = Pipeline(stages)
                contact = next(st for st in stages if st.name == "contacts")
                check.good = (n, ctx.time, dom.q[:, :dom.n_own].copy(), dom.v[:, :dom.n_own].copy())
            for stage in stages:
                stage(ctx)
            if ctx.failure is not None:
                raise InstabilityError(ctx.failure[0], step=n, blocks=ctx.failure[1])
            if ctx.stop:  # every rank has seen the signal (the checks' reduction carries it)
                save_checkpoint(n + 1)
                raise Interrupted(stop.name, n + 1, str(ckpt_path))
            if ckpt_every and (n + 1) % ckpt_every == 0 and n + 1 < nsteps:
                save_checkpoint(n + 1)
            if bar is not None and (n & 63) == 0:
                now = _time.perf_counter()
                if now - last_tick > 0.2:
                    bar.n = n + 1
                    bar.set_postfix_str(f"t = {ctx.time + dt:.4g} s")
                    last_tick = now
        ctx.step = nsteps
    except Interrupted as exc:
        if writer is not None:
            writer.close("interrupted", failure=str(exc), last_step=exc.step)
            exc.output = str(writer.path)
        if bar is not None:
            bar.close()
        raise
    except InstabilityError as exc:
        status = "unstable"
        if writer is not None:
            good = check.good
            if good is not None:
                q = output.gatherer.blocks(good[2])  # once, on the way out: rank 0 keeps it
                v = output.gatherer.blocks(good[3])
                if writer.is_master:
                    writer.write_last_good(good[0], good[1], q, v)
            writer.close("unstable", failure=str(exc), last_good_step=good[0] if good else -1)
            exc.output = str(writer.path)
        if bar is not None:
            bar.close()
        raise
    finally:
        stop.restore()
        pipeline.close()
        if bar is not None and status == "complete":
            bar.n = nsteps
            bar.close()
    wall = _time.perf_counter() - wall0
    penetration = ctx.penetration
    if comm.size > 1:
        from mpi4py import MPI
        penetration = comm.allreduce(penetration, op=MPI.MAX)
    if writer is not None:
        if (nsteps % output.frame_every) != 0:
            output.frame(nsteps, nsteps * dt)
        if output.fracture is not None:
            breaks = output.fracture.breaks
            if comm.size > 1:
                breaks = [b for part in comm.allgather(breaks) for b in part]
            if writer.is_master:
                writer.write_breaks(sorted(breaks), model)
        writer.close("complete", wall_time=wall, setup_time=wall0 - t_setup, steps=nsteps,
                     balance_error=check.max_error)
    return RunSummary(name=case["name"], steps=nsteps, dt=dt, dt_bound=bound, wall=wall, blocks=model.nblocks,
                      bonds=model.bonds.count, ranks=comm.size, balance_error=check.max_error,
                      output=str(writer.path) if writer else None, status=status,
                      energies=check.values, pipeline=pipeline,
                      migrations=redecomposition.migrations if redecomposition else 0,
                      rebalances=redecomposition.rebalances if redecomposition else 0,
                      decomposition_time=redecomposition.time if redecomposition else 0.0,
                      dt_source=dt_source, max_penetration=penetration)


class Interrupted(Exception):
    """SIGTERM or SIGINT: the run wrote a checkpoint and closed its output."""

    def __init__(self, signame, step, checkpoint):
        self.signame, self.step, self.checkpoint, self.output = signame, step, checkpoint, None
        super().__init__(f"{signame} at step {step}: checkpoint written to {checkpoint}; continue with "
                         f"--restart {checkpoint}")


class _StopSignals:
    """SIGTERM and SIGINT (what batch systems send at the wall-time limit) set a flag that the
    checks reduce over all ranks each step, so that every rank stops after the same step."""

    def __init__(self):
        import signal
        self.name = None
        self.saved = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                self.saved[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: leave the signals alone
                pass

    def _handle(self, signum, frame):
        import signal
        self.name = signal.Signals(signum).name

    def received(self):
        return self.name is not None

    def restore(self):
        import signal
        for sig, old in self.saved.items():
            signal.signal(sig, old)


def _initial_domain(model, comm, state):
    """The domain to start from: the model's partition, or at a restart the checkpoint's
    kinematics partitioned for this rank count (and its contact pairs)."""
    redecomposition = None
    if model.contacts is not None and comm.size > 1:
        from .decomposition import Redecomposition
        redecomposition = Redecomposition(model, comm)
    if state is None:
        return Domain(model, comm.rank, comm.size), redecomposition
    q, v = state["q"], state["v"]
    if redecomposition is None:
        return Domain(model, comm.rank, comm.size, state=(q, v)), None
    from .checkpoint import pairs_of
    owner = redecomposition.decompose(q)
    redecomposition.owner = owner
    dom = Domain(model, comm.rank, comm.size, owner=owner, state=(q, v), pairs=pairs_of(state, model))
    return dom, redecomposition


def scene_pipeline(case, comm=None, with_output=False):
    """The pipeline a case would run with (for printing and tests), without running it."""
    comm = comm or world()
    model = build_model(case)
    dom = Domain(model, comm.rank, comm.size)
    check = StabilityCheck(comm, dom, case["checks"]["energy_tolerance"], case["checks"]["growth_factor"])
    pipe = build_pipeline(model, dom, comm, [check])
    pipe.close()
    return pipe
