"""Bad input gets one clear line naming the file and the key, exit status 2, no traceback."""

import meshio
import numpy as np
import pytest

from conftest import BASE, run_cli


def _replace(text, old, new):
    assert old in text
    return text.replace(old, new)


BAD = [
    ("unknown key", BASE + "\n[model]\nthicknes = 1.0\n", "model.thicknes", "unknown key"),
    ("wrong type", _replace(BASE, "E = 1.0e9", 'E = "stiff"'), "materials.rock.E", "finite number"),
    ("missing value", _replace(BASE, "rho = 2500.0", ""), "materials.rock.rho", "missing"),
    ("E <= 0", _replace(BASE, "E = 1.0e9", "E = 0.0"), "materials.rock.E", "> 0"),
    ("nu = 0.5", _replace(BASE, "nu = 0.2", "nu = 0.5"), "materials.rock.nu", "nu < 0.5"),
    ("rho < 0", _replace(BASE, "rho = 2500.0", "rho = -1.0"), "materials.rock.rho", "> 0"),
    ("bad geometry kind", _replace(BASE, 'kind = "grid"', 'kind = "hexagons"'), "geometry.kind", "one of"),
    ("zero cells", _replace(BASE, "cells = [4, 2]", "cells = [0, 2]"), "geometry.cells", ">= 1"),
    ("no run length", _replace(BASE, "steps = 10", ""), "time", "end_time"),
    ("bad dt", _replace(BASE, "steps = 10", 'steps = 10\ndt = "fast"'), "time.dt", "auto"),
    ("empty selection", BASE + "\n[[fixed]]\nselect = { box = [5.0, 5.0, 6.0, 6.0] }\n", "fixed[0].select",
     "selects no block"),
    ("bad dofs", BASE + "\n[[fixed]]\nselect = { all = true }\ndofs = [\"z\"]\n", "fixed[0].dofs", "drawn from"),
    ("not TOML", "geometry = [", None, "not valid TOML"),
    ("unknown group", BASE + "\n[[fixed]]\nselect = { group = \"base\" }\n", "fixed[0].select.group",
     "unknown group"),
    ("sliding mass without its blocks", BASE + "\n[reference]\nkind = \"sliding_mass\"\nslope = 35.0\n"
     "friction = 20.0\ntolerance = 0.01\n", "reference.box", "missing"),
    ("snap-back crack", _replace(BASE, "rho = 2500.0", "rho = 2500.0\ntensile_strength = 1.0e7\nfracture_energy = 1.0"),
     "materials.rock.fracture_energy", "snap back"),
    ("fracture energy without a strength", _replace(BASE, "rho = 2500.0", "rho = 2500.0\nfracture_energy = 100.0"),
     "materials.rock.fracture_energy", "needs tensile_strength or cohesion"),
    ("two supports of one name", BASE + "\n[[fixed]]\nname = \"base\"\nselect = { ids = [0] }\n"
     "[[prescribed_velocity]]\nname = \"base\"\nselect = { ids = [1] }\n", "prescribed_velocity[0].name",
     "names another support group"),
    ("points not pairs", BASE + "\n[[fixed]]\nselect = { points = [0.5, 0.25] }\n", "fixed[0].select.points",
     "must list points"),
    ("point in no block", BASE + "\n[[fixed]]\nselect = { points = [[0.5, 0.25], [5.0, 5.0]] }\n",
     "fixed[0].select.points", "lies in no block"),
    ("reference mesh that misses the notch tip", _replace(BASE, "rho = 2500.0", "rho = 2500.0\ntensile_strength = 1.0e6"
     "\nfracture_energy = 1000.0") + "\n[[prescribed_velocity]]\nname = \"load\"\nselect = { ids = [1] }\n[reference]\n"
     "kind = \"notched_beam\"\nplaten = \"load\"\nspan = 0.8\ndepth = 0.5\nnotch = 0.25\nmesh = 0.03\ntolerance = 0.1\n",
     "reference.mesh", "does not divide"),
    ("reference notch through the beam", _replace(BASE, "rho = 2500.0", "rho = 2500.0\ntensile_strength = 1.0e6"
     "\nfracture_energy = 1000.0") + "\n[[prescribed_velocity]]\nname = \"load\"\nselect = { ids = [1] }\n[reference]\n"
     "kind = \"notched_beam\"\nplaten = \"load\"\nspan = 0.8\ndepth = 0.5\nnotch = 0.49\ntolerance = 0.1\n",
     "reference.notch", "ligament"),
    ("one block moved by two entries in different DOFs", BASE + "\n[[prescribed_velocity]]\nselect = { ids = [0] }\n"
     "dofs = [\"x\"]\n[[prescribed_velocity]]\nselect = { ids = [0, 1] }\ndofs = [\"y\"]\n",
     "prescribed_velocity[1].select", "one entry must hold all"),
    ("notched beam without fracture energy", _replace(BASE, "rho = 2500.0", "rho = 2500.0\ntensile_strength = 1.0e6")
     + "\n[[prescribed_velocity]]\nname = \"load\"\nselect = { ids = [1] }\n[reference]\nkind = \"notched_beam\"\n"
     "platen = \"load\"\nspan = 0.8\ndepth = 0.5\nnotch = 0.25\ntolerance = 0.1\n",
     "materials.rock.fracture_energy", "notched_beam"),
    ("contact_steps below pi", _replace(BASE, "steps = 10", "steps = 10\ncontact_steps = 2.0"), "time.contact_steps",
     ">= 3.14"),
    ("xdmf without vertices", BASE + "\n[output]\nvertices = false\nxdmf = true\n", "output.xdmf", "needs vertices = true"),
    ("stresses without blocks", BASE + "\n[output]\nblocks = false\nstresses = true\n", "output.stresses",
     "needs blocks = true"),
    # outside trials (2026-12-15): a misspelt key must be named as such, whatever else it leaves missing
    ("misspelt required key", BASE + "\n[[edge_load]]\nselect = { box = [0.99, 0.0, 1.01, 0.5] }\ntracton = [1.0e6, 0.0]\n",
     "edge_load[0].traction", "edge_load[0].tracton is not a key parrbsm knows here: a misspelling of traction?"),
    ("misspelt strength beside a fracture energy",
     _replace(BASE, "rho = 2500.0", "rho = 2500.0\ntensile_strenght = 1.0e6\nfracture_energy = 100.0"),
     "materials.rock.tensile_strenght", "unknown key"),
    ("unknown material of the first block", _replace(BASE, BASE[:BASE.index("[materials.rock]")],
     "[[block]]\nmaterial = \"granit\"\nvertices = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]\n\n"),
     "block[0].material", "got 'granit'"),
]


@pytest.mark.parametrize("label,text,key,fragment", BAD, ids=[b[0] for b in BAD])
def test_bad_case_file(tmp_path, label, text, key, fragment):
    case = tmp_path / "bad.toml"
    case.write_text(text)
    r = run_cli(case, "--no-output", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert str(case) in lines[0]
    if key:
        assert f"[{key}]" in lines[0]
    assert fragment in lines[0]


def _mesh_case(tmp_path, points, cells, name="m.vtk"):
    meshio.write_points_cells(tmp_path / name, np.asarray(points, float), cells)
    return BASE.replace('kind = "grid"\nsize = [1.0, 0.5]\ncells = [4, 2]', f'kind = "mesh"\nfile = "{name}"')


@pytest.mark.parametrize("label,points,cells,fragment", [
    ("degenerate", [[0, 0, 0], [1, 0, 0], [2, 0, 0]], [("triangle", [[0, 1, 2]])], "zero area"),
    ("self-intersecting", [[0, 0, 0], [1, 1, 0], [1, 0, 0], [0, 1, 0]], [("quad", [[0, 1, 2, 3]])],
     "self-intersecting"),
    ("pentagram", [[np.cos(a), np.sin(a), 0] for a in np.pi / 2 + 4 * np.pi / 5 * np.arange(5)],
     [("polygon", [[0, 1, 2, 3, 4]])], "self-intersecting"),
    ("overlapping", [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0, 0], [1.5, 0, 0], [1.5, 1, 0],
                     [0.5, 1, 0]], [("quad", [[0, 1, 2, 3], [4, 5, 6, 7]])], "overlap"),
    ("non-convex", [[0, 0, 0], [2, 0, 0], [2, 2, 0], [1, 0.5, 0], [0, 2, 0]], [("polygon", [[0, 1, 2, 3, 4]])],
     "not convex"),
])
def test_bad_polygons(tmp_path, label, points, cells, fragment):
    case = tmp_path / "mesh.toml"
    case.write_text(_mesh_case(tmp_path, points, cells))
    r = run_cli(case, "--no-output", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "[geometry]" in r.stderr and fragment in r.stderr


def test_missing_mesh_file(tmp_path):
    case = tmp_path / "mesh.toml"
    case.write_text(BASE.replace('kind = "grid"\nsize = [1.0, 0.5]\ncells = [4, 2]', 'kind = "mesh"\nfile = "nope.msh"'))
    r = run_cli(case, cwd=tmp_path)
    assert r.returncode == 2 and "nope.msh" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("name, content", [("bad.msh", "garbage\n"), ("bad.vtu", "<VTKFile garbage"), ("bad.vtk", "")])
def test_an_unreadable_mesh_file_is_one_line_and_exit_2(tmp_path, name, content):
    """meshio refuses some files by printing a line and calling sys.exit (an outside trial got its
    bare 'Error: ...' and exit 1): parrbsm's one line names the file and the key, exit 2."""
    (tmp_path / name).write_text(content)
    case = tmp_path / "mesh.toml"
    case.write_text(BASE.replace('kind = "grid"\nsize = [1.0, 0.5]\ncells = [4, 2]', f'kind = "mesh"\nfile = "{name}"'))
    r = run_cli(case, "--no-output", cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "[geometry.file]" in lines[0] and name in lines[0] and "cannot be read" in lines[0], r.stderr
    assert r.stdout == ""


@pytest.mark.parametrize("args,fragment", [
    (["--steps", "-3"], "--steps"),
    (["--dt", "0"], "--dt"),
    (["--bogus"], "unrecognized"),
    (["--steps", "ten"], "invalid int"),
])
def test_bad_command_line(tmp_path, args, fragment):
    case = tmp_path / "ok.toml"
    case.write_text(BASE)
    r = run_cli(case, *args, cwd=tmp_path)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and fragment in r.stderr


def test_missing_case_and_unknown_shipped_name(tmp_path):
    r = run_cli(tmp_path / "absent.toml", cwd=tmp_path)
    assert r.returncode == 2 and "no such case file" in r.stderr
    r = run_cli("no_such_case", cwd=tmp_path)
    assert r.returncode == 2 and "shipped" in r.stderr and "cantilever" in r.stderr


def test_dt_above_bound_is_refused_with_the_bound(tmp_path):
    case = tmp_path / "fast.toml"
    case.write_text(BASE)
    r = run_cli(case, "--dt", "1.0", cwd=tmp_path)
    assert r.returncode == 2
    assert "[time.dt]" in r.stderr and "exceeds the stability bound" in r.stderr


def test_input_that_used_to_escape_the_one_line_rule(tmp_path, write_case):
    """Issue 15, defect 11 (part): each is one line naming the file and key, exit 2."""
    cases = [
        (BASE + '[[point_load]]\nat = [0.5, 0.25]\nforce = [1.0, 0.0]\n'
         'function = { kind = "table", points = [[0.0, 1.0], [1.0, nan]] }\n', "point_load[0].function.points"),
        (BASE + '[[point_load]]\nat = [0.5, 0.25]\nforce = [1.0, 0.0]\n'
         'function = { kind = "step", start = 2.0, stop = 1.0 }\n', "point_load[0].function.stop"),
        ("[[block]]\nvertices = [[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]]\n[materials.m]\nE = 1e9\nrho = 1000.0\n"
         "[time]\nsteps = 1\ndt = 1e-4\n", "clockwise"),
        ("a = " + "[" * 100000 + "]" * 100000 + "\n", "nests too deeply"),
    ]
    for text, fragment in cases:
        r = run_cli(write_case(text, "c.toml"), cwd=tmp_path)
        assert r.returncode == 2, (fragment, r.stderr[-300:])
        assert len(r.stderr.strip().splitlines()) == 1 and fragment in r.stderr, r.stderr
    for args, fragment in ((["--end-time", "inf"], "--end-time"), (["--checkpoint-every", "infs"], "--checkpoint-every"),
                           (["--dt", "1e-5", "--restart", "x.ckpt.h5"], "--dt")):
        r = run_cli(write_case(BASE, "c.toml"), *args, cwd=tmp_path)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and fragment in r.stderr, r.stderr


def test_extreme_values_are_one_line_not_a_traceback(tmp_path, write_case):
    """rho, thickness, penalty or damping at 1e-300 or 1e300: refused with the key named."""
    edits = [("rho = 2500.0", "rho = 1.0e-300", "materials.rho"),
             ("[time]", "[model]\nthickness = 1.0e-300\n[time]", "materials.rho"),
             ("[time]", "[model]\npenalty = 1.0e300\n[time]", "model.penalty"),
             ("[time]", "[damping]\nmass = 1.0e300\n[time]", "damping.mass"),
             ("rho = 2500.0", "rho = 1.0e300", "materials.rho")]
    for old, new, key in edits:
        r = run_cli(write_case(BASE.replace(old, new), "x.toml"), "--no-output", cwd=tmp_path)
        assert r.returncode == 2, (new, r.stderr[-400:])
        assert len(r.stderr.strip().splitlines()) == 1 and f"[{key}]" in r.stderr, (new, r.stderr)


@pytest.mark.parametrize("args, fragment", [(["--steps"], "--steps: expected one argument"),
                                            (["plot", "x.h5", "--color", "foo"], "invalid choice: 'foo'"),
                                            (["info"], "the following arguments are required")])
def test_a_bad_command_line_is_one_line(tmp_path, args, fragment):
    """argparse's refusals too are one line and exit 2 (it printed its usage first; outside trial)."""
    r = run_cli(*args, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("parrbsm: error: command line:") and fragment in lines[0], r.stderr
    assert "--help)" in lines[0]
