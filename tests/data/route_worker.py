"""MPI worker of tests/test_migration.py: runs a slumping column of about 2,000 loose blocks
(scripts/bench_flow.slump_case, 0.05 s) and writes its output. `all` forces every migration's
counts through the Alltoall (parallel/rebuild.ContactRebuild.route = None); `neighbours` leaves
the route as the rebuild decides it. Rank 0 prints one JSON line: per rank, the migrations by
route and the sizes of the neighbour sets used."""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))

import parrbsm.parallel.rebuild as rebuild  # noqa: E402
from bench_flow import slump_case  # noqa: E402
from parrbsm.model.case import parse_case  # noqa: E402
from parrbsm.run.simulation import RunOptions, Simulation, world  # noqa: E402


def main():
    mode, out = sys.argv[1], sys.argv[2]
    seen = {"neighbours": 0, "all": 0, "sizes": []}
    migrate = rebuild.migrate

    def counted(*args, **kw):
        nb = kw.get("neighbours")
        seen["all" if nb is None else "neighbours"] += 1
        if nb is not None:
            seen["sizes"].append(len(nb))
        return migrate(*args, **kw)

    rebuild.migrate = counted
    if mode == "all":
        decide = rebuild.ContactRebuild.destinations

        def everywhere(self, own, cen):
            dest = decide(self, own, cen)
            self.route = None
            return dest

        rebuild.ContactRebuild.destinations = everywhere
    comm = world()
    case = parse_case(slump_case(2000, end_time=0.05), "<slump>")
    Simulation(case, comm, RunOptions(out=out, overwrite=True)).run()
    got = comm.gather(seen, root=0)
    if comm.rank == 0:
        print(json.dumps(got))


if __name__ == "__main__":
    main()
