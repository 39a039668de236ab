"""Stop signals: SIGTERM and SIGINT (what batch systems send at the wall-time limit) set a flag
that the checks reduce over all ranks each step, so that every rank stops after the same step."""

import signal


class Interrupted(Exception):
    """SIGTERM or SIGINT: the run wrote a checkpoint and closed its output."""

    def __init__(self, signame, step, checkpoint):
        self.signame, self.step, self.checkpoint, self.output = signame, step, checkpoint, None
        super().__init__(f"{signame} at step {step}: checkpoint written to {checkpoint}; continue with "
                         f"--restart {checkpoint}")


class StopSignals:
    """A flag for SIGTERM / SIGINT while installed (a `with` block)."""

    def __init__(self):
        self.name = None
        self.number = 0
        self.saved = {}

    def __enter__(self):
        for sig in (signal.SIGTERM, signal.SIGINT):
            try:
                self.saved[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: leave the signals alone
                pass
        return self

    def __exit__(self, *exc):
        for sig, old in self.saved.items():
            signal.signal(sig, old)
        self.saved = {}

    def _handle(self, signum, frame):
        self.name = signal.Signals(signum).name
        self.number = int(signum)

    def received(self):
        return self.name is not None


def agreed_signal(comm, signals):
    """Collective: the name of the signal that stopped the run, the same on every rank, also on
    the ranks it did not reach (SIGTERM over SIGINT where both arrived)."""
    from mpi4py import MPI
    number = comm.allreduce(signals.number, op=MPI.MAX) if comm.size > 1 else signals.number
    return signal.Signals(number).name if number else "a stop signal"
