"""The structure files as a whole: the build's (`write_structures`), reading either
format (`read`), the directory of a file's FMUs (`fmu_directory`), and the reader of a file
for a scenario that names it as its system (`scenario_file`).
"""
from __future__ import annotations

import contextlib
from dataclasses import replace
from pathlib import Path

from harness.definition.config import ConfigError
from harness.definition.scenario import Scenario, StructureFile
from harness.definition.systems import load_system
from harness.engine.fmu import FmuFileError
from harness.engine.system import System
from harness.structure.common import OSP_FILE, PAPER_SCENARIOS, Structure
from harness.structure.osp import read_osp, write_osp
from harness.structure.ssp import extracted, read_ssp, ssp_file, write_ssp


def write_structures(out_dir, scenarios=None, system=None) -> list[Path]:
    """Write the system structure files into ``out_dir`` (which holds the FMUs): for each
    of ``scenarios`` (default: `PAPER_SCENARIOS`; paths or `Scenario` objects) an SSP
    archive, `ssp_file` of the scenario's stem, whose parameter set is named after it;
    for the first one also ``OspSystemStructure.xml``. On ``system`` (default: each
    scenario's own).

    One archive per scenario, not several parameter sets in one: the tools disagree on
    which of a component's bindings they apply (harness.structure.ssp). The parameter values
    are `Scenario.parameters`, the step is the scenario's, the stop time its duration.
    """
    out_dir = Path(out_dir)
    written = []
    for i, scenario in enumerate(PAPER_SCENARIOS if scenarios is None else scenarios):
        if not isinstance(scenario, Scenario):
            scenario = Scenario.load(scenario, scenario_file)
        on = _with_step(system if system is not None else load_system(scenario.system), scenario.step)
        parameters = scenario.parameters(on)
        name = Path(scenario.source).stem
        written.append(write_ssp(out_dir / ssp_file(name), on, parameters, out_dir, stop=scenario.duration,
                                 parameter_set=name, description=scenario.description))
        if i == 0:
            written.append(write_osp(out_dir / OSP_FILE, on, parameters, out_dir, stop=scenario.duration))
    return written


def _with_step(system: System, step: float) -> System:
    return replace(system, step=float(step))


def read(path) -> Structure:
    """Read an SSP archive (``.ssp``) or an OSP system structure (``.xml``).

    Raises
    ------
    ConfigError
        Naming the file, the element or attribute and what is allowed.
    FileNotFoundError
        If there is no such file.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no system structure file {path}")
    if path.suffix.lower() == ".ssp":
        return read_ssp(path)
    if path.suffix.lower() == ".xml":
        return read_osp(path)
    raise ConfigError(str(path), "(file)", "not a system structure file",
                      "an SSP archive (.ssp) or an OspSystemStructure.xml (.xml)")


@contextlib.contextmanager
def fmu_directory(structure: Structure | StructureFile):
    """The directory the structure's component FMU paths are relative to (a `Structure`
    or the `StructureFile` of a scenario: its ``path`` and ``system``), for the
    duration of the ``with``: for an SSP a temporary extraction of the component FMUs
    of the archive (`harness.structure.ssp.extracted`, whose refusals it raises), for an
    OSP file its directory.

    An `FmuFileError` raised in the ``with`` for an FMU of the extraction names it as
    the archive's member (``x.ssp: resources/Road.fmu``), not as the temporary file.
    """
    if structure.path.suffix.lower() != ".ssp":
        yield structure.path.parent
        return
    with extracted(structure.path, [c.fmu for c in structure.system.components]) as base:
        try:
            yield base
        except FmuFileError as e:
            member = Path(e.path)
            if base not in member.parents:
                raise
            raise e.named(f"{structure.path}: {member.relative_to(base).as_posix()}") from None


def scenario_file(path) -> StructureFile:
    """The structure file ``path`` as a scenario takes it (`Structure.scenario_file`): the
    reader that the callers above pass down to scenarios whose ``system`` names such a file
    (``read_structure`` of `harness.definition.scenario.Scenario.from_data`).

    Raises
    ------
    ConfigError
        Naming the file, the element and what is allowed.
    FileNotFoundError
        If there is no such file.
    """
    return read(path).scenario_file()
