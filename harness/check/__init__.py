"""FMI 2.0 compliance checker for the project's co-simulation FMUs: ``python -m harness.check FMU...``.

`check_fmu` returns the problems found in one FMU (an empty list if it is compliant);
`inspect_fmu` returns them in a `Report` with notes and the FMU's log messages. Three
layers of checks (docs/interoperability.md lists every rule):

1. **fmpy** -- ``fmpy.validation.validate_fmu`` (its schema, naming, ModelStructure,
   start-value and unit rules).
2. **xsd** -- modelDescription.xml against the FMI 2.0 schema that fmpy ships
   (``fmpy/schema/fmi2/fmi2ModelDescription.xsd``), with lxml.
3. **project rules**, each problem prefixed by its rule name:
   ``names``, ``value-references``, ``descriptions``, ``units``, ``start``,
   ``combination`` (the causality/variability/initial tables of FMI 2.0 section 2.2.7),
   ``model-structure``, ``default-experiment``, ``capabilities`` (flags claimed in the
   XML), ``binary``; and, from an instance of the FMU, ``runtime`` (smoke test: instantiate,
   setupExperiment, initialize, 10 default steps, terminate, free, with the log messages
   captured), ``start`` (values after fmi2Instantiate equal the declared start values),
   ``reset``, ``capabilities`` (each claimed flag exercised: variable step size, two
   instances at once, get/set and serialize FMU state -- bit for bit, also in the other
   instance, and bytes that are no state refused without fmi2Fatal --, memory callbacks).

System structure files (an SSP archive ``.ssp``, an ``OspSystemStructure.xml``) are
checked by `check_structure`: the SSD against the SSP 1.0 schemas, and what the harness
checks when it reads one (harness/structure/).

The runtime checks run in a child process (the same interpreter): an FMU that crashes its
host -- pythonfmu 0.7 turns a Python exception into fmi2Fatal and later a double free --
is then reported as a problem instead of killing the checker.

Examples
--------
>>> check_fmu("build/fmus/Road.fmu")                  # doctest: +SKIP
[]
$ python -m harness.check build/fmus/*.fmu
$ python -m harness.check --static-only broken.fmu
"""
from __future__ import annotations

import argparse
import json
import math
import re
import signal
import subprocess
import sys
import zipfile
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from harness.paths import DEFAULT_FMUS, ROOT

_RESULT = "HARNESS-CHECK-RESULT "          # prefix of the child's result line on stdout
RUNTIME_TIMEOUT = 300.0                     # s, for the child process of one FMU
SMOKE_STEPS = 10

# -- FMI 2.0 section 2.2.7: causality x variability, and initial ------------------------
#: Allowed causalities for each variability (first table of FMI 2.0 section 2.2.7); every
#: other combination is one of the table's cases (a) to (e), not allowed.
ALLOWED_CAUSALITIES = {
    "constant": {"output", "local"},
    "fixed": {"parameter", "calculatedParameter", "local"},
    "tunable": {"parameter", "calculatedParameter", "local"},
    "discrete": {"input", "output", "local"},
    "continuous": {"input", "output", "local", "independent"},
}
#: The allowed combinations' cases A-F (same table).
INITIAL_CASE = {
    ("constant", "output"): "A", ("constant", "local"): "A",
    ("fixed", "parameter"): "B", ("tunable", "parameter"): "B",
    ("fixed", "calculatedParameter"): "C", ("tunable", "calculatedParameter"): "C",
    ("fixed", "local"): "C", ("tunable", "local"): "C",
    ("discrete", "input"): "D", ("continuous", "input"): "D",
    ("discrete", "output"): "E", ("continuous", "output"): "E",
    ("discrete", "local"): "E", ("continuous", "local"): "E",
    ("continuous", "independent"): "F",
}
#: Case -> (default initial, allowed values of initial) (second table of section 2.2.7);
#: in cases D and F the attribute initial must not be given.
INITIAL_VALUES = {
    "A": ("exact", {"exact"}),
    "B": ("exact", {"exact"}),
    "C": ("calculated", {"approx", "calculated"}),
    "D": (None, set()),
    "E": ("calculated", {"exact", "approx", "calculated"}),
    "F": (None, set()),
}
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")

# -- units --------------------------------------------------------------------------------
SI_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")     # the BaseUnit exponents of FMI 2.0
#: Unit symbols the checker reads in unit names ("N.s/m", "kg.m2", "m/s2"):
#: symbol -> (SI exponents, factor to the SI unit).
UNIT_SYMBOLS = {
    "1": ({}, 1.0),
    "kg": ({"kg": 1}, 1.0), "g": ({"kg": 1}, 1e-3), "t": ({"kg": 1}, 1e3),
    "m": ({"m": 1}, 1.0), "km": ({"m": 1}, 1e3), "cm": ({"m": 1}, 1e-2), "mm": ({"m": 1}, 1e-3),
    "s": ({"s": 1}, 1.0), "ms": ({"s": 1}, 1e-3), "min": ({"s": 1}, 60.0), "h": ({"s": 1}, 3600.0),
    "A": ({"A": 1}, 1.0), "K": ({"K": 1}, 1.0), "mol": ({"mol": 1}, 1.0), "cd": ({"cd": 1}, 1.0),
    "rad": ({"rad": 1}, 1.0), "deg": ({"rad": 1}, math.pi / 180.0),
    "N": ({"kg": 1, "m": 1, "s": -2}, 1.0), "kN": ({"kg": 1, "m": 1, "s": -2}, 1e3),
    "Hz": ({"s": -1}, 1.0), "J": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "W": ({"kg": 1, "m": 2, "s": -3}, 1.0), "Pa": ({"kg": 1, "m": -1, "s": -2}, 1.0),
    "bar": ({"kg": 1, "m": -1, "s": -2}, 1e5), "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, 1.0),
}
#: Words by which the description of a Real without a unit declares it dimensionless.
DIMENSIONLESS_WORDS = ("dimensionless", "sign", "ratio", "factor", "fraction", "[-]", "[1]")

# -- the FMI 2.0 co-simulation API ----------------------------------------------------------
FMI2_COMMON = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal", "fmi2GetInteger",
    "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
    "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative")
FMI2_CS = (
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep",
    "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus",
    "fmi2GetStringStatus")
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


@dataclass
class Report:
    """What `inspect_fmu` found in one FMU.

    ``problems`` break compliance (each starts with its rule name); ``notes`` are for the
    reader (dimensionless Reals, flags not exercised); ``messages`` are the FMU's own log
    messages from the runtime checks, as ``"[status] instance: text"``.
    """

    path: Path
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)

    @property
    def compliant(self) -> bool:
        return not self.problems


@dataclass(frozen=True)
class _Var:
    """One ScalarVariable as written, plus its effective initial."""

    index: int                      # 1-based, ModelStructure's index
    name: str
    vr: int | None
    type: str
    causality: str
    variability: str
    initial: str | None             # as declared
    start: str | None
    unit: str | None
    display_unit: str | None
    declared_type: str | None
    description: str
    line: int
    derivative: str | None
    minimum: str | None
    maximum: str | None

    @property
    def effective_initial(self) -> str | None:
        case = INITIAL_CASE.get((self.variability, self.causality))
        if self.initial is not None:
            return self.initial
        return INITIAL_VALUES[case][0] if case else None

    def label(self) -> str:
        return f"'{self.name}' (line {self.line})"


# =========================================================================================
# Static checks
# =========================================================================================
@lru_cache(maxsize=1)
def _fmi2_schema():
    import fmpy
    from lxml import etree

    return etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "schema" / "fmi2" /
                                    "fmi2ModelDescription.xsd"))


def _parse_unit(name: str):
    """(SI exponents, factor) of a unit name made of `UNIT_SYMBOLS`, or None if unreadable.

    The name is numerator[/denominator]... with '.'-separated factors, each a symbol with
    an optional integer exponent: "N.s/m", "kg.m2", "m/s2", "1/s".
    """
    parts = name.split("/")
    exponents: dict[str, int] = {}
    factor = 1.0
    for position, part in enumerate(parts):
        sign = 1 if position == 0 else -1
        for token in part.split("."):
            match = re.fullmatch(r"([A-Za-z]+|1)(-?\d+)?", token)
            if not match or match.group(1) not in UNIT_SYMBOLS:
                return None
            power = sign * int(match.group(2) or 1)
            base, symbol_factor = UNIT_SYMBOLS[match.group(1)]
            for si, e in base.items():
                exponents[si] = exponents.get(si, 0) + e * power
            factor *= symbol_factor ** power
    return {k: e for k, e in exponents.items() if e}, factor


def _read_variables(root) -> list[_Var]:
    variables = []
    model_variables = root.find("ModelVariables")
    if model_variables is None:
        return variables
    for i, sv in enumerate(model_variables.findall("ScalarVariable"), 1):
        typed = next((child for child in sv if child.tag in TYPES), None)
        get = typed.get if typed is not None else (lambda a: None)
        vr = sv.get("valueReference")
        variables.append(_Var(
            index=i, name=sv.get("name", ""), vr=int(vr) if vr and vr.isdigit() else None,
            type=typed.tag if typed is not None else "?",
            causality=sv.get("causality", "local"), variability=sv.get("variability", "continuous"),
            initial=sv.get("initial"), start=get("start"), unit=get("unit"),
            display_unit=get("displayUnit"), declared_type=get("declaredType"),
            description=sv.get("description") or "", line=sv.sourceline or 0,
            derivative=get("derivative"), minimum=get("min"), maximum=get("max")))
    return variables


def _names_and_references(variables) -> list[str]:
    problems = []
    seen: dict[str, _Var] = {}
    for v in variables:
        if v.name in seen:
            problems.append(f"names: variable name {v.label()} is not unique "
                            f"(also at line {seen[v.name].line})")
        seen.setdefault(v.name, v)
    owners: dict[tuple[str, int], _Var] = {}
    for v in variables:
        if v.vr is None:
            problems.append(f"value-references: {v.label()} has no valid valueReference")
            continue
        key = (v.type, v.vr)
        if key in owners:
            problems.append(f"value-references: {v.type} value reference {v.vr} is used by "
                            f"{owners[key].label()} and {v.label()}; the project declares no aliases")
        owners.setdefault(key, v)
    return problems


def _descriptions(root, variables) -> list[str]:
    problems = [f"descriptions: {v.label()} has no description" for v in variables
                if not v.description.strip()]
    if not (root.get("description") or "").strip():
        problems.append("descriptions: fmiModelDescription has no description")
    return problems


def _units(root, variables) -> tuple[list[str], list[str]]:
    problems, notes = [], []
    defined = {}
    definitions = root.find("UnitDefinitions")
    for unit in (definitions.findall("Unit") if definitions is not None else ()):
        name = unit.get("name")
        defined[name] = unit
        base = unit.find("BaseUnit")
        try:
            declared = {k: int(base.get(k, "0")) for k in SI_BASE} if base is not None else {}
            factor = float(base.get("factor", "1")) if base is not None else 1.0
            offset = float(base.get("offset", "0")) if base is not None else 0.0
        except ValueError:
            problems.append(f"units: unit '{name}' (line {unit.sourceline}) has a BaseUnit "
                            f"exponent, factor or offset that is not a number")
            continue
        declared = {k: e for k, e in declared.items() if e}
        parsed = _parse_unit(name)
        if parsed is None:
            problems.append(f"units: unit '{name}' (line {unit.sourceline}) is not a product of "
                            f"known symbols ({', '.join(UNIT_SYMBOLS)}), so its BaseUnit cannot "
                            f"be checked; name units by their SI symbols")
            continue
        exponents, expected_factor = parsed
        if declared != exponents:
            problems.append(f"units: unit '{name}' (line {unit.sourceline}) has BaseUnit "
                            f"{_exponents_text(declared)} but its name means {_exponents_text(exponents)}")
        if not math.isclose(factor, expected_factor, rel_tol=1e-12) or offset != 0.0:
            problems.append(f"units: unit '{name}' (line {unit.sourceline}) has BaseUnit factor "
                            f"{factor:g}, offset {offset:g}; its name means factor "
                            f"{expected_factor:g}, offset 0")
    type_units = {}
    type_definitions = root.find("TypeDefinitions")
    for simple in (type_definitions.findall("SimpleType") if type_definitions is not None else ()):
        real = simple.find("Real")
        if real is not None and real.get("unit"):
            type_units[simple.get("name")] = real.get("unit")
    used = set(type_units.values())
    for v in variables:
        if v.type != "Real":
            continue
        unit = v.unit or type_units.get(v.declared_type)
        if unit:
            used.add(unit)
            if unit not in defined:
                problems.append(f"units: {v.label()} has unit '{unit}', which UnitDefinitions "
                                f"does not define")
            elif v.display_unit and v.display_unit not in {
                    d.get("name") for d in defined[unit].findall("DisplayUnit")}:
                problems.append(f"units: {v.label()} has displayUnit '{v.display_unit}', which "
                                f"unit '{unit}' does not define")
        elif any(word in v.description.lower() for word in DIMENSIONLESS_WORDS):
            notes.append(f"dimensionless Real (no unit, its description says so): {v.name}")
        else:
            problems.append(f"units: Real {v.label()} has no unit and its description does not "
                            f"say it is dimensionless (one of: {', '.join(DIMENSIONLESS_WORDS)}); "
                            f"give it a unit declared in UnitDefinitions")
    for name, unit in defined.items():
        if name not in used:
            problems.append(f"units: unit '{name}' (line {unit.sourceline}) is defined but no "
                            f"variable or type uses it")
    return problems, notes


def _exponents_text(exponents) -> str:
    return "{" + ", ".join(f"{k}={e}" for k, e in sorted(exponents.items())) + "}" if exponents else "{}"


def _start_value_error(v: _Var) -> str | None:
    try:
        if v.type == "Real":
            float(v.start)
        elif v.type in ("Integer", "Enumeration"):
            int(v.start)
        elif v.type == "Boolean" and v.start not in ("true", "false", "1", "0"):
            raise ValueError
    except ValueError:
        return f"start: {v.label()} has start '{v.start}', not a valid {v.type}"
    return None


def _combinations_and_starts(variables) -> list[str]:
    problems = []
    independent = [v for v in variables if v.causality == "independent"]
    if len(independent) > 1:
        problems.append(f"combination: more than one independent variable: "
                        f"{', '.join(v.name for v in independent)}")
    for v in variables:
        if v.variability not in ALLOWED_CAUSALITIES or v.causality not in {
                c for cs in ALLOWED_CAUSALITIES.values() for c in cs}:
            problems.append(f"combination: {v.label()} has unknown causality '{v.causality}' or "
                            f"variability '{v.variability}'")
            continue
        if v.type != "Real" and v.variability == "continuous":
            problems.append(f"combination: {v.label()} is {v.type}; only a Real may be continuous "
                            f"(FMI 2.0 section 2.2.7)")
        if v.causality not in ALLOWED_CAUSALITIES[v.variability]:
            problems.append(f"combination: {v.label()}: causality '{v.causality}' with variability "
                            f"'{v.variability}' is not allowed by FMI 2.0 section 2.2.7; "
                            f"'{v.causality}' allows variability "
                            f"{', '.join(sorted(_CAUSALITY_VARIABILITIES[v.causality]))}")
            continue
        case = INITIAL_CASE[(v.variability, v.causality)]
        default, allowed_initial = INITIAL_VALUES[case]
        if v.initial is not None and v.initial not in allowed_initial:
            allowed = ", ".join(sorted(allowed_initial)) or "none (the attribute must be absent)"
            problems.append(f"combination: {v.label()}: initial='{v.initial}' is not allowed for "
                            f"causality '{v.causality}', variability '{v.variability}' (case {case} "
                            f"of FMI 2.0 section 2.2.7); allowed: {allowed}")
            continue
        initial = v.effective_initial
        if v.start is None and (initial in ("exact", "approx") or v.causality == "input"):
            why = "an input" if v.causality == "input" else f"initial='{initial}'"
            problems.append(f"start: {v.label()} is {why} and must have a start value")
        if v.start is not None and (initial == "calculated" or v.causality == "independent"):
            why = "causality='independent'" if v.causality == "independent" else "initial='calculated'"
            problems.append(f"start: {v.label()} has {why} and must not have a start value "
                            f"(it has start '{v.start}')")
        if v.start is not None:
            error = _start_value_error(v)
            if error:
                problems.append(error)
            elif v.type in ("Real", "Integer"):
                value = float(v.start)
                low = float(v.minimum) if v.minimum is not None else -math.inf
                high = float(v.maximum) if v.maximum is not None else math.inf
                if not low <= value <= high:
                    problems.append(f"start: {v.label()} has start {v.start} outside "
                                    f"[min, max] = [{v.minimum}, {v.maximum}]")
    return problems


#: causality -> the variabilities FMI 2.0 allows with it (the transposed table).
_CAUSALITY_VARIABILITIES = {
    c: {var for var, cs in ALLOWED_CAUSALITIES.items() if c in cs}
    for c in ("parameter", "calculatedParameter", "input", "output", "local", "independent")}


def _indices(unknown, attribute, n, where, problems) -> list[int] | None:
    text = unknown.get(attribute)
    if text is None:
        return None
    try:
        values = [int(t) for t in text.split()]
    except ValueError:
        problems.append(f"model-structure: {where} (line {unknown.sourceline}) has {attribute}="
                        f"'{text}', not a list of indices")
        return []
    for value in values:
        if not 1 <= value <= n:
            problems.append(f"model-structure: {where} (line {unknown.sourceline}) {attribute} "
                            f"refers to index {value}, outside 1..{n}")
    return [value for value in values if 1 <= value <= n]


def _model_structure(root, variables) -> list[str]:
    problems = []
    n = len(variables)
    structure = root.find("ModelStructure")
    if structure is None:
        return ["model-structure: there is no ModelStructure"]
    by_index = {v.index: v for v in variables}

    def unknowns(section):
        node = structure.find(section)
        return node.findall("Unknown") if node is not None else []

    # Outputs: exactly the outputs, in ModelVariables order (FMI 2.0 section 2.2.8).
    outputs = [v.index for v in variables if v.causality == "output"]
    listed = []
    for u in unknowns("Outputs"):
        index = _indices(u, "index", n, "Outputs/Unknown", problems)
        if not index:
            continue
        listed.append(index[0])
        v = by_index[index[0]]
        if v.causality != "output":
            problems.append(f"model-structure: Outputs lists index {index[0]}, {v.label()}, "
                            f"whose causality is '{v.causality}', not output")
        deps = _indices(u, "dependencies", n, f"Outputs/Unknown {index[0]}", problems)
        kinds = u.get("dependenciesKind")
        if kinds is not None and (deps is None or len(kinds.split()) != len(deps)):
            problems.append(f"model-structure: Outputs/Unknown {index[0]} (line {u.sourceline}) "
                            f"has dependenciesKind without matching dependencies")
        states = {int(d.get("index")) for d in unknowns("Derivatives") if d.get("index", "").isdigit()}
        for d in deps or ():
            known = by_index[d]
            if known.causality != "input" and d not in states:
                problems.append(f"model-structure: output {v.label()} depends on index {d}, "
                                f"{known.label()}, which is neither an input nor a state")
    missing = [by_index[i].name for i in outputs if i not in listed]
    if missing:
        problems.append(f"model-structure: outputs missing from ModelStructure/Outputs: "
                        f"{', '.join(missing)}")
    duplicates = sorted({i for i in listed if listed.count(i) > 1})
    if duplicates:
        problems.append(f"model-structure: Outputs lists indices {duplicates} more than once")
    present = [i for i in listed if i in outputs]
    if present != sorted(present):
        problems.append("model-structure: Outputs are not in the order of ModelVariables "
                        f"(indices {present})")

    # Derivatives (none in co-simulation FMUs, checked if present).
    for u in unknowns("Derivatives"):
        index = _indices(u, "index", n, "Derivatives/Unknown", problems)
        if index and by_index[index[0]].derivative is None:
            problems.append(f"model-structure: Derivatives lists {by_index[index[0]].label()}, "
                            f"which has no 'derivative' attribute")

    # InitialUnknowns: outputs with initial approx/calculated, calculatedParameters, and the
    # states and derivatives with initial approx/calculated, in ModelVariables order.
    expected = {v.index for v in variables
                if (v.causality == "output" and v.effective_initial in ("approx", "calculated"))
                or v.causality == "calculatedParameter"}
    for u in unknowns("Derivatives"):
        if u.get("index", "").isdigit() and 1 <= int(u.get("index")) <= n:
            derivative = by_index[int(u.get("index"))]
            for v in (derivative, by_index.get(int(derivative.derivative or 0))):
                if v is not None and v.effective_initial in ("approx", "calculated"):
                    expected.add(v.index)
    initial = []
    for u in unknowns("InitialUnknowns"):
        index = _indices(u, "index", n, "InitialUnknowns/Unknown", problems)
        if not index:
            continue
        initial.append(index[0])
        for d in _indices(u, "dependencies", n, f"InitialUnknowns/Unknown {index[0]}", problems) or ():
            known = by_index[d]
            if known.causality != "input" and known.effective_initial != "exact":
                problems.append(f"model-structure: initial unknown {by_index[index[0]].label()} "
                                f"depends on {known.label()}, which is not known at "
                                f"initialization (an input or initial='exact')")
    if set(initial) != expected:
        absent = sorted(by_index[i].name for i in expected - set(initial))
        extra = sorted(by_index[i].name for i in set(initial) - expected)
        problems.append("model-structure: InitialUnknowns must list the outputs with initial "
                        "approx/calculated and the calculatedParameters"
                        + (f"; missing: {', '.join(absent)}" if absent else "")
                        + (f"; not initial unknowns: {', '.join(extra)}" if extra else ""))
    if initial != sorted(set(initial)):
        problems.append("model-structure: InitialUnknowns are not in ModelVariables order or "
                        "repeat an index")
    return problems


def _default_experiment(root) -> list[str]:
    experiment = root.find("DefaultExperiment")
    if experiment is None:
        return ["default-experiment: there is no DefaultExperiment (the harness needs startTime, "
                "stopTime and stepSize)"]
    problems = []
    values = {}
    for attribute in ("startTime", "stopTime", "stepSize"):
        text = experiment.get(attribute)
        if text is None:
            problems.append(f"default-experiment: DefaultExperiment has no {attribute}")
            continue
        try:
            values[attribute] = float(text)
        except ValueError:
            problems.append(f"default-experiment: {attribute}='{text}' is not a number")
    if values.get("stepSize", 1.0) <= 0 or not math.isfinite(values.get("stepSize", 1.0)):
        problems.append(f"default-experiment: stepSize = {values['stepSize']} must be finite and > 0")
    if "startTime" in values and "stopTime" in values and not values["startTime"] < values["stopTime"]:
        problems.append(f"default-experiment: startTime = {values['startTime']} is not before "
                        f"stopTime = {values['stopTime']}")
    return problems


def _flag(element, name: str) -> bool:
    return (element.get(name) or "false") in ("true", "1")


def _capabilities_and_binary(root, names: set[str], read) -> tuple[list[str], list[str]]:
    problems, notes = [], []
    cs = root.find("CoSimulation")
    if cs is None:
        return ["capabilities: there is no CoSimulation element; the project's FMUs are "
                "co-simulation FMUs"], notes
    identifier = cs.get("modelIdentifier", "")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", identifier):
        problems.append(f"binary: modelIdentifier '{identifier}' is not a C identifier")
    if _flag(cs, "canSerializeFMUstate") and not _flag(cs, "canGetAndSetFMUstate"):
        problems.append("capabilities: canSerializeFMUstate is true but canGetAndSetFMUstate is "
                        "false; serializing needs fmi2GetFMUstate")
    platforms = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2
                        and n.split("/")[2]})
    so = f"binaries/linux64/{identifier}.so"
    if so not in names:
        problems.append(f"binary: {so} is missing; the FMU has binaries for "
                        f"{', '.join(platforms) or 'no platform'}")
    else:
        # The binary may be the project's loader with pythonfmu's next to it (docs/fmus.md).
        binaries = [n for n in names if n.startswith("binaries/linux64/") and n.endswith(".so")]
        if any(b"Py_Initialize" in read(n) for n in binaries) and not _flag(cs, "needsExecutionTool"):
            problems.append("capabilities: the binary calls the Python C API (it needs a Python "
                            "interpreter in the process) but needsExecutionTool is false")
    notes.append(f"binaries for: {', '.join(platforms)}")
    if _flag(cs, "canRunAsynchronuously"):
        notes.append("canRunAsynchronuously is claimed; the checker does not exercise it")
    return problems, notes


def static_problems(path) -> tuple[list[str], list[str]]:
    """(problems, notes) from the FMU file alone: fmpy, the XSD and the project's rules."""
    from fmpy.validation import validate_fmu
    from lxml import etree

    path = Path(path)
    problems: list[str] = []
    notes: list[str] = []
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            if "modelDescription.xml" not in names:
                return ["zip: the FMU has no modelDescription.xml"], notes
            xml = archive.read("modelDescription.xml")
            binaries = {n: archive.read(n) for n in names if n.startswith("binaries/linux64/")}
    except (OSError, zipfile.BadZipFile) as error:
        return [f"zip: cannot read {path}: {error}"], notes
    problems += [f"fmpy: {p}" for p in validate_fmu(str(path))]
    try:
        root = etree.fromstring(xml)
    except etree.XMLSyntaxError as error:
        return problems + [f"xsd: modelDescription.xml is not well-formed XML: {error}"], notes
    schema = _fmi2_schema()
    if root.get("fmiVersion") != "2.0":
        problems.append(f"xsd: fmiVersion is '{root.get('fmiVersion')}', not 2.0")
    elif not schema.validate(root):
        problems += [f"xsd: line {e.line}: {e.message}" for e in schema.error_log]
    variables = _read_variables(root)
    problems += _names_and_references(variables)
    problems += _descriptions(root, variables)
    unit_problems, unit_notes = _units(root, variables)
    problems += unit_problems
    notes += unit_notes
    problems += _combinations_and_starts(variables)
    problems += _model_structure(root, variables)
    problems += _default_experiment(root)
    cap_problems, cap_notes = _capabilities_and_binary(root, names, binaries.__getitem__)
    problems += cap_problems
    notes += cap_notes
    return problems, notes


# =========================================================================================
# Runtime checks (run in a child process by `runtime_report`)
# =========================================================================================
def _phase(text: str) -> None:
    """Mark progress on stderr, so that a crash can be located."""
    sys.stderr.write(f"phase: {text}\n")
    sys.stderr.flush()


class _Instance:
    """One fmpy FMU2Slave with a capturing logger and counting memory callbacks."""

    def __init__(self, md, unzip_dir, name, messages):
        from ctypes import byref

        from fmpy import calloc, free
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

        self.name, self.messages = name, messages
        self.memory_calls = 0
        self.fatal = False          # after fmi2Fatal nothing may be called (pythonfmu: a double free)

        def allocate(n, size):
            self.memory_calls += 1
            return calloc(n, size)

        def release(pointer):
            self.memory_calls += 1
            free(pointer)

        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(allocate)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(release)
        try:
            from fmpy.logging import addLoggerProxy   # formats the variadic message
            addLoggerProxy(byref(self.callbacks))
        except ImportError:   # pragma: no cover - older fmpy
            pass
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir,
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.instantiated = False

    def _log(self, env, instance, status, category, message):
        # fmpy's logger proxy keeps one process-wide target (the last instance's logger),
        # so the instance is named by the FMU's own argument, not by self.
        label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
        name = instance.decode(errors="replace") if instance else "?"
        self.messages.append((status, f"[{label}] {name}: {message.decode(errors='replace')}"))

    def call(self, name: str, *args):
        """(status, result) of an fmpy call; status is an FMI status code."""
        from fmpy.fmi1 import FMICallException

        try:
            return 0, getattr(self.fmu, name)(*args)
        except FMICallException as error:
            self.fatal = self.fatal or error.status == 4
            return error.status, None

    def instantiate(self) -> bool:
        try:
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        except Exception:              # fmpy raises a bare Exception when the component is NULL
            return False
        self.instantiated = True
        return True

    def free(self):
        if self.instantiated and not self.fatal:
            self.instantiated = False
            self.call("terminate")
            self.fmu.fmi2FreeInstance(self.fmu.component)


def _typed_values(instance, variables):
    """The current values of `variables` (fmpy ModelVariables), each read with its type's getter."""
    getters = {"Real": "getReal", "Integer": "getInteger", "Enumeration": "getInteger",
               "Boolean": "getBoolean", "String": "getString"}
    values = {}
    for kind, getter in getters.items():
        group = [v for v in variables if v.type == kind]
        if group:
            status, result = instance.call(getter, [v.valueReference for v in group])
            for v, value in zip(group, result or [None] * len(group)):
                if isinstance(value, bytes):
                    value = value.decode("utf-8", errors="replace")
                values[v.name] = value if status == 0 else f"<fmi2{getter[0].upper()}{getter[1:]} {STATUS[status]}>"
    return values


def _declared_start(v):
    if v.type == "Real":
        return float(v.start)
    if v.type in ("Integer", "Enumeration"):
        return int(v.start)
    if v.type == "Boolean":
        return v.start in ("true", "1", True)
    return v.start


def _excite(instance, md, k) -> int:
    """Set every Real input for step k: start * (1 + 0.01 p) + 0.01 p, p in {-1, -1/3, 1/3, 1}.

    A small deterministic excitation, so that a stateful FMU leaves its equilibrium and
    a comparison of two runs means something. Returns the status of fmi2SetReal.
    """
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    if not inputs:
        return 0
    p = ((k % 4) - 1.5) / 1.5
    values = [float(v.start or 0.0) * (1.0 + 0.01 * p) + 0.01 * p for v in inputs]
    return instance.call("setReal", [v.valueReference for v in inputs], values)[0]


def _run(instance, md, steps, h, t0, problems, label):
    """setupExperiment, initialize, `steps` excited steps of h; the Real outputs after each."""
    stop = md.defaultExperiment.stopTime if md.defaultExperiment else None
    for call, args in (("setupExperiment", (None, t0, float(stop) if stop else None)),
                       ("enterInitializationMode", ()), ("exitInitializationMode", ())):
        status, _ = instance.call(call, *args)
        if status:
            problems.append(f"runtime: {label}: fmi2{call[0].upper()}{call[1:]} returned {STATUS[status]}")
            return None
    outputs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    vrs = [v.valueReference for v in outputs]
    trace = []
    for k in range(steps):
        if _excite(instance, md, k):
            problems.append(f"runtime: {label}: fmi2SetReal of the inputs returned an error")
            return None
        status, _ = instance.call("doStep", t0 + k * h, h)
        if status:
            problems.append(f"runtime: {label}: fmi2DoStep at t = {t0 + k * h:g} s returned "
                            f"{STATUS[status]}")
            return None
        status, values = instance.call("getReal", vrs)
        if status:
            problems.append(f"runtime: {label}: fmi2GetReal of the outputs returned {STATUS[status]}")
            return None
        bad = [v.name for v, x in zip(outputs, values) if not math.isfinite(x)]
        if bad:
            problems.append(f"runtime: {label}: non-finite outputs after step {k + 1}: {', '.join(bad)}")
            return None
        trace.append(list(values))
    return trace


def _first_messages(messages, n: int = 3) -> str:
    more = f" | ... and {len(messages) - n} more" if len(messages) > n else ""
    return " | ".join(messages[:n]) + more


def _first_difference(a, b, names) -> str:
    for k, (row_a, row_b) in enumerate(zip(a, b)):
        for name, x, y in zip(names, row_a, row_b):
            if x != y:
                return f"{name} at step {k + 1}: {x!r} vs {y!r}"
    return "different lengths"


def runtime_checks(path) -> dict:
    """The runtime checks, in this process; ``{"problems", "notes", "messages"}``.

    Use `runtime_report`, which runs this in a child process.
    """
    import ctypes
    import shutil

    from fmpy import extract, read_model_description

    problems: list[str] = []
    notes: list[str] = []
    messages: list[tuple[int, str]] = []
    md = read_model_description(str(path), validate=False)
    cs = md.coSimulation
    if cs is None:
        return {"problems": ["runtime: no CoSimulation interface to run"], "notes": [], "messages": []}
    unzip_dir = extract(str(path))
    instances: list[_Instance] = []
    try:
        _phase("loading the binary")
        so = Path(unzip_dir, "binaries", "linux64", f"{cs.modelIdentifier}.so")
        library = ctypes.CDLL(str(so))
        missing = [f for f in FMI2_COMMON + FMI2_CS if not hasattr(library, f)]
        if missing:
            return {"problems": [f"binary: {so.name} does not export {', '.join(missing)}"],
                    "notes": notes, "messages": []}
        experiment = md.defaultExperiment
        t0 = float(experiment.startTime or 0.0) if experiment else 0.0
        h = float(experiment.stepSize) if experiment and experiment.stepSize else 1e-3
        names = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]

        a = _Instance(md, unzip_dir, "check_a", messages)
        instances.append(a)
        version, platform = a.fmu.getVersion(), a.fmu.getTypesPlatform()
        if version != "2.0" or platform != "default":
            problems.append(f"binary: fmi2GetVersion = '{version}', fmi2GetTypesPlatform = "
                            f"'{platform}'; expected '2.0' and 'default'")
        _phase("fmi2Instantiate")
        if not a.instantiate():
            problems.append("runtime: fmi2Instantiate returned NULL")
            return {"problems": problems, "notes": notes, "messages": [m for _, m in messages]}

        _phase("start values after fmi2Instantiate")
        declared = [v for v in md.modelVariables if v.start is not None]
        actual = _typed_values(a, declared)
        for v in declared:
            expected = _declared_start(v)
            if actual.get(v.name) != expected:
                problems.append(f"start: '{v.name}' declares start {v.start!r} but after "
                                f"fmi2Instantiate the FMU reports {actual.get(v.name)!r}")

        _phase(f"smoke test: initialization and {SMOKE_STEPS} steps of {h:g} s")
        first = _run(a, md, SMOKE_STEPS, h, t0, problems, "smoke test")
        errors = [m for status, m in messages if status >= 3]
        if errors:
            problems.append("runtime: the FMU logged errors with its default parameters: "
                            + _first_messages(errors))
        if first is None or errors:
            return {"problems": problems, "notes": notes, "messages": [m for _, m in messages]}

        if cs.canHandleVariableCommunicationStepSize:
            _phase("two steps of different sizes")
            t = t0 + SMOKE_STEPS * h
            for start, size in ((t, h / 2), (t + h / 2, 2 * h)):
                status, _ = a.call("doStep", start, size)
                if status:
                    problems.append(f"capabilities: canHandleVariableCommunicationStepSize is true "
                                    f"but fmi2DoStep(t = {start:g}, h = {size:g}) returned "
                                    f"{STATUS[status]}")
                    break
        else:
            notes.append("canHandleVariableCommunicationStepSize is false: only the default step used")

        problems += _optional_capabilities(a, md)

        if not cs.canBeInstantiatedOnlyOncePerProcess:
            _phase("a second instance while the first is alive")
            b = _Instance(md, unzip_dir, "check_b", messages)
            instances.append(b)
            if not b.instantiate():
                problems.append("capabilities: canBeInstantiatedOnlyOncePerProcess is false but a "
                                "second fmi2Instantiate returned NULL")
            else:
                second = _run(b, md, SMOKE_STEPS, h, t0, problems, "second instance")
                if second is not None and second != first:
                    problems.append("capabilities: a second instance, alive with the first, does "
                                    "not reproduce the first one's run: "
                                    + _first_difference(first, second, names))
                if second is not None and cs.canGetAndSetFMUstate:
                    _phase("fmi2GetFMUstate / fmi2SetFMUstate")
                    problems += _state_problems(b, a, md, h, t0 + SMOKE_STEPS * h,
                                                cs.canSerializeFMUstate, messages, notes)
        elif cs.canGetAndSetFMUstate:
            notes.append("canGetAndSetFMUstate not exercised: one instance per process only")
        if not cs.canGetAndSetFMUstate:
            notes.append("canGetAndSetFMUstate is false: fmi2GetFMUstate not called")

        _phase("fmi2Reset")
        status, _ = a.call("reset") if not a.fatal else (0, None)
        if a.fatal:
            notes.append("fmi2Reset not exercised: check_a returned fmi2Fatal before")
        elif status:
            problems.append(f"reset: fmi2Reset returned {STATUS[status]}")
        else:
            again = _run(a, md, SMOKE_STEPS, h, t0, problems, "after fmi2Reset")
            if again is not None and again != first:
                problems.append("reset: after fmi2Reset the FMU does not reproduce its first run: "
                                + _first_difference(first, again, names))

        _phase("fmi2Terminate / fmi2FreeInstance")
        for instance in instances:
            if instance.fatal:          # pythonfmu released its objects already
                notes.append(f"{instance.name} not freed after fmi2Fatal (pythonfmu 0.7 would "
                             f"release its objects twice)")
                instance.instantiated = False
                continue
            status, _ = instance.call("terminate")
            if status:
                problems.append(f"runtime: {instance.name}: fmi2Terminate returned {STATUS[status]}")
            instance.instantiated = False
            instance.fmu.fmi2FreeInstance(instance.fmu.component)
        calls = sum(i.memory_calls for i in instances)
        if cs.canNotUseMemoryManagementFunctions and calls:
            problems.append(f"capabilities: canNotUseMemoryManagementFunctions is true but the "
                            f"FMU called allocateMemory/freeMemory {calls} times")
        errors = [m for status, m in messages if status >= 3]
        if errors:
            problems.append("runtime: the FMU logged errors: " + _first_messages(errors))
        _phase("done")
        return {"problems": problems, "notes": notes, "messages": [m for _, m in messages]}
    finally:
        for instance in instances:
            if instance.instantiated:
                instance.free()
        shutil.rmtree(unzip_dir, ignore_errors=True)


def _optional_capabilities(instance, md) -> list[str]:
    """Call the functions that canInterpolateInputs, maxOutputDerivativeOrder and
    providesDirectionalDerivative promise; each must return fmi2OK."""
    cs = md.coSimulation
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    calls = []
    if cs.canInterpolateInputs and inputs:
        calls.append(("canInterpolateInputs", "setRealInputDerivatives",
                      (inputs, [1] * len(inputs), [0.0] * len(inputs))))
    if (cs.maxOutputDerivativeOrder or 0) >= 1 and outputs:
        calls.append(("maxOutputDerivativeOrder", "getRealOutputDerivatives", (outputs, [1] * len(outputs))))
    if getattr(cs, "providesDirectionalDerivative", False) and inputs and outputs:
        calls.append(("providesDirectionalDerivative", "getDirectionalDerivative",
                      (outputs, inputs[:1], [1.0])))
    problems = []
    for flag, function, args in calls:
        _phase(f"{flag}: {function}")
        status, _ = instance.call(function, *args)
        if status:
            problems.append(f"capabilities: {flag} is claimed but fmi2{function[0].upper()}"
                            f"{function[1:]} returned {STATUS[status]}")
    return problems


def _state_problems(instance, other, md, h, t, serialize, messages, notes) -> list[str]:
    """Get the state, step 5 times, set it back, step again: the same outputs, bit for bit.

    With canSerializeFMUstate also: the same through serialize/deserialize, in this
    instance and in `other` (another instance of the FMU, initialized with the same
    parameters); and bytes that are no FMU state must be refused without fmi2Fatal
    (`_refusal_problems`).
    """
    problems = []
    vrs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]

    def steps(fmu, start):
        rows = []
        for k in range(5):
            if _excite(fmu, md, k) or fmu.call("doStep", start + k * h, h)[0]:
                return None
            rows.append(fmu.call("getReal", vrs)[1])
        return rows

    status, state = instance.call("getFMUstate")
    if status:
        return [f"capabilities: canGetAndSetFMUstate is true but fmi2GetFMUstate returned {STATUS[status]}"]
    ahead = steps(instance, t)
    status, _ = instance.call("setFMUstate", state)
    if status:
        problems.append(f"capabilities: fmi2SetFMUstate returned {STATUS[status]}")
    elif ahead is not None and steps(instance, t) != ahead:
        problems.append("capabilities: after fmi2SetFMUstate the FMU does not repeat the steps "
                        "taken from that state")
    if serialize and not instance.fatal:
        status, data = instance.call("serializeFMUstate", state)
        if status:
            problems.append(f"capabilities: canSerializeFMUstate is true but fmi2SerializeFMUstate "
                            f"returned {STATUS[status]}")
        else:
            for fmu, where in ((instance, ""), (other, " in another instance")):
                if fmu is None or fmu.fatal:
                    continue
                _phase(f"fmi2DeSerializeFMUstate / fmi2SetFMUstate{where}")
                status, copy = fmu.call("deSerializeFMUstate", data)
                if status or fmu.call("setFMUstate", copy)[0] or steps(fmu, t) != ahead:
                    problems.append(f"capabilities: a de-serialized FMU state{where} does not "
                                    f"repeat the steps taken from the original state")
                if not status and not fmu.fatal:
                    fmu.call("freeFMUstate", copy)
            if not instance.fatal:
                _phase("fmi2DeSerializeFMUstate of bytes that are no FMU state")
                problems += _refusal_problems(instance, state, lambda: steps(instance, t), ahead,
                                              messages, notes)
    if not instance.fatal:
        instance.call("freeFMUstate", state)
    return problems


#: Bytes that are no serialized FMU state, for `_refusal_problems`.
NOT_A_STATE = b"this is not a serialized FMU state \x00\xff\x7f"


def _refusal_problems(instance, state, steps, ahead, messages, notes) -> list[str]:
    """fmi2DeSerializeFMUstate (and fmi2SetFMUstate) of `NOT_A_STATE`: refused by an error
    status or a logged error, not fmi2Fatal nor a crash; afterwards the valid `state` is
    set and must still repeat `ahead`. The refusal's messages are expected, so their status
    is lowered to ok (they stay in the report's messages)."""
    n = len(messages)
    status, junk = instance.call("deSerializeFMUstate", NOT_A_STATE)
    how = f"fmi2DeSerializeFMUstate returned {STATUS[status]}"
    if status == 0:
        status, _ = instance.call("setFMUstate", junk)
        how = f"fmi2DeSerializeFMUstate returned ok, fmi2SetFMUstate {STATUS[status]}"
        if not instance.fatal:
            instance.call("freeFMUstate", junk)
    if instance.fatal:
        return [f"capabilities: {len(NOT_A_STATE)} bytes that are no FMU state: {how}; refuse "
                f"them with fmi2Error or a logged error, so that the instance stays usable"]
    logged = [m for s, m in messages[n:] if s >= 3]
    if not status and not logged:
        return [f"capabilities: {len(NOT_A_STATE)} bytes that are no FMU state were accepted: "
                f"{how} and no error was logged"]
    messages[n:] = [(min(s, 0), m) for s, m in messages[n:]]
    notes.append(f"bytes that are no FMU state are refused ({how}): "
                 + (logged[0] if logged else "no message"))
    if instance.call("setFMUstate", state)[0] or steps() != ahead:
        return ["capabilities: after refusing bytes that are no FMU state, fmi2SetFMUstate of a "
                "valid state does not repeat the steps taken from it"]
    return []


def _child_main() -> None:
    """Entry point of the child process: run the runtime checks, print one result line.

    No exit work-around is needed: the project's FMUs carry the loader that fixes
    pythonfmu 0.7.0's abort at exit (build_fmu.install_loader). An FMU without it may
    still abort the child after the result line, which reads as a crash of the FMU.
    """
    result = runtime_checks(sys.argv[1])
    sys.stdout.flush()
    sys.stdout.write(_RESULT + json.dumps(result) + "\n")
    sys.stdout.flush()


def runtime_report(path, timeout: float = RUNTIME_TIMEOUT) -> dict:
    """`runtime_checks` in a child process: a crash of the FMU becomes a problem."""
    code = ("import sys; sys.path.insert(0, sys.argv.pop(1)); "
            "from harness.check import _child_main; _child_main()")
    try:
        done = subprocess.run([sys.executable, "-c", code, str(ROOT), str(Path(path).resolve())],
                              capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired as error:
        phases = [line for line in (error.stderr or b"").decode(errors="replace").splitlines()
                  if line.startswith("phase: ")]
        return {"problems": [f"runtime: no answer within {timeout:g} s; last "
                             f"{phases[-1] if phases else 'phase: none'}"], "notes": [], "messages": []}
    results = [line[len(_RESULT):] for line in done.stdout.splitlines() if line.startswith(_RESULT)]
    if done.returncode == 0 and results:
        return json.loads(results[-1])
    phases = [line[len("phase: "):] for line in done.stderr.splitlines() if line.startswith("phase: ")]
    how = (f"was killed by {signal.Signals(-done.returncode).name}" if done.returncode < 0
           else f"exited with status {done.returncode}")
    tail = " | ".join(line for line in done.stderr.splitlines()[-6:] if not line.startswith("phase: "))
    return {"problems": [f"runtime: the host process {how} during: "
                         f"{phases[-1] if phases else 'start-up'}" + (f" ({tail})" if tail else "")],
            "notes": [], "messages": []}


# =========================================================================================
# API and command line
# =========================================================================================
def inspect_fmu(path, runtime: bool = True, timeout: float = RUNTIME_TIMEOUT) -> Report:
    """Every check on one FMU (`runtime=False`: the static checks only)."""
    report = Report(Path(path))
    report.problems, report.notes = static_problems(path)
    if runtime:
        if any(p.startswith(("zip:", "binary:")) for p in report.problems):
            report.notes.append("runtime checks skipped: no loadable linux64 binary")
        else:
            result = runtime_report(path, timeout)
            report.problems += result["problems"]
            report.notes += result["notes"]
            report.messages = result["messages"]
    return report


def check_fmu(path, runtime: bool = True) -> list[str]:
    """The compliance problems of one FMU, each starting with its rule name; [] if compliant.

    Parameters
    ----------
    path : str or Path
        The .fmu file.
    runtime : bool, default True
        Also load the FMU and run it (in a child process); False: the file only.

    Returns
    -------
    list of str
        Problems such as ``"units: unit 'm/s' (line 12) is defined but no variable or type
        uses it"``.
    """
    return inspect_fmu(path, runtime).problems


def check_structure(path) -> list[str]:
    """The problems of a system structure file, each starting with ``structure:``; [] if
    it is valid: an SSP archive's SSD against the SSP 1.0 schemas and what
    `harness.structure.read` checks (parameter values the scenario mapping reproduces),
    then against the components' FMUs: each FMU present, each connection from a Real
    output to a Real input, each value set on a parameter or an input. An archive is
    extracted within the reader's limits (`harness.structure.fmu_directory`)."""
    from fmpy import read_model_description

    from harness.definition.config import ConfigError
    from harness.structure import fmu_directory, read
    from harness.engine.system import split

    problems, variables = [], {}
    try:
        st = read(path)
        with fmu_directory(st) as directory:
            for c in st.system.components:
                fmu = Path(directory) / c.fmu
                if not fmu.is_file():
                    problems.append(f"structure: {path}: component {c.name}: no FMU {c.fmu}")
                    continue
                variables[c.name] = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
    except (ConfigError, FileNotFoundError, KeyError, ValueError) as error:
        return [f"structure: {error}"]

    def check(qualified, causalities, real):
        component, name = split(qualified)
        if component not in variables:            # its missing FMU is reported already
            return
        v = variables[component].get(name)
        if v is None or v.causality not in causalities or (real and v.type != "Real"):
            found = f"a {v.type} {v.causality}" if v is not None else "not a variable"
            problems.append(f"structure: {path}: {qualified} is {found} of {component}'s FMU; "
                            f"allowed: a {'Real ' if real else ''}{' or '.join(causalities)}")

    for c in st.system.connections:
        check(c.source, ("output",), True)
        check(c.destination, ("input",), True)
    for component, values in st.parameters.items():
        for name in values:
            check(f"{component}.{name}", ("parameter", "input"), False)
    return problems


def _fmu_paths(args) -> list[Path]:
    paths = []
    for item in args.paths or [args.fmus]:
        item = Path(item)
        paths += (sorted(item.glob("*.fmu")) + sorted(item.glob("*.ssp"))
                  + sorted(item.glob("OspSystemStructure.xml"))) if item.is_dir() else [item]
    return paths


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the checker's arguments (FMU paths, ``--fmus``, ``--static-only``, ``--messages``).

    ``--fmus`` is kept if the parser has it already (``python -m harness``'s subcommands).
    """
    parser.add_argument("paths", nargs="*", metavar="FMU",
                        help="FMU files, system structure files (.ssp, OspSystemStructure.xml) "
                             "or directories of them (default: --fmus)")
    try:
        parser.add_argument("--fmus", type=Path, default=DEFAULT_FMUS,
                            help=f"directory with the FMUs when no FMU is named (default: {DEFAULT_FMUS})")
    except argparse.ArgumentError:       # added by the caller already
        pass
    parser.add_argument("--static-only", action="store_true",
                        help="check the files only; do not load and run the FMUs")
    parser.add_argument("--messages", action="store_true",
                        help="print the FMUs' log messages from the runtime checks")


def run(args) -> int:
    """Check the FMUs named by `args` (from `add_arguments`); 0 if all are compliant, else 1."""
    from harness.structure import is_structure_file

    paths = _fmu_paths(args)
    if not paths:
        print(f"no FMU found in {', '.join(map(str, args.paths or [args.fmus]))}", file=sys.stderr)
        return 1
    failed = 0
    for path in paths:
        if not path.is_file():
            print(f"{path}: no such file", file=sys.stderr)
            failed += 1
            continue
        if is_structure_file(path):
            problems = check_structure(path)
            print(f"{path}: {'valid' if not problems else f'{len(problems)} problem(s)'}")
            for problem in problems:
                print(f"  problem: {problem}")
            failed += bool(problems)
            continue
        report = inspect_fmu(path, runtime=not args.static_only)
        verdict = "compliant" if report.compliant else f"{len(report.problems)} problem(s)"
        print(f"{path}: {verdict}")
        for problem in report.problems:
            print(f"  problem: {problem}")
        for note in report.notes:
            print(f"  note: {note}")
        if args.messages:
            for message in report.messages:
                print(f"  message: {message}")
        failed += not report.compliant
    return 1 if failed else 0


EPILOG = """\
examples:
  python -m harness.check build/fmus/*.fmu
  python -m harness.check --fmus build/fmus --messages
  python -m harness.check --static-only my_copy.fmu
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness.check", epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     description="FMI 2.0 compliance of the project's FMUs: fmpy "
                                                 "validation, the FMI 2.0 schema, the project's "
                                                 "rules and a run of each FMU.")
    add_arguments(parser)
    return run(parser.parse_args(argv))

