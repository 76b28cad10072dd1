"""Scenarios: a run of the closed loop as data (``scenarios/*.toml``, docs/cosimulation.md).

A scenario names the system, the road, the speed, the controller design, plant
parameters, what to record and optional events. The command line mirrors it: every
option is a key (``--road antiphase`` is ``road.phase = "antiphase"``, ``--set
plant.K_f=30000`` sets any key).

The paper's components (``road``, ``plant``, ``controller``) take their start values
from the one table of `harness.definition.mapping`; any other component of a system
takes exactly the variables its own table names (``[skyhook] c_max = 2500``, ``--set
skyhook.c_max=2500``) and nothing else.
"""
from __future__ import annotations

import copy
import math
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from semiactive.domain import DEFAULT_SPEED, DESIGNS, FADE_IN, STEP
from semiactive.parameters import FLAT_FIELDS, PlantParams
from semiactive.road import AMPLITUDES, PHASES, ROAD_CLASSES, SEED_RANGE

from harness.definition.config import ConfigError, Table, read_toml
from harness.definition.mapping import COMPONENTS, CONTROLLER_KEYS, PLANT_KEYS, settable, start_values
from harness.definition.metrics import METRIC_SIGNALS, T_SKIP
from harness.definition.systems import available_systems, is_structure_file, load_system
from harness.engine.master import Event
from harness.engine.system import SCHEMES, System, split

_TOP = ("description", "system", "scheme", "design", "speed", "duration", "step", "road", "plant",
        "controller", "record", "events", "parameters")
_ROAD = ("phase", "class", "seed", "fade_in", "amplitudes")
_RECORD = ("variables", "every")
_EVENT = ("time", "variable", "value")
#: What a scenario without ``[record] variables`` records in its output files: the
#: signals of the metrics (`METRIC_SIGNALS`) and of harness.design_report's figures and claims
#: (the damper force and stroke velocity of the front-left corner, Fig. 17).
#: ``variables = "all"`` records every input and output of the FMUs.
DEFAULT_RECORD = (*METRIC_SIGNALS, "plant.v_s1", "plant.F_d1")


class StructureReaderMissing(LookupError):
    """A scenario names a system structure file, and no reader of such files was given
    (``read_structure`` of `Scenario.from_data`)."""


@dataclass(frozen=True)
class StructureFile:
    """A system structure file as a scenario takes it: plain data that the structure layer
    (`harness.structure.scenario_file`) reads from the file and hands down; `Scenario.from_data`
    checks it against the one mapping (`_check_structure`) and keeps it (`Scenario.structure`),
    so the runner takes the file's system and FMUs from it without reading the file again.

    Attributes
    ----------
    path : Path
        The file.
    system : System
        Its components (each ``fmu`` relative to the folder of the file's FMUs), connections,
        scheme and step.
    parameters : dict
        Its start values by component, then variable, typed as in the file.
    data : dict
        The scenario keys that give these start values (`mapping.keys_from_start_values`, the
        mapping read backwards), its step and its duration: the defaults of the
        scenario's other keys.
    elements : dict
        The file's element of each component, ``(component, None)``, and parameter,
        ``(component, variable)``, for the error messages.
    """

    path: Path
    system: System
    parameters: dict = field(repr=False)
    data: dict = field(repr=False)
    elements: dict = field(repr=False)


@dataclass(frozen=True)
class Road:
    """The ISO 8608 road of a scenario."""

    phase: str = "coordinate"     # coordinate | antiphase (paper Fig. 5)
    road_class: str = "C"         # ISO 8608 class, A..H
    seed: int = 1                 # seed of the random phases
    fade_in: float = FADE_IN      # m, ramp from flat to the profile (docs/model.md §7)
    amplitudes: str = "fixed"     # fixed (only the phases random) | random (ISO 8608 allows both)


@dataclass(frozen=True)
class Scenario:
    """One run: system, design, road, speed, duration, parameters, recording, events.

    Build it with `load` or `from_data`; ``data`` keeps the TOML content for
    `with_overrides`.
    """

    source: str
    data: dict = field(repr=False)
    description: str = ""
    system: str = "closed_loop"
    scheme: str | None = None     # coupling scheme (harness.engine.system.SCHEMES); None: the system's
    design: str = "passive"
    speed: float = DEFAULT_SPEED  # m/s (60 km/h, paper Sec. 4.1)
    duration: float = 20.0        # s
    step: float = STEP            # s, communication step
    road: Road = Road()
    plant: dict = field(default_factory=dict)
    controller: dict = field(default_factory=dict)
    record: str | tuple[str, ...] = DEFAULT_RECORD
    #: No ``[record] variables`` was given: the output files hold `DEFAULT_RECORD`, while
    #: `harness.runner.run` still returns every variable (for the callers that read others).
    record_default: bool = True
    every: int = 1                # write every n-th recorded row to the CSV
    events: tuple[Event, ...] = ()
    #: ``[parameters]`` of a recorded scenario (`resolved`): the start values by component
    #: its run set, checked by `parameters` (empty: nothing to check).
    recorded: dict = field(default_factory=dict, repr=False)
    #: The tables of the system's own components (not the paper's three): start values
    #: by component, then variable, as the scenario gives them.
    components: dict = field(default_factory=dict)
    #: The component names of the system (of a system file; the paper's three for a
    #: system structure file, whose reader checks its components).
    names: tuple[str, ...] = COMPONENTS
    #: The system structure file that ``system`` names, as read (`StructureFile`); None
    #: for any other system.
    structure: StructureFile | None = field(default=None, repr=False, compare=False)
    #: The system that ``system`` names, as read (`load_system`, or the structure file's),
    #: so that a run does not read it again.
    loaded_system: System | None = field(default=None, repr=False, compare=False)
    #: The reader of system structure files the scenario was given (`from_data`), which
    #: `with_overrides` hands on.
    read_structure: Callable[[str], StructureFile] | None = field(default=None, repr=False, compare=False)

    @classmethod
    def load(cls, path, read_structure: Callable[[str], StructureFile] | None = None) -> "Scenario":
        """Read and check a scenario file (``read_structure`` as `from_data`)."""
        return cls.from_data(read_toml(Path(path)), str(path), read_structure)

    @classmethod
    def from_data(cls, data: dict, source: str, read_structure: Callable[[str], StructureFile] | None = None,
                  structure: StructureFile | None = None) -> "Scenario":
        """Check a scenario's content; errors (`ConfigError`) name ``source``, the key and
        what is allowed.

        With ``system`` a system structure file (an SSP archive or an
        OspSystemStructure.xml, harness/structure/), the file's values (parameters, step,
        stop time) are the defaults the other keys of ``data`` override: the file is
        ``structure`` if that is the file, else ``read_structure(path)``, the structure
        layer's reader (`harness.structure.scenario_file`) that the callers pass down;
        without either, `StructureReaderMissing`.
        """
        top = Table(source, data)
        system = _system(top)
        if is_structure_file(system):
            top.only(_TOP)
            structure = _structure_file(system, structure, read_structure)
            others = {key: value for key, value in data.items() if key != "system"}
            top = Table(source, _merge(structure.data, others))
            loaded, names, components = structure.system, COMPONENTS, {}
        else:
            structure = None
            loaded, components = _system_components(top, system)
            names = loaded.names
        road = top.table("road")
        road.only(_ROAD)
        plant = top.table("plant")
        plant.only(PLANT_KEYS)
        controller = top.table("controller")
        controller.only(CONTROLLER_KEYS)
        record = top.table("record")
        record.only(_RECORD)

        variables = _record_variables(record)
        # The metrics start after T_SKIP.
        duration = top.number("duration", cls.duration, minimum=T_SKIP, strict=True)
        events = []
        for i, item in enumerate(top.array("events", [], "an array of [[events]] tables")):
            e = Table(source, item, f"events[{i}].")
            e.only(_EVENT)
            time = e.number("time", minimum=0.0)
            if time >= duration:
                raise e.error("time", f"{time!r} is not allowed", f"0 <= time < duration = {duration:g} s")
            variable = e.string("variable")
            if not all(split(variable)):
                raise e.error("variable", f"{variable!r} is not allowed", '"component.input"')
            events.append(Event(time, variable, e.number("value", finite=False)))

        return cls(
            source=source, data=data,
            description=top.string("description", ""),
            system=system,
            scheme=top.string("scheme", choices=SCHEMES) if "scheme" in top.data else None,
            design=top.string("design", cls.design, DESIGNS),
            speed=top.number("speed", cls.speed, minimum=0.0, strict=True),
            duration=duration,
            step=top.number("step", cls.step, minimum=0.0, strict=True),
            road=Road(phase=road.string("phase", Road.phase, PHASES),
                      road_class=road.string("class", Road.road_class, ROAD_CLASSES),
                      # The Road FMU's range: its fmi2Integer (32-bit) would wrap a larger seed.
                      seed=road.integer("seed", Road.seed, minimum=SEED_RANGE[0], maximum=SEED_RANGE[1]),
                      fade_in=road.number("fade_in", Road.fade_in, minimum=0.0),
                      amplitudes=road.string("amplitudes", Road.amplitudes, AMPLITUDES)),
            plant={name: (plant.boolean(name) if isinstance(FLAT_FIELDS[name][1].default, bool)
                          else plant.number(name, finite=False)) for name in plant.data},
            controller={name: controller.number(name, finite=False) for name in controller.data},
            record=variables if variables == "all" else tuple(variables),
            record_default="variables" not in record.data,
            every=record.integer("every", cls.every, minimum=1),
            events=tuple(events),
            recorded=_recorded(top),
            components=components,
            names=names,
            structure=structure,
            loaded_system=loaded,
            read_structure=read_structure,
        )

    def resolved(self, parameters: dict | None = None) -> dict:
        """Every key of the scenario as it runs, after its file and all overrides (the
        content of the ``scenario.toml`` of an output folder, `harness.definition.config.toml_text`);
        with ``parameters`` (`parameters`: the start values by component) as its
        ``[parameters]`` table, which `parameters` checks when the file is run again.
        `from_data` of it gives the same scenario."""
        data = {"description": self.description, "system": self.system, "design": self.design,
                "speed": self.speed, "duration": self.duration, "step": self.step,
                "road": {"phase": self.road.phase, "class": self.road.road_class, "seed": self.road.seed,
                         "fade_in": self.road.fade_in, "amplitudes": self.road.amplitudes},
                "plant": dict(self.plant), "controller": dict(self.controller),
                "record": {"variables": self.record if self.record == "all" else list(self.record),
                           "every": self.every}}
        if self.scheme is not None:
            data["scheme"] = self.scheme
        if "controller" not in self.names:      # no design: the system's own components command
            del data["design"]
        data.update((name, dict(values)) for name, values in self.components.items())
        if self.events:
            data["events"] = [{"time": e.time, "variable": e.variable, "value": e.value} for e in self.events]
        if parameters is not None:
            data["parameters"] = {name: dict(values) for name, values in parameters.items()}
        return data

    def with_overrides(self, overrides: dict) -> "Scenario":
        """The scenario with dotted keys replaced, e.g. ``{"road.phase": "antiphase"}``.

        Errors name the command line as their source.
        """
        data = copy.deepcopy(self.data)
        data.pop("parameters", None)        # the recorded start values of the unchanged scenario
        for key, value in overrides.items():
            *tables, name = key.split(".")
            target = data
            for i, table in enumerate(tables):
                target = target.setdefault(table, {})
                if not isinstance(target, dict):
                    raise ConfigError("command line", ".".join(tables[:i + 1]), "not a table",
                                      f"top-level keys {', '.join(_TOP)}")
            target[name] = value
        return Scenario.from_data(data, f"command line (over {self.source})", self.read_structure, self.structure)

    def plant_params(self) -> PlantParams:
        """The plant's parameters: the defaults with the scenario's values and speed."""
        return PlantParams().with_values(V=self.speed, **self.plant)

    def parameters(self, system: System) -> dict[str, dict]:
        """Start values by component of ``system``: for the paper's components ("road",
        "plant" and "controller") read from the one table of `harness.definition.mapping`
        (`BINDINGS`), for any other component its table of the scenario, as given.

        The road's wheelbase is the plant's l_f + l_r, and the controller's damping range
        and passive damping are the plant's, so the components cannot disagree. Without
        a controller component the plant's commands c_cmd1..4 start at the passive
        damping (and hold it unless a component of the system commands them).

        A recorded scenario (one with ``[parameters]``, `resolved`) must give the start
        values it records: a changed default or system would not reproduce its run.

        Raises
        ------
        ConfigError
            If the design needs a controller that ``system`` does not have, or the
            start values differ from the recorded ``[parameters]`` (naming the first that
            differs).
        """
        p = self.plant_params()
        paper = start_values(self, p, system.names)
        if "controller" not in system.names and self.design != "passive":
            raise ConfigError(self.source, "design", f"{self.design!r} needs a controller, "
                              f"which system {system.name!r} does not have", "passive")
        values = {name: paper[name] if name in paper else dict(self.components.get(name, {}))
                  for name in system.names}
        if self.recorded:
            _check_recorded(self.source, self.recorded, values)
        return values


def _system_components(top: Table, system: str) -> tuple[System, dict]:
    """The system ``system`` names (`load_system`) and the tables the scenario ``top`` gives
    its own components (not the paper's three), its keys checked."""
    loaded = load_system(system)
    names = loaded.names
    own = tuple(name for name in names if name not in COMPONENTS)
    clash = [name for name in own if name in _TOP]
    if clash:
        raise top.error("system", f"system {system!r} has a component named {clash[0]!r}, a key of "
                        "the scenario itself", f"components named other than {', '.join(_TOP)}")
    top.only((*_TOP, *own))
    return loaded, {name: _component_table(top, name) for name in own if name in top.data}


def _record_variables(record: Table):
    """``[record] variables``: "all" or a list of distinct "component.variable" names."""
    variables = record.data.get("variables", list(DEFAULT_RECORD))
    if not (variables == "all" or isinstance(variables, list) and variables
            and all(isinstance(v, str) and all(split(v)) for v in variables)):
        raise record.error("variables", f"{variables!r} is not allowed",
                           '"all" or a non-empty array of "component.variable" names')
    if variables != "all":          # a name twice would be a column twice, outside the recording budget
        counts = Counter(variables)
        twice = [name for name, n in counts.items() if n > 1]
        if twice:
            shown = ", ".join(f"{name!r} ({counts[name]} times)" for name in twice[:5])
            raise record.error("variables", f"{shown}{f' and {len(twice) - 5} more' if len(twice) > 5 else ''} "
                               "given more than once", "each name once")
    return variables


def _recorded(top: Table) -> dict:
    """The ``[parameters]`` table: {component: {variable: scalar}}."""
    table = top.table("parameters")
    return {name: _component_table(table, name) for name in table.data}


def _component_table(top: Table, name: str) -> dict:
    """The table ``[name]`` of a system's own component: {variable: scalar}, whose
    names and types its FMU checks when the run sets them."""
    table = top.table(name)
    for variable, value in table.data.items():
        if not isinstance(value, (bool, int, float, str)):
            raise table.error(variable, f"{value!r} has the wrong type", "a number, string or boolean")
    return dict(table.data)


def _same(a, b) -> bool:
    """Equal values of the same type (nan equal to nan: a recorded nan reproduces)."""
    if type(a) is not type(b):
        return False
    return a == b or isinstance(a, float) and a != a and b != b


def _check_recorded(source: str, recorded: dict, values: dict) -> None:
    allowed = ("the recorded start values (the scenario's file gives other values now: a changed "
               "default or system; remove [parameters] to run it with today's)")
    for name in sorted(set(recorded) | set(values)):
        mine, theirs = recorded.get(name), values.get(name)
        if mine is None or theirs is None:
            problem = ("recorded, but the system has no such component" if theirs is None
                       else "not recorded, but the system has this component")
            raise ConfigError(source, f"parameters.{name}", problem, allowed)
        for variable in sorted(set(mine) | set(theirs)):
            if variable not in mine or variable not in theirs or not _same(mine[variable], theirs[variable]):
                raise ConfigError(source, f"parameters.{name}.{variable}",
                                  f"recorded {mine.get(variable, '(none)')!r}, the scenario gives "
                                  f"{theirs.get(variable, '(none)')!r}", allowed)


def _system(top: Table) -> str:
    """The ``system`` key: a shipped system's name, the path of a system file (``.toml``,
    as its absolute path, so that a recorded scenario runs from any folder) or of a system
    structure file (``.ssp`` or ``.xml``); paths relative to the working directory, and
    the file must exist."""
    value = top.data.get("system", Scenario.system)
    allowed = (f"a system of harness/definition/systems ({', '.join(available_systems())}) or the path of a "
               "system file (.toml), an SSP archive (.ssp) or an OspSystemStructure.xml (.xml)")
    if not isinstance(value, str):
        raise top.error("system", f"{value!r} has the wrong type", allowed)
    if value in available_systems():
        return value
    if not (is_structure_file(value) or value.endswith(".toml")):
        raise top.error("system", f"{value!r} is not allowed", allowed)
    if not Path(value).is_file():
        raise top.error("system", f"no file {value!r}", allowed)
    return str(Path(value).resolve()) if value.endswith(".toml") else value


def _merge(base: dict, data: dict) -> dict:
    """``base`` with the keys of ``data`` replacing its own, table by table."""
    out = copy.deepcopy(base)
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _structure_file(path: str, structure: StructureFile | None,
                    read_structure: Callable[[str], StructureFile] | None) -> StructureFile:
    """The structure file ``path``: ``structure`` if it is that file, else read by
    ``read_structure``; checked (`_check_structure`)."""
    if structure is None or structure.path != Path(path):
        if read_structure is None:
            raise StructureReaderMissing(f"{path}: reading a system structure file needs the reader of "
                                         "harness.structure (harness.structure.scenario_file), passed as "
                                         "read_structure")
        structure = read_structure(path)
        _check_structure(structure)
    return structure


def _check_structure(structure: StructureFile) -> None:
    """Refuse a structure file whose start values are not exactly those its scenario data
    (``structure.data``) gives its system: a component the scenarios do not know, a
    parameter they cannot set, a value the harness derives from others that disagrees.

    Raises
    ------
    ConfigError
        Naming the file, the element and what is allowed.
    """
    source = str(structure.path)
    expected = Scenario.from_data(structure.data, source).parameters(structure.system)
    for component, values in structure.parameters.items():
        if component not in expected:
            raise ConfigError(source, structure.elements[component, None], "a component the scenarios have no "
                              "parameters for", ", ".join(expected))
        for name, value in values.items():
            if name not in expected[component]:
                keys = settable(component)
                raise ConfigError(source, structure.elements[component, name],
                                  f"{name} = {value!r} cannot be set by a scenario",
                                  ", ".join(keys) if keys else ", ".join(expected[component]))
            want = expected[component][name]
            if not _same_number(value, want):
                raise ConfigError(source, structure.elements[component, name],
                                  f"{value!r} disagrees with {want!r}, which the harness derives from the "
                                  "other values (docs/cosimulation.md, derived start values)", f"{want!r}")


def _same_number(a, b) -> bool:
    """Whether a file's value is the one expected: numbers by value (NaN equals NaN)."""
    if isinstance(a, float) or isinstance(b, float):
        try:
            return float(a) == float(b) or (math.isnan(float(a)) and math.isnan(float(b)))
        except (TypeError, ValueError):
            return False
    return a == b


def parse_override(text: str) -> tuple[str, object]:
    """("plant.K_f", 30000) from "plant.K_f=30000": the value is read as a TOML value
    (numbers, true/false, nan, inf, "strings", [arrays]), else taken as a plain string."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError("command line", text, "not KEY=VALUE", 'e.g. plant.K_f=30000 or road.class=D')
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value
    except RecursionError:      # tomllib parses nested arrays recursively
        raise ConfigError("command line", key.strip(), "a value nested too deeply to be read (a RecursionError)",
                          "a TOML value, e.g. 30000, true, \"text\" or [\"plant.a_z\"]") from None
    return key.strip(), parsed
