"""The static checks: what the FMU file alone shows (`static_problems`). fmpy's validation,
the FMI 2.0 schema, and the rules on the model description (variables, units,
ModelStructure: their own modules; DefaultExperiment, the capability flags and the
binary: here). What FMI 2.0 forbids is a problem; what only the project's conventions ask
for (units, descriptions, a DefaultExperiment) is a warning that says how to meet it with
pythonfmu 0.7."""
from __future__ import annotations

import math
import re
import zipfile
from pathlib import Path

from harness.check.fmi2 import fmi2_schema
from harness.check.model_structure import model_structure
from harness.check.units import units
from harness.check.variables import combinations_and_starts, descriptions, names_and_references, read_variables

#: How a pythonfmu 0.7 slave declares its DefaultExperiment.
PYTHONFMU_EXPERIMENT = ("with pythonfmu 0.7 give the slave class default_experiment = "
                        "DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3) "
                        "(from pythonfmu.default_experiment import DefaultExperiment)")
#: fmpy's messages that a rule of the checker's reports as well, with more detail and the
#: way to meet it: the start of fmpy's text -> (the rule, a fragment of its text). Said
#: once, by the rule.
_SAID_BY_A_RULE = {"ModelStructure/InitialUnknowns": ("model-structure:", "InitialUnknowns"),
                   "ModelStructure/Outputs must": ("model-structure:", "Outputs"),
                   'The unit "': ("units:", "which UnitDefinitions does not define"),
                   'The display unit "': ("units:", "displayUnit")}


def default_experiment(root) -> tuple[list[str], list[str]]:
    """(problems, warnings): a DefaultExperiment (optional in FMI 2.0, so its absence or a
    missing attribute is a warning) with numbers, startTime < stopTime and a finite
    stepSize > 0."""
    experiment = root.find("DefaultExperiment")
    if experiment is None:
        return [], ["default-experiment: there is no DefaultExperiment (optional in FMI 2.0; the "
                    "project's FMUs declare one so that a host such as fmpy simulate runs them with "
                    f"their start, stop and step without being told; the runtime checks use t = 0 and "
                    f"a step of 1 ms); {PYTHONFMU_EXPERIMENT}"]
    problems, warnings = [], []
    values = {}
    for attribute in ("startTime", "stopTime", "stepSize"):
        text = experiment.get(attribute)
        if text is None:
            warnings.append(f"default-experiment: DefaultExperiment has no {attribute}; "
                            f"{PYTHONFMU_EXPERIMENT}")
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
    return problems, warnings


def _flag(element, name: str) -> bool:
    return (element.get(name) or "false") in ("true", "1")


def capabilities_and_binary(root, names: set[str], read) -> tuple[list[str], list[str]]:
    """(problems, notes) of the flags claimed in the XML and of the archive's binaries.

    Parameters
    ----------
    root : lxml element
        The parsed modelDescription.xml.
    names : set of str
        The archive's member names.
    read : callable
        The content of a member under binaries/linux64/, by name.
    """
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


def static_problems(path) -> tuple[list[str], list[str], list[str]]:
    """(problems, warnings, notes) from the FMU file alone: fmpy, the XSD and the rules.

    Problems break FMI 2.0; warnings miss a convention of the project's; each is said once
    (fmpy's message is left out where a rule of the checker's says the same).
    """
    from fmpy.validation import validate_fmu
    from lxml import etree

    path = Path(path)
    problems: list[str] = []
    warnings: list[str] = []
    notes: list[str] = []
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
            if "modelDescription.xml" not in names:
                return ["zip: the FMU has no modelDescription.xml"], warnings, notes
            xml = archive.read("modelDescription.xml")
            binaries = {n: archive.read(n) for n in names if n.startswith("binaries/linux64/")}
    except (OSError, zipfile.BadZipFile) as error:
        return [f"zip: cannot read {path}: {error}"], warnings, notes
    fmpy_problems = validate_fmu(str(path))
    try:
        root = etree.fromstring(xml)
    except etree.XMLSyntaxError as error:
        return ([f"fmpy: {p}" for p in fmpy_problems]
                + [f"xsd: modelDescription.xml is not well-formed XML: {error}"], warnings, notes)
    schema = fmi2_schema()
    if root.get("fmiVersion") != "2.0":
        problems.append(f"xsd: fmiVersion is '{root.get('fmiVersion')}', not 2.0")
    elif not schema.validate(root):
        problems += [f"xsd: line {e.line}: {e.message}" for e in schema.error_log]
    variables = read_variables(root)
    problems += names_and_references(variables)
    warnings += descriptions(root, variables)
    unit_problems, unit_warnings, unit_notes = units(root, variables)
    problems += unit_problems
    warnings += unit_warnings
    notes += unit_notes
    problems += combinations_and_starts(variables)
    problems += model_structure(root, variables)
    experiment_problems, experiment_warnings = default_experiment(root)
    problems += experiment_problems
    warnings += experiment_warnings
    cap_problems, cap_notes = capabilities_and_binary(root, names, binaries.__getitem__)
    problems += cap_problems
    notes += cap_notes
    fmpy_problems = [p for p in fmpy_problems if not any(
        p.startswith(theirs) and any(q.startswith(rule) and fragment in q for q in problems)
        for theirs, (rule, fragment) in _SAID_BY_A_RULE.items())]
    return [f"fmpy: {p}" for p in fmpy_problems] + problems, warnings, notes
