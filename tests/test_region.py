"""Scenes built by region (model/region.py): on more than one rank, each rank builds only its id
range of a bonded generated scene (rigid blocks or linear elements) and the bond partners around it. Its rows equal the whole
model's bit for bit (tests/data/region_worker.py), and a run gives the 1-rank run's frames,
static data and block stresses bit for bit, on any rank count and across a restart on another
rank count. The energies and support reactions are sums over the ranks and differ at round-off,
as they do for every scene whose decomposition changes."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import DATA, MPIRUN, ROOT, run_mpi

sys.path.insert(0, str(DATA))
from region_mesh import write_mesh  # noqa: E402

pytestmark = pytest.mark.mpi
ROUND_OFF = ("energy/", "supports/", "frames/rank")  # rank sums; the owning rank


@pytest.mark.parametrize("ranks", [2, 3])
def test_a_regions_rows_are_the_whole_models_bit_for_bit(ranks):
    if not MPIRUN.exists():
        pytest.skip(f"no mpirun beside {sys.executable}")
    r = subprocess.run([str(MPIRUN), "-n", str(ranks), sys.executable, str(DATA / "region_worker.py")], cwd=ROOT,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads([ln for ln in r.stdout.splitlines() if ln.startswith("{")][-1])
    assert out["size"] == ranks
    for scene, per_rank in out["scenes"].items():
        for k, res in enumerate(per_rank):
            assert res["differ"] == [], f"{scene}, rank {k}: {res['differ']}"
            if "holes" not in scene:  # with holes: the blocks kept of its range of the generated ids
                assert res["own"] in (res["scene"] // ranks, res["scene"] // ranks + 1)
            # its region and a ghost layer, not the scene: the ghosts are at most 6.2% of its own
            # blocks (measured: the middle of 3 strips of the 20,000-cell tessellation; the grid 4%;
            # the middle of 3 strips of the mesh, 20 rows of cells deep, 10%)
            assert res["known"] - res["own"] <= (0.12 if "mesh" in scene else 0.08) * res["own"], (scene, k, res)
    # the skewed sites fall back (model/bonds.linear_sites): in 4 rounds on the tessellation,
    # and on the ghosts of some rank, whose sites only their owners decide (model/region.py)
    skewed = out["scenes"]["voronoi_linear_skewed"]
    assert skewed[0]["rounds"] >= 3 and skewed[0]["fell_back"] > 1000
    assert any(res["ghosts_fell_back"] > 0 for res in skewed)
    assert all(all(m) for m in out["median"])
    assert all(out["emptied_range_built_whole"])  # a rank's whole range deleted: built whole on every rank


def datasets(path):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
        built = f.attrs.get("model_built")
    return out, built


def same_output(one, other):
    """Every dataset of the two outputs equal bit for bit, but the rank sums and the ranks."""
    a, built_a = datasets(one)
    b, built_b = datasets(other)
    assert sorted(a) == sorted(b)
    for k in a:
        if k.startswith(ROUND_OFF):
            continue
        x, y = np.atleast_1d(a[k]), np.atleast_1d(b[k])
        bits = (lambda z: z.view(np.uint8)) if x.dtype.kind == "f" else (lambda z: z)  # NaN = NaN, -0 != +0
        assert x.shape == y.shape and np.array_equal(bits(x), bits(y)), k
    for k in ("energy/kinetic", "energy/spring"):  # the rank sums to round-off
        assert np.allclose(a[k], b[k], rtol=1e-12, atol=1e-12 * np.abs(a[k]).max()), k
    return built_a, built_b


@pytest.mark.parametrize("case", ["region_grid.toml", "region_voronoi.toml", "region_linear.toml", "region_holes.toml",
                                  "region_bricks.toml"])
def test_a_scene_built_by_region_gives_the_one_rank_results(tmp_path, case):
    outs = {}
    for n in (1, 2, 3):
        r = run_mpi(n, DATA / case, "--out", tmp_path / f"r{n}.h5", "-q", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        outs[n] = tmp_path / f"r{n}.h5"
    with h5py.File(outs[1]) as f:
        assert "block_stress" in f["frames"] and f["frames/block_stress"].shape[0] >= 2
        assert np.isfinite(f["frames/block_stress"][()]).all()
        if "linear" in case:
            assert np.isfinite(f["frames/element_stress"][()]).all() and np.abs(f["frames/strain"][-1]).max() > 0
    for n in (2, 3):
        built_1, built_n = same_output(outs[1], outs[n])
        assert (built_1, built_n) == ("whole on every rank", "by region")


@pytest.mark.parametrize("name", ["region_grid.toml", "region_linear.toml", "region_holes.toml"])
def test_a_region_restarts_on_another_rank_count_bit_for_bit(tmp_path, name):
    """Cut at step 150 on 2 ranks (a checkpoint per rank), restarted on 3, each reading only the
    parts that hold its blocks: the frames of the 1-rank run, uncut."""
    case = DATA / name
    assert run_mpi(1, case, "--out", tmp_path / "full.h5", "-q", cwd=tmp_path).returncode == 0
    r = run_mpi(2, case, "--out", tmp_path / "cut.h5", "--checkpoint-every", "150", "--steps", "160", "-q",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = run_mpi(3, case, "--out", tmp_path / "cut.h5", "--restart", tmp_path / "cut.ckpt.h5", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    a, _ = datasets(tmp_path / "full.h5")
    b, built = datasets(tmp_path / "cut.h5")
    assert built == "by region"
    for k in ("frames/step", "frames/position", "frames/rotation", "frames/velocity", "frames/traction",
              "frames/block_stress") + (("frames/strain", "frames/element_stress") if "linear" in name else ()):
        assert np.array_equal(a[k], b[k]), k


def test_a_checkpoint_part_missing_stops_every_rank_of_a_region(tmp_path):
    """A region reads only the parts that hold its blocks, so only some ranks meet a missing part:
    every rank must stop with the same message (exit 2), none wait for the others for ever."""
    case = DATA / "region_grid.toml"
    r = run_mpi(2, case, "--out", tmp_path / "cut.h5", "--checkpoint-every", "150", "--steps", "160", "-q",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (part,) = (tmp_path / "cut.ckpt.h5.parts").glob("*/rank-0001.h5")
    part.unlink()
    r = run_mpi(3, case, "--out", tmp_path / "cut.h5", "--restart", tmp_path / "cut.ckpt.h5", "-q", cwd=tmp_path,
                timeout=300)
    assert r.returncode == 2, r.stderr
    assert "rank-0001.h5" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("name", ["region_grid.toml", "region_holes.toml"])
def test_a_region_adopts_the_frames_of_a_run_that_left_only_its_parts(tmp_path, name):
    """A run killed after its checkpoint leaves its parts and no master: the restart takes its
    frames from the parts, each rank its own ranges (vertices by the range each part records),
    and the result is the uncut run's."""
    case = DATA / name
    assert run_mpi(1, case, "--out", tmp_path / "full.h5", "-q", cwd=tmp_path).returncode == 0
    r = run_mpi(2, case, "--out", tmp_path / "cut.h5", "--checkpoint-every", "150", "--steps", "160", "-q",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    (tmp_path / "cut.h5").unlink()  # as if killed: the parts, no master
    r = run_mpi(3, case, "--out", tmp_path / "cut.h5", "--restart", tmp_path / "cut.ckpt.h5", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    a, _ = datasets(tmp_path / "full.h5")
    b, _ = datasets(tmp_path / "cut.h5")
    for k in ("frames/step", "frames/position", "frames/vertices", "frames/traction"):
        assert np.array_equal(a[k], b[k]), k


@pytest.mark.parametrize("bad, key", [
    (("rho = 2600.0", "rho = 1.0e-200"), "materials.rho"),
    (("[gravity]", "[model]\npenalty = 1.0e305\n[gravity]"), "model.penalty"),
    ('select = { box = [5.0, 5.0, 6.0, 6.0] }', "delete[0].select"),
    ('select = { ids = [840] }', "delete[0].select.ids"),
    ('select = { points = [[3.0, 3.0]] }', "delete[0].select.points"),
    ('select = { all = true }', "delete"),
])
def test_a_bad_delete_stops_every_rank_of_a_region_as_one_rank(tmp_path, bad, key):
    """[[delete]] decided by region (each rank over its own cells), and the masses and springs,
    refuse what the whole build refuses, with the same one line on every rank count (exit 2)."""
    text = (DATA / "region_holes.toml").read_text()
    if isinstance(bad, tuple):  # a bad material or model instead
        text = text.replace(*bad)
    else:
        text = text.replace('select = { ids = [300, 301, 421] }', bad, 1)
        text = text.replace('select = { box = [0.6, 0.3, 1.1, 0.6] }', bad, 1)
    case = tmp_path / "bad.toml"
    case.write_text(text)
    lines = []
    for n in (1, 2, 3):
        r = run_mpi(n, case, "--out", tmp_path / f"r{n}.h5", "-q", cwd=tmp_path, timeout=300)
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr and key in r.stderr, r.stderr
        lines.append([ln for ln in r.stderr.splitlines() if key in ln][0])
    assert len(set(lines)) == 1, lines


def mesh_case(folder, defect=None):
    """region_linear.toml on a mesh file written into `folder` (region_mesh.write_mesh), with a
    material region and a [[delete]] by its groups."""
    write_mesh(folder / "m.vtu", defect=defect)
    text = (DATA / "region_linear.toml").read_text().replace(
        'kind = "grid"\nsize = [2.0, 1.0]\ncells = [40, 21]', 'kind = "mesh"\nfile = "m.vtu"\nmaterial = "rock"')
    return text.replace("[gravity]", '[materials.soft]\nE = 3.0e9\nnu = 0.3\nrho = 2000.0\n[[material_region]]\n'
                        'select = { group = "zone=2" }\nmaterial = "soft"\n[[delete]]\nselect = { group = "hole=1" }\n'
                        '[gravity]')


def test_a_mesh_read_by_one_rank_and_sent_by_region_gives_the_one_rank_results(tmp_path):
    """A mesh file (tests/data/region_mesh.py: triangles and quads, groups from cell arrays) read
    by rank 0, which sends each rank its region (model/region._mesh_regions), with a material
    region and a [[delete]] by group and linear elements: the 1-rank run's output bit for bit,
    its groups included (renumbered after the removal)."""
    text = mesh_case(tmp_path)
    case = tmp_path / "mesh.toml"
    case.write_text(text)
    outs = {}
    for n in (1, 2, 3):
        r = run_mpi(n, case, "--out", tmp_path / f"r{n}.h5", "-q", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        outs[n] = tmp_path / f"r{n}.h5"
    with h5py.File(outs[1]) as f:
        assert f["blocks/id"].shape == (4800 - 9,) and "zone=2" in json.loads(f["groups"].attrs["names"])
    for n in (2, 3):
        assert same_output(outs[1], outs[n]) == ("whole on every rank", "by region")


@pytest.mark.parametrize("change, defect, key", [
    (("m.vtu", "nope.vtu"), None, "geometry.file"),
    (('group = "hole=1"', 'group = "hole=7"'), None, "delete[0].select.group"),
    (('group = "zone=2"', 'group = "zone=9"'), None, "material_region[0].select"),
    (None, "bowtie", "block 4100 is self-intersecting"),
    (None, "degenerate", "block 1000 "),
    (None, "overlap", "overlap"),
    (None, "sliver", "blocks 3197 and 4722 share an edge in the same direction"),  # ids after the removal
    (('group = "zone=2"', 'group = "zone=9"'), "sliver", "material_region[0].select"),  # raised first, as on 1 rank
])
def test_a_bad_mesh_case_stops_every_rank_as_one_rank(tmp_path, change, defect, key):
    """A mesh file that rank 0 alone reads, its cells (checked whole by rank 0: an overlap of two
    cells that share no node is found too) and its groups, refused with the 1-rank line (exit 2)."""
    text = mesh_case(tmp_path, defect)
    case = tmp_path / "bad.toml"
    case.write_text(text.replace(*change) if change else text)
    lines = []
    for n in (1, 2):
        r = run_mpi(n, case, "--out", tmp_path / f"r{n}.h5", "-q", cwd=tmp_path, timeout=300)
        assert r.returncode == 2 and "Traceback" not in r.stderr and key in r.stderr, r.stderr
        lines.append([ln for ln in r.stderr.splitlines() if key in ln][0])
    assert len(set(lines)) == 1, lines
