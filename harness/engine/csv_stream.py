"""A run's ``timeseries.csv`` written while the run goes on, by a second process.

Formatting a double in its shortest form (``repr``, the layout of
`harness.engine.results.write_csv`) costs about half a microsecond in CPython: the 20 s
paper scenario's 20 001 rows of 33 values take 0.36 s, half its co-simulation. The
master's step loop keeps one core busy; `CsvStream`, given to the master as its
``on_rows``, hands each chunk of rows to a forked child process on another core, which
formats and writes them into the CSV's temporary file while the loop steps on. The file
is the one `write_csv` writes, byte for byte, and becomes the CSV the same way: atomically,
and only once the run's results are known to be finite (`finish`; `discard` otherwise).

The child is forked at the first chunk, before the progress bar's thread exists, and
leaves by ``os._exit`` (multiprocessing's fork start method), so that it runs none of the
FMUs' or the interpreter's clean-up. It ends with its parent: it keeps only its own ends
of the two pipes (so a parent that dies, even by SIGKILL, is an end of file to it), it is
sent SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)`` on Linux, where the
parent forks from its main thread), and it then removes the temporary file; its standard
streams are ``/dev/null``, so a caller reading the parent's output through a pipe sees
its end when the parent ends. A temporary file left all the same (both processes
killed) is removed by the next run (`harness.engine.files.remove_stale_temporaries`).
A write that fails (a full disk) ends the child with its reason, which the parent raises
as a `harness.engine.files.WriteError` naming the file. Where ``fork`` is not available,
or one CPU is, `available` is False and the caller writes the CSV after the run
(`write_csv`).
"""
from __future__ import annotations

import contextlib
import hashlib
import multiprocessing
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Callable

import numpy as np

try:
    import fcntl  # Linux and macOS
except ImportError:                             # pragma: no cover - Windows, where fork is not either
    fcntl = None

from harness.engine.files import WriteError, atomic_file
from harness.engine.results import csv_header, csv_rows


def available() -> bool:
    """Whether a second process can format the rows: ``fork`` exists, and a second CPU."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return "fork" in multiprocessing.get_all_start_methods() and cpus > 1


#: Bytes the pipe to the child holds (Linux's default limit for a process, F_SETPIPE_SZ):
#: several chunks of rows, so that the master's loop does not wait while the child formats.
PIPE_BYTES = 1 << 20


#: prctl(2)'s option: the signal the calling process gets when its parent ends.
_PR_SET_PDEATHSIG = 1


class _ParentEnded(Exception):
    """The child's parent ended before it sent the end of the rows."""


def _parent_ended(signum, frame):
    raise _ParentEnded


def _detach(parent: int, signal_on_death: bool) -> None:
    """Make the child end with its parent ``parent``: SIGTERM when it dies (if
    ``signal_on_death``: the parent forked from its main thread, whose end prctl watches),
    SIGINT left to the parent (a Ctrl-C reaches both; the parent's `CsvStream.discard`
    ends the child), and no hold on the caller's standard streams."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _parent_ended)
    null = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1, 2):
        os.dup2(null, fd)
    os.close(null)
    if signal_on_death and sys.platform.startswith("linux"):
        import ctypes
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != parent:                  # it died before prctl
        raise _ParentEnded


def _write_rows(blocks, result, f, digest, columns: int, parent: int, signal_on_death: bool,
                unused) -> None:
    """The child: format each block received and write it to ``f``, until an empty
    message; then flush and send ``("ok", SHA-256 of the whole file)`` (``digest`` has
    the header), or ``("error", reason)`` if writing failed. ``unused``: the parent's
    ends of the pipes, closed here. If the parent ends first, remove the file."""
    for connection in unused:
        connection.close()
    try:
        _detach(parent, signal_on_death)
        while data := blocks.recv_bytes():
            text = csv_rows(np.frombuffer(data).reshape(-1, columns))
            f.write(text)
            digest.update(text.encode())
        f.flush()
    except (EOFError, _ParentEnded):            # the parent ended (killed): nobody will replace the CSV
        with contextlib.suppress(OSError):
            os.unlink(f.temporary)
        return
    except OSError as e:                        # a full disk, a file size limit
        result.send(("error", e.strerror or str(e)))
        return
    result.send(("ok", digest.hexdigest()))


class CsvStream:
    """The master's ``on_rows`` that writes ``path`` (`harness.engine.results.write_csv`'s
    layout) while the run goes on.

    Parameters
    ----------
    path : str or Path
        The CSV to write.
    columns : callable
        ``columns(names)``: the recorded variables the file holds, in order, chosen from
        the master's recorded ``names`` (given at the first chunk).
    every : int
        Write every ``every``-th row (the first is row 0).

    Use it as a context manager: leaving the ``with`` without `finish` (an error, a failed
    run) removes the temporary file and ends the child.
    """

    def __init__(self, path, columns: Callable[[tuple], tuple], every: int = 1):
        self.path, self._columns, self.every = Path(path), columns, every
        self.names: tuple | None = None       # the file's columns, once the first chunk came
        self._rows = 0                       # rows received so far
        self._stack = contextlib.ExitStack()
        self._before_replace = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.discard()

    def _start(self, names) -> None:
        self.names = tuple(self._columns(names))
        self._index = [names.index(n) for n in self.names]
        f = self._stack.enter_context(atomic_file(self.path, before_replace=lambda: self._before_replace()))
        header = csv_header(self.names)
        f.write(header)
        f.flush()                           # the child appends at the shared file offset
        digest = hashlib.sha256(header.encode())
        blocks, self._blocks = multiprocessing.Pipe(duplex=False)
        self._result, result = multiprocessing.Pipe(duplex=False)
        self._stack.callback(self._blocks.close)
        self._stack.callback(self._result.close)
        with contextlib.suppress(AttributeError, OSError):     # Linux only; else the default
            fcntl.fcntl(self._blocks.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        main = threading.current_thread() is threading.main_thread()
        self._child = multiprocessing.get_context("fork").Process(
            target=_write_rows, daemon=True,
            args=(blocks, result, f, digest, 1 + len(self.names), os.getpid(), main, (self._blocks, self._result)))
        self._child.start()
        blocks.close()                      # the child's ends: its end of file is this process's end
        result.close()

    def __call__(self, names, time, values) -> None:
        if self.names is None:
            self._start(names)
        first = -self._rows % self.every     # the rows 0, every, 2 every, ... of the run
        self._rows += len(time)
        if first >= len(time):               # none of this chunk's rows is written (every > chunk)
            return                           # (an empty message is the end of the rows)
        block = np.column_stack([time[first::self.every], values[first::self.every][:, self._index]])
        try:
            self._blocks.send_bytes(np.ascontiguousarray(block).tobytes())
        except BrokenPipeError:              # the child ended: writing failed
            raise self._failure() from None

    def _failure(self) -> WriteError:
        """Why the child ended before the end of the rows: its reason, or its exit code."""
        try:
            kind, reason = self._result.recv()
        except (EOFError, OSError):
            kind = None
        self._child.join()
        if kind != "error":
            reason = f"the process writing its rows ended with exit code {self._child.exitcode}"
        return WriteError(self.path, reason)

    def finish(self, before_replace=None) -> str:
        """Wait for the child's last rows, then let the file replace ``path`` (calling
        ``before_replace`` right before, as `write_csv` does); returns the file's SHA-256.

        Raises
        ------
        WriteError
            If the rows could not be written (a full disk): naming the file and the reason.
        """
        try:
            self._blocks.send_bytes(b"")
            kind, sha = self._result.recv()
        except (EOFError, BrokenPipeError):
            raise self._failure() from None
        self._child.join()
        if kind != "ok":
            raise WriteError(self.path, sha)
        self._before_replace = before_replace or (lambda: None)
        self._stack.close()                  # fsync, before_replace, os.replace
        return sha

    def discard(self) -> None:
        """End the child and remove the temporary file (nothing replaces ``path``)."""
        if self.names is not None and self._child.is_alive():
            self._child.kill()
            self._child.join()
        self._stack.__exit__(RuntimeError, RuntimeError("discarded"), None)
