"""The throughput of study runs on Dask: ``python -m harness study throughput``.

Runs per second of a damping-study run on local clusters of 1, 2, ... workers, next to
plain process pools of the same sizes (docs/performance.md, "Studies on Dask"). Not
``python -m harness bench``, which times one co-simulation against the monolithic
reference (`harness.bench`).
"""
from __future__ import annotations

import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack, contextmanager
from multiprocessing import get_context
from pathlib import Path

import dask
import numpy as np

from harness.engine.files import write_atomic, write_json
from harness.studies.about import About
from harness.studies.execute import attempt, brief, dask_client, execute
from harness.studies.runs import cosim_run, cosim_spec, study_scenario
from harness.studies.store import OK

#: What ``study throughput --help`` says of it (`harness.studies.about`); no --quick.
ABOUT = About(
    title="runs per second of study runs on 1 and 2 workers (not python -m harness bench)",
    varies="the number of workers (1 and 2): batches of --runs passive co-simulations of --duration s on Dask "
           "local clusters and, between them, on plain process pools, --repeats times: runs per second",
    outputs=("throughput.json",), quick_s=float("nan"),
    full="its batches ran at 4.3 and 8.2 runs/s on Dask with 1 and 2 workers, 5.3 and 9.8 on the pools "
         "(docs/performance.md, 2026-12-12): about 50 s of batches, and the clusters' and pools' start")
#: The worker counts `throughput` compares by default.
WORKERS = (1, 2)


def run_count(workers=WORKERS, runs: int = 24, repeats: int = 3) -> int:
    """The co-simulations `throughput` runs: a warm-up run per worker, then ``repeats``
    batches of ``runs`` on each cluster and each pool."""
    return 2 * (sum(workers) + len(workers) * runs * repeats)


@contextmanager
def _environ(values: dict):
    """Set environment variables for the block (for child processes it starts)."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update({k: str(v) for k, v in values.items()})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                del os.environ[k]
            else:
                os.environ[k] = v


def throughput(fmu_dir, out_dir, workers=WORKERS, runs: int = 24, repeats: int = 3, duration: float = 10.0,
               progress: bool = False) -> dict:
    """Study throughput (runs per second) on local clusters of 1, 2, ... workers.

    All clusters start first and run one run per worker (imports, FMU loading); then,
    ``repeats`` times, each cluster in turn runs a batch of ``runs`` passive
    co-simulations of ``duration`` s (a damping-study run) into a fresh store. The
    batches of the cluster sizes alternate, so that a load from other processes on the
    machine falls on all sizes alike. Between them the same batches run on plain process
    pools of the same sizes (``concurrent.futures``, the workers' environment, no Dask,
    no store): the machine's own scaling, which bounds what Dask can reach.

    Returns
    -------
    dict
        ``dask`` and ``pool``, each ``workers`` -> ``{"runs_per_s": [...],
        "median_runs_per_s"}``, ``speedup`` (median of the largest size over the smallest)
        and ``paired_speedups`` (the ratio within each repeat); the batch parameters,
        ``cpu_count`` and ``load_average_1min`` after each repeat (other processes' load
        shows there).
    """
    out = Path(out_dir)
    seeds = iter(range(10_000, 10_000_000))
    rates = {kind: {n: [] for n in workers} for kind in ("dask", "pool")}
    load = []

    def specs(n):
        return [cosim_spec(study_scenario("antiphase", duration, seed=next(seeds))) for _ in range(n)]

    def on_dask(client, n, where):
        done = execute(specs(n), where, client, fmu_dir, label="throughput", progress=progress)
        if done.failures:
            raise RuntimeError(f"throughput run failed: {brief(done.failures[0]['error'])}")
        return done.wall_s

    def on_pool(pool, n, where):
        start = time.perf_counter()
        batch = specs(n)
        records = list(pool.map(attempt, [cosim_run] * n, batch, [str(fmu_dir)] * n, [str(where)] * n, [None] * n))
        failed = [r for r in records if r["status"] != OK]
        if failed:
            raise RuntimeError(f"throughput run failed: {brief(failed[0]['error'])}")
        return time.perf_counter() - start

    with ExitStack() as stack:
        stores = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="study_throughput_")))
        runners = {("dask", n): (on_dask, stack.enter_context(dask_client(workers=n))) for n in workers}
        with _environ(dask.config.get("distributed.nanny.pre-spawn-environ")):  # the pools' workers spawn here
            for n in workers:
                pool = stack.enter_context(ProcessPoolExecutor(n, mp_context=get_context("spawn")))
                runners["pool", n] = (on_pool, pool)
            for (kind, n), (run_batch, target) in runners.items():
                run_batch(target, n, stores / f"{kind}{n}" / "warmup")
        for r in range(repeats):
            for (kind, n), (run_batch, target) in runners.items():
                rates[kind][n].append(runs / run_batch(target, runs, stores / f"{kind}{n}" / f"r{r}"))
            load.append(os.getloadavg()[0])
    first, last = workers[0], workers[-1]
    result = {"runs": runs, "repeats": repeats, "duration_s": duration, "cpu_count": os.cpu_count(),
              "load_average_1min": load}
    for kind, by_size in rates.items():
        medians = {n: float(np.median(r)) for n, r in by_size.items()}
        result[kind] = {"workers": {n: {"runs_per_s": r, "median_runs_per_s": medians[n]} for n, r in by_size.items()},
                        "speedup": medians[last] / medians[first],
                        "paired_speedups": [b / a for a, b in zip(by_size[first], by_size[last])]}
    write_json(out / "throughput.json", result)
    return result


def throughput_markdown(result: dict) -> str:
    """The "Studies on Dask" section of docs/performance.md for a `throughput` result."""
    sizes = list(result["dask"]["workers"])
    labels = {"dask": "Dask `LocalCluster`", "pool": "process pool (no Dask)"}
    rows = [f"| {label} | {n} | {r['median_runs_per_s']:.3f} | {', '.join(f'{x:.3f}' for x in r['runs_per_s'])} |"
            for kind, label in labels.items() for n, r in result[kind]["workers"].items()]

    def speedup(kind):
        r = result[kind]
        return (f"**{r['speedup']:.2f}x** (within each repeat: "
                f"{', '.join(f'{x:.2f}' for x in r['paired_speedups'])})")

    return "\n".join([
        "## Studies on Dask", "",
        f"`python -m harness.studies throughput` ({result['cpu_count']} cores): batches of {result['runs']} passive "
        f"road + plant co-simulations of {result['duration_s']:g} s (a damping-study run) on `LocalCluster`s of "
        "single-threaded worker processes, each run a task that loads the FMUs in its worker and whose "
        "record the client stores; between them the same batches on plain `concurrent.futures` process "
        "pools (same worker environment, no Dask, no store), the machine's own scaling. After one "
        f"warm-up run per worker, {result['repeats']} repeats, the sizes alternating within each repeat; "
        "medians reported. The scheduler, the progress bar and the store writes run in the client process "
        "on the same cores.", "",
        "| executor | workers | median runs/s | runs/s of the repeats |", "|---|---|---|---|", *rows, "",
        f"Speed-up {sizes[-1]} over {sizes[0]} worker: Dask {speedup('dask')}; process pool {speedup('pool')}. "
        f"1-min load average after each repeat: {', '.join(f'{x:.1f}' for x in result['load_average_1min'])} "
        f"(the throughput runs themselves account for up to {sizes[-1]}).", ""])


def update_section(path: Path, text: str, heading: str = "## Studies on Dask") -> None:
    """Put ``text`` (starting with ``heading``) into the markdown file ``path`` in place of
    its section under that heading, or append it; the rest of the file is left as it is."""
    path = Path(path)
    old = path.read_text() if path.exists() else "# Performance\n"
    lines = old.splitlines(keepends=True)
    start = next((i for i, line in enumerate(lines) if line.rstrip() == heading), None)
    if start is None:
        new = old.rstrip("\n") + "\n\n" + text
    else:
        end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
        new = "".join(lines[:start]) + text + ("\n" if end < len(lines) else "") + "".join(lines[end:])
    write_atomic(path, new)
