"""Run output: a master HDF5 file (h5py) with an XDMF file beside it for ParaView, and one part
file per rank in NAME.h5.parts/RUN/ (each rank writes a fixed range of block and bond ids; the
master's frame datasets are HDF5 virtual datasets over the parts, so they read as one array).

Parts and master are written under *.part and renamed when the run ends, so a killed run never
leaves a file that looks whole. Layout of the master (nf frames, nb blocks, ni interfaces):
  /attrs                          case text, version, ranks, dt, dt bound, status
  /mesh/vertices0, offsets, connectivity    reference polygons (XDMF mixed topology)
  /blocks/centroid0, mass, material, id, support (3, nb): per DOF -1 or its support group
  /groups/offset, blocks          the block ids of each named group of the mesh or generator
                  (group k: blocks[offset[k]:offset[k+1]], names in the JSON attribute "names")
  /frames/time, step              (nf,)
  /frames/position (nf, nb, 2), rotation (nf, nb), velocity (nf, nb, 3)  [vx, vy, omega]
  /frames/rank (nf, nb)           the rank that owned each block at that frame
  /frames/vertices (nf, nv, 2)    current polygon vertices (for ParaView)
  /interfaces/blocks (ni, 2), midpoint, normal (unit, out of the first block), length,
                  thickness (attribute-like scalar): a traction (sigma_n, tau) acts on the first
                  block as +w (sigma_n n + tau t), w = thickness L / 2 per Gauss point, t = (-n_y, n_x)
                  turned with the blocks; sigma_n > 0 is tension (opening)
  /frames/traction (nf, ni, 2, 2) [Gauss point, (sigma_n, tau)], /frames/intact (nf, ni)
  /frames/damage (nf, ni, 2)      damage D of each Gauss point (fracture scenes: brittle 0 or 1)
  /frames/block_damage (nf, nb)   the largest mean damage of each block's interfaces (cell data)
  /frames/block_stress (nf, nb, 3) [xx, yy, xy], principal_stress (nf, nb, 2) [sigma_1 >= sigma_2]:
                  each block's average stress from the forces on its boundary (physics/block_stress.py)
  /energy/time, kinetic, spring, external_work, damping_work, boundary_work, friction_work (contacts:
                  friction, dashpots, booked spring jumps), fracture_work (broken bonds), step_work
                  (the energy changes of dt moved, run/dt.py), balance_error
  /supports/time, force (n, ng, 2), moment (n, ng)   the reaction R^n of each support group
                  ([[fixed]] then [[prescribed_velocity]], names in the JSON attribute "names") at every
                  energy row: the force the support applies to its blocks, moment about the origin
  /contacts/offset (nf+1), blocks, point, normal, normal_force, shear_force   (contact scenes)
  /fracture/time, bond, gauss_point, mode (1 tension, 2 shear), point         (fracture scenes)
  /last_good                      state saved when an instability stopped the run
Block velocities in a frame are the leapfrog velocities v^{n-1/2} of that frame's step; tractions
are those of the last force evaluation before the frame.
"""

import json
import os
import sys
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..errors import OutputError
from .frames import block_ranges, bond_ranges, contact_order
from .paths import companion, ensure_space, write_failure
from .results import break_columns
from .xdmf import xdmf_text

ENERGY_FIELDS = ("kinetic", "spring", "external_work", "damping_work", "boundary_work", "friction_work",
                 "fracture_work", "step_work", "balance_error")


def current_vertices(model, q, lo=0, hi=None):
    """Vertex positions of blocks lo..hi for their kinematics q (3 or 6, hi - lo):
    x = x_c + R(theta)(X - X_c0), or x_c + R(theta)(I + E)(X - X_c0) for linear elements."""
    hi = model.nblocks if hi is None else hi
    v0, v1 = model.offsets[lo], model.offsets[hi]
    owner = np.repeat(np.arange(hi - lo), np.diff(model.offsets[lo:hi + 1]))
    rel = model.vertices[v0:v1] - model.centroid[lo:hi][owner]
    if q.shape[0] == 6:
        exx, eyy, g = q[3, owner], q[4, owner], 0.5 * q[5, owner]
        rel = np.stack([rel[:, 0] + exx * rel[:, 0] + g * rel[:, 1], rel[:, 1] + g * rel[:, 0] + eyy * rel[:, 1]],
                       axis=1)
    c, s = np.cos(q[2, owner]), np.sin(q[2, owner])
    return np.stack([q[0, owner] + c * rel[:, 0] - s * rel[:, 1],
                     q[1, owner] + s * rel[:, 0] + c * rel[:, 1]], axis=1)


class IgnoredWriteErrors:
    """h5py reports some failed writes (a full disk, a quota) only as "Exception ignored" at object
    deallocation, one per object, thousands in all: while a writer is open this hook keeps the
    first for the writer to raise at its next check, and drops the rest."""

    def __init__(self):
        self.first, self.previous, self.previous_print = None, sys.unraisablehook, sys.excepthook
        sys.unraisablehook, sys.excepthook = self, self._printed

    def __call__(self, u):
        if isinstance(u.exc_value, (OSError, RuntimeError)) and "h5py" in f"{u.object} {u.err_msg}":
            self.first = self.first or u.exc_value
            return
        self.previous(u)

    def _printed(self, kind, value, tb):
        # Cython prints the same failure once more, in full, through sys.excepthook
        import traceback
        if isinstance(value, (OSError, RuntimeError)) and any("h5py" in f.filename for f in traceback.extract_tb(tb)):
            self.first = self.first or value
            return
        self.previous_print(kind, value, tb)

    def restore(self):
        if sys.unraisablehook is self:
            sys.unraisablehook, sys.excepthook = self.previous, self.previous_print


class ResultsWriter:
    """Every rank writes its output range (frames.py) to NAME.h5.parts/RUN/rank-RRRR.h5 (RUN: this
    run's id, meta["run_id"]); rank 0 writes the master NAME.h5 at the end: the static data,
    energies, breaks, the frames as virtual datasets over the parts and the contacts of every rank
    merged in a canonical order.

    A result set is replaced as a whole or not at all: the new parts live in a folder of their own,
    the master is written as NAME.h5.part and renamed over the old one (the one atomic step: the old
    master reads its own parts until then), and only after that are the replaced result's parts
    deleted. A killed or failed run leaves its folder (files still ending in .part) beside the
    result, never overwritten: readable with h5py up to its last flush (a checkpoint flushes)."""

    def __init__(self, path, model, settings, comm, ranks, meta):
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")  # the master, until it is whole
        self.parts_root = self.path.with_name(self.path.name + ".parts")
        self.parts = self.parts_root / str(meta["run_id"])
        self.model, self.settings, self.comm, self.meta = model, settings, comm, dict(meta)
        self.is_master = comm.rank == 0
        self.frames = 0
        self._energy = []
        self._frames, self._contacts, self._pending_bytes = [], [], 0
        self._breaks, self._last_good = None, None
        r, size = comm.rank, comm.size
        nb, ni = model.n_global, model.nbonds_global
        self.bb, self.ib = block_ranges(model, size), bond_ranges(model, size)
        self.blo, self.bhi = int(self.bb[r]), int(self.bb[r + 1])
        self.ilo, self.ihi = int(self.ib[r]), int(self.ib[r + 1])
        if model.gid is None:
            self.vb = model.offsets[self.bb]
            self.rlo, self.rhi = self.blo, self.bhi  # the model's rows of the range
        else:  # a region's model (model/region.py): its own blocks are the range
            self.vb = model.scene["vertex_bounds"]
            self.rlo, self.rhi = (int(x) for x in np.searchsorted(model.gid, [self.blo, self.bhi]))
        self.vlo, self.vhi = int(self.vb[r]), int(self.vb[r + 1])
        self.mine = self.parts / f"rank-{r:04d}.h5"
        self.mine_part = self.mine.with_name(self.mine.name + ".part")
        # where a region's set-up model is memory-mapped from (model/on_disk.py; unlinked at once)
        self.model_folder = self.parts / f"model-rank-{r:04d}"
        self.ignored = IgnoredWriteErrors()
        if self.is_master:
            self.parts.mkdir(parents=True)  # a new run id: never an earlier run's folder
        comm.Barrier()
        h5 = self.h5 = h5py.File(self.mine_part, "w")
        h5.attrs.update({"rank": r, "ranks": size, "blocks": [self.blo, self.bhi], "bonds": [self.ilo, self.ihi],
                         "vertices": [self.vlo, self.vhi],
                         "chain": str(meta["chain"]), "run_id": str(meta["run_id"]),
                         "frame_every": int(meta.get("frame_every", 0)),
                         "frame_interval": float(meta.get("frame_interval", 0.0))})
        fr = h5.create_group("frames")
        fr.create_dataset("time", (0,), maxshape=(None,), dtype="f8", chunks=(256,))
        fr.create_dataset("step", (0,), maxshape=(None,), dtype="i8", chunks=(256,))
        n, nv, nib = self.bhi - self.blo, self.vhi - self.vlo, self.ihi - self.ilo

        def series(name, shape, dtype="f8"):
            if 0 in shape:  # an empty output range (more ranks than blocks or bonds): nothing to write
                return
            ch = max(1, min(64, 2 ** 20 // max(int(np.prod(shape)), 1)))
            fr.create_dataset(name, (0,) + shape, maxshape=(None,) + shape, dtype=dtype,
                              chunks=(ch,) + tuple(max(1, x) for x in shape))

        if settings["blocks"]:
            series("position", (n, 2))
            series("rotation", (n,))
            series("velocity", (n, 3))
            series("rank", (n,), "i2")
            if model.element is not None:
                series("strain", (n, 3))
        if settings["vertices"]:
            series("vertices", (nv, 2))
        if settings["interfaces"] and ni:
            series("traction", (nib, 2, 2))
            series("intact", (nib,), "i1")
            if model.strength is not None:
                series("damage", (nib, 2))
        if settings["energies"] and self.is_master:
            e = h5.create_group("energy")
            for k in ("time",) + ENERGY_FIELDS:
                e.create_dataset(k, (0,), maxshape=(None,), dtype="f8", chunks=(1024,))
            ns = len(model.support_names)
            if ns:
                sg = h5.create_group("supports")
                sg.attrs["names"] = json.dumps(model.support_names)
                sg.create_dataset("time", (0,), maxshape=(None,), dtype="f8", chunks=(1024,))
                sg.create_dataset("force", (0, ns, 2), maxshape=(None, ns, 2), dtype="f8", chunks=(1024, ns, 2))
                sg.create_dataset("moment", (0, ns), maxshape=(None, ns), dtype="f8", chunks=(1024, ns))
        if model.gid is not None:  # no rank has the whole scene: each writes its range's
            _static_part(h5.create_group("static"), model, self.rlo, self.rhi, self.vlo, self.ilo, self.ihi)
        h5.flush()  # a run killed before its first checkpoint leaves a file that says whose it is

    def write_frame(self, step, time, q, v, traction, intact=None, contacts=None, rank=None, damage=None):
        """This rank's range: q, v (3, range) and traction (bond range, 2, 2), intact (bond
        range,), damage (bond range, 2) where bonds break; contacts (blocks, point, normal, fn, fs) of this rank's pairs. Frames are
        buffered and appended in batches: one HDF5 resize per dataset and frame cost ~2 ms."""
        fr = self.h5["frames"]
        row = {"time": time, "step": step}
        if self.settings["blocks"]:
            row.update(position=q[:2].T.copy(), rotation=q[2].copy(), velocity=v[:3].T.copy(),
                       rank=rank.astype(np.int16) if rank is not None else np.zeros(q.shape[1], np.int16))
            if q.shape[0] == 6:
                row["strain"] = q[3:].T.copy()
        if self.settings["vertices"]:
            row["vertices"] = current_vertices(self.model, q, self.rlo, self.rhi)
        if "traction" in fr:
            row["traction"] = np.array(traction)
            row["intact"] = intact.copy() if intact is not None else np.full(traction.shape[0], 2, np.int8)
            if "damage" in fr:
                row["damage"] = np.array(damage)
        self._frames.append(row)
        self._pending_bytes += sum(np.asarray(x).nbytes for x in row.values())
        if contacts is not None:
            self._contacts.append([np.array(a) for a in contacts])
            self._pending_bytes += sum(a.nbytes for a in self._contacts[-1])
        self.frames += 1
        if len(self._frames) >= 256 or self._pending_bytes >= 2 ** 24:
            self._flush_frames()

    def _checked(self):
        """Flush this rank's part; a write that failed (raised, or only reported at deallocation)
        becomes one OutputError naming the file. Checked before the flush too: HDF5 can crash
        flushing a file whose writes failed."""
        if self.ignored.first is None:
            try:
                self.h5.flush()
            except OSError as exc:
                raise OutputError(self.mine_part, write_failure(exc)) from None
        if self.ignored.first is not None:
            raise OutputError(self.mine_part, write_failure(self.ignored.first))

    def _flush_frames(self):
        if not self._frames:
            return
        ensure_space(self.mine_part, int(1.1 * self._pending_bytes))
        fr = self.h5["frames"]
        for name in self._frames[0]:
            if name not in fr:  # "time" and "step" always are; a series of an empty range is not
                continue
            rows = np.asarray([f[name] for f in self._frames])
            n = fr[name].shape[0]
            fr[name].resize(n + len(rows), axis=0)
            fr[name][n:] = rows
        if self._contacts:
            self._append_contacts(self._contacts)
        self._frames, self._contacts, self._pending_bytes = [], [], 0
        self._checked()

    def _append_contacts(self, frames):
        c = self.h5.require_group("contacts")
        if "offset" not in c:
            c.create_dataset("offset", data=np.zeros(1, np.int64), maxshape=(None,), chunks=(1024,))
            for name, width, dt in (("blocks", 2, "i8"), ("point", 2, "f8"), ("normal", 2, "f8"),
                                    ("normal_force", 0, "f8"), ("shear_force", 0, "f8")):
                shape, maxshape = ((0, width), (None, width)) if width else ((0,), (None,))
                c.create_dataset(name, shape, maxshape=maxshape, dtype=dt, chunks=(4096,) + shape[1:])
        n0 = c["offset"][-1]
        counts = np.array([len(f[3]) for f in frames], np.int64)
        for col, name in enumerate(("blocks", "point", "normal", "normal_force", "shear_force")):
            arr = np.concatenate([f[col] for f in frames])
            c[name].resize(n0 + len(arr), axis=0)
            c[name][n0:] = arr
        off = c["offset"]
        k = off.shape[0]
        off.resize(k + len(counts), axis=0)
        off[k:] = n0 + np.cumsum(counts)

    def adopt(self, step, time, dt):
        """A restart at `step`: take over every frame of the chain up to it, and the energy rows
        before it, from the master and the parts folders the chain's earlier runs left here
        (io/adopt.py). Returns (frames adopted, steps of the schedule no source held, folders
        that could not be read)."""
        from .adopt import adopt_frames
        adopted, missing, unreadable = adopt_frames(self, step, time, dt)
        self.meta.update(adopted_frames=adopted, missing_frames=len(missing))
        self.h5.flush()
        return adopted, missing, unreadable

    def flush(self):
        """Everything so far onto disk (at checkpoints)."""
        if self.h5 is not None:
            self._flush_frames()
            if "energy" in self.h5:
                self._flush_energy()
            self.h5.flush()
            os.fsync(self.h5.id.get_vfd_handle())  # a restart from this checkpoint finds these frames

    def write_breaks(self, rows):
        """Bond failures (break_rows: on the master, every rank's): written into the master at close."""
        self._breaks = rows

    def write_energy(self, time, values, reactions=None):
        """One row of the energy terms at t^n, and the support groups' reactions R^n (groups, 3)."""
        self._energy.append((time,) + tuple(values) + (tuple(np.ravel(reactions)) if reactions is not None else ()))
        if len(self._energy) >= 4096:
            self._flush_energy()

    def _flush_energy(self):
        if not self._energy:
            return
        rows = np.asarray(self._energy)
        ensure_space(self.mine_part, int(1.1 * rows.nbytes))
        e = self.h5["energy"]
        n = e["time"].shape[0]
        for col, k in enumerate(("time",) + ENERGY_FIELDS):
            e[k].resize(n + len(rows), axis=0)
            e[k][n:] = rows[:, col]
        if "supports" in self.h5:
            sg, ns = self.h5["supports"], len(self.model.support_names)
            m = sg["time"].shape[0]  # its own count: a restart's older sources may have had none
            r = rows[:, 1 + len(ENERGY_FIELDS):].reshape(len(rows), ns, 3)
            for name, part in (("time", rows[:, 0]), ("force", r[:, :, :2]), ("moment", r[:, :, 2])):
                sg[name].resize(m + len(rows), axis=0)
                sg[name][m:] = part
        self._energy = []
        self._checked()

    def write_last_good(self, step, time, q, v):
        """The last checked state (rank 0, global order): into the master at close."""
        self._last_good = (step, time, q, v)

    def close(self, status, **attrs):
        """Collective: every rank closes and renames its part, then rank 0 writes the master."""
        if self.h5 is None:
            return
        self._flush_frames()
        if "energy" in self.h5:
            self._flush_energy()
        nf = self.h5["frames/time"].shape[0]
        self._checked()
        self.h5.close()
        self.h5 = None
        self.ignored.restore()
        os.replace(self.mine_part, self.mine)
        self.comm.Barrier()
        if self.model.gid is not None and _writes_stresses(self.settings, self.model, nf):
            self._region_stresses(nf)  # each rank its range's, from the parts
            self.comm.Barrier()
        if self.model.gid is not None and nf and _writes_damage(self.settings, self.model):
            self._region_damage(nf)
            self.comm.Barrier()
        if self.is_master:
            try:
                self._write_master(nf, status, attrs)
            except OSError as exc:
                self.part.unlink(missing_ok=True)
                raise OutputError(self.path, write_failure(exc)) from None
        self.comm.Barrier()

    def _region_stresses(self, nf):
        """The block stresses of this rank's range, for a scene built by region (no rank can
        compute all of them): from the closed parts, the positions of its own blocks and their
        bond partners and the tractions of every bond of its own blocks, frame by frame in
        batches; the same sums in the same order as the master's _block_stress, so the same bits
        (and for linear elements their strains, and element_stress from them). Written to
        stress-rank-RRRR.h5 in the parts folder, which the master views."""
        from ..physics.block_stress import block_stress, element_stress, principal_stresses
        m, size = self.model, self.comm.size
        owner = np.searchsorted(self.bb, m.gid, side="right") - 1
        bowner = np.searchsorted(self.ib, m.bonds.gid, side="right") - 1
        contacts = m.contacts is not None  # loose blocks: the ranks send their contacts (_range_contacts)
        n = self.rhi - self.rlo

        def fill(out, files):
            ds = out.create_dataset("block_stress", (nf, n, 3), dtype="f8")
            dp = out.create_dataset("principal_stress", (nf, n, 2), dtype="f8")
            linear = m.element is not None
            de = out.create_dataset("element_stress", (nf, n, 3), dtype="f8") if linear else None
            times = files[self.comm.rank]["frames/time"][()]
            batch = max(1, min(nf, 2 ** 22 // max(1, (48 if linear else 24) * len(m.gid))))
            for f0 in range(0, nf, batch):
                f1 = min(nf, f0 + batch)
                q = np.zeros((6 if linear else 3, len(m.gid), f1 - f0))
                tr = np.zeros((m.bonds.count, 2, 2, f1 - f0))
                for s, h in files.items():
                    rows = np.flatnonzero(owner == s)
                    if rows.size:
                        idx = m.gid[rows] - self.bb[s]
                        pos, rot = _columns(h["frames/position"], f0, f1, idx), _columns(h["frames/rotation"], f0, f1, idx)
                        q[0, rows], q[1, rows], q[2, rows] = pos[..., 0].T, pos[..., 1].T, rot.T
                        if linear:
                            q[3:, rows] = np.moveaxis(_columns(h["frames/strain"], f0, f1, idx), 0, -1).transpose(1, 0, 2)
                    rows = np.flatnonzero(bowner == s)
                    if rows.size:
                        idx = m.bonds.gid[rows] - self.ib[s]
                        tr[rows] = np.moveaxis(_columns(h["frames/traction"], f0, f1, idx), 0, -1)
                for k in range(f1 - f0):
                    scale = np.array([m.functions[j](float(times[f0 + k])) for j in m.loads.function], dtype=float)
                    qk = np.ascontiguousarray(q[:, :, k])
                    c = self._range_contacts(files, f0 + k) if contacts else None
                    st = block_stress(m, qk, np.ascontiguousarray(tr[..., k]), c, scale)[self.rlo:self.rhi]
                    ds[f0 + k] = st
                    dp[f0 + k] = principal_stresses(st)
                    if linear:
                        de[f0 + k] = element_stress(m, qk)[self.rlo:self.rhi]

        self._range_file("stress", np.unique(np.concatenate([owner, bowner, [self.comm.rank]])), fill)

    def _region_damage(self, nf):
        """/frames/block_damage of this rank's range, for a scene built by region: the largest mean
        damage of each own block's bonds (all of them are in its set-up model), from the parts
        that hold those bonds' frames, in batches of frames (a maximum, so the whole scene's bits).
        Written to damage-rank-RRRR.h5 in the parts folder, which the master views."""
        m = self.model
        own = m.share_rows(self.comm.rank)
        bowner = np.searchsorted(self.ib, m.bonds.gid, side="right") - 1
        batch = max(1, min(nf, 2 ** 22 // max(1, 16 * m.bonds.count)))

        def fill(out, files):
            ds = out.create_dataset("block_damage", (nf, own.size), dtype="f8")
            for f0 in range(0, nf, batch):
                f1 = min(nf, f0 + batch)
                d = np.zeros((m.bonds.count, f1 - f0))
                for s, h in files.items():
                    rows = np.flatnonzero(bowner == s)
                    if rows.size:
                        d[rows] = _columns(h["frames/damage"], f0, f1, m.bonds.gid[rows] - self.ib[s]).mean(axis=2).T
                for k in range(f1 - f0):
                    row = np.zeros(m.nblocks)
                    np.maximum.at(row, m.bonds.a, d[:, k])
                    np.maximum.at(row, m.bonds.b, d[:, k])
                    ds[f0 + k] = row[own]

        self._range_file("damage", np.unique(bowner), fill)

    def _range_file(self, kind, sources, fill):
        """Write KIND-rank-RRRR.h5 in the parts folder whole (a temporary name, one rename): fill(h5,
        {rank: its closed part, read-only}) for the parts of the ranks `sources`."""
        target = self.parts / f"{kind}-rank-{self.comm.rank:04d}.h5"
        tmp = target.with_name(target.name + ".part")
        files = {int(s): h5py.File(self.parts / f"rank-{int(s):04d}.h5", "r") for s in sources}
        try:
            with h5py.File(tmp, "w") as out:
                out.attrs.update({"rank": self.comm.rank, "chain": str(self.meta["chain"]),
                                  "run_id": str(self.meta["run_id"])})
                fill(out, files)
            os.replace(tmp, target)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise OutputError(target, write_failure(exc)) from None
        finally:
            for h in files.values():
                h.close()

    def _range_contacts(self, files, f):
        """Collective: frame f's contacts of every rank that touch this rank's range, in the
        master's merged order (_merge_contacts: by blocks and point, ties in rank order), with
        their blocks as the model's rows (-1: not here): block_stress then sums each block's in
        the master's order. Each rank reads its own part's and sends each contact to the ranks
        whose ranges hold its blocks (an Alltoallv, in rank order, file order within a rank), so
        no rank reads another's contacts."""
        m, comm = self.model, self.comm
        g = files[comm.rank].get("contacts")
        rows = np.zeros((0, 8))
        if g is not None:
            lo, hi = (int(x) for x in g["offset"][f:f + 2])
            b = np.asarray(g["blocks"][lo:hi], np.int64)
            rows = np.concatenate([b.astype(float), g["point"][lo:hi], g["normal"][lo:hi],
                                   g["normal_force"][lo:hi][:, None], g["shear_force"][lo:hi][:, None]], axis=1)
        r0, r1 = (np.searchsorted(self.bb, rows[:, k].astype(np.int64), side="right") - 1 for k in (0, 1))
        both = np.flatnonzero(r1 != r0)  # a contact across two ranges goes to both
        dest, idx = np.concatenate([r0, r1[both]]), np.concatenate([np.arange(len(rows)), both])
        order = np.lexsort((idx, dest))  # by destination, file order within one
        counts = np.bincount(dest, minlength=comm.size).astype(np.int64)
        got = np.empty_like(counts)
        comm.Alltoall(counts, got)
        buf = np.empty((int(got.sum()), 8))
        comm.Alltoallv([np.ascontiguousarray(rows[idx[order]]), counts * 8], [buf, got * 8])
        b = buf[:, :2].astype(np.int64)
        o = contact_order(b, buf[:, 2:4])
        buf, b = buf[o], b[o]
        inside = (b >= self.blo) & (b < self.bhi)
        return {"blocks": np.where(inside, np.searchsorted(m.gid, b), -1), "point": buf[:, 2:4],
                "normal": buf[:, 4:6], "normal_force": buf[:, 6], "shear_force": buf[:, 7]}

    def _write_master(self, nf, status, attrs):
        m, size = self.model, self.comm.size
        # relative to the master
        part_name = lambda r: f"{self.parts_root.name}/{self.parts.name}/rank-{r:04d}.h5"  # noqa: E731
        ensure_space(self.part, self._master_bytes(nf))
        with h5py.File(self.part, "w") as h5, h5py.File(self.mine, "r") as own:
            h5.attrs.update(self.meta)
            h5.attrs.update({"version": __version__, "ranks": size, "status": status, **attrs})
            if m.gid is None:
                _static(h5, m)
            else:
                _static_virtual(h5, m, part_name, self.bb, self.ib, self.vb, self.parts)
            fr = h5.create_group("frames")
            fr["time"], fr["step"] = own["frames/time"][()], own["frames/step"][()]
            nb, ni = m.n_global, m.nbonds_global
            glob = {"position": (nb, 2), "rotation": (nb,), "velocity": (nb, 3), "rank": (nb,),
                    "vertices": (m.nvertices_global, 2), "traction": (ni, 2, 2), "intact": (ni,),
                    "damage": (ni, 2), "strain": (nb, 3)}
            split = {"position": self.bb, "rotation": self.bb, "velocity": self.bb, "rank": self.bb,
                     "vertices": self.vb, "traction": self.ib, "intact": self.ib,
                     "damage": self.ib, "strain": self.bb}
            st = self.settings
            written = {"position": st["blocks"], "rotation": st["blocks"], "velocity": st["blocks"], "rank": st["blocks"],
                       "strain": st["blocks"] and m.element is not None,
                       "vertices": st["vertices"], "traction": st["interfaces"] and ni > 0,
                       "intact": st["interfaces"] and ni > 0,
                       "damage": _writes_damage(st, m)}
            for name, shape in glob.items():
                if not written[name]:
                    continue
                dtype = {"intact": "i1", "rank": "i2"}.get(name, "f8")
                layout = h5py.VirtualLayout(shape=(nf,) + shape, dtype=np.dtype(dtype))
                for r in range(size):
                    lo, hi = int(split[name][r]), int(split[name][r + 1])
                    if hi > lo and nf:
                        src = h5py.VirtualSource(part_name(r), "frames/" + name, shape=(nf, hi - lo) + shape[1:])
                        layout[:, lo:hi] = src
                fr.create_virtual_dataset(name, layout, fillvalue=np.nan if layout.dtype.kind == "f" else 0)
            if nf and written["damage"] and m.gid is not None:
                self._range_view(fr, "damage", "block_damage", (), nf)
            elif nf and written["damage"]:
                _block_damage(fr, m, nf, [own] + [self.parts / f"rank-{r:04d}.h5" for r in range(1, size)])
            for group in ("energy", "supports"):
                if group in own:
                    e = h5.create_group(group)
                    e.attrs.update(own[group].attrs)
                    for k in own[group]:
                        e[k] = own[group][k][()]
            self._merge_contacts(h5, nf, part_name)
            if _writes_stresses(st, m, nf) and m.gid is not None:
                views = (("block_stress", 3), ("principal_stress", 2)) + ((("element_stress", 3),) if m.element is not None
                                                                          else ())
                for name, width in views:
                    self._range_view(fr, "stress", name, (width,), nf)
            elif _writes_stresses(st, m, nf):
                _block_stress(h5, fr, m, nf, [own] + [self.parts / f"rank-{r:04d}.h5" for r in range(1, size)])
            if self._breaks is not None:
                _breaks(h5, self._breaks)
            if self._last_good is not None:
                step, time, q, v = self._last_good
                g = h5.create_group("last_good")
                g.attrs["step"], g.attrs["time"] = step, time
                g["position"], g["rotation"], g["velocity"] = q[:2].T, q[2], v[:3].T
                if q.shape[0] == 6:
                    g["strain"] = q[3:].T
            times = fr["time"][()]
            damage = "block_damage" in fr
            stress = "block_stress" in fr
        xdmf = companion(self.path, ".xdmf")
        tmp = xdmf.with_name(xdmf.name + ".part")
        if self.settings["xdmf"] and self.settings["vertices"] and nf:
            tmp.write_text(xdmf_text(self.path.name, m, times, self.settings, damage, stress))
        os.replace(self.part, self.path)  # the new result set takes over here, whole
        if tmp.exists():
            os.replace(tmp, xdmf)
        self._drop_replaced()

    def _range_view(self, fr, kind, name, tail, nf):
        """The master's /frames/NAME (nf, blocks) + tail: a view of each rank's KIND-rank-RRRR.h5
        (_range_file) over its block range."""
        layout = h5py.VirtualLayout(shape=(nf, self.model.n_global) + tail, dtype=np.float64)
        for r in range(self.comm.size):
            lo, hi = int(self.bb[r]), int(self.bb[r + 1])
            if hi > lo:
                layout[:, lo:hi] = h5py.VirtualSource(f"{self.parts_root.name}/{self.parts.name}/{kind}-rank-{r:04d}.h5",
                                                      name, shape=(nf, hi - lo) + tail)
        fr.create_virtual_dataset(name, layout, fillvalue=np.nan)

    def _master_bytes(self, nf):
        """What the master holds beyond references to the parts: the scene, the merged contacts,
        the energies, and per frame the block stresses and damage."""
        m, n = self.model, 0
        if _writes_stresses(self.settings, m, nf) and m.gid is None:
            n += 5 * 8 * nf * m.nblocks
        if m.strength is not None and self.settings["interfaces"]:
            n += 8 * nf * m.nblocks
        for r in range(self.comm.size):
            with h5py.File(self.parts / f"rank-{r:04d}.h5", "r") as f:
                for g in ("contacts", "energy"):
                    if g in f:
                        n += sum(ds.size * ds.dtype.itemsize for ds in f[g].values())
        if m.gid is not None:  # the scene's static data are views of the parts
            return n + 4096 * self.comm.size
        return n + 3 * m.vertices.nbytes + 8 * m.centroid.nbytes + 64 * m.bonds.count

    def _drop_replaced(self):
        """Delete the parts folders this result makes redundant: those of results it replaced
        (every file whole) and those of its own chain's killed runs (their frames, up to the
        checkpoint this run started from, are in it). Other killed or failed runs' folders
        (files ending in .part) stay."""
        import shutil
        for d in self.parts_root.iterdir():
            if d == self.parts or not d.is_dir():
                continue
            # a set-up model's folder (model/on_disk.py) is left only where the file system kept
            # its unlinked, still mapped files (NFS's .nfs* names): scratch, not a result's part
            files = [f for f in d.iterdir() if not (f.name.startswith("model-rank-") and f.is_dir())]
            whole = files and all(f.name.startswith(("rank-", "stress-rank-", "damage-rank-")) and f.suffix == ".h5" for f in files)
            if whole or self._of_chain(d):
                shutil.rmtree(d)

    def _of_chain(self, folder):
        for f in folder.glob("rank-*.h5*"):
            try:
                with h5py.File(f, "r") as h5:
                    return str(h5.attrs.get("chain", "")) == str(self.meta["chain"])
            except OSError:
                continue
        return False

    def _merge_contacts(self, h5, nf, part_name):
        """The contacts of every rank, frame by frame, sorted by blocks and point so that they
        read the same for any rank count (the ranks' pairs are disjoint); each frame is written
        as it is merged, so the master holds one frame's contacts at a time."""
        srcs = [h5py.File(self.parts / f"rank-{r:04d}.h5", "r") for r in range(self.comm.size)]
        try:
            have = [s["contacts"] for s in srcs if "contacts" in s]
            if not have:
                return
            c = h5.create_group("contacts")
            names = ("blocks", "point", "normal", "normal_force", "shear_force")
            offs = [g["offset"][()] for g in have]
            total = int(sum(o[nf] for o in offs))
            out = {k: c.create_dataset(k, (total,) + have[0][k].shape[1:], dtype=have[0][k].dtype) for k in names}
            offset = [0]
            for f in range(nf):
                cat = {k: np.concatenate([g[k][o[f]:o[f + 1]] for g, o in zip(have, offs)]) for k in names}
                o = contact_order(cat["blocks"], cat["point"])
                if len(o):
                    for k in names:
                        out[k][offset[-1]:offset[-1] + len(o)] = cat[k][o]
                offset.append(offset[-1] + len(o))
            c["offset"] = np.asarray(offset, np.int64)
        finally:
            for s in srcs:
                s.close()


def _static_part(g, m, rlo, rhi, vlo, ilo, ihi):
    """A region's share of the static data (_static's, for its own rows rlo..rhi, whose vertices
    start at global index vlo, and its own bonds ilo..ihi): the master joins the parts."""
    o0, o1 = int(m.offsets[rlo]), int(m.offsets[rhi])
    counts = np.diff(m.offsets[rlo:rhi + 1])
    n = rhi - rlo
    g["vertices0"] = m.vertices[o0:o1]
    g["offsets"] = vlo + (m.offsets[rlo:rhi] - o0)
    conn = np.empty((o1 - o0) + 2 * n, dtype=np.int64)
    starts = (m.offsets[rlo:rhi] - o0) + 2 * np.arange(n)
    conn[starts] = 3  # XDMF Polygon
    conn[starts + 1] = counts
    mask = np.ones(conn.size, dtype=bool)
    mask[starts] = mask[starts + 1] = False
    conn[mask] = vlo + np.arange(o1 - o0)
    g["connectivity"] = conn
    g["centroid0"] = m.centroid[rlo:rhi]
    g["mass"] = m.mass[:, rlo:rhi]
    g["material"] = m.material[rlo:rhi]
    g["id"] = m.gid[rlo:rhi]
    g["support"] = m.support[:, rlo:rhi]
    b = m.bonds
    sel = np.flatnonzero((b.gid >= ilo) & (b.gid < ihi))
    g["bond_blocks"] = np.stack([m.gid[b.a[sel]], m.gid[b.b[sel]]], axis=1)
    g["bond_normal"] = b.normal[sel]
    g["bond_length"] = b.length[sel]
    g["bond_midpoint"] = m.centroid[b.a[sel]] + b.arm_a[sel].mean(axis=1)
    names = list(m.groups or {})  # its own blocks of each group, as CSR (a mesh's groups)
    ids = [np.asarray(m.groups[k], np.int64) for k in names]
    g.attrs["group_names"] = json.dumps(names)
    g["group_offset"] = np.concatenate([[0], np.cumsum([len(x) for x in ids])]).astype(np.int64)
    g["group_blocks"] = np.concatenate(ids) if ids else np.zeros(0, np.int64)


def _static_virtual(h5, m, part_name, bb, ib, vb, parts):
    """The static data of a scene built by region: views (virtual datasets) of the ranks' parts
    (in the folder `parts`), laid out as _static writes them."""
    nb, ni, nv = m.n_global, m.nbonds_global, m.nvertices_global
    size = len(bb) - 1
    cb = np.asarray(vb) + 2 * np.asarray(bb)  # connectivity: the vertices and two entries per block

    def view(group, name, src, shape, dtype, split, axis=0, fill=0):
        layout = h5py.VirtualLayout(shape=shape, dtype=np.dtype(dtype))
        for r in range(size):
            lo, hi = int(split[r]), int(split[r + 1])
            if hi <= lo:
                continue
            sshape = list(shape)
            sshape[axis] = hi - lo
            key = (slice(lo, hi),) if axis == 0 else (slice(None), slice(lo, hi))
            layout[key] = h5py.VirtualSource(part_name(r), "static/" + src, shape=tuple(sshape))
        group.create_virtual_dataset(name, layout, fillvalue=fill)

    g = h5.create_group("mesh")
    view(g, "vertices0", "vertices0", (nv, 2), "f8", vb)
    view(g, "offsets", "offsets", (nb + 1,), "i8", bb, fill=nv)  # the last entry, unmapped, is nv
    view(g, "connectivity", "connectivity", (nv + 2 * nb,), "i8", cb)
    b = h5.create_group("blocks")
    view(b, "centroid0", "centroid0", (nb, 2), "f8", bb)
    view(b, "mass", "mass", (3, nb), "f8", bb, axis=1)
    view(b, "material", "material", (nb,), "i8", bb)
    view(b, "id", "id", (nb,), "i8", bb)
    b.attrs["material_names"] = ",".join(m.material_names)
    it = h5.create_group("interfaces")
    view(it, "blocks", "bond_blocks", (ni, 2), "i8", ib)
    view(it, "normal", "bond_normal", (ni, 2), "f8", ib)
    view(it, "length", "bond_length", (ni,), "f8", ib)
    view(it, "midpoint", "bond_midpoint", (ni, 2), "f8", ib)
    it["thickness"] = float(m.case["model"]["thickness"])
    view(b, "support", "support", (3, nb), "i8", bb, axis=1)
    b.attrs["support_names"] = json.dumps(m.support_names)
    gr = h5.create_group("groups")  # a mesh's: each group's blocks of the parts, in rank order (ascending ids)
    names, ids = [], []
    for r in range(size):
        with h5py.File(parts / f"rank-{r:04d}.h5", "r") as f:
            st = f["static"]
            names = json.loads(st.attrs["group_names"])
            off, blk = st["group_offset"][()], st["group_blocks"][()]
            ids.append([blk[off[k]:off[k + 1]] for k in range(len(names))])
    per = [np.concatenate([x[k] for x in ids]) for k in range(len(names))]
    gr.attrs["names"] = json.dumps(names)
    gr["offset"] = np.concatenate([[0], np.cumsum([len(x) for x in per])]).astype(np.int64)
    gr["blocks"] = np.concatenate(per) if per else np.zeros(0, np.int64)


def _static(h5, m):
    """Geometry and constants of the scene (every rank has them; rank 0 writes them once)."""
    g = h5.create_group("mesh")
    g["vertices0"] = m.vertices
    g["offsets"] = m.offsets
    counts = np.diff(m.offsets)
    conn = np.empty(len(m.vertices) + 2 * m.nblocks, dtype=np.int64)
    starts = m.offsets[:-1] + 2 * np.arange(m.nblocks)
    conn[starts] = 3  # XDMF Polygon
    conn[starts + 1] = counts
    mask = np.ones(conn.size, dtype=bool)
    mask[starts] = mask[starts + 1] = False
    conn[mask] = np.arange(len(m.vertices))
    g["connectivity"] = conn
    b = h5.create_group("blocks")
    b["centroid0"] = m.centroid
    b["mass"] = m.mass
    b["material"] = m.material
    b["id"] = np.arange(m.nblocks)
    b.attrs["material_names"] = ",".join(m.material_names)
    it = h5.create_group("interfaces")
    it["blocks"] = np.stack([m.bonds.a, m.bonds.b], axis=1)
    it["normal"] = m.bonds.normal
    it["length"] = m.bonds.length
    it["midpoint"] = m.centroid[m.bonds.a] + m.bonds.arm_a.mean(axis=1)
    it["thickness"] = float(m.case["model"]["thickness"])
    b["support"] = m.support
    b.attrs["support_names"] = json.dumps(m.support_names)
    gr = h5.create_group("groups")  # the mesh's (or generator's) named block groups, as CSR
    names = list(m.groups or {})
    ids = [np.asarray(m.groups[k], np.int64) for k in names]
    gr.attrs["names"] = json.dumps(names)
    gr["offset"] = np.concatenate([[0], np.cumsum([len(x) for x in ids])]).astype(np.int64)
    gr["blocks"] = np.concatenate(ids) if ids else np.zeros(0, np.int64)


def _columns(ds, f0, f1, idx):
    """Frames f0..f1 of a frame dataset at the (ascending) items idx: a slice where they run on."""
    if len(idx) and idx[-1] - idx[0] + 1 == len(idx):
        return ds[f0:f1, int(idx[0]):int(idx[-1]) + 1]
    return ds[f0:f1, idx]


def _block_damage(fr, m, nf, parts):
    """/frames/block_damage (nf, nb): the largest damage of each block's interfaces (the mean of
    their two Gauss points), a cell field for ParaView; read from the ranks' parts (rank 0's
    open, the others by path) frame by frame (O(ni) memory)."""
    out = fr.create_dataset("block_damage", (nf, m.nblocks), dtype="f8", chunks=(1, max(1, min(m.nblocks, 2 ** 16))))
    a, b = m.bonds.a, m.bonds.b
    files = [p if isinstance(p, h5py.File) else h5py.File(p, "r") for p in parts]
    try:
        for f in range(nf):
            d = np.concatenate([h["frames/damage"][f] for h in files if "damage" in h["frames"]]).mean(axis=1)
            row = np.zeros(m.nblocks)
            np.maximum.at(row, a, d)
            np.maximum.at(row, b, d)
            out[f] = row
    finally:
        for h, p in zip(files, parts):
            if h is not p:
                h.close()


def _writes_damage(settings, m):
    """Damage (of the bonds, and the blocks' from them): a scene whose bonds break, its interfaces written."""
    return bool(m.strength is not None and settings["interfaces"] and m.nbonds_global)


def _writes_stresses(settings, m, nf):
    """Block stresses need the blocks' positions and, in a bonded scene, the bond tractions."""
    return bool(settings.get("stresses", True) and settings["blocks"] and nf
                and (m.nbonds_global == 0 or settings["interfaces"]))


def _block_stress(h5, fr, m, nf, parts):
    """/frames/block_stress (nf, nb, 3) and principal_stress (nf, nb, 2): each block's average
    stress from the forces on its boundary (physics/block_stress.py), and for linear elements
    element_stress (nf, nb, 3), D' eps, computed on the master from
    the written frames (positions, bond tractions, the merged contacts), frame by frame, so it
    is the same for any rank count."""
    from ..physics.block_stress import block_stress, element_stress, principal_stresses
    chunks = (1, max(1, min(m.nblocks, 2 ** 15)), 3)
    out = fr.create_dataset("block_stress", (nf, m.nblocks, 3), dtype="f8", chunks=chunks)
    main = fr.create_dataset("principal_stress", (nf, m.nblocks, 2), dtype="f8", chunks=chunks[:2] + (2,))
    if m.element is not None:
        strain_stress = fr.create_dataset("element_stress", (nf, m.nblocks, 3), dtype="f8", chunks=chunks)
    files = [p if isinstance(p, h5py.File) else h5py.File(p, "r") for p in parts]
    contacts = h5["contacts"] if "contacts" in h5 else None
    times = fr["time"][()]
    try:
        for f in range(nf):
            # a rank whose block range is empty wrote no positions: the others join in rank order
            pos = np.concatenate([h["frames/position"][f] for h in files if "position" in h["frames"]])
            rot = np.concatenate([h["frames/rotation"][f] for h in files if "rotation" in h["frames"]])
            q = np.vstack([pos.T, rot[None, :]])
            if m.element is not None:
                q = np.vstack([q, np.concatenate([h["frames/strain"][f] for h in files if "strain" in h["frames"]]).T])
                strain_stress[f] = element_stress(m, q)
            tr = (np.concatenate([h["frames/traction"][f] for h in files if "traction" in h["frames"]])
                  if m.bonds.count else None)
            c = None
            if contacts is not None:
                lo, hi = contacts["offset"][f], contacts["offset"][f + 1]
                c = {k: contacts[k][lo:hi] for k in ("blocks", "point", "normal", "normal_force", "shear_force")}
            scale = np.array([m.functions[k](float(times[f])) for k in m.loads.function], dtype=float)
            s = block_stress(m, q, tr, c, scale)
            out[f] = s
            main[f] = principal_stresses(s)
    finally:
        for h, p in zip(files, parts):
            if h is not p:
                h.close()


def break_rows(comm, model, breaks):
    """Collective: every rank's breaks (time, global bond id, Gauss point, mode) as rows (time,
    bond, point, mode, x, y) sorted, on the master (None elsewhere), each with its Gauss point in
    the reference configuration. In a region's model (which holds the bonds of its own blocks
    only) each break goes to the rank whose bond range holds it, which knows its point."""
    rows = np.array(breaks, dtype=float).reshape(-1, 4)
    if model.gid is not None and comm.size > 1:
        dest = np.searchsorted(model.scene["bond_bounds"], rows[:, 1].astype(np.int64), side="right") - 1
        rows = np.concatenate(comm.alltoall([rows[dest == r] for r in range(comm.size)])).reshape(-1, 4)
    bond, gp = rows[:, 1].astype(np.int64), rows[:, 2].astype(np.int64)
    b = model.bonds
    at = bond if b.gid is None else np.minimum(np.searchsorted(b.gid, bond), max(b.count - 1, 0))
    if b.gid is not None and len(at) and not np.array_equal(b.gid[at], bond):
        raise RuntimeError(f"rank {comm.rank}: a break's bond is not in this rank's bond range")
    point = model.centroid[b.a[at]] + b.arm_a[at, gp] if len(at) else np.zeros((0, 2))
    rows = np.concatenate([rows, point], axis=1)
    if comm.size > 1:
        parts = comm.gather(rows, root=0)
        if comm.rank != 0:
            return None
        rows = np.concatenate(parts)
    return rows[np.lexsort(rows[:, ::-1].T)] if len(rows) else rows


def _breaks(h5, rows):
    g = h5.require_group("fracture")
    for name, column in break_columns(rows).items():
        g[name] = column
