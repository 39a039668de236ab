"""The energy ledger of a spring whose force is not the gradient of its stored energy alone
(contacts with friction, dashpots, changing stiffness; bonds that break), in the form exact for
the leapfrog: the kinetic energy 1/2 v^{n-1/2} M v^{n+1/2} changes by the trapezoid of the forces
over x^{n-1} -> x^n, so what the spring dissipated over the step is

    D = (F_n^{n-1} + F_n^n)/2 (g_n^n - g_n^{n-1}) + (F_t^{n-1} + F_t^n)/2 (g_t^n - g_t^{n-1}) - (E^n - E^{n-1})

with g its normal and tangential gaps and E its stored energy. A spring let go has F^n = E^n = 0.
"""

from numba import njit


@njit(cache=True, inline="always")  # per contact slot or Gauss point: inlined into the kernels
def spring_dissipation(fn0, ft0, e0, gn0, gt0, fn, ft, e, gn, gt):
    """D over one step, from the forces, stored energy and gaps before (…0) and after."""
    return 0.5 * (fn0 + fn) * (gn - gn0) + 0.5 * (ft0 + ft) * (gt - gt0) - (e - e0)
