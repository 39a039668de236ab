"""The package's shape: tiers as folders, an import graph without cycles, physics that never
imports the parallel, io or run tiers, and an install that works outside the source tree."""

import ast
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT

PKG = ROOT / "parrbsm"
TIERS = ("geometry", "model", "physics", "parallel", "io", "run")
# what each tier may import from the package (besides itself and parrbsm.errors / parrbsm itself)
ALLOWED = {
    "geometry": set(),
    "physics": {"geometry"},
    "model": {"geometry", "physics"},
    "parallel": {"physics"},
    "io": {"physics"},
    "run": {"geometry", "model", "physics", "parallel", "io"},
}


def module_name(path):
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def package_imports(path):
    """Modules of parrbsm that the file imports (relative imports resolved), at any depth."""
    mod = module_name(path)
    base = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                root = base[:len(base) - node.level + 1]
                target = ".".join(root + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("parrbsm"):
                out.add(target)
                for alias in node.names:  # `from . import x` may import a module
                    out.add(f"{target}.{alias.name}")
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("parrbsm"))
    modules = {module_name(p) for p in PKG.rglob("*.py")}
    return {m for m in out if m in modules and m != mod}


def graph():
    return {module_name(p): package_imports(p) for p in PKG.rglob("*.py")}


def test_tiers_are_folders_and_the_top_holds_only_the_entry_points():
    top = sorted(p.name for p in PKG.glob("*.py"))
    assert top == ["__init__.py", "__main__.py", "cli.py", "errors.py"]
    for tier in TIERS:
        assert (PKG / tier / "__init__.py").exists(), tier


def test_each_tier_imports_only_the_tiers_below_it():
    for mod, deps in graph().items():
        parts = mod.split(".")
        if len(parts) < 3 or parts[1] not in TIERS:
            continue
        tier = parts[1]
        for dep in deps:
            dparts = dep.split(".")
            if len(dparts) < 2 or dparts[1] in (tier, "errors") or dep == "parrbsm":
                continue
            assert dparts[1] in ALLOWED[tier], f"{mod} imports {dep}: {tier} may import {sorted(ALLOWED[tier])}"


def test_the_import_graph_has_no_cycles():
    g = graph()
    state = {}

    def visit(m, path):
        state[m] = "open"
        for d in g.get(m, ()):
            if state.get(d) == "open":
                raise AssertionError(" -> ".join(path + [m, d]))
            if d not in state:
                visit(d, path + [m])
        state[m] = "done"

    for m in g:
        if m not in state:
            visit(m, [])


def test_physics_never_touches_mpi():
    for p in (PKG / "physics").rglob("*.py"):
        assert "mpi4py" not in p.read_text(), p


@pytest.mark.slow
def test_a_plain_install_runs_shipped_cases_from_any_folder(tmp_path):
    """A wheel (not an editable install) carries the shipped cases: `parrbsm --list` and
    `parrbsm NAME` work from a folder with no repository around it, and `parrbsm validate`
    says in one line what it needs."""
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(ROOT)],
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr
    wheel = next(wheels.glob("parrbsm-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "parrbsm/cases/cantilever.toml" in names
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    away = tmp_path / "elsewhere"
    away.mkdir()
    # what this checks is the packaging; the kernels run as Python (compiling them for the copy took 25 s)
    env = dict(os.environ, PYTHONPATH=str(site), NUMBA_DISABLE_JIT="1")

    def cli(*args):
        return subprocess.run([sys.executable, "-c", "import sys, parrbsm.cli; sys.exit(parrbsm.cli.main())", *args],
                              cwd=away, env=env, capture_output=True, text=True, timeout=600)

    probe = subprocess.run([sys.executable, "-c", "import parrbsm; print(parrbsm.__file__)"], cwd=away, env=env,
                           capture_output=True, text=True)
    assert probe.stdout.startswith(str(site)), probe.stdout  # the wheel's copy, not the checkout
    listed = cli("--list")
    assert listed.returncode == 0 and "cantilever " in listed.stdout and "brick_wall" in listed.stdout
    ran = cli("block_on_slope", "--steps", "50", "--no-output")
    assert ran.returncode == 0, ran.stderr
    assert "parrbsm block_on_slope: complete, 50 steps" in ran.stdout
    val = cli("validate")
    assert val.returncode == 2
    assert len(val.stderr.strip().splitlines()) == 1 and "source checkout" in val.stderr
