"""The one mapping between a scenario and the start values it gives the FMUs.

`BINDINGS` is the table: which scenario key sets which component's which variable (with
the conversion of a file's value back to the key's), and which variables the harness
derives from the plant's parameters instead, so that the components cannot disagree
(docs/cosimulation.md, derived start values). It is read in both directions:

- forwards by `start_values`, which `Scenario.parameters` gives the FMUs (and the
  structure files hold);
- backwards by `keys_from_start_values`, with which the structure readers turn a file's start
  values into scenario keys (harness/structure/, `Structure.as_scenario_data`), which the
  scenario checks by reading the table forwards again (`harness.definition.scenario`,
  `StructureFile`), and by `settable`, what a scenario can give a component, for its
  error messages.
"""
from __future__ import annotations

from dataclasses import dataclass
from operator import attrgetter
from typing import Callable

from semiactive.parameters import FLAT_FIELDS, PlantParams
from semiactive.simple_laws import PARAMETERS

#: Plant parameters a scenario may set: all of the plant's but V, which is ``speed``.
PLANT_KEYS = tuple(name for name in FLAT_FIELDS if name != "V")
#: Controller parameters a scenario may set; its damping range and passive damping are
#: the plant's (``plant.C_f``, ...), so that both always agree. The simple laws' tuning
#: parameters (`semiactive.simple_laws.PARAMETERS`) are set as ``controller.zeta_sky`` ...
CONTROLLER_KEYS = ("v_eps", *PARAMETERS)


def _unchanged(value):
    return value


@dataclass(frozen=True)
class Key:
    """A scenario key sets a variable: ``road.class`` sets the road's ``road_class``.

    ``attribute`` is where a `Scenario` holds the key's value (default: the key's
    dotted name), ``convert`` turns a file's value into the key's.
    """

    component: str
    variable: str
    key: str
    attribute: str | None = None
    convert: Callable = _unchanged
    without = None                  # on every system (not a field)

    @property
    def variables(self) -> tuple[str, ...]:
        return (self.variable,)

    def start_values(self, scenario, plant: PlantParams):
        yield self.variable, attrgetter(self.attribute or self.key)(scenario)

    def scenario_keys(self, values: dict):
        if self.variable in values:
            yield self.key, self.convert(values[self.variable])


@dataclass(frozen=True)
class Keys:
    """Each key a scenario sets in its table ``[table]`` (of ``names``) sets the
    variable of the same name, in the scenario's order; the others keep the FMU's
    default."""

    component: str
    table: str
    names: tuple[str, ...]
    without = None                  # on every system (not a field)

    @property
    def variables(self) -> tuple[str, ...]:
        return self.names

    def start_values(self, scenario, plant: PlantParams):
        yield from getattr(scenario, self.table).items()

    def scenario_keys(self, values: dict):
        for name, value in values.items():        # the file's order
            if name in self.names:
                yield f"{self.table}.{name}", value


@dataclass(frozen=True)
class Derived:
    """A variable the harness derives from the plant's parameters (no scenario key);
    with ``without``, only on a system without that component."""

    component: str
    variable: str
    derive: Callable[[PlantParams], object]
    without: str | None = None

    @property
    def variables(self) -> tuple[str, ...]:
        return (self.variable,)

    def start_values(self, scenario, plant: PlantParams):
        yield self.variable, self.derive(plant)

    def scenario_keys(self, values: dict):
        return ()


#: The table, by component in the order of the start values (the order the structure
#: files list them in).
BINDINGS = (
    Key("road", "V", "speed", convert=float),
    Key("road", "road_class", "road.class", attribute="road.road_class"),
    Key("road", "phase", "road.phase"),
    Key("road", "seed", "road.seed"),
    Key("road", "fade_in", "road.fade_in"),
    Key("road", "amplitudes", "road.amplitudes"),
    Derived("road", "wheelbase", lambda p: p.vehicle.wheelbase),          # the plant's l_f + l_r
    Key("plant", "V", "speed", convert=float),
    Keys("plant", "plant", PLANT_KEYS),
    # Without a controller, the plant's commands hold the passive damping.
    *(Derived("plant", f"c_cmd{i + 1}", lambda p, i=i: p.damper.passive[i], without="controller")
      for i in range(4)),
    Key("controller", "design", "design"),
    *(Derived("controller", name, attrgetter(f"damper.{name}")) for name in ("C_f", "C_r", "c_min", "c_max")),
    Keys("controller", "controller", CONTROLLER_KEYS),
)
#: The components a scenario gives start values by the table, in order: the paper's.
COMPONENTS = tuple(dict.fromkeys(b.component for b in BINDINGS))
#: The project's FMU each of them is (harness/definition/systems/closed_loop.toml).
PAPER_FMUS = {"road": "Road.fmu", "plant": "VehiclePlant.fmu", "controller": "HinfController.fmu"}


def start_values(scenario, plant: PlantParams, names) -> dict[str, dict]:
    """Start values by component of `COMPONENTS` (all of them) that ``scenario`` (a
    `Scenario`, whose plant parameters are ``plant``) gives a system of the components
    ``names``."""
    values = {component: {} for component in COMPONENTS}
    for binding in BINDINGS:
        if binding.without not in names:
            values[binding.component].update(binding.start_values(scenario, plant))
    return values


def keys_from_start_values(parameters: dict) -> dict:
    """The scenario keys, as nested tables, that the start values ``parameters`` (by
    component, then variable) set; derived values and variables no key sets are left
    out (the caller checks them by `start_values`). A key that several variables set
    (``speed``: the road's and the plant's ``V``) takes the first one's value in
    `BINDINGS`."""
    data: dict = {}
    for binding in BINDINGS:
        for key, value in binding.scenario_keys(parameters.get(binding.component, {})):
            *tables, name = key.split(".")
            target = data
            for table in tables:
                target = target.setdefault(table, {})
            target.setdefault(name, value)
    return data


def bound(component: str) -> tuple[str, ...]:
    """The variables of ``component`` the table gives start values on some system."""
    return tuple(v for b in BINDINGS if b.component == component for v in b.variables)


def settable(component: str) -> tuple[str, ...]:
    """The variables of ``component`` a scenario gives start values on every system
    (empty for a component it does not know)."""
    return tuple(v for b in BINDINGS if b.component == component and b.without is None
                 for v in b.variables)
