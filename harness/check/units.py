"""The ``units`` rule. FMI 2.0 itself: every unit a variable or type uses is defined in
UnitDefinitions, and a displayUnit is one of its unit's (problems). The project's
conventions (warnings, `units` says how to meet them): each unit's BaseUnit agrees with its
name read as SI symbols, every defined unit is used, and a Real without a unit says in its
description, by a whole word, that it is dimensionless."""
from __future__ import annotations

import math
import re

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
#: Words by which the description of a Real without a unit declares it dimensionless,
#: matched as whole words ("acceleration" contains "ratio" and says nothing of the kind).
DIMENSIONLESS_WORDS = ("dimensionless", "sign", "ratio", "factor", "fraction", "[-]", "[1]")
#: How a pythonfmu 0.7 slave meets the unit convention: its variables take no unit.
PYTHONFMU_UNITS = ("pythonfmu 0.7's Real takes no unit and it writes no UnitDefinitions: add them by "
                   "overriding the slave's to_xml (as fmu_src/semiactive/fmi/description.py does), or "
                   "say 'dimensionless' in the description (description=...) of a Real that has none")


def says_dimensionless(description: str) -> bool:
    """Whether `description` declares a Real dimensionless: one of `DIMENSIONLESS_WORDS` as
    a whole word (or the literal "[-]" or "[1]")."""
    text = description.lower()
    words = set(re.findall(r"[a-z]+", text))
    return any(word in words if word.isalpha() else word in text for word in DIMENSIONLESS_WORDS)


def parse_unit(name: str):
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


def _exponents_text(exponents) -> str:
    return "{" + ", ".join(f"{k}={e}" for k, e in sorted(exponents.items())) + "}" if exponents else "{}"


def units(root, variables) -> tuple[list[str], list[str], list[str]]:
    """(problems, warnings, notes) of the ``units`` rule; `variables` from `read_variables`."""
    problems, warnings, notes = [], [], []
    defined = {}
    without = []                    # Reals with no unit whose description does not say why
    definitions = root.find("UnitDefinitions")
    for unit in (definitions.findall("Unit") if definitions is not None else ()):
        defined[unit.get("name")] = unit
        warnings += _base_unit_problems(unit)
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
        elif says_dimensionless(v.description):
            notes.append(f"dimensionless Real (no unit, its description says so): {v.name}")
        else:
            without.append(v)
    if without:
        words = f"(one of the words {', '.join(DIMENSIONLESS_WORDS)})"
        what = (f"Real {without[0].label()} has no unit and its description does not say it is "
                f"dimensionless {words}" if len(without) == 1 else
                f"{len(without)} Reals have no unit and no description saying they are dimensionless "
                f"{words}: {', '.join(v.label() for v in without)}")
        warnings.append(f"units: {what}; give each a unit declared in UnitDefinitions; {PYTHONFMU_UNITS}")
    for name, unit in defined.items():
        if name not in used:
            warnings.append(f"units: unit '{name}' (line {unit.sourceline}) is defined but no "
                            f"variable or type uses it")
    return problems, warnings, notes


def _base_unit_problems(unit) -> list[str]:
    """A Unit element's BaseUnit (exponents, factor, offset) against its name."""
    name = unit.get("name")
    base = unit.find("BaseUnit")
    try:
        declared = {k: int(base.get(k, "0")) for k in SI_BASE} if base is not None else {}
        factor = float(base.get("factor", "1")) if base is not None else 1.0
        offset = float(base.get("offset", "0")) if base is not None else 0.0
    except ValueError:
        return [f"units: unit '{name}' (line {unit.sourceline}) has a BaseUnit "
                f"exponent, factor or offset that is not a number"]
    declared = {k: e for k, e in declared.items() if e}
    parsed = parse_unit(name)
    if parsed is None:
        return [f"units: unit '{name}' (line {unit.sourceline}) is not a product of "
                f"known symbols ({', '.join(UNIT_SYMBOLS)}), so its BaseUnit cannot "
                f"be checked; name units by their SI symbols"]
    problems = []
    exponents, expected_factor = parsed
    if declared != exponents:
        problems.append(f"units: unit '{name}' (line {unit.sourceline}) has BaseUnit "
                        f"{_exponents_text(declared)} but its name means {_exponents_text(exponents)}")
    if not math.isclose(factor, expected_factor, rel_tol=1e-12) or offset != 0.0:
        problems.append(f"units: unit '{name}' (line {unit.sourceline}) has BaseUnit factor "
                        f"{factor:g}, offset {offset:g}; its name means factor "
                        f"{expected_factor:g}, offset 0")
    return problems
