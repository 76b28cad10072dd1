"""Build the project's FMUs with pythonfmu: ``python build_fmu.py [--out DIR]``.

Each FMU carries the model package ``semiactive`` in its resources, so it runs in any
host whose Python has numpy and scipy (docs/fmus.md). HinfController.fmu also carries
its H-infinity designs as data (``resources/controllers/*.npz``), synthesised here and
cached by their inputs (``--cache``), so the FMU needs neither slycot nor control.
With all three FMUs in the output directory, the closed loop of the paper's main
scenario is written next to them as ``SemiActiveSuspension.ssp`` and
``OspSystemStructure.xml`` (harness/structure.py, docs/interoperability.md).
"""
from __future__ import annotations

import argparse
import logging
import shutil
import sys
import tempfile
from pathlib import Path

from pythonfmu import FmuBuilder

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
            log.info("built %s", path)
            built.append(Path(path))
    if all((out / f"{name}.fmu").is_file() for name in FMUS):
        _write_structures(out)
    return built


def _write_structures(out: Path) -> None:
    """The closed loop of the paper's main scenario as ``SemiActiveSuspension.ssp`` and
    ``OspSystemStructure.xml`` next to the FMUs (harness/structure.py)."""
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
