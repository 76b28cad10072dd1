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

#: The process's umask, read once (reading it means setting it): files written through
#: a temporary file get the mode a plain ``open`` gives, not mkstemp's 0600.
_UMASK = os.umask(0o022)
os.umask(_UMASK)


class OutputError(OSError):
    """An output directory that cannot be used: a file is in its place, or it is not writable."""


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
    killed inside the block leaves the old ``path`` and a hidden ``.NAME.*.tmp``.
    ``before_replace``, if given, is called right before the replace (when the new file
    is complete), e.g. to remove a file that describes the old one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        if before_replace is not None:
            before_replace()
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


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
