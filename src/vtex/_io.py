"""File reading and writing shared by images, texels and meshes: checks before work, atomic
replacement, and temporary files that do not outlive their save."""

from __future__ import annotations

import os
import re
import secrets
import shutil
import signal
import stat
import threading
import time
from pathlib import Path

from . import _limits

# Temporary names are ".<target>.<pid>-<12 hex>.tmp<suffix>": hidden beside their target, and
# recognisable as vtex's own, with the writer's process id (names without one are older vtex's).
# Library folders end in "dir" (the new folder) or ".old" (the old one, while it is swapped out).
_TEMP = re.compile(r"^\.(?P<target>.+)\.(?:(?P<pid>\d+)-)?[0-9a-f]{12}\.tmp(?P<kind>dir|\.[A-Za-z0-9]+)?$")
# A temporary whose writer is no longer running was left by a save that did not finish; for
# names without a pid, one older than this process (a writer touches its file as it writes).
_STARTED = time.time()
_SWEPT: set[str] = set()  # folders already cleaned by this process: one sweep finds every stale file


def check_writable(path) -> Path:
    """`path` as a Path, or ValueError if it cannot be written (checked before any work)."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"cannot write {path}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise ValueError(f"cannot write {path}: the folder {parent} is not writable")
    if path.is_dir():
        raise ValueError(f"cannot write {path}: it is a folder")
    return path


def describe(path) -> str | None:
    """What `path` is when it is not a regular file ("does not exist", "is a directory", ...),
    or None for a regular file (symlinks are followed)."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return "does not exist" if not os.path.islink(path) else "is a broken symbolic link"
    except NotADirectoryError:
        return "does not exist (a part of the path is a file, not a folder)"
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    except ValueError:  # os.stat's "embedded null byte"
        return "is not a valid path (it holds a NUL character)"
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "is a directory, not a file"
    kind = ("a named pipe (FIFO)" if stat.S_ISFIFO(mode) else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
            else "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
    return f"is {kind}, not a regular file"


def check_regular_file(path, what: str = "file", error=ValueError) -> Path:
    """`path` as a Path if it is a regular file (or a symlink to one), else `error` saying what
    it is: checked before opening it, so a FIFO or a device never blocks or streams forever."""
    problem = describe(path)
    if problem is not None:
        raise error(f"{what} {path} {problem}")
    return Path(path)


def read_regular_file(path, what: str = "file", error=ValueError) -> bytes:
    """The bytes of a regular file, refusing anything else before it is opened (see
    :func:`check_regular_file`); unreadable files raise `error` with the OS's reason."""
    check_regular_file(path, what, error)
    try:  # O_NONBLOCK: a FIFO swapped in after the check still cannot block the open
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise error(f"{what} {path} cannot be read ({exc.strerror})") from None
    with os.fdopen(fd, "rb") as fh:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise error(f"{what} {path} is not a regular file")
        have = _limits.memory_available()
        if have and info.st_size > have:  # a bare MemoryError otherwise, after reading for a while
            raise error(f"{what} {path} is {info.st_size / 2**30:.1f} GiB, more than the {have / 2**30:.1f} GiB "
                        "of memory available to read it")
        try:
            return fh.read()
        except OSError as exc:
            raise error(f"{what} {path} cannot be read ({exc.strerror})") from None


def load_npy(path, what: str = "array file"):
    """A ``.npy`` file's array (data only, never unpickled), or ValueError naming the file:
    numpy's own message for a file that is not ``.npy`` speaks of pickled data."""
    import numpy as np

    data = read_regular_file(path, what)
    if not data.startswith(b"\x93NUMPY"):
        raise ValueError(f"{what} {path} is not a .npy file (no NumPy header); save it with numpy.save")
    import io

    stream = io.BytesIO(data)
    try:
        fmt = np.lib.format
        header = fmt.read_array_header_1_0 if fmt.read_magic(stream) == (1, 0) else fmt.read_array_header_2_0
        shape, _, dtype = header(stream)
    except (ValueError, OSError, SyntaxError, TypeError) as exc:  # a damaged header
        raise ValueError(f"{what} {path} is not a readable .npy file ({exc})") from None
    # np.load allocates the array the header claims before reading it: check the claim first.
    claimed, held = int(np.prod(shape, dtype=object)) * dtype.itemsize, len(data) - stream.tell()
    if claimed > held:
        raise ValueError(f"{what} {path} claims an array of shape {shape} ({claimed:,} bytes) but holds {held:,} "
                         "bytes: a truncated or corrupt .npy file")
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, EOFError, OSError) as exc:  # object arrays, truncated data
        raise ValueError(f"{what} {path} is not a readable .npy file of numbers ({exc})") from None


def remove_stale_temporaries(folder) -> None:
    """Remove the temporary files and folders of vtex's naming in `folder` that killed saves left
    behind (their writer no longer runs); anything else is never touched. An old library folder
    whose name is empty (a save killed between its two renames) is renamed back instead. Once
    per folder and process (saving many frames into one folder stays linear)."""
    key = os.path.realpath(folder)
    if key in _SWEPT:
        return
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return
    _SWEPT.add(key)
    for e in entries:
        m = _TEMP.match(e.name)
        if not m:
            continue
        try:
            if m["pid"] is not None:
                if _running(int(m["pid"])):
                    continue  # a save in progress, in this process or another
            elif e.stat(follow_symlinks=False).st_mtime >= _STARTED:
                continue
            if e.is_dir(follow_symlinks=False):
                # a library folder's: touched only while it holds nothing but a library's files
                if not all(f == "index.json" or f.endswith(".vtex") for f in os.listdir(e.path)):
                    continue
                target = os.path.join(folder, m["target"])
                if m["kind"] == ".old" and not os.path.lexists(target):
                    os.rename(e.path, target)  # a save killed between its two renames: the old library back
                else:
                    shutil.rmtree(e.path, ignore_errors=True)
            else:
                os.unlink(e.path)
        except OSError:  # gone already, or not ours to remove
            pass


def _running(pid: int) -> bool:
    """Whether process `pid` is running (this one included; a process of another user too)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True
    return True


def temporary_name(path: Path, suffix: str = "") -> str:
    """A fresh hidden name beside `path` in vtex's temporary naming (see :data:`_TEMP`)."""
    parent = path.parent if str(path.parent) else Path(".")
    return str(parent / f".{path.name}.{os.getpid()}-{secrets.token_hex(6)}.tmp{suffix}")


class _Terminated(BaseException):
    """SIGTERM arrived during a save: unwinds it (so its temporary file is removed), then exits."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def exchange(a, b) -> bool:
    """Swap the paths `a` and `b` in one atomic step (Linux's ``renameat2`` with
    ``RENAME_EXCHANGE``), so that no moment, not even a kill, sees either missing. False, with
    nothing done, where the OS or file system cannot."""
    import ctypes
    import errno

    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):  # not glibc >= 2.28, or not Linux
        return False
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    code = ctypes.get_errno()
    if code in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EPERM):
        return False  # no such call, or a file system without exchange
    raise OSError(code, os.strerror(code), str(a), None, str(b))


def fsync_dir(folder) -> None:
    try:  # the rename is durable only once its folder is synced; not every OS opens folders
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class cleanup_on_sigterm:
    """Context in which SIGTERM raises an exception instead of killing the process at once, so
    that ``except``/``finally`` blocks remove temporary files; the process then exits as SIGTERM
    would (status 143). Only in the main thread, and only where SIGTERM has its default action."""

    def __enter__(self):
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            if signal.getsignal(signal.SIGTERM) == signal.SIG_DFL:
                self.previous = signal.signal(signal.SIGTERM, _on_sigterm)
        return self

    def __exit__(self, kind, value, tb):
        if self.previous is not None:
            signal.signal(signal.SIGTERM, self.previous)
        if kind is _Terminated and self.previous is not None:
            raise SystemExit(128 + signal.SIGTERM) from None
        return False


def atomic_write(path: Path, write, suffix: str = "") -> None:
    """Call ``write(tmp_path)`` on a temporary file beside `path`, then rename it into place;
    `suffix` ends the temporary name, for writers that pick the format by extension.

    The file is synced before the rename (and its folder after), so a crash leaves the old file
    or the new one, whole. The temporary file is removed on any error, KeyboardInterrupt and
    SIGTERM; those of earlier saves killed harder (SIGKILL, power loss) are removed here.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    remove_stale_temporaries(parent)
    with cleanup_on_sigterm():
        for _ in range(100):
            tmp = temporary_name(path, suffix)
            try:  # mode 0666 less the umask, like any new file (mkstemp would make it 0600)
                os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
                break
            except FileExistsError:
                continue
        else:
            raise OSError(f"cannot create a temporary file beside {path}")
        try:
            write(tmp)
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
    fsync_dir(parent)


_HASHES = re.compile(r"#+")


def frame_path(out: Path, k: int) -> Path:
    """Frame `k` of the sequence `out`: the last run of ``#`` in its name replaced by `k`
    zero-padded to the run's length (``shot_####.exr`` -> ``shot_0007.exr``; a wider number is
    written whole), else ``OUT_0007.exr``.

    Examples
    --------
    >>> from pathlib import Path
    >>> from vtex._io import frame_path
    >>> [frame_path(Path(p), 7).name for p in ("shot_####.exr", "v#_##.png", "grass.png")]
    ['shot_0007.exr', 'v#_07.png', 'grass_0007.png']
    """
    runs = list(_HASHES.finditer(out.name))
    if not runs:
        return out.with_name(f"{out.stem}_{k:04d}{out.suffix}")
    run = runs[-1]
    return out.with_name(f"{out.name[:run.start()]}{k:0{len(run.group())}d}{out.name[run.end():]}")
