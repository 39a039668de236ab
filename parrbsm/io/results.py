"""Reading a run's output back as numpy arrays."""

import json
from pathlib import Path

import h5py
import numpy as np


def break_columns(rows):
    """The /fracture datasets of break rows (time, bond, Gauss point, mode, x, y; io/output.break_rows),
    as the output writes them and Results reads them."""
    return {"time": rows[:, 0], "bond": rows[:, 1].astype(np.int64), "gauss_point": rows[:, 2].astype(np.int64),
            "mode": rows[:, 3].astype(np.int8), "point": np.ascontiguousarray(rows[:, 4:6])}


WORK_FIELDS = ("external_work", "damping_work", "boundary_work", "friction_work", "fracture_work", "step_work")


def energy_terms(e):
    """The terms the balance error is measured against: kinetic + spring, then each work done
    (those the file has: older files lack the contact and fracture columns)."""
    return [e["kinetic"] + e["spring"]] + [e[k] for k in WORK_FIELDS if k in e]


def energy_error(e):
    """Largest |energy balance error| over the run, relative to the largest energy term
    (kinetic + spring, work of loads, damping, supports, contacts and fracture); 0 without
    energies. e: {field: array} of the output's /energy group."""
    if not e:
        return 0.0
    scale = np.max(np.abs(np.stack(energy_terms(e))))
    return float(np.max(np.abs(e["balance_error"])) / scale) if scale > 0 else 0.0


def _names(text):
    text = text.decode() if isinstance(text, bytes) else str(text)
    return text.split(",") if text else []


class Results:
    """Everything of one output file, loaded eagerly (frames x blocks arrays):
    time, step (nf,); position (nf, nb, 2), rotation, velocity (nf, nb, 3) [vx, vy, omega],
    vertices, rank; traction (nf, ni, 2, 2) [Gauss point, (sigma_n, tau)], intact, damage (nf, ni, 2),
    block_damage (nf, nb); block_stress (nf, nb, 3) [xx, yy, xy] and principal_stress (nf, nb, 2); centroid0, mass, material, material_names, support (3, nb: per DOF,
    -1 or its group) and support_names; interface_blocks, interface_midpoint, interface_normal, interface_length,
    thickness; groups {name: block ids}; energy {column: (n,)}; supports {time, force (n, ng, 2),
    moment (n, ng), names}; breaks {time, bond, gauss_point, mode, point}; contacts(frame) the
    contacts of one frame. A field the run did not write is None (or empty)."""

    def __init__(self, path):
        self.path = Path(path)
        with h5py.File(self.path, "r") as h5:
            self.attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h5.attrs.items()}
            fr = h5["frames"]
            self.time = fr["time"][()]
            self.step = fr["step"][()]
            get = lambda name: fr[name][()] if name in fr else None  # noqa: E731
            self.position = get("position")
            self.rotation = get("rotation")
            self.velocity = get("velocity")
            self.vertices = get("vertices")
            self.rank = get("rank")
            self.traction = get("traction")
            self.intact = get("intact")
            self.damage = get("damage")
            self.block_damage = get("block_damage")
            self.strain = get("strain")                  # linear elements: (nf, nb, 3) eps_xx, eps_yy, gamma_xy
            self.element_stress = get("element_stress")  # linear elements: D' eps (nf, nb, 3)
            self.block_stress = get("block_stress")
            self.principal_stress = get("principal_stress")
            b = h5["blocks"]
            self.centroid0 = b["centroid0"][()]
            self.mass = b["mass"][()]
            self.material = b["material"][()]
            self.material_names = _names(b.attrs.get("material_names", ""))
            self.support = b["support"][()] if "support" in b else None
            self.support_names = json.loads(b.attrs.get("support_names", "[]"))
            it = h5["interfaces"]
            self.interface_blocks = it["blocks"][()]
            self.interface_midpoint = it["midpoint"][()]
            self.interface_normal = it["normal"][()]
            self.interface_length = it["length"][()]
            self.thickness = float(it["thickness"][()]) if "thickness" in it else None
            self.groups = {}
            if "groups" in h5:
                g = h5["groups"]
                off, ids = g["offset"][()], g["blocks"][()]
                self.groups = {k: ids[off[i]:off[i + 1]] for i, k in enumerate(json.loads(g.attrs["names"]))}
            self.energy = {k: h5["energy"][k][()] for k in h5["energy"]} if "energy" in h5 else {}
            self.supports = None
            if "supports" in h5:
                sg = h5["supports"]
                self.supports = {k: sg[k][()] for k in sg}
                self.supports["names"] = json.loads(sg.attrs.get("names", "[]"))
            # the same keys, empty, in a scene without fracture: res.breaks["time"] works on any result
            self.breaks = ({k: h5["fracture"][k][()] for k in h5["fracture"]} if "fracture" in h5 else
                           break_columns(np.zeros((0, 6))))
            self._contacts = {k: h5["contacts"][k][()] for k in h5["contacts"]} if "contacts" in h5 else None
            self.last_good = None
            if "last_good" in h5:
                g = h5["last_good"]
                self.last_good = {"step": int(g.attrs["step"]), "time": float(g.attrs["time"]),
                                  **{k: g[k][()] for k in g}}

    def contacts(self, frame):
        """The active contacts of frame `frame` (negative counts from the end): {blocks (nc, 2),
        point (nc, 2), normal (nc, 2), normal_force (nc,), shear_force (nc,)}: the vertex of
        blocks[:, 0] at `point` touches an edge of blocks[:, 1] whose outward normal is `normal`;
        normal_force >= 0 (N) pushes the vertex's block along it. None where the scene has no
        contacts."""
        c = self._contacts
        if c is None:
            return None
        f = frame % len(self.time)
        lo, hi = int(c["offset"][f]), int(c["offset"][f + 1])
        return {k: v[lo:hi] for k, v in c.items() if k != "offset"}

    def support_force(self, name):
        """(time, force (n, 2), moment (n,)) of one support group's reaction: the force its
        [[fixed]] or [[prescribed_velocity]] entry applies to its blocks."""
        if self.supports is None or name not in self.supports["names"]:
            have = ", ".join(self.supports["names"]) if self.supports else "none"
            raise KeyError(f"{self.path.name} has no support group {name!r} (it has: {have})")
        k = self.supports["names"].index(name)
        return self.supports["time"], self.supports["force"][:, k], self.supports["moment"][:, k]

    @property
    def status(self):
        return self.attrs.get("status")

    @property
    def energy_error(self):
        """The run's energy balance error as the solver measured it over every step (the
        `balance_error` attribute: max |error| / max energy term, see run/checks.py), or, for an
        output without it, energy_error(energies) over the written rows."""
        if "balance_error" in self.attrs:
            return float(self.attrs["balance_error"])
        return energy_error(self.energy)

    @property
    def displacement(self):
        return self.position - self.centroid0[None]

    def __repr__(self):
        return (f"Results({self.path.name}: {len(self.time)} frames, {self.centroid0.shape[0]} blocks, "
                f"status {self.status})")
