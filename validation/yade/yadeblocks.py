"""Running a cross-check scene (mapping.scene) in YADE: prisms of thickness t held in the plane,
Polyhedra contact (Law2_PolyhedraGeom_PolyhedraPhys_Volumetric), Newton integration. Imported by
the yade_*.py scripts, inside YADE (`yade -n -x yade_CASE.py ...`).

Each script writes one JSON file: the scene, dt, the time loop's wall time, the trajectory of
every block (observables.py's format) and the observables measured on it.
"""

import argparse
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(sys.argv[0])))

import mapping  # noqa: E402
import observables  # noqa: E402

from yade import polyhedra_utils  # noqa: E402
from yade.wrapper import (O, ForceResetter, InsertionSortCollider, Bo1_Polyhedra_Aabb,  # noqa: E402
                          InteractionLoop, Ig2_Polyhedra_Polyhedra_PolyhedraGeom,
                          Ip2_PolyhedraMat_PolyhedraMat_PolyhedraPhys,
                          Law2_PolyhedraGeom_PolyhedraPhys_Volumetric, NewtonIntegrator, PolyhedraMat,
                          PyRunner)


def arguments(case):
    p = argparse.ArgumentParser(prog=f"yade -n -x yade_{case}.py")
    p.add_argument("--variant", default=None, choices=[v for v in mapping.RUNS[case] if v])
    p.add_argument("--young", type=float, default=mapping.Y, help="Y [Pa]")
    p.add_argument("--fraction", type=float, default=0.5, help="dt as a fraction of the bound")
    p.add_argument("--small", action="store_true", help="the tests' short version")
    p.add_argument("--out", required=True, help="JSON file to write")
    return p.parse_args(sys.argv[1:])


def build(s):
    mat = PolyhedraMat(**mapping.yade_contact(s))
    O.materials.append(mat)
    ids = []
    for i, poly in enumerate(s["blocks"]):
        v = [(x, y, 0.0) for x, y in poly] + [(x, y, s["thickness"]) for x, y in poly]
        b = polyhedra_utils.polyhedra(mat, v=v, fixed=i in s["fixed"])
        ids.append(O.bodies.append(b))
        if i not in s["fixed"]:
            b.state.blockedDOFs = "zXY"  # plane motion: x, y and rotation about z
        if str(i) in s["velocities"]:
            vx, vy = s["velocities"][str(i)]
            b.state.vel = (vx, vy, 0.0)
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_Polyhedra_Aabb()]),
        InteractionLoop([Ig2_Polyhedra_Polyhedra_PolyhedraGeom()], [Ip2_PolyhedraMat_PolyhedraMat_PolyhedraPhys()],
                        [Law2_PolyhedraGeom_PolyhedraPhys_Volumetric()]),
        NewtonIntegrator(damping=s["damping"], gravity=(s["gravity"][0], s["gravity"][1], 0.0)),
    ]
    return ids


def _angle(b, R0):
    """Rotation about z since the start (YADE's orientation is the principal frame)."""
    R = b.state.ori.toRotationMatrix() * R0
    return math.atan2(R[1, 0], R[0, 0])


class Recorder:
    """Kinematics of every block every `every` steps (observables.py's trajectory format)."""

    def __init__(self, ids):
        self.ids = ids
        self.R0 = [O.bodies[i].state.ori.toRotationMatrix().transpose() for i in ids]
        self.turns = [0.0] * len(ids)
        self.last = [0.0] * len(ids)
        self.tr = {k: [] for k in ("time", "x", "y", "rot", "vx", "vy")}

    def __call__(self):
        rot = []
        for k, i in enumerate(self.ids):
            a = _angle(O.bodies[i], self.R0[k])
            if a - self.last[k] > math.pi:  # keep the rotation continuous through +-pi
                self.turns[k] -= 2 * math.pi
            elif a - self.last[k] < -math.pi:
                self.turns[k] += 2 * math.pi
            self.last[k] = a
            rot.append(a + self.turns[k])
        bs = [O.bodies[i].state for i in self.ids]
        self.tr["time"].append(O.time)
        self.tr["x"].append([b.pos[0] for b in bs])
        self.tr["y"].append([b.pos[1] for b in bs])
        self.tr["rot"].append(rot)
        self.tr["vx"].append([b.vel[0] for b in bs])
        self.tr["vy"].append([b.vel[1] for b in bs])


def joint_forces():
    """Total normal force of each touching pair of blocks, "a,b" with a < b."""
    out = {}
    for i in O.interactions:
        if i.isReal:
            a, b = sorted((i.id1, i.id2))
            out[f"{a},{b}"] = out.get(f"{a},{b}", 0.0) + i.phys.normalForce.norm()
    return out


def main(case):
    """Run one case (variant, stiffness, dt fraction from the command line) and write its JSON."""
    args = arguments(case)
    s = mapping.scene(case, young=args.young, small=args.small, variant=args.variant)
    ids = build(s)
    bound = mapping.yade_dt_bound(s)
    O.dt = args.fraction * bound
    steps = int(math.ceil(s["end_time"] / O.dt - 1e-9))
    rec = Recorder(ids)
    every = 1 if s["record"] == 0.0 else max(1, int(round((s["record"] or s["end_time"] / 10) / O.dt)))
    rec()
    O.engines = O.engines + [PyRunner(command="recorder()", iterPeriod=every)]
    globals()["recorder"] = rec
    sys.modules["__main__"].recorder = rec  # PyRunner evaluates its command in __main__
    t0 = time.perf_counter()
    O.run(steps, True)
    wall = time.perf_counter() - t0
    if rec.tr["time"][-1] < O.time - 0.5 * O.dt:
        rec()
    tr = rec.tr
    tr["joints"] = joint_forces()
    tr["dt"] = O.dt
    obs = observables.measure(s, tr)
    out = {"code": "yade", "case": s["name"], "young": args.young, "fraction": args.fraction, "dt": O.dt,
           "dt_bound": bound, "steps": steps, "wall": wall, "observables": obs, "trajectory": tr}
    tmp = args.out + ".part"
    with open(tmp, "w") as f:
        json.dump(out, f)
    os.replace(tmp, args.out)
    print(f"yade {s['name']}: {steps} steps, dt = {O.dt:.4g} s, wall {wall:.2f} s -> {args.out}")
