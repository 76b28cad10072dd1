"""A study end to end (`run_study`), and what the studies' reports share.

Each study is a frozen dataclass (its parameters; ``quick()`` gives a small version)
with ``runs()``, the full parameter sets of its co-simulations, and ``report()``, which
turns their records into numbers, figures and a summary. `run_study` runs the missing
runs (`harness.studies.execute.execute`), then the report, and keeps ``study.json`` and
``summary.md`` up to date all along.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, fields, replace
from typing import Callable

import numpy as np
from matplotlib.figure import Figure  # no pyplot: PNGs through Agg, no display, no global state

from harness.definition.config import ConfigError, toml_text
from harness.definition.scenario import Scenario
from harness.engine.files import finite_or_none, output_dir, write_atomic, write_json
from harness.structure import scenario_file
from harness.studies.execute import Execution, brief, execute
from harness.studies.faults import ClusterFault
from harness.studies.store import run_key

#: The file of a study directory that records the study's inputs (`run_study`).
INPUTS_FILE = "study.toml"


def json_floats(values):
    """Nested lists of floats with None for NaN (JSON has no NaN)."""
    return np.where(np.isfinite(values), values, None).tolist()


def figure(rows: int, cols: int, figsize, sharex: bool = False) -> tuple[Figure, np.ndarray]:
    """A figure (saved with ``fig.savefig``) and its axes as a flat array."""
    fig = Figure(figsize=figsize, layout="tight")
    return fig, fig.subplots(rows, cols, squeeze=False, sharex=sharex).ravel()


def _leaves(data: dict, prefix: str = ""):
    """(dotted key, value) of every non-table value of a scenario's data."""
    for key, value in data.items():
        if isinstance(value, dict):
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield prefix + key, value


def scenario_overrides(data: dict) -> dict:
    """A scenario file's content as dotted keys (``{"plant.K_f": 30000.0, ...}``)."""
    return dict(_leaves(data))


def swept_keys(specs) -> list[str]:
    """The scenario keys whose values differ between the co-simulations of ``specs``."""
    seen: dict[str, set] = {}
    scenarios = [spec["scenario"] for spec in specs if spec.get("kind") == "cosim"]
    for data in scenarios:
        for key, value in _leaves(data):
            seen.setdefault(key, set()).add(repr(value))
    return sorted(key for key, values in seen.items()
                  if len(values) > 1 or sum(1 for d in scenarios if key in dict(_leaves(d))) < len(scenarios))


#: The studies whose runs are co-simulations, in which --set and --scenario set keys.
COSIMULATING = "damping, kw2, baselines, robustness, ablation"
#: What a study needs of a system (``--system``, the scenario key ``system``), by the study's
#: ``system_need`` (`harness.design_report.system_problem` checks it).
NEEDS = {
    "passive": "a system with components road and plant whose dampers nothing commands but the project's "
               "controller (then passive): the study varies the passive damping C_f, C_r",
    "controller": "a system with components road and plant whose dampers the project's component controller "
                  "(HinfController.fmu) alone commands: the study runs the project's designs in it",
}


def with_designs(study, designs):
    """``study`` running only ``designs`` of its own (``--designs``): a study with a
    ``designs`` parameter (robustness), each name one of them, and every design it grades
    (its ``graded_designs``) kept; the study's order.

    Raises
    ------
    ConfigError
        Naming the first name refused, or the study, and what is allowed.
    """
    given = ",".join(designs)
    if "designs" not in {f.name for f in fields(study)}:
        raise ConfigError("--designs", given, f"study {study.name} runs the designs it is about, not a choice",
                          "--designs on compare and study robustness")
    for name in designs:
        if name not in study.designs:
            raise ConfigError("--designs", name, f"not a design of study {study.name}",
                              f"some of {', '.join(study.designs)}")
    for name in getattr(study, "graded_designs", ()):
        if name not in designs:
            raise ConfigError("--designs", given, f"study {study.name} grades the paper's claims on {name}",
                              f"designs that include {', '.join(study.graded_designs)}")
    return replace(study, designs=tuple(d for d in study.designs if d in designs))


def ran_scenario(runs: Execution, specs) -> dict:
    """The scenario the first co-simulation of ``specs`` ran, from its record: the study's
    own keys with those ``--system``, ``--scenario`` and ``--set`` gave it, for a summary to
    state the road and speed that ran."""
    return runs.get(next(spec for spec in specs if spec.get("kind") == "cosim"))["spec"]["scenario"]


def check_system(study, specs, overrides: dict) -> None:
    """Refuse a system (``overrides["system"]``) that lacks what ``study`` needs (its
    ``system_need``, `NEEDS`), in one line: the system, the key, what is missing, what is allowed.

    Raises
    ------
    ConfigError
    """
    from harness.design_report import system_problem

    need = getattr(study, "system_need", None)
    spec = next(spec for spec in specs if spec.get("kind") == "cosim")
    scenario = Scenario.from_data(spec["scenario"], f"study {study.name} run",
                                  scenario_file).with_overrides(overrides)
    problem = system_problem(scenario, need)
    if problem is not None:
        raise ConfigError(str(overrides["system"]), "system", f"study {study.name} cannot run on it: {problem}",
                          NEEDS[need])


def overriding(study, specs, overrides: dict) -> Callable[[dict], dict]:
    """The function that gives a spec of ``study`` with ``overrides`` (dotted scenario
    keys, as ``run --set``) set in its scenario (a co-simulation's; other specs unchanged).

    Raises
    ------
    ConfigError
        If the study runs no co-simulation, or sweeps a key of ``overrides`` (naming it),
        or a value is not allowed (as ``run --set``).
    """
    if not overrides:
        return lambda spec: spec
    if not any(spec.get("kind") == "cosim" for spec in specs):
        key = "system" if "system" in overrides else next(iter(overrides))
        how = ("its run is the harness's comparison: python -m harness compare --system FILE --set KEY=VALUE"
               if any(spec.get("kind") == "compare" for spec in specs) else
               "it runs no co-simulation: it computes the linear model or the project's designs")
        raise ConfigError("command line", key, f"study {study.name} has no scenario to set it in ({how})",
                          f"--system, --set and --scenario in a study that co-simulates ({COSIMULATING})")
    swept = [key for key in swept_keys(specs) if key != "system"]     # --system sets every run's
    for key in overrides:
        if key == "system":
            continue
        if key in swept or any(s.startswith(key + ".") for s in swept):
            raise ConfigError("command line", key, f"study {study.name} sets it itself in its runs",
                              f"a scenario key the study does not sweep (it sweeps {', '.join(swept)})")

    def apply(spec: dict) -> dict:
        if spec.get("kind") != "cosim":
            return spec
        scenario = Scenario.from_data(spec["scenario"], f"study {study.name} run",
                                      scenario_file).with_overrides(overrides)
        # A system file by its absolute path (as the scenario reads it): the run's key and its
        # workers' reading of it do not depend on the folder the study was started in.
        system = {"system": scenario.system} if "system" in overrides else {}
        return {**spec, "scenario": {**scenario.data, **system}}

    if "system" in overrides:
        check_system(study, specs, overrides)
    for spec in specs:                  # the errors now, before any run
        apply(spec)
    return apply


@dataclass
class _Overridden(Execution):
    """An `Execution` whose lookups take the study's own specs (`overriding` gives the runs')."""

    apply: Callable[[dict], dict] = lambda spec: spec

    def get(self, spec: dict) -> dict:
        return self.records[run_key(self.apply(spec))]


def study_inputs(study, quick: bool, overrides: dict, scenario=None) -> str:
    """``study.toml``: the study, its parameters, the scenario file and the overrides of its runs."""
    doc = {"study": {"name": study.name, "quick": quick, "parameters": asdict(study)}}
    if scenario is not None:
        doc["scenario"] = str(scenario)
    doc["overrides"] = dict(overrides)
    return ("# The inputs of this study: its parameters, and the scenario keys set in each of its runs\n"
            "# (python -m harness study NAME --scenario FILE --set KEY=VALUE).\n" + toml_text(doc))


def scenario_note(overrides: dict) -> list[str]:
    """summary.md's statement of the keys set in every run (none: the study's own scenario)."""
    if not overrides:
        return []
    keys = "; ".join(f"`{k}` = {v}" for k, v in overrides.items())
    return [f"**Not the study's paper scenario**: every co-simulation ran with {keys} (--system, --scenario, "
            "--set; study.toml). The numbers below are of these runs: where the text names a paper figure or "
            "value, that is the paper's scenario, not this one.", ""]


def write_progress(study, out, quick: bool, total_s: float, runs: Execution, results=None,
                   summary: str | None = None, fault: str | None = None, overrides: dict | None = None) -> dict:
    """Write ``study.json`` and ``summary.md`` of `run_study` (atomically); returns the former's content.

    ``overrides``: the keys set in every run, stated at the top of ``summary.md`` (`scenario_note`).

    Without ``summary`` the study is incomplete: the counts of the runs done, no
    results, and why (``fault``, a `ClusterFault`'s, or running / interrupted).
    """
    failures = runs.failures
    done = len(runs.records)
    complete = summary is not None
    doc = {"study": study.name, "quick": quick, "complete": complete, "fault": fault, "parameters": asdict(study),
           "runs": {"total": runs.planned, "done": done, "ok": done - len(failures), "failed": len(failures),
                    "reused": runs.reused, "executed": runs.executed},
           "timing": {"execute_s": runs.wall_s, "total_s": total_s,
                      "runs_elapsed_s": sum(r.get("elapsed_s", 0.0) for r in runs.records.values())},
           "results": finite_or_none(results), "failures": failures}
    write_json(out / "study.json", doc)
    failed = [f"- `{f['key'][:12]}`: {brief(f['error'])}" for f in failures]
    counts = (f"{done} of {runs.planned} runs done: {doc['runs']['ok']} ok, {len(failures)} failed "
              f"({runs.reused} reused from {out / 'runs'}, {runs.executed} executed in {runs.wall_s:.1f} s).")
    body = [summary] if complete else [
        f"**Incomplete**: stopped by a fault of the Dask cluster, not of the runs: {fault}. The "
        f"{runs.planned - done} runs not done are not recorded; run the same command again to finish "
        "the study (the finished runs are reused). Nothing is graded before every run is done."
        if fault else
        "**Incomplete**: the study is running or was interrupted; run the same command again to "
        "finish it (the finished runs are reused). Nothing is graded before every run is done."]
    write_atomic(out / "summary.md", "\n".join([
        f"# Study {study.name}{' (quick)' if quick else ''}{'' if complete else ' (incomplete)'}", "",
        *scenario_note(overrides or {}), counts, "", *body,
        *(["", "## Failed runs", "", *failed] if failed else [])]) + "\n")
    return doc


def run_study(study, out_dir, client, fmu_dir, *, quick: bool = False, retry_failed: bool = False,
              progress: bool = True, overrides: dict | None = None, scenario=None) -> dict:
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
    overrides : dict, optional
        Scenario keys (dotted, as ``run --set``) set in every co-simulation (`overriding`);
        with ``scenario``, the file they came from, they are recorded in ``study.toml``
        (written first, atomically).

    Returns
    -------
    dict
        The content of ``study.json``: study, quick, complete, fault (None), parameters, run counts
        (total, done, ok, failed, reused, executed), timing (``execute_s`` of this
        invocation, ``runs_elapsed_s`` summed over all records), results and failures
        (spec, error type and message).

    Raises
    ------
    OutputError
        If ``out_dir`` is not a writable directory (before any run).
    ClusterFault
        If the cluster, not a run, stopped the study (`harness.studies.faults`):
        ``study.json`` (its ``fault`` the fault) and ``summary.md`` are left incomplete,
        with the counts of the runs done and no results; the same call resumes it.
    """
    out = output_dir(out_dir)
    start = time.perf_counter()
    overrides = dict(overrides or {})
    specs = study.runs()
    apply = overriding(study, specs, overrides)
    specs = [apply(spec) for spec in specs]
    write_atomic(out / INPUTS_FILE, study_inputs(study, quick, overrides, scenario))

    def write(runs: Execution, results=None, summary: str | None = None, fault: str | None = None) -> dict:
        return write_progress(study, out, quick, time.perf_counter() - start, runs, results, summary, fault,
                              overrides)

    try:
        runs = execute(specs, out, client, fmu_dir, retry_failed=retry_failed, label=study.name,
                       progress=progress, on_record=write) if specs else Execution()
    except ClusterFault as fault:       # no report from a part of the runs: it would grade what it lacks
        write(fault.execution, fault=fault.what)
        raise
    runs = _Overridden(**{f.name: getattr(runs, f.name) for f in fields(Execution)}, apply=apply)
    results, summary = study.report(runs, out)
    return write(runs, results, summary)
