"""Command line: parrbsm CASE [options], parrbsm plot | info RESULT.h5, parrbsm validate.
Exit 0 done, 2 bad input, 3 instability, 143 / 130 stopped by SIGTERM / SIGINT (checkpoint
written), 1 an error on one rank (every rank ends)."""

import argparse
import math
import sys
from pathlib import Path

from .errors import CaseError, InstabilityError, OutputError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, as for every other bad input (argparse would print its usage first)
        print(f"parrbsm: error: command line: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def parser():
    p = _Parser(prog="parrbsm", description="Explicit RBSM/DEM solver for blocky systems "
                "(run under mpirun -n N for N ranks). `parrbsm plot RESULT.h5` and `parrbsm info RESULT.h5` show a "
                "result; `parrbsm validate [--help]` runs the YADE cross-check.")
    p.add_argument("case", nargs="?", help="a case file (TOML) or the name of a shipped case (parrbsm --list)")
    p.add_argument("--list", action="store_true", help="list the shipped cases and exit")
    p.add_argument("--out", help="output HDF5 file (default: [output] file, or CASE_NAME.h5)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--end-time", type=float, help="simulated time to run, seconds (overrides the case)")
    g.add_argument("--steps", type=int, help="number of steps to run (overrides the case)")
    p.add_argument("--dt", type=float, help="a constant time step in seconds (refused above the stability bound, "
                   "and the run stopped at a contact rebuild whose contacts need less); default: the case's dt, "
                   "\"auto\" unless it says otherwise, recomputed at every contact rebuild")
    p.add_argument("--unsafe-dt", action="store_true",
                   help="accept --dt above the stability bound (the run is then watched for blow-up)")
    p.add_argument("--no-output", action="store_true", help="write no output file")
    p.add_argument("--pipeline", action="store_true", help="print the scene's stage list before running")
    p.add_argument("--dry-run", action="store_true", help="validate the case, print the pipeline, do not run")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar (the summary line stays)")
    p.add_argument("--timing", action="store_true", help="print the share of wall time per phase at the end")
    p.add_argument("--checkpoint-every", metavar="N|Ts",
                   help="write a checkpoint every N steps, or every T seconds of simulated time (e.g. 0.5s)")
    p.add_argument("--checkpoint", metavar="FILE", help="checkpoint file (default: the output's name, .ckpt.h5)")
    p.add_argument("--restart", metavar="CHECKPOINT", help="continue from a checkpoint (any number of ranks)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing result at the output's path")
    return p


def _every(text):
    """--checkpoint-every: ("steps", N) or ("time", T)."""
    if text is None:
        return None
    try:
        if text.endswith("s"):
            value = float(text[:-1])
            if value > 0 and math.isfinite(value):
                return "time", value
        else:
            value = int(text)
            if value > 0:
                return "steps", value
    except ValueError:
        pass
    raise CaseError("command line", "--checkpoint-every", f"must be a step count N > 0 or a simulated time "
                    f"such as 0.5s, got {text!r}")


def _positive(name, value):
    if value is not None and not (value > 0 and math.isfinite(value)):
        raise CaseError("command line", name, f"must be a finite number > 0, got {value}")


def validate(argv):
    """`parrbsm validate [...]`: the YADE cross-check, validation/yade/run.py of a source checkout
    (the one this package was installed from in editable mode, or the current folder's)."""
    import importlib.util
    here = Path(__file__).resolve().parents[1]
    found = [d / "validation" / "yade" / "run.py" for d in (here, Path.cwd())]
    script = next((f for f in found if f.exists()), None)
    if script is None:
        print("parrbsm: error: command line: validate: the YADE cross-check needs a source checkout of parrbsm "
              "(its validation/yade/ folder) and the yade program: run `parrbsm validate` in the checkout's "
              "folder", file=sys.stderr)
        return 2
    spec = importlib.util.spec_from_file_location("validate_yade", script)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.main(argv, prog="parrbsm validate")


def plot_parser():
    from .io.pictures import COLORS
    p = _Parser(prog="parrbsm plot", description="Pictures of a result: a frame's blocks coloured by a field, "
                "force chains, cracks; the energies; an animation over the frames.")
    p.add_argument("result", help="a run's master HDF5 file")
    p.add_argument("-o", "--output", help="image file (default: RESULT-frameNNNN.png or RESULT-energy.png)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--time", type=float, help="the frame nearest to this simulated time [s]")
    g.add_argument("--frame", type=int, help="frame index (negative: from the end; default: the last)")
    p.add_argument("--color", default="velocity", choices=COLORS, help="what colours the blocks (default velocity)")
    p.add_argument("--contacts", action="store_true", help="force chains: lines between blocks, width = normal force")
    p.add_argument("--cracks", action="store_true", help="bonds with a broken Gauss point, on their edges")
    p.add_argument("--zoom", type=float, nargs=4, metavar=("X0", "Y0", "X1", "Y1"), help="the window to show [m]")
    p.add_argument("--energy", action="store_true", help="the energy terms and the balance error over time")
    p.add_argument("--animate", metavar="FILE.gif|FILE.mp4", help="the picture over the frames")
    p.add_argument("--every", type=int, default=1, help="with --animate: every Nth frame")
    p.add_argument("--size", help="image size in pixels, WIDTHxHEIGHT (default 1200 wide, the height from the "
                   "scene's shape)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing image")
    return p


def plot(argv):
    """`parrbsm plot RESULT.h5 [...]`: see plot_parser."""
    from .io import pictures as pic
    from .io.resultfile import ResultFile
    args = plot_parser().parse_args(argv)
    try:
        zoom = pic.check_zoom(args.zoom)
        if args.every < 1:
            raise CaseError("command line", "--every", f"must be >= 1, got {args.every}")
        with ResultFile(args.result) as rf:
            size = pic.parse_size(args.size) if args.size else pic.fitting_size(rf, zoom, energy=args.energy)
            if args.energy:
                out = pic.image_target(args.output or pic.default_path(args.result, "energy.png"), "-o", args.overwrite)
                fig = pic.energy_figure(rf, size)
                pic.save_figure(fig, out)
                print(f"parrbsm plot: energies of {rf.name} -> {out}")
                return 0
            picture = pic.FramePicture(rf, args.color, args.contacts, args.cracks, zoom, size)
            try:
                if args.animate:
                    out = pic.image_target(args.animate, "--animate", args.overwrite)
                    frames = pic.frames_for_animation(rf, args.every)
                    pic.block_values(rf, 0, args.color)  # a colour the file cannot give fails before any work
                    pic.animate(picture, frames, out)
                    print(f"parrbsm plot: {len(frames)} frames of {rf.name} -> {out}")
                    return 0
                f = rf.frame_at(args.time, args.frame)
                out = pic.image_target(args.output or pic.default_path(args.result, f"frame{f:04d}.png"), "-o",
                                       args.overwrite)
                picture.draw(f)
                pic.save_figure(picture.fig, out)
                print(f"parrbsm plot: {rf.name} at t = {rf.time[f]:.6g} s (frame {f}), {args.color} -> {out}")
            finally:
                picture.close()
        return 0
    except CaseError as exc:
        print(f"parrbsm: error: {exc}", file=sys.stderr)
        return 2


def info(argv):
    """`parrbsm info RESULT.h5`: one screen about a result."""
    from .io.pictures import info_lines
    from .io.resultfile import ResultFile
    p = _Parser(prog="parrbsm info", description="What a result holds: case, status, steps, dt, ranks, "
                "times, frames, blocks, bonds, breaks, energy balance, the last good state.")
    p.add_argument("result", help="a run's master HDF5 file")
    args = p.parse_args(argv)
    try:
        with ResultFile(args.result) as rf:
            print("\n".join(info_lines(rf)))
        return 0
    except CaseError as exc:
        print(f"parrbsm: error: {exc}", file=sys.stderr)
        return 2


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["validate"]:
        return validate(argv[1:])
    if argv[:1] == ["plot"]:
        return plot(argv[1:])
    if argv[:1] == ["info"]:
        return info(argv[1:])
    args = parser().parse_args(argv)
    rank, comm = 0, None
    if args.list:
        from .model.cases import shipped_cases
        from .model.case import load_case
        for name, path in sorted(shipped_cases().items()):
            print(f"{name:24s} {load_case(path)['description']}")
        return 0
    if args.case is None:
        print("parrbsm: error: command line: give a case file or a shipped case's name (parrbsm --list)",
              file=sys.stderr)
        return 2
    try:
        _positive("--end-time", args.end_time)
        _positive("--steps", args.steps)
        _positive("--dt", args.dt)
        if args.restart and (args.dt is not None or args.unsafe_dt):
            raise CaseError("command line", "--dt", "a restart continues at the checkpoint's dt: leave out --dt and "
                            "--unsafe-dt with --restart")
        from .model.case import load_case
        from .model.cases import find_case
        from .run.simulation import run_case, scene_pipeline, world
        comm = world()
        rank = comm.rank
        case = load_case(find_case(args.case))
        if comm.size > 1:
            # the launcher names a failed process by its PID: this line maps PIDs to ranks
            import os
            import socket
            ids = comm.gather(f"{comm.rank}:{os.getpid()}@{socket.gethostname()}", root=0)
            if rank == 0:
                print(f"parrbsm: {comm.size} ranks (rank:pid@host) {' '.join(ids)}", file=sys.stderr, flush=True)
        if args.dry_run or args.pipeline:
            pipe = scene_pipeline(case, comm)
            if rank == 0:
                print(f"pipeline of {case['name']} (rank 0 of {comm.size}):\n{pipe}\n{pipe.time_step}\n{pipe.model_line}")
            if args.dry_run:
                return 0
        every = _every(args.checkpoint_every)
        summary = run_case(case, comm, out=False if args.no_output else args.out, end_time=args.end_time,
                           steps=args.steps, dt=args.dt, quiet=args.quiet, unsafe_dt=args.unsafe_dt,
                           checkpoint=args.checkpoint, checkpoint_every=every, restart=args.restart,
                           timing=args.timing, overwrite=args.overwrite)
        if rank == 0:
            print(summary.line(), flush=True)
            if summary.timing:
                print("\n".join(summary.timing))
            if summary.output and case.get("reference"):
                from .io.results import Results
                from .run.reference import check_reference
                for row in check_reference(case, Results(summary.output)):
                    if row.get("absolute") or row["expected"] == 0:  # an angle, a count
                        off = f"off by {row['error']:.3g}, tolerance {row['tolerance']:g}"
                    else:
                        off = f"{row['error']:+.2%}, tolerance {row['tolerance']:.1%}"
                    print(f"  reference: {row['observable']} = {row['value']:.6g}, expected "
                          f"{row['expected']:.6g} ({off}) {'ok' if row['ok'] else 'OFF'}")
        return 0
    except CaseError as exc:
        if rank == 0:
            print(f"parrbsm: error: {exc}", file=sys.stderr)
        return 2
    except InstabilityError as exc:
        if rank == 0:
            where = ""
            if exc.output:
                where = (f"; last good state saved in {exc.output}" if exc.last_good
                         else f"; output closed in {exc.output} (no state passed the checks yet)")
            print(f"parrbsm: unstable: {exc}{where}", file=sys.stderr)
        return 3
    except OutputError as exc:
        # any rank may be the one that could not write: it speaks, and the job ends (HDF5 files
        # that failed a write are left as they are: closing them can crash the library)
        import os
        print(f"parrbsm: error: {exc}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        if comm is not None and comm.size > 1:
            comm.Abort(1)
        os._exit(1)
    except KeyboardInterrupt:
        if rank == 0:
            print("parrbsm: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - one rank's failure must end the whole job, not hang it
        from .run.signals import Interrupted
        if isinstance(exc, Interrupted):
            if rank == 0:
                where = f"; output closed: {exc.output}" if exc.output else ""
                print(f"parrbsm: stopped by {exc}{where}", file=sys.stderr)
            return 143 if exc.signame == "SIGTERM" else 130
        return _rank_failed(exc, rank)


def _rank_failed(exc, rank):
    """An error on this rank only: name the rank and the cause, then end every rank (MPI Abort),
    so that the job fails within seconds instead of the others waiting forever."""
    import traceback
    from mpi4py import MPI
    comm = MPI.COMM_WORLD
    where = traceback.extract_tb(exc.__traceback__)[-1]
    print(f"parrbsm: rank {rank} of {comm.size} failed: {type(exc).__name__}: {exc} "
          f"({Path(where.filename).name}:{where.lineno}); ending the job", file=sys.stderr, flush=True)
    if comm.size > 1:
        import time
        time.sleep(0.5)  # the launcher forwards the line before Abort tears its proxies down (once lost in CI)
        comm.Abort(1)
    return 1


def entry():
    try:
        sys.exit(main())
    except BrokenPipeError:  # `parrbsm --list | head`: the reader left, nothing is wrong
        sys.stderr.close()
        sys.exit(0)


if __name__ == "__main__":
    entry()
