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
"""
from __future__ import annotations

import re
from dataclasses import dataclass


#: Coupling schemes the master implements.
SCHEMES = ("gauss-seidel", "jacobi")
#: A component name: an identifier (no dots, which separate "component.variable").
COMPONENT_NAME = re.compile(r"[A-Za-z_]\w*\Z")
#: What `fmu_path_problem` accepts, for error messages.
FMU_PATH_ALLOWED = ("a relative path of /-separated names of letters, digits, _ . + - ending in .fmu "
                    "(no '..', not absolute, no URI)")
_FMU_SEGMENT = re.compile(r"[\w.+-]+\Z")


def fmu_path_problem(path: str) -> str | None:
    """Why ``path`` cannot name an FMU inside the directory (or archive) it is relative
    to, or None if it can.

    The one rule for every system description: the ``fmu`` of a system file, an SSP
    component's ``source``, an OSP simulator's ``source``. These files are input from
    anyone, so a path must not leave its base: no absolute path or drive, no URI (other
    tools resolve ``file:``, ``proxyfmu:`` and percent escapes such as ``%2e%2e``), no
    backslash, no empty, ``.`` or ``..`` segment.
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
    """One FMU instance: its name in the system and its FMU file name."""

    name: str
    fmu: str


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
