"""MPI worker of tests/test_migration.py: a slumping column of about 2,000 loose blocks on 2 ranks
(scripts/bench_flow.slump_case) in which, as a bug would, rank 1's first broad phase loses one
pair it shares with rank 0 (`pairs`), or rank 1's first domain expects one ghost fewer from rank
0 than rank 0 sends (`ghosts`: a mismatch only the receiving side's counts show); or the cracking
beam built by region (tests/data/region_fracture.toml) in which rank 1's first neighbourhood
lacks the ghost block a of a bond whose b it owns, as when a bond opened beyond the
neighbourhood's reach (`bonds`: only rank 0 knows the bond). Each rank runs until it raises;
rank 0 prints one JSON line: per rank, the type and message of what stopped it (or none)."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import numpy as np  # noqa: E402

import parrbsm.parallel.rebuild as rebuild  # noqa: E402
from bench_flow import slump_case  # noqa: E402
from parrbsm.model.case import parse_case  # noqa: E402
from parrbsm.run.simulation import RunOptions, Simulation, world  # noqa: E402


def main():
    mode = sys.argv[1]
    comm = world()
    find, build = rebuild.contact_pairs, rebuild.Domain

    def lossy(*args, own=None, **kw):
        lo, hi = find(*args, own=own, **kw)
        if comm.rank == 1:  # the store's rows of a region's blocks: own says which are this rank's
            cross = np.flatnonzero(own[lo] != own[hi])
            keep = np.ones(lo.size, bool)
            keep[cross[:1]] = False
            lo, hi = lo[keep], hi[keep]
        return lo, hi

    def short(*args, **kw):
        dom = build(*args, **kw)
        if comm.rank == 1 and 0 in dom.forward_recv:
            dom.forward_recv[0] = dom.forward_recv[0][1:]
        return dom

    near = rebuild.ContactRebuild.neighbourhood

    def far(self, own, *args, **kw):
        ids, owners, q, v, cols = near(self, own, *args, **kw)
        if comm.rank == 1 and cols is not None:  # drop a ghost a of a bond whose b is own: as if it opened too far
            L = self.layout
            n = cols[L.bonds_at].astype(np.int64)
            b = cols[L.bonds_at + 2]  # its first bond's block b (BOND_KEY: gid, b, holds)
            hit = np.flatnonzero((owners != comm.rank) & (n > 0) & np.isin(b, own))[:1]
            keep = np.ones(ids.size, bool)
            keep[hit] = False
            ids, owners, q, v, cols = ids[keep], owners[keep], q[:, keep], v[:, keep], cols[:, keep]
        return ids, owners, q, v, cols

    text = slump_case(2000, steps=20)
    if mode == "pairs":
        rebuild.contact_pairs = lossy
    elif mode == "ghosts":
        rebuild.Domain = short
    else:
        rebuild.ContactRebuild.neighbourhood = far
        text = (Path(__file__).parent / "region_fracture.toml").read_text()
    stopped = {"type": None, "message": None}
    try:
        sim = Simulation(parse_case(text), comm, RunOptions(out=False, steps=20))
        sim.run()
    except Exception as exc:  # noqa: BLE001 - what stopped each rank is the test's subject
        stopped = {"type": type(exc).__name__, "message": str(exc)}
    got = comm.gather(stopped, root=0)
    if comm.rank == 0:
        print(json.dumps(got))


if __name__ == "__main__":
    main()
