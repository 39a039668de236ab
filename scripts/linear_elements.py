"""Validation figures of linear elements (`[model] element = "linear"`) against rigid blocks.

    python scripts/linear_elements.py --out validation/linear_elements.md

1. Elastic constants: a bonded Voronoi plate (E = 30 GPa, nu = 0.2) of 400, 900 and 1600 blocks
   pulled by +-1 MPa, in plane stress and plane strain, each element: the apparent E and nu from a
   linear fit of the blocks' displacements (run/reference.apparent_elastic_constants), from the
   linear static solution (run/statics.py) and, for the shipped size, from an explicit run damped
   to rest (cases/voronoi_plate.toml).
2. Cantilever convergence: the shipped cantilever (L = 4 m, H = 0.4 m, nu = 0, tip load 1 kN) on
   4, 8, 16 and 32 blocks across its height, each element: the tip deflection against Timoshenko's
   P L^3/(3 E I) + P L/(kappa G A), L from the clamp column's centroids, and the observed order.
3. The penalty p of linear elements: the cantilever on 8 blocks across and the plate's constants
   with the Voronoi generators replaced by centroids (a mesh whose dual is not orthogonal), and
   the critical dt, for p = 1.2 ... 100.
Writes a markdown report and prints it.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import parrbsm.model.build as build  # noqa: E402
from parrbsm import open_results  # noqa: E402
from parrbsm.geometry.polygons import polygon_properties  # noqa: E402
from parrbsm.model.case import load_case, parse_case  # noqa: E402
from parrbsm.physics.timestep import omega_max_bound  # noqa: E402
from parrbsm.run.reference import apparent_elastic_constants  # noqa: E402
from parrbsm.run.simulation import run_case  # noqa: E402
from parrbsm.run.statics import static_solution  # noqa: E402

PLATE = (ROOT / "cases" / "voronoi_plate.toml").read_text()
CANTILEVER = (ROOT / "cases" / "cantilever.toml").read_text()


class _Frame:
    """The last frame of a static solution in the shape apparent_elastic_constants reads."""

    def __init__(self, model, q):
        self.centroid0 = model.centroid
        self.position = q[None, :2].transpose(0, 2, 1)


def plate_text(blocks, formulation, element, penalty=None, relax=2):
    t = PLATE.replace("blocks = 900", f"blocks = {blocks}").replace('"plane_stress"', f'"{formulation}"')
    t = t.replace('element = "linear"', f'element = "{element}"' + (f"\npenalty = {penalty}" if penalty else ""))
    return t.replace("relax = 2", f"relax = {relax}") + "\n[[fixed]]\nselect = { ids = [0] }\n"


def static_constants(text):
    case = parse_case(text, "plate.toml")
    model = build.build_model(case)
    q, _ = static_solution(model)
    return apparent_elastic_constants(case, _Frame(model, q), 1.0e6)


def cantilever_text(n, element, penalty=None):
    h = 0.4 / n
    t = CANTILEVER.replace("origin = [-0.1, 0.0]", f"origin = [{-h!r}, 0.0]")
    t = t.replace("size = [4.1, 0.4]", f"size = [{4 + h!r}, 0.4]").replace("cells = [41, 4]", f"cells = [{10 * n + 1}, {n}]")
    t = t.replace("select = { box = [-0.1, 0.0, 0.0, 0.4] }", f"select = {{ box = [{-h!r}, 0.0, 0.0, 0.4] }}")
    # only the free end's edges (a box that reaches the last blocks' top and bottom edges loads them too)
    t = t.replace("select = { box = [3.99, 0.0, 4.01, 0.4] }",
                  f"select = {{ box = [{4 - h / 4!r}, 1e-6, {4 + h / 4!r}, {0.4 - 1e-6!r}] }}")
    extra = f'\nelement = "{element}"' + (f"\npenalty = {penalty}" if penalty else "")
    return t.replace('formulation = "plane_stress"', 'formulation = "plane_stress"' + extra)


def tip_error(n, element, penalty=None):
    """(deflection error against Timoshenko, model) of the static cantilever with n blocks across."""
    h = 0.4 / n
    model = build.build_model(parse_case(cantilever_text(n, element, penalty), "cantilever.toml"))
    q, _ = static_solution(model, time=10.0)  # past the load's ramp
    tip = np.flatnonzero(model.centroid[:, 0] > 4.0 - h)
    d = -np.mean(q[1, tip] - model.centroid[tip, 1] + q[2, tip] * (4.0 - model.centroid[tip, 0]))
    E, H, P, L = 1.0e9, 0.4, 1000.0, 4.0 + h / 2
    ref = P * L ** 3 / (3 * E * H ** 3 / 12) + P * L / (5 / 6 * E / 2 * H)
    return d / ref - 1.0, model


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--sizes", type=int, nargs="+", default=[400, 900, 1600])
    args = ap.parse_args(argv)
    lines = ["# Linear elements against rigid blocks", "",
             "Made by `python scripts/linear_elements.py --out validation/linear_elements.md`.", "",
             "## Elastic constants of a Voronoi plate (E = 30 GPa, nu = 0.2), static solution", "",
             "| blocks | formulation | element | E error | nu error |", "|---|---|---|---|---|"]
    for n in args.sizes:
        for form in ("plane_stress", "plane_strain"):
            for el in ("linear", "rigid"):
                E, nu = static_constants(plate_text(n, form, el))
                lines.append(f"| {n} | {form} | {el} | {E / 30e9 - 1:+.2e} | {nu / 0.2 - 1:+.2e} |")
    case = load_case(ROOT / "cases" / "voronoi_plate.toml")
    t0 = time.perf_counter()
    res = open_results(run_case(case, out=Path("/tmp") / "voronoi_plate_check.h5", quiet=True,
                                overwrite=True).output)
    wall = time.perf_counter() - t0
    E, nu = apparent_elastic_constants(case, res, 1.0e6)
    lines += ["", f"The shipped case run explicitly to rest ({wall:.1f} s): E {E / 30e9 - 1:+.2e}, "
                  f"nu {nu / 0.2 - 1:+.2e}.", "",
              "## Cantilever tip deflection against Timoshenko (static solution)", "",
              "| blocks across | element | error | observed order |", "|---|---|---|---|"]
    for el in ("linear", "rigid"):
        prev = None
        for n in (4, 8, 16, 32):
            err, _ = tip_error(n, el)
            order = f"{np.log2(abs(prev / err)):.2f}" if prev else ""
            lines.append(f"| {n} | {el} | {err:+.3e} | {order} |")
            prev = err
    lines += ["", "## The penalty p of linear elements", "",
              "| p | cantilever, 8 across | its critical dt | plate nu, generators | plate nu, centroids as sites |",
              "|---|---|---|---|---|"]
    orig = build.voronoi_blocks

    def centroid_sites(*a, **k):
        v, o, _ = orig(*a, **k)
        return v, o, polygon_properties(v, o)[1]

    for p in (1.2, 1.5, 2.0, 4.0, 10.0, 100.0):
        err, model = tip_error(8, "linear", p)
        dt = 2.0 / omega_max_bound(model)
        _, nu_g = static_constants(plate_text(400, "plane_stress", "linear", p, relax=0))
        build.voronoi_blocks = centroid_sites
        try:
            _, nu_c = static_constants(plate_text(400, "plane_stress", "linear", p, relax=0))
        finally:
            build.voronoi_blocks = orig
        lines.append(f"| {p:g} | {err:+.3e} | {dt:.3e} s | {nu_g / 0.2 - 1:+.2e} | {nu_c / 0.2 - 1:+.2e} |")
    _, rigid = tip_error(8, "rigid")
    lines += ["", f"Rigid blocks, 8 across: critical dt {2.0 / omega_max_bound(rigid):.3e} s."]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)


if __name__ == "__main__":
    main()
