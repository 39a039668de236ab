"""Output: HDF5 content and metadata, XDMF for ParaView, written whole or not at all."""

import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from parrbsm import __version__, open_results
from conftest import CASES, run_cli


def test_hdf5_and_xdmf(tmp_path):
    out = tmp_path / "wall.h5"
    r = run_cli(CASES / "brick_wall.toml", "--out", out, "--steps", "400", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "400 steps" in r.stdout and "block-steps/s" in r.stdout and "energy balance error" in r.stdout
    assert not list(tmp_path.glob("*.part"))
    with h5py.File(out) as h5:
        assert h5.attrs["version"] == __version__ and h5.attrs["ranks"] == 1
        assert "[gravity]" in h5.attrs["case_text"] and h5.attrs["status"] == "complete"
        nb = h5["blocks/centroid0"].shape[0]
        nf = h5["frames/time"].shape[0]
        assert h5["frames/position"].shape == (nf, nb, 2)
        assert h5["frames/traction"].shape[1:] == (h5["interfaces/blocks"].shape[0], 2, 2)
        for k in ("kinetic", "spring", "external_work", "damping_work", "balance_error"):
            assert h5["energy"][k].shape[0] > 10
    res = open_results(out)
    assert res.time[0] == 0.0 and res.step[-1] == 400
    # the wall settles downward under gravity
    assert (res.displacement[-1, :, 1] <= 1e-12).all()
    # XDMF: well-formed, one grid per frame, points at the datasets in the HDF5 file
    root = ET.parse(out.with_suffix(".xdmf")).getroot()
    grids = root.findall(".//Grid[@GridType='Uniform']")
    assert len(grids) == len(res.time)
    items = [d.text.strip() for d in root.iter("DataItem") if d.get("Format") == "HDF"]
    with h5py.File(out) as h5:
        for it in set(items):
            fname, path = it.split(":")
            assert fname == out.name and path in h5
    assert res.vertices.shape == (len(res.time), h5py.File(out)["mesh/vertices0"].shape[0], 2)
    _read_with_vtk(out.with_suffix(".xdmf"), res)


def _read_with_vtk(xdmf, res):
    """VTK's XDMF reader (the one ParaView also ships) sees polygons, frames and block data."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy
    r = vtk.vtkXdmfReader()
    r.SetFileName(str(xdmf))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    assert np.allclose(times, res.time)
    r.UpdateTimeStep(times[-1])
    grid = r.GetOutputDataObject(0)
    nb = res.centroid0.shape[0]
    assert grid.GetNumberOfCells() == nb
    assert grid.GetCell(0).GetClassName() in ("vtkPolygon", "vtkQuad", "vtkTriangle")
    pts = vtk_to_numpy(grid.GetPoints().GetData())[:, :2]
    assert np.allclose(pts, res.vertices[-1])
    rot = vtk_to_numpy(grid.GetCellData().GetArray("rotation"))
    assert np.allclose(rot, res.rotation[-1])


def test_killed_run_leaves_no_file_that_looks_whole(tmp_path):
    out = tmp_path / "long.h5"
    p = subprocess.Popen([sys.executable, "-m", "parrbsm", str(CASES / "voronoi_vibration.toml"), "--out",
                          str(out), "--steps", "100000000", "-q"], cwd=tmp_path)
    parts = tmp_path / "long.h5.parts"  # the rank's part (in its run's folder); the master comes last
    for _ in range(300):
        if list(parts.glob("*/rank-0000.h5.part")):
            break
        time.sleep(0.1)
    time.sleep(1.0)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert list(parts.glob("*/rank-0000.h5.part")) and not out.exists() and not out.with_suffix(".xdmf").exists()


def test_a_result_without_fracture_has_empty_breaks(tmp_path):
    """res.breaks has the fracture group's keys, empty, where the scene cannot break (the docs'
    `res.breaks["time"]` raised a KeyError there, an outside trial found)."""
    from parrbsm import open_results
    from parrbsm.model.case import parse_case
    from parrbsm.run.simulation import run_case
    from conftest import BASE
    res = open_results(run_case(parse_case(BASE, str(tmp_path / "b.toml")), out=tmp_path / "b.h5", quiet=True).output)
    assert sorted(res.breaks) == ["bond", "gauss_point", "mode", "point", "time"]
    assert res.breaks["time"].shape == (0,) and res.breaks["point"].shape == (0, 2)
