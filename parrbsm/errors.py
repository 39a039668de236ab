"""Errors the command line turns into exit statuses.

CaseError (exit 2) is bad input: the message names the file, the key and what is allowed.
InstabilityError (exit 3) is a numerical blow-up caught during the run.
"""


class CaseError(Exception):
    """Bad input: a case file, a mesh or a command-line value."""

    def __init__(self, source, key, message):
        self.source = str(source)
        self.key = key
        self.message = message
        where = f"{self.source}: " if self.source else ""
        at = f"[{key}] " if key else ""
        super().__init__(f"{where}{at}{message}")


def raised_together(comm, fn):
    """fn() on every rank of comm; a CaseError or OutputError on any rank is raised on all of them
    (the lowest rank's), so that no rank waits for ever in a collective the others have left."""
    if comm.size == 1:
        return fn()
    err, out = None, None
    try:
        out = fn()
    except CaseError as exc:
        err = (CaseError, (exc.source, exc.key, exc.message))
    except OutputError as exc:
        err = (OutputError, (exc.path, exc.reason))
    first = next((e for e in comm.allgather(err) if e is not None), None)
    if first is not None:
        raise first[0](*first[1])
    return out


class InstabilityError(Exception):
    """The explicit integration blew up; the last good state has been saved."""

    def __init__(self, message, step=None, blocks=(), output=None):
        self.step = step
        self.blocks = tuple(blocks)
        self.output = output
        self.last_good = False  # whether the output holds a last good state
        super().__init__(message)


class OutputError(Exception):
    """A result or checkpoint could not be written (no space left, quota, I/O error): exit 1.
    The previous result set and checkpoint are untouched (they are replaced only when whole)."""

    def __init__(self, path, reason):
        self.path, self.reason = str(path), reason
        super().__init__(f"cannot write {path}: {reason}; the previous result and checkpoint are intact")
