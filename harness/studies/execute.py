"""Running study runs on Dask: the client, `execute`, and the record of each run.

`execute` runs every missing record as a Dask task -- each synthesis and each
co-simulation is one task (`harness.studies.runs.TASKS`); the FMUs load inside the
worker processes -- and stores each record as it finishes (`harness.studies.store`), so
an interrupted study resumes where it stopped. A failed run is stored with its error and
does not stop the others; on resume it is *not* retried (its failure is a result: the
same parameters fail the same way) unless ``retry_failed`` is given. A fault of the
cluster (the scheduler, a connection or every worker lost; `harness.studies.faults`)
is no run's failure: `execute` stops with `ClusterFault`, the runs not finished are not
recorded, and the next invocation does them.
"""
from __future__ import annotations

import logging
import math
import os
import socket
import time
import traceback
from contextlib import contextmanager, nullcontext, suppress
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from distributed import Client, KilledWorker, LocalCluster, as_completed
from tqdm import tqdm

from harness.runner import sigint_ignored
from harness.studies.faults import ClusterFault, fault_of, killed_error, never_ran, quiet
from harness.studies.runs import TASKS
from harness.studies.store import FAILED, OK, RunStore, run_key

log = logging.getLogger(__name__)
#: s, how long the client and the local cluster may take to stop (`dask_client`).
CLOSE_TIMEOUT_S = 60.0
#: s, how long a study waits on a scheduler with no worker before it stops (`ClusterFault`).
NO_WORKERS_S = 60.0
#: s, how long the client may take to fetch a finished run's record from its worker.
RESULT_TIMEOUT_S = 60.0
#: s, between two looks for finished runs while none is ready (`completed`).
POLL_S = 0.02
#: s, between two looks at the scheduler's workers while no run finishes (`completed`).
WORKERS_CHECK_S = 2.0


# -- Records (made in the Dask workers) ---------------------------------------------------

def attempt(task, spec: dict, fmu_dir: str, out_dir: str, upstream: dict | None) -> dict:
    """Run ``task(spec, fmu_dir, out_dir, upstream)`` (one of `TASKS`) and return its record.

    The record holds the spec, ``status`` and the ``result`` or, if the task raised, the
    ``error`` (type, message, traceback), the run time, the worker (host:pid) and the FMU
    directory it was given.
    """
    start = time.perf_counter()
    try:
        outcome = {"status": OK, "result": task(spec, fmu_dir, out_dir, upstream)}
    except Exception as error:       # recorded with its type, message and traceback
        outcome = {"status": FAILED, "error": error_info(error)}
    return record(spec, **outcome, elapsed_s=time.perf_counter() - start,
                  worker=f"{socket.gethostname()}:{os.getpid()}", fmu_dir=fmu_dir)


def error_info(error: BaseException) -> dict:
    """The ``error`` of a failed run's record: type, message and traceback."""
    return {"type": type(error).__name__, "message": str(error),
            "traceback": "".join(traceback.format_exception(error))}


def record(spec: dict, **fields) -> dict:
    """The record of a run: its key, its spec, ``fields`` and the time it finished."""
    return {"key": run_key(spec), "spec": spec, **fields,
            "finished": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def brief(error: dict) -> str:
    """"Type: first line of the message" of an error record."""
    return f"{error['type']}: {(error['message'].splitlines() or [''])[0]}"


# -- Execution ----------------------------------------------------------------------------

@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None):
    """A Dask client: on the cluster at ``scheduler``, else on a new local cluster of
    ``workers`` (default one per core) single-threaded worker processes."""
    if scheduler:
        try:
            client = Client(scheduler)
        except (OSError, TimeoutError) as e:    # refused, unknown host, timed out
            raise ClusterFault(f"cannot reach the Dask scheduler at {scheduler} ({e})") from e
        faulted = False
        try:
            yield client
        except ClusterFault:
            faulted = True
            raise
        finally:
            # After a fault the closing client tells it again, with tracebacks: quiet.
            with quiet() if faulted else nullcontext(), suppress(*(OSError, TimeoutError) if faulted else ()):
                client.close(timeout=CLOSE_TIMEOUT_S)
        return
    # A Ctrl-C goes to the terminal's whole process group: the worker processes would each
    # stop with a KeyboardInterrupt traceback, and the scheduler warn of the runs lost, while
    # this process is the one that stops the study (one line; harness.studies.cli). Started
    # with SIGINT ignored, they keep ignoring it (a Ctrl-C during the cluster's start, a few
    # seconds, is therefore not seen).
    with sigint_ignored():
        cluster = LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
                               dashboard_address=":0")
    client = Client(cluster)
    try:
        yield client
    finally:
        # On a loaded machine (or after a Ctrl-C, with runs under way) a worker can take
        # longer to stop than the 4 s its nanny gives it, which then kills it and says so
        # in warnings, as the scheduler does of the runs it loses: quiet, since nothing of
        # the study depends on the workers by then (the records are stored, and the
        # workers are this process's children and end with it). Our own warning stays.
        # The workers log to this process's stderr too (of the runs cut short after a Ctrl-C).
        with quiet(), suppress(Exception):
            client.run(_quiet_worker)
        for close, timeout in ((client.close, CLOSE_TIMEOUT_S), (cluster.close, CLOSE_TIMEOUT_S)):
            try:
                with quiet():
                    close(timeout=timeout)
            except TimeoutError:
                log.warning("the local Dask cluster did not stop within %g s; its workers end with this process",
                            timeout)


def _quiet_worker() -> None:
    """In a worker of the local cluster about to close: distributed's loggers silenced (`quiet`)."""
    for name in ("distributed", *logging.Logger.manager.loggerDict):
        if name == "distributed" or name.startswith("distributed."):
            logging.getLogger(name).setLevel(logging.CRITICAL + 1)


@dataclass
class Execution:
    """What `execute` did (or has done so far): the records by key and the counts.

    ``planned`` is the number of runs asked for, syntheses included; ``records`` holds
    the finished ones, ``reused`` of them from the store and ``executed`` run now.
    """

    records: dict[str, dict] = field(default_factory=dict)
    reused: int = 0
    executed: int = 0
    wall_s: float = 0.0
    planned: int = 0

    def get(self, spec: dict) -> dict:
        return self.records[run_key(spec)]

    def value(self, spec: dict, name: str) -> float:
        """A result value of a run, NaN if the run failed."""
        r = self.get(spec)
        return float(r["result"][name]) if r["status"] == OK else math.nan

    @property
    def failures(self) -> list[dict]:
        return [{"key": r["key"], "spec": r["spec"], "error": {k: r["error"][k] for k in ("type", "message")}}
                for r in self.records.values() if r["status"] != OK]


def execute(specs, out_dir, client, fmu_dir, *, retry_failed: bool = False, label: str = "runs",
            progress: bool = True, on_record=None, no_workers_s: float = NO_WORKERS_S) -> Execution:
    """Run every spec without a stored record as a Dask task; store each record as it finishes.

    The syntheses the co-simulations need are added (and run first: a co-simulation task
    depends on its synthesis task). Tasks receive paths, never FMU objects: the FMUs load
    inside the worker processes, and every worker must see ``fmu_dir`` and ``out_dir``.
    A stored record that is unreadable or not its run's is set aside and the run done
    again; a result the store cannot hold (NaN) is stored as a failed run
    (`harness.studies.store.RunStore`), so one bad run never stops the others.

    Parameters
    ----------
    specs : iterable of dict
        Co-simulation (`cosim_spec`) and synthesis (`synthesis_spec`) specs.
    out_dir : str or Path
        The study directory (records in ``out_dir/runs``, controller FMUs in
        ``out_dir/controllers``).
    client : distributed.Client
    fmu_dir : str or Path
    retry_failed : bool
        Run again the specs whose stored record is a failure.
    label : str
        Progress-bar label.
    progress : bool
        Show a tqdm progress bar over the finished runs.
    on_record : callable, optional
        Called with the `Execution` so far once the stored records are read and after
        every record stored (`run_study` writes the progress to ``study.json``).
    no_workers_s : float
        s the scheduler may have no worker while runs wait (`completed`).

    Returns
    -------
    Execution

    Raises
    ------
    ClusterFault
        If the cluster, not a run, ended a task (`harness.studies.faults`): the scheduler
        or a connection lost, a task Dask could not run, no worker for ``no_workers_s``.
        The runs not finished are not recorded; its ``execution`` is what was done. A
        stored failure of a run that never ran (stored so by an earlier version) is run again.
    """
    start = time.perf_counter()
    out_dir, fmu_dir = Path(out_dir).resolve(), str(Path(fmu_dir).resolve())
    store, done = RunStore(out_dir), Execution()
    wanted = planned(specs)
    done.planned = len(wanted)
    futures = _submit(wanted, store, done, client, fmu_dir, str(out_dir), retry_failed, label)
    if on_record:
        on_record(done)
    scheduler = client.scheduler.address
    bar = tqdm(total=len(futures), desc=label, unit="run", disable=not progress, smoothing=0.1)
    try:
        for future in completed(client, futures, no_workers_s):
            rec = store.put(outcome(future, futures[future], scheduler))  # a result JSON cannot hold: a failure
            done.records[rec["key"]] = rec
            done.executed += 1
            bar.update()
            if rec["status"] != OK:
                bar.write(f"{label}: run {rec['key'][:12]} failed: {brief(rec['error'])}")
            if on_record:
                done.wall_s = time.perf_counter() - start
                on_record(done)
    except ClusterFault as fault:
        fault.execution = done
        with quiet(), suppress(Exception):      # the workers stop what they were doing, if the scheduler is there
            client.cancel(list(futures))
        raise
    finally:
        bar.close()
        done.wall_s = time.perf_counter() - start
    return done


def planned(specs) -> dict[str, dict]:
    """The runs `execute` does for ``specs``, by key: the syntheses they need first, then
    the specs themselves, each once."""
    wanted = {}
    for spec in specs:
        if spec.get("synthesis"):
            wanted.setdefault(run_key(spec["synthesis"]), spec["synthesis"])
    for spec in specs:
        wanted.setdefault(run_key(spec), spec)
    return wanted


def _submit(wanted: dict, store: RunStore, done: Execution, client, fmu_dir: str, out_dir: str,
            retry_failed: bool, label: str) -> dict:
    """Submit the runs of ``wanted`` (key -> spec) without a usable record; the others'
    records go into ``done``. Returns future -> spec."""
    futures, submitted, unrun = {}, {}, 0
    for key, spec in wanted.items():        # syntheses first: co-simulations depend on them
        stored = store.get(spec)
        if stored and never_ran(stored):
            stored, unrun = None, unrun + 1
        if stored and (stored["status"] == OK or not retry_failed):
            done.records[key] = stored
            done.reused += 1
            continue
        needs = spec.get("synthesis") and run_key(spec["synthesis"])
        upstream = submitted.get(needs) or done.records.get(needs)
        future = client.submit(attempt, TASKS[spec["kind"]], spec, fmu_dir, out_dir, upstream, pure=False)
        futures[future], submitted[key] = spec, future
    if unrun:
        log.warning("%s: %d runs stored as failed by an earlier version for a cluster fault (they never ran) "
                    "are run now", label, unrun)
    log.info("%s: %d stored, %d to run", label, done.reused, len(futures))
    return futures


def outcome(future, spec: dict, scheduler: str) -> dict:
    """The record of a finished task: `attempt`'s, or a `KilledWorker` failure (`harness.studies.faults`).

    Raises
    ------
    ClusterFault
        If anything else came back instead of the record (the run did not run).
    """
    try:
        return future.result(timeout=RESULT_TIMEOUT_S)      # the run's own errors are in the record
    except KilledWorker as e:       # this run's, or its synthesis's (Dask passes it on to the dependants)
        return record(spec, status=FAILED, error=killed_error(e, e.task != future.key),
                      worker=str(getattr(e.last_worker, "address", "")))
    except Exception as e:          # cancelled, a connection lost, not run by Dask: not the run's
        raise fault_of(e, run_key(spec), scheduler) from e


def completed(client, futures, no_workers_s: float = NO_WORKERS_S):
    """The futures as they finish (`distributed.as_completed`), watching the cluster's workers.

    Raises
    ------
    ClusterFault
        If the scheduler has had no worker for ``no_workers_s`` while runs wait (Dask
        would wait for ever), or cannot be asked.
    """
    pending = as_completed(futures)
    checked = alone_since = time.monotonic()
    while not pending.is_empty():
        if pending.has_ready():
            yield from pending.next_batch(block=False)
            alone_since = time.monotonic()
            continue
        time.sleep(POLL_S)
        now = time.monotonic()
        if now - checked < WORKERS_CHECK_S or client.status != "running":   # a lost scheduler: the futures tell
            continue
        checked = now
        try:
            workers = len(client.scheduler_info(n_workers=-1)["workers"])
        except (OSError, TimeoutError):
            continue                        # a lost scheduler: the futures are cancelled and tell it
        if workers:
            alone_since = now
        elif now - alone_since > no_workers_s:
            raise ClusterFault(f"the Dask scheduler at {client.scheduler.address} has had no worker for "
                               f"{no_workers_s:g} s")
