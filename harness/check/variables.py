"""The ScalarVariables of a model description and their rules: ``names``,
``value-references``, ``combination`` (FMI 2.0 section 2.2.7) and ``start`` (FMI 2.0:
problems) and ``descriptions`` (the project's convention: warnings). Each function returns
its messages, each starting with its rule name."""
from __future__ import annotations

import math
from dataclasses import dataclass

from harness.check.fmi2 import ALLOWED_CAUSALITIES, CAUSALITY_VARIABILITIES, INITIAL_CASE, INITIAL_VALUES, TYPES
from harness.engine.fmi2 import effective_initial


@dataclass(frozen=True)
class Var:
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
        return effective_initial(self.variability, self.causality, self.initial)

    def label(self) -> str:
        return f"'{self.name}' (line {self.line})"


def read_variables(root) -> list[Var]:
    """The ScalarVariables of the parsed modelDescription.xml `root` (an lxml element)."""
    variables = []
    model_variables = root.find("ModelVariables")
    if model_variables is None:
        return variables
    for i, sv in enumerate(model_variables.findall("ScalarVariable"), 1):
        typed = next((child for child in sv if child.tag in TYPES), None)
        get = typed.get if typed is not None else (lambda a: None)
        vr = sv.get("valueReference")
        variables.append(Var(
            index=i, name=sv.get("name", ""), vr=int(vr) if vr and vr.isdigit() else None,
            type=typed.tag if typed is not None else "?",
            causality=sv.get("causality", "local"), variability=sv.get("variability", "continuous"),
            initial=sv.get("initial"), start=get("start"), unit=get("unit"),
            display_unit=get("displayUnit"), declared_type=get("declaredType"),
            description=sv.get("description") or "", line=sv.sourceline or 0,
            derivative=get("derivative"), minimum=get("min"), maximum=get("max")))
    return variables


def names_and_references(variables) -> list[str]:
    """Unique names; unique value references per type (the project declares no aliases)."""
    problems = []
    seen: dict[str, Var] = {}
    for v in variables:
        if v.name in seen:
            problems.append(f"names: variable name {v.label()} is not unique "
                            f"(also at line {seen[v.name].line})")
        seen.setdefault(v.name, v)
    owners: dict[tuple[str, int], Var] = {}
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


def descriptions(root, variables) -> list[str]:
    """The project's convention (warnings): every variable and the model have a description."""
    missing = [v for v in variables if not v.description.strip()]
    warnings = []
    how = ("with pythonfmu 0.7 pass description=... to each variable (Real(name, description=...)) "
           "and set the slave class's description attribute")
    if missing:
        what = (f"{missing[0].label()} has no description" if len(missing) == 1 else
                f"{len(missing)} variables have no description: {', '.join(v.label() for v in missing)}")
        warnings.append(f"descriptions: {what}; {how}")
    if not (root.get("description") or "").strip():
        warnings.append(f"descriptions: fmiModelDescription has no description; {how}")
    return warnings


def _start_value_error(v: Var) -> str | None:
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


def combinations_and_starts(variables) -> list[str]:
    """Causality x variability and initial by the tables of FMI 2.0 section 2.2.7; start
    values where required, none where forbidden, parseable and inside [min, max]."""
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
                            f"{', '.join(sorted(CAUSALITY_VARIABILITIES[v.causality]))}")
            continue
        case = INITIAL_CASE[(v.variability, v.causality)]
        default, allowed_initial = INITIAL_VALUES[case]
        if v.initial is not None and v.initial not in allowed_initial:
            allowed = ", ".join(sorted(allowed_initial)) or "none (the attribute must be absent)"
            problems.append(f"combination: {v.label()}: initial='{v.initial}' is not allowed for "
                            f"causality '{v.causality}', variability '{v.variability}' (case {case} "
                            f"of FMI 2.0 section 2.2.7); allowed: {allowed}")
            continue
        problems += _start_problems(v)
    return problems


def _start_problems(v: Var) -> list[str]:
    """The ``start`` rules of one variable whose combination is allowed."""
    problems = []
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
