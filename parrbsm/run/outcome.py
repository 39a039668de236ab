"""Running a scene to an outcome for the stress suite and the property tests: stable, refused at
set-up (with the message), or stopped by the solver (with the message) - and, independently of
the solver's own checks, whether it blew up unnoticed: a non-finite state in the output, or energy
the written kinematics show was created (energy_gain), in a run that reported success.
"""

import math
import tempfile
import time
from pathlib import Path

import numpy as np

from ..model.case import parse_case
from ..errors import CaseError, InstabilityError


# The frames hold the leapfrog's v^{n-1/2}, whose kinetic energy overstates the conserved
# 1/2 v^{n-1/2} M v^{n+1/2} by up to 1 / (1 - (omega dt / 2)^2) in the fastest modes (measured:
# 0.12 on bonded sliver rows that the ledger closes to 1e-9): only a gross creation is a failure
# here; the ledger's own balance is the tight check.
GAIN_LIMIT = 0.5


def energy_gain(res, case):
    """Energy created, seen from the written frames alone (not the solver's ledger): the largest
    rise of kinetic energy 1/2 sum m v^2 (rotations included) plus gravity's potential
    -sum m g . x_c above its first frame, over the energy the frames show in play (the largest
    kinetic energy and the largest release of potential). Springs store energy, dashpots,
    friction and damping take it: with no loads and no prescribed motion the sum can only fall.
    NaN where loads or prescribed motion put energy in, or gravity varies in time."""
    if case["point_loads"] or case["edge_loads"] or case["prescribed_velocity"] or case["gravity_function"] \
            or res.velocity is None or len(res.time) < 2:
        return math.nan
    m = res.mass  # (3, nb): m, m, I
    ek = 0.5 * np.einsum("db,fbd->f", m, res.velocity ** 2)
    g = np.zeros(2) if case["gravity"] is None else np.asarray(case["gravity"], float)
    ep = -np.einsum("b,fbd,d->f", m[0], res.position, g)
    total = ek + ep
    scale = max(float(ek.max()), float(np.abs(ep - ep[0]).max()))
    return float(max(0.0, (total - total[0]).max()) / scale) if scale > 0 else 0.0


def run_outcome(text, name="stress", steps=None, end_time=None, workdir=None):
    """Run a case text; returns a dict: outcome ('stable', 'refused', 'stopped' or 'FAILED'),
    message, dt, dt bound, what set dt, steps, largest energy balance error, deepest penetration,
    wall time."""
    from ..io.results import Results
    from .simulation import run_case

    row = {"outcome": None, "message": "", "dt": math.nan, "dt_bound": math.nan, "dt_source": "", "steps": 0,
           "energy_error": math.nan, "energy_gain": math.nan, "penetration": math.nan, "wall": 0.0}
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        src = str(Path(tmp) / f"{name}.toml")
        out = Path(tmp) / f"{name}.h5"
        t0 = time.perf_counter()
        try:
            case = parse_case(text, src)
            s = run_case(case, out=out, steps=steps, end_time=end_time)
        except CaseError as exc:
            row.update(outcome="refused", message=str(exc).replace(src, name + ".toml"))
            return row
        except InstabilityError as exc:
            row.update(outcome="stopped", message=str(exc), wall=time.perf_counter() - t0)
            if out.exists():
                res = Results(out)
                row.update(dt=float(res.attrs["dt"]), dt_bound=float(res.attrs["dt_bound"]),
                           steps=int(exc.step or 0), energy_error=res.energy_error)
            return row
        res = Results(s.output)
        row.update(dt=s.dt, dt_bound=s.dt_bound, dt_source=s.dt_source, steps=s.steps, wall=s.wall,
                   penetration=s.max_penetration, energy_error=res.energy_error)
        finite = all(np.isfinite(a).all() for a in (res.position, res.rotation, res.velocity))
        tol = case["checks"]["energy_tolerance"]
        if finite:
            row["energy_gain"] = energy_gain(res, case)
        if not finite:
            row.update(outcome="FAILED", message="non-finite state in the output of a run reported complete")
        elif row["energy_gain"] > GAIN_LIMIT:
            row.update(outcome="FAILED", message=f"the frames show {row['energy_gain']:.3g} of the energy in play "
                                                 f"created (> {GAIN_LIMIT:g}) in a run reported complete")
        elif row["energy_error"] > tol:
            row.update(outcome="FAILED", message=f"energy balance error {row['energy_error']:.3g} > {tol:g} "
                                                 "in a run reported complete")
        else:
            row.update(outcome="stable")
    return row
