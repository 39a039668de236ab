#!/usr/bin/env python
"""Bond-stage benchmark: a bonded Voronoi lattice of 10^4, 10^5 and 10^6 blocks on 1 and 2 ranks.

Prints wall time per step, bond-updates per second, block-steps per second and the parallel
efficiency E_2 = t_1 / (2 t_2). Each measurement is its own `mpirun -n N` job (the launcher beside
this Python); set-up and numba compilation are outside the timed loop.

    python scripts/bench_bonds.py                    # 1e4 1e5 1e6 blocks
    python scripts/bench_bonds.py --sizes 10000 --ranks 1 2 4
    python scripts/bench_bonds.py --sizes 100000 --ranks 1 --bonds softening
    python scripts/bench_bonds.py --sizes 100000 --ranks 1 2 --element linear

--bonds: elastic (no strength), brittle (tension cut-off and Mohr-Coulomb at every Gauss point) or
softening (with fracture energy); the strengths are far above what gravity loads, so no bond
breaks and every step pays for the full check.
"""

import argparse
import json

from mpi_launch import run_worker

CASE = """
[geometry]
kind = "voronoi"
size = [{w}, {w}]
blocks = {n}
seed = 1

[materials.rock]
E = 30.0e9
nu = 0.2
rho = 2600.0
{strength}

[gravity]
g = [0.0, -9.81]

[[fixed]]
select = {{ box = [0.0, 0.0, {w}, {fix}] }}

[model]
element = "{element}"

[time]
steps = {steps}
"""


STRENGTH = {"elastic": "",
            "brittle": "tensile_strength = 1.0e9\ncohesion = 2.0e9",
            "softening": "tensile_strength = 1.0e9\ncohesion = 2.0e9\nfracture_energy = 1.0e7"}


def worker(n, steps, bonds="elastic", element="rigid"):
    from parrbsm.model.case import parse_case
    from parrbsm.run.simulation import run_case, world

    comm = world()
    w = (n / 1e4) ** 0.5  # blocks of about 1 cm
    case = parse_case(CASE.format(n=n, w=w, fix=0.02 * w, steps=steps, strength=STRENGTH[bonds], element=element))
    run_case(case, comm, out=False, steps=5)  # compile and warm caches
    best = min((run_case(case, comm, out=False, steps=steps) for _ in range(3)), key=lambda s: s.wall)
    if comm.rank == 0:
        print(json.dumps({"blocks": best.blocks, "bonds": best.bonds, "steps": best.steps, "wall": best.wall,
                          "ranks": comm.size}))


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5, 1e6])
    p.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    p.add_argument("--steps", type=int, default=0, help="steps per run (default: about 3e7 bond updates); "
                   "each figure is the best of 3 runs")
    p.add_argument("--bonds", choices=tuple(STRENGTH), default="elastic")
    p.add_argument("--element", choices=("rigid", "linear"), default="rigid",
                   help="rigid blocks or linear elements ([model] element)")
    p.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.worker:
        return worker(a.worker, a.steps, a.bonds, a.element)
    rows = []
    print(f"{'blocks':>9} {'bonds':>9} {'ranks':>5} {'steps':>6} {'ms/step':>9} {'bond-upd/s':>11} "
          f"{'block-st/s':>11} {'efficiency':>10}")
    for size in a.sizes:
        n = int(size)
        steps = a.steps or max(10, int(3e7 / (3 * n)))
        base = None
        for r in a.ranks:
            row = run_worker(__file__, r, n, "--steps", steps, "--bonds", a.bonds, "--element", a.element)
            per_step = row["wall"] / row["steps"]
            base = per_step if r == 1 else base
            eff = base / (r * per_step) if base else float("nan")
            row.update(ms_per_step=1e3 * per_step, bond_updates=row["bonds"] / per_step,
                       block_steps=row["blocks"] / per_step, efficiency=eff)
            rows.append(row)
            print(f"{row['blocks']:>9} {row['bonds']:>9} {r:>5} {row['steps']:>6} {row['ms_per_step']:>9.3f} "
                  f"{row['bond_updates']:>11.3g} {row['block_steps']:>11.3g} {eff:>10.1%}", flush=True)
    return rows


if __name__ == "__main__":
    main()
