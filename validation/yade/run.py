#!/usr/bin/env python
"""YADE cross-check: run every case of validation/yade in YADE and parrbsm, compare them with each
other and with the analytic solution, sweep dt and the contact stiffness for each code's error
against its run time, and write validation/yade/REPORT.md with PNG plots beside it.

    python validation/yade/run.py                 # everything (about ten minutes here)
    python validation/yade/run.py --cases slide collide --no-sweep
    python validation/yade/run.py --write-twins   # refresh validation/yade/twins/*.toml only

Needs the `yade` program (Debian: apt-get update && apt-get install -y yade).
"""

import argparse
import datetime
import json
import math
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
HERE = ROOT / "validation" / "yade"
sys.path.insert(0, str(HERE))

import compare  # noqa: E402
import mapping  # noqa: E402
import observables  # noqa: E402

FRACTIONS = (0.8, 0.4, 0.2, 0.1)
YOUNGS = (1.0e8, 1.0e9, 1.0e10)


def write_twins():
    """The parrbsm twin of every run at the base parameters, as shipped case files."""
    out = HERE / "twins"
    out.mkdir(exist_ok=True)
    paths = []
    for case, variants in mapping.RUNS.items():
        for v in variants:
            s = mapping.scene(case, variant=v)
            p = out / f"{s['name']}.toml"
            p.write_text(mapping.twin_case(s, safety=mapping.BASE_FRACTION[case]))
            paths.append(p)
    return paths


def _fmt(x):
    if x is None:
        return ""
    if isinstance(x, float) and (math.isnan(x) or math.isinf(x)):
        return str(x)
    return f"{x:.6g}"


def _rel(a, b):
    if b is None or a is None:
        return None
    if b == 0:
        return a - b
    return (a - b) / abs(b)


def _pct(x, absolute=False):
    if x is None:
        return ""
    return f"{x:.3g}" if absolute else f"{x:+.3%}"


def observable_table(r):
    """Markdown rows: observable, parrbsm, YADE, difference, analytic, errors."""
    p, y, ref = r["parrbsm"]["observables"], r["yade"]["observables"], r["analytic"]
    rows = ["| observable | parrbsm | YADE | parrbsm - YADE | analytic | parrbsm error | YADE error |",
            "|---|---:|---:|---:|---:|---:|---:|"]
    for k in p:
        a = ref.get(k)
        zero = a == 0.0  # differences and errors of quantities that should vanish are absolute
        diff = _pct(p[k] - y[k], True) if zero else _pct(_rel(p[k], y[k]))
        rows.append(f"| {k} | {_fmt(p[k])} | {_fmt(y[k])} | {diff} | {_fmt(a)} | "
                    f"{_pct(_rel(p[k], a), zero)} | {_pct(_rel(y[k], a), zero)} |")
    return rows


def plot_trajectories(r, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    s = r["scene"]
    name = s["name"]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    trs = {"parrbsm": r["parrbsm"]["trajectory"], "YADE": r["yade"]["trajectory"]}
    style = {"parrbsm": dict(color="C0", lw=2.0), "YADE": dict(color="C3", lw=1.2, ls="--")}
    if name.startswith("slide"):
        b = s["block"]
        for code, tr in trs.items():
            t = np.array(tr["time"])
            x = np.array(tr["x"])[:, b] - tr["x"][0][b]
            ax.plot(t, x, label=code, **style[code])
        t = np.linspace(0, s["end_time"], 200)
        ref = observables.analytic(s)
        a = ref.get("acceleration [m/s^2]", 0.0)
        ax.plot(t, 0.5 * a * t ** 2, color="k", lw=0.8, label="analytic (rigid, Coulomb)")
        ax.set_ylabel("distance slid [m]")
    elif name == "collide":
        kn, _ = mapping.parrbsm_contact(s)
        m = s["rho"] * 1.0 * s["thickness"]
        w = math.sqrt(kn * s["thickness"] * s["contact_length"] / (m / 2))
        for code, tr in trs.items():
            t = np.array(tr["time"])
            v = np.array(tr["vx"])
            ax.plot(t * 1e3, v[:, 0], label=f"{code} block 0", **style[code])
            ax.plot(t * 1e3, v[:, 1], **style[code])
        t = np.linspace(0, s["end_time"], 2000)
        tau = np.clip(t - 0.05, 0.0, math.pi / w)
        ax.plot(t * 1e3, np.cos(w * tau), "k", lw=0.8, label="analytic (linear spring)")
        ax.plot(t * 1e3, -np.cos(w * tau), "k", lw=0.8)
        ax.set_xlim(45, 60)
        ax.set_ylabel("velocity [m/s]")
        ax.set_xlabel("time [ms]")
    elif name.startswith("rocking"):
        from scipy.integrate import solve_ivp
        b = s["block"]
        for code, tr in trs.items():
            ax.plot(tr["time"], np.degrees(s["theta0"] + np.array(tr["rot"])[:, b]), label=code, **style[code])
        a = mapping.ROCK_ALPHA
        p2 = 3 * 9.81 / (4 * 0.5 * math.hypot(mapping.ROCK_B, mapping.ROCK_H))
        stop = (lambda t, y: y[0]) if s["theta0"] < a else (lambda t, y: y[0] - math.pi / 2)
        stop.terminal = True
        sol = solve_ivp(lambda t, y: [y[1], -p2 * math.sin(a - y[0])], [0, s["end_time"]], [s["theta0"], 0.0],
                        events=stop, rtol=1e-10, atol=1e-12, max_step=1e-3)
        ax.plot(sol.t, np.degrees(sol.y[0]), "k", lw=0.8, label="rigid block on its corner (Housner)")
        ax.axhline(math.degrees(a), color="0.6", lw=0.6, ls=":")
        ax.set_ylabel("tilt [deg]")
    elif name in ("stack", "wall"):
        keys = [k for k in r["analytic"] if k.startswith("joint") or k.startswith("settlement")]
        x = np.arange(len(keys))
        for off, (code, rec) in zip((-0.2, 0.2), (("parrbsm", r["parrbsm"]), ("YADE", r["yade"]))):
            vals = [abs(rec["observables"][k]) for k in keys]
            ax.bar(x + off, vals, width=0.4, label=code, color=style[code]["color"])
        ax.plot(x, [abs(r["analytic"][k]) for k in keys], "k_", ms=30, mew=1.5, label="analytic")
        ax.set_xticks(x, [k.split(" [")[0] for k in keys], rotation=20, fontsize=8)
        ax.set_ylabel("normal force [N]" if name == "stack" else "settlement [m]")
    if name not in ("stack", "wall", "collide"):
        ax.set_xlabel("time [s]")
    ax.set_title(f"{name}: parrbsm and YADE")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def sweep(case, variant, small=False, fractions=FRACTIONS, youngs=YOUNGS, log=print):
    """Error against wall time for each code: dt fractions at Y = 1e9, then Y at the base fraction."""
    pts = []
    base = mapping.BASE_FRACTION[case]
    plan = [(mapping.Y, f, "dt") for f in fractions] + [(y, base, "stiffness") for y in youngs]
    for young, frac, kind in plan:
        s = mapping.scene(case, young=young, small=small, variant=variant)
        for code, runner in (("parrbsm", compare.run_parrbsm), ("YADE", compare.run_yade)):
            rec = runner(case, variant, young, frac, small)
            err = observables.case_error(s, rec["observables"])
            pts.append({"code": code, "sweep": kind, "young": young, "fraction": frac, "dt": rec["dt"],
                        "steps": rec["steps"], "wall": rec["wall"], "error": err})
            log(f"  {s['name']:15s} {code:7s} {kind:9s} Y = {young:.0e} dt = {frac:g} x bound = {rec['dt']:.3g} s: "
                f"error {err:.3e}, wall {rec['wall']:.2f} s")
    return pts


def plot_work_precision(case, sweeps, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from parrbsm.io.plots import save, work_precision_axes

    fig, axes = plt.subplots(1, len(sweeps), figsize=(5.2 * len(sweeps), 4.0), squeeze=False)
    for ax, (name, pts) in zip(axes[0], sweeps.items()):
        for code, color in (("parrbsm", "C0"), ("YADE", "C3")):
            for kind, marker, ls in (("dt", "o", "-"), ("stiffness", "s", ":")):
                # a run whose observable never happened (the block did not return in time) has no error
                sel = [p for p in pts if p["code"] == code and p["sweep"] == kind and math.isfinite(p["error"])]
                sel.sort(key=lambda p: p["wall"])
                err = [max(p["error"], 1e-16) for p in sel]
                ax.loglog([p["wall"] for p in sel], err, marker=marker, ls=ls, color=color,
                          label=f"{code}, {'dt sweep' if kind == 'dt' else 'Y sweep'}")
                for p, e in zip(sel, err):
                    lab = f"{p['fraction']:g}" if kind == "dt" else f"{p['young']:.0e}"
                    ax.annotate(lab, (p["wall"], e), fontsize=6, xytext=(3, 3), textcoords="offset points")
        work_precision_axes(ax, f"{name}: work-precision")
    save(fig, path)


def sweep_table(pts):
    rows = ["| code | sweep | Y [Pa] | dt / bound | dt [s] | steps | wall [s] | error |",
            "|---|---|---:|---:|---:|---:|---:|---:|"]
    for p in pts:
        err = f"{p['error']:.3e}" if math.isfinite(p["error"]) else "not observed within the run"
        rows.append(f"| {p['code']} | {p['sweep']} | {p['young']:.0e} | {p['fraction']:g} | {p['dt']:.3g} | "
                    f"{p['steps']} | {p['wall']:.3f} | {err} |")
    return rows


def yade_version():
    try:
        out = subprocess.run([compare.yade_program(), "--version"], capture_output=True, text=True, timeout=60)
        return out.stdout.strip().splitlines()[0]
    except Exception:  # noqa: BLE001 - the report says unknown
        return "unknown"


def main(argv=None, prog=None):
    ap = argparse.ArgumentParser(prog=prog, description="YADE cross-check: both codes on the cases of "
                                 "validation/yade, against each other and the analytic solutions; writes REPORT.md")
    ap.add_argument("--cases", nargs="+", choices=list(mapping.RUNS), default=list(mapping.RUNS))
    ap.add_argument("--no-sweep", action="store_true", help="comparison runs only, no error-vs-run-time sweep")
    ap.add_argument("--small", action="store_true", help="the tests' short versions")
    ap.add_argument("--out", default=str(HERE), help="folder for REPORT.md, the plots and results.json")
    ap.add_argument("--write-twins", action="store_true", help="write validation/yade/twins/*.toml and stop")
    args = ap.parse_args(argv)
    if args.write_twins:
        for p in write_twins():
            print(f"wrote {p.relative_to(ROOT)}")
        return 0
    if compare.yade_program() is None:
        print(f"validate_yade: {compare.MISSING}", file=sys.stderr)
        return 2
    import parrbsm

    write_twins()
    compare.warm_up()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, sweeps = {}, {}
    for case in args.cases:
        sweeps[case] = {}
        for v in mapping.RUNS[case]:
            r = compare.run_both(case, v, fraction=mapping.BASE_FRACTION[case], small=args.small)
            name = r["scene"]["name"]
            results[name] = r
            print(f"{name}: error parrbsm {r['error']['parrbsm']:.3e} (wall {r['parrbsm']['wall']:.2f} s), "
                  f"YADE {r['error']['yade']:.3e} (wall {r['yade']['wall']:.2f} s)")
            plot_trajectories(r, out / f"{name}.png")
            if not args.no_sweep:
                sweeps[case][name] = sweep(case, v, small=args.small)
        if sweeps[case]:
            plot_work_precision(case, sweeps[case], out / f"{case}_work_precision.png")

    lines = ["# YADE cross-check report", "",
             f"Written by `python validation/yade/run.py{' --small' if args.small else ''}"
             f"{' --no-sweep' if args.no_sweep else ''}` on {datetime.date.today()}: parrbsm {parrbsm.__version__}, "
             f"{yade_version()} (Debian package, `yade -n -j1`), {platform.machine()}, one core each. "
             "Parameters and their mapping: `validation/yade/mapping.py` (and README.md here); "
             "observables and analytic solutions: `validation/yade/observables.py`.", "",
             "Wall times are those of the time loop (YADE: `O.run`; parrbsm: the run without set-up); "
             "YADE's start-up adds about a second per run, parrbsm's set-up and numba cache loading "
             "about half a second.", "",
             "## Summary", "",
             "| run | primary observable | parrbsm | YADE | parrbsm - YADE | analytic | parrbsm error | YADE error | "
             "dt / bound | parrbsm wall [s] | YADE wall [s] |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, r in results.items():
        s = r["scene"]
        key = observables.PRIMARY[name] or "largest error over " + ("joints" if name == "stack" else "courses")
        if observables.PRIMARY[name]:
            pv, yv, av = r["parrbsm"]["observables"][key], r["yade"]["observables"][key], r["analytic"].get(key)
        else:
            pv, yv, av = None, None, None
        zero = av == 0.0
        frac = mapping.BASE_FRACTION[s["name"].split("_")[0]]
        ep, ey = r["error"]["parrbsm"], r["error"]["yade"]
        diff = _pct(pv - yv, True) if zero else _pct(_rel(pv, yv))
        lines.append(f"| {name} | {key} | {_fmt(pv)} | {_fmt(yv)} | {diff} | {_fmt(av)} | "
                     f"{ep:.2e} | {ey:.2e} | {frac:g} | {r['parrbsm']['wall']:.3f} | {r['yade']['wall']:.3f} |")
    lines += ["", "Errors are relative to the analytic value (the sticking block: drift in block sizes; "
              "the stack and the wall: the largest relative error over the joints or courses).", ""]
    for case in args.cases:
        lines += [f"## {case}", ""]
        for v in mapping.RUNS[case]:
            name = mapping.scene(case, variant=v)["name"]
            r = results[name]
            doc = (HERE / f"yade_{case}.py").read_text().split('"""')[1].replace("\n", " ").replace("YADE: ", "")
            lines += [f"### {name}", "", doc, "",
                      f"dt: parrbsm {r['parrbsm']['dt']:.4g} s ({r['parrbsm']['steps']} steps, bound "
                      f"{r['parrbsm']['dt_bound']:.4g} s), YADE {r['yade']['dt']:.4g} s ({r['yade']['steps']} steps, "
                      f"bound {r['yade']['dt_bound']:.4g} s); wall: parrbsm {r['parrbsm']['wall']:.3f} s, "
                      f"YADE {r['yade']['wall']:.3f} s.", ""]
            lines += observable_table(r)
            lines += ["", f"![{name}]({name}.png)", ""]
            if sweeps.get(case, {}).get(name):
                lines += ["Error against run time (dt at fractions of each code's own bound with Y = 1e9; "
                          f"then Y at dt = {mapping.BASE_FRACTION[case]:g} x bound):", ""]
                lines += sweep_table(sweeps[case][name]) + [""]
        if sweeps.get(case):
            lines += [f"![{case} work-precision]({case}_work_precision.png)", ""]
    notes = HERE / "REPORT_NOTES.md"
    if notes.exists():
        lines += [notes.read_text()]
    tmp = out / "REPORT.md.part"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(out / "REPORT.md")
    slim = {n: {"analytic": r["analytic"], "error": r["error"],
                **{c: {k: v for k, v in r[c].items() if k != "trajectory"} for c in ("parrbsm", "yade")}}
            for n, r in results.items()}
    (out / "results.json").write_text(json.dumps({"runs": slim, "sweeps": sweeps}, indent=1, default=str))
    print(f"wrote {out / 'REPORT.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
