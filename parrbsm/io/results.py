"""Reading a run's output back as numpy arrays."""

from pathlib import Path

import h5py
import numpy as np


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


class Results:
    """Everything of one output file, loaded eagerly (frames x blocks arrays)."""

    def __init__(self, path):
        self.path = Path(path)
        with h5py.File(self.path, "r") as h5:
            self.attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in h5.attrs.items()}
            fr = h5["frames"]
            self.time = fr["time"][()]
            self.step = fr["step"][()]
            get = lambda name: fr[name][()] if name in fr else None
            self.position = get("position")
            self.rotation = get("rotation")
            self.velocity = get("velocity")
            self.vertices = get("vertices")
            self.traction = get("traction")
            self.intact = get("intact")
            self.centroid0 = h5["blocks/centroid0"][()]
            self.mass = h5["blocks/mass"][()]
            self.interface_blocks = h5["interfaces/blocks"][()]
            self.interface_midpoint = h5["interfaces/midpoint"][()]
            self.energy = {k: h5["energy"][k][()] for k in h5["energy"]} if "energy" in h5 else {}
            self.last_good = None
            if "last_good" in h5:
                g = h5["last_good"]
                self.last_good = {"step": int(g.attrs["step"]), "time": float(g.attrs["time"]),
                                  **{k: g[k][()] for k in g}}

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
