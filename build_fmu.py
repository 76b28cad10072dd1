"""Build the project's FMUs with pythonfmu: ``python build_fmu.py [--out DIR]``.

Each FMU carries in its resources the modules of the model package ``semiactive`` that its
slave imports (`local_modules`; not the build-time ``synthesis``), so it runs in any
host whose Python has numpy and scipy (docs/fmus.md). All its Python code -- the slave
script, that package and the pythonfmu package pythonfmu embeds -- lives under names of
its own (`isolate`), so that FMUs sharing one interpreter never run each other's code nor
the source tree's (docs/fmus.md, "Self-contained"). HinfController.fmu also carries
its H-infinity designs as data (``resources/controllers/*.npz``), synthesised here and
cached by their inputs (``--cache``), so the FMU needs neither slycot nor control.
With all three FMUs in the output directory, the closed loop of the paper's main
scenario is written next to them as ``SemiActiveSuspension.ssp`` and
``OspSystemStructure.xml``, and that of the coordinate-road scenario as
``SemiActiveSuspension_paper_coordinate.ssp``: one SSP per scenario, its one parameter set
named after it (harness/structure/, docs/interoperability.md).

On Linux every FMU's binary is then replaced by the project's loader
(`install_loader`, fmu_src/native/pythonfmu_loader.c, compiled with gcc): the FMU loads and
exits cleanly in any FMI host, with no LD_PRELOAD or PYTHONHOME, bound to the Python
environment that built it (docs/interoperability.md, "Running from C/C++ hosts").
`build_fmu` does both for one slave script; the studies' controller FMUs and the
benchmark's FmiFloor.fmu are built with it too.
"""
from __future__ import annotations

import argparse
import ast
import hashlib
import importlib.util
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCES = HERE / "fmu_src"
#: FMU name -> slave script; the script's class has the FMU's name.
FMUS = {"VehiclePlant": "VehiclePlant.py", "Road": "Road.py", "HinfController": "HinfController.py"}
#: Capability flags that differ from pythonfmu's defaults: the controller's designs are
#: discretised for one step size, so it refuses others; every FMU gets and sets its whole
#: state, serialized too (semiactive.fmi, tests/test_state.py).
_STATE = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}
OPTIONS = {"VehiclePlant": _STATE, "Road": _STATE,
           "HinfController": {"canHandleVariableCommunicationStepSize": False, **_STATE}}
DEFAULT_CACHE = HERE / "build" / "cache"
#: The H-infinity designs the controller FMU ships, kept in the repository so that a
#: default install builds the FMUs without python-control and slycot; made by
#: ``python build_fmu.py --update-designs`` ([synthesis] extra), ``designs.json`` holding
#: the key each was made for (a synthesis's `semiactive.synthesis.design_key`, a reduced
#: design's `semiactive.reduction.reduced_key`)
#: (tests/test_controller.py checks they are this code's).
DESIGNS_DIR = SOURCES / "designs"
#: The forwarder every Linux FMU ships as its binary (`install_loader`).
LOADER_SOURCE = SOURCES / "native" / "pythonfmu_loader.c"
#: pythonfmu's own binary, renamed next to the loader: binaries/linux64/<MODEL>.pythonfmu.so
REAL_SUFFIX = ".pythonfmu.so"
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

log = logging.getLogger("build_fmu")


def local_modules(script: Path, root: Path = SOURCES) -> list[Path]:
    """The files under ``root`` that ``script`` imports, transitively: what its FMU must ship.

    Read from the import statements (`ast`), every one of them, inside functions too, so
    a lazy import is shipped as well; ``from package import name`` counts ``name`` when
    it is a module of the package, and a package's ``__init__.py`` comes with any of its
    modules. Modules outside ``root`` (pythonfmu, numpy, ...) are not listed: pythonfmu
    embeds itself in the FMU, the rest come from the host's Python.

    Returns
    -------
    list of Path
        Resolved and sorted, without ``script`` itself.
    """
    root, script = Path(root).resolve(), Path(script).resolve()
    found, todo = set(), [script]
    while todo:
        path = todo.pop()
        # The importer's package, for its relative imports (root/a/b.py and root/a/__init__.py: a).
        package = path.relative_to(root).parts[:-1] if path.is_relative_to(root) else ()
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
                    target = _module_file(root, parts[:i])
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


def _stage_modules(script: Path, dest: Path) -> list[Path]:
    """Copy `local_modules` of ``script`` into ``dest`` as they lie under `SOURCES`; returns
    the top-level files and folders made there, project files for pythonfmu's builder."""
    tops = set()
    for path in local_modules(script):
        relative = path.relative_to(SOURCES.resolve())
        (dest / relative).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, dest / relative)
        tops.add(dest / relative.parts[0])
    return sorted(tops)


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
    with zipfile.ZipFile(fmu_path) as z:
        entries = {info.filename: (info, z.read(info)) for info in z.infolist()}
    model = ET.fromstring(entries["modelDescription.xml"][1]).find("CoSimulation").get("modelIdentifier")
    script = entries[SLAVE_MODULE][1].decode().strip()
    h = content_hash(model, entries)
    tops = {name.split("/")[1].removesuffix(".py") for name in entries if name.startswith("resources/")}
    renames = {name: f"{name}_{model}_{h}" for name in SHARED_NAMES if name in tops}
    renames[script] = f"{script}_{h}"
    renamed = {}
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
        renamed["/".join(parts)] = (info, data)
    renamed[SLAVE_MODULE] = (entries[SLAVE_MODULE][0], renames[script].encode())
    staged = fmu_path.with_name(f".{fmu_path.name}.isolate.tmp")
    try:
        with zipfile.ZipFile(staged, "w") as z:
            for name, (info, data) in renamed.items():
                copy = zipfile.ZipInfo(name, date_time=info.date_time)
                copy.compress_type, copy.external_attr = info.compress_type, info.external_attr
                z.writestr(copy, data)
        os.replace(staged, fmu_path)
    finally:
        staged.unlink(missing_ok=True)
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


def _controller_designs(dest: Path, cache: Path, synthesize: bool = False) -> Path:
    """The H-infinity designs the controller FMU carries, as ``dest/controllers/*.npz``:
    the shipped ones (`DESIGNS_DIR`), or with ``synthesize`` those of a synthesis now
    (through the cache ``cache``), the reduced ones reduced from it (needs the [synthesis]
    extra)."""
    from semiactive.domain import CONTROLLER_RESOURCES, MATRIX_DESIGNS
    folder = dest / CONTROLLER_RESOURCES
    folder.mkdir()
    for design in MATRIX_DESIGNS:
        if synthesize:
            from semiactive import reduction   # build time only: needs control and slycot
            reduction.matrix_design(design, cache).save(folder / f"{design}.npz")
        else:
            shutil.copyfile(DESIGNS_DIR / f"{design}.npz", folder / f"{design}.npz")
        log.info("design %s ready", design)
    return folder


def update_designs(cache: Path = DEFAULT_CACHE) -> dict[str, str]:
    """Synthesise the H-infinity designs with this code, reduce those of
    `semiactive.reduction.REDUCED` (at their shipped orders), and ship them: `DESIGNS_DIR`/*.npz
    (a file that holds the same design, `semiactive.equivalence.same_design`, is kept as it is)
    and ``designs.json`` (each design's `semiactive.reduction.matrix_design_key`: the synthesis
    key of a full design; for a reduced one its full design's key, the reduction code and the
    order); returns the keys. Needs the [synthesis] extra."""
    if str(SOURCES) not in sys.path:
        sys.path.insert(0, str(SOURCES))
    from semiactive import equivalence, reduction
    from semiactive.controller import DiscreteController
    from semiactive.domain import MATRIX_DESIGNS

    keys = {}
    for design in MATRIX_DESIGNS:
        fresh, path = reduction.matrix_design(design, cache), DESIGNS_DIR / f"{design}.npz"
        # No churn in git: the shipped file stays if it is the same design in another state
        # basis (another BLAS or processor flips states' signs; semiactive.equivalence).
        if not (path.is_file() and equivalence.same_design(DiscreteController.load(path), fresh)):
            fresh.save(path)
        keys[design] = reduction.matrix_design_key(design)
    (DESIGNS_DIR / "designs.json").write_text(json.dumps(keys, indent=1, sort_keys=True) + "\n")
    return keys


def _builder_here(script: Path) -> bool:
    """Whether pythonfmu's builder can run in this process for ``script``.

    Not where ``import pythonfmu`` gives no installed pythonfmu with its binaries (a
    copy embedded in some FMU's resources, which a pythonfmu FMU not built here may
    have put in ``sys.modules``), nor where the slave script or the model package were
    imported from elsewhere than `SOURCES` (another checkout, or an FMU built before
    `isolate` gave the project's FMUs names of their own): the builder would describe
    that code instead of the sources. The project's FMUs loaded in this process (a Dask
    worker, the benchmark) do not count: their modules have other names.
    """
    try:
        spec = importlib.util.find_spec("pythonfmu")
    except ValueError:                    # in sys.modules without a spec: not an installed one
        return False
    if spec is None or spec.origin is None or not (Path(spec.origin).parent / "resources" / "binaries").is_dir():
        return False
    sources = SOURCES.resolve()
    local = {script.stem} | {p.relative_to(sources).parts[0].removesuffix(".py") for p in local_modules(script)}
    for name, module in list(sys.modules.items()):
        if name.split(".")[0] in local:
            file = getattr(module, "__file__", None)
            if file is None or not Path(file).resolve().is_relative_to(sources):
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
    modules of `SOURCES` the script imports (`local_modules`, so no build-time module
    such as ``semiactive.synthesis``) and ``project_files``. pythonfmu's builder runs in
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
            from pythonfmu import FmuBuilder      # here: install_loader must not need pythonfmu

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


def build(out: Path, names=tuple(FMUS), cache: Path = DEFAULT_CACHE, synthesize: bool = False) -> list[Path]:
    """Build the named FMUs into ``out`` (`build_fmu`); returns their paths. The controller
    carries the shipped designs, or with ``synthesize`` a synthesis's now (`_controller_designs`).
    Once all of them are in ``out``, also writes the system structure files there
    (`_write_structures`)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if str(SOURCES) not in sys.path:
        sys.path.insert(0, str(SOURCES))
    built = []
    with tempfile.TemporaryDirectory(prefix="semiactive_fmu_") as tmp:
        for name in names:
            extra = [_controller_designs(Path(tmp), Path(cache), synthesize)] if name == "HinfController" else []
            built.append(build_fmu(SOURCES / FMUS[name], out / f"{name}.fmu", extra, OPTIONS.get(name, {})))
    if all((out / f"{name}.fmu").is_file() for name in FMUS):
        _write_structures(out)
    return built


def _c_string(text: str) -> str:
    """``text`` as a C string literal: every byte but [A-Za-z0-9/._+-] as an octal escape."""
    safe = set(b"abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789/._+-")
    return '"' + "".join(chr(b) if b in safe else f"\\{b:03o}" for b in os.fsencode(text)) + '"'


def _fmi_headers() -> Path:
    """The FMI 2.0 headers fmpy ships (fmpy/c-code), found without importing fmpy."""
    spec = importlib.util.find_spec("fmpy")
    for folder in (spec.submodule_search_locations or []) if spec else []:
        if (Path(folder) / "c-code" / "fmi2Functions.h").is_file():
            return Path(folder) / "c-code"
    raise RuntimeError("install_loader needs the FMI 2.0 headers of fmpy (fmpy/c-code): install fmpy")


def install_loader(fmu_path: Path, python: str | None = None) -> bool:
    """Make a pythonfmu FMU load and exit cleanly in any FMI host on Linux; in place.

    ``binaries/linux64/<MODEL>.so`` becomes the loader, fmu_src/native/pythonfmu_loader.c compiled
    with gcc (``$CC`` if set) for this FMU, and pythonfmu's binary moves next to it as
    ``<MODEL>.pythonfmu.so``. The loader loads the Python C API globally when the host
    has none, starts a Python it has to start itself, isolated, with ``python`` as its
    program (default: this interpreter, ``sys.executable``, so its virtual environment),
    checks the arguments pythonfmu takes on trust (the GUID, the resource location, NULL
    pointers), escapes '%' in every message to the host's logger, keeps pythonfmu from
    re-creating the slave's classes on every instantiation, and fixes pythonfmu 0.7.0's
    use-after-free at exit; the file's comment says how. Baked in: the modelDescription's
    guid, the paths of this interpreter's libpython (sysconfig LIBDIR/INSTSONAME, then the
    soname alone) and of ``python``, so the FMU is bound to this Python installation
    (docs/fmus.md); compiled against this Python's ``Python.h`` (its PyConfig struct). The
    modelDescription.xml is unchanged. Idempotent: an FMU that has the loader gets a
    freshly compiled one.

    Returns False, changing nothing, if this is not Linux or the FMU has no
    ``binaries/linux64`` binary: Windows and macOS binaries stay as pythonfmu made them.

    Raises
    ------
    RuntimeError
        If there is no C compiler or it fails, or this Python has no ``Python.h``.
    """
    fmu_path = Path(fmu_path)
    if not sys.platform.startswith("linux"):
        log.info("%s: not Linux, the binaries stay pythonfmu's", fmu_path.name)
        return False
    with zipfile.ZipFile(fmu_path) as z:
        entries = {info.filename: (info, z.read(info)) for info in z.infolist()}
    md = ET.fromstring(entries["modelDescription.xml"][1])
    model = md.find("CoSimulation").get("modelIdentifier")
    binary, real = f"binaries/linux64/{model}.so", f"binaries/linux64/{model}{REAL_SUFFIX}"
    if real in entries:
        pythonfmu_binary = entries[real][1]            # installed before: rebuild the loader
    elif binary in entries:
        pythonfmu_binary = entries[binary][1]
    else:
        log.info("%s: no %s, nothing to do", fmu_path.name, binary)
        return False
    compiler = os.environ.get("CC") or "gcc"
    if shutil.which(compiler) is None:
        raise RuntimeError(f"install_loader: no C compiler ({compiler}); the FMUs' Linux loader is "
                           f"compiled at build time with gcc (docs/interoperability.md)")
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    if ".so" not in soname:                               # a static Python: libpython3.11.a
        soname = f"libpython{sysconfig.get_python_version()}.so.1.0"
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        log.warning("%s: %s is a static Python: only a Python host can run this FMU",
                    fmu_path.name, sys.executable)
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").is_file():
        raise RuntimeError(f"install_loader: {include} has no Python.h; the loader needs this Python's "
                           f"headers (its PyConfig struct) to start the interpreter in C hosts")
    config = {"LOADER_MODEL": model, "LOADER_GUID": md.get("guid"),
              "LOADER_REAL_BINARY": f"{model}{REAL_SUFFIX}",
              "LOADER_LIBPYTHON": os.path.join(libdir, soname),
              "LOADER_LIBPYTHON_SONAME": soname,
              "LOADER_PYTHON": os.path.abspath(python or sys.executable)}   # not resolved: the venv's
    with tempfile.TemporaryDirectory(prefix="fmu_loader_") as tmp:
        tmp = Path(tmp)
        (tmp / "loader_config.h").write_text(
            "".join(f"#define {key} {_c_string(value)}\n" for key, value in config.items()))
        loader = tmp / f"{model}.so"
        command = [compiler, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC",
                   "-fvisibility=hidden", f"-I{_fmi_headers()}", f"-I{include}", f"-I{tmp}",
                   '-DLOADER_CONFIG="loader_config.h"', "-o", str(loader), str(LOADER_SOURCE),
                   "-Wl,--no-undefined", "-pthread", "-ldl"]
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode:
            raise RuntimeError(f"install_loader: compiling {LOADER_SOURCE.name} failed:\n"
                               f"{' '.join(command)}\n{done.stdout}{done.stderr}")
        date_time = entries[binary][0].date_time if binary in entries else (1980, 1, 1, 0, 0, 0)
        _rewrite(fmu_path, entries, {binary: loader.read_bytes(), real: pythonfmu_binary}, date_time)
    log.info("%s: loader installed (%s, %s)", fmu_path.name, config["LOADER_LIBPYTHON"],
             config["LOADER_PYTHON"])
    return True


def _rewrite(fmu_path: Path, entries: dict, replaced: dict, date_time) -> None:
    """Write the FMU ``fmu_path`` again, atomically: its ``entries`` (name -> (ZipInfo, data))
    but those in ``replaced`` (name -> data), which become executables of ``date_time``."""
    staged = fmu_path.with_name(f".{fmu_path.name}.loader.tmp")
    try:
        with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as z:
            for name, (info, data) in entries.items():
                if name not in replaced:
                    z.writestr(info, data)
            for name, data in replaced.items():
                info = zipfile.ZipInfo(name, date_time=date_time)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o755 << 16
                z.writestr(info, data)
        os.replace(staged, fmu_path)
    finally:
        staged.unlink(missing_ok=True)


def _write_structures(out: Path) -> None:
    """The paper scenarios' closed loops as SSP archives and the main one as
    ``OspSystemStructure.xml`` next to the FMUs (harness/structure/)."""
    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    from harness import structure

    for path in structure.write_structures(out):
        log.info("wrote %s", path)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "build" / "fmus",
                        help="output directory (default: build/fmus)")
    parser.add_argument("--cache", type=Path, default=DEFAULT_CACHE,
                        help="cache of synthesised controllers (default: build/cache)")
    parser.add_argument("--synthesize", action="store_true",
                        help="synthesise the H-infinity designs now instead of shipping fmu_src/designs "
                             "(needs the [synthesis] extra: control, slycot)")
    parser.add_argument("--update-designs", action="store_true",
                        help="synthesise the designs and write them to fmu_src/designs (then build)")
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"FMUs to build, of {', '.join(FMUS)} (default: all)")
    args = parser.parse_args(argv)
    unknown = set(args.names) - set(FMUS)
    if unknown:
        parser.error(f"unknown FMU {', '.join(sorted(unknown))}; known: {', '.join(FMUS)}")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.update_designs:
        for design, key in update_designs(args.cache).items():
            print(f"{DESIGNS_DIR / design}.npz: key {key[:20]}")
    for path in build(args.out, tuple(args.names) or tuple(FMUS), args.cache, args.synthesize):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
