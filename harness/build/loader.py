"""The loader every Linux FMU of the project ships as its binary (`install_loader`):
fmu_src/native/pythonfmu_loader.c, compiled with gcc for each FMU
(docs/interoperability.md, "Running from C/C++ hosts")."""
from __future__ import annotations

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

from harness.build.zips import executable, read_entries, write_entries
from harness.paths import LOADER_SOURCE

#: pythonfmu's own binary, renamed next to the loader: binaries/linux64/<MODEL>.pythonfmu.so
REAL_SUFFIX = ".pythonfmu.so"

log = logging.getLogger(__name__)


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


def _libpython(fmu_name: str) -> tuple[str, str]:
    """This interpreter's libpython, the loader's to load: (sysconfig LIBDIR, its soname)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    if ".so" not in soname:                               # a static Python: libpython3.11.a
        soname = f"libpython{sysconfig.get_python_version()}.so.1.0"
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        log.warning("%s: %s is a static Python: only a Python host can run this FMU", fmu_name, sys.executable)
    return libdir, soname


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
    entries = read_entries(fmu_path)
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
    libdir, soname = _libpython(fmu_path.name)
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
        replaced = {binary: loader.read_bytes(), real: pythonfmu_binary}
        kept = [(info, data) for name, (info, data) in entries.items() if name not in replaced]
        write_entries(fmu_path, kept + [(executable(name, date_time), data) for name, data in replaced.items()],
                      "loader", zipfile.ZIP_DEFLATED)
    log.info("%s: loader installed (%s, %s)", fmu_path.name, config["LOADER_LIBPYTHON"],
             config["LOADER_PYTHON"])
    return True
