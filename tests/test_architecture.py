"""The harness's layers (harness/__init__.py): imports point one way, no cycles, a lean start.

The import graph is read from the source with ``ast``, imports inside functions
included (they hide a cycle as well as they hide a cost). A module is a node; importing
``harness.x.y`` depends on ``harness.x.y`` (and a package's ``__init__`` is a module of
its own).
"""
import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = {"harness": ROOT / "harness", "semiactive": ROOT / "fmu_src" / "semiactive"}

#: Layer of each top-level part, highest first: a module may import its own layer and
#: the layers below it (harness/__init__.py). ``harness.paths`` imports nothing of the
#: project and may be imported by all.
LAYERS = {
    "harness.__main__": 7,
    "harness.check": 6, "harness.studies": 6, "harness.design_report": 6, "harness.bench": 6, "harness.build": 6,
    "harness.api": 6, "harness.plot": 6,
    "harness.runner": 5,
    "harness.structure": 4,
    "harness.definition": 3,
    "harness.engine": 2,
    "harness.paths": 1, "harness": 1,
    "semiactive": 0,
}
#: Longest module and function, in lines, before a comment must say why (issue: layers).
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 600, 80


def _modules() -> dict[str, Path]:
    found = {}
    for top, folder in SOURCES.items():
        for path in folder.rglob("*.py"):
            parts = path.relative_to(folder).with_suffix("").parts
            name = ".".join((top, *parts)).removesuffix(".__init__")
            found[name] = path
    return found


MODULES = _modules()


def _resolve(module: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    for _ in range(node.level - 1):
        package = package.rpartition(".")[0]
    return f"{package}.{node.module}" if node.module else package


def _imports(module: str) -> set[str]:
    """The project modules ``module`` imports, anywhere in its source."""
    found = set()
    for node in ast.walk(ast.parse(MODULES[module].read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(module, node)
            names = [base] + [f"{base}.{alias.name}" for alias in node.names]
        for name in names:
            while name and name not in MODULES:      # harness.x.y.func -> harness.x.y
                name = name.rpartition(".")[0]
            if name and name != module:
                found.add(name)
    return found


GRAPH = {module: _imports(module) for module in MODULES}


def _layer(module: str) -> int:
    part = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return LAYERS[part]


def test_there_is_no_import_cycle():
    state, cycles = {}, []

    def visit(module, stack):
        state[module] = "open"
        for other in sorted(GRAPH[module]):
            if state.get(other) == "open":
                cycles.append(" -> ".join(stack[stack.index(other):] + [other]))
            elif other not in state:
                visit(other, stack + [other])
        state[module] = "done"

    for module in sorted(GRAPH):
        if module not in state:
            visit(module, [module])
    assert not cycles, "\n".join(cycles)


def test_imports_point_down_the_layers():
    wrong = [f"{m} (layer {_layer(m)}) imports {o} (layer {_layer(o)})"
             for m, others in GRAPH.items() for o in others if _layer(o) > _layer(m)]
    assert not wrong, "\n".join(sorted(wrong))


def test_the_model_package_imports_nothing_of_the_harness():
    assert not [m for m in GRAPH if m.startswith("semiactive") and any(o.startswith("harness") for o in GRAPH[m])]


def test_the_definition_layer_has_no_hook_set_from_above():
    """No function of ``harness.definition`` rebinds a module global: what a higher layer
    gives it (the reader of system structure files) is passed down as an argument, not
    registered into a module-level variable (issue: layers that pass data down)."""
    found = [f"{module}:{node.lineno}: global {', '.join(node.names)}"
             for module, path in MODULES.items() if module.startswith("harness.definition")
             for node in ast.walk(ast.parse(path.read_text())) if isinstance(node, ast.Global)]
    assert not found, "\n".join(found)


def _long_without_reason(lines: list[str], start: int, end: int, limit: int) -> bool:
    """Longer than ``limit`` lines and no "# long:" comment in its first ten lines saying why."""
    return end - start + 1 > limit and not any("# long:" in line for line in lines[start - 1:start + 10])


def test_modules_and_functions_are_short_or_say_why():
    long = []
    for module, path in MODULES.items():
        lines = path.read_text().splitlines()
        if _long_without_reason(lines, 1, len(lines), MAX_MODULE_LINES):
            long.append(f"{module}: {len(lines)} lines")
        for node in ast.walk(ast.parse("\n".join(lines))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if _long_without_reason(lines, node.lineno, node.end_lineno, MAX_FUNCTION_LINES):
                    long.append(f"{module}.{node.name}: {node.end_lineno - node.lineno + 1} lines")
    assert not long, "\n".join(long)


#: Modules a command must not import (python-control and slycot are synthesis-only; Dask
#: is the studies'; scipy.signal costs 0.8 s of start).
HEAVY = ("control", "slycot", "dask", "distributed", "scipy.signal", "matplotlib")
PROBE = r"""
import json, sys
sys.argv = ["harness", *sys.argv[1:]]
from harness.__main__ import main
try:
    main()
except SystemExit:
    pass
print(json.dumps(sorted(m for m in sys.modules)))
"""


@pytest.mark.parametrize("argv, allowed", ((["--help"], ()), (["run", "--help"], ()), (["check", "--help"], ()),
                                           (["compare", "--help"], ("matplotlib", "scipy.signal"))))
def test_a_command_imports_only_what_it_uses(argv, allowed):
    done = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    modules = json.loads(done.stdout.strip().splitlines()[-1])
    heavy = [m for m in modules if m.split(".")[0] in HEAVY or m in HEAVY]
    assert not [m for m in heavy if not any(m == a or m.startswith(a + ".") for a in allowed)], heavy


def test_a_run_imports_neither_the_synthesis_nor_the_studies(fmu_dir, tmp_path):
    """`harness run` of a short scenario, its modules listed after the run."""
    done = subprocess.run([sys.executable, "-c", PROBE, "run", "--design", "hinf_susp", "--duration", "2",
                           "--fmus", str(fmu_dir), "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert (tmp_path / "run" / "metrics.json").is_file(), done.stderr[-2000:]
    modules = json.loads(done.stdout.strip().splitlines()[-1])
    assert not [m for m in modules if m.split(".")[0] in HEAVY or m in HEAVY]
    assert "semiactive.synthesis" not in modules and not any(m.startswith("harness.studies") for m in modules)
