"""Why the contact dashpot is not made block-diagonally implicit (docs/stability.md, block_stack).

Two equal blocks touch along the normal through a spring K and a dashpot c = 2 xi sqrt(m_eff K)
(restitution e, contact/parameters.py) and fall together under gravity along that normal. The
split keeps each block's own dashpot term D implicit, (M + h E/2) dv = h F with F the force of the
lagged dashpot (on v^{n-1/2}, as parrbsm has it) and E = D or 2D. The pair's common acceleration
should be g; it comes out as 1 / (1 + h E / (2 m)) g, where the lagged dashpot keeps g exactly
(while it is stable: h omega_p < 1.29 at restitution 0.2).

    python scripts/dashpot_split.py [--restitution 0.2] [--steps 2000]
"""

import argparse

import numpy as np


def common_acceleration(h_omega, e_factor, restitution=0.2, steps=2000, m=1.0, K=1.0e4, g=-9.81):
    """Mean acceleration of the falling pair over `steps` steps of h = h_omega / omega_p, in g."""
    xi = -np.log(restitution) / np.sqrt(np.pi ** 2 + np.log(restitution) ** 2)
    meff = 0.5 * m
    omega_p = np.sqrt(K / meff)
    c = 2.0 * xi * np.sqrt(meff * K)
    h = h_omega / omega_p
    x = np.array([0.0, 1.0])  # touching, no overlap: the contact's length is 1
    v = np.zeros(2)
    for _ in range(steps):
        if not np.isfinite(v).all() or abs(x[1] - x[0] - 1.0) > 1.0:
            return float("nan")  # unstable at this dt
        closing = v[0] - v[1]
        f_contact = K * (1.0 - (x[1] - x[0])) + c * closing  # pushes the blocks apart
        f = np.array([-f_contact, f_contact]) + m * g
        v += h * f / (m + 0.5 * h * e_factor * c)  # each block's own term of C is c
        x += h * v
    return v.mean() / (steps * h) / g


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--restitution", type=float, default=0.2)
    p.add_argument("--steps", type=int, default=2000)
    a = p.parse_args()
    print(f"{'h omega_p':>9} {'lagged':>7} {'E = D':>7} {'E = 2D':>7}   (common acceleration / g)")
    for hw in (0.25, 0.5, 1.0, 1.5):
        row = [common_acceleration(hw, k, a.restitution, a.steps) for k in (0.0, 1.0, 2.0)]
        print(f"{hw:>9} " + " ".join(f"{x:>7.3f}" if np.isfinite(x) else f"{'unstable':>7}" for x in row))


if __name__ == "__main__":
    main()
