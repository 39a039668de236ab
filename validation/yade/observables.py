"""Observables of the cross-check cases, measured the same way on both codes' trajectories, and
their analytic values. Standard library only (YADE's Python imports it too).

A trajectory is a dict of lists: time[f], x[f][b], y[f][b] (centroids), rot[f][b] (rotation
since the start), vx[f][b], vy[f][b], joints {"a,b": total normal force at the end}, dt.
"""

import math

from mapping import ROCK_ALPHA, ROCK_B, ROCK_H, _area_inertia, parrbsm_contact


def _masses(s):
    out = []
    for poly in s["blocks"]:
        a, c, j = _area_inertia(poly)
        out.append((s["rho"] * a * s["thickness"], c, s["rho"] * j * s["thickness"]))
    return out


def _fit_acceleration(t, x):
    """Least-squares a of x = x0 + v0 t + a t^2 / 2 (normal equations, centred time)."""
    n = len(t)
    tm = sum(t) / n
    rows = [(1.0, ti - tm, 0.5 * (ti - tm) ** 2) for ti in t]
    A = [[sum(r[i] * r[j] for r in rows) for j in range(3)] for i in range(3)]
    b = [sum(r[i] * xi for r, xi in zip(rows, x)) for i in range(3)]
    # Gaussian elimination on the 3 x 3 system
    for k in range(3):
        for i in range(k + 1, 3):
            f = A[i][k] / A[k][k]
            A[i] = [A[i][j] - f * A[k][j] for j in range(3)]
            b[i] -= f * b[k]
    sol = [0.0] * 3
    for i in (2, 1, 0):
        sol[i] = (b[i] - sum(A[i][j] * sol[j] for j in range(i + 1, 3))) / A[i][i]
    return sol[2]


def _at(t, f, when):
    """f at time `when`, interpolated linearly between the records that bracket it (both codes
    run past the end time by less than a step, on different step grids)."""
    k = next(k for k in range(1, len(t)) if t[k] >= when)
    return f[k - 1] + (f[k] - f[k - 1]) * (when - t[k - 1]) / (t[k] - t[k - 1])


def _crossing(t, f):
    """First time f(t) falls through zero (linear interpolation between records), or None."""
    for k in range(1, len(t)):
        if f[k - 1] > 0.0 >= f[k]:
            return t[k - 1] + (t[k] - t[k - 1]) * f[k - 1] / (f[k - 1] - f[k])
    return None


def rocking_time(theta0, theta1, alpha=ROCK_ALPHA, b=ROCK_B, h=ROCK_H, g=9.81):
    """Time for a rigid rectangular block b x h released from rest on its corner at tilt theta0 to
    reach tilt theta1, turning about that corner (Housner 1963, not linearised): with d = |theta -
    alpha| the centroid's angle from the vertical through the pivot and R the half diagonal,
        (1/2) I_O w^2 = m g R [cos(d0) - cos(d)],  I_O = (4/3) m R^2,   t = int d theta / w,
    theta0 < alpha falling back (theta1 = 0: the first impact), theta0 > alpha toppling. With
    d = d0 + u^2 the end singularity goes; Simpson's rule on 4000 panels (error < 1e-9 here)."""
    R = 0.5 * math.hypot(b, h)
    p2 = 3.0 * g / (4.0 * R)
    d0 = abs(alpha - theta0)

    def f(u):
        if u == 0.0:
            return 2.0 / math.sqrt(2.0 * p2 * math.sin(d0))
        return 2.0 * u / math.sqrt(2.0 * p2 * (math.cos(d0) - math.cos(d0 + u * u)))

    n, U = 4000, math.sqrt(abs(theta1 - theta0))
    hh = U / n
    return hh / 3.0 * (f(0.0) + f(U) + sum((4 if k % 2 else 2) * f(k * hh) for k in range(1, n)))


TOPPLE_CHECK = math.pi / 4  # the toppling block is timed to 45 deg: friction 40 deg still holds its pivot there


def measure(s, tr):
    """The case's observables from a trajectory."""
    t = tr["time"]
    name = s["name"]
    if name.startswith("slide"):
        b = s["block"]
        x = [row[b] - tr["x"][0][b] for row in tr["x"]]
        if name == "slide_slide":
            half = [k for k in range(len(t)) if t[k] >= t[-1] / 2]
            return {"distance at T [m]": _at(t, x, s["end_time"]),
                    "acceleration [m/s^2]": _fit_acceleration([t[k] for k in half], [x[k] for k in half])}
        half = min(range(len(t)), key=lambda k: abs(t[k] - t[-1] / 2))
        return {"drift over the second half [m]": x[-1] - x[half], "displacement at T [m]": x[-1]}
    if name == "collide":
        m = [mm for mm, _, _ in _masses(s)]
        v0 = 1.0
        p = max(abs(m[0] * row[0] + m[1] * row[1]) for row in tr["vx"]) / (m[0] * v0)
        vx = [row[0] for row in tr["vx"]]
        # a linear contact's force is a half sine of duration T, so the velocity changes by
        # dv = 2 a_max T / pi: T from dv and the largest acceleration between records (every
        # step), second order in dt where counting the steps that change v is first order
        t = tr["time"]
        acc = max(abs(vx[k] - vx[k - 1]) / (t[k] - t[k - 1]) for k in range(1, len(vx)))
        duration = math.pi * abs(vx[-1] - vx[0]) / (2.0 * acc) if acc > 0 else 0.0
        return {"velocity of block 0 after [m/s]": tr["vx"][-1][0], "velocity of block 1 after [m/s]": tr["vx"][-1][1],
                "momentum error (of m v0)": p, "contact duration [s]": duration}
    if name.startswith("rocking"):
        b = s["block"]
        tilt = [s["theta0"] + row[b] for row in tr["rot"]]
        if name == "rocking_return":
            t1 = _crossing(t, tilt)
            return {"first impact time [s]": t1 if t1 is not None else float("nan"),
                    "largest tilt / alpha": max(tilt) / ROCK_ALPHA}
        t45 = _crossing(t, [TOPPLE_CHECK - a for a in tilt])
        return {"time to 45 deg [s]": t45 if t45 is not None else float("nan"),
                "largest tilt [rad]": max(tilt)}
    if name == "stack":
        n = len(s["blocks"]) - 1
        return {f"joint {j} force [N]": tr["joints"].get(f"{j - 1},{j}", 0.0) for j in range(1, n + 1)}
    if name == "wall":
        out = {}
        h = s["brick_height"]
        for i in range(1, len(s["blocks"])):
            course = int(round(min(y for _, y in s["blocks"][i]) / h))
            d = tr["y"][-1][i] - tr["y"][0][i]
            out.setdefault(f"settlement of course {course} [m]", []).append(d)
        res = {k: sum(v) / len(v) for k, v in out.items()}
        res["spread within a course [m]"] = max(max(v) - min(v) for v in out.values())
        res["largest horizontal drift [m]"] = max(abs(tr["x"][-1][i] - tr["x"][0][i]) for i in range(1, len(s["blocks"])))
        return res
    raise KeyError(name)


def analytic(s):
    """The rigid-block (or, for the wall, linear-spring) solution of the same observables; None
    where there is none."""
    name = s["name"]
    g = math.hypot(*s["gravity"])
    if name == "slide_slide":
        b, phi = math.radians(s["slope"]), math.radians(s["friction"])
        a = g * (math.sin(b) - math.cos(b) * math.tan(phi))
        return {"acceleration [m/s^2]": a, "distance at T [m]": a * s["end_time"] ** 2 / 2}
    if name == "slide_stick":
        return {"drift over the second half [m]": 0.0}
    if name == "collide":
        m = [mm for mm, _, _ in _masses(s)]
        kn, _ = parrbsm_contact(s)
        K = kn * s["thickness"] * s["contact_length"]
        meff = m[0] * m[1] / (m[0] + m[1])
        return {"velocity of block 0 after [m/s]": -1.0, "velocity of block 1 after [m/s]": 1.0,
                "momentum error (of m v0)": 0.0, "contact duration [s]": math.pi * math.sqrt(meff / K)}
    if name == "rocking_return":
        return {"first impact time [s]": rocking_time(s["theta0"], 0.0), "largest tilt / alpha": s["theta0"] / ROCK_ALPHA}
    if name == "rocking_topple":
        # it lands on its side, tilt pi/2 (slipping and bouncing on the way down aside)
        return {"time to 45 deg [s]": rocking_time(s["theta0"], TOPPLE_CHECK), "largest tilt [rad]": math.pi / 2}
    if name == "stack":
        m = [mm for mm, _, _ in _masses(s)]
        n = len(s["blocks"]) - 1
        return {f"joint {j} force [N]": g * sum(m[j:]) for j in range(1, n + 1)}
    if name == "wall":
        # each course sinks rigidly: joint j (under course j) carries the weight W_j of courses j and
        # above over its contact length L_j (the head joints' gaps left out), delta_j = W_j / (kn t L_j)
        kn, _ = parrbsm_contact(s)
        n, h = s["courses"], s["brick_height"]
        spans = [[] for _ in range(n + 1)]  # x-intervals of each course's bricks; -1: the ground
        weight = [0.0] * n
        for i, poly in enumerate(s["blocks"]):
            xs = [x for x, _ in poly]
            c = -1 if i in s["fixed"] else int(round(min(y for _, y in poly) / h))
            spans[c].append((min(xs), max(xs)))
            if c >= 0:
                weight[c] += g * _masses({**s, "blocks": [poly]})[0][0]
        out, sink = {}, 0.0
        for j in range(n):
            below, above = spans[j - 1], spans[j]
            L = sum(max(0.0, min(b1, a1) - max(b0, a0)) for a0, a1 in above for b0, b1 in below)
            sink += sum(weight[j:]) / (kn * s["thickness"] * L)
            out[f"settlement of course {j} [m]"] = -sink
        out["spread within a course [m]"] = 0.0
        out["largest horizontal drift [m]"] = 0.0
        return out
    raise KeyError(name)


def expected(s, obs):
    """Analytic values of the observables in obs that have one."""
    ref = analytic(s)
    return {k: ref[k] for k in obs if k in ref}


# The one observable whose relative error against the analytic value is the case's error in the
# work-precision sweep (what the run is for).
PRIMARY = {"slide_slide": "distance at T [m]", "slide_stick": "drift over the second half [m]",
           "collide": "contact duration [s]", "rocking_return": "first impact time [s]",
           "rocking_topple": "time to 45 deg [s]", "stack": None, "wall": None}


def case_error(s, obs):
    """Scalar error of a run against the analytic solution: relative error of the primary
    observable; for the stack and wall the largest relative error over joints / courses; for the
    sticking block the drift in block sizes."""
    ref = expected(s, obs)
    name = s["name"]
    if name == "slide_stick":
        return abs(obs["drift over the second half [m]"])  # block size 1 m
    if name in ("stack", "wall"):
        keys = [k for k in ref if k.startswith("joint") or k.startswith("settlement")]
        return max(abs(obs[k] - ref[k]) / abs(ref[k]) for k in keys)
    k = PRIMARY[name]
    return abs(obs[k] - ref[k]) / abs(ref[k])
