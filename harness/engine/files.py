"""Files written so that nothing is lost: atomically (a temporary file in the same
directory, then ``os.replace``), into output directories checked before any work, with
no NaN in JSON (docs/cosimulation.md, "Output files")."""
from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path

try:
    import fcntl  # Linux and macOS
except ImportError:                             # pragma: no cover - Windows
    fcntl = None

#: The process's umask, read once (reading it means setting it): files written through
#: a temporary file get the mode a plain ``open`` gives, not mkstemp's 0600.
_UMASK = os.umask(0o022)
os.umask(_UMASK)


class OutputError(OSError):
    """An output directory that cannot be used: a file is in its place, or it is not writable."""


class WriteError(OSError):
    """A file that could not be written (a full disk, a file size limit, an I/O error):
    the message names the file and the reason; the file there before, if any, is kept."""

    def __init__(self, path, reason: str, errno: int | None = None):
        super().__init__(f"{path}: cannot be written ({reason}); the file there before, if any, is kept")
        self.errno, self.path, self.reason = errno, Path(path), reason


def output_dir(path) -> Path:
    """``path`` as a directory the harness can write into, created if missing.

    Checked before a run or study starts, so that a wrong ``--out`` fails at once and not
    after the simulation.

    Raises
    ------
    OutputError
        If ``path`` (or a parent) is a file, or files cannot be created in it.
    """
    path = Path(path)
    allowed = "a directory (created if missing) in which files can be created"
    if path.exists() and not path.is_dir():
        raise OutputError(f"output directory {path}: is a file, not a directory; allowed: {allowed}")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".write_test.")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputError(f"output directory {path}: cannot be written ({e.strerror or e}); "
                          f"allowed: {allowed}") from None
    return path


@contextlib.contextmanager
def atomic_file(path, mode: str = "w", before_replace=None):
    """An open file that becomes ``path`` only when the ``with`` block ends without error.

    It is a temporary file in the same directory (same file system: ``os.replace`` is
    atomic), flushed and fsynced before the replace, so readers of ``path`` see the old
    file or the whole new one, never a part; after an error it is removed. A process
    killed inside the block leaves the old ``path`` and a hidden
    ``.NAME.<pid>.<random>.tmp``, which the next `atomic_file` of ``path`` removes
    (`remove_stale_temporaries`); the writer's PID in the name and the lock it holds on
    the file tell a dead writer's file from a live one's. The file object's ``temporary``
    is that file's path. ``before_replace``, if given, is called right before the replace
    (when the new file is complete), e.g. to remove a file that describes the old one.

    Raises
    ------
    WriteError
        If writing fails (a full disk, a file size limit): naming ``path`` and the reason.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    try:
        if fcntl is not None:       # held while this process (or a fork) has it open
            with contextlib.suppress(OSError):      # no locks on this file system: it is then never stale
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, mode) as f:
            f.temporary = Path(tmp)
            yield f
            f.flush()
            os.fsync(f.fileno())
        if before_replace is not None:
            before_replace()
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError) and not isinstance(e, WriteError) and e.filename is None:
            # A write or flush of the file itself: its errno, but no file name.
            raise WriteError(path, e.strerror or str(e), e.errno) from None
        raise


def remove_stale_temporaries(path) -> list[Path]:
    """Remove the temporary files `atomic_file` left for ``path`` in its directory whose
    writer has ended (killed before it could remove them); returns those removed.

    A temporary file is ``.NAME.<pid>.<random>.tmp``; it is stale when no process has
    that PID and no process holds its lock (the writer, or a child forked with it, until
    both end). A file whose PID lives (another run, or a process that reused the PID) or
    whose lock cannot be taken (held, or a file system without locks) is kept: a live
    writer's file is never removed. Nothing is removed where there are no file locks
    (Windows), nor a file named otherwise.
    """
    path = Path(path)
    prefix = f".{path.name}."
    removed = []
    if fcntl is None:
        return removed
    try:
        names = [n for n in os.listdir(path.parent) if n.startswith(prefix) and n.endswith(".tmp")]
    except OSError:
        return removed
    for name in names:
        parts = name[len(prefix):-len(".tmp")].split(".")
        if len(parts) != 2 or not parts[0].isdigit() or _alive(int(parts[0])):
            continue
        stale = path.parent / name
        try:
            fd = os.open(stale, os.O_RDONLY)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            stale.unlink()
            removed.append(stale)
        except OSError:             # locked by a live writer, or removed meanwhile
            pass
        finally:
            os.close(fd)
    return removed


def _alive(pid: int) -> bool:
    """Whether a process with this PID exists (on this machine, in this PID namespace)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:         # another user's process
        return True
    return True


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically: readers see the old file or the new, never a part."""
    with atomic_file(path) as f:
        f.write(text)


def write_json(path: Path, data) -> None:
    """`write_atomic` of ``data`` as indented JSON (NaN refused: JSON has none)."""
    write_atomic(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def non_finite(data, where: str = "") -> list[str]:
    """``"path = value"`` of every NaN or infinite float in nested dicts and lists."""
    if isinstance(data, float):
        return [] if math.isfinite(data) else [f"{where or 'value'} = {data!r}"]
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in non_finite(v, f"{where}.{k}" if where else str(k))]
    if isinstance(data, (list, tuple)):
        return [p for i, v in enumerate(data) for p in non_finite(v, f"{where}[{i}]")]
    return []


def finite_or_none(data):
    """``data`` with every NaN or infinite float replaced by None (JSON ``null``)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: finite_or_none(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [finite_or_none(v) for v in data]
    return data
