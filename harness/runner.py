"""Running a scenario: the co-simulation, its monolithic reference, and the run's files."""
from __future__ import annotations

import contextlib
import json
import logging
import math
import signal
import tempfile
import threading
import time as clock
import tomllib
import zipfile
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np

from harness import structure
from harness.definition.config import ConfigError, toml_text
from harness.definition.mapping import PAPER_FMUS, bound
from harness.definition.metrics import METRIC_SIGNALS, finite_metrics, tension_warning
from harness.definition.scenario import Scenario
from harness.definition.systems import load_system
from harness.engine.csv_stream import CsvStream
from harness.engine.csv_stream import available as csv_stream_available
from harness.engine.files import output_dir, write_atomic
from harness.engine.fmu import StartValueError, read_description
from harness.engine.master import simulate, step_count
from harness.engine.results import Result, write_csv
from harness.engine.system import System, split
from harness.structure import is_structure_file

log = logging.getLogger(__name__)
CONTROLLER_FMU = PAPER_FMUS["controller"]
#: Bytes the recording of one run may take: (steps + 1) x recorder columns x 8. The
#: master's recorder holds a row of its bus (connected and recorded outputs) per step
#: and the run's result a copy of the recorded columns; a longer run is refused before
#: it starts instead of ending in a MemoryError (docs/cosimulation.md, bounds).
RECORDING_BUDGET = 2 * 1024 ** 3


def resolve_system(scenario: Scenario, fmu_dir) -> System:
    """The scenario's system; the passive design runs on road + plant while the controller
    FMU has not been built (the plant then holds the passive commands, the same loop)."""
    system = scenario.loaded_system
    missing = [c for c in system.components if not c.path(fmu_dir).is_file()]
    if scenario.design == "passive" and [c.fmu for c in missing] == [CONTROLLER_FMU]:
        log.warning("%s not in %s: running the passive design on system road_plant",
                    CONTROLLER_FMU, fmu_dir)
        return load_system("road_plant")
    return system


def _record(scenario: Scenario):
    """What the master records: everything for ``"all"`` and for the default recording (the
    result then has every variable, its output files `DEFAULT_RECORD`), else the scenario's
    variables and the metrics' signals."""
    if scenario.record == "all" or scenario.record_default:
        return "all"
    return tuple(dict.fromkeys((*scenario.record, *METRIC_SIGNALS)))


def _recorder_columns(scenario: Scenario, system: System, directory) -> int:
    """Columns the master records per step for the scenario: its bus (at most every
    connection's source and every recorded variable) plus the result's copy of the
    recorded ones. ``record = "all"`` counts the Real inputs and outputs of the FMUs
    found in ``directory`` (a missing one fails later, naming itself)."""
    record = _record(scenario)
    if record == "all":
        recorded = 0
        for c in system.components:
            path = c.path(directory)
            if path.is_file():
                recorded += sum(1 for v in read_description(path, c.name).modelVariables
                                if v.causality in ("input", "output") and v.type == "Real")
        return 2 * recorded
    sources = {c.source for c in system.connections}
    return len(sources | set(record)) + len(record)


def check_recording(scenario: Scenario, columns: int, budget: int = RECORDING_BUDGET) -> None:
    """Refuse a scenario whose recording of ``columns`` doubles per step exceeds ``budget`` bytes.

    Raises
    ------
    ConfigError
        For key ``duration``, naming the steps, the size and the longest allowed duration.
    """
    ratio = scenario.duration / scenario.step
    steps_allowed = budget // (8 * max(columns, 1)) - 1
    if math.isfinite(ratio) and (round(ratio) + 1) * columns * 8 <= budget:
        return
    size = f"{(ratio + 1) * columns * 8 / 1024 ** 3:.3g} GiB" if math.isfinite(ratio) else "unbounded"
    raise ConfigError(scenario.source, "duration",
                      f"{scenario.duration:g} s is {ratio:.3g} steps of {scenario.step:g} s; recording "
                      f"{columns} columns of them takes {size}",
                      f"at most {steps_allowed} steps: duration <= {steps_allowed * scenario.step:g} s at "
                      f"this step and recording (a recording budget of {budget / 1024 ** 3:g} GiB)")


def _system(scenario: Scenario, fmu_dir) -> System:
    """The system a run of the scenario runs: a system structure file's as the scenario
    read it (`Scenario.structure`), else `resolve_system`'s."""
    return scenario.structure.system if scenario.structure is not None else resolve_system(scenario, fmu_dir)


@contextlib.contextmanager
def _system_and_fmus(scenario: Scenario, fmu_dir):
    """The scenario's system and the directory its FMU paths are relative to: ``fmu_dir``
    for a shipped system; for a system structure file (harness/structure/), read once by
    the scenario, its own FMUs (an SSP's extracted for the duration of the ``with``)."""
    if scenario.structure is not None:
        with structure.fmu_directory(scenario.structure) as directory:
            yield scenario.structure.system, directory
    else:
        yield resolve_system(scenario, fmu_dir), fmu_dir


def run(scenario: Scenario, fmu_dir, progress: bool = False, scheme: str | None = None,
        on_rows=None) -> Result:
    """Co-simulate the scenario with the FMUs in ``fmu_dir`` (see `harness.engine.master.simulate`);
    ``scheme`` (else the scenario's ``scheme``, if any) replaces the system's coupling
    scheme. A scenario whose system is a system structure file runs that file's FMUs
    (``fmu_dir`` is not used). ``on_rows`` is the master's (e.g. a `csv_stream`)."""
    with _system_and_fmus(scenario, fmu_dir) as (system, directory):
        scheme = scheme or scenario.scheme
        if scheme is not None:
            system = replace(system, scheme=scheme)
        check_recording(scenario, _recorder_columns(scenario, system, directory))
        _check_fmus_exist(system, directory, scenario.system)
        # What the master is given, from the scenario, before it goes down to the master.
        record, parameters = _record(scenario), scenario.parameters(system)
        try:
            with interrupts_between_chunks(on_rows) as on_rows:
                return simulate(system, directory, scenario.duration, step=scenario.step, parameters=parameters,
                                record=record, events=scenario.events, progress=progress, on_rows=on_rows)
        except StartValueError as e:
            raise _start_value_error(scenario, e) from None


def _sigint_is_ours() -> bool:
    """Whether this code may set SIGINT's handler: in the main thread (the only one that
    can), and SIGINT is Python's KeyboardInterrupt (not an embedding application's own)."""
    return (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler)


@contextlib.contextmanager
def interrupts_between_chunks(on_rows=None):
    """The master's ``on_rows`` (None: none) as the one place where a Ctrl-C stops a run.

    pythonfmu runs an FMU's model in this interpreter: a KeyboardInterrupt raised inside
    it is caught by the FMU, which returns fmi2Fatal, and the run fails with that error
    instead of stopping. In the block a SIGINT is only noted; the callable it gives (to
    pass as ``on_rows``: called every chunk of steps, `harness.engine.master`) raises it
    between two chunks, out of every FMU, and so does the block's end if the run's last
    chunk is done by then. Elsewhere than in the main thread, or where SIGINT is not
    Python's default, ``on_rows`` is given unchanged.
    """
    if not _sigint_is_ours():
        yield on_rows
        return
    noted = []

    def checked(names, time, values):
        if on_rows is not None:
            on_rows(names, time, values)
        if noted:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, lambda signum, frame: noted.append(signum))
    try:
        yield checked
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if noted:
        raise KeyboardInterrupt


@contextlib.contextmanager
def sigint_ignored():
    """SIGINT (Ctrl-C) ignored in the block (in the main thread, where it is Python's
    default; else unchanged): for writes that must end whole, and for child processes
    started in it, which keep ignoring it (an ignored signal stays so across ``exec``)."""
    if not _sigint_is_ours():
        yield
        return
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def interrupted_line(out_dir, command: str) -> str:
    """The one line a run stopped by Ctrl-C ends with: what was kept, how to run it again."""
    return (f"run interrupted (Ctrl-C): nothing of it kept (its files are written into {out_dir} only at its "
            f"end, and the CSV written while it ran is removed; an earlier run's files there are as they "
            f"were); run it again with the same command: {command}")



def _check_fmus_exist(system: System, directory, source: str) -> None:
    """Refuse a system whose FMUs are not all there, naming each one missing and where it
    was looked for, and for the project's FMUs how to build them."""
    missing = [c for c in system.components if not c.path(directory).is_file()]
    if not missing:
        return
    where = f"in {Path(directory).resolve()} (--fmus)"
    if source.endswith(".toml"):                # a system file of the user's
        where = f"beside {source} or {where}"
    hint = ("; build the project's FMUs with semiactive build --out DIR and give DIR as --fmus"
            if any(c.fmu in PAPER_FMUS.values() for c in missing) else "")
    raise FileNotFoundError(f"system {system.name}: " + "; ".join(f"component {c.name}: no {c.fmu} {where}"
                                                               for c in missing) + hint)


def _start_value_error(scenario: Scenario, e: StartValueError) -> ConfigError:
    """A start value an FMU refused, as the scenario's error; for a variable the harness
    gives one of the paper's components, with why it sets it."""
    allowed = e.allowed
    if e.variable in bound(e.component):
        allowed += (f" (the harness gives a component named {e.component!r} the start values of the project's "
                    f"{PAPER_FMUS[e.component]}; name your own FMU otherwise, and it gets only the variables "
                    f"of its own table)")
    return ConfigError(scenario.source, f"{e.component}.{e.variable}", e.problem, allowed)


#: How the FMU holds a start value of each FMI type once the host set it
#: (`harness.engine.fmu.Slave.set_start_values` casts the same way) and how a model
#: description's ``start`` attribute reads.
_SET_AS = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
_START_AS = {"Real": float, "Integer": int, "Boolean": lambda text: text in ("true", "1"), "String": str}


def fmu_start_values(scenario: Scenario, fmu_dir) -> dict[str, dict]:
    """The start values each of the paper's FMUs (in ``fmu_dir``) holds for the scenario
    once the harness set them: `Scenario.parameters` on the closed loop over the FMU's
    defaults (the ``start`` attributes of its model description's parameters), each as the
    FMU's type. The passive design runs without the controller FMU (as `resolve_system`
    lets it), from the controller's derived values alone.

    Raises
    ------
    FileNotFoundError
        If an FMU whose defaults are needed is not in ``fmu_dir``.
    """
    values = {}
    for component, given in scenario.parameters(load_system("closed_loop")).items():
        path = Path(fmu_dir) / PAPER_FMUS[component]
        if path.is_file():
            variables = {v.name: v for v in read_description(path, component).modelVariables}
        elif component == "controller" and scenario.design == "passive":
            variables = {}
        else:
            raise FileNotFoundError(f"component {component}: no {PAPER_FMUS[component]} in {Path(fmu_dir).resolve()} "
                                    "(--fmus), whose start values the reference takes; build the project's FMUs "
                                    "with semiactive build --out DIR")
        own = {name: _START_AS[v.type](v.start) for name, v in variables.items()
               if v.causality == "parameter" and v.start is not None}
        own.update((name, _SET_AS[variables[name].type](value) if name in variables else value)
                   for name, value in given.items())
        values[component] = own
    return values


@contextlib.contextmanager
def _designs_of(fmu_dir):
    """The folder of the matrix designs of the controller FMU in ``fmu_dir``
    (``resources/<CONTROLLER_RESOURCES>/``), extracted for the duration of the ``with``;
    an empty folder when there is no such FMU."""
    from semiactive.domain import CONTROLLER_RESOURCES

    path = Path(fmu_dir) / CONTROLLER_FMU
    with tempfile.TemporaryDirectory(prefix="designs_") as tmp:
        if path.is_file():
            folder = f"resources/{CONTROLLER_RESOURCES}/"
            with zipfile.ZipFile(path) as z:
                z.extractall(tmp, [name for name in z.namelist() if name.startswith(folder)])
        yield Path(tmp, "resources", CONTROLLER_RESOURCES)


def _assembled(component: str, built):
    """The model object of an assembly's ``(object, problems)``; the problems as one error."""
    model, problems = built
    if problems:
        raise ValueError(f"{component}: " + "; ".join(problems))
    return model


def reference(scenario: Scenario, fmu_dir, scheme: str = "gauss-seidel") -> Result:
    """The scenario run by the monolithic loop `semiactive.closed_loop.simulate_monolithic`.

    The model objects are built by the FMUs' own assembly (`semiactive.assembly`) from
    the very start values the FMUs get (`fmu_start_values`: the scenario's over the FMUs'
    defaults; the matrix design read from the controller FMU), the same coupling order,
    no FMI, the road sampled at the Road FMU's times, so the two agree to the last bit.
    Columns are named like the co-simulation's.

    Parameters
    ----------
    scenario : Scenario
    fmu_dir : str or Path
        The FMUs whose defaults and matrix designs the reference takes (`fmu_start_values`).
    scheme : {"gauss-seidel", "jacobi"}
        The co-simulation's coupling scheme to reproduce.

    Raises
    ------
    ValueError
        If a component's start values have problems (its FMU would refuse them), naming
        the component and each problem.
    FileNotFoundError
        If an FMU is missing (`fmu_start_values`).
    """
    # The model objects here, not at the top: `run` needs none of them (and scipy.linalg
    # loads with the plant FMU), a lean start (docs/performance.md).
    from semiactive import assembly
    from semiactive.closed_loop import simulate_monolithic as closed_loop
    from semiactive.plant import PLANT_OUTPUT_NAMES

    t_wall = clock.perf_counter()
    # The loop's outputs, the commands, and this function's columns and their stack.
    check_recording(scenario, 2 * (len(PLANT_OUTPUT_NAMES) + 16))
    n = step_count(0.0, scenario.duration, scenario.step)
    values = fmu_start_values(scenario, fmu_dir)
    plant = _assembled("plant", assembly.plant(values["plant"], scenario.step))
    road = assembly.road(values["road"])
    with _designs_of(fmu_dir) as designs:
        controller = _assembled("controller", assembly.controller(values["controller"], designs))
    t_loop, cpu_loop = clock.perf_counter(), clock.process_time()
    out = closed_loop(plant, road, controller, n, scheme)
    t_done, cpu_done = clock.perf_counter(), clock.process_time()
    z_r = road.heights_array(np.concatenate([[0.0], np.arange(n) * scenario.step + scenario.step]))
    columns = {f"plant.{name}": out[name] for name in PLANT_OUTPUT_NAMES}
    for i in range(4):
        columns[f"road.z_r{i + 1}"] = columns[f"plant.z_r{i + 1}"] = z_r[:, i]
        columns[f"controller.c_cmd{i + 1}"] = columns[f"plant.c_cmd{i + 1}"] = out["c_cmd"][:, i]
        columns[f"controller.F_cmd{i + 1}"] = out["F_cmd"][:, i]
    return Result(time=out["time"], names=tuple(columns), values=np.column_stack(list(columns.values())),
                  info={"steps": n, "wall_time_s": t_done - t_wall, "step_time_s": t_done - t_loop,
                        "step_cpu_s": cpu_done - cpu_loop})


def start_values(scenario: Scenario, fmu_dir) -> dict[str, dict]:
    """The start values by component that `run` sets for the scenario (on the system it
    runs, see `resolve_system`)."""
    return scenario.parameters(_system(scenario, fmu_dir))


def design_label(scenario: Scenario) -> str:
    """What commands the dampers in a run of ``scenario``, for its metrics' ``design``:
    the design of the paper's controller; on a system without one, the components whose
    outputs feed the plant's damping commands (a user's controller), else "passive" (the
    plant holds its passive damping); on a system without the paper's plant, the system."""
    if "controller" in scenario.names or is_structure_file(scenario.system):
        return scenario.design
    if "plant" not in scenario.names:
        return Path(scenario.system).stem
    commands = {f"plant.c_cmd{i}" for i in range(1, 5)}
    commanding = dict.fromkeys(split(c.source)[0] for c in scenario.loaded_system.connections
                               if c.destination in commands)
    return ", ".join(commanding) or "passive"


#: The recorded scenario of an output folder (`write_outputs`).
INPUTS_FILE = "scenario.toml"
#: Header of a recorded scenario file (`write_inputs`).
_INPUTS_HEADER = ("# The resolved scenario of this run: every key after the scenario file and all overrides,\n"
                  "# and in [parameters] the start values set on each component (checked when run again).\n"
                  "# Reproduce the run (in this folder): python -m harness run {name} --out DIR\n")


def inputs_text(name: str, scenario: Scenario, parameters: dict | None = None) -> str:
    """The resolved scenario (`Scenario.resolved`) as the TOML of a file ``name``:
    ``python -m harness run NAME`` runs it again, bit for bit."""
    return _INPUTS_HEADER.format(name=name) + toml_text(scenario.resolved(parameters))


def write_inputs(path, scenario: Scenario, parameters: dict | None = None) -> None:
    """Write `inputs_text` to ``path``, atomically."""
    path = Path(path)
    write_atomic(path, inputs_text(path.name, scenario, parameters))


def file_columns(scenario: Scenario, recorded) -> tuple[str, ...]:
    """The variables ``timeseries.csv`` holds, of those a run of ``scenario`` recorded
    (``recorded``): every one for ``"all"``, the default's that were recorded, or the
    scenario's."""
    if scenario.record == "all":
        return tuple(recorded)
    if scenario.record_default:         # the default's signals the result has (all, from a run)
        return tuple(name for name in scenario.record if name in recorded)
    return tuple(scenario.record)


def csv_stream(scenario: Scenario, out_dir):
    """A `harness.engine.csv_stream.CsvStream` of ``out_dir/timeseries.csv`` for `run`'s
    ``on_rows`` and `write_outputs`'s ``stream`` (the rows written while the run goes on),
    as a context manager; ``None`` in it where no second process can write them."""
    if not csv_stream_available():
        return contextlib.nullcontext()
    return CsvStream(Path(out_dir) / "timeseries.csv", partial(file_columns, scenario), scenario.every)


def write_outputs(result: Result, scenario: Scenario, out_dir, fmu_dir=None,
                  stream: CsvStream | None = None) -> dict:
    """Write ``scenario.toml`` (`write_inputs`: the resolved scenario, with the start values
    if ``fmu_dir`` is given), ``timeseries.csv`` (the scenario's recorded variables, every
    ``record.every``-th row; written during the run by ``stream`` if given, `csv_stream`)
    and ``metrics.json`` into ``out_dir``; returns the metrics. The labels of the metrics
    (``design``, ``road``, ``system``, ``scenario``) are those of the recorded scenario:
    what commands the dampers (`design_label`), its road phase, system and file name
    (``scenario_source``: where the scenario was read from).

    Each file is written atomically, the metrics last and with the SHA-256 of the CSV
    (``timeseries_sha256``); an old ``metrics.json`` is removed once the new CSV is
    complete, right before the new ``scenario.toml`` and then the CSV replace the old. So a
    ``metrics.json`` always describes the ``timeseries.csv`` beside it, and a run killed
    while writing leaves the old pair, the new pair, or a whole CSV without metrics --
    never a cut-off CSV. Tires in tension
    past `harness.definition.metrics.tension_warning`'s threshold are logged as a warning.

    Raises
    ------
    NonFiniteError
        If a recorded signal or a metric is NaN or infinite; nothing is written then.
    OutputError
        If ``out_dir`` is not a writable directory.
    """
    metrics = finite_metrics(result, scenario.plant_params())
    out = output_dir(out_dir)
    names = file_columns(scenario, result.names)
    metrics_file = out / "metrics.json"
    text = inputs_text(INPUTS_FILE, scenario, None if fmu_dir is None else start_values(scenario, fmu_dir))
    recorded = Scenario.from_data(tomllib.loads(text), INPUTS_FILE, scenario.read_structure, scenario.structure)

    def before_replace():           # the old metrics go, then the new inputs come, then the CSV
        metrics_file.unlink(missing_ok=True)
        write_atomic(out / INPUTS_FILE, text)

    values = {**metrics, "design": design_label(recorded), "road": recorded.road.phase, "system": recorded.system,
              "scenario": INPUTS_FILE, "scenario_source": scenario.source}
    if stream is not None:
        if stream.names != names or stream.path != out / "timeseries.csv":
            raise ValueError(f"the CSV stream writes {stream.path} with {stream.names}, not {names}")
        values["timeseries_sha256"] = stream.finish(before_replace)
    else:
        values["timeseries_sha256"] = write_csv(out / "timeseries.csv", result.select(names), scenario.every,
                                                before_replace=before_replace)
    write_atomic(metrics_file, json.dumps(values, indent=2, allow_nan=False) + "\n")
    warning = tension_warning(metrics, scenario.plant_params().tire_liftoff)
    if warning:
        log.warning("%s", warning)
    return values
