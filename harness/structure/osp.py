"""``OspSystemStructure.xml`` (OSP 0.1, libcosim's own format), written and read back: the
same simulators as the SSP archive, in the same order, with their ``InitialValues``, the
connections, ``StartTime``, ``EndTime``, ``BaseStepSize``; the FMUs are referred to by
file name, next to the file (docs/cosimulation.md, docs/interoperability.md).

Reading treats the file as untrusted input: simulator sources must stay inside the
file's directory (`harness.engine.system.fmu_path_problem`), the file is bounded
(`MAX_XML_BYTES`) and may have no DOCTYPE; every refusal is a `ConfigError` naming the
file, the element and the reason.
"""
from __future__ import annotations

from pathlib import Path

from harness.engine.system import FMU_PATH_ALLOWED, SCHEMES, Component, System, Wiring, fmu_path_problem, split
from harness.structure.common import (
    MAX_XML_BYTES,
    OSP_NS,
    VALUE_TYPES,
    Structure,
    file_error,
    format_value,
    parse_number,
    parse_value,
    read_interfaces,
    xml_root,
    xml_text,
)


def _q(tag: str) -> str:
    """``tag`` in the OSP namespace (`OSP_NS`)."""
    return f"{{{OSP_NS}}}{tag}"


# Writing -------------------------------------------------------------------------------

def osp_text(system: System, parameters: dict, fmu_dir, *, start: float, stop: float) -> str:
    """The ``OspSystemStructure.xml`` of ``system`` with ``parameters``; each simulator's
    source is its FMU's file name (the FMUs lie next to the file)."""
    from lxml.etree import Element, SubElement

    interfaces = read_interfaces(system, fmu_dir, "the source of a simulator next to the OSP file")
    root = Element(_q("OspSystemStructure"), nsmap={None: OSP_NS}, version="0.1")
    for tag, value in (("StartTime", start), ("EndTime", stop), ("BaseStepSize", system.step)):
        SubElement(root, _q(tag)).text = format_value(value, "Real")
    SubElement(root, _q("Algorithm")).text = "fixedStep"
    simulators = SubElement(root, _q("Simulators"))
    for c in system.components:
        simulator = SubElement(simulators, _q("Simulator"), name=c.name, source=c.fmu)
        values = parameters.get(c.name, {})
        if values:
            initial = SubElement(simulator, _q("InitialValues"))
            for name, value in values.items():
                kind = interfaces[c.name].kind(c.name, name)
                value_el = SubElement(initial, _q("InitialValue"), variable=name)
                SubElement(value_el, _q(kind), value=format_value(value, kind))
    connections = SubElement(root, _q("Connections"))
    for x in system.connections:
        connection = SubElement(connections, _q("VariableConnection"))
        for qualified in (x.source, x.destination):
            component, variable = split(qualified)
            SubElement(connection, _q("Variable"), simulator=component, name=variable)
    return xml_text(root)


def write_osp(path, system: System, parameters: dict, fmu_dir, *, start: float = 0.0,
              stop: float) -> Path:
    """Write ``OspSystemStructure.xml``; the FMUs are expected next to it (as in ``fmu_dir``)."""
    path = Path(path)
    path.write_text(osp_text(system, parameters, fmu_dir, start=start, stop=stop))
    return path


# Reading -------------------------------------------------------------------------------

def read_osp(path: Path) -> Structure:
    """Read an OspSystemStructure.xml (`harness.structure.read`, which checks that it is
    a file).

    Raises
    ------
    ConfigError
        Naming the file, the element and what is allowed.
    """
    root = _osp_root(path)

    def number(tag, positive=False):
        el = root.find(_q(tag))
        return None if el is None else parse_number(path, tag, el.text, positive)

    start, stop, step = number("StartTime"), number("EndTime"), number("BaseStepSize", True)
    algorithm = root.find(_q("Algorithm"))
    if algorithm is not None and (algorithm.text or "").strip() != "fixedStep":
        raise file_error(path, "Algorithm", f"{algorithm.text!r} is not supported", "fixedStep")
    if root.find(_q("Functions")) is not None:
        raise file_error(path, "Functions", "functions are not supported", "simulators and variable connections")
    wiring = Wiring()
    parameters = _osp_simulators(path, root, step, wiring)
    _osp_connections(path, root, wiring)
    system = System(name=path.stem, description="", scheme=SCHEMES[0],
                    step=step if step is not None else 0.0, components=tuple(wiring.components),
                    connections=tuple(wiring.connections))
    return Structure(path, system, parameters, start, stop, step)


def _osp_root(path: Path):
    """The root element of the file, read within `MAX_XML_BYTES`: an OspSystemStructure
    of version 0.1."""
    with open(path, "rb") as f:
        data = f.read(MAX_XML_BYTES + 1)       # bounded, whatever the file claims to be
    if len(data) > MAX_XML_BYTES:
        raise file_error(path, "(file)", f"more than {MAX_XML_BYTES} bytes",
                         f"an OspSystemStructure.xml of at most {MAX_XML_BYTES} bytes")
    root, problem = xml_root(data)
    if problem:
        raise file_error(path, "(file)", problem, "an OspSystemStructure.xml")
    if root.tag != _q("OspSystemStructure"):
        raise file_error(path, root.tag, "not an OSP system structure",
                         f"an OspSystemStructure element in namespace {OSP_NS}")
    if root.get("version") != "0.1":
        raise file_error(path, "OspSystemStructure/@version", f"{root.get('version')!r} is not allowed", "0.1")
    return root


def _osp_simulators(path: Path, root, step: float | None, wiring: Wiring) -> dict:
    """Add the simulators to ``wiring``; their initial values by simulator (those that have any)."""
    from lxml import etree

    parameters = {}
    for el in root.iterfind(f"{_q('Simulators')}/{_q('Simulator')}"):
        name, source = el.get("name"), el.get("source", "")
        at = f"Simulators/Simulator[@name='{name}']"
        problem = wiring.name_problem(name)
        if problem:
            raise file_error(path, at + "/@name", problem.problem, problem.allowed)
        # Inside the file's directory, where the writer puts the FMUs: the file is
        # input from anyone and must not pick files elsewhere on the machine (links
        # in that directory are the user's own and are followed).
        problem = fmu_path_problem(source)
        if problem:
            raise file_error(path, at + "/@source", f"{source!r} {problem}",
                             FMU_PATH_ALLOWED + ", relative to the file's directory")
        own_step = el.get("stepSize")
        if own_step is not None and step is not None and parse_number(path, at + "/@stepSize", own_step,
                                                                      positive=True) != step:
            raise file_error(path, at + "/@stepSize", f"{own_step!r} is not supported",
                             f"the BaseStepSize {step!r} (one step for all)")
        wiring.add_component(Component(name, source))
        values = {}
        for iv in el.iterfind(f"{_q('InitialValues')}/{_q('InitialValue')}"):
            variable = iv.get("variable")
            vat = f"{at}/InitialValues/InitialValue[@variable='{variable}']"
            typed = [c for c in iv if isinstance(c.tag, str) and etree.QName(c).localname in VALUE_TYPES]
            if len(typed) != 1:
                raise file_error(path, vat, "no supported value", "one of " + ", ".join(VALUE_TYPES))
            kind = etree.QName(typed[0]).localname
            values[variable] = parse_value(typed[0].get("value", ""), kind,
                                           lambda problem, allowed, at=vat: file_error(path, at, problem, allowed))
        if values:
            parameters[name] = values
    if not wiring.components:
        raise file_error(path, "Simulators", "no simulators", "at least one Simulator")
    return parameters


def _osp_connections(path: Path, root, wiring: Wiring) -> None:
    """Add the variable connections to ``wiring``."""
    from lxml import etree

    connections_el = root.find(_q("Connections"))
    for i, conn in enumerate(connections_el if connections_el is not None else ()):
        if not isinstance(conn.tag, str):
            continue
        at = f"Connections/{etree.QName(conn).localname}[{i + 1}]"
        if conn.tag != _q("VariableConnection"):
            raise file_error(path, at, "not supported", "VariableConnection")
        pair = [(v.get("simulator"), v.get("name")) for v in conn.findall(_q("Variable"))]
        if len(pair) != 2 or not wiring.joins(*pair):
            raise file_error(path, at, f"{pair!r} is not allowed",
                             f"two Variable elements (output, then input) of simulators {', '.join(wiring.names)}")
        problem = wiring.add_connection(*pair)
        if problem:
            raise file_error(path, at, problem.problem, problem.allowed)
