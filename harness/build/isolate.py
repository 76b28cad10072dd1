"""Names of its own for the Python code in a pythonfmu FMU (`isolate`).

All pythonfmu FMUs of a process share one interpreter and its ``sys.modules``, so the
slave script, the model package and the embedded pythonfmu of each FMU are renamed per
FMU and content (docs/fmus.md, "Self-contained"), their imports of each other rewritten.
"""
from __future__ import annotations

import ast
import hashlib
import logging
import re
import xml.etree.ElementTree as ET
from pathlib import Path

from harness.build.zips import read_entries, renamed, write_entries

#: The top-level Python names pythonfmu's builder gives the code in an FMU's resources
#: besides the slave script: the model package and pythonfmu itself. Every pythonfmu FMU
#: of a process runs in one interpreter with one ``sys.modules``, so a name two FMUs ship
#: is imported once, from whichever came first (or from an editable install of the
#: project): `isolate` renames them per FMU and content.
SHARED_NAMES = ("semiactive", "pythonfmu")
#: Hex digits of the content hash in those names: 48 bits, so that two different FMUs
#: of one process share a name with odds of about n^2 / 2^49 (2e-11 for 100 of them).
HASH_DIGITS = 12
#: The file in which pythonfmu's binary finds the slave script's module name.
SLAVE_MODULE = "resources/slavemodule.txt"

log = logging.getLogger(__name__)


def content_hash(model: str, entries: dict) -> str:
    """`HASH_DIGITS` hex digits of the SHA-256 of the model name and of every resource of
    ``entries`` (name -> (ZipInfo, data)) by name and content, but `SLAVE_MODULE`."""
    digest = hashlib.sha256(model.encode())
    for name in sorted(entries):
        if name.startswith("resources/") and name != SLAVE_MODULE:
            data = entries[name][1]
            digest.update(b"\0%d:%s\0%d:" % (len(name), name.encode(), len(data)) + data)
    return digest.hexdigest()[:HASH_DIGITS]


def isolate(fmu_path: Path) -> dict[str, str]:
    """Give the Python code in a pythonfmu FMU's resources names of its own; in place.

    All pythonfmu FMUs of a process share one interpreter and its ``sys.modules``
    (pythonfmu's binary puts each FMU's resources folder first on ``sys.path`` and
    imports the module ``slavemodule.txt`` names). So the slave script becomes
    ``<script>_<h>.py`` (``slavemodule.txt`` naming it) and each of `SHARED_NAMES` the FMU
    ships becomes ``<name>_<MODEL>_<h>``, h the `content_hash` of what the FMU ships: two
    FMUs share a name only if they ship the same code and data. Their absolute imports
    of each other are rewritten (`_rewrite_imports`; a package's own modules import each
    other relatively); the build fails if any import of an old name is left.

    The embedded pythonfmu is renamed too: in a host that imported another pythonfmu
    (installed, or another FMU's), the slave would otherwise subclass that one's
    Fmi2Slave. pythonfmu's binary does not import pythonfmu by name: it finds the slave
    class as the one whose ``__mro__`` holds a class named ``Fmi2Slave``.

    Returns
    -------
    dict
        Old name -> new name, the script's included.

    Raises
    ------
    RuntimeError
        If an import cannot be rewritten or an old name is still imported.
    """
    fmu_path = Path(fmu_path)
    entries = read_entries(fmu_path)
    model = ET.fromstring(entries["modelDescription.xml"][1]).find("CoSimulation").get("modelIdentifier")
    script = entries[SLAVE_MODULE][1].decode().strip()
    h = content_hash(model, entries)
    tops = {name.split("/")[1].removesuffix(".py") for name in entries if name.startswith("resources/")}
    renames = {name: f"{name}_{model}_{h}" for name in SHARED_NAMES if name in tops}
    renames[script] = f"{script}_{h}"
    shipped = {}
    for name, (info, data) in entries.items():
        parts = name.split("/")
        if parts[0] == "resources" and len(parts) > 1:
            top, dot, suffix = parts[1].partition(".")
            if top in renames and (top != script or name == f"resources/{script}.py"):
                parts[1] = renames[top] + dot + suffix
            if name.endswith(".py"):
                data = _rewrite_imports(data, renames, name)
                left = _imports_of(data, set(renames), name)
                if left:
                    raise RuntimeError(f"isolate {fmu_path.name}: {name} still imports {', '.join(left)}")
        shipped["/".join(parts)] = (info, data)
    shipped[SLAVE_MODULE] = (entries[SLAVE_MODULE][0], renames[script].encode())
    write_entries(fmu_path, [(renamed(info, name), data) for name, (info, data) in shipped.items()], "isolate")
    log.info("%s: its code as %s", fmu_path.name, ", ".join(renames.values()))
    return renames


def _rewrite_imports(source: bytes, renames: dict[str, str], where: str) -> bytes:
    """``source`` with every absolute import of a top-level name in ``renames`` importing
    the new name instead; the rest of the text unchanged (comments, layout).

    ``from a.b import c`` and ``import a.b as c`` are rewritten; a bare ``import a.b``,
    which binds the name ``a`` itself, is refused (RuntimeError naming file and line).
    """
    lines = source.splitlines(keepends=True)          # the line breaks ast counts
    edits = []                                        # (line, byte column, old name)
    for node in ast.walk(ast.parse(source, filename=where)):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module.split(".")[0] in renames:
            top = node.module.split(".")[0]
            found = re.compile(rb"from\s+").match(lines[node.lineno - 1], node.col_offset)
            if not (found and lines[node.lineno - 1].startswith(top.encode(), found.end())):
                raise RuntimeError(f"{where}:{node.lineno}: cannot rewrite this import of {top}: write "
                                   f"'from {node.module} import ...' on one line")
            edits.append((node.lineno - 1, found.end(), top))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                top = alias.name.split(".")[0]
                if top in renames:
                    if alias.asname is None:
                        raise RuntimeError(f"{where}:{alias.lineno}: 'import {alias.name}' binds the name {top}, "
                                           f"which the FMU renames: write 'from {top} import ...'")
                    edits.append((alias.lineno - 1, alias.col_offset, top))
    for line, column, top in sorted(edits, reverse=True):
        text = lines[line]
        lines[line] = text[:column] + renames[top].encode() + text[column + len(top):]
    return b"".join(lines)


def _imports_of(source: bytes, names: set[str], where: str) -> list[str]:
    """The absolute imports in ``source`` of a module under one of the top-level ``names``,
    as ``"line N: module"``."""
    found = []
    for node in ast.walk(ast.parse(source, filename=where)):
        if isinstance(node, ast.ImportFrom) and node.level == 0:
            modules = [node.module]
        elif isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        else:
            continue
        found += [f"line {node.lineno}: {m}" for m in modules if m.split(".")[0] in names]
    return found
