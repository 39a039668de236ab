"""When frames and checkpoints fall on a time schedule: at the first step at or past each multiple
of the interval T, so that their spacing holds where the automatic dt changes (run/dt.py)."""

import math


def multiples(t, interval):
    """The index k of the last multiple k T at or before t (a hair of round-off allowed)."""
    return math.floor(t / interval + 1e-9)


def passes_multiple(t0, t1, interval):
    """Whether the step from t0 to t1 reaches the next multiple of T (the event after it is due)."""
    return multiples(t1, interval) > multiples(t0, interval)
