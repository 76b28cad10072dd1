"""The checks of a system structure file, an SSP archive (``.ssp``) or an
``OspSystemStructure.xml`` (`check_structure`): what `harness.structure` checks when it
reads one, then the file against its components' FMUs."""
from __future__ import annotations

from pathlib import Path

from harness.definition.config import ConfigError
from harness.engine.system import split
from harness.structure import fmu_directory, read


def check_structure(path) -> list[str]:
    """The problems of a system structure file, each starting with ``structure:``; [] if
    it is valid: an SSP archive's SSD against the SSP 1.0 schemas and what
    `harness.structure.read` checks (parameter values the scenario mapping reproduces),
    then against the components' FMUs: each FMU present, each connection from a Real
    output to a Real input, each value set on a parameter or an input. An archive is
    extracted within the reader's limits (`harness.structure.fmu_directory`)."""
    from fmpy import read_model_description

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
