"""Where a run writes, checked before it computes anything: the output, its companions, the
checkpoint, and the lock that keeps two runs off one output.

A result set is the master NAME.h5, NAME.xdmf (for NAME.h5; otherwise NAME.EXT.xdmf, so that
`--out sweep.1` and `--out sweep.2` never share one), the parts folder NAME.h5.parts and the
default checkpoint NAME.ckpt.h5 (NAME.EXT.ckpt.h5). Rules: an output or checkpoint path must be a
regular file or absent, never the case file, never each other; its folder must exist and be
writable; an existing result is replaced only when asked (`--overwrite`) or continued by the run
it came from (`--restart`); a lock file NAME.h5.lock names the pid and host of the run using it.
"""

import errno
import os
import socket
from pathlib import Path

from ..errors import CaseError


def companion(out, suffix):
    """NAME.h5 -> NAME + suffix; any other name -> NAME.EXT + suffix (distinct outputs, distinct
    companions)."""
    out = Path(out)
    return out.with_suffix(suffix) if out.suffix == ".h5" else out.with_name(out.name + suffix)


RESTART_HINT = "give --overwrite to replace it (or --restart to continue the run that wrote it)"


def check_target(path, key, case_file=None, other=None, must_be_new=False, hint=RESTART_HINT, source="command line"):
    """Refuse (CaseError, exit 2) a path that is not a regular file, that is the case file or the
    other target, that lies in a missing or read-only folder, or that exists when must_be_new
    (the message then ends with hint). source, key: where the path was given (the command line's
    option, or the case file's key)."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise CaseError(source, key, f"{path} exists and is not a regular file")
    if case_file is not None and Path(case_file).exists() and path.exists() and path.samefile(case_file):
        raise CaseError(source, key, f"{path} is the case file")
    if other is not None and path.resolve() == Path(other).resolve():
        raise CaseError(source, key, f"{path} is also the {'checkpoint' if key in ('--out', 'output.file') else 'output'}: "
                        "give the output and the checkpoint different names")
    folder = path.resolve().parent
    if not folder.is_dir():
        raise CaseError(source, key, f"folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise CaseError(source, key, f"folder {folder} is not writable")
    if must_be_new and path.exists():
        raise CaseError(source, key, f"{path} exists: {hint}")
    return path


class OutputLock:
    """NAME.h5.lock, made atomically by rank 0 for the run's duration: a second run on the same
    output is refused while the first's process lives; a lock left by a killed run is taken over."""

    def __init__(self, out):
        self.path = Path(str(out) + ".lock")
        self.held = False

    def acquire(self):
        me = f"{os.getpid()} {socket.gethostname()}"
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if self._alive():
                    pid, host = self.path.read_text().split()[:2]
                    raise CaseError("command line", "--out", f"{self.path.with_suffix('')} is in use by pid {pid} "
                                    f"on host {host} (lock {self.path.name})") from None
                self.path.unlink(missing_ok=True)  # left by a run that was killed
                continue
            with os.fdopen(fd, "w") as f:
                f.write(me + "\n")
            self.held = True
            return self
        raise CaseError("command line", "--out", f"cannot lock {self.path}")

    def _alive(self):
        try:
            pid, host = self.path.read_text().split()[:2]
            pid = int(pid)
        except (OSError, ValueError):
            return False
        if host != socket.gethostname():
            return True  # another node's run: assume it lives
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        try:  # a killed run whose parent died too stays a zombie until someone reaps it
            with open(f"/proc/{pid}/stat") as f:
                return f.read().rsplit(")", 1)[1].split()[0] != "Z"
        except (OSError, IndexError):
            return True

    def release(self):
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False


def same_chain(out, checkpoint):
    """A restart may continue only the result of its own run (the chain of restarts recorded in
    the master and in the checkpoint); another run's result at --out is refused."""
    import h5py
    out, checkpoint = Path(out), Path(checkpoint)
    if not out.exists() or not checkpoint.exists():
        return
    try:
        with h5py.File(out, "r") as a, h5py.File(checkpoint, "r") as b:
            ours, theirs = str(b.attrs.get("chain", "")), str(a.attrs.get("chain", ""))
    except OSError:
        return  # not readable: the restart's own checks say what is wrong
    if ours != theirs:
        raise CaseError("command line", "--out", f"{out} holds another run's result, not the one {checkpoint.name} "
                        "continues: give --overwrite to replace it, or another --out")


def write_failure(exc):
    """The cause of a failed write in a few words (HDF5's message names time, buffer, offset)."""
    import re
    text = str(exc)
    if "No space left" in text or getattr(exc, "errno", None) == errno.ENOSPC:
        return "no space left on device"
    m = re.search(r"error message = '([^']*)'", text)
    return m.group(1) if m else text


SPACE_MARGIN = 1 << 20  # bytes kept free beyond a write's estimate: HDF5's metadata, the XDMF file


def free_bytes(path):
    """Bytes an unprivileged writer may still use on the file system of path's folder."""
    st = os.statvfs(Path(path).resolve().parent)
    return st.f_bavail * st.f_frsize


def _reserve(probe, nbytes):
    """Linux fallocate(2) of nbytes for a probe file, deleted at once: it fails with ENOSPC or
    EDQUOT where the room (or the user's quota, which statvfs does not show) is lacking. Returns
    False where the file system cannot reserve (then only statvfs is asked). posix_fallocate is
    not used: glibc emulates it by writing zeros."""
    import ctypes
    import ctypes.util
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fallocate = libc.fallocate
    except (OSError, AttributeError):
        return False
    fallocate.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int64, ctypes.c_int64]
    fd = os.open(probe, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o600)
    try:
        if fallocate(fd, 0, 0, int(nbytes)) != 0:
            err = ctypes.get_errno()
            if err in (errno.ENOSPC, errno.EDQUOT):
                raise OSError(err, os.strerror(err))
            return False
        return True
    finally:
        os.close(fd)
        os.unlink(probe)


def ensure_space(path, nbytes):
    """Raise OutputError before writing nbytes to path where the room is lacking: HDF5 reports some
    failed writes only as ignored errors at object deallocation and can crash on a file it could
    not write, so a write that cannot fit is not started."""
    from ..errors import OutputError
    path = Path(path)
    need = int(nbytes) + SPACE_MARGIN
    lacking = f"no space left on device ({need / 1e6:.1f} MB needed, {{:.1f}} MB free)"
    try:
        _reserve(path.with_name(path.name + ".room"), need)
    except OSError as exc:
        if exc.errno == errno.EDQUOT:
            raise OutputError(path, f"disk quota exceeded ({need / 1e6:.1f} MB needed)") from None
        raise OutputError(path, lacking.format(free_bytes(path) / 1e6)) from None
    free = free_bytes(path)
    if free < need:
        raise OutputError(path, lacking.format(free / 1e6))
