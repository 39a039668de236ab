"""Running one cross-check case in both codes: YADE as a subprocess (`yade -n -x yade_CASE.py`),
parrbsm in this process from the twin case text. Both return the same record: dt, its bound,
steps, wall time of the time loop, the trajectory and the observables (observables.measure).
"""

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import mapping  # noqa: E402
import observables  # noqa: E402


def yade_program():
    """The yade executable, or None (MISSING says how to install it)."""
    return shutil.which("yade")


MISSING = ("the 'yade' program is not on PATH: install it with `apt-get update && apt-get install -y yade` "
           "(Debian/Ubuntu) to run the YADE cross-check")


def run_yade(case, variant=None, young=mapping.Y, fraction=0.5, small=False, workdir=None):
    exe = yade_program()
    if exe is None:
        raise RuntimeError(MISSING)
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        out = os.path.join(tmp, "out.json")
        cmd = [exe, "-n", "-j1", "-x", str(HERE / f"yade_{case}.py"), "--young", repr(young),
               "--fraction", repr(fraction), "--out", out]
        if variant:
            cmd += ["--variant", variant]
        if small:
            cmd.append("--small")
        t0 = time.perf_counter()
        p = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=1800)
        total = time.perf_counter() - t0
        if p.returncode != 0 or not os.path.exists(out):
            tail = "\n".join((p.stdout + p.stderr).splitlines()[-15:])
            raise RuntimeError(f"YADE failed on {case} {variant or ''} (exit {p.returncode}):\n{tail}")
        with open(out) as f:
            rec = json.load(f)
    rec["wall_total"] = total
    return rec


def trajectory(res, path):
    """observables.py's trajectory from a parrbsm results file."""
    import h5py
    import numpy as np

    tr = {"time": res.time.tolist(), "x": res.position[:, :, 0].tolist(), "y": res.position[:, :, 1].tolist(),
          "rot": res.rotation.tolist(), "vx": res.velocity[:, :, 0].tolist(), "vy": res.velocity[:, :, 1].tolist(),
          "dt": float(res.attrs["dt"]), "joints": {}}
    with h5py.File(path, "r") as h5:
        if "contacts" in h5:
            c = h5["contacts"]
            i0, i1 = c["offset"][-2], c["offset"][-1]
            blocks, fn = c["blocks"][i0:i1], c["normal_force"][i0:i1]
            lo, hi = blocks.min(axis=1), blocks.max(axis=1)
            for a, b in sorted(set(zip(lo.tolist(), hi.tolist()))):
                tr["joints"][f"{a},{b}"] = float(fn[(lo == a) & (hi == b)].sum())
    return tr


def run_parrbsm(case, variant=None, young=mapping.Y, fraction=0.5, small=False, workdir=None):
    from parrbsm import open_results
    from parrbsm.model.case import parse_case
    from parrbsm.run.simulation import run_case

    s = mapping.scene(case, young=young, small=small, variant=variant)
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        src = os.path.join(tmp, f"{s['name']}.toml")
        text = mapping.twin_case(s, safety=fraction)
        with open(src, "w") as f:
            f.write(text)
        t0 = time.perf_counter()
        summary = run_case(parse_case(text, src), out=os.path.join(tmp, "out.h5"))
        total = time.perf_counter() - t0
        res = open_results(summary.output)
        tr = trajectory(res, summary.output)
    return {"code": "parrbsm", "case": s["name"], "young": young, "fraction": fraction, "dt": summary.dt,
            "dt_bound": summary.dt_bound, "steps": summary.steps, "wall": summary.wall, "wall_total": total,
            "observables": observables.measure(s, tr), "trajectory": tr, "status": summary.status}


def warm_up():
    """Load parrbsm's numba caches, so that the first timed run does not pay for it."""
    from parrbsm.model.case import parse_case
    from parrbsm.run.simulation import run_case
    s = mapping.scene("collide")
    run_case(parse_case(mapping.twin_case(s), "warm-up.toml"), out=False, steps=3)


def run_both(case, variant=None, young=mapping.Y, fraction=0.5, small=False):
    s = mapping.scene(case, young=young, small=small, variant=variant)
    y = run_yade(case, variant, young, fraction, small)
    p = run_parrbsm(case, variant, young, fraction, small)
    ref = observables.expected(s, p["observables"])
    return {"scene": s, "yade": y, "parrbsm": p, "analytic": ref,
            "error": {"parrbsm": observables.case_error(s, p["observables"]),
                      "yade": observables.case_error(s, y["observables"])}}
