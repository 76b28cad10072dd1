"""System descriptions: which FMUs, connected how, stepped in which order (data, not code).

A system file (``harness/definition/systems/*.toml``, docs/cosimulation.md) lists the components as
an array of tables in their coupling order and the connections as pairs of qualified
names ``"component.variable"``, output first::

    scheme = "gauss-seidel"
    step = 1e-3
    connections = [["road.z_r1", "plant.z_r1"], ...]

    [[components]]
    name = "road"
    fmu = "Road.fmu"

The rules on names and connections hold for every description of a system (a system
file, an SSP archive, an OspSystemStructure.xml), the rule on FMU paths for the system
structure files, and are written once, here: `Wiring` and `fmu_path_problem`; each reader
words a problem in its own error.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

#: Coupling schemes the master implements.
SCHEMES = ("gauss-seidel", "jacobi")
#: A component name: an identifier (no dots, which separate "component.variable").
COMPONENT_NAME = re.compile(r"[A-Za-z_]\w*\Z")
#: What `fmu_path_problem` accepts, for error messages.
FMU_PATH_ALLOWED = ("a relative path of /-separated names of letters, digits, _ . + - ending in .fmu "
                    "(no '..', not absolute, no URI)")
_FMU_SEGMENT = re.compile(r"[\w.+-]+\Z")
#: What `Wiring.name_problem` accepts as a name, for error messages.
COMPONENT_NAME_ALLOWED = "a unique identifier without dots"
#: What `Wiring.add_connection` accepts of a second connection to an input.
ONE_SOURCE = "one source per input"


def fmu_path_problem(path: str) -> str | None:
    """Why ``path`` cannot name an FMU inside the directory (or archive) it is relative
    to, or None if it can.

    The one rule for the system structure files: an SSP component's ``source``, an OSP
    simulator's ``source`` (and the archive members their writers make). These files
    are input from anyone, so a path must not leave its base: no absolute path or drive,
    no URI (other tools resolve ``file:``, ``proxyfmu:`` and percent escapes such as
    ``%2e%2e``), no backslash, no empty, ``.`` or ``..`` segment. A system file's
    ``fmu`` is its user's own and may name any file (`harness.definition.systems`).
    """
    if not isinstance(path, str) or not path.endswith(".fmu"):
        return "does not end in .fmu"
    if path.startswith("/") or re.match(r"[A-Za-z][A-Za-z0-9+.-]*:", path):
        return "is absolute or a URI"
    segments = path.split("/")
    if any(s in (".", "..") for s in segments):
        return "has a '.' or '..' segment, which can leave its directory"
    bad = [s for s in segments if not _FMU_SEGMENT.match(s)]
    if bad:
        return f"has the segment {bad[0]!r} (empty, or a character such as \\ % ? # : or a space)"
    return None


def split(qualified: str) -> tuple[str, str]:
    """("plant", "a_z1") from "plant.a_z1" (component names contain no dot)."""
    component, _, variable = qualified.partition(".")
    return component, variable


@dataclass(frozen=True)
class Component:
    """One FMU instance: its name in the system, its FMU file name and the folder that
    name is relative to (``base``; None: the FMU directory the system is run with)."""

    name: str
    fmu: str
    base: Path | None = None

    def path(self, fmu_dir) -> Path:
        """The FMU file, in ``base`` or else in ``fmu_dir``."""
        return (self.base if self.base is not None else Path(fmu_dir)) / self.fmu


@dataclass(frozen=True)
class Connection:
    """Output ``source`` feeds input ``destination``, both "component.variable"."""

    source: str
    destination: str


@dataclass(frozen=True)
class System:
    """A co-simulation system.

    Attributes
    ----------
    name : str
        The file's stem.
    description : str
    scheme : str
        Coupling scheme, one of `SCHEMES`.
    step : float
        Base communication step [s].
    components : tuple of Component
        In coupling order.
    connections : tuple of Connection
    """

    name: str
    description: str
    scheme: str
    step: float
    components: tuple[Component, ...]
    connections: tuple[Connection, ...]

    @property
    def names(self) -> tuple[str, ...]:
        """Component names in coupling order."""
        return tuple(c.name for c in self.components)


@dataclass(frozen=True)
class WiringProblem:
    """Why a component or a connection breaks the rules of `Wiring`: the two parts of
    the reader's error (``ConfigError(file, element, problem, allowed)``)."""

    problem: str
    allowed: str


class Wiring:
    """The components and connections of one system, taken in the order of its
    description, under the rules every description follows (a system file, an SSP's
    SSD, an OspSystemStructure.xml).

    The rules: a component name is an identifier without dots (`COMPONENT_NAME`) that no
    earlier component has; a connection joins variables of components taken before it;
    an input has one source. The methods return the problem instead of raising it: each
    reader puts it into its own ``ConfigError``, naming its file and element, between
    the checks of its own format (an SSP checks a component's source before its name,
    the connectors of a connection after `joins` and before `add_connection`), so each
    reader keeps the order of its checks and its messages.

    Attributes
    ----------
    components : list of Component
        Taken so far, in order.
    connections : list of Connection
        Taken so far, in order.
    """

    def __init__(self):
        self.components: list[Component] = []
        self.connections: list[Connection] = []
        self._fed: set[str] = set()

    @property
    def names(self) -> list[str]:
        """The names of the components taken so far."""
        return [c.name for c in self.components]

    def name_problem(self, name) -> WiringProblem | None:
        """The problem of ``name`` as the next component's name (missing, not an
        identifier, or taken), or None."""
        if not isinstance(name, str) or not COMPONENT_NAME.match(name) or name in self.names:
            return WiringProblem(f"{name!r} is not allowed", COMPONENT_NAME_ALLOWED)
        return None

    def add_component(self, component: Component) -> None:
        """Take ``component``, whose name the reader has checked with `name_problem`.

        Raises
        ------
        ValueError
            If its name breaks the rules (a reader that did not check it).
        """
        problem = self.name_problem(component.name)
        if problem:
            raise ValueError(f"component name {problem.problem}; allowed: {problem.allowed}")
        self.components.append(component)

    def joins(self, source: tuple, destination: tuple) -> bool:
        """Whether both ends, each ``(component, variable)``, name a component taken and
        a variable (non-empty). The reader words the problem: its own spelling of a
        connection and what it allows."""
        names = self.names
        return all(component in names and bool(variable) for component, variable in (source, destination))

    def add_connection(self, source: tuple, destination: tuple) -> WiringProblem | None:
        """Take the connection from output ``source`` to input ``destination`` (each
        ``(component, variable)``, checked by `joins`), or give the problem if the input
        has a source already and take nothing.

        Raises
        ------
        ValueError
            If an end names no component taken or no variable (a reader that did not
            check `joins`).
        """
        if not self.joins(source, destination):
            raise ValueError(f"connection {source!r} -> {destination!r} joins no components of "
                             f"{', '.join(self.names)}")
        source, destination = (f"{c}.{v}" for c, v in (source, destination))
        if destination in self._fed:
            return WiringProblem(f"input {destination} is connected twice", ONE_SOURCE)
        self._fed.add(destination)
        self.connections.append(Connection(source, destination))
        return None
