#!/usr/bin/env python
"""Error against run time for a shipped parrbsm case with an analytic [reference]:

    python validation/error_vs_runtime/run.py CASE [--safety 0.9 0.5 0.25 0.1] [--stiffness 0.1 1 10]

runs CASE at each dt (as the fraction `safety` of the stability bound, stiffness factor 1) and at
each stiffness factor (the penalty factor of the contacts, `[contact] penalty`, in scenes with
loose blocks; of the bonds, `[model] penalty`, otherwise; at the case's own safety), measures the
error against the reference (the largest |relative error| over its rows) and the wall time of the
time loop, prints the table and writes CASE.md and CASE.png (log-log work-precision plot) under
validation/error_vs_runtime/.

Bond penalties other than 1 change the material (an RBSM with p = 1 is the elastic continuum);
the sweep shows what they cost in accuracy against what they save or cost in dt.
"""

import argparse
import copy
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def measure(case, workdir):
    from parrbsm.run.reference import check_reference
    from parrbsm.io.results import Results
    from parrbsm.run.simulation import run_case

    from parrbsm.errors import CaseError

    s = run_case(case, out=Path(workdir) / f"{case['name']}.h5", overwrite=True)  # one file per sweep point
    try:
        rows = check_reference(case, Results(s.output))
        err, why = max(abs(r["error"]) for r in rows), ""
    except CaseError as exc:  # e.g. a softer lattice whose wave has not reached the gauge yet
        rows, err, why = [], float("nan"), str(exc).split("] ")[-1]
    return {"dt": s.dt, "bound": s.dt_bound, "steps": s.steps, "wall": s.wall, "error": err, "rows": rows,
            "why": why}


def sweep(case, safeties, stiffnesses, log=print):
    loose = _has_contacts(case)
    where = "contact penalty" if loose else "bond penalty"
    from parrbsm.run.simulation import run_case
    base = run_case(case, out=False, steps=3)  # also loads the numba caches outside the timings
    case = copy.deepcopy(case)
    if case["time"]["steps"] is not None:  # the same simulated time for every dt
        case["time"]["end_time"], case["time"]["steps"] = case["time"]["steps"] * base.dt, None
    pts = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind, values in (("dt", safeties), ("stiffness", stiffnesses)):
            for v in values:
                c = copy.deepcopy(case)
                if kind == "dt":
                    c["time"]["safety"] = v
                elif loose:
                    c["contact"]["penalty"] = c["contact"]["penalty"] * v
                    for cp in c["contact_pairs"]:
                        cp["penalty"] = cp["penalty"] * v
                else:
                    c["model"]["penalty"] = c["model"]["penalty"] * v
                r = measure(c, tmp)
                r.update(sweep=kind, value=v)
                pts.append(r)
                log(f"  {case['name']}: {kind:9s} {('safety' if kind == 'dt' else where):15s} {v:<6g} "
                    f"dt = {r['dt']:.4g} s, {r['steps']} steps, wall {r['wall']:.3f} s, error {r['error']:.3e} "
                    f"{r['why']}")
    return where, pts


def _has_contacts(case):
    from parrbsm.model.build import build_model
    return build_model(case).contacts is not None


def plot(name, where, pts, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from parrbsm.io.plots import save, work_precision_axes

    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    for kind, marker, label in (("dt", "o-", "dt sweep (fraction of the bound)"), ("stiffness", "s:", f"{where} sweep")):
        sel = sorted((p for p in pts if p["sweep"] == kind and p["error"] == p["error"]), key=lambda p: p["wall"])
        ax.loglog([p["wall"] for p in sel], [max(p["error"], 1e-16) for p in sel], marker, label=label)
        for p in sel:
            ax.annotate(f"{p['value']:g}", (p["wall"], max(p["error"], 1e-16)), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
    work_precision_axes(ax, f"{name}: error against run time")
    save(fig, path)


def main(argv=None):
    ap = argparse.ArgumentParser(description="error against run time for a shipped case with a reference")
    ap.add_argument("case", help="a case file or the name of a shipped case (it must have a [reference])")
    ap.add_argument("--safety", nargs="+", type=float, default=[0.9, 0.5, 0.25, 0.1])
    ap.add_argument("--stiffness", nargs="+", type=float, default=[0.1, 1.0, 10.0])
    ap.add_argument("--out", default=str(ROOT / "validation" / "error_vs_runtime"))
    args = ap.parse_args(argv)
    from parrbsm.model.case import load_case
    from parrbsm.model.cases import find_case
    from parrbsm.errors import CaseError
    try:
        case = load_case(find_case(args.case))
        if not case.get("reference"):
            raise CaseError(case["source"], "reference", "the case has no [reference] to measure an error against")
        bad = [v for v in args.safety if not 0 < v <= 1]
        if bad:
            raise CaseError("command line", "--safety", f"fractions of the bound must be in (0, 1], got {bad}")
        if any(v <= 0 for v in args.stiffness):
            raise CaseError("command line", "--stiffness", "factors must be > 0")
    except CaseError as exc:
        print(f"error_vs_runtime: error: {exc}", file=sys.stderr)
        return 2
    where, pts = sweep(case, args.safety, args.stiffness)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    plot(case["name"], where, pts, out / f"{case['name']}.png")
    lines = [f"# {case['name']}: error against run time", "",
             f"`python validation/error_vs_runtime/run.py {args.case}`; error = largest |relative error| over the "
             f"reference rows ({', '.join(r['observable'] for r in next(p for p in pts if p['rows'])['rows'])}), "
             f"over {pts[0]['steps'] * pts[0]['dt']:.4g} s of simulated time.", "",
             "| sweep | value | dt [s] | steps | wall [s] | error |", "|---|---:|---:|---:|---:|---:|"]
    for p in pts:
        lab = "safety" if p["sweep"] == "dt" else where
        err = f"{p['error']:.3e}" if p["error"] == p["error"] else f"not measurable: {p['why']}"
        lines.append(f"| {lab} | {p['value']:g} | {p['dt']:.4g} | {p['steps']} | {p['wall']:.3f} | {err} |")
    lines += ["", f"![{case['name']}]({case['name']}.png)", ""]
    tmp = out / f"{case['name']}.md.part"
    tmp.write_text("\n".join(lines))
    tmp.replace(out / f"{case['name']}.md")
    print("\n".join(lines[4:-2]))
    print(f"wrote {out / (case['name'] + '.md')} and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
