"""A region's set-up model on disk (model/on_disk.py): the same numbers, memory-mapped."""

import dataclasses

import numpy as np
import pytest

from conftest import DATA


def _arrays(obj, name="model", out=None):
    """Every ndarray the model holds, by path (as map_to_disk walks it)."""
    out = {} if out is None else out
    if isinstance(obj, np.ndarray):
        out[name] = obj
    elif type(obj) is tuple:
        for i, x in enumerate(obj):
            _arrays(x, f"{name}.{i}", out)
    elif isinstance(obj, dict):
        for k, x in obj.items():
            _arrays(x, f"{name}.{k}", out)
    elif hasattr(obj, "__dict__") and type(obj).__module__.startswith("parrbsm"):
        for k, x in vars(obj).items():
            if k != "case":
                _arrays(x, f"{name}.{k}", out)
    return out


def test_a_model_on_disk_holds_the_same_numbers(tmp_path):
    """Every array of a page or more (blocks, bonds, their strength, the cached relative vertices)
    comes back from its file bit for bit, with its dtype, shape and flags, as a plain ndarray over
    a memory map; smaller ones stay; the files are unlinked once mapped (nothing left on disk
    however the run ends); a write goes to the process's copy; a folder that exists is refused
    (never written over)."""
    from parrbsm.model.build import build_model
    from parrbsm.model.case import parse_case
    from parrbsm.model.on_disk import LEAST, map_to_disk
    m = build_model(parse_case((DATA / "region_fracture.toml").read_text()))
    m.relative_vertices  # a cached value, mapped too
    before = {k: a.copy() for k, a in _arrays(m).items()}
    flags = {k: (a.dtype, a.shape, a.flags.c_contiguous, a.flags.writeable) for k, a in _arrays(m).items()}
    moved = map_to_disk(m, tmp_path / "m")
    after = _arrays(m)
    assert set(after) == set(before) and not (tmp_path / "m").exists()
    big = [k for k, a in before.items() if a.nbytes >= LEAST and a.size]
    assert {"model.vertices", "model.bonds.arm_a", "model.relative_vertices", "model.strength.0"} <= set(big)
    assert moved == sum(before[k].nbytes for k in big)
    for k, a in after.items():
        assert type(a) is np.ndarray and (a.dtype, a.shape, a.flags.c_contiguous, a.flags.writeable) == flags[k], k
        assert np.array_equal(a.view(np.uint8), before[k].view(np.uint8)), k
        assert isinstance(a.base, np.memmap) == (k in big), k
    m.vertices[0, 0] = 1e9  # copy on write: the process's page, not the set-up's numbers elsewhere
    assert m.vertices[0, 0] == 1e9 and m.relative_vertices[0, 0] == before["model.relative_vertices"][0, 0]
    (tmp_path / "n").mkdir()
    with pytest.raises(FileExistsError):
        map_to_disk(m, tmp_path / "n")
    assert dataclasses.is_dataclass(m.bonds)
