"""Reading system files (``harness/definition/systems/*.toml``) into a `System`.

The file format is in `harness.engine.system`'s docstring and docs/cosimulation.md.
"""
from __future__ import annotations

from pathlib import Path

from harness.definition.config import ConfigError, Table, read_toml
from harness.paths import SYSTEMS_DIR
from harness.engine.system import (COMPONENT_NAME, FMU_PATH_ALLOWED, SCHEMES, Component, Connection, System,
                                   fmu_path_problem, split)



def available_systems() -> tuple[str, ...]:
    return tuple(sorted(p.stem for p in SYSTEMS_DIR.glob("*.toml")))


def load_system(name_or_path) -> System:
    """Read a system by name (``harness/definition/systems/NAME.toml``) or from a file path.

    Raises
    ------
    ConfigError
        Naming the file, the key and what is allowed.
    FileNotFoundError
        If there is no such system; the message lists the shipped ones.
    """
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = SYSTEMS_DIR / f"{name_or_path}.toml"
    if not path.is_file():
        raise FileNotFoundError(f"no system file {path}; shipped systems: {', '.join(available_systems())}")
    top = Table(str(path), read_toml(path))
    top.only(("description", "scheme", "step", "connections", "components"))

    components = []
    for i, item in enumerate(top.array("components", what="an array of [[components]] tables")):
        c = Table(str(path), item, f"components[{i}].")
        c.only(("name", "fmu"))
        name = c.string("name")
        if not COMPONENT_NAME.match(name) or name in (x.name for x in components):
            raise c.error("name", f"{name!r} is not allowed", "a unique identifier without dots")
        fmu = c.string("fmu")
        problem = fmu_path_problem(fmu)
        if problem:
            raise c.error("fmu", f"{fmu!r} {problem}", FMU_PATH_ALLOWED + ", relative to the FMU directory")
        components.append(Component(name, fmu))
    if not components:
        raise ConfigError(str(path), "components", "empty", "at least one [[components]] table")

    names = [c.name for c in components]
    connections, fed = [], set()
    for i, pair in enumerate(top.array("connections", [], "an array of [source, destination] pairs")):
        key = f"connections[{i}]"
        allowed = f'["component.output", "component.input"] with a component of {", ".join(names)}'
        if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(s, str) for s in pair)
                and all(split(s)[0] in names and split(s)[1] for s in pair)):
            raise ConfigError(str(path), key, f"{pair!r} is not allowed", allowed)
        if pair[1] in fed:
            raise ConfigError(str(path), key, f"input {pair[1]} is connected twice",
                              "one source per input")
        fed.add(pair[1])
        connections.append(Connection(*pair))

    return System(name=path.stem, description=top.string("description", ""),
                  scheme=top.string("scheme", SCHEMES[0], SCHEMES),
                  step=top.number("step", minimum=0.0, strict=True),
                  components=tuple(components), connections=tuple(connections))
