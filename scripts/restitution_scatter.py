#!/usr/bin/env python
"""The restitution of one impact, against the one asked, over the phase at which it touches down.

A block dropped flat onto a fixed base rebounds with e = v_out / v_in. The contact's dashpot is
calibrated for the continuous no-tension impact (physics/contact/parameters.damping_ratio), but
the explicit step meets the base part-way into a step: the first step's overlap, anywhere from 0
to v_in dt, and the dashpot's full force c v_in act for that whole step. So one impact's e
scatters with that phase, and the scatter grows with omega dt; many impacts average it out.
The drop height is varied by fractions of a millimetre to sample the phase, at the automatic dt
([time] safety as the case has it) and at smaller safeties. Prints min, mean and max of the
measured e over the asked e, and the steps an impact takes.

    python scripts/restitution_scatter.py
    python scripts/restitution_scatter.py --restitution 0.5 --safety 0.9 0.3 0.1 --drops 24
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from parrbsm.io.results import Results
from parrbsm.model.case import parse_case
from parrbsm.run.simulation import run_case

CASE = """
[[block]]
vertices = [[-1.0, -0.4], [1.0, -0.4], [1.0, 0.0], [-1.0, 0.0]]
[[block]]
vertices = [[-0.15, {y0}], [0.15, {y0}], [0.15, {y1}], [-0.15, {y1}]]
[materials.concrete]
E = 2.0e9
nu = 0.15
rho = 2300.0
[contact]
friction = 35.0
restitution = {e}
[gravity]
g = [0.0, -9.81]
[[fixed]]
select = {{ ids = [0] }}
[time]
end_time = {end}
safety = {safety}
[output]
every = 1
energies = false
"""


def rebound(e, height, safety, folder):
    """(measured restitution, steps in contact) of the drop from `height` [m]."""
    fall = np.sqrt(2.0 * height / 9.81)
    text = CASE.format(y0=height, y1=height + 0.3, e=e, end=fall + 0.01, safety=safety)
    case = parse_case(text, str(folder / "drop.toml"))
    res = Results(run_case(case, out=folder / "drop.h5", quiet=True, overwrite=True).output)
    vy = res.velocity[:, 1, 1]
    first = int(np.argmin(vy))  # the last step before the impact's first force
    after = first + int(np.argmax(vy[first:]))  # the contact's end: gravity alone slows it after
    return vy[after] / -vy[first], after - first


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--restitution", type=float, nargs="+", default=[0.8, 0.5, 0.2])
    p.add_argument("--safety", type=float, nargs="+", default=[0.9, 0.3])
    p.add_argument("--drops", type=int, default=16, help="drop heights, 0.5 m plus 0 to 1 mm")
    args = p.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="restitution_"))
    heights = 0.5 + 1e-3 * np.arange(args.drops) / args.drops
    print(f"{'e asked':>8} {'safety':>7} {'steps in contact':>17} {'min':>7} {'mean':>7} {'max':>7}  (measured e / asked)")
    for e in args.restitution:
        for safety in args.safety:
            got = [rebound(e, h, safety, folder) for h in heights]
            ratio = np.array([g[0] for g in got]) / e
            steps = sorted({g[1] for g in got})
            print(f"{e:8.2f} {safety:7.2f} {f'{steps[0]}..{steps[-1]}':>17} {ratio.min():7.3f} {ratio.mean():7.3f} "
                  f"{ratio.max():7.3f}")


if __name__ == "__main__":
    main()
