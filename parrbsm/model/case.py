"""Case files: TOML text in, a validated plain dict out.

Every rejection is a CaseError naming the file, the dotted key and what is allowed, so the command
line can print one line and exit with status 2.
"""

import math
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ..errors import CaseError

GEOMETRY_KINDS = ("grid", "voronoi", "voronoi_disc", "bricks", "mesh")
FORMULATIONS = ("plane_strain", "plane_stress")
ELEMENTS = ("rigid", "linear")
LINEAR_PENALTY = 1.5  # interface penalty of linear elements, kappa = p M_b (physics/element.py)
FUNCTION_KINDS = ("constant", "ramp", "table", "sine", "step")
DOF_NAMES = ("x", "y", "rz")


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


class _Checker:
    """Walks one table of the case, consuming keys, so leftovers can be reported as unknown."""

    def __init__(self, source, table, path):
        self.source = source
        self.table = dict(table)
        self.path = path
        self.values = {}  # what the accessors returned, defaults included (validate_reference keeps them)

    def key(self, name):
        return f"{self.path}.{name}" if self.path else name

    def fail(self, name, message):
        raise CaseError(self.source, self.key(name) if name else self.path, message)

    def missing(self, name, what):
        """A required key that is absent; a key of this table that parrbsm has not read and
        whose name is close to it is named as the likely misspelling."""
        import difflib
        near = difflib.get_close_matches(name, list(self.table), n=1, cutoff=0.75)
        hint = f" ({self.key(near[0])} is not a key parrbsm knows here: a misspelling of {name}?)" if near else ""
        self.fail(name, f"is missing: {what}{hint}")

    def has(self, name):
        return name in self.table

    def number(self, name, default=None, lo=None, hi=None, lo_open=False, hi_open=False, required=False):
        if name not in self.table:
            if required:
                self.missing(name, "a number is required")
            return self._kept(name, default)
        v = self.table.pop(name)
        if not _is_number(v) or not math.isfinite(v):
            self.fail(name, f"must be a finite number, got {v!r}")
        v = float(v)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            self.fail(name, f"must be {'>' if lo_open else '>='} {lo:g}, got {v:g}")
        if hi is not None and (v > hi or (hi_open and v == hi)):
            self.fail(name, f"must be {'<' if hi_open else '<='} {hi:g}, got {v:g}")
        return self._kept(name, v)

    def integer(self, name, default=None, lo=None, required=False):
        if name not in self.table:
            if required:
                self.missing(name, "an integer is required")
            return self._kept(name, default)
        v = self.table.pop(name)
        if not isinstance(v, int) or isinstance(v, bool):
            self.fail(name, f"must be an integer, got {v!r}")
        if lo is not None and v < lo:
            self.fail(name, f"must be >= {lo}, got {v}")
        return self._kept(name, v)

    def string(self, name, default=None, choices=None, required=False):
        if name not in self.table:
            if required:
                allowed = f" (one of {', '.join(choices)})" if choices else ""
                self.missing(name, f"a string is required{allowed}")
            return self._kept(name, default)
        v = self.table.pop(name)
        if not isinstance(v, str):
            self.fail(name, f"must be a string, got {v!r}")
        if choices is not None and v not in choices:
            self.fail(name, f"must be one of {', '.join(choices)}; got {v!r}")
        return self._kept(name, v)

    def boolean(self, name, default):
        if name not in self.table:
            return self._kept(name, default)
        v = self.table.pop(name)
        if not isinstance(v, bool):
            self.fail(name, f"must be true or false, got {v!r}")
        return self._kept(name, v)

    def vector(self, name, n=2, default=None, required=False, positive=False):
        if name not in self.table:
            if required:
                self.missing(name, f"a list of {n} numbers is required")
            return self._kept(name, default)
        v = self.table.pop(name)
        if (not isinstance(v, list) or len(v) != n
                or not all(_is_number(x) and math.isfinite(x) for x in v)):
            self.fail(name, f"must be a list of {n} finite numbers, got {v!r}")
        if positive and not all(x > 0 for x in v):
            self.fail(name, f"entries must be > 0, got {v!r}")
        return self._kept(name, [float(x) for x in v])

    def int_vector(self, name, n=2, lo=1, required=False, default=None):
        if name not in self.table:
            if required:
                self.missing(name, f"a list of {n} integers is required")
            return self._kept(name, default)
        v = self.table.pop(name)
        if (not isinstance(v, list) or len(v) != n
                or not all(isinstance(x, int) and not isinstance(x, bool) and x >= lo for x in v)):
            self.fail(name, f"must be a list of {n} integers >= {lo}, got {v!r}")
        return self._kept(name, list(v))

    def sub(self, name, required=False):
        if name not in self.table:
            if required:
                self.missing(name, "a table is required")
            return None
        v = self.table.pop(name)
        if not isinstance(v, dict):
            self.fail(name, f"must be a table, got {v!r}")
        return _Checker(self.source, v, self.key(name))

    def subs(self, name):
        if name not in self.table:
            return []
        v = self.table.pop(name)
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            self.fail(name, f"must be an array of tables ([[{name}]]), got {v!r}")
        return [_Checker(self.source, x, f"{self.key(name)}[{i}]") for i, x in enumerate(v)]

    def raw(self, name, default=None):
        return self._kept(name, self.table.pop(name, default))

    def _kept(self, name, value):
        self.values[name] = value
        return value

    def done(self, allowed_hint=None):
        if self.table:
            name = sorted(self.table)[0]
            hint = f"; allowed here: {', '.join(allowed_hint)}" if allowed_hint else ""
            self.fail(name, f"unknown key{hint}")


def _selection(c, name="select", required=True):
    s = c.sub(name, required=required)
    if s is None:
        return None
    present = [k for k in ("box", "ids", "group", "points", "all") if s.has(k)]
    if len(present) != 1:
        s.fail(None, "must give exactly one of box = [xmin, ymin, xmax, ymax], ids = [...], "
                     "group = \"name\", points = [[x, y], ...] or all = true")
    kind = present[0]
    if kind == "box":
        box = s.vector("box", n=4)
        if not (box[0] <= box[2] and box[1] <= box[3]):
            s.fail("box", f"needs xmin <= xmax and ymin <= ymax, got {box}")
        out = {"box": box}
    elif kind == "ids":
        ids = s.raw("ids")
        if (not isinstance(ids, list) or not ids
                or not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in ids)):
            s.fail("ids", f"must be a non-empty list of block ids >= 0, got {ids!r}")
        out = {"ids": ids}
    elif kind == "group":
        out = {"group": s.string("group")}
    elif kind == "points":
        pts = s.raw("points")
        if not (isinstance(pts, list) and pts and all(isinstance(p, list) and len(p) == 2
                                                       and all(_is_number(x) for x in p) for p in pts)):
            s.fail("points", f"must list points [[x, y], ...] (the blocks containing them), got {pts!r}")
        out = {"points": [[float(x) for x in p] for p in pts]}
    else:
        if s.boolean("all", True) is not True:
            s.fail("all", "only all = true is meaningful")
        out = {"all": True}
    s.done(["box", "ids", "group", "points", "all"])
    return out


def _function(c):
    f = c.sub("function")
    if f is None:
        return {"kind": "constant"}
    kind = f.string("kind", "constant", FUNCTION_KINDS)
    out = {"kind": kind}
    if kind == "ramp":
        out["duration"] = f.number("duration", required=True, lo=0.0, lo_open=True)
    elif kind == "sine":
        out["frequency"] = f.number("frequency", required=True, lo=0.0, lo_open=True)
        out["phase"] = f.number("phase", 0.0)
    elif kind == "step":
        out["start"] = f.number("start", 0.0, lo=0.0)
        out["stop"] = f.number("stop", math.inf, lo=0.0)
        if out["stop"] <= out["start"]:
            f.fail("stop", f"must be later than start ({out['start']:g} s), got {out['stop']:g} s")
    elif kind == "table":
        pts = f.raw("points")
        ok = (isinstance(pts, list) and len(pts) >= 2
              and all(isinstance(p, list) and len(p) == 2 and all(_is_number(x) for x in p) for p in pts))
        if not ok:
            f.fail("points", "must be a list of at least two [time, value] pairs")
        if not all(math.isfinite(x) for p in pts for x in p):
            f.fail("points", "must be finite numbers (no nan or inf)")
        ts = [float(p[0]) for p in pts]
        if any(b <= a for a, b in zip(ts, ts[1:])):
            f.fail("points", "times must increase strictly")
        out["points"] = [[float(p[0]), float(p[1])] for p in pts]
    f.done(["kind", "duration", "frequency", "phase", "start", "stop", "points"])
    return out


def _material(c, name):
    E = c.number("E", required=True)
    if E <= 0:
        c.fail("E", f"Young's modulus must be > 0 Pa, got {E:g}")
    nu = c.number("nu", 0.0)
    if not (-1.0 < nu < 0.5):
        c.fail("nu", f"Poisson's ratio must satisfy -1 < nu < 0.5, got {nu:g}")
    rho = c.number("rho", required=True)
    if rho <= 0:
        c.fail("rho", f"density must be > 0 kg/m^3, got {rho:g}")
    given = {k for k in ("fracture_energy", "shear_fracture_energy") if c.has(k)}
    out = {"name": name, "E": E, "nu": nu, "rho": rho,
           # bond strength (fracture); absent: bonds never break
           "tensile_strength": c.number("tensile_strength", None, lo=0.0),
           "cohesion": c.number("cohesion", None, lo=0.0),
           "friction": c.number("friction", 30.0, lo=0.0, hi=90.0, hi_open=True),
           # softening: energy per unit crack area (J/m^2); absent: bonds break brittlely
           "fracture_energy": c.number("fracture_energy", None, lo=0.0, lo_open=True)}
    out["shear_fracture_energy"] = c.number("shear_fracture_energy", out["fracture_energy"], lo=0.0, lo_open=True)
    # unknown keys first: a misspelt tensile_strength must be named as such, not as a strength left out
    c.done(["E", "nu", "rho", "tensile_strength", "cohesion", "friction", "fracture_energy",
            "shear_fracture_energy"])
    for key in sorted(given):
        if out["tensile_strength"] is None and out["cohesion"] is None:
            c.fail(key, "needs tensile_strength or cohesion (the stress at which the crack starts)")
    if "shear_fracture_energy" in given and out["fracture_energy"] is None:
        c.fail("shear_fracture_energy", "needs fracture_energy (mode I) as well")
    return out


def _contact_properties(c, defaults=None):
    d = dict(defaults or {"stiffness": "blocks", "kn": None, "ks": None, "penalty": 1.0, "friction": 30.0,
                          "cohesion": 0.0, "restitution": 1.0})
    if c.has("stiffness"):
        d["stiffness"] = c.string("stiffness", choices=("blocks", "joint"))
    if c.has("kn"):
        d["kn"] = c.number("kn", lo=0.0, lo_open=True)
        d["stiffness"] = "joint"
    if c.has("ks"):
        d["ks"] = c.number("ks", lo=0.0)
    d["penalty"] = c.number("penalty", d["penalty"], lo=0.0, lo_open=True)
    d["friction"] = c.number("friction", d["friction"], lo=0.0, hi=90.0, hi_open=True)
    d["cohesion"] = c.number("cohesion", d["cohesion"], lo=0.0)
    d["restitution"] = c.number("restitution", d["restitution"], lo=0.0, hi=1.0, lo_open=True)
    if d["restitution"] < 0.136:
        c.fail("restitution", f"must be >= 0.136: a linear contact dashpot that cannot pull gives no less "
                              f"(critical damping gives e = exp(-2)); got {d['restitution']:g}")
    if d["stiffness"] == "joint" and d["kn"] is None:
        c.fail("kn", "is missing: stiffness = \"joint\" needs kn (Pa/m, traction per unit overlap)")
    return d


def _geometry(c, source_dir, required=True):
    g = c.sub("geometry", required=required)
    if g is None:
        return {"kind": None, "material": None, "bonded": False}
    kind = g.string("kind", required=True, choices=GEOMETRY_KINDS)
    out = {"kind": kind, "material": g.string("material", None), "bonded": g.boolean("bonded", True)}
    if kind in ("grid", "voronoi"):
        out["origin"] = g.vector("origin", default=[0.0, 0.0])
        out["size"] = g.vector("size", required=True, positive=True)
    if kind == "grid":
        out["cells"] = g.int_vector("cells", required=True)
        allowed = ["kind", "material", "bonded", "origin", "size", "cells"]
    elif kind == "voronoi":
        out["blocks"] = g.integer("blocks", required=True, lo=2)
        out["seed"] = g.integer("seed", 0, lo=0)
        out["relax"] = g.integer("relax", 0, lo=0)
        allowed = ["kind", "material", "bonded", "origin", "size", "blocks", "seed", "relax"]
    elif kind == "voronoi_disc":
        out["center"] = g.vector("center", default=[0.0, 0.0])
        out["radius"] = g.number("radius", required=True, lo=0.0, lo_open=True)
        out["blocks"] = g.integer("blocks", required=True, lo=2)
        out["seed"] = g.integer("seed", 0, lo=0)
        out["relax"] = g.integer("relax", 0, lo=0)
        out["sides"] = g.integer("sides", None, lo=8)
        allowed = ["kind", "material", "bonded", "center", "radius", "blocks", "seed", "relax", "sides"]
    elif kind == "bricks":
        out["origin"] = g.vector("origin", default=[0.0, 0.0])
        out["brick"] = g.vector("brick", required=True, positive=True)
        out["courses"] = g.integer("courses", required=True, lo=1)
        out["bricks_per_course"] = g.integer("bricks_per_course", required=True, lo=1)
        allowed = ["kind", "material", "bonded", "origin", "brick", "courses", "bricks_per_course"]
    else:
        name = g.string("file", required=True)
        path = (source_dir / name) if not Path(name).is_absolute() else Path(name)
        out["file"] = str(path)
        out["scale"] = g.number("scale", 1.0, lo=0.0, lo_open=True)
        allowed = ["kind", "material", "bonded", "file", "scale"]
    g.done(allowed)
    return out


# [reference]: the analytic checks of run/reference.py
REFERENCE_KINDS = ("cantilever_static", "cantilever_frequency", "pwave", "energy_balance", "support_reaction",
         "sliding_block", "sliding_mass", "stack_forces", "fracture_zones", "splitting_strength",
         "crack_angle", "notched_beam", "elastic_constants")


def validate_reference(r, supports=()):
    kind = r.string("kind", required=True, choices=REFERENCE_KINDS)
    r.number("tolerance", required=True, lo=0.0, lo_open=True)
    keys = ["kind", "tolerance", "description"]
    r.string("description", "")
    if kind in ("cantilever_static", "cantilever_frequency"):
        r.vector("tip", n=4, required=True)
        r.number("end_x", required=True)
        r.number("length", required=True, lo=0.0, lo_open=True)
        r.number("height", required=True, lo=0.0, lo_open=True)
        r.number("load", required=kind == "cantilever_static")
        keys += ["tip", "end_x", "length", "height", "load"]
    elif kind == "pwave":
        r.vector("gauge", n=4, required=True)
        r.number("distance", required=True, lo=0.0, lo_open=True)
        r.number("stress", required=True)
        r.number("velocity_tolerance", required=True, lo=0.0, lo_open=True)
        r.string("wave", "bar", ("bar", "p"))
        keys += ["gauge", "distance", "stress", "velocity_tolerance", "wave"]
    elif kind == "support_reaction":
        r.vector("support", n=4, required=True)
        keys += ["support"]
    elif kind == "sliding_block":
        r.integer("block", required=True, lo=0)
        r.number("slope", required=True, lo=0.0, hi=90.0)
        r.number("friction", required=True, lo=0.0, hi=90.0)
        r.number("rest_tolerance", 1e-6, lo=0.0, lo_open=True)
        keys += ["block", "slope", "friction", "rest_tolerance"]
    elif kind == "sliding_mass":
        r.vector("box", n=4, required=True)
        r.number("slope", required=True, lo=0.0, hi=90.0)
        r.number("friction", required=True, lo=0.0, hi=90.0)
        keys += ["box", "slope", "friction"]
    elif kind == "stack_forces":
        ids = r.raw("blocks")
        if not (isinstance(ids, list) and len(ids) >= 2 and all(isinstance(i, int) for i in ids)):
            r.fail("blocks", "must list the stack's block ids from the bottom (support) up")
        keys += ["blocks"]
    elif kind == "fracture_zones":
        z = r.raw("zones")
        if not (isinstance(z, list) and z and all(isinstance(p, list) and len(p) == 2 for p in z)):
            r.fail("zones", "must be a list of [x_min, x_max] ranges")
        r.integer("min_breaks", 1, lo=1)
        keys += ["zones", "min_breaks"]
    elif kind == "splitting_strength":
        if not supports:
            r.fail("platen", "names the loading platen's support group, but the case has no [[fixed]] or "
                             "[[prescribed_velocity]]")
        r.string("platen", required=True, choices=tuple(supports))
        r.number("diameter", required=True, lo=0.0, lo_open=True)
        r.number("tensile_strength", required=True, lo=0.0, lo_open=True)
        r.number("angle_tolerance", 10.0, lo=0.0, lo_open=True, hi=90.0)
        keys += ["platen", "diameter", "tensile_strength", "angle_tolerance"]
    elif kind == "elastic_constants":
        if r.number("stress", required=True) == 0.0:
            r.fail("stress", "must be the uniaxial traction along x pulling the specimen, not 0")
        r.vector("box", n=4)
        keys += ["stress", "box"]
    elif kind == "notched_beam":
        if not supports:
            r.fail("platen", "names the loading platen's support group, but the case has no [[fixed]] or "
                             "[[prescribed_velocity]]")
        r.string("platen", required=True, choices=tuple(supports))
        span = r.number("span", required=True, lo=0.0, lo_open=True)
        depth = r.number("depth", required=True, lo=0.0, lo_open=True)
        notch = r.number("notch", required=True, lo=0.0, hi=depth, hi_open=True)
        length = r.number("length", span, lo=span)
        mesh = r.number("mesh", depth / 80.0, lo=0.0, lo_open=True, hi=depth / 4.0)
        if notch > depth - 4.0 * mesh:
            r.fail("notch", f"leaves {depth - notch:g} m of ligament: the reference needs at least 4 elements of "
                            f"mesh = {mesh:g} m across it")
        for what, value in (("depth", depth), ("notch", notch), ("span / 2", 0.5 * span), ("length / 2", 0.5 * length)):
            cells = value / mesh
            if abs(cells - round(cells)) > 1e-6 * max(1.0, cells):
                r.fail("mesh", f"{mesh:g} m does not divide {what} = {value:g} m: the reference's elements "
                               f"must end on the notch tip, the support and the beam's end")
        keys += ["platen", "span", "depth", "notch", "length", "mesh"]
    elif kind == "crack_angle":
        tips, boxes = r.raw("tips"), r.raw("boxes")
        pair = lambda p, n: isinstance(p, list) and len(p) == n and all(_is_number(x) for x in p)  # noqa: E731
        if not (isinstance(tips, list) and tips and all(pair(p, 2) for p in tips)):
            r.fail("tips", "must list the notch tips [[x, y], ...]")
        if not (isinstance(boxes, list) and len(boxes) == len(tips) and all(pair(b, 4) for b in boxes)):
            r.fail("boxes", f"must give one [x0, y0, x1, y1] per tip ({len(tips)}): where each tip's crack runs")
        r.vector("notch", n=2, required=True)
        r.number("angle", required=True, lo=0.0, hi=90.0)
        keys += ["tips", "boxes", "notch", "angle"]
    r.done(keys)


def parse_case(text, source="<case>"):
    """Validate case text; return a dict of plain values (lists, floats, strings)."""
    source = str(source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseError(source, None, f"is not valid TOML: {exc}") from None
    except RecursionError:
        raise CaseError(source, None, "is not a case file: its TOML nests too deeply") from None
    source_dir = Path(source).resolve().parent if source != "<case>" else Path.cwd()
    c = _Checker(source, data, "")
    case = {"source": source, "text": text}

    meta = c.sub("case")
    if meta is not None:
        case["name"] = meta.string("name", None)
        case["description"] = meta.string("description", "")
        meta.done(["name", "description"])
    else:
        case["name"], case["description"] = None, ""
    if not case["name"]:
        case["name"] = Path(source).stem if source != "<case>" else "case"
    elif (any(c in case["name"] for c in "/\\\0") or case["name"] in (".", "..") or len(case["name"].encode()) > 200):
        raise CaseError(source, "case.name", f"must be a plain file name (no folders, no '..', at most 200 "
                        f"bytes): it names the output NAME.h5; got {case['name']!r}")

    case["blocks"] = []
    for i, b in enumerate(c.subs("block")):
        v = b.raw("vertices")
        ok = (isinstance(v, list) and len(v) >= 3 and all(isinstance(p, list) and len(p) == 2
              and all(_is_number(x) and math.isfinite(x) for x in p) for p in v))
        if not ok:
            b.fail("vertices", "must be a list of at least 3 [x, y] points, counter-clockwise")
        case["blocks"].append({"vertices": [[float(x), float(y)] for x, y in v],
                               "material": b.string("material", None)})
        b.done(["vertices", "material"])
    case["geometry"] = _geometry(c, source_dir, required=not case["blocks"])

    mats = c.sub("materials", required=True)
    case["materials"] = {}
    for name in list(mats.table):
        m = mats.sub(name)
        case["materials"][name] = _material(m, name)
    if not case["materials"]:
        mats.fail(None, "needs at least one material: [materials.NAME] with E, nu, rho")
    default, where = case["geometry"]["material"], "geometry.material"
    if default is None and case["blocks"] and case["blocks"][0]["material"]:
        default, where = case["blocks"][0]["material"], "block[0].material"
    if default is None:
        if len(case["materials"]) > 1:
            raise CaseError(source, "geometry.material",
                            f"is missing: name the default material, one of {', '.join(case['materials'])}")
        default = next(iter(case["materials"]))
    if default not in case["materials"]:
        raise CaseError(source, where,
                        f"must be one of the materials defined: {', '.join(case['materials'])}; got {default!r}")
    case["geometry"]["material"] = default
    for i, b in enumerate(case["blocks"]):
        if b["material"] is None:
            b["material"] = default
        elif b["material"] not in case["materials"]:
            raise CaseError(source, f"block[{i}].material", f"must be one of the materials defined: "
                            f"{', '.join(case['materials'])}; got {b['material']!r}")
    case["material_regions"] = []
    for r in c.subs("material_region"):
        sel = _selection(r)
        mat = r.string("material", required=True, choices=tuple(case["materials"]))
        r.done(["select", "material"])
        case["material_regions"].append({"select": sel, "material": mat})

    case["deletes"] = []
    for d in c.subs("delete"):  # blocks of the generated part removed (a notch, an opening)
        case["deletes"].append({"select": _selection(d)})
        d.done(["select"])

    case["joints"] = []
    for j in c.subs("joint"):
        present = [k for k in ("line", "polyline", "group") if j.has(k)]
        if len(present) != 1:
            j.fail(None, "give exactly one of line = [[x0, y0], [x1, y1]], polyline = [[x, y], ...] or "
                         "group = \"name\"")
        kind = present[0]
        if kind == "group":
            entry = {"group": j.string("group")}
        else:
            pts = j.raw(kind)
            ok = (isinstance(pts, list) and len(pts) >= 2 and (kind == "polyline" or len(pts) == 2)
                  and all(isinstance(p, list) and len(p) == 2 and all(_is_number(x) for x in p) for p in pts))
            if not ok:
                j.fail(kind, "must be a list of [x, y] points" + (" (two for a line)" if kind == "line" else ""))
            entry = {"polyline": [[float(x), float(y)] for x, y in pts]}
        entry["tolerance"] = j.number("tolerance", None, lo=0.0, lo_open=True)
        j.done(["line", "polyline", "group", "tolerance"])
        case["joints"].append(entry)

    k = c.sub("contact")
    case["contact"] = _contact_properties(k) if k is not None else _contact_properties(_Checker(source, {}, "contact"))
    if k is not None:
        case["contact"]["margin"] = k.number("margin", None, lo=0.0, lo_open=True)
        k.done(["stiffness", "kn", "ks", "penalty", "friction", "cohesion", "restitution", "margin"])
    else:
        case["contact"]["margin"] = None
    case["contact_pairs"] = []
    for i, cp in enumerate(c.subs("contact_pair")):
        mats = cp.raw("materials")
        if (not isinstance(mats, list) or len(mats) != 2 or not all(m in case["materials"] for m in mats)):
            cp.fail("materials", f"must name two materials of {', '.join(case['materials'])}; got {mats!r}")
        props = _contact_properties(cp, case["contact"])
        props["materials"] = mats
        cp.done(["materials", "stiffness", "kn", "ks", "penalty", "friction", "cohesion", "restitution"])
        case["contact_pairs"].append(props)

    m = c.sub("model")
    model = {"thickness": 1.0, "formulation": "plane_strain", "penalty": 1.0, "element": "rigid"}
    if m is not None:
        model["thickness"] = m.number("thickness", 1.0, lo=0.0, lo_open=True)
        model["formulation"] = m.string("formulation", "plane_strain", FORMULATIONS)
        model["element"] = m.string("element", "rigid", ELEMENTS)
        if model["element"] == "linear":
            # the interfaces' penalty over the element's stiffness; p > 1 keeps D' positive (element.py)
            model["penalty"] = m.number("penalty", LINEAR_PENALTY, lo=1.0, lo_open=True)
        else:
            model["penalty"] = m.number("penalty", 1.0, lo=0.0, lo_open=True)
        m.done(["thickness", "formulation", "penalty", "element"])
    case["model"] = model

    gr = c.sub("gravity")
    case["gravity"], case["gravity_function"] = None, None
    if gr is not None:
        case["gravity"] = gr.vector("g", required=True)
        if gr.has("function"):  # body force m g f(t), e.g. ramped up to a limit load
            case["gravity_function"] = _function(gr)
        gr.done(["g", "function"])

    def _dofs(f):
        dofs = f.raw("dofs", list(DOF_NAMES))
        if (not isinstance(dofs, list) or not dofs or not all(d in DOF_NAMES for d in dofs)
                or len(set(dofs)) != len(dofs)):
            f.fail("dofs", f"must be a non-empty list drawn from {list(DOF_NAMES)}, got {dofs!r}")
        return dofs

    case["fixed"] = []
    for f in c.subs("fixed"):
        sel = _selection(f)
        dofs = _dofs(f)
        name = f.string("name", f"fixed[{len(case['fixed'])}]")
        f.done(["select", "dofs", "name"])
        case["fixed"].append({"select": sel, "dofs": dofs, "name": name})

    case["prescribed_velocity"] = []
    for p in c.subs("prescribed_velocity"):
        entry = {"select": _selection(p), "velocity": p.vector("velocity", default=[0.0, 0.0]),
                 "angular": p.number("angular", 0.0), "function": _function(p), "dofs": _dofs(p),
                 "name": p.string("name", f"prescribed_velocity[{len(case['prescribed_velocity'])}]")}
        p.done(["select", "velocity", "angular", "function", "dofs", "name"])
        case["prescribed_velocity"].append(entry)
    names = [e["name"] for e in case["fixed"] + case["prescribed_velocity"]]
    for i, e in enumerate(case["fixed"] + case["prescribed_velocity"]):
        if names.index(e["name"]) != i:
            table = "fixed" if i < len(case["fixed"]) else "prescribed_velocity"
            k = i if i < len(case["fixed"]) else i - len(case["fixed"])
            raise CaseError(case["source"], f"{table}[{k}].name", f"\"{e['name']}\" names another support "
                            "group already: each [[fixed]] and [[prescribed_velocity]] needs its own name")

    case["point_loads"] = []
    for p in c.subs("point_load"):
        entry = {"at": p.vector("at", required=True), "force": p.vector("force", default=[0.0, 0.0]),
                 "moment": p.number("moment", 0.0), "function": _function(p)}
        p.done(["at", "force", "moment", "function"])
        case["point_loads"].append(entry)

    case["edge_loads"] = []
    for p in c.subs("edge_load"):
        sel = _selection(p)
        if "box" not in sel:
            p.fail("select", "edge loads select boundary edges by box = [xmin, ymin, xmax, ymax] only")
        entry = {"select": sel, "traction": p.vector("traction", required=True), "function": _function(p)}
        p.done(["select", "traction", "function"])
        case["edge_loads"].append(entry)

    case["initial_velocity"] = []
    for p in c.subs("initial_velocity"):
        entry = {"select": _selection(p), "velocity": p.vector("velocity", default=[0.0, 0.0]),
                 "angular": p.number("angular", 0.0), "center": p.vector("center", default=None)}
        p.done(["select", "velocity", "angular", "center"])
        case["initial_velocity"].append(entry)

    d = c.sub("damping")
    case["damping"] = {"mass": 0.0, "local": 0.0}
    if d is not None:
        case["damping"]["mass"] = d.number("mass", 0.0, lo=0.0)
        case["damping"]["local"] = d.number("local", 0.0, lo=0.0, hi=1.0, hi_open=True)
        d.done(["mass", "local"])

    t = c.sub("time", required=True)
    has_end, has_steps = t.has("end_time"), t.has("steps")
    if has_end == has_steps:
        t.fail(None, "give exactly one of end_time (seconds) or steps")
    tm = {"end_time": t.number("end_time", None, lo=0.0, lo_open=True),
          "steps": t.integer("steps", None, lo=1)}
    dt = t.raw("dt", "auto")
    if dt != "auto" and not (_is_number(dt) and math.isfinite(dt) and dt > 0):
        t.fail("dt", f"must be \"auto\" or a number > 0 (seconds), got {dt!r}")
    tm["dt"] = dt if dt == "auto" else float(dt)
    tm["safety"] = t.number("safety", 0.9, lo=0.0, hi=1.0, lo_open=True)
    tm["contact_steps"] = t.number("contact_steps", 10.0, lo=2.0 * math.pi / 2.0)
    t.done(["end_time", "steps", "dt", "safety", "contact_steps"])
    case["time"] = tm

    o = c.sub("output")
    out = {"file": None, "every": None, "interval": None, "blocks": True, "interfaces": True,
           "energies": True, "energy_every": None, "vertices": True, "xdmf": True, "stresses": True}
    if o is not None:
        out["file"] = o.string("file", None)
        out["every"] = o.integer("every", None, lo=1)
        out["interval"] = o.number("interval", None, lo=0.0, lo_open=True)
        if out["every"] is not None and out["interval"] is not None:
            o.fail("every", "give every (steps) or interval (seconds), not both")
        given = {k for k in ("xdmf", "stresses") if o.has(k)}
        for k in ("blocks", "interfaces", "energies", "vertices", "xdmf", "stresses"):
            out[k] = o.boolean(k, out[k])
        # a switch asked for explicitly that another one turns off would be dropped without a word
        if "xdmf" in given and out["xdmf"] and not out["vertices"]:
            o.fail("xdmf", "needs vertices = true: ParaView draws the blocks from them (leave xdmf out, or keep "
                           "the vertices)")
        if "stresses" in given and out["stresses"] and not out["blocks"]:
            o.fail("stresses", "needs blocks = true: the block stresses are written with the blocks' frames")
        out["energy_every"] = o.integer("energy_every", None, lo=1)
        o.done(["file", "every", "interval", "blocks", "interfaces", "energies", "energy_every",
                "vertices", "xdmf", "stresses"])
    case["output"] = out

    k = c.sub("checks")
    # contact and fracture scenes: their ledger is second order (contact/stage.py); shipped scenes
    # close to 1e-5 or better, 1e-2 leaves room for fast rotation; bonded scenes are exact
    loose = bool(case["blocks"]) or not case["geometry"]["bonded"] or bool(case["joints"]) or any(
        m["tensile_strength"] is not None or m["cohesion"] is not None for m in case["materials"].values())
    tol = 0.01 if loose else 0.05
    case["checks"] = {"energy_tolerance": tol, "growth_factor": 1e3, "penetration": 0.25}
    if k is not None:
        case["checks"]["energy_tolerance"] = k.number("energy_tolerance", tol, lo=0.0, lo_open=True)
        case["checks"]["growth_factor"] = k.number("growth_factor", 1e3, lo=1.0, lo_open=True)
        # deepest contact overlap, as a fraction of the smaller block's size (bounding diameter)
        case["checks"]["penetration"] = k.number("penetration", 0.25, lo=0.0, hi=1.0, lo_open=True)
        k.done(["energy_tolerance", "growth_factor", "penetration"])

    r = c.sub("reference")
    case["reference"] = None
    if r is not None:
        validate_reference(r, [e["name"] for e in case["fixed"] + case["prescribed_velocity"]])
        case["reference"] = r.values  # its keys as validated, with the defaults of those left out
        if case["reference"]["kind"] == "notched_beam":
            m = case["materials"][case["geometry"]["material"]]
            for key in ("tensile_strength", "fracture_energy"):
                if not m[key]:
                    raise CaseError(source, f"materials.{case['geometry']['material']}.{key}",
                                    "is needed by [reference] kind = \"notched_beam\" (the cohesive crack's "
                                    "f_t and G_F): give a positive value")

    c.done(["case", "geometry", "block", "delete", "materials", "material_region", "joint", "contact", "contact_pair", "model", "gravity", "fixed",
            "prescribed_velocity", "point_load", "edge_load", "initial_velocity", "damping",
            "time", "output", "checks", "reference"])
    return case


def load_case(path):
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise CaseError(path, None, "no such case file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(path, None, f"cannot be read: {exc}") from None
    return parse_case(text, str(path))
