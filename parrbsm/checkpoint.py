"""Checkpoints: the whole state of a run between two steps, in one HDF5 file, and the restart
from it on any number of ranks.

The state is gathered to global order (the same Allgatherv of numpy buffers the
re-decomposition uses): kinematics q, v; per-block stage state (the trapezoidal work's previous
forces, the supports' previous reactions); bond damage (broken Gauss points, slip) and the breaks
so far; the contact pairs (global keys), their histories (edge, anchor, forces per vertex slot),
the reference positions of the last broad phase and the rebuild count; the work ledgers and the
stability check's running values; step, time and dt. There is no random state: nothing in the
time loop draws random numbers (Voronoi seeds are in the case). The partition is not stored:
it is derived at load for the new rank count, and results do not depend on it.

Rank 0 writes NAME.part and renames it over NAME when whole, so the previous checkpoint is
there until the new one is complete. A restart builds the model from its case file, which must be
the case the checkpoint was written by (the case text stored in the checkpoint is compared).
"""

import os
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .decomposition import allgather_columns, gather_global
from .errors import CaseError


def gather_state(comm, model, dom, stages, ctx, check):
    """The global state on every rank (a dict of numpy arrays and scalars)."""
    q, v, per_block, bonds, history = gather_global(comm, model, dom, stages)
    state = {"q": q, "v": v, "block_state": {f"{name}.{attr}": x for (name, attr), x in per_block.items()}}
    work = np.array(ctx.work, dtype=float)
    total = np.empty(3)
    comm.Allreduce(work, total)
    state["work"] = total
    state["check"] = np.array([np.nan if check.e0 is None else check.e0, check.scale, check.supplied,
                               check.max_error])
    if bonds is not None:
        frac = next(st for st in stages if hasattr(st, "broken"))
        breaks = sorted(b for part in comm.allgather(frac.breaks) for b in part)
        state["bonds"] = {"broken": bonds[0], "slip": bonds[1], "breaks": np.array(breaks, dtype=float).reshape(-1, 4)}
    if history is not None:
        contact = next(st for st in stages if st.name == "contacts")
        keys, starts, edge, anchor, fn, fs = history
        state["contacts"] = {
            "keys": keys, "nslot": np.diff(np.concatenate([starts, [edge.size]])), "edge": edge, "anchor": anchor,
            "normal_force": fn, "shear_force": fs,
            "qref": allgather_columns(comm, contact.qref[:, :dom.n_own], dom.gid[:dom.n_own], model.nblocks),
            "flags": _max_over_ranks(comm, [contact.rebuilds, int(contact.need_rebuild), int(contact.rebuild_next)])}
    state["scalars"] = {"step": ctx.step, "time": ctx.time, "dt": ctx.dt}
    return state


def _max_over_ranks(comm, values):
    from mpi4py import MPI
    local = np.array(values, np.int64)
    out = np.empty_like(local)
    comm.Allreduce(local, out, op=MPI.MAX)
    return out


def write_checkpoint(path, state, case, comm, nranks):
    """Rank 0 writes PATH.part and renames it over PATH (the previous one stays until then)."""
    if comm.rank != 0:
        return
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(path.name + ".part")
    with h5py.File(part, "w") as h5:
        h5.attrs.update({"parrbsm_checkpoint": 1, "version": __version__, "case_text": case["text"],
                         "case_name": case["name"], "ranks": nranks, **state["scalars"]})
        for k in ("q", "v", "work", "check"):
            h5[k] = state[k]
        g = h5.create_group("block_state")
        for k, v in state["block_state"].items():
            g[k] = v
        for grp in ("bonds", "contacts"):
            if grp in state:
                g = h5.create_group(grp)
                for k, v in state[grp].items():
                    g[k] = v
        h5.flush()
        os.fsync(h5.id.get_vfd_handle())
    os.replace(part, path)


def read_checkpoint(path, case):
    """The state of a checkpoint file, checked against the case it restarts."""
    path = Path(path)
    if not path.exists():
        raise CaseError("command line", "--restart", f"no checkpoint {path}")
    try:
        with h5py.File(path, "r") as h5:
            if not h5.attrs.get("parrbsm_checkpoint"):
                raise CaseError("command line", "--restart", f"{path} is not a parrbsm checkpoint")
            text = h5.attrs["case_text"]
            text = text.decode() if isinstance(text, bytes) else text
            if text != case["text"]:
                raise CaseError("command line", "--restart", f"{path} was written by a different case "
                                f"({h5.attrs['case_name']}); restart it with the case file it ran")
            state = {k: h5[k][()] for k in ("q", "v", "work", "check")}
            state["block_state"] = {k: h5["block_state"][k][()] for k in h5["block_state"]}
            for grp in ("bonds", "contacts"):
                if grp in h5:
                    state[grp] = {k: h5[grp][k][()] for k in h5[grp]}
            state["scalars"] = {k: h5.attrs[k] for k in ("step", "time", "dt")}
            state["ranks"] = int(h5.attrs["ranks"])
    except OSError as exc:
        raise CaseError("command line", "--restart", f"cannot read {path}: {exc}") from None
    return state


def pairs_of(state, model):
    """The global contact pair list (lo, hi) of a checkpoint."""
    keys = state["contacts"]["keys"]
    return keys // model.nblocks, keys % model.nblocks


def restore_stages(state, model, dom, stages, ctx, check, comm):
    """Put a checkpoint's state into freshly built stages of the domain dom."""
    own = dom.gid[:dom.n_own]
    for st in stages:
        for attr in getattr(st, "block_state", ()):
            getattr(st, attr)[:] = state["block_state"][f"{st.name}.{attr}"][:, own]
        if hasattr(st, "broken") and "bonds" in state:
            b = state["bonds"]
            st.broken[:] = b["broken"][dom.bond_gid]
            st.slip[:] = b["slip"][dom.bond_gid]
            # the breaks so far live on rank 0 (they are sorted and written at the end)
            st.breaks = [(float(t), int(k), int(g), int(m)) for t, k, g, m in b["breaks"]] if comm.rank == 0 else []
        if st.name == "contacts":
            c = state["contacts"]
            if model.bonds.count:
                if st.distributed:  # the first decomposition left them out (its pairs came with it)
                    st.set_corner_pairs(model)
                if "bonds" in state:  # bonds retired so far no longer keep their blocks apart
                    intact = state["bonds"]["broken"][:, 0] < 2
                    st.set_bonded(model.bonds.a[intact], model.bonds.b[intact])
            starts = np.concatenate([[0], np.cumsum(c["nslot"])])[:-1]
            history = (c["keys"], starts, c["edge"], c["anchor"], c["normal_force"], c["shear_force"])
            rebuilds, need, nxt = (int(x) for x in c["flags"])
            if st.distributed:
                st.install(history, rebuilds)
            else:
                st.restore_pairs(c["keys"], history, rebuilds)
            st.qref = np.ascontiguousarray(c["qref"][:, dom.gid])
            st.need_rebuild, st.rebuild_next = bool(need), bool(nxt)
    # the work ledgers are per-rank sums: the whole total goes to rank 0
    ctx.work[:] = state["work"] if comm.rank == 0 else 0.0
    e0, scale, supplied, max_error = state["check"]
    check.e0 = None if np.isnan(e0) else float(e0)
    check.scale, check.supplied, check.max_error = float(scale), float(supplied), float(max_error)
