#!/usr/bin/env python
"""Probe the largest time step a contact case runs stable at, against its automatic dt.

Runs the case at f x (automatic dt) for growing f with --unsafe-dt (the stability bound not
enforced), until the run's own checks stop it (energy balance beyond the case's tolerance,
growth, a contact too deep or a missed overlap) or the results leave the reference. Prints one
row per factor: status, balance error, deepest contact and the reference's error where the case
has one. "Stable" means complete with the reference (if any) still within its tolerance.

    python scripts/probe_dt.py cases/block_on_slope.toml cases/block_stack.toml
    python scripts/probe_dt.py CASE --factors 1 2 4 8 --end-time 0.2
"""

import argparse
import sys
import tempfile
from pathlib import Path

from parrbsm.errors import InstabilityError
from parrbsm.io.results import Results
from parrbsm.model.case import load_case
from parrbsm.run.reference import check_reference
import numpy as np

from parrbsm.run.simulation import RunOptions, Simulation, run_case


def probe(path, factors, end_time=None):
    case = load_case(path)
    tmp = Path(tempfile.mkdtemp(prefix="probe_dt_"))
    out = lambda: tmp / f"run{len(rows)}.h5"
    rows = []
    base = run_case(case, out=out(), end_time=end_time)
    rows.append(("auto", base.dt, base.status, base.balance_error, base.max_penetration, _ref(case, base)))
    best = None
    for f in factors:
        dt = f * base.dt
        try:
            s = seeded_run(case, out=out(), dt=dt, unsafe_dt=True, end_time=end_time)
            ref = _ref(case, s)
            ok = ref is None or ref[1]
            rows.append((f"{f:g}x", dt, s.status if ok else "off reference", s.balance_error, s.max_penetration, ref))
            if ok:
                best = dt
            else:
                break
        except InstabilityError as exc:
            rows.append((f"{f:g}x", dt, "unstable", float("nan"), float("nan"), None))
            print(f"    {f:g}x: {str(exc)[:160]}", file=sys.stderr)
            break
    return base, rows, best


def seeded_run(case, **options):
    """The run with the seed of the module docstring on its free DOFs (reproducible: one stream)."""
    sim = Simulation(case, options=RunOptions(**options))
    m, dom = sim.model, sim.dom
    g = np.linalg.norm(m.gravity) * m.gravity_peak if m.gravity is not None else 0.0
    scale = 1e-9 * (np.sqrt(g * m.size) if g > 0 else 1.0)
    free = m.free[:, dom.rows]
    dom.v[free] += scale * np.random.default_rng(7).standard_normal(dom.v.shape)[free]
    return sim.run()


def _ref(case, summary):
    rows = check_reference(case, Results(summary.output)) if case.get("reference") else []
    if not rows:
        return None
    worst = max(rows, key=lambda r: abs(r["error"]) / r["tolerance"] if r["tolerance"] else 0.0)
    return worst["error"], all(r["ok"] for r in rows)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cases", nargs="+")
    ap.add_argument("--factors", nargs="+", type=float, default=[1.5, 2, 3, 4, 6, 8, 12, 16, 24, 32])
    ap.add_argument("--end-time", type=float, default=None)
    args = ap.parse_args()
    for path in args.cases:
        base, rows, best = probe(path, args.factors, args.end_time)
        print(f"{path}: automatic dt {base.dt:.4g} s ({base.dt_source}); largest stable probed "
              f"{best if best is not None else float('nan'):.4g} s = {(best or 0) / base.dt:.3g} x automatic")
        for name, dt, status, err, pen, ref in rows:
            r = f", reference error {ref[0]:+.2%}" if ref else ""
            print(f"  {name:>6}  dt {dt:.4g} s  {status:<14} balance {err:.3g}  deepest {pen:.3g}{r}")


if __name__ == "__main__":
    main()
