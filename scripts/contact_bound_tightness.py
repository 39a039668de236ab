#!/usr/bin/env python
"""How tight the contacts' time-step bound is on a scene: after N steps, the highest eigenvalue of
M^-1/2 K M^-1/2 with K the tangent stiffness of the contact forces (central finite differences
of the contact stage, its histories held fixed, over the free DOFs) against the bound of the last
rebuild (physics/timestep.contact_bounds), and the dt at which leapfrog with the lagged contact
dashpots stops being stable for the contacts as they are (run/tangent.linear_critical_dt: the
largest stable dt, exactly, for the linearised state; a probe of a symmetric scene can miss it).
Contacts that switch edge within the finite-difference step show as spurious stiffness: read a
ratio far below 1 as that, not as a bound exceeded.

    python scripts/contact_bound_tightness.py cases/block_stack.toml 2000
"""

import argparse
import math

from parrbsm.model.case import load_case
from parrbsm.run.simulation import RunOptions, Simulation
from parrbsm.run.tangent import contact_tangent_eigenvalue, linear_critical_dt


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case")
    ap.add_argument("steps", type=int)
    args = ap.parse_args()
    sim = Simulation(load_case(args.case), options=RunOptions(out=False))
    for s in range(args.steps):
        sim.step(s)
    lam, active = contact_tangent_eigenvalue(sim)
    bound = sim._contact_bounds()[0]
    print(f"{args.case} after {args.steps} steps: {active} active contacts; highest eigenvalue {lam:.4g} "
          f"(critical dt {2 / math.sqrt(lam):.4g} s), bound {bound:.4g}: {bound / lam:.3g} times it; dt {sim.dt:.4g} s")
    crit, _, lam_c = linear_critical_dt(sim)
    print(f"  with the dashpots (lambda_C {lam_c:.4g} 1/s): linearised critical dt {crit:.4g} s; the automatic dt is "
          f"{sim.dt / crit:.3g} of it")


if __name__ == "__main__":
    main()
