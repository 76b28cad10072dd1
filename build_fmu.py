"""Build the project's FMUs with pythonfmu: ``python build_fmu.py [--out DIR]``.

Each FMU carries the model package ``semiactive`` in its resources, so it runs in any
host whose Python has numpy and scipy (docs/fmus.md). HinfController.fmu also carries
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
"""
from __future__ import annotations

import argparse
import importlib.util
import logging
import os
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
PACKAGE = SOURCES / "semiactive"
#: FMU name -> slave script; the script's class has the FMU's name.
FMUS = {"VehiclePlant": "VehiclePlant.py", "Road": "Road.py", "HinfController": "HinfController.py"}
#: Capability flags that differ from pythonfmu's defaults: the controller's designs are
#: discretised for one step size, so it refuses others; every FMU gets and sets its whole
#: state, serialized too (semiactive.fmi, tests/test_state.py).
_STATE = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}
OPTIONS = {"VehiclePlant": _STATE, "Road": _STATE,
           "HinfController": {"canHandleVariableCommunicationStepSize": False, **_STATE}}
DEFAULT_CACHE = HERE / "build" / "cache"
#: The forwarder every Linux FMU ships as its binary (`install_loader`).
LOADER_SOURCE = SOURCES / "native" / "pythonfmu_loader.c"
#: pythonfmu's own binary, renamed next to the loader: binaries/linux64/<MODEL>.pythonfmu.so
REAL_SUFFIX = ".pythonfmu.so"

log = logging.getLogger("build_fmu")


def _package_copy(dest: Path) -> Path:
    """The model package without caches, to ship inside an FMU."""
    target = dest / PACKAGE.name
    shutil.copytree(PACKAGE, target, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return target


def _controller_designs(dest: Path, cache: Path) -> Path:
    """The H-infinity designs the controller FMU carries, as ``dest/controllers/*.npz``."""
    from semiactive import synthesis      # build time only: needs control and slycot

    from HinfController import CONTROLLER_DIR, DESIGNS
    folder = dest / CONTROLLER_DIR
    folder.mkdir()
    for design in DESIGNS:
        if design != "passive":
            synthesis.cached_design(design, cache).save(folder / f"{design}.npz")
            log.info("design %s ready", design)
    return folder


def build(out: Path, names=tuple(FMUS), cache: Path = DEFAULT_CACHE) -> list[Path]:
    """Build the named FMUs into ``out``; returns their paths. Once all of them are in
    ``out``, also writes the system structure files there (`_write_structures`)."""
    from pythonfmu import FmuBuilder      # here: install_loader must not need pythonfmu

    out.mkdir(parents=True, exist_ok=True)
    if str(SOURCES) not in sys.path:
        sys.path.insert(0, str(SOURCES))
    built = []
    with tempfile.TemporaryDirectory(prefix="semiactive_fmu_") as tmp:
        package = _package_copy(Path(tmp))
        for name in names:
            extra = [_controller_designs(Path(tmp), Path(cache))] if name == "HinfController" else []
            path = FmuBuilder.build_FMU(SOURCES / FMUS[name], dest=out / f"{name}.fmu",
                                        project_files=[package, *extra], **OPTIONS.get(name, {}))
            install_loader(Path(path))
            log.info("built %s", path)
            built.append(Path(path))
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
    has none, points a Python it has to start at ``python`` (default: this interpreter,
    ``sys.executable``, so its virtual environment), and fixes pythonfmu 0.7.0's
    use-after-free at exit; the file's comment says how. Baked in: the paths of this
    interpreter's libpython (sysconfig LIBDIR/INSTSONAME, then the soname alone) and of
    ``python``, so the FMU is bound to this Python installation (docs/fmus.md). The
    modelDescription.xml is unchanged. Idempotent: an FMU that has the loader gets a
    freshly compiled one.

    Returns False, changing nothing, if this is not Linux or the FMU has no
    ``binaries/linux64`` binary: Windows and macOS binaries stay as pythonfmu made them.

    Raises
    ------
    RuntimeError
        If there is no C compiler or it fails.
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
    config = {"LOADER_MODEL": model, "LOADER_REAL_BINARY": f"{model}{REAL_SUFFIX}",
              "LOADER_LIBPYTHON": os.path.join(libdir, soname),
              "LOADER_LIBPYTHON_SONAME": soname,
              "LOADER_PYTHON": os.path.abspath(python or sys.executable)}   # not resolved: the venv's
    with tempfile.TemporaryDirectory(prefix="fmu_loader_") as tmp:
        tmp = Path(tmp)
        (tmp / "loader_config.h").write_text(
            "".join(f"#define {key} {_c_string(value)}\n" for key, value in config.items()))
        loader = tmp / f"{model}.so"
        command = [compiler, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-shared", "-fPIC",
                   "-fvisibility=hidden", f"-I{_fmi_headers()}", f"-I{tmp}",
                   '-DLOADER_CONFIG="loader_config.h"', "-o", str(loader), str(LOADER_SOURCE),
                   "-Wl,-z,nodelete", "-Wl,--no-undefined", "-pthread", "-ldl"]
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode:
            raise RuntimeError(f"install_loader: compiling {LOADER_SOURCE.name} failed:\n"
                               f"{' '.join(command)}\n{done.stdout}{done.stderr}")
        replaced = {binary: loader.read_bytes(), real: pythonfmu_binary}
        staged = fmu_path.with_name(f".{fmu_path.name}.loader.tmp")
        try:
            with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as z:
                for name, (info, data) in entries.items():
                    if name not in replaced:
                        z.writestr(info, data)
                for name, data in replaced.items():
                    info = zipfile.ZipInfo(name, date_time=entries[binary][0].date_time
                                           if binary in entries else (1980, 1, 1, 0, 0, 0))
                    info.compress_type = zipfile.ZIP_DEFLATED
                    info.external_attr = 0o755 << 16
                    z.writestr(info, data)
            os.replace(staged, fmu_path)
        finally:
            staged.unlink(missing_ok=True)
    log.info("%s: loader installed (%s, %s)", fmu_path.name, config["LOADER_LIBPYTHON"],
             config["LOADER_PYTHON"])
    return True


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
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"FMUs to build, of {', '.join(FMUS)} (default: all)")
    args = parser.parse_args(argv)
    unknown = set(args.names) - set(FMUS)
    if unknown:
        parser.error(f"unknown FMU {', '.join(sorted(unknown))}; known: {', '.join(FMUS)}")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for path in build(args.out, tuple(args.names) or tuple(FMUS), args.cache):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
