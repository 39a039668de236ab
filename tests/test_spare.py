"""Arrays left by one rebuild's stages to the next (physics/stage.spare_array): a run that reuses
them is the run that allocates afresh, bit for bit."""

import numpy as np

import parrbsm.physics.stage as stage



def _slump(every):
    """The breaking dry wall of tests/data/region_loose_wall.toml (a ram through a wall of loose
    bricks, on one rank: new pairs at most rebuilds) with a rebuild forced every `every` steps:
    its final kinematics and contact histories, how many arrays came from the spares, and the
    count of rebuilds."""
    from conftest import DATA
    from parrbsm.model.case import load_case
    from parrbsm.run.simulation import RunOptions, Simulation, world

    taken = [0]
    take = stage.spare_array

    def counted(name, shape, dtype=np.float64, fill=0):
        taken[0] += name in stage._SPARE and stage._SPARE[name].size >= int(np.prod(shape))
        return take(name, shape, dtype, fill)

    stage.spare_array, was = counted, stage.spare_array
    import parrbsm.parallel.domain as domain
    import parrbsm.physics.contact.stage as contact
    domain.spare_array = contact.spare_array = counted
    try:
        sim = Simulation(load_case(DATA / "region_loose_wall.toml"), world(), RunOptions(out=False))
        for k in range(sim.nsteps):
            if k % every == every - 1:
                sim.ctx.rebuild_requested = True
            sim.step(k)
        c = sim.pipeline.stage("contacts")
        return [sim.dom.q.copy(), sim.dom.v.copy(), c.hedge.copy(), c.hforce.copy(), c.hshear.copy(),
                c.henergy.copy(), c.contrib.copy()], taken[0], sim.rebuild.count
    finally:
        stage.spare_array = domain.spare_array = contact.spare_array = was


def test_a_run_on_spare_arrays_is_the_run_on_fresh_ones(monkeypatch):
    """Spares (filled afresh, or written whole before they are read): the same bits as arrays
    allocated at every rebuild. The fresh run's spare_array hands out new arrays only (no array
    is ever given back)."""
    reused, taken, count = _slump(10)
    assert count >= 100 and taken >= 3 * (count - 2)  # histories and contributions, from the third rebuild on
    stage._SPARE.clear()
    monkeypatch.setattr(stage, "give_back", lambda name, array: None)
    import parrbsm.parallel.domain as domain
    import parrbsm.physics.contact.stage as contact
    monkeypatch.setattr(domain, "give_back", lambda name, array: None)
    monkeypatch.setattr(contact, "give_back", lambda name, array: None)
    fresh, taken, _ = _slump(10)
    assert taken == 0
    for a, b in zip(reused, fresh):
        assert a.shape == b.shape and np.array_equal(a.view(np.uint8), b.view(np.uint8))


def test_arrays_handed_out_unfilled_are_written_before_they_are_read(monkeypatch):
    """The spares handed out unfilled (fill=None: the contact contributions and bound terms)
    poisoned with NaN, fresh ones included: the same bits as the run above. A kernel that read a
    row before writing it (a contribution not cleared, a bound term of a step that does not
    evaluate the bound) would carry the NaN into the kinematics or the histories."""
    take = stage.spare_array

    def poisoned(name, shape, dtype=np.float64, fill=0):
        out = take(name, shape, dtype, fill)
        if fill is None:
            out.fill(np.nan)
        return out

    stage._SPARE.clear()
    plain, _, count = _slump(10)
    stage._SPARE.clear()
    monkeypatch.setattr(stage, "spare_array", poisoned)
    dirty, taken, _ = _slump(10)
    assert count >= 100 and taken >= 3 * (count - 2)
    for a, b in zip(plain, dirty):
        assert a.shape == b.shape and np.array_equal(a.view(np.uint8), b.view(np.uint8))


def test_a_spare_array_comes_filled_and_shaped_once():
    """What the run above does not see, since a slot out of contact keeps whatever it holds until
    it touches: an array given back full of other values comes back filled, C-contiguous, of the
    shape and dtype asked; one too small, of another dtype, or far larger than asked is not used;
    and a name's array is handed out once."""
    stage._SPARE.clear()
    old = np.arange(40, dtype=np.float64)
    stage.give_back("t/x", old[:30].reshape(10, 3))  # a view: its base goes back
    a = stage.spare_array("t/x", (6, 5), fill=0)
    assert a.shape == (6, 5) and a.flags.c_contiguous and np.shares_memory(a, old) and (a == 0).all()
    b = stage.spare_array("t/x", (6, 5), fill=0)  # nothing given back since: fresh
    assert not np.shares_memory(a, b) and (b == 0).all()
    stage.give_back("t/x", a)
    e = stage.spare_array("t/x", (7,), np.int64, fill=-1)  # another dtype: fresh
    assert e.dtype == np.int64 and (e == -1).all() and not np.shares_memory(e, old)
    stage.give_back("t/x", np.full(3, 7.0))
    assert not np.shares_memory(stage.spare_array("t/x", (8,)), old)  # too small: fresh
    stage.give_back("t/x", np.zeros(5000))
    small = stage.spare_array("t/x", (10,))  # not pinned behind a view of a five-hundredth of it
    assert small.base is None or small.base.size < 100
    stage.drop_spares()
    assert not stage._SPARE
