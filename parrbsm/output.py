"""Run output: one HDF5 file (h5py) and an XDMF file beside it for ParaView.

Both are written under NAME.part and renamed when the run ends, so a killed run never leaves a
file that looks whole. Layout (nf frames, nb blocks, ni interfaces):
  /attrs                          case text, version, ranks, dt, dt bound, status
  /mesh/vertices0, offsets, connectivity    reference polygons (XDMF mixed topology)
  /blocks/centroid0, mass, material, id
  /frames/time, step              (nf,)
  /frames/position (nf, nb, 2), rotation (nf, nb), velocity (nf, nb, 3)  [vx, vy, omega]
  /frames/vertices (nf, nv, 2)    current polygon vertices (for ParaView)
  /interfaces/blocks (ni, 2), midpoint, normal, length
  /frames/traction (nf, ni, 2, 2) [Gauss point, (sigma_n, tau)], /frames/intact (nf, ni)
  /energy/time, kinetic, spring, external_work, damping_work, boundary_work, balance_error
  /contacts/offset (nf+1), blocks, point, normal, normal_force, shear_force   (contact scenes)
  /fracture/time, bond, gauss_point, mode (1 tension, 2 shear), point         (fracture scenes)
  /last_good                      state saved when an instability stopped the run
Block velocities in a frame are the leapfrog velocities v^{n-1/2} of that frame's step; tractions
are those of the last force evaluation before the frame.
"""

import os
from pathlib import Path

import h5py
import numpy as np

from . import __version__

ENERGY_FIELDS = ("kinetic", "spring", "external_work", "damping_work", "boundary_work", "balance_error")


def current_vertices(model, q):
    """Vertex positions of every block for kinematics q (3, nb): x = x_c + R(theta)(X - X_c0)."""
    owner = np.repeat(np.arange(model.nblocks), np.diff(model.offsets))
    rel = model.vertices - model.centroid[owner]
    c, s = np.cos(q[2, owner]), np.sin(q[2, owner])
    return np.stack([q[0, owner] + c * rel[:, 0] - s * rel[:, 1],
                     q[1, owner] + s * rel[:, 0] + c * rel[:, 1]], axis=1)


class ResultsWriter:
    """Rank 0 writes; the frame data are gathered from all ranks (comm.Gatherv)."""

    def __init__(self, path, model, settings, comm, ranks, meta):
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.model = model
        self.settings = settings
        self.frames = 0
        self.h5 = None
        self._energy = []
        self._frames, self._contacts, self._pending_bytes = [], [], 0
        if comm.rank != 0:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.prev = self.part.with_name(self.part.name + ".prev")
        if self.part.exists():  # a killed run's output: kept aside for a restart to take over
            os.replace(self.part, self.prev)
        h5 = self.h5 = h5py.File(self.part, "w")
        for k, v in meta.items():
            h5.attrs[k] = v
        h5.attrs["version"] = __version__
        h5.attrs["ranks"] = ranks
        h5.attrs["status"] = "running"
        m = model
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
        fr = h5.create_group("frames")
        nb = m.nblocks
        fr.create_dataset("time", (0,), maxshape=(None,), dtype="f8", chunks=(256,))
        fr.create_dataset("step", (0,), maxshape=(None,), dtype="i8", chunks=(256,))
        if settings["blocks"]:
            ch = max(1, min(64, 2 ** 20 // max(nb, 1)))
            fr.create_dataset("position", (0, nb, 2), maxshape=(None, nb, 2), dtype="f8", chunks=(ch, nb, 2))
            fr.create_dataset("rotation", (0, nb), maxshape=(None, nb), dtype="f8", chunks=(ch, nb))
            fr.create_dataset("velocity", (0, nb, 3), maxshape=(None, nb, 3), dtype="f8", chunks=(ch, nb, 3))
        if settings["vertices"]:
            nv = len(m.vertices)
            ch = max(1, min(64, 2 ** 20 // max(nv, 1)))
            fr.create_dataset("vertices", (0, nv, 2), maxshape=(None, nv, 2), dtype="f8", chunks=(ch, nv, 2))
        ni = m.bonds.count
        it = h5.create_group("interfaces")
        it["blocks"] = np.stack([m.bonds.a, m.bonds.b], axis=1)
        it["normal"] = m.bonds.normal
        it["length"] = m.bonds.length
        it["midpoint"] = m.centroid[m.bonds.a] + m.bonds.arm_a.mean(axis=1)
        if settings["interfaces"] and ni:
            ch = max(1, min(64, 2 ** 20 // max(ni, 1)))
            fr.create_dataset("traction", (0, ni, 2, 2), maxshape=(None, ni, 2, 2), dtype="f8",
                              chunks=(ch, ni, 2, 2))
            fr.create_dataset("intact", (0, ni), maxshape=(None, ni), dtype="i1", chunks=(ch, ni))
        if settings["energies"]:
            e = h5.create_group("energy")
            e.create_dataset("time", (0,), maxshape=(None,), dtype="f8", chunks=(1024,))
            for k in ENERGY_FIELDS:
                e.create_dataset(k, (0,), maxshape=(None,), dtype="f8", chunks=(1024,))

    def write_frame(self, step, time, q, v, traction, intact=None, contacts=None):
        """q, v (3, nb), traction (ni, 2, 2) and intact Gauss points (ni,) in global order;
        contacts (blocks, point, normal, fn, fs) of this frame; rank 0 only. Frames are buffered
        and appended in batches: one HDF5 resize per dataset and frame cost about 2 ms."""
        fr = self.h5["frames"]
        row = {"time": time, "step": step}
        if self.settings["blocks"]:
            row.update(position=q[:2].T.copy(), rotation=q[2].copy(), velocity=v.T.copy())
        if self.settings["vertices"]:
            row["vertices"] = current_vertices(self.model, q)
        if "traction" in fr:
            row["traction"] = np.array(traction)
            row["intact"] = intact.copy() if intact is not None else np.full(traction.shape[0], 2, np.int8)
        self._frames.append(row)
        self._pending_bytes += sum(np.asarray(x).nbytes for x in row.values())
        if contacts is not None:
            self._contacts.append([np.array(a) for a in contacts])
            self._pending_bytes += sum(a.nbytes for a in self._contacts[-1])
        self.frames += 1
        if len(self._frames) >= 256 or self._pending_bytes >= 2 ** 24:
            self._flush_frames()

    def _flush_frames(self):
        if not self._frames:
            return
        fr = self.h5["frames"]
        for name in self._frames[0]:
            rows = np.asarray([f[name] for f in self._frames])
            n = fr[name].shape[0]
            fr[name].resize(n + len(rows), axis=0)
            fr[name][n:] = rows
        if self._contacts:
            c = self.h5.require_group("contacts")
            if "offset" not in c:
                c.create_dataset("offset", data=np.zeros(1, np.int64), maxshape=(None,), chunks=(1024,))
                for name, width, dt in (("blocks", 2, "i8"), ("point", 2, "f8"), ("normal", 2, "f8"),
                                        ("normal_force", 0, "f8"), ("shear_force", 0, "f8")):
                    shape, maxshape = ((0, width), (None, width)) if width else ((0,), (None,))
                    c.create_dataset(name, shape, maxshape=maxshape, dtype=dt, chunks=(4096,) + shape[1:])
            n0 = c["offset"][-1]
            counts = np.array([len(f[3]) for f in self._contacts], np.int64)
            for col, name in enumerate(("blocks", "point", "normal", "normal_force", "shear_force")):
                arr = np.concatenate([f[col] for f in self._contacts])
                c[name].resize(n0 + len(arr), axis=0)
                c[name][n0:] = arr
            off = c["offset"]
            k = off.shape[0]
            off.resize(k + len(counts), axis=0)
            off[k:] = n0 + np.cumsum(counts)
        self._frames, self._contacts, self._pending_bytes = [], [], 0

    def adopt(self, step, time, dt):
        """A restart at `step`: take over the frames up to it (and the energy rows before it) from
        the file the interrupted run left at this path (whole, or still .part), so the run ends
        with one output. Nothing to take when there is none."""
        if self.h5 is None:
            return
        old = next((p for p in (self.path, self.prev) if p.exists()), None)
        if old is None:
            return
        try:
            src = h5py.File(old, "r")
        except OSError:  # a killed run's file that HDF5 cannot open: its frames are lost, not the run
            return
        with src:
            fr = src["frames"]
            keep = int(np.searchsorted(fr["step"][()], step, side="right"))
            for name in self.h5["frames"]:
                if name in fr:
                    data = fr[name][:keep]
                    ds = self.h5["frames"][name]
                    ds.resize(len(data), axis=0)
                    ds[:] = data
            self.frames = keep
            if "contacts" in src and keep:
                c = src["contacts"]
                n = int(c["offset"][keep])
                g = self.h5.require_group("contacts")
                for name in c:
                    data = c[name][:keep + 1] if name == "offset" else c[name][:n]
                    g.create_dataset(name, data=data, maxshape=(None,) + data.shape[1:],
                                     chunks=(1024 if name == "offset" else 4096,) + data.shape[1:])
            if "energy" in src and "energy" in self.h5:
                e = src["energy"]
                rows = int(np.searchsorted(e["time"][()], time - 0.5 * dt))
                for name in self.h5["energy"]:
                    ds = self.h5["energy"][name]
                    ds.resize(rows, axis=0)
                    ds[:] = e[name][:rows]

    def flush(self):
        """Everything so far onto disk (at checkpoints: a killed run's .part then holds them)."""
        if self.h5 is not None:
            self._flush_frames()
            if "energy" in self.h5:
                self._flush_energy()
            self.h5.flush()

    def write_breaks(self, breaks, model):
        """Bond failures: time, bond, Gauss point, mode (1 tension, 2 shear) and where."""
        g = self.h5.require_group("fracture")
        arr = np.array(breaks, dtype=float).reshape(-1, 4)
        bond = arr[:, 1].astype(np.int64)
        gp = arr[:, 2].astype(np.int64)
        g["time"] = arr[:, 0]
        g["bond"] = bond
        g["gauss_point"] = gp
        g["mode"] = arr[:, 3].astype(np.int8)
        g["point"] = model.centroid[model.bonds.a[bond]] + model.bonds.arm_a[bond, gp] if len(bond) else \
            np.zeros((0, 2))

    def write_energy(self, time, values):
        self._energy.append((time,) + tuple(values))
        if len(self._energy) >= 4096:
            self._flush_energy()

    def _flush_energy(self):
        if not self._energy:
            return
        rows = np.asarray(self._energy)
        e = self.h5["energy"]
        n = e["time"].shape[0]
        for col, k in enumerate(("time",) + ENERGY_FIELDS):
            e[k].resize(n + len(rows), axis=0)
            e[k][n:] = rows[:, col]
        self._energy = []

    def write_last_good(self, step, time, q, v):
        g = self.h5.require_group("last_good")
        for k in list(g):
            del g[k]
        g.attrs["step"] = step
        g.attrs["time"] = time
        g["position"] = q[:2].T
        g["rotation"] = q[2]
        g["velocity"] = v.T

    def close(self, status, **attrs):
        if self.h5 is None:
            return
        self._flush_frames()
        if "energy" in self.h5:
            self._flush_energy()
        self.h5.attrs["status"] = status
        for k, v in attrs.items():
            self.h5.attrs[k] = v
        times = self.h5["frames/time"][()]
        self.h5.close()
        self.h5 = None
        if self.settings["xdmf"] and self.settings["vertices"] and self.frames:
            xdmf = self.path.with_suffix(".xdmf")
            tmp = xdmf.with_name(xdmf.name + ".part")
            tmp.write_text(xdmf_text(self.path.name, self.model, times, self.settings))
            os.replace(tmp, xdmf)
        os.replace(self.part, self.path)
        if self.prev.exists():
            self.prev.unlink()


def _slab(h5name, dataset, frame, frames, shape, comp=None):
    """XDMF hyperslab picking one frame (and optionally one trailing component) of a dataset."""
    full = (frames,) + tuple(shape)
    nd = len(full)
    start = [frame] + [0] * (nd - 1)
    count = [1] + list(shape)
    if comp is not None:
        start[-1], count[-1] = comp, 1
    out = count[1:-1] if comp is not None else count[1:]
    return (f'<DataItem ItemType="HyperSlab" Type="HyperSlab" Dimensions="{" ".join(map(str, out))}">'
            f'<DataItem Dimensions="3 {nd}" Format="XML">{" ".join(map(str, start))} '
            f'{" ".join(["1"] * nd)} {" ".join(map(str, count))}</DataItem>'
            f'<DataItem Dimensions="{" ".join(map(str, full))}" NumberType="Float" '
            f'Precision="8" Format="HDF">{h5name}:/frames/{dataset}</DataItem></DataItem>')


def xdmf_text(h5name, model, times, settings):
    nb, nv = model.nblocks, len(model.vertices)
    nconn = nv + 2 * nb
    frames = len(times)
    grids = []
    for i, t in enumerate(times):
        attrs = []
        if settings["blocks"]:
            attrs.append(f'<Attribute Name="rotation" Center="Cell">'
                         f'{_slab(h5name, "rotation", i, frames, (nb,))}</Attribute>')
            for c, name in enumerate(("vx", "vy", "omega")):
                attrs.append(f'<Attribute Name="{name}" Center="Cell">'
                             f'{_slab(h5name, "velocity", i, frames, (nb, 3), comp=c)}</Attribute>')
        grids.append(
            f'<Grid Name="frame{i}" GridType="Uniform"><Time Value="{float(t)!r}"/>'
            f'<Topology TopologyType="Mixed" NumberOfElements="{nb}">'
            f'<DataItem Dimensions="{nconn}" NumberType="Int" Precision="8" Format="HDF">'
            f'{h5name}:/mesh/connectivity</DataItem></Topology>'
            f'<Geometry GeometryType="XY">{_slab(h5name, "vertices", i, frames, (nv, 2))}</Geometry>'
            f'<Attribute Name="block" Center="Cell"><DataItem Dimensions="{nb}" NumberType="Int" Precision="8" '
            f'Format="HDF">{h5name}:/blocks/id</DataItem></Attribute>'
            + "".join(attrs) + "</Grid>")
    return ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain>'
            '<Grid Name="blocks" GridType="Collection" CollectionType="Temporal">\n'
            + "\n".join(grids) + "\n</Grid></Domain></Xdmf>\n")
