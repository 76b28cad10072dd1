"""Reading system files (``harness/definition/systems/*.toml``) into a `System`.

The file format is in `harness.engine.system`'s docstring and docs/cosimulation.md.
"""
from __future__ import annotations

from pathlib import Path

from semiactive.domain import STEP

from harness.definition.config import ConfigError, Table, read_toml
from harness.engine.system import SCHEMES, Component, System, Wiring, split
from harness.paths import SYSTEMS_DIR

#: The suffixes of the system structure files a scenario's ``system`` may name (an SSP
#: archive, an OspSystemStructure.xml; read by harness/structure/).
STRUCTURE_SUFFIXES = (".ssp", ".xml")


#: What a system file's ``fmu`` may be, for error messages.
OWN_FMU_ALLOWED = ("the path of an FMU file ending in .fmu: absolute, or relative to the system file's folder, "
                   "else to the FMU directory (--fmus)")


def is_structure_file(path) -> bool:
    """Whether ``path`` names an SSP archive (``.ssp``) or an OSP system structure (``.xml``)."""
    return Path(str(path)).suffix.lower() in STRUCTURE_SUFFIXES


def available_systems() -> tuple[str, ...]:
    return tuple(sorted(p.stem for p in SYSTEMS_DIR.glob("*.toml")))


def load_system(name_or_path) -> System:
    """Read a system by name (``harness/definition/systems/NAME.toml``) or from a file path
    (a ``.toml`` file, relative to the working directory).

    A component's ``fmu`` is the path of an FMU file as its user likes: absolute, or
    relative (``..`` and spaces included) to the system file's folder if it is there,
    else to the FMU directory the system runs with (``--fmus``): a user's system file can
    name the project's FMUs and their own, kept with it or anywhere else. The rule that
    a path stays inside its base is for archives (SSP, OSP: `harness.engine.system.fmu_path_problem`),
    whose text is anyone's; a system file is its user's own.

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

    folder = path.parent.resolve()              # of a user's system file, where its own FMUs may be
    folder = folder if folder != SYSTEMS_DIR.resolve() else None
    wiring = Wiring()
    for i, item in enumerate(top.array("components", what="an array of [[components]] tables")):
        c = Table(str(path), item, f"components[{i}].")
        c.only(("name", "fmu"))
        name = c.string("name")
        problem = wiring.name_problem(name)
        if problem:
            raise c.error("name", problem.problem, problem.allowed)
        fmu = c.string("fmu")
        if not fmu.endswith(".fmu") or "\0" in fmu:
            raise c.error("fmu", f"{fmu!r} is not allowed", OWN_FMU_ALLOWED)
        wiring.add_component(Component(name, fmu, folder if folder and (folder / fmu).is_file() else None))
    if not wiring.components:
        raise ConfigError(str(path), "components", "empty", "at least one [[components]] table")

    for i, pair in enumerate(top.array("connections", [], "an array of [source, destination] pairs")):
        key = f"connections[{i}]"
        ends = (tuple(split(s) for s in pair)
                if isinstance(pair, list) and len(pair) == 2 and all(isinstance(s, str) for s in pair) else None)
        if ends is None or not wiring.joins(*ends):
            raise ConfigError(str(path), key, f"{pair!r} is not allowed",
                              f'["component.output", "component.input"] with a component of '
                              f'{", ".join(wiring.names)}')
        problem = wiring.add_connection(*ends)
        if problem:
            raise ConfigError(str(path), key, problem.problem, problem.allowed)

    return System(name=path.stem, description=top.string("description", ""),
                  scheme=top.string("scheme", SCHEMES[0], SCHEMES),
                  step=top.number("step", STEP, minimum=0.0, strict=True),
                  components=tuple(wiring.components), connections=tuple(wiring.connections))
