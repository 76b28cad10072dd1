"""System structure files: the closed loop as an SSP 1.0 archive and as libcosim's
``OspSystemStructure.xml``, written from the harness's data and read back into it.

One source of truth: both files are generated from a `System` (``harness/definition/systems/*.toml``)
and a `Scenario` (``scenarios/*.toml``); the parameter values are exactly the start values
`Scenario.parameters` gives the FMUs. Reading a file gives back the system and scenario
data (`Structure.scenario_data`, the inverse of that mapping, checked by applying the
mapping again), so ``python -m harness run --system FILE`` runs the same co-simulation.

Files (docs/cosimulation.md, docs/interoperability.md):

- ``SemiActiveSuspension.ssp`` (the main scenario) and ``SemiActiveSuspension_<scenario>.ssp``
  (every other paper scenario, `ssp_file`): one archive per scenario, because SSP 1.0
  applies all parameter bindings of a component in order, libcosim only the first and
  Ecos only the one named on its command line -- with two scenarios in one archive the
  tools would run three different things. Each is a zip with ``SystemStructure.ssd``
  (SSP 1.0; valid against the SSP 1.0 schema fmpy ships) and the FMUs in ``resources/``.
  Components in coupling order, a connector per output and per connected input of each
  FMU (a connector of an unconnected input breaks fmpy's simulate_ssp,
  docs/interoperability.md), the connections, per component one inline
  ``ssv:ParameterSet`` named after the scenario (the name, and how to give it to a tool
  that needs it, in the ``description`` of the SSD and of its system: `parameter_set_note`),
  the ``ssd:DefaultExperiment`` (start, stop) with libcosim's step annotation
  (``osp:FixedStepAlgorithm baseStepSize``) and the harness's coupling scheme as an
  annotation of the system.
- ``OspSystemStructure.xml`` (OSP 0.1, libcosim's own format): the same simulators in the
  same order with their ``InitialValues``, the connections, ``StartTime``, ``EndTime``,
  ``BaseStepSize``; the FMUs are referred to by file name, next to the file.
- A container FMU (`write_container_fmu`, fmpy's ``container_fmu``): the whole loop as one
  FMU; not written by the build.

Reading treats a file as untrusted input: component sources must stay inside the archive
(or the OSP file's directory, `harness.engine.system.fmu_path_problem`), archives and XML are
bounded (`MAX_ARCHIVE_MEMBERS`, `MAX_ARCHIVE_BYTES`, `MAX_XML_BYTES`) before and while
they are read, XML may have no DOCTYPE; every refusal is a `ConfigError` naming the file,
the element (or archive member) and the reason.
"""
from __future__ import annotations

import contextlib
import io
import math
import tempfile
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from fmpy import read_model_description

from harness.definition.config import ConfigError
from harness.paths import MAIN_SCENARIO, SCENARIOS_DIR
from harness.definition.systems import load_system
from harness.engine.system import (COMPONENT_NAME, FMU_PATH_ALLOWED, SCHEMES, Component, Connection,
                                   System, fmu_path_problem, split)

#: The paper's main scenario, written by build_fmu.py.
#: The paper's scenarios; build_fmu.py writes an SSP archive of each (`ssp_file`).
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
_TYPES = ("Real", "Integer", "Boolean", "String")
_FMU_MIME = "application/x-fmu-sharedlibrary"

#: Limits on a system structure file read (untrusted input), far above the project's own
#: (an archive of 2.6 MB with 4 members, a 15 kB SSD, a 4 kB OSP file) and real FMUs (a
#: few MB to tens of MB), far below what fills a disk or the memory: members of an
#: archive; bytes of the archive file and, uncompressed, of all its members together
#: (checked from the zip's headers before extracting, and counted while extracting:
#: headers can lie); bytes of an XML document (the SSD, an OspSystemStructure.xml).
MAX_ARCHIVE_MEMBERS = 1000
MAX_ARCHIVE_BYTES = 512 * 2**20
MAX_XML_BYTES = 16 * 2**20
_CHUNK = 2**20


def is_structure_file(path) -> bool:
    """Whether ``path`` names an SSP archive (``.ssp``) or an OSP system structure (``.xml``)."""
    return Path(str(path)).suffix.lower() in (".ssp", ".xml")


def ssp_file(scenario_name: str) -> str:
    """The file name of the SSP archive of a scenario (its file's stem): `SSP_FILE` for
    the main scenario, ``SemiActiveSuspension_<name>.ssp`` for the others."""
    return SSP_FILE if scenario_name == MAIN_SCENARIO.stem else f"{MODEL_NAME}_{scenario_name}.ssp"


def parameter_set_note(name: str, step: float, stop: float) -> str:
    """The sentences of an SSD's descriptions that name its parameter set for the tools
    that apply a set only when it is named (docs/interoperability.md, "Parameter sets")."""
    return (f"Parameter set: {name}. Tools that apply parameter bindings only when the set is named "
            f"need it, or they run the FMUs' defaults (coordinate road, passive controller): "
            f"Ecos: ecos simulate --path FILE.ssp --stepSize {step:g} --stopTime {stop:g} --parameterSet {name}; "
            f"ecospy: EcosSimulation.init(parameter_set=\"{name}\"). libcosim applies it unnamed.")


def _sentences(*texts: str) -> str:
    """The non-empty ``texts`` as one text of sentences."""
    texts = [t.strip() for t in texts if t and t.strip()]
    last = len(texts) - 1
    return " ".join(t if i == last or t.endswith(".") else t + "." for i, t in enumerate(texts))


# Values ----------------------------------------------------------------------------

def _format(value, kind: str) -> str:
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


def _parse(text: str, kind: str, where):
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


# Writing ---------------------------------------------------------------------------

@dataclass(frozen=True)
class _Interface:
    """What the writer needs of one FMU: variable types, causalities, units."""

    variables: dict            # name -> fmpy ModelVariable
    units: dict                # unit name -> fmpy Unit

    @classmethod
    def read(cls, path: Path) -> _Interface:
        md = read_model_description(str(path))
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


def _interfaces(system: System, fmu_dir) -> dict[str, _Interface]:
    out = {}
    for c in system.components:
        path = Path(fmu_dir) / c.fmu
        if not path.is_file():
            raise FileNotFoundError(f"component {c.name} of system {system.name}: no FMU {path}")
        out[c.name] = _Interface.read(path)
    return out


def _base_unit(unit) -> dict:
    """The attributes of an ``ssc:BaseUnit`` from an fmpy unit definition."""
    b = unit.baseUnit
    if b is None:
        return {}
    attrs = {k: str(getattr(b, k)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad") if getattr(b, k, 0)}
    if getattr(b, "factor", 1.0) != 1.0:
        attrs["factor"] = _format(b.factor, "Real")
    if getattr(b, "offset", 0.0) != 0.0:
        attrs["offset"] = _format(b.offset, "Real")
    return attrs


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _text(root) -> str:
    from lxml import etree
    return etree.tostring(root, pretty_print=True, xml_declaration=True, encoding="UTF-8").decode()


def ssd_text(system: System, parameters: dict, fmu_dir, *, start: float, stop: float,
             parameter_set: str = "parameters", description: str = "") -> str:
    """The ``SystemStructure.ssd`` of ``system`` with ``parameters`` (start values by
    component), the FMUs referenced as ``resources/<fmu>``.

    The namespace prefixes are the standard ones (``ssd``, ``ssc``, ``ssv``, ``osp``):
    libcosim reads the SSD without namespaces and matches them literally. With
    parameters, both ``description`` attributes (the SSD's after ``description``, and
    the system's) end with `parameter_set_note`.
    """
    from lxml.etree import Element, SubElement

    interfaces = _interfaces(system, fmu_dir)
    units = {}
    root = Element(_q("ssd", "SystemStructureDescription"), nsmap=NS, version="1.0", name=MODEL_NAME,
                   generationTool="semiactive-suspension harness")
    # Where a user of a tool looks for the name the tool needs: both descriptions.
    note = parameter_set_note(parameter_set, system.step, stop) if any(parameters.values()) else ""
    if description or note:
        root.set("description", _sentences(description, note))
    system_el = SubElement(root, _q("ssd", "System"), name=system.name,
                           description=_sentences(system.description, note))
    elements = SubElement(system_el, _q("ssd", "Elements"))
    for c in system.components:
        iface = interfaces[c.name]
        component = SubElement(elements, _q("ssd", "Component"), name=c.name, type=_FMU_MIME,
                               source=f"resources/{c.fmu}")
        connectors = SubElement(component, _q("ssd", "Connectors"))
        fed = {split(x.destination)[1] for x in system.connections if split(x.destination)[0] == c.name}
        for name, causality, kind, unit in iface.connectors(fed):
            typed = SubElement(SubElement(connectors, _q("ssd", "Connector"), name=name, kind=causality),
                               _q("ssc", kind))
            if unit and kind == "Real":
                typed.set("unit", unit)
                units[unit] = iface.units.get(unit)
        values = parameters.get(c.name, {})
        if values:
            bindings = SubElement(component, _q("ssd", "ParameterBindings"))
            binding = SubElement(bindings, _q("ssd", "ParameterBinding"),
                                 type="application/x-ssp-parameter-set")
            pset = SubElement(SubElement(binding, _q("ssd", "ParameterValues")), _q("ssv", "ParameterSet"),
                              version="1.0", name=parameter_set)
            listing = SubElement(pset, _q("ssv", "Parameters"))
            for name, value in values.items():
                kind = iface.kind(c.name, name)
                typed = SubElement(SubElement(listing, _q("ssv", "Parameter"), name=name), _q("ssv", kind),
                                   value=_format(value, kind))
                unit = iface.variables[name].unit if kind == "Real" else None
                if unit:
                    typed.set("unit", unit)
                    units[unit] = iface.units.get(unit)
    connections = SubElement(system_el, _q("ssd", "Connections"))
    for x in system.connections:
        (se, sc), (ee, ec) = split(x.source), split(x.destination)
        SubElement(connections, _q("ssd", "Connection"), startElement=se, startConnector=sc,
                   endElement=ee, endConnector=ec)
    annotation = SubElement(SubElement(system_el, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                            type=HARNESS_ANNOTATION)
    SubElement(annotation, _q("harness", "Coupling"), scheme=system.scheme)
    if any(units.values()):
        units_el = SubElement(root, _q("ssd", "Units"))
        for name, unit in units.items():
            if unit is not None:
                SubElement(SubElement(units_el, _q("ssc", "Unit"), name=name), _q("ssc", "BaseUnit"),
                           **_base_unit(unit))
    experiment = SubElement(root, _q("ssd", "DefaultExperiment"), startTime=_format(start, "Real"),
                            stopTime=_format(stop, "Real"))
    annotation = SubElement(SubElement(experiment, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                            type=OSP_ANNOTATION)
    SubElement(SubElement(annotation, _q("osp", "Algorithm")), _q("osp", "FixedStepAlgorithm"),
               baseStepSize=_format(system.step, "Real"))
    return _text(root)


def osp_text(system: System, parameters: dict, fmu_dir, *, start: float, stop: float) -> str:
    """The ``OspSystemStructure.xml`` of ``system`` with ``parameters``; each simulator's
    source is its FMU's file name (the FMUs lie next to the file)."""
    from lxml.etree import Element, SubElement

    interfaces = _interfaces(system, fmu_dir)
    q = lambda tag: f"{{{OSP_NS}}}{tag}"       # noqa: E731
    root = Element(q("OspSystemStructure"), nsmap={None: OSP_NS}, version="0.1")
    for tag, value in (("StartTime", start), ("EndTime", stop), ("BaseStepSize", system.step)):
        SubElement(root, q(tag)).text = _format(value, "Real")
    SubElement(root, q("Algorithm")).text = "fixedStep"
    simulators = SubElement(root, q("Simulators"))
    for c in system.components:
        simulator = SubElement(simulators, q("Simulator"), name=c.name, source=c.fmu)
        values = parameters.get(c.name, {})
        if values:
            initial = SubElement(simulator, q("InitialValues"))
            for name, value in values.items():
                kind = interfaces[c.name].kind(c.name, name)
                value_el = SubElement(initial, q("InitialValue"), variable=name)
                SubElement(value_el, q(kind), value=_format(value, kind))
    connections = SubElement(root, q("Connections"))
    for x in system.connections:
        connection = SubElement(connections, q("VariableConnection"))
        for qualified in (x.source, x.destination):
            component, variable = split(qualified)
            SubElement(connection, q("Variable"), simulator=component, name=variable)
    return _text(root)


def write_ssp(path, system: System, parameters: dict, fmu_dir, *, start: float = 0.0,
              stop: float, parameter_set: str = "parameters", description: str = "") -> Path:
    """Write the SSP archive: ``SystemStructure.ssd`` and the FMUs as ``resources/<fmu>``."""
    path = Path(path)
    text = ssd_text(system, parameters, fmu_dir, start=start, stop=stop,
                    parameter_set=parameter_set, description=description)
    problems = validate_ssd(text.encode())
    if problems:
        raise ValueError(f"{path}: the generated {SSD_FILE} is not valid SSP 1.0:\n  " + "\n  ".join(problems))
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr(SSD_FILE, text)
        for c in system.components:
            z.write(Path(fmu_dir) / c.fmu, f"resources/{c.fmu}", compress_type=zipfile.ZIP_STORED)
    tmp.replace(path)
    return path


def write_osp(path, system: System, parameters: dict, fmu_dir, *, start: float = 0.0,
              stop: float) -> Path:
    """Write ``OspSystemStructure.xml``; the FMUs are expected next to it (as in ``fmu_dir``)."""
    path = Path(path)
    path.write_text(osp_text(system, parameters, fmu_dir, start=start, stop=stop))
    return path


def write_structures(out_dir, scenarios=None, system=None) -> list[Path]:
    """Write the system structure files into ``out_dir`` (which holds the FMUs): for each
    of ``scenarios`` (default: `PAPER_SCENARIOS`; paths or `Scenario` objects) an SSP
    archive, `ssp_file` of the scenario's stem, whose parameter set is named after it;
    for the first one also ``OspSystemStructure.xml``. On ``system`` (default: each
    scenario's own).

    One archive per scenario, not several parameter sets in one: the tools disagree on
    which of a component's bindings they apply (module docstring). The parameter values
    are `Scenario.parameters`, the step is the scenario's, the stop time its duration.
    """
    from harness.definition.scenario import Scenario

    out_dir = Path(out_dir)
    written = []
    for i, scenario in enumerate(PAPER_SCENARIOS if scenarios is None else scenarios):
        if not isinstance(scenario, Scenario):
            scenario = Scenario.load(scenario)
        on = _with_step(system if system is not None else load_system(scenario.system), scenario.step)
        parameters = scenario.parameters(on)
        name = Path(scenario.source).stem
        written.append(write_ssp(out_dir / ssp_file(name), on, parameters, out_dir, stop=scenario.duration,
                                 parameter_set=name, description=scenario.description))
        if i == 0:
            written.append(write_osp(out_dir / OSP_FILE, on, parameters, out_dir, stop=scenario.duration))
    return written


def _with_step(system: System, step: float) -> System:
    from dataclasses import replace
    return replace(system, step=float(step))


# Container FMU ---------------------------------------------------------------------

CONTAINER_FILE = "SemiActiveSuspension.fmu"


def write_container_fmu(path, system: System, parameters: dict, fmu_dir, *, start: float = 0.0,
                        stop: float, description: str = "") -> Path:
    """Write ``system`` as one FMI 2.0 co-simulation FMU with fmpy's container
    (``fmpy.container_fmu``, fmpy >= 0.3.26; docs/interoperability.md).

    The container's variables, each named ``component.variable``: the independent
    variable ``time`` first, the parameters of ``parameters`` (their values as start
    values, which the container sets on its components after instantiating them), every
    connected input (so that a host can set the initial propagation after
    initialization, as the harness does), every output of every component. The
    container's internal step is the system's step.

    Work-arounds for fmpy 0.3.32: the container binary addresses its variables as
    ``value reference - 1`` (reference 0 is taken by ``time``), so ``time`` is declared
    first; and `write_configuration` writes a connection's type as its FMI 2 name
    ("Real") where the binary expects "Float64", so the connectors passed for
    connections carry the FMI 3 type names.
    """
    import uuid

    import attrs
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component as CComponent
    from fmpy.container_fmu.config import Configuration
    from fmpy.container_fmu.config import Connection as CConnection
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, ModelVariable, Unknown

    path = Path(path)
    components, variables = {}, {}
    for c in system.components:
        md = read_model_description(str(Path(fmu_dir) / c.fmu))
        components[c.name] = CComponent(name=c.name, filename=Path(fmu_dir) / c.fmu, modelDescription=md)
        variables[c.name] = {v.name: v for v in md.modelVariables}
    container = ModelDescription(fmiVersion="2.0", modelName=MODEL_NAME, description=description or None,
                                 instantiationToken="{" + str(uuid.uuid4()) + "}",
                                 generationTool="semiactive-suspension harness (fmpy container_fmu)")
    container.coSimulation = CoSimulation(modelIdentifier="container_fmu", needsExecutionTool=True,
                                          fixedInternalStepSize=system.step)
    container.defaultExperiment = DefaultExperiment(startTime=_format(start, "Real"),
                                                    stopTime=_format(stop, "Real"),
                                                    stepSize=_format(system.step, "Real"))
    container.modelVariables.append(ModelVariable(name="time", type="Real", causality="independent",
                                                  variability="continuous", description="simulation time"))
    mappings = {}

    def add(component, name, causality, variability, start_value=None):
        v = variables[component][name]
        mv = ModelVariable(name=f"{component}.{name}", type=v.type, causality=causality,
                           variability=variability, description=v.description, unit=v.unit)
        if causality in ("parameter", "input"):
            mv.initial = "exact" if causality == "parameter" else None
            mv.start = _format(start_value, v.type)
        container.modelVariables.append(mv)
        mappings[mv] = [(components[component], v)]
        return mv

    for component, values in parameters.items():
        for name, value in values.items():
            v = variables[component].get(name)
            if v is None:
                raise KeyError(f"component {component}: its FMU has no variable {name!r}")
            add(component, name, "parameter" if v.causality == "parameter" else "input",
                v.variability if v.causality == "parameter" else "continuous", value)
    given = {f"{c}.{n}" for c, values in parameters.items() for n in values}
    for conn in system.connections:
        if conn.destination not in given:
            component, name = split(conn.destination)
            add(component, name, "input", "continuous", variables[component][name].start)
    for c in system.components:
        for v in variables[c.name].values():
            if v.causality == "output":
                mv = add(c.name, v.name, "output", v.variability)
                container.outputs.append(Unknown(variable=mv, dependencies=[]))
                container.initialUnknowns.append(Unknown(variable=mv))
    units = {}
    for c in components.values():
        for unit in c.modelDescription.unitDefinitions:
            units.setdefault(unit.name, unit)
    used = {v.unit for v in container.modelVariables if v.unit}
    container.unitDefinitions = [u for name, u in units.items() if name in used]
    def as_fmi3(qualified):
        component, name = split(qualified)
        v = variables[component][name]
        return attrs.evolve(v, type={"Real": "Float64", "Integer": "Int32"}.get(v.type, v.type))

    connections = [CConnection(startElement=components[split(x.source)[0]], startConnectors=[as_fmi3(x.source)],
                               endElement=components[split(x.destination)[0]],
                               endConnectors=[as_fmi3(x.destination)])
                   for x in system.connections]
    config = Configuration(parallelDoStep=False, modelDescription=container,
                           components=list(components.values()), connections=connections,
                           variableMappings=mappings)
    with tempfile.TemporaryDirectory(prefix="harness_container_") as tmp:
        unzipdir = Path(tmp) / "container"
        unzipdir.mkdir()                    # create_container_fmu removes it first
        create_container_fmu(config, unzipdir, Path(tmp) / "built.fmu")
        # fmpy 0.3.32 zips the directory it writes the archive into, so the archive holds
        # a partial copy of itself ("Container.zip"): copy it without that entry.
        with zipfile.ZipFile(Path(tmp) / "built.fmu") as src, \
                zipfile.ZipFile(Path(tmp) / path.name, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                if info.filename != "Container.zip":
                    dst.writestr(info, src.read(info))
        Path(tmp, path.name).replace(path)
    return path


# Validation ------------------------------------------------------------------------

def _schema(name: str):
    import fmpy
    from lxml import etree
    return etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "ssp" / "schema" / name))


def _xml_root(data: bytes):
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


def validate_ssd(data: bytes) -> list[str]:
    """Problems of an SSD against the SSP 1.0 schemas fmpy ships
    (``fmpy/ssp/schema/SystemStructureDescription.xsd``; every inline ``ssv:ParameterSet``
    against ``SystemStructureParameterValues.xsd``): empty if valid."""
    from lxml import etree

    root, problem = _xml_root(data)
    if problem:
        return [f"{SSD_FILE}: {problem}"]
    problems = []
    schema = _schema("SystemStructureDescription.xsd")
    if not schema.validate(root):
        problems += [f"{SSD_FILE} line {e.line}: {e.message}" for e in schema.error_log]
    values = _schema("SystemStructureParameterValues.xsd")
    for node in root.iterfind(".//ssv:ParameterSet", NS):
        if not values.validate(etree.ElementTree(etree.fromstring(etree.tostring(node)))):
            problems += [f"{SSD_FILE} line {node.sourceline} (ssv:ParameterSet): {e.message}"
                         for e in values.error_log]
    return problems


# Reading ---------------------------------------------------------------------------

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

    def scenario_data(self) -> dict:
        """Scenario data (the keys of ``scenarios/*.toml``) that give exactly these
        parameter values: the inverse of `Scenario.parameters`, checked by applying it.

        Raises
        ------
        ConfigError
            Naming the file, the element and what is allowed, for a component the
            scenarios do not know, a value the harness derives from another one and that
            disagrees with it, or a parameter the scenarios cannot set.
        """
        from harness.definition.scenario import CONTROLLER_KEYS, PLANT_KEYS, Scenario

        source = str(self.path)
        if self.start not in (None, 0.0):
            raise ConfigError(source, _start_element(self.path), f"start time {self.start!r} s is not "
                              "supported", "0 (the harness starts every run at 0)")
        p = {name: dict(values) for name, values in self.parameters.items()}
        data: dict = {}
        plant, road, controller = p.get("plant", {}), p.get("road", {}), p.get("controller", {})
        for name in ("plant", "road"):
            if "V" in p.get(name, {}):
                data["speed"] = float(p[name]["V"])
        data["plant"] = {k: v for k, v in plant.items() if k in PLANT_KEYS}
        data["road"] = {key: road[name] for key, name in (("phase", "phase"), ("class", "road_class"),
                                                           ("seed", "seed"), ("fade_in", "fade_in"))
                        if name in road}
        if "design" in controller:
            data["design"] = controller["design"]
        data["controller"] = {k: v for k, v in controller.items() if k in CONTROLLER_KEYS}
        if self.step is not None:
            data["step"] = self.step
        if self.stop is not None:
            data["duration"] = self.stop - (self.start or 0.0)
        data = {k: v for k, v in data.items() if v != {}}
        scenario = Scenario.from_data(data, source)
        expected = scenario.parameters(self.system)
        for component, values in p.items():
            if component not in expected:
                raise ConfigError(source, _element(self.path, component), "a component the scenarios have no "
                                  "parameters for", ", ".join(expected))
            for name, value in values.items():
                if name not in expected[component]:
                    raise ConfigError(source, _element(self.path, component, name),
                                      f"{name} = {value!r} cannot be set by a scenario",
                                      _settable(component, expected[component]))
                want = expected[component][name]
                if not _same(value, want):
                    raise ConfigError(source, _element(self.path, component, name),
                                      f"{value!r} disagrees with {want!r}, which the harness derives from the "
                                      "other values (docs/cosimulation.md, derived start values)",
                                      f"{want!r}")
        return data


def _same(a, b) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        try:
            return float(a) == float(b) or (math.isnan(float(a)) and math.isnan(float(b)))
        except (TypeError, ValueError):
            return False
    return a == b


def _settable(component: str, expected: dict) -> str:
    from harness.definition.scenario import CONTROLLER_KEYS, PLANT_KEYS
    keys = {"plant": ("V",) + PLANT_KEYS, "road": ("V", "road_class", "phase", "seed", "fade_in", "wheelbase"),
            "controller": ("design", "C_f", "C_r", "c_min", "c_max") + CONTROLLER_KEYS}.get(component, ())
    return ", ".join(keys) if keys else ", ".join(expected)


def _start_element(path: Path) -> str:
    return f"{SSD_FILE}: ssd:DefaultExperiment/@startTime" if path.suffix.lower() == ".ssp" else "StartTime"


def _element(path: Path, component: str, variable: str | None = None) -> str:
    if path.suffix.lower() == ".ssp":
        base = f"{SSD_FILE}: ssd:Component[@name='{component}']"
        return base + (f"/ssd:ParameterBindings/.../ssv:Parameter[@name='{variable}']" if variable else "")
    base = f"Simulator[@name='{component}']"
    return base + (f"/InitialValues/InitialValue[@variable='{variable}']" if variable else "")


def read(path) -> Structure:
    """Read an SSP archive (``.ssp``) or an OSP system structure (``.xml``).

    Raises
    ------
    ConfigError
        Naming the file, the element or attribute and what is allowed.
    FileNotFoundError
        If there is no such file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no system structure file {path}")
    if path.suffix.lower() == ".ssp":
        return _read_ssp(path)
    if path.suffix.lower() == ".xml":
        return _read_osp(path)
    raise ConfigError(str(path), "(file)", "not a system structure file",
                      "an SSP archive (.ssp) or an OspSystemStructure.xml (.xml)")


def _error(path, element, problem, allowed):
    return ConfigError(str(path), element, problem, allowed)


def _open_archive(path: Path) -> zipfile.ZipFile:
    """The SSP archive, open, once its size and its headers (member count, uncompressed
    sizes) are within the limits: nothing has been extracted yet."""
    size = path.stat().st_size
    if size > MAX_ARCHIVE_BYTES:
        raise _error(path, "(file)", f"{size} bytes is too large", f"an archive of at most {MAX_ARCHIVE_BYTES} bytes")
    try:
        z = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise _error(path, "(file)", "not a zip archive", "an SSP archive (zip)") from None
    infos = z.infolist()
    total = 0
    try:
        if len(infos) > MAX_ARCHIVE_MEMBERS:
            raise _error(path, "(file)", f"the archive has {len(infos)} members",
                         f"at most {MAX_ARCHIVE_MEMBERS} members")
        for info in infos:
            total += info.file_size
            if total > MAX_ARCHIVE_BYTES:
                raise _error(path, info.filename, f"its {info.file_size} bytes uncompressed bring the "
                             f"archive to {total} bytes uncompressed",
                             f"at most {MAX_ARCHIVE_BYTES} bytes uncompressed in all members")
    except ConfigError:
        z.close()
        raise
    return z


def _copy_member(path: Path, z: zipfile.ZipFile, name: str, out, budget: int, allowed: str) -> int:
    """Copy member ``name`` to the binary file ``out`` in chunks; refuse it as soon as it
    gives more than its header declares or than ``budget`` bytes, or does not inflate
    to what its header says (``allowed`` says what the member must be). The bytes copied."""
    info = z.getinfo(name)
    if info.file_size > budget:
        raise _error(path, name, f"{info.file_size} bytes uncompressed is too large", allowed)
    copied = 0
    try:
        with z.open(info) as member:
            while chunk := member.read(_CHUNK):
                copied += len(chunk)
                if copied > info.file_size:
                    raise _error(path, name, f"it inflates to more than the {info.file_size} bytes its header "
                                 "declares", "an archive whose headers are true")
                if copied > budget:
                    raise _error(path, name, f"it inflates to more than {budget} bytes", allowed)
                out.write(chunk)
    except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError) as e:
        # Bad CRC (e.g. a header that understates the size: zipfile stops at it), an
        # unknown compression method, encryption, a truncated member.
        raise _error(path, name, f"cannot be read ({e})",
                     "an unencrypted, stored or deflated member whose data match its header") from None
    return copied


def _read_ssp(path: Path) -> Structure:
    from lxml import etree

    with _open_archive(path) as z:
        names = set(z.namelist())
        if SSD_FILE not in names:
            raise _error(path, SSD_FILE, "missing from the archive", f"an SSP with {SSD_FILE} at its root")
        buffer = io.BytesIO()
        _copy_member(path, z, SSD_FILE, buffer, MAX_XML_BYTES, f"an SSD of at most {MAX_XML_BYTES} bytes")
        data = buffer.getvalue()
    problems = validate_ssd(data)
    if problems:
        raise _error(path, SSD_FILE, "not valid SSP 1.0: " + "; ".join(problems[:5]),
                     "a SystemStructureDescription valid against the SSP 1.0 schema")
    root, _ = _xml_root(data)
    system_el = root.find("ssd:System", NS)
    where = f"{SSD_FILE}: ssd:System"
    if any(system_el.find(x, NS) is not None for x in ("ssd:Connectors", "ssd:Elements/ssd:System")):
        raise _error(path, where, "system connectors or nested systems are not supported",
                     "one flat system of FMU components")
    components, parameters, connectors, sets = [], {}, {}, {}
    for el in system_el.iterfind("ssd:Elements/*", NS):
        tag, name = etree.QName(el).localname, el.get("name")
        at = f"{where}/ssd:Elements/ssd:{tag}[@name='{name}']"
        if tag != "Component":
            raise _error(path, at, f"a {tag} is not supported", "ssd:Component elements (FMUs)")
        if el.get("type", _FMU_MIME) != _FMU_MIME:
            raise _error(path, at + "/@type", f"{el.get('type')!r} is not supported", _FMU_MIME)
        _check_source(path, at + "/@source", el.get("source", ""), names)
        _check_name(path, at + "/@name", name, [c.name for c in components])
        components.append(Component(name, el.get("source")))
        connectors[name] = [c.get("name") for c in el.iterfind("ssd:Connectors/ssd:Connector", NS)]
        values, set_name = _ssp_parameters(path, el, at)
        if values:
            parameters[name] = values
            sets.setdefault(set_name, name)
    if not components:
        raise _error(path, f"{where}/ssd:Elements", "no components", "at least one ssd:Component")
    if len(sets) > 1:
        # Ecos applies only the set named on its command line, libcosim a component's
        # first one: different names per component would run differently in each tool.
        raise _error(path, f"{where}/ssd:Elements/.../ssv:ParameterSet/@name",
                     "parameter sets " + ", ".join(f"{n!r} (component {c})" for n, c in sets.items()),
                     "one parameter set name for all components (one archive per scenario)")
    connections = _ssp_connections(path, system_el, connectors)

    start = stop = step = None
    experiment = root.find("ssd:DefaultExperiment", NS)
    if experiment is not None:
        at = f"{SSD_FILE}: ssd:DefaultExperiment"
        start = _float(path, at + "/@startTime", experiment.get("startTime", "0"))
        if experiment.get("stopTime") is not None:
            stop = _float(path, at + "/@stopTime", experiment.get("stopTime"))
        algorithms = f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']/osp:Algorithm/*"
        for algorithm in experiment.iterfind(algorithms, NS):
            kind = etree.QName(algorithm).localname
            if kind != "FixedStepAlgorithm":
                raise _error(path, f"{at}/.../osp:Algorithm/osp:{kind}", "not supported",
                             "osp:FixedStepAlgorithm")
            step = _float(path, f"{at}/.../osp:FixedStepAlgorithm/@baseStepSize", algorithm.get("baseStepSize"),
                          positive=True)
    scheme = SCHEMES[0]
    for coupling in system_el.iterfind(f"ssd:Annotations/ssc:Annotation[@type='{HARNESS_ANNOTATION}']/"
                                       "harness:Coupling", NS):
        scheme = coupling.get("scheme", SCHEMES[0])
        if scheme not in SCHEMES:
            raise _error(path, f"{where}/.../harness:Coupling/@scheme", f"{scheme!r} is not allowed",
                         ", ".join(SCHEMES))
    system = System(name=system_el.get("name") or path.stem, description=system_el.get("description", ""),
                    scheme=scheme, step=step if step is not None else 0.0, components=tuple(components),
                    connections=tuple(connections))
    return Structure(path, system, parameters, start, stop, step, next(iter(sets), None))


def _check_source(path, at, source: str, members) -> None:
    """A component's source must be an FMU inside the archive: ``resources/...`` by the
    shared path rule (`fmu_path_problem`: it cannot leave the extraction directory),
    and a member of the archive."""
    problem = fmu_path_problem(source)
    allowed = "resources/<name>.fmu, a member of the archive: " + FMU_PATH_ALLOWED
    if problem:
        raise _error(path, at, f"{source!r} {problem}", allowed)
    if not source.startswith("resources/"):
        raise _error(path, at, f"{source!r} is not in resources/", allowed)
    if source not in members:
        raise _error(path, at, f"{source!r} is not a member of the archive", allowed)


def _ssp_parameters(path, component, at) -> tuple[dict, str | None]:
    """The values and the name of a component's inline parameter set ({}, None: it has none).

    One ``ssd:ParameterBinding`` per component: SSP 1.0 applies all of them in order,
    libcosim only the first, Ecos the one named, so with more the tools would disagree.
    """
    from lxml import etree

    bindings = component.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)
    if len(bindings) > 1:
        raise _error(path, f"{at}/ssd:ParameterBindings", f"{len(bindings)} parameter bindings",
                     "one ssd:ParameterBinding per component (one archive per scenario)")
    values, set_name = {}, None
    for binding in bindings:
        bat = f"{at}/ssd:ParameterBindings/ssd:ParameterBinding[1]"
        if binding.get("source"):
            raise _error(path, bat + "/@source", "parameter files are not supported",
                         "inline ssd:ParameterValues with one ssv:ParameterSet")
        if binding.find("ssd:ParameterMapping", NS) is not None:
            raise _error(path, bat + "/ssd:ParameterMapping", "parameter mappings are not supported",
                         "parameters named like the FMU's variables")
        for pset in binding.findall("ssd:ParameterValues/ssv:ParameterSet", NS)[:1]:
            set_name = pset.get("name")
            for parameter in pset.iterfind("ssv:Parameters/ssv:Parameter", NS):
                name = parameter.get("name")
                pat = f"{at}/ssd:ParameterBindings/.../ssv:Parameter[@name='{name}']"
                typed = [c for c in parameter if isinstance(c.tag, str) and etree.QName(c).localname in _TYPES]
                if len(typed) != 1:
                    raise _error(path, pat, "no supported value", "one of ssv:" + ", ssv:".join(_TYPES))
                values[name] = _parse(typed[0].get("value", ""), etree.QName(typed[0]).localname,
                                      lambda problem, allowed, at=pat: _error(path, at, problem, allowed))
    return values, set_name


def _ssp_connections(path, system_el, connectors: dict) -> list[Connection]:
    names = list(connectors)
    connections, fed = [], set()
    for i, conn in enumerate(system_el.iterfind("ssd:Connections/ssd:Connection", NS)):
        at = f"{SSD_FILE}: ssd:System/ssd:Connections/ssd:Connection[{i + 1}]"
        ends = [conn.get(a) for a in ("startElement", "startConnector", "endElement", "endConnector")]
        if not all(ends) or ends[0] not in names or ends[2] not in names:
            raise _error(path, at, f"{ends!r} is not allowed", "startElement/endElement naming components of "
                         f"{', '.join(names)} (system connectors are not supported), with their connectors")
        for element, connector, attribute in ((ends[0], ends[1], "startConnector"),
                                              (ends[2], ends[3], "endConnector")):
            if connector not in connectors[element]:
                raise _error(path, f"{at}/@{attribute}", f"component {element} has no connector {connector!r}",
                             ", ".join(connectors[element]) or "(it declares none)")
        if any(isinstance(c.tag, str) for c in conn):
            raise _error(path, at, "transformations are not supported", "a plain connection")
        source, destination = f"{ends[0]}.{ends[1]}", f"{ends[2]}.{ends[3]}"
        if destination in fed:
            raise _error(path, at, f"input {destination} is connected twice", "one source per input")
        fed.add(destination)
        connections.append(Connection(source, destination))
    return connections


def _check_name(path, at, name, taken):
    if not name or not COMPONENT_NAME.match(name) or name in taken:
        raise _error(path, at, f"{name!r} is not allowed", "a unique identifier without dots")


def _float(path, at, text, positive=False) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise _error(path, at, f"{text!r} is not a number", "an xs:double") from None
    if not math.isfinite(value) or (positive and value <= 0):
        raise _error(path, at, f"{text!r} is not allowed", "a finite number" + (" > 0" if positive else ""))
    return value


def _read_osp(path: Path) -> Structure:
    from lxml import etree

    with open(path, "rb") as f:
        data = f.read(MAX_XML_BYTES + 1)       # bounded, whatever the file claims to be
    if len(data) > MAX_XML_BYTES:
        raise _error(path, "(file)", f"more than {MAX_XML_BYTES} bytes",
                     f"an OspSystemStructure.xml of at most {MAX_XML_BYTES} bytes")
    root, problem = _xml_root(data)
    if problem:
        raise _error(path, "(file)", problem, "an OspSystemStructure.xml")
    q = lambda tag: f"{{{OSP_NS}}}{tag}"       # noqa: E731
    if root.tag != q("OspSystemStructure"):
        raise _error(path, root.tag, "not an OSP system structure",
                     f"an OspSystemStructure element in namespace {OSP_NS}")
    if root.get("version") != "0.1":
        raise _error(path, "OspSystemStructure/@version", f"{root.get('version')!r} is not allowed", "0.1")

    def number(tag, positive=False):
        el = root.find(q(tag))
        return None if el is None else _float(path, tag, el.text, positive)

    start, stop, step = number("StartTime"), number("EndTime"), number("BaseStepSize", True)
    algorithm = root.find(q("Algorithm"))
    if algorithm is not None and (algorithm.text or "").strip() != "fixedStep":
        raise _error(path, "Algorithm", f"{algorithm.text!r} is not supported", "fixedStep")
    if root.find(q("Functions")) is not None:
        raise _error(path, "Functions", "functions are not supported", "simulators and variable connections")
    components, parameters = [], {}
    for el in root.iterfind(f"{q('Simulators')}/{q('Simulator')}"):
        name, source = el.get("name"), el.get("source", "")
        at = f"Simulators/Simulator[@name='{name}']"
        _check_name(path, at + "/@name", name, [c.name for c in components])
        # Inside the file's directory, where the writer puts the FMUs: the file is
        # input from anyone and must not pick files elsewhere on the machine (links
        # in that directory are the user's own and are followed).
        problem = fmu_path_problem(source)
        if problem:
            raise _error(path, at + "/@source", f"{source!r} {problem}",
                         FMU_PATH_ALLOWED + ", relative to the file's directory")
        if el.get("stepSize") is not None and step is not None and float(el.get("stepSize")) != step:
            raise _error(path, at + "/@stepSize", f"{el.get('stepSize')!r} is not supported",
                         f"the BaseStepSize {step!r} (one step for all)")
        components.append(Component(name, source))
        values = {}
        for iv in el.iterfind(f"{q('InitialValues')}/{q('InitialValue')}"):
            variable = iv.get("variable")
            vat = f"{at}/InitialValues/InitialValue[@variable='{variable}']"
            typed = [c for c in iv if isinstance(c.tag, str) and etree.QName(c).localname in _TYPES]
            if len(typed) != 1:
                raise _error(path, vat, "no supported value", "one of " + ", ".join(_TYPES))
            kind = etree.QName(typed[0]).localname
            values[variable] = _parse(typed[0].get("value", ""), kind,
                                      lambda problem, allowed, at=vat: _error(path, at, problem, allowed))
        if values:
            parameters[name] = values
    if not components:
        raise _error(path, "Simulators", "no simulators", "at least one Simulator")
    names = [c.name for c in components]
    connections, fed = [], set()
    connections_el = root.find(q("Connections"))
    for i, conn in enumerate(connections_el if connections_el is not None else ()):
        if not isinstance(conn.tag, str):
            continue
        at = f"Connections/{etree.QName(conn).localname}[{i + 1}]"
        if conn.tag != q("VariableConnection"):
            raise _error(path, at, "not supported", "VariableConnection")
        ends = conn.findall(q("Variable"))
        pair = [(v.get("simulator"), v.get("name")) for v in ends]
        if len(pair) != 2 or not all(s in names and n for s, n in pair):
            raise _error(path, at, f"{pair!r} is not allowed",
                         f"two Variable elements (output, then input) of simulators {', '.join(names)}")
        source, destination = (f"{s}.{n}" for s, n in pair)
        if destination in fed:
            raise _error(path, at, f"input {destination} is connected twice", "one source per input")
        fed.add(destination)
        connections.append(Connection(source, destination))
    system = System(name=path.stem, description="", scheme=SCHEMES[0],
                    step=step if step is not None else 0.0, components=tuple(components),
                    connections=tuple(connections))
    return Structure(path, system, parameters, start, stop, step)


@contextlib.contextmanager
def fmu_directory(structure: Structure):
    """The directory the structure's component FMU paths are relative to, for the
    duration of the ``with``: for an SSP a temporary extraction of the component FMUs
    of the archive, for an OSP file its directory.

    Raises
    ------
    ConfigError
        Naming the archive, the member and the reason, if the archive's headers exceed
        the limits or a member gives more bytes than its header declares or than
        `MAX_ARCHIVE_BYTES` in all (the extraction stops there and is removed).
    """
    if structure.path.suffix.lower() != ".ssp":
        yield structure.path.parent
        return
    path = structure.path
    with tempfile.TemporaryDirectory(prefix="harness_ssp_") as tmp:
        base = Path(tmp).resolve()
        with _open_archive(path) as z:
            left = MAX_ARCHIVE_BYTES
            for member in dict.fromkeys(c.fmu for c in structure.system.components):
                target = (base / member).resolve()
                if base not in target.parents:      # read() checked it; never write elsewhere
                    raise _error(path, member, "would be extracted outside the extraction directory",
                                 FMU_PATH_ALLOWED)
                target.parent.mkdir(parents=True, exist_ok=True)
                with open(target, "wb") as out:
                    left -= _copy_member(path, z, member, out, left,
                                         f"at most {MAX_ARCHIVE_BYTES} bytes uncompressed in all members")
        yield base
