"""A container FMU: the whole loop as one FMI 2.0 co-simulation FMU, with fmpy's
``container_fmu`` (`write_container_fmu`, docs/interoperability.md); not written by the build.
"""
from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path

from harness.engine.fmu import read_description
from harness.engine.system import System, split
from harness.structure.common import MODEL_NAME, format_value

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
    from fmpy.container_fmu.config import Component as CComponent
    from fmpy.container_fmu.config import Configuration

    path = Path(path)
    components, variables = {}, {}
    for c in system.components:
        md = read_description(c.path(fmu_dir), c.name)
        components[c.name] = CComponent(name=c.name, filename=c.path(fmu_dir), modelDescription=md)
        variables[c.name] = {v.name: v for v in md.modelVariables}
    container = _model_description(system, start, stop, description)
    mappings = _add_variables(container, system, parameters, components, variables)
    units = {}
    for c in components.values():
        for unit in c.modelDescription.unitDefinitions:
            units.setdefault(unit.name, unit)
    used = {v.unit for v in container.modelVariables if v.unit}
    container.unitDefinitions = [u for name, u in units.items() if name in used]
    config = Configuration(parallelDoStep=False, modelDescription=container,
                           components=list(components.values()),
                           connections=_connections(system, components, variables), variableMappings=mappings)
    _create(config, path)
    return path


def _model_description(system: System, start: float, stop: float, description: str):
    """The container's fmpy ModelDescription with its first variable, ``time``."""
    import uuid

    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, ModelVariable

    container = ModelDescription(fmiVersion="2.0", modelName=MODEL_NAME, description=description or None,
                                 instantiationToken="{" + str(uuid.uuid4()) + "}",
                                 generationTool="semiactive-suspension harness (fmpy container_fmu)")
    container.coSimulation = CoSimulation(modelIdentifier="container_fmu", needsExecutionTool=True,
                                          fixedInternalStepSize=system.step)
    container.defaultExperiment = DefaultExperiment(startTime=format_value(start, "Real"),
                                                    stopTime=format_value(stop, "Real"),
                                                    stepSize=format_value(system.step, "Real"))
    container.modelVariables.append(ModelVariable(name="time", type="Real", causality="independent",
                                                  variability="continuous", description="simulation time"))
    return container


def _add_variables(container, system: System, parameters: dict, components: dict, variables: dict) -> dict:
    """Add the parameters, the connected inputs and the outputs to ``container``; the
    variable mappings (container variable -> [(component, its variable)])."""
    from fmpy.model_description import ModelVariable, Unknown

    mappings = {}

    def add(component, name, causality, variability, start_value=None):
        v = variables[component][name]
        mv = ModelVariable(name=f"{component}.{name}", type=v.type, causality=causality,
                           variability=variability, description=v.description, unit=v.unit)
        if causality in ("parameter", "input"):
            mv.initial = "exact" if causality == "parameter" else None
            mv.start = format_value(start_value, v.type)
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
    return mappings


def _connections(system: System, components: dict, variables: dict) -> list:
    """The container's connections; their connectors carry FMI 3 type names (fmpy 0.3.32,
    `write_container_fmu`)."""
    import attrs
    from fmpy.container_fmu.config import Connection as CConnection

    def as_fmi3(qualified):
        component, name = split(qualified)
        v = variables[component][name]
        return attrs.evolve(v, type={"Real": "Float64", "Integer": "Int32"}.get(v.type, v.type))

    return [CConnection(startElement=components[split(x.source)[0]], startConnectors=[as_fmi3(x.source)],
                        endElement=components[split(x.destination)[0]], endConnectors=[as_fmi3(x.destination)])
            for x in system.connections]


def _create(config, path: Path) -> None:
    """Build the container FMU of ``config`` and write it to ``path`` (replaced whole)."""
    from fmpy.container_fmu.cli import create_container_fmu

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
