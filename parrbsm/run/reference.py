"""Analytic references that a case file may carry in [reference], checked against its results.

kinds:
  cantilever_static     tip deflection of a clamped beam under a tip load P (Timoshenko):
                        delta = P L^3 / (3 E I) + P L / (kappa G A),  kappa = 5/6,
                        L from the clamp (the fixed blocks' centroids, where the first springs
                        start) to the loaded end x = end_x, whose deflection is measured
  cantilever_frequency  first bending frequency (Euler-Bernoulli):
                        omega_1 = 1.8751^2 sqrt(E I / (rho A L^4))
  pwave                 step load sigma_0 on a bar: front speed c = sqrt(E / rho) (plane stress;
                        E / (1 - nu^2) in plane strain) and particle velocity sigma_0 / (rho c)
                        behind the front; wave = "p": a plane front in a wide plate, the P-wave
                        modulus E (1 - nu) / ((1 + nu)(1 - 2 nu)) (plane strain), E / (1 - nu^2)
  energy_balance        undamped run: energy balance error below a tolerance (conservation)
  elastic_constants     a specimen pulled by a traction along x, at rest: E and nu from a linear fit
                        of the blocks' displacements, against the material's
  support_reaction      at rest under gravity: the supports carry the weight of the free blocks
  sliding_block         block on a slope of angle beta with friction phi (gravity along the slope
                        frame): s = g (sin beta - cos beta tan phi) t^2 / 2, or rest if tan beta <= tan phi
  sliding_mass          a mass of loose blocks (initial centroids in `box`) sliding on a planar joint
                        of angle beta and friction phi: its centre of mass moves s = g (sin beta - cos beta tan phi) t^2 / 2 (the
                        joints inside it exchange only internal forces; the plane carries the
                        whole weight, so its friction is tan phi M g cos beta while all of it slides)
  stack_forces          a stack at rest: the contact force at each joint equals the weight above it
  fracture_zones        bonds break, and only inside the given x-ranges (e.g. impact and supports)
  splitting_strength    Brazilian test of a disc of diameter D between platens: the peak force P
                        of the loading platen (its support group's reaction) gives the tensile
                        strength 2 P / (pi D t) (Hondros; the elastic disc's stress across the
                        loaded diameter), and the crack runs along that diameter: the principal
                        axis of the cracked points lies along the load, within angle_tolerance
  crack_angle           cracks leaving notch tips (the Kalthoff-Winkler test): for each tip, the line
                        through the tip that best fits the cracked points in its box (least squares
                        of the distances, the principal axis of sum (p - tip)(p - tip)^T) makes
                        `angle` degrees with the notch's direction, within `tolerance` degrees
  notched_beam          three-point bending of a beam notched at mid-span (span S, depth D, notch
                        a0, overall length L): the loading platen's peak force against the peak
                        of Hillerborg's fictitious crack model of the same beam, with the case's
                        E, nu, formulation, thickness, f_t and G_F (linear softening), solved by
                        finite elements of size `mesh` on the half beam (run/fictitious_crack.py)
Each check returns rows (observable, value, expected, relative error, tolerance, ok).
"""

import math

import numpy as np

from ..errors import CaseError


def _in_box(c, box):
    return np.flatnonzero((c[:, 0] >= box[0]) & (c[:, 0] <= box[2]) & (c[:, 1] >= box[1]) & (c[:, 1] <= box[3]))


def _row(name, value, expected, tol):
    err = (value - expected) / expected if expected != 0 else value - expected
    return {"observable": name, "value": float(value), "expected": float(expected), "error": float(err),
            "tolerance": float(tol), "ok": bool(abs(err) <= tol)}


def _material(case):
    return case["materials"][case["geometry"]["material"]]


def _section(case, ref):
    m = _material(case)
    t = case["model"]["thickness"]
    H = ref["height"]
    E = m["E"]  # regular RBSM grids have no Poisson coupling: references are stated at nu = 0
    return E, E / (2.0 * (1.0 + m["nu"])), t * H, t * H ** 3 / 12.0, m["rho"]


def _end_deflection(res, ref):
    """Vertical displacement of the beam's loaded end (x = end_x) from the tip blocks' rigid
    motion, v + theta (x_end - x_c), averaged over the tip blocks; one value per frame."""
    tip = _in_box(res.centroid0, ref["tip"])
    lever = ref["end_x"] - res.position[:, tip, 0]
    return (res.displacement[:, tip, 1] + np.sin(res.rotation[:, tip]) * lever).mean(axis=1)


def upward_crossings(t, y):
    """Times where y crosses zero upwards (linear interpolation)."""
    i = np.flatnonzero((y[:-1] < 0.0) & (y[1:] >= 0.0))
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


def apparent_elastic_constants(case, res, stress, box=None):
    """E and nu of a specimen pulled by the traction `stress` along x, at rest in the last frame:
    the strains eps_xx, eps_yy of a least-squares linear fit u = eps x + c to the blocks'
    displacements (those with centroids in box, default all), E = stress / eps_xx, nu = -eps_yy /
    eps_xx; in plane strain these are E / (1 - nu^2) and nu / (1 - nu), converted back."""
    x0 = res.centroid0
    sel = _in_box(x0, box) if box is not None else np.arange(len(x0))
    u = res.position[-1][sel] - x0[sel]
    A = np.column_stack([x0[sel], np.ones(sel.size)])
    exx = np.linalg.lstsq(A, u[:, 0], rcond=None)[0][0]
    eyy = np.linalg.lstsq(A, u[:, 1], rcond=None)[0][1]
    E, nu = stress / exx, -eyy / exx
    if case["model"]["formulation"] == "plane_strain":
        nu = nu / (1.0 + nu)
        E = E * (1.0 - nu * nu)
    return float(E), float(nu)


def check_reference(case, res):
    ref = case.get("reference")
    if not ref:
        return []
    kind, tol = ref["kind"], ref["tolerance"]
    if kind == "energy_balance":
        err = res.energy_error
        return [{"observable": "max |energy balance error| / energy", "value": err, "expected": 0.0,
                 "error": err, "tolerance": tol, "ok": err <= tol}]
    if kind == "cantilever_static":
        E, G, A, I, _ = _section(case, ref)
        P, L = abs(ref["load"]), ref["length"]
        expected = P * L ** 3 / (3 * E * I) + P * L / (5.0 / 6.0 * G * A)
        value = abs(_end_deflection(res, ref)[-1])
        return [_row("tip deflection [m]", value, expected, tol)]
    if kind == "cantilever_frequency":
        E, G, A, I, rho = _section(case, ref)
        L = ref["length"]
        expected = 1.8751 ** 2 * math.sqrt(E * I / (rho * A * L ** 4)) / (2 * math.pi)
        y = _end_deflection(res, ref)
        y = y - 0.5 * (y.max() + y.min())
        up = upward_crossings(res.time, y)
        if len(up) < 2:
            raise CaseError(case["source"], "reference", "the run is too short to see two periods")
        value = (len(up) - 1) / (up[-1] - up[0])
        return [_row("first bending frequency [Hz]", value, expected, tol)]
    if kind == "pwave":
        m = _material(case)
        E, nu = m["E"], m["nu"]
        if ref.get("wave", "bar") == "p":  # a plane front, the medium held laterally: the P-wave modulus
            modulus = E * (1 - nu) / ((1 + nu) * (1 - 2 * nu)) if case["model"]["formulation"] == "plane_strain" \
                else E / (1 - nu ** 2)
        else:  # a bar free at its sides: E (plane stress), E / (1 - nu^2) (plane strain)
            modulus = E if case["model"]["formulation"] == "plane_stress" else E / (1 - nu ** 2)
        c = math.sqrt(modulus / m["rho"])
        v_exp = abs(ref["stress"]) / (m["rho"] * c)
        g = _in_box(res.centroid0, ref["gauge"])
        v = np.abs(res.velocity[:, g, 0].mean(axis=1))
        t = res.time
        k = int(np.argmax(v >= 0.5 * v_exp))
        if v[k] < 0.5 * v_exp:
            raise CaseError(case["source"], "reference", "the wave never reached the gauge: run longer")
        t_arr = t[k - 1] + (0.5 * v_exp - v[k - 1]) * (t[k] - t[k - 1]) / (v[k] - v[k - 1])
        c_meas = ref["distance"] / t_arr
        window = (t > 1.25 * t_arr) & (t < 1.75 * t_arr)
        return [_row("wave speed [m/s]", c_meas, c, tol),
                _row("particle velocity [m/s]", v[window].mean(), v_exp, ref["velocity_tolerance"])]
    if kind == "elastic_constants":
        E_app, nu_app = apparent_elastic_constants(case, res, ref["stress"], ref.get("box"))
        m = _material(case)
        return [_row("apparent Young's modulus [Pa]", E_app, m["E"], tol),
                _row("apparent Poisson's ratio", nu_app, m["nu"], tol)]
    if kind == "support_reaction":
        t = case["model"]["thickness"]
        sup = np.zeros(res.centroid0.shape[0], dtype=bool)
        sup[_in_box(res.centroid0, ref["support"])] = True
        g = np.asarray(case["gravity"])
        weight = float(np.linalg.norm(g) * res.mass[0, ~sup].sum())
        a, b = res.interface_blocks[:, 0], res.interface_blocks[:, 1]
        cross = sup[a] ^ sup[b]
        with __import__("h5py").File(res.path, "r") as h5:
            normal = h5["interfaces/normal"][()][cross]
            length = h5["interfaces/length"][()][cross]
        tr = res.traction[-1][cross]  # (n, 2 Gauss, (sigma, tau))
        tang = np.stack([-normal[:, 1], normal[:, 0]], axis=1)
        w = t * length / 2
        force_on_b = -(w[:, None, None] * (tr[:, :, 0, None] * normal[:, None] + tr[:, :, 1, None] * tang[:, None])).sum(1)
        # force the free side exerts on the supports, along gravity
        on_support = np.where(sup[b[cross]][:, None], force_on_b, -force_on_b)
        carried = float((on_support @ (g / np.linalg.norm(g))).sum())
        return [_row("weight carried by supports [N]", carried, weight, tol)]
    if kind == "sliding_block":
        b = ref["block"]
        beta, phi = math.radians(ref["slope"]), math.radians(ref["friction"])
        g = float(np.linalg.norm(case["gravity"]))
        t = res.time[-1]
        d = res.displacement[-1, b]
        if math.tan(beta) <= math.tan(phi):
            half = int(np.searchsorted(res.time, 0.5 * t))
            drift = float(np.linalg.norm(res.displacement[-1, b] - res.displacement[half, b]))
            size = float(np.sqrt(res.mass[0, b] / (_material(case)["rho"] * case["model"]["thickness"])))
            return [{"observable": "drift over the second half / block size", "value": drift / size,
                     "expected": 0.0, "error": drift / size, "tolerance": ref["rest_tolerance"],
                     "ok": drift / size <= ref["rest_tolerance"]}]
        a = g * (math.sin(beta) - math.cos(beta) * math.tan(phi))
        return [_row("distance slid [m]", float(np.linalg.norm(d)), a * t * t / 2, tol)]
    if kind == "sliding_mass":
        ids = _in_box(res.centroid0, ref["box"])
        beta, phi = math.radians(ref["slope"]), math.radians(ref["friction"])
        g = float(np.linalg.norm(case["gravity"]))
        t = res.time[-1]
        m = res.mass[0, ids]
        d = (res.displacement[-1, ids] * m[:, None]).sum(axis=0) / m.sum()
        a = g * (math.sin(beta) - math.cos(beta) * math.tan(phi))
        return [_row("centre of mass slid [m]", float(np.linalg.norm(d)), a * t * t / 2, tol)]
    if kind == "stack_forces":
        import h5py
        ids = ref["blocks"]
        with h5py.File(res.path, "r") as h5:
            c = h5["contacts"]
            i0, i1 = c["offset"][-2], c["offset"][-1]
            blocks, fn = c["blocks"][i0:i1], c["normal_force"][i0:i1]
        g = float(np.linalg.norm(case["gravity"]))
        rows = []
        for lower, upper in zip(ids[:-1], ids[1:]):
            sel = (np.minimum(blocks[:, 0], blocks[:, 1]) == min(lower, upper)) & \
                  (np.maximum(blocks[:, 0], blocks[:, 1]) == max(lower, upper))
            above = ids[ids.index(upper):]
            rows.append(_row(f"contact force {lower}-{upper} [N]", float(fn[sel].sum()),
                             g * float(res.mass[0, above].sum()), tol))
        return rows
    if kind == "fracture_zones":
        import h5py
        with h5py.File(res.path, "r") as h5:
            x = h5["fracture/point"][()][:, 0] if "fracture" in h5 else np.zeros(0)
        zones = ref["zones"]
        inside = np.zeros(len(x), dtype=bool)
        for lo, hi in zones:
            inside |= (x >= lo) & (x <= hi)
        per_zone = [int(((x >= lo) & (x <= hi)).sum()) for lo, hi in zones]
        outside = int((~inside).sum())
        return [{"observable": "breaks outside the zones", "value": outside, "expected": 0, "error": outside,
                 "tolerance": 0, "ok": outside == 0},
                {"observable": f"breaks per zone {per_zone}", "value": min(per_zone), "expected": ref["min_breaks"],
                 "error": 0.0, "tolerance": 0, "ok": min(per_zone) >= ref["min_breaks"]}]
    if kind == "splitting_strength":
        return _splitting(case, res, ref, tol)
    if kind == "crack_angle":
        return _crack_angles(res, ref, tol)
    if kind == "notched_beam":
        _, force, _ = res.support_force(ref["platen"])
        peak = float(np.abs(force[:, 1]).max())
        return [_row("peak load [N]", peak, notched_beam_reference(case)["peak"], tol)]
    raise AssertionError(kind)


def notched_beam_reference(case):
    """The fictitious crack model's curve for a case with a notched_beam reference."""
    from .fictitious_crack import notched_beam_curve
    ref, m = case["reference"], _material(case)
    return notched_beam_curve(ref["span"], ref["depth"], ref.get("length", ref["span"]), ref["notch"],
                              case["model"]["thickness"], m["E"], m["nu"], case["model"]["formulation"],
                              m["tensile_strength"], m["fracture_energy"], h=ref.get("mesh"))


def _crack_angles(res, ref, tol):
    """Rows of the crack_angle check (see the module's docstring): the fitted angle of each tip's
    crack against `angle`, in degrees (an absolute tolerance)."""
    pts = res.breaks.get("point", np.zeros((0, 2)))
    notch = np.asarray(ref["notch"], float) / np.linalg.norm(ref["notch"])
    rows = []
    for k, (tip, box) in enumerate(zip(ref["tips"], ref["boxes"])):
        p = pts[_in_box(pts, box)] - np.asarray(tip, float) if len(pts) else np.zeros((0, 2))
        name = f"crack angle at tip {k} ({tip[0]:g}, {tip[1]:g}) [deg]"
        if len(p) < 3:
            rows.append({"observable": name + ": cracked points", "value": float(len(p)), "expected": 0.0,
                         "error": 1.0, "tolerance": 0.0, "ok": False})
            continue
        _, vec = np.linalg.eigh(p.T @ p)
        angle = math.degrees(math.acos(min(1.0, abs(float(vec[:, 1] @ notch)))))
        err = angle - ref["angle"]
        rows.append({"observable": name, "value": angle, "expected": ref["angle"], "error": err,
                     "tolerance": tol, "ok": abs(err) <= tol, "absolute": True})
    return rows


def _splitting(case, res, ref, tol):
    """Rows of the splitting_strength check (see the module's docstring)."""
    t_model = case["model"]["thickness"]
    _, force, _ = res.support_force(ref["platen"])
    P = float(np.linalg.norm(force, axis=1).max())  # a moving or a fixed platen
    load_dir = force[int(np.argmax(np.linalg.norm(force, axis=1)))] / P if P > 0 else np.array([0.0, 1.0])
    strength = 2.0 * P / (math.pi * ref["diameter"] * t_model)
    rows = [_row("splitting strength 2 P / (pi D t) [Pa]", strength, ref["tensile_strength"], tol)]
    pts = res.breaks.get("point", np.zeros((0, 2)))
    if len(pts) < 3:
        rows.append({"observable": "crack along the loaded diameter", "value": float(len(pts)), "expected": 3.0,
                     "error": 1.0, "tolerance": 0.0, "ok": False})
        return rows
    c = pts - pts.mean(axis=0)
    w, vec = np.linalg.eigh(c.T @ c)
    axis = vec[:, 1]  # the cracked points' principal direction
    angle = math.degrees(math.acos(min(1.0, abs(float(axis @ load_dir)))))
    rows.append({"observable": "crack angle to the load [deg]", "value": angle, "expected": 0.0, "error": angle,
                 "tolerance": ref["angle_tolerance"], "ok": angle <= ref["angle_tolerance"], "absolute": True})
    return rows
