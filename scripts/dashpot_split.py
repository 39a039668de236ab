"""Why the contact dashpot stays on v^{n-1/2} (docs/stability.md, "block_stack").

Two tables, from the simplest models of the contact law (contact/law.py; xi from the restitution
as parrbsm calibrates it for a contact that cannot pull, contact/parameters.damping_ratio):

1. The block-diagonal implicit split. Two equal blocks touch along the normal through a spring K
   and a dashpot c = 2 xi sqrt(m_eff K) and fall together under gravity along it. The split keeps
   each block's own dashpot term D implicit, (M + h E/2) dv = h F, with F the force of the lagged
   dashpot and E = D or 2D. The pair's common acceleration should be g; the split gives
   1 / (1 + h E / (2 m)) g, where the lagged dashpot keeps g exactly while it is stable.
2. Restitution against dt. One block strikes a fixed wall at 1 m/s; the rebound speed with the
   lagged dashpot (parrbsm's) and with the exact centred one (on (v^{n-1/2} + v^{n+1/2}) / 2, the
   exact implicit dashpot a coupled solve would give), against the restitution asked for.

    python scripts/dashpot_split.py [--restitution 0.2] [--steps 2000]
"""

import argparse

import numpy as np

from parrbsm.physics.contact.parameters import damping_ratio

H_OMEGA = (0.1, 0.25, 0.44, 0.5, 0.88, 1.0, 1.5)  # 0.44, 0.88: block_stack's h omega_max at 1 and 2 times its dt


def common_acceleration(h_omega, e_factor, xi, steps=2000, m=1.0, K=1.0e4, g=-9.81):
    """Mean acceleration of the falling pair over `steps` steps of h = h_omega / omega_p, in g
    (omega_p = sqrt(K / m_eff), the pair's own frequency; nan: unstable)."""
    meff = 0.5 * m
    c = 2.0 * xi * np.sqrt(meff * K)
    h = h_omega / np.sqrt(K / meff)
    x = np.array([0.0, 1.0 - 1e-9])  # touching (the contact's length is 1), a little overlap to set it ringing
    v = np.zeros(2)
    for _ in range(steps):
        if not np.isfinite(v).all() or abs(x[1] - x[0] - 1.0) > 1.0:
            return float("nan")
        f_contact = K * (1.0 - (x[1] - x[0])) + c * (v[0] - v[1])  # pushes the blocks apart
        f = np.array([-f_contact, f_contact]) + m * g
        v += h * f / (m + 0.5 * h * e_factor * c)  # each block's own term of C is c
        x += h * v
    return v.mean() / (steps * h) / g


def rebound(h_omega, xi, centred, m=1.0, K=1.0e4):
    """Rebound speed of a block striking a fixed wall at 1 m/s (nan: no rebound found)."""
    c = 2.0 * xi * np.sqrt(m * K)
    h = h_omega / np.sqrt(K / m)
    x, v = 0.0, -1.0  # x < 0: overlap
    for _ in range(100000):
        f = 0.0
        if x < 0.0:
            f = (-K * x - c * v) / (1.0 + 0.5 * c * h / m) if centred else -K * x - c * v
            f = max(f, 0.0)  # the dashpot cannot pull
        v += h * f / m
        x += h * v
        if x > 0.0 and v > 0.0:
            return v
    return float("nan")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--restitution", type=float, default=0.2)
    p.add_argument("--steps", type=int, default=2000)
    a = p.parse_args()
    xi = damping_ratio(a.restitution)
    show = lambda x: f"{x:>8.3f}" if np.isfinite(x) else f"{'unstable':>8}"  # noqa: E731
    print(f"restitution {a.restitution}: xi = {xi:.4f}")
    print(f"\n{'h omega':>8} {'lagged':>8} {'E = D':>8} {'E = 2D':>8}   common acceleration of a touching pair / g")
    for hw in H_OMEGA:
        print(f"{hw:>8} " + " ".join(show(common_acceleration(hw, k, xi, a.steps)) for k in (0.0, 1.0, 2.0)))
    print(f"\n{'h omega':>8} {'lagged':>8} {'centred':>8}   rebound from a fixed wall (asked: {a.restitution})")
    for hw in H_OMEGA:
        print(f"{hw:>8} {show(rebound(hw, xi, False))} {show(rebound(hw, xi, True))}")


if __name__ == "__main__":
    main()
