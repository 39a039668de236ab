"""Time functions f(t): the multipliers of loads, gravity and prescribed velocities."""

import math

import numpy as np


class TimeFunction:
    """Multiplier f(t) of a load or prescribed velocity (constant, ramp, step, sine, table)."""

    def __init__(self, spec):
        self.spec = spec
        self.kind = spec["kind"]
        if self.kind == "table":  # converted once: the time loop calls this every step
            pts = np.asarray(spec["points"], dtype=float)
            self._t, self._v = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])

    def __call__(self, t):
        s = self.spec
        if self.kind == "constant":
            return 1.0
        if self.kind == "ramp":
            return min(t / s["duration"], 1.0)
        if self.kind == "step":
            return 1.0 if s["start"] <= t < s["stop"] else 0.0
        if self.kind == "sine":
            return math.sin(2.0 * math.pi * s["frequency"] * t + s["phase"])
        return float(np.interp(t, self._t, self._v))

    @property
    def peak(self):
        """max |f(t)| over all t."""
        if self.kind == "table":
            return float(np.abs(self._v).max())
        return 1.0

    def __repr__(self):
        extra = {k: v for k, v in self.spec.items() if k != "kind"}
        return f"{self.kind}{extra if extra else ''}"
