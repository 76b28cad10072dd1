"""The builder of the project's FMUs: `build_fmu` for one pythonfmu slave script, `build`
for the project's three (``semiactive build``, harness.build.cli).

Each FMU carries in its resources the modules of the model package ``semiactive`` that
its slave imports (`local_modules`; not the build-time ``synthesis``), so it runs in
any host whose Python has numpy and scipy (docs/fmus.md); its code gets names of its
own (`harness.build.isolate`) and on Linux its binary becomes the project's loader
(`harness.build.loader`).
"""
from __future__ import annotations

import ast
import importlib.util
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from harness.build.design_files import DEFAULT_CACHE, controller_designs
from harness.build.isolate import isolate
from harness.build.loader import install_loader
from harness.paths import FMU_SOURCES

#: FMU name -> slave script; the script's class has the FMU's name.
FMUS = {"VehiclePlant": "VehiclePlant.py", "Road": "Road.py", "HinfController": "HinfController.py"}
#: Capability flags that differ from pythonfmu's defaults: the controller's designs are
#: discretised for one step size, so it refuses others; every FMU gets and sets its whole
#: state, serialized too (semiactive.fmi, tests/test_state.py).
_STATE = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}
OPTIONS = {"VehiclePlant": _STATE, "Road": _STATE,
           "HinfController": {"canHandleVariableCommunicationStepSize": False, **_STATE}}
#: The model package the slaves import and the FMUs ship.
MODEL_PACKAGE = "semiactive"

log = logging.getLogger(__name__)


def model_package(root: Path) -> Path:
    """The folder of the model package (`MODEL_PACKAGE`) that the slave scripts of the
    folder ``root`` import: ``root/semiactive`` in a source tree (fmu_src/), else the
    installed package's (a wheel's install keeps it beside harness, not in the slaves'
    folder).

    Raises
    ------
    RuntimeError
        If there is neither.
    """
    here = Path(root) / MODEL_PACKAGE
    if (here / "__init__.py").is_file():
        return here.resolve()
    spec = importlib.util.find_spec(MODEL_PACKAGE)
    if spec is None or spec.origin is None:
        raise RuntimeError(f"the model package {MODEL_PACKAGE} is neither in {root} nor installed")
    return Path(spec.origin).resolve().parent


def local_modules(script: Path, root: Path | None = None) -> list[Path]:
    """The files of the slaves' folder ``root`` (default: the script's) and of the model
    package (`model_package`) that ``script`` imports, transitively: what its FMU must ship.

    Read from the import statements (`ast`), every one of them, inside functions too, so
    a lazy import is shipped as well; ``from package import name`` counts ``name`` when
    it is a module of the package, and a package's ``__init__.py`` comes with any of its
    modules. Other modules (pythonfmu, numpy, ...) are not listed: pythonfmu embeds itself
    in the FMU, the rest come from the host's Python.

    Returns
    -------
    list of Path
        Resolved and sorted, without ``script`` itself.
    """
    script = Path(script).resolve()
    root = script.parent if root is None else Path(root).resolve()
    parent = model_package(root).parent
    found, todo = set(), [script]
    while todo:
        path = todo.pop()
        # The importer's package, for its relative imports (root/a/b.py and root/a/__init__.py: a).
        relative = _relative(path, root, parent)
        package = relative.parts[:-1] if relative is not None else ()
        for node in ast.walk(ast.parse(path.read_bytes(), filename=str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name.split(".") for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = [*(package[:len(package) + 1 - node.level] if node.level else ()),
                        *(node.module.split(".") if node.module else ())]
                names = [base, *([*base, alias.name] for alias in node.names)]
            else:
                continue
            for parts in names:
                for i in range(1, len(parts) + 1):      # a package's __init__ runs before its modules
                    target = _module_file(parent if parts[0] == MODEL_PACKAGE else root, parts[:i])
                    if target is not None and target != script and target not in found:
                        found.add(target)
                        todo.append(target)
    return sorted(found)


def _module_file(root: Path, parts) -> Path | None:
    """The file of the module named by ``parts`` (its dotted name, split) under ``root``, or None."""
    if not parts:
        return None
    base = root.joinpath(*parts)
    for candidate in (base / "__init__.py", base.with_name(base.name + ".py")):   # Python's order
        if candidate.is_file():
            return candidate
    return None


def _relative(path: Path, root: Path, parent: Path) -> Path | None:
    """``path`` as the module path it has in an FMU's resources: relative to ``parent`` (the
    model package's folder) within the model package, else relative to the slaves' folder
    ``root``; None if it is in neither."""
    if path.is_relative_to(parent / MODEL_PACKAGE):
        return path.relative_to(parent)
    return path.relative_to(root) if path.is_relative_to(root) else None


def _stage_modules(script: Path, dest: Path) -> list[Path]:
    """Copy `local_modules` of ``script`` into ``dest`` as the FMU's resources hold them;
    returns the top-level files and folders made there, project files for pythonfmu's builder."""
    root = script.parent.resolve()
    parent, tops = model_package(root).parent, set()
    for path in local_modules(script):
        relative = _relative(path, root, parent)
        (dest / relative).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, dest / relative)
        tops.add(dest / relative.parts[0])
    return sorted(tops)


def _builder_here(script: Path) -> bool:
    """Whether pythonfmu's builder can run in this process for ``script``.

    Not where ``import pythonfmu`` gives no installed pythonfmu with its binaries (a
    copy embedded in some FMU's resources, which a pythonfmu FMU not built here may
    have put in ``sys.modules``), nor where the slave script or the model package were
    imported from elsewhere than the script's folder and its `model_package` (another
    checkout, or an FMU built before `isolate` gave the project's FMUs names of their
    own): the builder would describe that code instead of the sources. The project's FMUs loaded in this process (a Dask
    worker, the benchmark) do not count: their modules have other names.
    """
    try:
        spec = importlib.util.find_spec("pythonfmu")
    except ValueError:                    # in sys.modules without a spec: not an installed one
        return False
    if spec is None or spec.origin is None or not (Path(spec.origin).parent / "resources" / "binaries").is_dir():
        return False
    root = script.parent.resolve()
    package = model_package(root)
    local = {script.stem} | {_relative(p, root, package.parent).parts[0].removesuffix(".py")
                             for p in local_modules(script)}
    for name, module in list(sys.modules.items()):
        top = name.split(".")[0]
        if top in local:
            file = getattr(module, "__file__", None)
            if file is None or not Path(file).resolve().is_relative_to(package if top == MODEL_PACKAGE else root):
                return False
    return True


#: pythonfmu's builder in a fresh interpreter (`build_fmu`): the same call as in-process.
_BUILD_CHILD = ("import json, sys\n"
                "from pythonfmu import FmuBuilder\n"
                "a = json.loads(sys.argv[1])\n"
                "FmuBuilder.build_FMU(a['script'], dest=a['dest'], project_files=a['files'], **a['options'])\n")


def build_fmu(script, dest, project_files=(), options=None) -> Path:
    """Build the FMU of a pythonfmu slave script into the file ``dest``; returns ``dest``.

    The one builder of the project's FMUs (`build`, the K_w2 study's controller FMUs, the
    benchmark's FmiFloor.fmu). The FMU's resources get the slave script, pythonfmu, the
    modules of its folder and of the model package the script imports (`local_modules`,
    so no build-time module such as ``semiactive.synthesis``) and ``project_files``. pythonfmu's builder runs in
    this process if it can (`_builder_here`), else in a fresh interpreter (this one's
    ``sys.executable``); then the code gets names of its own (`isolate`) and the Linux
    binary becomes the project's loader (`install_loader`). Written atomically: ``dest``
    is the old file or the new one.

    Parameters
    ----------
    script : path-like
        The slave script (its class has the FMU's name).
    dest : path-like
        The FMU file to write (``*.fmu``); its folder is created if missing.
    project_files : iterable of path-like
        More files and folders for the FMU's resources.
    options : mapping, optional
        Capability flags of pythonfmu's builder (``canHandleVariableCommunicationStepSize``
        ...), e.g. ``OPTIONS[name]``.

    Raises
    ------
    RuntimeError
        If the build in a fresh interpreter fails (with its output), or `install_loader` does.
    """
    script, dest = Path(script).resolve(), Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{dest.stem}_", dir=dest.parent) as tmp:
        tmp = Path(tmp)
        (tmp / "files").mkdir()
        files = [*_stage_modules(script, tmp / "files"), *map(Path, project_files)]
        staged = tmp / dest.name
        if _builder_here(script):
            from pythonfmu import FmuBuilder  # here: install_loader must not need pythonfmu

            FmuBuilder.build_FMU(script, dest=staged, project_files=files, **(options or {}))
        else:
            args = {"script": str(script), "dest": str(staged), "files": [str(f) for f in files],
                    "options": dict(options or {})}
            done = subprocess.run([sys.executable, "-c", _BUILD_CHILD, json.dumps(args)], cwd=tmp,
                                  capture_output=True, text=True)
            if done.returncode:
                raise RuntimeError(f"pythonfmu build of {script.name} failed:\n{done.stdout}{done.stderr}")
        isolate(staged)
        install_loader(staged)
        os.replace(staged, dest)
    log.info("built %s", dest)
    return dest


def build(out: Path, names=tuple(FMUS), cache: Path = DEFAULT_CACHE, synthesize: bool = False,
          sources: Path = FMU_SOURCES) -> list[Path]:
    """Build the named FMUs into ``out`` (`build_fmu`) from the slave scripts of ``sources``
    (default: the installed package's, `harness.paths.FMU_SOURCES`); returns their paths.
    The controller carries the designs of ``sources/designs``, or with ``synthesize`` a
    synthesis's now (`harness.build.design_files.controller_designs`). Once all of them are in
    ``out``, also writes the system structure files there (`_write_structures`)."""
    out, sources = Path(out), Path(sources)
    out.mkdir(parents=True, exist_ok=True)
    built = []
    with tempfile.TemporaryDirectory(prefix="semiactive_fmu_") as tmp:
        for name in names:
            extra = ([controller_designs(Path(tmp), Path(cache), synthesize, sources / "designs")]
                     if name == "HinfController" else [])
            built.append(build_fmu(sources / FMUS[name], out / f"{name}.fmu", extra, OPTIONS.get(name, {})))
    if all((out / f"{name}.fmu").is_file() for name in FMUS):
        _write_structures(out)
    return built


def _write_structures(out: Path) -> None:
    """The paper scenarios' closed loops as SSP archives and the main one as
    ``OspSystemStructure.xml`` next to the FMUs (harness/structure/)."""
    from harness import structure  # here: building one FMU needs none of the harness

    for path in structure.write_structures(out):
        log.info("wrote %s", path)
