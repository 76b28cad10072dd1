"""The SSP 1.0 archives: ``SemiActiveSuspension.ssp`` (the main scenario) and
``SemiActiveSuspension_<scenario>.ssp`` (every other paper scenario, `ssp_file`), written
and read back (docs/cosimulation.md, docs/interoperability.md).

One archive per scenario, because SSP 1.0 applies all parameter bindings of a component
in order, libcosim only the first and Ecos only the one named on its command line --
with two scenarios in one archive the tools would run three different things. Each is a
zip with ``SystemStructure.ssd`` (SSP 1.0; valid against the SSP 1.0 schema fmpy ships,
`validate_ssd`) and the FMUs in ``resources/``. Components in coupling order, a
connector per output and per connected input of each FMU (a connector of an unconnected
input breaks fmpy's simulate_ssp, docs/interoperability.md), the connections, per
component one inline ``ssv:ParameterSet`` named after the scenario (the name, and how to
give it to a tool that needs it, in the ``description`` of the SSD and of its system:
`parameter_set_note`), the ``ssd:DefaultExperiment`` (start, stop) with libcosim's step
annotation (``osp:FixedStepAlgorithm baseStepSize``) and the harness's coupling scheme as
an annotation of the system.

Reading treats an archive as untrusted input: component sources must stay inside the
archive (`harness.engine.system.fmu_path_problem`), the archive and its SSD are bounded
(`MAX_ARCHIVE_MEMBERS`, `MAX_ARCHIVE_BYTES`, `MAX_XML_BYTES`) before and while they are
read, the SSD may have no DOCTYPE; every refusal is a `ConfigError` naming the file, the
element (or archive member) and the reason.
"""
from __future__ import annotations

import contextlib
import io
import tempfile
import zipfile
import zlib
from pathlib import Path

from harness.definition.config import ConfigError
from harness.engine.system import FMU_PATH_ALLOWED, SCHEMES, Component, System, Wiring, fmu_path_problem, split
from harness.paths import MAIN_SCENARIO
from harness.structure.common import (
    FMU_MIME,
    HARNESS_ANNOTATION,
    MAX_ARCHIVE_BYTES,
    MAX_ARCHIVE_MEMBERS,
    MAX_XML_BYTES,
    MODEL_NAME,
    NS,
    OSP_ANNOTATION,
    SSD_FILE,
    SSP_FILE,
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

#: Bytes read from an archive member at a time.
_CHUNK = 2**20


# Writing -------------------------------------------------------------------------------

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


def _base_unit(unit) -> dict:
    """The attributes of an ``ssc:BaseUnit`` from an fmpy unit definition."""
    b = unit.baseUnit
    if b is None:
        return {}
    attrs = {k: str(getattr(b, k)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad") if getattr(b, k, 0)}
    if getattr(b, "factor", 1.0) != 1.0:
        attrs["factor"] = format_value(b.factor, "Real")
    if getattr(b, "offset", 0.0) != 0.0:
        attrs["offset"] = format_value(b.offset, "Real")
    return attrs


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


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

    interfaces = read_interfaces(system, fmu_dir, "the member resources/<fmu> of an SSP archive")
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
        component = SubElement(elements, _q("ssd", "Component"), name=c.name, type=FMU_MIME,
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
                                   value=format_value(value, kind))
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
    experiment = SubElement(root, _q("ssd", "DefaultExperiment"), startTime=format_value(start, "Real"),
                            stopTime=format_value(stop, "Real"))
    annotation = SubElement(SubElement(experiment, _q("ssd", "Annotations")), _q("ssc", "Annotation"),
                            type=OSP_ANNOTATION)
    SubElement(SubElement(annotation, _q("osp", "Algorithm")), _q("osp", "FixedStepAlgorithm"),
               baseStepSize=format_value(system.step, "Real"))
    return xml_text(root)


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
            z.write(c.path(fmu_dir), f"resources/{c.fmu}", compress_type=zipfile.ZIP_STORED)
    tmp.replace(path)
    return path


# Validation ----------------------------------------------------------------------------

def _schema(name: str):
    import fmpy
    from lxml import etree
    return etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "ssp" / "schema" / name))


def validate_ssd(data: bytes) -> list[str]:
    """Problems of an SSD against the SSP 1.0 schemas fmpy ships
    (``fmpy/ssp/schema/SystemStructureDescription.xsd``; every inline ``ssv:ParameterSet``
    against ``SystemStructureParameterValues.xsd``): empty if valid."""
    from lxml import etree

    root, problem = xml_root(data)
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


# Reading -------------------------------------------------------------------------------

def _open_archive(path: Path) -> zipfile.ZipFile:
    """The SSP archive, open, once its size and its headers (member count, uncompressed
    sizes) are within the limits: nothing has been extracted yet."""
    size = path.stat().st_size
    if size > MAX_ARCHIVE_BYTES:
        raise file_error(path, "(file)", f"{size} bytes is too large",
                         f"an archive of at most {MAX_ARCHIVE_BYTES} bytes")
    try:
        z = zipfile.ZipFile(path)
    except zipfile.BadZipFile:
        raise file_error(path, "(file)", "not a zip archive", "an SSP archive (zip)") from None
    infos = z.infolist()
    total = 0
    try:
        if len(infos) > MAX_ARCHIVE_MEMBERS:
            raise file_error(path, "(file)", f"the archive has {len(infos)} members",
                             f"at most {MAX_ARCHIVE_MEMBERS} members")
        for info in infos:
            total += info.file_size
            if total > MAX_ARCHIVE_BYTES:
                raise file_error(path, info.filename, f"its {info.file_size} bytes uncompressed bring the "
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
        raise file_error(path, name, f"{info.file_size} bytes uncompressed is too large", allowed)
    copied = 0
    try:
        with z.open(info) as member:
            while chunk := member.read(_CHUNK):
                copied += len(chunk)
                if copied > info.file_size:
                    raise file_error(path, name, f"it inflates to more than the {info.file_size} bytes its header "
                                     "declares", "an archive whose headers are true")
                if copied > budget:
                    raise file_error(path, name, f"it inflates to more than {budget} bytes", allowed)
                out.write(chunk)
    except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError) as e:
        # Bad CRC (e.g. a header that understates the size: zipfile stops at it), an
        # unknown compression method, encryption, a truncated member.
        raise file_error(path, name, f"cannot be read ({e})",
                         "an unencrypted, stored or deflated member whose data match its header") from None
    return copied


def read_ssp(path: Path) -> Structure:
    """Read an SSP archive (`harness.structure.read`, which checks that it is a file).

    Raises
    ------
    ConfigError
        Naming the file, the element (or archive member) and what is allowed.
    """
    from lxml import etree

    with _open_archive(path) as z:
        names = set(z.namelist())
        if SSD_FILE not in names:
            raise file_error(path, SSD_FILE, "missing from the archive", f"an SSP with {SSD_FILE} at its root")
        buffer = io.BytesIO()
        _copy_member(path, z, SSD_FILE, buffer, MAX_XML_BYTES, f"an SSD of at most {MAX_XML_BYTES} bytes")
        data = buffer.getvalue()
    problems = validate_ssd(data)
    if problems:
        raise file_error(path, SSD_FILE, "not valid SSP 1.0: " + "; ".join(problems[:5]),
                         "a SystemStructureDescription valid against the SSP 1.0 schema")
    root, _ = xml_root(data)
    system_el = root.find("ssd:System", NS)
    where = f"{SSD_FILE}: ssd:System"
    if any(system_el.find(x, NS) is not None for x in ("ssd:Connectors", "ssd:Elements/ssd:System")):
        raise file_error(path, where, "system connectors or nested systems are not supported",
                         "one flat system of FMU components")
    wiring, parameters, connectors, sets = Wiring(), {}, {}, {}
    for el in system_el.iterfind("ssd:Elements/*", NS):
        tag, name = etree.QName(el).localname, el.get("name")
        at = f"{where}/ssd:Elements/ssd:{tag}[@name='{name}']"
        if tag != "Component":
            raise file_error(path, at, f"a {tag} is not supported", "ssd:Component elements (FMUs)")
        if el.get("type", FMU_MIME) != FMU_MIME:
            raise file_error(path, at + "/@type", f"{el.get('type')!r} is not supported", FMU_MIME)
        _check_source(path, at + "/@source", el.get("source", ""), names)
        problem = wiring.name_problem(name)
        if problem:
            raise file_error(path, at + "/@name", problem.problem, problem.allowed)
        wiring.add_component(Component(name, el.get("source")))
        connectors[name] = [c.get("name") for c in el.iterfind("ssd:Connectors/ssd:Connector", NS)]
        values, set_name = _ssp_parameters(path, el, at)
        if values:
            parameters[name] = values
            sets.setdefault(set_name, name)
    if not wiring.components:
        raise file_error(path, f"{where}/ssd:Elements", "no components", "at least one ssd:Component")
    if len(sets) > 1:
        # Ecos applies only the set named on its command line, libcosim a component's
        # first one: different names per component would run differently in each tool.
        raise file_error(path, f"{where}/ssd:Elements/.../ssv:ParameterSet/@name",
                         "parameter sets " + ", ".join(f"{n!r} (component {c})" for n, c in sets.items()),
                         "one parameter set name for all components (one archive per scenario)")
    _ssp_connections(path, system_el, connectors, wiring)
    start, stop, step = _ssp_experiment(path, root)
    system = System(name=system_el.get("name") or path.stem, description=system_el.get("description", ""),
                    scheme=_ssp_scheme(path, system_el, where), step=step if step is not None else 0.0,
                    components=tuple(wiring.components), connections=tuple(wiring.connections))
    return Structure(path, system, parameters, start, stop, step, next(iter(sets), None))


def _ssp_experiment(path, root) -> tuple[float | None, float | None, float | None]:
    """Start, stop and base step of the SSD's ``ssd:DefaultExperiment`` (None where it
    gives none)."""
    from lxml import etree

    start = stop = step = None
    experiment = root.find("ssd:DefaultExperiment", NS)
    if experiment is not None:
        at = f"{SSD_FILE}: ssd:DefaultExperiment"
        start = parse_number(path, at + "/@startTime", experiment.get("startTime", "0"))
        if experiment.get("stopTime") is not None:
            stop = parse_number(path, at + "/@stopTime", experiment.get("stopTime"))
        algorithms = f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']/osp:Algorithm/*"
        for algorithm in experiment.iterfind(algorithms, NS):
            kind = etree.QName(algorithm).localname
            if kind != "FixedStepAlgorithm":
                raise file_error(path, f"{at}/.../osp:Algorithm/osp:{kind}", "not supported",
                                 "osp:FixedStepAlgorithm")
            step = parse_number(path, f"{at}/.../osp:FixedStepAlgorithm/@baseStepSize",
                                algorithm.get("baseStepSize"), positive=True)
    return start, stop, step


def _ssp_scheme(path, system_el, where: str) -> str:
    """The coupling scheme of the system's harness annotation (the last one), else the first of `SCHEMES`."""
    scheme = SCHEMES[0]
    for coupling in system_el.iterfind(f"ssd:Annotations/ssc:Annotation[@type='{HARNESS_ANNOTATION}']/"
                                       "harness:Coupling", NS):
        scheme = coupling.get("scheme", SCHEMES[0])
        if scheme not in SCHEMES:
            raise file_error(path, f"{where}/.../harness:Coupling/@scheme", f"{scheme!r} is not allowed",
                             ", ".join(SCHEMES))
    return scheme


def _check_source(path, at, source: str, members) -> None:
    """A component's source must be an FMU inside the archive: ``resources/...`` by the
    shared path rule (`fmu_path_problem`: it cannot leave the extraction directory),
    and a member of the archive."""
    problem = fmu_path_problem(source)
    allowed = "resources/<name>.fmu, a member of the archive: " + FMU_PATH_ALLOWED
    if problem:
        raise file_error(path, at, f"{source!r} {problem}", allowed)
    if not source.startswith("resources/"):
        raise file_error(path, at, f"{source!r} is not in resources/", allowed)
    if source not in members:
        raise file_error(path, at, f"{source!r} is not a member of the archive", allowed)


def _ssp_parameters(path, component, at) -> tuple[dict, str | None]:
    """The values and the name of a component's inline parameter set ({}, None: it has none).

    One ``ssd:ParameterBinding`` per component: SSP 1.0 applies all of them in order,
    libcosim only the first, Ecos the one named, so with more the tools would disagree.
    """
    from lxml import etree

    bindings = component.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)
    if len(bindings) > 1:
        raise file_error(path, f"{at}/ssd:ParameterBindings", f"{len(bindings)} parameter bindings",
                         "one ssd:ParameterBinding per component (one archive per scenario)")
    values, set_name = {}, None
    for binding in bindings:
        bat = f"{at}/ssd:ParameterBindings/ssd:ParameterBinding[1]"
        if binding.get("source"):
            raise file_error(path, bat + "/@source", "parameter files are not supported",
                             "inline ssd:ParameterValues with one ssv:ParameterSet")
        if binding.find("ssd:ParameterMapping", NS) is not None:
            raise file_error(path, bat + "/ssd:ParameterMapping", "parameter mappings are not supported",
                             "parameters named like the FMU's variables")
        for pset in binding.findall("ssd:ParameterValues/ssv:ParameterSet", NS)[:1]:
            set_name = pset.get("name")
            for parameter in pset.iterfind("ssv:Parameters/ssv:Parameter", NS):
                name = parameter.get("name")
                pat = f"{at}/ssd:ParameterBindings/.../ssv:Parameter[@name='{name}']"
                typed = [c for c in parameter if isinstance(c.tag, str) and etree.QName(c).localname in VALUE_TYPES]
                if len(typed) != 1:
                    raise file_error(path, pat, "no supported value", "one of ssv:" + ", ssv:".join(VALUE_TYPES))
                values[name] = parse_value(typed[0].get("value", ""), etree.QName(typed[0]).localname,
                                           lambda problem, allowed, at=pat: file_error(path, at, problem, allowed))
    return values, set_name


def _ssp_connections(path, system_el, connectors: dict, wiring: Wiring) -> None:
    """Add the SSD's connections to ``wiring``, whose components declare ``connectors``
    (by component)."""
    for i, conn in enumerate(system_el.iterfind("ssd:Connections/ssd:Connection", NS)):
        at = f"{SSD_FILE}: ssd:System/ssd:Connections/ssd:Connection[{i + 1}]"
        ends = [conn.get(a) for a in ("startElement", "startConnector", "endElement", "endConnector")]
        source, destination = (ends[0], ends[1]), (ends[2], ends[3])
        if not wiring.joins(source, destination):
            raise file_error(path, at, f"{ends!r} is not allowed", "startElement/endElement naming components of "
                             f"{', '.join(wiring.names)} (system connectors are not supported), with their "
                             "connectors")
        for element, connector, attribute in ((ends[0], ends[1], "startConnector"),
                                              (ends[2], ends[3], "endConnector")):
            if connector not in connectors[element]:
                raise file_error(path, f"{at}/@{attribute}", f"component {element} has no connector {connector!r}",
                                 ", ".join(connectors[element]) or "(it declares none)")
        if any(isinstance(c.tag, str) for c in conn):
            raise file_error(path, at, "transformations are not supported", "a plain connection")
        problem = wiring.add_connection(source, destination)
        if problem:
            raise file_error(path, at, problem.problem, problem.allowed)


@contextlib.contextmanager
def extracted(path: Path, members):
    """A temporary directory holding the archive's ``members`` (component sources, which
    `read_ssp` checked), for the duration of the ``with``.

    Raises
    ------
    ConfigError
        Naming the archive, the member and the reason, if the archive's headers exceed
        the limits or a member gives more bytes than its header declares or than
        `MAX_ARCHIVE_BYTES` in all (the extraction stops there and is removed).
    """
    with tempfile.TemporaryDirectory(prefix="harness_ssp_") as tmp:
        base = Path(tmp).resolve()
        with _open_archive(path) as z:
            left = MAX_ARCHIVE_BYTES
            for member in dict.fromkeys(members):
                target = (base / member).resolve()
                if base not in target.parents:      # read() checked it; never write elsewhere
                    raise file_error(path, member, "would be extracted outside the extraction directory",
                                     FMU_PATH_ALLOWED)
                target.parent.mkdir(parents=True, exist_ok=True)
                with open(target, "wb") as out:
                    left -= _copy_member(path, z, member, out, left,
                                         f"at most {MAX_ARCHIVE_BYTES} bytes uncompressed in all members")
        yield base
