"""A study end to end (`run_study`), and what the studies' reports share.

Each study is a frozen dataclass (its parameters; ``quick()`` gives a small version)
with ``runs()``, the full parameter sets of its co-simulations, and ``report()``, which
turns their records into numbers, figures and a summary. `run_study` runs the missing
runs (`harness.studies.execute.execute`), then the report, and keeps ``study.json`` and
``summary.md`` up to date all along.
"""
from __future__ import annotations

import time
from dataclasses import asdict

import numpy as np
from matplotlib.figure import Figure      # no pyplot: PNGs through Agg, no display, no global state

from harness.engine.files import finite_or_none, output_dir, write_atomic, write_json
from harness.studies.execute import Execution, brief, execute


def json_floats(values):
    """Nested lists of floats with None for NaN (JSON has no NaN)."""
    return np.where(np.isfinite(values), values, None).tolist()


def figure(rows: int, cols: int, figsize, sharex: bool = False) -> tuple[Figure, np.ndarray]:
    """A figure (saved with ``fig.savefig``) and its axes as a flat array."""
    fig = Figure(figsize=figsize, layout="tight")
    return fig, fig.subplots(rows, cols, squeeze=False, sharex=sharex).ravel()


def run_study(study, out_dir, client, fmu_dir, *, quick: bool = False, retry_failed: bool = False,
              progress: bool = True) -> dict:
    """Run a study: its missing runs on Dask, then ``study.json``, figures and ``summary.md``.

    ``study.json`` and ``summary.md`` are rewritten (atomically) once the stored records
    are read and after every finished run, marked ``"complete": false``, with the counts
    so far and no results: a study killed midway leaves files that describe the runs
    done. At the end they get the results and ``"complete": true``. A non-finite value
    in the results (a failed run's) is written as ``null``.

    Parameters
    ----------
    study : FrequencyResponse, Damping, Kw2 or Comparison
    out_dir : str or Path
        The study directory (resumed if it holds records).
    client : distributed.Client or None
        None for a study without runs (frequency-response).
    fmu_dir : str or Path
    quick : bool
        Recorded in ``study.json``: the study is a ``quick()`` one.
    retry_failed, progress : bool
        As for `execute`.

    Returns
    -------
    dict
        The content of ``study.json``: study, quick, complete, parameters, run counts
        (total, done, ok, failed, reused, executed), timing (``execute_s`` of this
        invocation, ``runs_elapsed_s`` summed over all records), results and failures
        (spec, error type and message).

    Raises
    ------
    OutputError
        If ``out_dir`` is not a writable directory (before any run).
    """
    out = output_dir(out_dir)
    start = time.perf_counter()
    specs = study.runs()

    def write(runs: Execution, results=None, summary: str | None = None) -> dict:
        failures = runs.failures
        done = len(runs.records)
        complete = summary is not None
        doc = {"study": study.name, "quick": quick, "complete": complete, "parameters": asdict(study),
               "runs": {"total": runs.planned, "done": done, "ok": done - len(failures), "failed": len(failures),
                        "reused": runs.reused, "executed": runs.executed},
               "timing": {"execute_s": runs.wall_s, "total_s": time.perf_counter() - start,
                          "runs_elapsed_s": sum(r.get("elapsed_s", 0.0) for r in runs.records.values())},
               "results": finite_or_none(results), "failures": failures}
        write_json(out / "study.json", doc)
        failed = [f"- `{f['key'][:12]}`: {brief(f['error'])}" for f in failures]
        counts = (f"{done} of {runs.planned} runs done: {doc['runs']['ok']} ok, {len(failures)} failed "
                  f"({runs.reused} reused from {out / 'runs'}, {runs.executed} executed in {runs.wall_s:.1f} s).")
        body = [summary] if complete else [
            "**Incomplete**: the study is running or was interrupted; run the same command again to "
            "finish it (the finished runs are reused)."]
        write_atomic(out / "summary.md", "\n".join([
            f"# Study {study.name}{' (quick)' if quick else ''}{'' if complete else ' (incomplete)'}", "",
            counts, "", *body, *(["", "## Failed runs", "", *failed] if failed else [])]) + "\n")
        return doc

    runs = execute(specs, out, client, fmu_dir, retry_failed=retry_failed, label=study.name,
                   progress=progress, on_record=write) if specs else Execution()
    results, summary = study.report(runs, out)
    return write(runs, results, summary)
