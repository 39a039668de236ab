"""The cross-check cases and the one mapping between YADE's and parrbsm's parameters.

Standard library only: YADE's scripts (run by YADE's own Python) and the harness (run by the
project's venv) both import this file, so a parameter is written down once.

A case is a 2D scene: convex polygons (CCW vertex lists), the fixed ones, one material and one
contact law, gravity, damping and an end time. YADE has no 2D body, so each polygon becomes a
prism of thickness t (z from 0 to t) whose moving DOFs are blocked to the plane
(`blockedDOFs = 'zXY'`); parrbsm runs the polygons with `[model] thickness = t`.

Parameter mapping (YADE Polyhedra, Law2_PolyhedraGeom_PolyhedraPhys_Volumetric; parrbsm contact):

| quantity | YADE | parrbsm |
|---|---|---|
| normal stiffness | F_n = k_n V_overlap, 1/k_n = 1/Y_1 + 1/Y_2 = 2/Y [N/m^3]; a flat edge-to-edge overlap delta over length L has V = L t delta | `[contact] kn = Y / 2` [Pa/m]: F_n = kn t L delta (two vertex contacts with L/2 each) |
| shear stiffness | k_s = Y P / 2 [N/m] per interaction, whatever its size (P is `PolyhedraMat.poisson`, a stiffness ratio) | `[contact] ks = Y P / (2 t L)` [Pa/m], L the contact length of the case (its edge-to-edge contact), so K_s = ks t L = k_s |
| friction | `frictionAngle` [rad] | `friction` [deg] |
| density | `density` of the prism: m = rho A t | `rho`; parrbsm's mass per thickness times t is the same m |
| normal damping | none (the law has no dashpot) | `restitution = 1` (no dashpot) |
| global damping | NewtonIntegrator(damping = a): F_i (1 - a sgn(F_i v_i)) | `[damping] local = a` (Cundall local, the same rule) |
| gravity | NewtonIntegrator(gravity = (g_x, g_y, 0)) | `[gravity] g = [g_x, g_y]` |
| time step | O.dt = fraction * dt_bound_yade (PWaveTimeStep ignores polyhedra; bound below) | `[time] safety = fraction` of parrbsm's own bound |

The stiffnesses agree exactly for flat edge-to-edge contacts. At a single corner (the rocking
block's pivot) they do not: YADE's overlap volume grows with the square of the penetration,
parrbsm's vertex spring linearly; both tend to the rigid-block solution as Y grows.

Each code runs at fractions of its own stability bound. YADE has none for polyhedra, so
`yade_dt_bound` gives one for the case's stiffest contact: omega^2 <= K_n (1/m_a + r_a^2/I_a +
1/m_b + r_b^2/I_b), K_n = k_n t L, r the block's largest centroid-to-vertex distance (the
inverse mass at a contact point along its normal is at most 1/m + r^2/I), dt = 2/omega.
"""

import json
import math

# Base parameters: concrete-like blocks, the values YADE's notes measured clean with.
Y = 1.0e9          # YADE Young's modulus [Pa]: kn = Y/2
P = 0.4            # YADE shear stiffness ratio: k_s = Y P / 2
RHO = 2000.0       # [kg/m^3]
T = 1.0            # prism thickness [m]


def rectangle(x0, y0, w, h):
    return [[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]]


def rotated(poly, cx, cy, angle):
    c, s = math.cos(angle), math.sin(angle)
    return [[cx + c * (x - cx) - s * (y - cy), cy + s * (x - cx) + c * (y - cy)] for x, y in poly]


def tilted_gravity(deg, g=9.81):
    """Gravity in the frame of a slope of `deg` degrees (the slope is the horizontal ground)."""
    b = math.radians(deg)
    return [g * math.sin(b), -g * math.cos(b)]


def _scene(name, blocks, fixed, gravity, end_time, contact_length, friction=30.0, damping=0.0,
           velocities=None, young=Y, record=None, **extra):
    s = {"name": name, "blocks": blocks, "fixed": fixed, "gravity": gravity, "end_time": end_time,
         "young": young, "shear_ratio": P, "rho": RHO, "thickness": T, "friction": friction,
         "damping": damping, "velocities": velocities or {}, "contact_length": contact_length,
         "record": record}
    s.update(extra)
    return s


# The cases; `small=True` gives the short versions the tests run.
ROCK_B, ROCK_H = 0.2, 1.0  # the rocking block: critical angle atan(b/h) = 11.31 deg
ROCK_ALPHA = math.atan(ROCK_B / ROCK_H)


def scene(name, young=Y, small=False, variant=None):
    """The 2D scene of a case (a JSON-able dict), with its observables' parameters."""
    ground = rectangle(-5.0, -1.0, 10.0, 1.0)
    if name == "slide":
        # 1 x 0.5 block on a slope; friction 20 deg: slides at 30 deg, sticks at 15 deg
        angle = {"slide": 30.0, "stick": 15.0}[variant or "slide"]
        return _scene(f"slide_{variant or 'slide'}", [ground, rectangle(0.0, 0.0, 1.0, 0.5)], [0],
                      tilted_gravity(angle), 1.0, 1.0, friction=20.0,
                      damping=0.3 if variant == "stick" else 0.0, young=young, record=1.0e-3,
                      slope=angle, block=1)
    if name == "collide":
        # two 1 x 1 blocks 0.1 m apart meeting face to face at 1 m/s each
        return _scene("collide", [rectangle(0.0, 0.0, 1.0, 1.0), rectangle(1.1, 0.0, 1.0, 1.0)], [],
                      [0.0, 0.0], 0.06, 1.0, friction=30.0, young=young, record=0.0,
                      velocities={"0": [1.0, 0.0], "1": [-1.0, 0.0]})
    if name == "rocking":
        # 0.2 x 1.0 block released from rest standing on its left corner, tilted by theta0
        frac = {"return": 0.9, "topple": 1.1}[variant or "return"]
        theta0 = frac * ROCK_ALPHA
        block = rotated(rectangle(0.0, 0.0, ROCK_B, ROCK_H), 0.0, 0.0, theta0)
        end = {"return": 1.3, "topple": 1.2}[variant or "return"]
        return _scene(f"rocking_{variant or 'return'}", [ground, block], [0], [0.0, -9.81], end,
                      ROCK_B, friction=40.0, young=young, record=2.0e-4, theta0=theta0, block=1)
    if name == "stack":
        n = 3 if small else 5
        blocks = [ground] + [rectangle(0.0, 0.5 * k, 1.0, 0.5) for k in range(n)]
        return _scene("stack", blocks, [0], [0.0, -9.81], 0.5 if small else 1.0, 1.0, friction=30.0,
                      damping=0.3, young=young, record=None)
    if name == "wall":
        # running bond of 0.5 x 0.25 bricks, 1.5 m long, half bricks at the ends; 1 mm head joints so
        # that bricks of a course do not touch (their contact is not part of the cross-check)
        courses = 2 if small else 3
        w, h, gap = 0.5, 0.25, 1.0e-3
        blocks = [rectangle(-1.0, -1.0, 3.5, 1.0)]
        for c in range(courses):
            # head joints on a w/2 grid, every course spanning [gap/2, 3 w - gap/2]
            cuts = [0.0, w, 2 * w, 3 * w] if c % 2 == 0 else [0.0, w / 2, 1.5 * w, 2.5 * w, 3 * w]
            blocks += [rectangle(a + gap / 2, c * h, b - a - gap, h) for a, b in zip(cuts[:-1], cuts[1:])]
        return _scene("wall", blocks, [0], [0.0, -9.81], 0.5 if small else 1.0, w, friction=30.0,
                      damping=0.3, young=young, record=None, brick_height=h, courses=courses)
    raise KeyError(name)


# dt of the comparison runs, as a fraction of each code's own bound (the sweep covers the rest):
# the collision lasts only 6 steps at 0.5, so it is compared at 0.1; the undamped slide rings on
# its contacts (docs/stability.md) and at 0.5 of parrbsm's bound from its contacts (7e-4 s) it
# slides 1.3% further than YADE, so it is compared at 0.15
BASE_FRACTION = {"slide": 0.15, "collide": 0.1, "rocking": 0.5, "stack": 0.5, "wall": 0.5}

# The runs a case consists of (a case name and its variants).
RUNS = {"slide": ["slide", "stick"], "collide": [None], "rocking": ["return", "topple"], "stack": [None],
        "wall": [None]}


def yade_contact(s):
    """YADE's material for the scene: Y, P, density, friction angle [rad]."""
    return {"young": s["young"], "poisson": s["shear_ratio"], "density": s["rho"],
            "frictionAngle": math.radians(s["friction"])}


def parrbsm_contact(s):
    """parrbsm's contact stiffness per unit area [Pa/m]: kn = Y/2, ks = Y P / (2 t L)."""
    kn = s["young"] / 2.0
    ks = s["young"] * s["shear_ratio"] / (2.0 * s["thickness"] * s["contact_length"])
    return kn, ks


def _area_inertia(poly):
    """Area, centroid and polar moment about the centroid of a polygon (per unit thickness)."""
    a = cx = cy = ixx = 0.0
    n = len(poly)
    for i in range(n):
        x0, y0 = poly[i]
        x1, y1 = poly[(i + 1) % n]
        cr = x0 * y1 - x1 * y0
        a += cr
        cx += (x0 + x1) * cr
        cy += (y0 + y1) * cr
        ixx += (x0 * x0 + x0 * x1 + x1 * x1 + y0 * y0 + y0 * y1 + y1 * y1) * cr
    a /= 2.0
    cx /= 6.0 * a
    cy /= 6.0 * a
    j = ixx / 12.0 - a * (cx * cx + cy * cy)
    return a, (cx, cy), j


def yade_dt_bound(s):
    """2/omega for the stiffest block-pair contact of the scene (see the module docstring)."""
    kn = s["young"] / 2.0
    inv = []
    for i, poly in enumerate(s["blocks"]):
        if i in s["fixed"]:
            inv.append(0.0)
            continue
        a, (cx, cy), j = _area_inertia(poly)
        m, inertia = s["rho"] * a * s["thickness"], s["rho"] * j * s["thickness"]
        r2 = max((x - cx) ** 2 + (y - cy) ** 2 for x, y in poly)
        inv.append(1.0 / m + r2 / inertia)
    longest = max(math.dist(p[k], p[(k + 1) % len(p)]) for i, p in enumerate(s["blocks"]) if i not in s["fixed"]
                  for k in range(len(p)))
    inv = sorted(inv)
    omega2 = kn * s["thickness"] * longest * (inv[-1] + inv[-2] if len(inv) > 1 else inv[-1])
    return 2.0 / math.sqrt(omega2)


def twin_case(s, safety=0.9):
    """The parrbsm twin of a scene, as case-file text."""
    kn, ks = parrbsm_contact(s)
    lines = [f"# parrbsm twin of the YADE cross-check case '{s['name']}' (validation/yade/mapping.py)",
             "[case]", f'name = "{s["name"]}"', 'description = "YADE cross-check twin"', ""]
    for poly in s["blocks"]:
        lines += ["[[block]]", "vertices = " + json.dumps([[float(x), float(y)] for x, y in poly]), ""]
    lines += ["[materials.rock]", f"E = {s['young']!r}", "nu = 0.0", f"rho = {s['rho']!r}", "",
              "[model]", f"thickness = {s['thickness']!r}", 'formulation = "plane_stress"', "",
              "[contact]", f"kn = {kn!r}", f"ks = {ks!r}", f"friction = {s['friction']!r}", "restitution = 1.0", "",
              "[gravity]", f"g = [{s['gravity'][0]!r}, {s['gravity'][1]!r}]", ""]
    if s["fixed"]:
        lines += ["[[fixed]]", f"select = {{ ids = {json.dumps(s['fixed'])} }}", ""]
    for bid, v in sorted(s["velocities"].items()):
        lines += ["[[initial_velocity]]", f"select = {{ ids = [{int(bid)}] }}", f"velocity = [{v[0]!r}, {v[1]!r}]", ""]
    if s["damping"]:
        lines += ["[damping]", f"local = {s['damping']!r}", ""]
    # dt is this fraction of the stability bound, as YADE's is of its own: no ringing limit
    # (contact_steps = pi never binds below the bound, docs/stability.md)
    lines += ["[time]", f"end_time = {s['end_time']!r}", f"safety = {safety!r}", "contact_steps = 3.1416", ""]
    if s["record"] is None:  # a few frames: the observables are the final state
        frames = f"interval = {s['end_time'] / 10!r}"
    elif s["record"] == 0.0:  # every step
        frames = "every = 1"
    else:
        frames = f"interval = {s['record']!r}"
    lines += ["[output]", frames, "vertices = false", ""]
    return "\n".join(lines)
