"""Running a scene to an outcome for the stress suite and the property tests: stable, refused at
set-up (with the message), or stopped by the solver (with the message) - and, independently of
the solver's own checks, whether it blew up unnoticed (a non-finite state in the output, or an
energy balance error beyond the tolerance in a run that reported success).
"""

import math
import tempfile
import time
from pathlib import Path

import numpy as np

from ..model.case import parse_case
from ..errors import CaseError, InstabilityError


def run_outcome(text, name="stress", steps=None, end_time=None, workdir=None):
    """Run a case text; returns a dict: outcome ('stable', 'refused', 'stopped' or 'FAILED'),
    message, dt, dt bound, what set dt, steps, largest energy balance error, deepest penetration,
    wall time."""
    from ..io.results import Results
    from .simulation import run_case

    row = {"outcome": None, "message": "", "dt": math.nan, "dt_bound": math.nan, "dt_source": "", "steps": 0,
           "energy_error": math.nan, "penetration": math.nan, "wall": 0.0}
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
        if not finite:
            row.update(outcome="FAILED", message="non-finite state in the output of a run reported complete")
        elif row["energy_error"] > tol:
            row.update(outcome="FAILED", message=f"energy balance error {row['energy_error']:.3g} > {tol:g} "
                                                 "in a run reported complete")
        else:
            row.update(outcome="stable")
    return row
