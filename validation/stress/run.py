#!/usr/bin/env python
"""Stress suite: stiff and extreme scenes, each run at the automatic time step to an outcome.

    python validation/stress/run.py                  # everything (a few minutes, plus the 10^6-step run)
    python validation/stress/run.py --family impact  # one family
    python validation/stress/run.py --no-long        # without the 10^6-step run
    python validation/stress/run.py --penalty-table  # dt and wall time against the penalty factor p

For every run: the automatic dt and what set it (bonds, contacts or the speed bound), the stiffness
bound, steps, the largest energy balance error, the deepest contact penetration (fraction of the
smaller block's size) and the outcome: stable, refused at set-up (with its message), or stopped by
the solver (with its message). A run that reports success although its output holds a non-finite
state or an energy error beyond the tolerance counts as FAILED, and so does the suite (exit 1).
Writes validation/stress/STRESS.md (and penalty.png for --penalty-table).
"""

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

from parrbsm.run.outcome import run_outcome

ROCK = """
[materials.rock]
E = {E!r}
nu = 0.2
rho = {rho!r}
"""


def box(x0, y0, w, h, material=None):
    m = f'\nmaterial = "{material}"' if material else ""
    return f"[[block]]\nvertices = [[{x0!r}, {y0!r}], [{x0 + w!r}, {y0!r}], [{x0 + w!r}, {y0 + h!r}], [{x0!r}, {y0 + h!r}]]{m}\n"


def ground(w=10.0, h=1.0, x0=None):
    return box(-w / 2 if x0 is None else x0, -h, w, h)


def head(name):
    return f'[case]\nname = "{name}"\n'


def out(frames=20, end=None):
    return "[output]\nvertices = false\n" + (f"interval = {end / frames!r}\n" if end else "")


# ---------------------------------------------------------------------------------------------
# families: each yields (label, case text, steps or None, end time or None)

def stiff():
    for p in (1.0, 1e2, 1e4, 1e6):
        yield (f"bonded cantilever 20 x 4, bond penalty p = {p:g}",
               head("stiff_bonds") + '[geometry]\nkind = "grid"\nsize = [2.0, 0.4]\ncells = [20, 4]\n'
               + ROCK.format(E=1e9, rho=2000.0) + f"[model]\npenalty = {p!r}\n[gravity]\ng = [0.0, -9.81]\n"
               "[[fixed]]\nselect = { box = [0.0, 0.0, 0.1, 0.4] }\n[time]\nsteps = 3000\n" + out(), None, None)
    for p in (1.0, 1e3, 1e6):
        yield (f"loose stack of 5, contact penalty p = {p:g}",
               head("stiff_contacts") + ground() + "".join(box(0.0, 0.5 * k, 1.0, 0.5) for k in range(5))
               + ROCK.format(E=1e9, rho=2000.0) + f"[contact]\npenalty = {p!r}\nrestitution = 0.5\n"
               "[gravity]\ng = [0.0, -9.81]\n[[fixed]]\nselect = { ids = [0] }\n[time]\nsteps = 3000\n" + out(),
               None, None)
    for E in (1e10, 1e12):
        yield (f"bonded 1 mm blocks, E = {E:g} Pa",
               head("small_stiff") + '[geometry]\nkind = "grid"\nsize = [0.01, 0.004]\ncells = [10, 4]\n'
               + ROCK.format(E=E, rho=2500.0) + "[gravity]\ng = [0.0, -9.81]\n"
               "[[edge_load]]\nselect = { box = [0.0099, 0.0, 0.0101, 0.004] }\ntraction = [0.0, -1.0e6]\n"
               "[[fixed]]\nselect = { box = [0.0, 0.0, 0.001, 0.004] }\n[time]\nsteps = 3000\n" + out(), None, None)
        yield (f"loose 1 mm blocks hitting the ground at 1 m/s, E = {E:g} Pa",
               head("small_loose") + box(-0.01, -0.002, 0.02, 0.002) + box(0.0, 1e-5, 0.001, 0.001)
               + box(0.002, 2e-5, 0.001, 0.0005) + ROCK.format(E=E, rho=2500.0)
               + "[contact]\nrestitution = 0.3\n[gravity]\ng = [0.0, -9.81]\n[[fixed]]\nselect = { ids = [0] }\n"
               "[[initial_velocity]]\nselect = { ids = [1, 2] }\nvelocity = [0.0, -1.0]\n"
               "[time]\nsteps = 20000\n" + out(), None, None)


def contrast():
    for ratio in (1e2, 1e4, 1e6):
        yield (f"bonded row heavy-light-heavy, density ratio {ratio:g}",
               head("mass_ratio") + '[geometry]\nkind = "grid"\nsize = [3.0, 1.0]\ncells = [3, 1]\nmaterial = "rock"\n'
               + ROCK.format(E=1e9, rho=2000.0) + f"[materials.light]\nE = 1.0e9\nnu = 0.2\nrho = {2000.0 / ratio!r}\n"
               '[[material_region]]\nselect = { ids = [1] }\nmaterial = "light"\n'
               "[[initial_velocity]]\nselect = { ids = [0] }\nvelocity = [1.0, 0.0]\n[time]\nsteps = 3000\n" + out(),
               None, None)
        yield (f"loose heavy block on a light one, mass ratio {ratio:g}",
               head("mass_ratio_loose") + box(-5.0, -1.0, 10.0, 1.0, "rock") + box(0.0, 0.0, 1.0, 0.5, "light")
               + box(0.0, 0.5, 1.0, 0.5, "rock")
               + ROCK.format(E=1e9, rho=2000.0) + f"[materials.light]\nE = 1.0e9\nnu = 0.2\nrho = {2000.0 / ratio!r}\n"
               "[contact]\nrestitution = 0.3\n[gravity]\ng = [0.0, -9.81]\n[[fixed]]\nselect = { ids = [0] }\n"
               "[time]\nsteps = 5000\n" + out(), None, None)
    for aspect in (10.0, 1e2, 1e3):
        t = 1.0 / aspect
        yield (f"loose sliver 1 x {t:g} m (aspect {aspect:g}) dropped flat and tilted",
               head("sliver") + ground() + box(0.0, 0.01, 1.0, t)
               + ROCK.format(E=1e9, rho=2000.0) + "[contact]\nrestitution = 0.3\n[gravity]\ng = [0.0, -9.81]\n"
               "[[fixed]]\nselect = { ids = [0] }\n[[initial_velocity]]\nselect = { ids = [1] }\n"
               "velocity = [0.0, -1.0]\nangular = 0.5\n[time]\nend_time = 0.3\n" + out(end=0.3), None, None)
        yield (f"bonded sliver row 1 x {t:g} m cells (aspect {aspect:g})",
               head("sliver_bonds") + f'[geometry]\nkind = "grid"\nsize = [1.0, {3 * t!r}]\ncells = [1, 3]\n'
               + ROCK.format(E=1e9, rho=2000.0) + "[gravity]\ng = [0.0, -9.81]\n"
               f"[[fixed]]\nselect = {{ box = [0.0, 0.0, 1.0, {0.9 * t!r}] }}\n[time]\nsteps = 3000\n" + out(),
               None, None)
    yield ("sizes 1e-3 to 1e3 of the median in one scene (1 km ground, 1 m blocks, 1 mm pebble)",
           head("size_range") + box(-500.0, -1000.0, 1000.0, 1000.0) + box(0.0, 0.0, 1.0, 1.0) + box(1.5, 0.0, 1.0, 1.0)
           + box(0.4, 1.0005, 0.001, 0.001) + ROCK.format(E=1e9, rho=2000.0)
           + "[contact]\nrestitution = 0.3\n[gravity]\ng = [0.0, -9.81]\n[[fixed]]\nselect = { ids = [0] }\n"
           "[time]\nsteps = 5000\n" + out(), None, None)


def impact():
    for v in (10.0, 100.0, 1000.0):
        for E in (1e9, 1e12):
            yield (f"head-on impact at {v:g} m/s each, E = {E:g} Pa",
                   head("impact") + box(0.0, 0.0, 1.0, 1.0) + box(1.1, 0.0, 1.0, 1.0) + ROCK.format(E=E, rho=2000.0)
                   + f"[[initial_velocity]]\nselect = {{ ids = [0] }}\nvelocity = [{v!r}, 0.0]\n"
                   f"[[initial_velocity]]\nselect = {{ ids = [1] }}\nvelocity = [{-v!r}, 0.0]\n"
                   f"[time]\nend_time = {0.1 / v + 0.01 * math.sqrt(1e9 / E)!r}\n" + out(end=0.1 / v + 0.01), None, None)
    n = 100
    yield (f"block dropped from 1 m onto a stack {n} blocks high",
           head("tall_stack") + ground() + "".join(box(0.0, 0.5 * k, 1.0, 0.5) for k in range(n))
           + box(0.0, 0.5 * n + 1.0, 1.0, 0.5) + ROCK.format(E=1e9, rho=2000.0)
           + "[contact]\nrestitution = 0.5\n[gravity]\ng = [0.0, -9.81]\n[[fixed]]\nselect = { ids = [0] }\n"
           "[time]\nend_time = 0.6\n" + out(end=0.6), None, None)
    for w in (100.0, 1000.0, 1e4):
        yield (f"square spinning at {w:g} rad/s lands on the ground",
               head("spin") + ground() + box(0.0, 0.05, 0.5, 0.5) + ROCK.format(E=1e9, rho=2000.0)
               + "[contact]\nrestitution = 0.5\n[gravity]\ng = [0.0, -9.81]\n[[fixed]]\nselect = { ids = [0] }\n"
               f"[[initial_velocity]]\nselect = {{ ids = [1] }}\nvelocity = [0.0, -1.0]\nangular = {w!r}\n"
               "[time]\nend_time = 0.2\n" + out(end=0.2), None, None)


def friction():
    for phi, coh, slope in ((0.0, 0.0, 30.0), (89.0, 0.0, 60.0), (20.0, 0.0, 30.0), (0.0, 1.0e9, 60.0)):
        b = math.radians(slope)
        yield (f"block on a {slope:g} deg slope, friction {phi:g} deg, cohesion {coh:g} Pa",
               head("slope") + ground() + box(0.0, 0.0, 1.0, 0.5) + ROCK.format(E=1e9, rho=2000.0)
               + f"[contact]\nfriction = {phi!r}\ncohesion = {coh!r}\nrestitution = 0.3\n"
               f"[gravity]\ng = [{9.81 * math.sin(b)!r}, {-9.81 * math.cos(b)!r}]\n"
               "[[fixed]]\nselect = { ids = [0] }\n[time]\nend_time = 0.5\n" + out(end=0.5), None, None)
    for ft, c in ((0.0, 0.0), (1.0e12, 1.0e12)):
        yield (f"bonded wall of bricks, bond strength f_t = {ft:g} Pa, c = {c:g} Pa",
               head("strength") + '[geometry]\nkind = "bricks"\nbrick = [0.5, 0.25]\ncourses = 6\nbricks_per_course = 4\n'
               + ROCK.format(E=1e9, rho=2000.0).rstrip() + f"\ntensile_strength = {ft!r}\ncohesion = {c!r}\nfriction = 30.0\n"
               "[contact]\nrestitution = 0.3\n[gravity]\ng = [0.0, -9.81]\n"
               "[[edge_load]]\nselect = { box = [-0.01, 0.0, 0.01, 1.5] }\ntraction = [2.0e4, 0.0]\n"
               "[[fixed]]\nselect = { box = [-1.0, 0.0, 3.0, 0.25] }\n[time]\nend_time = 0.3\n" + out(end=0.3),
               None, None)


def long_run():
    text = (ROOT / "cases" / "voronoi_vibration.toml").read_text()
    text = text.replace("[output]", "[output]\nvertices = false\ninterfaces = false\n", 1)
    yield ("undamped bonded Voronoi lattice (400 blocks), 10^6 steps", text, 1_000_000, None)


FAMILIES = {"stiff": stiff, "contrast": contrast, "impact": impact, "friction": friction, "long": long_run}
TITLES = {"stiff": "Stiff penalties", "contrast": "Mass and size contrast", "impact": "Violent dynamics",
          "friction": "Friction and cohesion extremes", "long": "Long runs"}


def fmt(x, spec=".3g"):
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def penalty_table(folder):
    """dt and wall time to a fixed simulated time against the penalty factor p: bond penalty of a
    bonded cantilever, contact penalty of a loose stack."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    T = 0.02
    scenes = {
        "bonded cantilever 20 x 4 (bond penalty)": lambda p: (
            head("penalty") + '[geometry]\nkind = "grid"\nsize = [2.0, 0.4]\ncells = [20, 4]\n'
            + ROCK.format(E=1e9, rho=2000.0) + f"[model]\npenalty = {p!r}\n[gravity]\ng = [0.0, -9.81]\n"
            f"[[fixed]]\nselect = {{ box = [0.0, 0.0, 0.1, 0.4] }}\n[time]\nend_time = {T!r}\n" + out(end=T)),
        "loose stack of 5 (contact penalty)": lambda p: (
            head("penalty") + ground() + "".join(box(0.0, 0.5 * k, 1.0, 0.5) for k in range(5))
            + ROCK.format(E=1e9, rho=2000.0) + f"[contact]\npenalty = {p!r}\nrestitution = 0.5\n"
            "[gravity]\ng = [0.0, -9.81]\n[[fixed]]\nselect = { ids = [0] }\n"
            f"[time]\nend_time = {T!r}\n" + out(end=T)),
    }
    ps = (1.0, 10.0, 1e2, 1e3, 1e4, 1e5, 1e6)
    run_outcome(scenes["loose stack of 5 (contact penalty)"](1.0), "warm-up")  # numba caches out of the timings
    lines = ["## dt and wall time against the penalty factor", "",
             f"`python validation/stress/run.py --penalty-table`: E = 1 GPa, to t = {T} s of simulated time, at the "
             "automatic dt (symplectic Euler, explicit: dt ~ 1/sqrt(p), so the wall time ~ sqrt(p)).", "",
             "| scene | p | dt [s] | steps | wall [s] | wall / wall(p = 1) | outcome |",
             "|---|---:|---:|---:|---:|---:|---|"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.9))
    for c, (label, make) in enumerate(scenes.items()):
        rows = []
        for p in ps:
            r = run_outcome(make(p), "penalty")
            rows.append(r)
            print(f"  {label}, p = {p:g}: dt = {r['dt']:.4g} s, {r['steps']} steps, wall {r['wall']:.2f} s, {r['outcome']}")
            lines.append(f"| {label} | {p:g} | {r['dt']:.4g} | {r['steps']} | {r['wall']:.3f} | "
                         f"{r['wall'] / rows[0]['wall']:.3g} | {r['outcome']} |")
        ax[0].loglog(ps, [r["dt"] for r in rows], "o-", color=f"C{c}", label=label)
        ax[0].loglog(ps, [rows[0]["dt"] / math.sqrt(p) for p in ps], ":", color=f"C{c}")
        ax[1].loglog(ps, [r["wall"] for r in rows], "s-", color=f"C{c}", label=label)
        ax[1].loglog(ps, [rows[0]["wall"] * math.sqrt(p) for p in ps], ":", color=f"C{c}")
    ax[0].set_ylabel("automatic dt [s] (dotted: dt(1) / sqrt(p))")
    ax[1].set_ylabel(f"wall time to t = {T} s [s] (dotted: sqrt(p))")
    for a in ax:
        a.set_xlabel("penalty factor p")
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7)
    fig.suptitle("the cost of a stiff penalty in the explicit scheme")
    fig.tight_layout()
    fig.savefig(folder / "penalty.png", dpi=110)
    plt.close(fig)
    lines += ["", "![dt against p](penalty.png)", ""]
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description="stiff and extreme scenes at the automatic dt, each to an outcome")
    ap.add_argument("--family", nargs="+", choices=list(FAMILIES), default=list(FAMILIES))
    ap.add_argument("--no-long", action="store_true", help="leave out the 10^6-step run")
    ap.add_argument("--penalty-table", action="store_true", help="only the dt / wall time against p table")
    ap.add_argument("--out", default=str(ROOT / "validation" / "stress"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.penalty_table:
        lines = penalty_table(out)
        (out / "PENALTY.md").write_text("\n".join(lines))
        print(f"wrote {out / 'PENALTY.md'}")
        return 0
    fams = [f for f in args.family if not (args.no_long and f == "long")]
    lines = ["# Stress suite", "", f"`python validation/stress/run.py{' --no-long' if args.no_long else ''}`; "
             "every run at the automatic dt (safety 0.9 of the bound). dt source: what set dt (the stiffness bound of "
             "the bonds or contacts, or the speed bound); energy error: largest |balance error| / largest energy "
             "(the solver's ledger); energy gain: energy the written frames show created, kinetic plus gravity "
             "potential above their start over the energy in play, independent of the ledger (- where loads or "
             "prescribed motion put energy in); penetration: deepest contact overlap / the smaller block's size (bounding diameter).", ""]
    failed = 0
    for fam in fams:
        lines += [f"## {TITLES[fam]}", "", "| scene | outcome | dt [s] | dt source | bound [s] | steps | energy error | "
                  "energy gain | penetration | wall [s] | message |", "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---|"]
        for label, text, steps, end in FAMILIES[fam]():
            r = run_outcome(text, fam, steps=steps, end_time=end)
            failed += r["outcome"] == "FAILED"
            print(f"{fam:9s} {r['outcome']:8s} {label}: dt {fmt(r['dt'])} ({r['dt_source']}), {r['steps']} steps, "
                  f"energy {fmt(r['energy_error'])}, gain {fmt(r['energy_gain'])}, penetration {fmt(r['penetration'])}, wall {r['wall']:.2f} s"
                  + (f"\n          {r['message']}" if r["message"] else ""))
            msg = r["message"].replace("|", "/").replace("\n", " ")
            lines.append(f"| {label} | {r['outcome']} | {fmt(r['dt'])} | {r['dt_source']} | {fmt(r['dt_bound'])} | "
                         f"{r['steps']} | {fmt(r['energy_error'], '.2e')} | {fmt(r['energy_gain'], '.2e')} | "
                         f"{fmt(r['penetration'], '.2e')} | "
                         f"{r['wall']:.2f} | {msg} |")
        lines.append("")
    lines.append(f"{failed} unnoticed blow-ups." if failed else "No unnoticed blow-up: every run is stable, refused "
                 "at set-up or stopped by the solver with a message.")
    tmp = out / "STRESS.md.part"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(out / "STRESS.md")
    print(f"wrote {out / 'STRESS.md'}; {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
