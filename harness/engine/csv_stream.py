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
FMUs' or the interpreter's clean-up. Where ``fork`` is not available, or one CPU is,
`available` is False and the caller writes the CSV after the run (`write_csv`).
"""
from __future__ import annotations

import contextlib
import hashlib
import multiprocessing
import os
import sys
from pathlib import Path
from typing import Callable

import numpy as np

try:
    import fcntl                                # Linux and macOS
except ImportError:                             # pragma: no cover - Windows, where fork is not either
    fcntl = None

from harness.engine.files import atomic_file
from harness.engine.results import csv_header, csv_rows


def available() -> bool:
    """Whether a second process can format the rows: ``fork`` exists, and a second CPU."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return "fork" in multiprocessing.get_all_start_methods() and cpus > 1


#: Bytes the pipe to the child holds (Linux's default limit for a process, F_SETPIPE_SZ):
#: several chunks of rows, so that the master's loop does not wait while the child formats.
PIPE_BYTES = 1 << 20


def _write_rows(blocks, result, f, digest, columns: int) -> None:
    """The child: format each block received and write it to ``f``, until an empty
    message; then flush and send the SHA-256 of the whole file (``digest`` has the header)."""
    try:
        while data := blocks.recv_bytes():
            text = csv_rows(np.frombuffer(data).reshape(-1, columns))
            f.write(text)
            digest.update(text.encode())
    except EOFError:                # the parent ended first (killed): it closed the pipe
        return
    f.flush()
    result.send(digest.hexdigest())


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
        for stream in (sys.stdout, sys.stderr):   # the child flushes its copies when it ends
            stream.flush()
        blocks, self._blocks = multiprocessing.Pipe(duplex=False)
        self._result, result = multiprocessing.Pipe(duplex=False)
        with contextlib.suppress(AttributeError, OSError):     # Linux only; else the default
            fcntl.fcntl(self._blocks.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        self._child = multiprocessing.get_context("fork").Process(
            target=_write_rows, args=(blocks, result, f, digest, 1 + len(self.names)), daemon=True)
        self._child.start()
        blocks.close()
        result.close()

    def __call__(self, names, time, values) -> None:
        if self.names is None:
            self._start(names)
        first = -self._rows % self.every     # the rows 0, every, 2 every, ... of the run
        self._rows += len(time)
        block = np.column_stack([time[first::self.every], values[first::self.every][:, self._index]])
        self._blocks.send_bytes(np.ascontiguousarray(block).tobytes())

    def finish(self, before_replace=None) -> str:
        """Wait for the child's last rows, then let the file replace ``path`` (calling
        ``before_replace`` right before, as `write_csv` does); returns the file's SHA-256."""
        try:
            self._blocks.send_bytes(b"")
            sha = self._result.recv()
        except (EOFError, BrokenPipeError):
            self._child.join()
            raise OSError(f"{self.path}: the process writing its rows ended with exit code "
                          f"{self._child.exitcode}") from None
        self._child.join()
        self._before_replace = before_replace or (lambda: None)
        self._stack.close()                  # fsync, before_replace, os.replace
        return sha

    def discard(self) -> None:
        """End the child and remove the temporary file (nothing replaces ``path``)."""
        if self.names is not None and self._child.is_alive():
            self._child.kill()
            self._child.join()
        self._stack.__exit__(RuntimeError, RuntimeError("discarded"), None)
