"""The project's paths, one home for all: every layer may import this module, which
imports nothing of the project.

Every file the harness ships is package data, found relative to the harness package
itself, so the same names hold wherever that package is: in a wheel's install the data
lies inside it (harness/fmu_src/, harness/scenarios/; pyproject.toml, [tool.setuptools]);
in a source tree, installed editable or put on PYTHONPATH (a Dask worker's, README), the
checkout's folders beside it (fmu_src/, scenarios/) are the data. Either way the files
are those of the harness that runs, never another checkout's.
"""
from __future__ import annotations

from pathlib import Path

#: The folder of the harness package (a wheel's install: site-packages/harness).
_PACKAGE = Path(__file__).resolve().parent


def _data(name: str) -> Path:
    """The package data folder ``name``: inside the harness package if it is there (a
    wheel's install), else beside it (a source tree)."""
    inside = _PACKAGE / name
    return inside if inside.is_dir() else _PACKAGE.parent / name


#: The FMU directory the commands use by default, relative to the current folder
#: (``make fmus`` writes it in the project's top folder).
DEFAULT_FMUS = Path("build") / "fmus"
#: The FMUs' sources: the slave scripts, designs/ and native/ (fmu_src/ in the checkout).
#: The model package they import, and the FMUs ship, is the installed ``semiactive``.
FMU_SOURCES = _data("fmu_src")
#: The shipped H-infinity designs (NAME.npz, and designs.json: what each was made from).
DESIGNS_DIR = FMU_SOURCES / "designs"
#: The forwarder every Linux FMU ships as its binary (harness.build.loader).
LOADER_SOURCE = FMU_SOURCES / "native" / "pythonfmu_loader.c"
#: The shipped system files (harness/definition/systems/NAME.toml).
SYSTEMS_DIR = _PACKAGE / "definition" / "systems"
#: The shipped scenarios, and the paper's main one (the build writes its SSP/OSP files).
SCENARIOS_DIR = _data("scenarios")
MAIN_SCENARIO = SCENARIOS_DIR / "paper_antiphase.toml"
