"""System structure files: the closed loop as an SSP 1.0 archive and as libcosim's
``OspSystemStructure.xml``, written from the harness's data and read back into it.

One source of truth: both files are generated from a `System` (``harness/systems/*.toml``)
and a `Scenario` (``scenarios/*.toml``); the parameter values are exactly the start values
`Scenario.parameters` gives the FMUs. Reading a file gives back the system and scenario
data (`Structure.scenario_data`, the inverse of that mapping, checked by applying the
mapping again), so ``python -m harness run --system FILE`` runs the same co-simulation.

Files (docs/cosimulation.md, docs/interoperability.md):

- ``SemiActiveSuspension.ssp``: a zip with ``SystemStructure.ssd`` (SSP 1.0; valid against
  the SSP 1.0 schema fmpy ships) and the FMUs in ``resources/``. Components in coupling
  order, a connector per output and per connected input of each FMU (a connector of an
  unconnected input breaks fmpy's simulate_ssp, docs/interoperability.md), the
  connections, per component one inline ``ssv:ParameterSet`` (named after the scenario),
  the ``ssd:DefaultExperiment`` (start, stop) with libcosim's step annotation
  (``osp:FixedStepAlgorithm baseStepSize``) and the harness's coupling scheme as an
  annotation of the system.
- ``OspSystemStructure.xml`` (OSP 0.1, libcosim's own format): the same simulators in the
  same order with their ``InitialValues``, the connections, ``StartTime``, ``EndTime``,
  ``BaseStepSize``; the FMUs are referred to by file name, next to the file.
- A container FMU (`write_container_fmu`, fmpy's ``container_fmu``): the whole loop as one
  FMU; not written by the build.
"""
from __future__ import annotations

import contextlib
import math
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from fmpy import read_model_description

from .config import ConfigError
from .system import COMPONENT_NAME, SCHEMES, Component, Connection, System, load_system, split

ROOT = Path(__file__).resolve().parents[1]
#: The paper's main scenario, written by build_fmu.py.
MAIN_SCENARIO = ROOT / "scenarios" / "paper_antiphase.toml"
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


def is_structure_file(path) -> bool:
    """Whether ``path`` names an SSP archive (``.ssp``) or an OSP system structure (``.xml``)."""
    return Path(str(path)).suffix.lower() in (".ssp", ".xml")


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
    libcosim reads the SSD without namespaces and matches them literally.
    """
    from lxml.etree import Element, SubElement

    interfaces = _interfaces(system, fmu_dir)
    units = {}
    root = Element(_q("ssd", "SystemStructureDescription"), nsmap=NS, version="1.0", name=MODEL_NAME,
                   generationTool="semiactive-suspension harness")
    if description:
        root.set("description", description)
    system_el = SubElement(root, _q("ssd", "System"), name=system.name, description=system.description)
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


def write_structures(out_dir, scenario=None, system=None) -> list[Path]:
    """Write ``SemiActiveSuspension.ssp`` and ``OspSystemStructure.xml`` into ``out_dir``
    (which holds the FMUs) for ``scenario`` (default: the paper's main scenario,
    `MAIN_SCENARIO`) on its system (default: the scenario's).

    The parameter values are `Scenario.parameters`, the step is the scenario's, the stop
    time its duration.
    """
    from .scenario import Scenario

    out_dir = Path(out_dir)
    scenario = scenario or Scenario.load(MAIN_SCENARIO)
    if system is None:
        system = load_system(scenario.system)
    system = _with_step(system, scenario.step)
    parameters = scenario.parameters(system)
    name = Path(scenario.source).stem
    return [write_ssp(out_dir / SSP_FILE, system, parameters, out_dir, stop=scenario.duration,
                      parameter_set=name, description=scenario.description),
            write_osp(out_dir / OSP_FILE, system, parameters, out_dir, stop=scenario.duration)]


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


def validate_ssd(data: bytes) -> list[str]:
    """Problems of an SSD against the SSP 1.0 schemas fmpy ships
    (``fmpy/ssp/schema/SystemStructureDescription.xsd``; every inline ``ssv:ParameterSet``
    against ``SystemStructureParameterValues.xsd``): empty if valid."""
    from lxml import etree

    try:
        root = etree.fromstring(data)
    except etree.XMLSyntaxError as e:
        return [f"{SSD_FILE}: not well-formed XML: {e}"]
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
    """

    path: Path
    system: System
    parameters: dict = field(repr=False)
    start: float | None = None
    stop: float | None = None
    step: float | None = None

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
        from .scenario import CONTROLLER_KEYS, PLANT_KEYS, Scenario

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
    from .scenario import CONTROLLER_KEYS, PLANT_KEYS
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


def _read_ssp(path: Path) -> Structure:
    from lxml import etree

    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if SSD_FILE not in names:
                raise _error(path, SSD_FILE, "missing from the archive", f"an SSP with {SSD_FILE} at its root")
            data = z.read(SSD_FILE)
    except zipfile.BadZipFile:
        raise _error(path, "(file)", "not a zip archive", "an SSP archive (zip)") from None
    problems = validate_ssd(data)
    if problems:
        raise _error(path, SSD_FILE, "not valid SSP 1.0: " + "; ".join(problems[:5]),
                     "a SystemStructureDescription valid against the SSP 1.0 schema")
    root = etree.fromstring(data)
    system_el = root.find("ssd:System", NS)
    where = f"{SSD_FILE}: ssd:System"
    if any(system_el.find(x, NS) is not None for x in ("ssd:Connectors", "ssd:Elements/ssd:System")):
        raise _error(path, where, "system connectors or nested systems are not supported",
                     "one flat system of FMU components")
    components, parameters, connectors = [], {}, {}
    for el in system_el.iterfind("ssd:Elements/*", NS):
        tag, name = etree.QName(el).localname, el.get("name")
        at = f"{where}/ssd:Elements/ssd:{tag}[@name='{name}']"
        if tag != "Component":
            raise _error(path, at, f"a {tag} is not supported", "ssd:Component elements (FMUs)")
        if el.get("type", _FMU_MIME) != _FMU_MIME:
            raise _error(path, at + "/@type", f"{el.get('type')!r} is not supported", _FMU_MIME)
        source = el.get("source", "")
        if not (source.startswith("resources/") and source.endswith(".fmu") and source in names):
            raise _error(path, at + "/@source", f"{source!r} is not allowed",
                         "resources/<name>.fmu, an FMU inside the archive")
        _check_name(path, at + "/@name", name, [c.name for c in components])
        components.append(Component(name, source))
        connectors[name] = [c.get("name") for c in el.iterfind("ssd:Connectors/ssd:Connector", NS)]
        values = _ssp_parameters(path, el, at)
        if values:
            parameters[name] = values
    if not components:
        raise _error(path, f"{where}/ssd:Elements", "no components", "at least one ssd:Component")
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
    return Structure(path, system, parameters, start, stop, step)


def _ssp_parameters(path, component, at) -> dict:
    """The values of a component's first inline parameter set (libcosim applies the first)."""
    from lxml import etree

    values = {}
    for b, binding in enumerate(component.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS)):
        bat = f"{at}/ssd:ParameterBindings/ssd:ParameterBinding[{b + 1}]"
        if binding.get("source"):
            raise _error(path, bat + "/@source", "parameter files are not supported",
                         "inline ssd:ParameterValues with one ssv:ParameterSet")
        if binding.find("ssd:ParameterMapping", NS) is not None:
            raise _error(path, bat + "/ssd:ParameterMapping", "parameter mappings are not supported",
                         "parameters named like the FMU's variables")
        for pset in binding.findall("ssd:ParameterValues/ssv:ParameterSet", NS)[:1]:
            for parameter in pset.iterfind("ssv:Parameters/ssv:Parameter", NS):
                name = parameter.get("name")
                pat = f"{at}/ssd:ParameterBindings/.../ssv:Parameter[@name='{name}']"
                typed = [c for c in parameter if isinstance(c.tag, str) and etree.QName(c).localname in _TYPES]
                if len(typed) != 1:
                    raise _error(path, pat, "no supported value", "one of ssv:" + ", ssv:".join(_TYPES))
                values[name] = _parse(typed[0].get("value", ""), etree.QName(typed[0]).localname,
                                      lambda problem, allowed, at=pat: _error(path, at, problem, allowed))
    return values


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

    try:
        root = etree.parse(str(path)).getroot()
    except etree.XMLSyntaxError as e:
        raise _error(path, "(file)", f"not well-formed XML ({e})", "an OspSystemStructure.xml") from None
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
        if not source.endswith(".fmu") or "://" in source:
            raise _error(path, at + "/@source", f"{source!r} is not allowed",
                         "an FMU file path relative to the file's directory")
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
    duration of the ``with``: for an SSP a temporary extraction of the archive, for an
    OSP file its directory."""
    if structure.path.suffix.lower() != ".ssp":
        yield structure.path.parent
        return
    with tempfile.TemporaryDirectory(prefix="harness_ssp_") as tmp:
        with zipfile.ZipFile(structure.path) as z:
            for c in structure.system.components:
                z.extract(c.fmu, tmp)
        yield Path(tmp)
