"""What the structure files share: their names, the values as XML text, the bounds on
reading one, the FMUs' interfaces the writers need, and `Structure`, a file read back.

One source of truth: every file is generated from a `System` (``harness/definition/systems/*.toml``)
and a `Scenario` (``scenarios/*.toml``); the parameter values are exactly the start values
`Scenario.parameters` gives the FMUs. Reading a file gives back the system and scenario
data (`Structure.scenario_file`: the one scenario mapping of `harness.definition.mapping`
read backwards, handed down to the definition layer, which checks it by reading the
mapping forwards again), so ``python -m harness run --system FILE`` runs the same
co-simulation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from harness.definition import mapping
from harness.definition.config import ConfigError
from harness.definition.scenario import StructureFile
from harness.engine.fmu import read_description
from harness.engine.system import FMU_PATH_ALLOWED, System, fmu_path_problem
from harness.paths import MAIN_SCENARIO, SCENARIOS_DIR

#: The paper's scenarios; build_fmu.py writes an SSP archive of each (`ssp_file`), the
#: first (`MAIN_SCENARIO`) also as the OSP file.
PAPER_SCENARIOS = (MAIN_SCENARIO, SCENARIOS_DIR / "paper_coordinate.toml")
SSP_FILE = "SemiActiveSuspension.ssp"
OSP_FILE = "OspSystemStructure.xml"
SSD_FILE = "SystemStructure.ssd"
MODEL_NAME = "SemiActiveSuspension"

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "harness": "urn:semiactive-suspension:harness",
}
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
#: Annotation types: libcosim's (step size) and the harness's (coupling scheme).
OSP_ANNOTATION = "com.opensimulationplatform"
HARNESS_ANNOTATION = "org.semiactive-suspension.harness"
#: The value types of SSP parameters and OSP initial values (their element names).
VALUE_TYPES = ("Real", "Integer", "Boolean", "String")
FMU_MIME = "application/x-fmu-sharedlibrary"

#: Limits on a system structure file read (untrusted input), far above the project's own
#: (an archive of 2.6 MB with 4 members, a 15 kB SSD, a 4 kB OSP file) and real FMUs (a
#: few MB to tens of MB), far below what fills a disk or the memory: members of an
#: archive; bytes of the archive file and, uncompressed, of all its members together
#: (checked from the zip's headers before extracting, and counted while extracting:
#: headers can lie); bytes of an XML document (the SSD, an OspSystemStructure.xml).
MAX_ARCHIVE_MEMBERS = 1000
MAX_ARCHIVE_BYTES = 512 * 2**20
MAX_XML_BYTES = 16 * 2**20


# Values and XML ----------------------------------------------------------------------

def format_value(value, kind: str) -> str:
    """A start value as XML text: xs:double/xs:int/xs:boolean/string, round-trip exact."""
    if kind == "Real":
        value = float(value)
        if math.isnan(value):
            return "NaN"
        if math.isinf(value):
            return "INF" if value > 0 else "-INF"
        return repr(value)
    if kind == "Integer":
        return str(int(value))
    if kind == "Boolean":
        return "true" if value else "false"
    return str(value)


def parse_value(text: str, kind: str, where):
    """The value of a typed XML value; ``where(problem, allowed)`` builds the error."""
    try:
        if kind == "Real":
            return float({"NaN": "nan", "INF": "inf", "-INF": "-inf"}.get(text.strip(), text))
        if kind == "Integer":
            return int(text)
        if kind == "Boolean":
            if text.strip() in ("true", "1", "false", "0"):
                return text.strip() in ("true", "1")
            raise ValueError
        return text
    except (TypeError, ValueError):
        raise where(f"value {text!r} is not a {kind}", {"Real": "an xs:double", "Integer": "an xs:int",
                                                         "Boolean": "true, false, 1 or 0"}[kind]) from None


def parse_number(path, at, text, positive=False) -> float:
    """The finite number (> 0 if ``positive``) of the XML text ``text`` of element ``at``
    of the file ``path``; else the `ConfigError` naming them."""
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise file_error(path, at, f"{text!r} is not a number", "an xs:double") from None
    if not math.isfinite(value) or (positive and value <= 0):
        raise file_error(path, at, f"{text!r} is not allowed", "a finite number" + (" > 0" if positive else ""))
    return value


def file_error(path, element, problem, allowed) -> ConfigError:
    """The error refusing a structure file: its path, the element (or archive member),
    the problem, what is allowed."""
    return ConfigError(str(path), element, problem, allowed)


def xml_root(data: bytes):
    """(root, None) of an XML document, or (None, problem): not well-formed, or with a
    DOCTYPE, which no system structure file needs and which could define entities (the
    parser neither loads DTDs nor resolves entities nor uses the network anyway)."""
    from lxml import etree

    parser = etree.XMLParser(resolve_entities=False, load_dtd=False, no_network=True, huge_tree=False)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as e:
        return None, f"not well-formed XML ({e})"
    if root.getroottree().docinfo.doctype:
        return None, "a DOCTYPE is not allowed"
    return root, None


def xml_text(root) -> str:
    """The document of ``root``, indented, with its XML declaration (UTF-8)."""
    from lxml import etree
    return etree.tostring(root, pretty_print=True, xml_declaration=True, encoding="UTF-8").decode()


# Writing and reading --------------------------------------------------------------

@dataclass(frozen=True)
class Interface:
    """What the writer needs of one FMU: variable types, causalities, units."""

    variables: dict            # name -> fmpy ModelVariable
    units: dict                # unit name -> fmpy Unit

    @classmethod
    def read(cls, path: Path, component: str | None = None) -> Interface:
        md = read_description(path, component)
        return cls({v.name: v for v in md.modelVariables}, {u.name: u for u in md.unitDefinitions})

    def kind(self, component: str, name: str) -> str:
        try:
            return self.variables[name].type
        except KeyError:
            raise KeyError(f"component {component}: its FMU has no variable {name!r}") from None

    def connectors(self, connected_inputs):
        """(name, causality, type, unit) of every output and of the inputs in
        ``connected_inputs``, in the FMU's order."""
        return [(v.name, v.causality, v.type, v.unit or (v.declaredType.unit if v.declaredType else None))
                for v in self.variables.values()
                if v.causality == "output" or v.causality == "input" and v.name in connected_inputs]


def read_interfaces(system: System, fmu_dir, written_as: str) -> dict[str, Interface]:
    """The `Interface` of each component's FMU in ``fmu_dir``, by component name, for a
    writer that refers to each FMU by its ``fmu`` as ``written_as`` (e.g. "the member
    resources/<fmu> of the archive").

    Raises
    ------
    ValueError
        If a component's ``fmu`` cannot be so (`fmu_path_problem`: a system file may name
        an FMU by an absolute path or with ``..``, a structure file may not).
    FileNotFoundError
        If an FMU is missing.
    """
    for c in system.components:
        problem = fmu_path_problem(c.fmu)
        if problem:
            raise ValueError(f"component {c.name} of system {system.name}: fmu {c.fmu!r} {problem}, so it cannot be "
                             f"{written_as}; allowed: {FMU_PATH_ALLOWED} (a copy of the FMU beside the system file)")
    out = {}
    for c in system.components:
        path = c.path(fmu_dir)
        if not path.is_file():
            raise FileNotFoundError(f"component {c.name} of system {system.name}: no FMU {path}")
        out[c.name] = Interface.read(path, c.name)
    return out


@dataclass(frozen=True)
class Structure:
    """A system structure file read back.

    Attributes
    ----------
    path : Path
        The file.
    system : System
        Components in the file's order (each ``fmu`` a path relative to the directory
        `fmu_directory` gives), connections, the scheme (the SSD's harness annotation,
        else Gauss-Seidel) and the step (the file's, else 0.0: the scenario's applies).
    parameters : dict
        Start values by component, then variable, typed as in the file.
    start, stop : float or None
        s, from the file (None where it has none).
    step : float or None
        s, the base step of the file.
    parameter_set : str or None
        The name of an SSP's parameter set (one per archive); None for an OSP file and
        an SSP without parameters.
    """

    path: Path
    system: System
    parameters: dict = field(repr=False)
    start: float | None = None
    stop: float | None = None
    step: float | None = None
    parameter_set: str | None = None

    def as_scenario_data(self) -> dict:
        """Scenario data (the keys of ``scenarios/*.toml``) that give these parameter
        values: the scenario mapping (`harness.definition.mapping.keys_from_start_values`) read
        backwards, with the file's step and duration. Plain data: the definition layer
        checks it (`scenario_file`, `harness.definition.scenario.Scenario.from_data`).

        Raises
        ------
        ConfigError
            Naming the file and the element, for a start time other than 0.
        """
        if self.start not in (None, 0.0):
            raise ConfigError(str(self.path), _start_element(self.path), f"start time {self.start!r} s is not "
                              "supported", "0 (the harness starts every run at 0)")
        data = mapping.keys_from_start_values({name: dict(values) for name, values in self.parameters.items()})
        if self.step is not None:
            data["step"] = self.step
        if self.stop is not None:
            data["duration"] = self.stop - (self.start or 0.0)
        return data

    def scenario_file(self) -> StructureFile:
        """The file as a scenario takes it (`StructureFile`): its system, its start values,
        their scenario data (`Structure.as_scenario_data`) and the element of each, for the errors
        `Scenario.from_data` raises when it checks them.

        Raises
        ------
        ConfigError
            As `Structure.as_scenario_data`.
        """
        elements = {}
        for component, values in self.parameters.items():
            elements[component, None] = _element(self.path, component)
            elements.update(((component, name), _element(self.path, component, name)) for name in values)
        return StructureFile(self.path, self.system, {name: dict(values) for name, values in self.parameters.items()},
                             self.as_scenario_data(), elements)


def _start_element(path: Path) -> str:
    return f"{SSD_FILE}: ssd:DefaultExperiment/@startTime" if path.suffix.lower() == ".ssp" else "StartTime"


def _element(path: Path, component: str, variable: str | None = None) -> str:
    if path.suffix.lower() == ".ssp":
        base = f"{SSD_FILE}: ssd:Component[@name='{component}']"
        return base + (f"/ssd:ParameterBindings/.../ssv:Parameter[@name='{variable}']" if variable else "")
    base = f"Simulator[@name='{component}']"
    return base + (f"/InitialValues/InitialValue[@variable='{variable}']" if variable else "")
