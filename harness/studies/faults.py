"""What ended a study's task: the run, or the Dask cluster (`ClusterFault`).

A run's own failure is a result: `harness.studies.execute.attempt` catches whatever the
run function raises, in the worker, and returns it in the run's record. Anything else
that comes back to the client instead of a record was done by the cluster, not by the
run: the scheduler or a connection lost (the futures cancelled with
``scheduler-connection-lost``, `CommClosedError`, `OSError`, `TimeoutError`), a task
Dask could not run at all (not unpickled in the worker, a worker without the project),
or no worker left. Those runs did not run: they are not recorded, `ClusterFault` stops
the study, and the same command resumes it.

One exception: `KilledWorker`. The scheduler raises it for a task that was running on
every one of ``distributed.scheduler.allowed-failures`` + 1 workers (4 by default) when
each of them died. A lost machine or a killed worker takes each task it was running
down once, and the task is run again elsewhere; a task that takes down four workers
in a row is one that crashes its worker (a segfault in an FMU, the memory exhausted).
It is recorded as the run's failure (type ``KilledWorker``, the last worker named), so
that a study does not stop on it at every invocation; ``--retry-failed`` runs it again.
Dask counts a death against every task the worker held, so a run queued on each of
those workers with the crashing one is recorded so too (rare: it must be on all four).
"""
from __future__ import annotations

import logging
import socket
from contextlib import contextmanager

from distributed import KilledWorker
from distributed.client import FutureCancelledError

from harness.studies.store import FAILED

#: The type of the error of a run recorded as killing its workers (`killed_error`).
KILLED = "KilledWorker"
#: s, how long `answers` waits for the scheduler to accept a connection.
ANSWER_TIMEOUT_S = 2.0


class ClusterFault(RuntimeError):
    """The Dask cluster, not a run, ended a study: the runs not finished were not recorded.

    Parameters
    ----------
    what : str
        The fault, in a few words (e.g. "lost the connection to the Dask scheduler at
        tcp://10.0.0.5:8786").
    execution : harness.studies.execute.Execution, optional
        What was done (and stored) before the fault; set by `execute`.
    """

    def __init__(self, what: str, execution=None):
        super().__init__(what)
        self.what = what
        self.execution = execution


def answers(address: str, timeout: float = ANSWER_TIMEOUT_S) -> bool | None:
    """Whether the scheduler at ``address`` accepts a TCP connection (None: not a TCP address)."""
    protocol, _, where = address.rpartition("://")
    if protocol not in ("", "tcp", "tls"):
        return None
    host, _, port = where.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return True
    except (OSError, ValueError):
        return False


def fault_of(error: BaseException, key: str, scheduler: str) -> ClusterFault:
    """The `ClusterFault` of an error that came back instead of run ``key``'s record.

    A scheduler that dies while a result is on its way is told to the client either by
    its futures being cancelled or by the comm closing under the result (`OSError`), the
    one or the other depending on which event the client handles first: the scheduler
    no longer answering decides it is the scheduler that was lost.
    """
    lost = "lost the connection to the Dask scheduler at " + scheduler
    if isinstance(error, FutureCancelledError) and error.reason == "scheduler-connection-lost":
        return ClusterFault(lost)
    if isinstance(error, FutureCancelledError):
        return ClusterFault(f"Dask cancelled run {key[:12]} ({error.reason})")
    first = (str(error).splitlines() or [""])[0]
    if isinstance(error, (OSError, TimeoutError)) and answers(scheduler) is False:
        return ClusterFault(f"{lost} ({type(error).__name__}: {first})")
    where = "lost a connection of the Dask cluster" if isinstance(error, OSError) else \
        f"Dask could not run the task of run {key[:12]} (the error is not the run's own)"
    return ClusterFault(f"{where}: {type(error).__name__}: {first}")


def killed_error(error: KilledWorker, upstream: bool = False) -> dict:
    """The ``error`` of the record of a run that killed its workers (`KILLED`), or, if
    ``upstream``, of a run whose synthesis did (type ``UpstreamError``, as `cosim_run` names it)."""
    worker = getattr(error.last_worker, "address", error.last_worker)
    killed = (f"each of the {error.allowed_failures + 1} workers that ran it died while running it "
              f"(last {worker}): the run crashes its worker or exhausts its memory")
    if upstream:
        return {"type": "UpstreamError", "traceback": "",
                "message": f"the synthesis it needs (task {error.task}) failed: {KILLED}: {killed}"}
    return {"type": KILLED, "traceback": "", "message": killed}


def never_ran(stored: dict) -> bool:
    """Whether a stored record is a failure recorded for a run that never ran.

    Earlier versions stored the runs a cluster fault left undone as failed (error type
    ``NoneType`` and the like): such a record was made by the client, not in a worker
    (it names no ``worker``), and is not the run's own (not `KILLED`).
    """
    return stored.get("status") == FAILED and "worker" not in stored and stored["error"].get("type") != KILLED


@contextmanager
def quiet(name: str = "distributed"):
    """Logger ``name`` and its children silenced (distributed sets levels of its own on
    some of them): after a fault, the closing client tells it again, with tracebacks."""
    loggers = [logging.getLogger(n) for n in (name, *logging.Logger.manager.loggerDict)
               if n == name or n.startswith(name + ".")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)
