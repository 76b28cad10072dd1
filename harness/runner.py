"""Running a scenario: the co-simulation, its monolithic reference, and the run's files."""
from __future__ import annotations

import contextlib
import json
import logging
import math
import tempfile
import tomllib
import time as clock
import zipfile
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np


from harness.definition.config import ConfigError, toml_text
from harness.definition.mapping import PAPER_FMUS, bound
from harness.engine.fmu import StartValueError, read_description
from harness.engine.master import simulate, step_count
from harness.definition.metrics import METRIC_SIGNALS, finite_metrics
from harness.engine.results import Result, write_csv
from harness import structure
from harness.definition.scenario import Scenario
from harness.engine.csv_stream import CsvStream, available as csv_stream_available
from harness.engine.files import output_dir, write_atomic
from harness.structure import is_structure_file
from harness.definition.systems import load_system
from harness.engine.system import System, split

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
    system = load_system(scenario.system)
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


@contextlib.contextmanager
def _system_and_fmus(scenario: Scenario, fmu_dir):
    """The scenario's system and the directory its FMU paths are relative to: ``fmu_dir``
    for a shipped system; for a system structure file (harness/structure/) its own
    FMUs (an SSP's extracted for the duration of the ``with``)."""
    if is_structure_file(scenario.system):
        st = structure.read(scenario.system)
        with structure.fmu_directory(st) as directory:
            yield st.system, directory
    else:
        yield resolve_system(scenario, fmu_dir), fmu_dir


def run(scenario: Scenario, fmu_dir, progress: bool = False, scheme: str | None = None,
        on_rows=None) -> Result:
    """Co-simulate the scenario with the FMUs in ``fmu_dir`` (see `harness.engine.master.simulate`);
    ``scheme`` (else the scenario's ``scheme``, if any) replaces the system's coupling scheme. A scenario whose system is a system
    structure file runs that file's FMUs (``fmu_dir`` is not used). ``on_rows`` is the
    master's (e.g. a `csv_stream`)."""
    with _system_and_fmus(scenario, fmu_dir) as (system, directory):
        scheme = scheme or scenario.scheme
        if scheme is not None:
            system = replace(system, scheme=scheme)
        check_recording(scenario, _recorder_columns(scenario, system, directory))
        _check_fmus_exist(system, directory, scenario.system)
        try:
            return simulate(system, directory, scenario.duration, step=scenario.step,
                            parameters=scenario.parameters(system), record=_record(scenario),
                            events=scenario.events, progress=progress, on_rows=on_rows)
        except StartValueError as e:
            raise _start_value_error(scenario, e) from None


def _check_fmus_exist(system: System, directory, source: str) -> None:
    """Refuse a system whose FMUs are not all there, naming each one missing and where it
    was looked for, and for the project's FMUs how to build them."""
    missing = [c for c in system.components if not c.path(directory).is_file()]
    if not missing:
        return
    where = f"in {Path(directory).resolve()} (--fmus)"
    if source.endswith(".toml"):                # a system file of the user's
        where = f"beside {source} or {where}"
    hint = ("; build the project's FMUs with python build_fmu.py --out DIR and give DIR as --fmus"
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


def _controller(scenario: Scenario, fmu_dir):
    """The controller object the controller FMU runs for the scenario's design, with the
    scenario's controller parameters and the FMU's defaults for the others."""
    from semiactive import baselines
    from semiactive.controller import DiscreteController, HinfRuntime, PassiveController
    from semiactive.domain import CONTROLLER_RESOURCES, LAW_DESIGNS, STEP

    d = scenario.plant_params().damper
    if scenario.design == "passive":
        return PassiveController(d.passive)
    path = Path(fmu_dir) / CONTROLLER_FMU
    md = {v.name: v for v in read_description(path, "controller").modelVariables}
    if scenario.design in LAW_DESIGNS:
        laws = {name: scenario.controller.get(name, float(md[name].start)) for name in baselines.PARAMETERS}
        return baselines.law_runtime(scenario.design, d.passive, d.c_min, d.c_max, STEP, **laws)
    v_eps = scenario.controller.get("v_eps", float(md["v_eps"].start))
    with zipfile.ZipFile(path) as z, tempfile.TemporaryDirectory() as tmp:
        design = DiscreteController.load(z.extract(f"resources/{CONTROLLER_RESOURCES}/{scenario.design}.npz", tmp))
    return HinfRuntime(design, d.passive, d.c_min, d.c_max, v_eps)


def reference(scenario: Scenario, fmu_dir=None, scheme: str = "gauss-seidel") -> Result:
    """The scenario run by the monolithic loop `semiactive.closed_loop.simulate`.

    The same model objects as inside the FMUs (`DiscretePlant`, `RoadInput`, the
    controller of the design, its matrices read from the controller FMU), the same
    coupling order, no FMI, the road sampled at the Road FMU's times, so the two agree
    to the last bit. Columns are named like the co-simulation's.

    Parameters
    ----------
    scenario : Scenario
    fmu_dir : str or Path, optional
        Needed for the H-infinity designs only (their matrices travel in the FMU).
    scheme : {"gauss-seidel", "jacobi"}
        The co-simulation's coupling scheme to reproduce.
    """
    # The model objects here, not at the top: `run` needs none of them (and scipy.linalg
    # loads with the plant FMU), a lean start (docs/performance.md).
    from semiactive.closed_loop import simulate as closed_loop
    from semiactive.plant import PLANT_OUTPUT_NAMES, DiscretePlant
    from semiactive.road import RoadInput, RoadProfile

    t_wall = clock.perf_counter()
    # The loop's outputs, the commands, and this function's columns and their stack.
    check_recording(scenario, 2 * (len(PLANT_OUTPUT_NAMES) + 16))
    p = scenario.plant_params()
    n = step_count(0.0, scenario.duration, scenario.step)
    plant = DiscretePlant(p, scenario.step)
    road = RoadInput(RoadProfile.iso8608(scenario.road.road_class, seed=scenario.road.seed,
                                         amplitudes=scenario.road.amplitudes),
                     scenario.speed, p.vehicle.wheelbase, scenario.road.phase, scenario.road.fade_in)
    controller = _controller(scenario, fmu_dir)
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
    with _system_and_fmus(scenario, fmu_dir) as (system, _):
        return scenario.parameters(system)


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
    commanding = dict.fromkeys(split(c.source)[0] for c in load_system(scenario.system).connections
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
    and ``metrics.json`` into ``out_dir``; returns the metrics. The labels of the metrics (``design``, ``road``, ``system``, ``scenario``) are those of
    the recorded scenario: what commands the dampers (`design_label`), its road phase,
    system and file name (``scenario_source``: where the scenario was read from).

    Each file is written atomically, the metrics last and with the SHA-256 of the CSV
    (``timeseries_sha256``); an old ``metrics.json`` is removed once the new CSV is
    complete, right before the new ``scenario.toml`` and then the CSV replace the old. So a ``metrics.json`` always describes
    the ``timeseries.csv`` beside it, and a run killed while writing leaves the old pair,
    the new pair, or a whole CSV without metrics -- never a cut-off CSV.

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
    recorded = Scenario.from_data(tomllib.loads(text), INPUTS_FILE)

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
    return values
