"""No dead code: module-level names that nothing uses, imports kept for another module's use.

Read from the source (ast and a word search over the project's Python files), so it holds
for names ruff cannot see as unused: a module's constants and functions are "used" when any
other line of the project names them.
"""
import ast
import functools
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted(p for folder in ("harness", "fmu_src", "tests") for p in (ROOT / folder).rglob("*.py")) + [
    ROOT / "build_fmu.py"]
#: Modules whose every top-level name must be used elsewhere (issue 18: dead code gone).
CHECKED = ("fmu_src/semiactive/vehicle.py", "fmu_src/semiactive/plant.py", "fmu_src/semiactive/parameters.py",
           "harness/engine/master.py")


@functools.cache
def _texts() -> dict[Path, str]:
    return {path: path.read_text() for path in SOURCES}


def _top_level_names(tree: ast.Module) -> list[str]:
    names = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.append(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names += [n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)]
    return [n for n in names if not (n.startswith("__") and n.endswith("__"))]


@pytest.mark.parametrize("module", CHECKED)
def test_every_top_level_name_is_used_somewhere_else(module):
    text = _texts()
    names = _top_level_names(ast.parse(text[ROOT / module]))
    # A name counts as used when it occurs more often than it is defined (its definition
    # lines hold it once each).
    unused = [name for name in names
              if sum(len(re.findall(rf"\b{re.escape(name)}\b", t)) for t in text.values()) <= names.count(name)]
    assert not unused, f"{module}: {unused} defined and used nowhere: remove them"


def test_the_studies_package_imports_only_what_it_exports():
    # A test patches a name where the code looks it up, not through a re-export kept for it.
    tree = ast.parse((ROOT / "harness" / "studies" / "__init__.py").read_text())
    imported = {alias.asname or alias.name for node in tree.body if isinstance(node, (ast.Import, ast.ImportFrom))
                for alias in node.names}
    exported = next(ast.literal_eval(node.value) for node in tree.body if isinstance(node, ast.Assign)
                    and any(getattr(t, "id", None) == "__all__" for t in node.targets))
    assert imported <= set(exported), f"imported, not in __all__: {sorted(imported - set(exported))}"
