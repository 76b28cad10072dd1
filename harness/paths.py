"""The project's paths, one home for all: every layer may import this module, which
imports nothing of the project."""
from __future__ import annotations

from pathlib import Path

#: The project's top folder (the harness runs from its source tree, installed editable).
ROOT = Path(__file__).resolve().parents[1]
#: The FMU directory the commands use by default, relative to the current folder
#: (``make fmus`` writes it in the project's top folder).
DEFAULT_FMUS = Path("build") / "fmus"
#: The FMUs' sources (slave scripts, the model package, the loader).
FMU_SOURCES = ROOT / "fmu_src"
#: The shipped H-infinity designs (NAME.npz, and designs.json: what each was made from).
DESIGNS_DIR = FMU_SOURCES / "designs"
#: The shipped system files (harness/definition/systems/NAME.toml).
SYSTEMS_DIR = ROOT / "harness" / "definition" / "systems"
#: The shipped scenarios, and the paper's main one (the build writes its SSP/OSP files).
SCENARIOS_DIR = ROOT / "scenarios"
MAIN_SCENARIO = SCENARIOS_DIR / "paper_antiphase.toml"
