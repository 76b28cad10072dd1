"""The project's paths, one home for all: every layer may import this module, which
imports nothing of the project.

Every file the harness ships is package data, found through the installed package
(`importlib.util.find_spec`), so the same names hold in a source checkout installed editable
and in a wheel's install: the FMUs' sources are the package ``harness.fmu_src`` (the
folder fmu_src/ of the checkout), the scenarios ``harness.scenarios`` (scenarios/) and
the system files ``harness.definition.systems`` (pyproject.toml, [tool.setuptools]).
"""
from __future__ import annotations

import importlib.util
from pathlib import Path


def _folder(package: str) -> Path:
    """The folder of the data package ``package`` (a regular package, ``__init__.py`` its
    origin) where the installed package has it; found, not imported. Not
    `importlib.resources.files`, which costs the lean start 20-30 ms (zipfile, threading)."""
    return Path(importlib.util.find_spec(package).origin).parent


#: The FMU directory the commands use by default, relative to the current folder
#: (``make fmus`` writes it in the project's top folder).
DEFAULT_FMUS = Path("build") / "fmus"
#: The FMUs' sources: the slave scripts, designs/ and native/ (fmu_src/ in the checkout).
#: The model package they import, and the FMUs ship, is the installed ``semiactive``.
FMU_SOURCES = _folder("harness.fmu_src")
#: The shipped H-infinity designs (NAME.npz, and designs.json: what each was made from).
DESIGNS_DIR = FMU_SOURCES / "designs"
#: The forwarder every Linux FMU ships as its binary (harness.build.loader).
LOADER_SOURCE = FMU_SOURCES / "native" / "pythonfmu_loader.c"
#: The shipped system files (harness/definition/systems/NAME.toml).
SYSTEMS_DIR = _folder("harness") / "definition" / "systems"
#: The shipped scenarios, and the paper's main one (the build writes its SSP/OSP files).
SCENARIOS_DIR = _folder("harness.scenarios")
MAIN_SCENARIO = SCENARIOS_DIR / "paper_antiphase.toml"
