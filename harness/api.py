"""The harness from Python: the few names a notebook or a script needs.

A thin layer over the command line's own code: `load_scenario` reads a scenario as ``run``
does (`harness.definition.scenario.Scenario`), `run` co-simulates it
(`harness.runner.run`), `reference` runs the monolithic loop (`harness.runner.reference`),
`load_run` reads a run's output folder back, `run_study` runs a study
(`harness.studies`) and `plot` draws a run's signals (`harness.plot`, ``harness plot``).
Errors are the command line's: a `ConfigError` names the source, the key and the allowed
values.

    from harness import api
    r = api.run(design="hinf_susp", duration=5, road={"phase": "antiphase"})
    r.metrics["az_wk_rms"], r["plant.a_z"].max(), r.to_dataframe()

docs/cosimulation.md, "Python API", has the examples (tests/test_api.py runs each).
"""
from __future__ import annotations

import copy
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness import runner
from harness.definition.config import ConfigError
from harness.definition.metrics import COMPUTED, TIRE_SIGNALS, finite_metrics, tension_warning
from harness.definition.scenario import Scenario
from harness.engine.files import output_dir
from harness.engine.results import Result
from harness.paths import DEFAULT_FMUS
from harness.structure import scenario_file

__all__ = ["ConfigError", "Run", "Scenario", "load_run", "load_scenario", "plot", "reference", "run", "run_study"]

log = logging.getLogger(__name__)
#: The signals `plot` draws by default: those of the ride metrics (the CoG's a_z, a_y and
#: the roll phi), not the tire heights the road-holding metrics are computed from.
PLOT_SIGNALS = tuple(dict.fromkeys(s for m in COMPUTED if m.signals != TIRE_SIGNALS for s in m.signals))
#: The file `plot` writes in the run's folder unless told another.
PLOT_FILE = "signals.png"
#: What `Run.to_dataframe` says when pandas is missing (it is no dependency of the project).
PANDAS_MISSING = ("Run.to_dataframe needs pandas, which semiactive-suspension does not install: "
                  "pip install pandas (or use Run.time and Run.signals, numpy arrays)")


def _dotted(keys: dict, prefix: str = "") -> dict:
    """Keyword arguments as the dotted scenario keys of ``run --set``: a dict value is a
    table (``road={"phase": "antiphase"}`` -> ``road.phase``)."""
    out = {}
    for key, value in keys.items():
        if isinstance(value, dict):
            out.update(_dotted(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def load_scenario(source=None, **keys) -> Scenario:
    """A scenario, checked as ``harness run`` checks it.

    Parameters
    ----------
    source : None, dict, str, Path or Scenario
        None: the built-in defaults; a dict: a scenario's content, as its TOML file would
        hold it (``{"design": "hinf_susp", "road": {"phase": "antiphase"}}``); a str or
        Path: a scenario file (TOML); a `Scenario`: taken as it is.
    **keys
        Scenario keys set over ``source``, as ``--set`` does: ``duration=5``,
        ``plant={"K_f": 30000}`` (a dict is a table: ``plant.K_f``), ``system="my.toml"``.

    Returns
    -------
    Scenario

    Raises
    ------
    ConfigError
        Naming the source, the key and what is allowed.
    TypeError
        If ``source`` is none of the above.
    """
    if source is None:
        found = Scenario.from_data({}, "defaults", scenario_file)
    elif isinstance(source, Scenario):
        found = source
    elif isinstance(source, dict):
        found = Scenario.from_data(copy.deepcopy(source), "dict", scenario_file)
    elif isinstance(source, (str, Path)):
        found = Scenario.load(source, scenario_file)
    else:
        raise TypeError(f"scenario: {type(source).__name__} is not allowed; allowed: None (the defaults), "
                        "a dict, a TOML file's path (str or Path) or a Scenario")
    overrides = _dotted(keys)
    return found.with_overrides(overrides) if overrides else found


def _column(names, name: str, where: str) -> str:
    """The recorded name ``name`` means: itself, or the one ``component.name`` recorded."""
    if name in names:
        return name
    matches = [n for n in names if n.rpartition(".")[2] == name]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise KeyError(f"{where}: {name!r} is recorded by several components ({', '.join(matches)}); "
                       "give one of them")
    raise KeyError(f"{where}: {name!r} was not recorded; recorded: {', '.join(names)}")


@dataclass(frozen=True, eq=False)
class Run:
    """One run's time series and metrics (`run`, `reference`, `load_run`).

    Attributes
    ----------
    time : ndarray, shape (n,)
        s, the communication points (of the CSV's rows for `load_run`).
    signals : dict of str to ndarray
        Every recorded variable by qualified name ``component.variable``, each of shape (n,).
    metrics : dict
        The computed metrics and the run's facts (`harness.definition.metrics.CATALOGUE`,
        docs/cosimulation.md's table); the whole ``metrics.json`` where it was written
        (`run` with ``out``, `load_run`).
    scenario : Scenario or None
        The scenario that ran; None for `load_run` (read ``directory/scenario.toml``).
    directory : Path or None
        The output folder, if the run has one.
    """

    time: np.ndarray
    signals: dict
    metrics: dict
    scenario: Scenario | None = None
    directory: Path | None = None
    #: What names the run's series in an error: its CSV, or "run".
    where: str = field(default="run", repr=False)

    @classmethod
    def of(cls, result: Result, metrics: dict, scenario: Scenario, directory=None) -> "Run":
        """The run of an engine `Result` (its columns as ``signals``)."""
        return cls(result.time, {n: result.values[:, i] for i, n in enumerate(result.names)}, metrics, scenario,
                   None if directory is None else Path(directory))

    @property
    def names(self) -> tuple[str, ...]:
        """The recorded variables, in the order of the columns."""
        return tuple(self.signals)

    def __getitem__(self, name: str) -> np.ndarray:
        """The series of ``name``: ``"plant.a_z"``, or ``"a_z"`` if one component records it.

        Raises
        ------
        KeyError
            Naming the variables recorded (or, for a bare name, the components recording it).
        """
        return self.signals[_column(self.signals, name, self.where)]

    def to_dataframe(self):
        """The series as a pandas DataFrame, a column per variable, indexed by ``time``.

        Raises
        ------
        ImportError
            If pandas is not installed (it is no dependency), saying how to install it.
        """
        try:
            import pandas
        except ImportError:
            raise ImportError(PANDAS_MISSING) from None
        return pandas.DataFrame(self.signals, index=pandas.Index(self.time, name="time"))


def run(scenario=None, *, fmus=DEFAULT_FMUS, out=None, progress: bool = False, **keys) -> Run:
    """Co-simulate a scenario, as ``harness run`` does.

    Parameters
    ----------
    scenario : None, dict, str, Path or Scenario
        As `load_scenario`'s ``source`` (the defaults if None).
    fmus : str or Path
        The folder of the project's FMUs (``--fmus``), relative to the current folder.
    out : str or Path, optional
        An output folder: ``scenario.toml``, ``timeseries.csv`` and ``metrics.json`` are
        written there as by ``harness run --out`` (`harness.runner.write_outputs`).
    progress : bool
        A progress bar on the console.
    **keys
        Scenario keys, as `load_scenario`'s.

    Returns
    -------
    Run
        Every variable recorded (a run without ``[record] variables`` records them all,
        its CSV holds the default ones), the metrics.

    Raises
    ------
    ConfigError
        A key or a start value refused, naming the source, the key and what is allowed.
    FileNotFoundError
        An FMU missing, naming it and where it was looked for.
    NonFiniteError
        NaN or infinite results, naming the signal and the time.
    """
    chosen = load_scenario(scenario, **keys)
    if out is not None:
        output_dir(out)                 # a wrong folder fails now, not after the simulation
    result = runner.run(chosen, Path(fmus), progress=progress)
    if out is not None:
        return Run.of(result, runner.write_outputs(result, chosen, out, Path(fmus)), chosen, out)
    values = finite_metrics(result, chosen.plant_params())
    warning = tension_warning(values, chosen.plant_params().tire_liftoff)
    if warning:
        log.warning("%s", warning)
    return Run.of(result, values, chosen)


def reference(scenario=None, *, fmus=DEFAULT_FMUS, **keys) -> Run:
    """The scenario run by the monolithic loop (`harness.runner.reference`): no FMI, the
    same numbers as `run` to the last bit, from the start values and designs of the
    FMUs in ``fmus`` (``scenario`` and ``keys`` as `run`'s), coupled in the order of the
    scenario's ``scheme`` (``scheme="jacobi"``), else its system's.

    Raises
    ------
    ConfigError, ValueError, FileNotFoundError
        As `harness.runner.reference`.
    """
    chosen = load_scenario(scenario, **keys)
    # The coupling order to reproduce: the scenario's scheme, else its system's.
    result = runner.reference(chosen, Path(fmus), chosen.scheme or chosen.loaded_system.scheme)
    return Run.of(result, finite_metrics(result, chosen.plant_params()), chosen)


def load_run(directory) -> Run:
    """A run's output folder (``harness run --out DIR``, `run` with ``out``) read back: its
    ``timeseries.csv`` (every ``record.every``-th row) and ``metrics.json``.

    Raises
    ------
    FileNotFoundError
        If the folder or a file of it is missing, naming it.
    ValueError
        If ``timeseries.csv`` is not a run's CSV (no ``time`` column first), naming it.
    """
    from fmpy.util import read_csv

    directory = Path(directory)
    csv, metrics = directory / "timeseries.csv", directory / "metrics.json"
    for path in (csv, metrics):
        if not path.is_file():
            raise FileNotFoundError(f"{path}: not found; a run's output folder (harness run --out DIR) holds "
                                    "timeseries.csv, metrics.json and scenario.toml")
    data = np.atleast_1d(read_csv(str(csv)))
    names = data.dtype.names or ()
    if not names or names[0] != "time":
        raise ValueError(f"{csv}: not a run's CSV: its first column is {names[:1] or 'missing'}, not 'time'")
    return Run(np.asarray(data["time"], dtype=float), {n: np.asarray(data[n], dtype=float) for n in names[1:]},
               json.loads(metrics.read_text(encoding="utf-8")), None, directory, str(csv))


def plot(source, signals=(), out=None) -> Path:
    """Draw a run's signals to a PNG (``harness plot RUN_DIR [SIGNAL ...] [--out FILE]``):
    each one's time history and its PSD (`harness.plot.draw`).

    Parameters
    ----------
    source : Run, str or Path
        A run, or a run's output folder (`load_run`).
    signals : sequence of str
        Recorded variables, ``"plant.a_z"`` or ``"a_z"`` (default: `PLOT_SIGNALS`).
    out : str or Path, optional
        The PNG (default: `PLOT_FILE` in the run's folder).

    Returns
    -------
    Path
        The PNG written.

    Raises
    ------
    KeyError
        A signal not recorded, naming the CSV (or "run"), the signal and the recorded ones.
    ValueError
        If ``out`` is not given for a run without an output folder.
    """
    from harness.plot import draw

    run_ = source if isinstance(source, Run) else load_run(source)
    if out is None:
        if run_.directory is None:
            raise ValueError("plot: a run without an output folder needs out=FILE.png")
        out = run_.directory / PLOT_FILE
    chosen = [_column(run_.signals, name, run_.where) for name in (signals or PLOT_SIGNALS)]
    title = run_.where if run_.directory is None else str(run_.directory)
    return draw(run_.time, {name: run_.signals[name] for name in chosen}, out, title)


def run_study(name: str, out, *, quick: bool = False, workers: int | None = None, fmus=DEFAULT_FMUS,
              scheduler: str | None = None, scenario=None, retry_failed: bool = False,
              progress: bool = False, **keys) -> dict:
    """Run a study as ``harness study NAME --out OUT`` does (resumable: the runs stored in
    ``out`` are not done again) and return its ``study.json``.

    A study with co-simulations starts a local Dask cluster of worker processes; in a
    script, call it under ``if __name__ == "__main__":`` (Dask's processes import the
    script's main module).

    Parameters
    ----------
    name : str
        One of `harness.studies.STUDIES` (``damping``, ``kw2``, ``robustness``, ...).
    out : str or Path
        The study folder: ``study.json``, ``summary.md``, the figures, ``runs/``.
    quick : bool
        The small version (``--quick``).
    workers : int, optional
        Worker processes of the local cluster (default: one per core).
    fmus : str or Path
        The FMU folder (``--fmus``), relative to the current folder.
    scheduler : str, optional
        A Dask scheduler's address instead of a local cluster.
    scenario : str or Path, optional
        A scenario file whose keys every run takes (``--scenario``).
    retry_failed, progress : bool
        ``--retry-failed``; a progress bar.
    **keys
        Scenario keys set in every run, as `load_scenario`'s (``--set``).

    Returns
    -------
    dict
        The study's ``study.json``: ``runs`` (``ok``, ``failed``), its results.

    Raises
    ------
    ValueError
        An unknown study, or what the command line refuses (a key the study sweeps, an
        FMU missing), with its message.
    RuntimeError
        If a fault of the Dask cluster stopped the study (logged with how to resume it).
    """
    import argparse

    from harness import studies
    from harness.definition.config import toml_text

    if name not in studies.STUDIES:
        raise ValueError(f"run_study: {name!r} is not a study; allowed: {', '.join(studies.STUDIES)}")
    out, fmus = Path.cwd() / Path(out), Path(fmus) if scheduler else Path.cwd() / Path(fmus)
    argv = [name, "--out", str(out), "--fmus", str(fmus)] + ["--quick"] * quick + ["--retry-failed"] * retry_failed
    argv += ["--no-progress"] * (not progress)
    for flag, value in (("--workers", workers), ("--scheduler", scheduler), ("--scenario", scenario)):
        if value is not None:
            argv += [flag, str(value)]
    for key, value in _dotted(keys).items():     # as --set KEY=VALUE: the value as TOML
        argv += ["--set", f"{key}={toml_text({'v': value}).partition('=')[2].strip()}"]
    parser = argparse.ArgumentParser(prog="harness.api.run_study")
    studies.add_arguments(parser)
    try:
        studies.run(parser.parse_args(argv))
    except SystemExit as e:
        if isinstance(e.code, str):
            raise ValueError(e.code) from None
        raise RuntimeError(f"study {name} stopped (exit status {e.code}): see the error logged above") from None
    return json.loads((out / "study.json").read_text(encoding="utf-8"))
