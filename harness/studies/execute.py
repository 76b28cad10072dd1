"""Running study runs on Dask: the client, `execute`, and the record of each run.

`execute` runs every missing record as a Dask task -- each synthesis and each
co-simulation is one task (`harness.studies.runs.TASKS`); the FMUs load inside the
worker processes -- and stores each record as it finishes (`harness.studies.store`), so
an interrupted study resumes where it stopped. A failed run is stored with its error and
does not stop the others; on resume it is *not* retried (its failure is a result: the
same parameters fail the same way) unless ``retry_failed`` is given.
"""
from __future__ import annotations

import logging
import math
import os
import socket
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from distributed import Client, LocalCluster, as_completed
from tqdm import tqdm

from harness.studies.runs import TASKS
from harness.studies.store import FAILED, OK, RunStore, run_key

log = logging.getLogger(__name__)
#: s, how long the client and the local cluster may take to stop (`dask_client`).
CLOSE_TIMEOUT_S = 60.0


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
        with Client(scheduler) as client:
            yield client
        return
    cluster = LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
                           dashboard_address=":0")
    client = Client(cluster)
    try:
        yield client
    finally:
        # On a loaded machine the workers can take longer to stop than distributed's
        # default timeouts; the study's results are written by then, so a slow shutdown
        # is no failure of the study (the workers are this process's children and end with it).
        for close, timeout in ((client.close, CLOSE_TIMEOUT_S), (cluster.close, CLOSE_TIMEOUT_S)):
            try:
                close(timeout=timeout)
            except TimeoutError:
                log.warning("the local Dask cluster did not stop within %g s; its workers end with this process",
                            timeout)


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
            progress: bool = True, on_record=None) -> Execution:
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

    Returns
    -------
    Execution
    """
    start = time.perf_counter()
    out_dir, fmu_dir = Path(out_dir).resolve(), str(Path(fmu_dir).resolve())
    store, done = RunStore(out_dir), Execution()
    wanted = {}
    for spec in specs:
        if spec.get("synthesis"):
            wanted.setdefault(run_key(spec["synthesis"]), spec["synthesis"])
    for spec in specs:
        wanted.setdefault(run_key(spec), spec)
    done.planned = len(wanted)

    futures, submitted = {}, {}
    for key, spec in wanted.items():        # syntheses first: co-simulations depend on them
        stored = store.get(spec)
        if stored and (stored["status"] == OK or not retry_failed):
            done.records[key] = stored
            done.reused += 1
            continue
        needs = spec.get("synthesis") and run_key(spec["synthesis"])
        upstream = submitted.get(needs) or done.records.get(needs)
        future = client.submit(attempt, TASKS[spec["kind"]], spec, fmu_dir, str(out_dir), upstream, pure=False)
        futures[future], submitted[key] = spec, future

    log.info("%s: %d stored, %d to run", label, done.reused, len(futures))
    if on_record:
        on_record(done)
    bar = tqdm(as_completed(futures), total=len(futures), desc=label, unit="run", disable=not progress,
               smoothing=0.1)
    for future in bar:
        spec = futures[future]
        if future.status == "finished":
            rec = future.result()
        else:                       # the task did not return: e.g. its worker died (KilledWorker)
            rec = record(spec, status=FAILED, error=error_info(future.exception()))
        rec = store.put(rec)            # as stored: a result JSON cannot hold becomes a failure
        done.records[rec["key"]] = rec
        done.executed += 1
        if rec["status"] != OK:
            bar.write(f"{label}: run {rec['key'][:12]} failed: {brief(rec['error'])}")
        if on_record:
            done.wall_s = time.perf_counter() - start
            on_record(done)
    done.wall_s = time.perf_counter() - start
    return done
