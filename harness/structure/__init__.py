"""System structure files, the layer between the runner and the definitions: the closed
loop as SSP 1.0 archives (`harness.structure.ssp`), as libcosim's ``OspSystemStructure.xml``
(`harness.structure.osp`) and as an fmpy container FMU (`harness.structure.container`),
written from a system and a scenario and read back into them (`harness.structure.common`,
`harness.structure.files`; docs/cosimulation.md, docs/interoperability.md). It may import
``harness.definition``, ``harness.engine``, ``harness.paths`` and ``semiactive``, never
``harness.runner`` or the tools. A scenario whose system is a structure file is given
the reader `scenario_file` by its caller (``read_structure`` of
`harness.definition.scenario.Scenario.from_data`): the data flows down, read here once.
"""
from __future__ import annotations

from harness.definition.systems import is_structure_file
from harness.paths import MAIN_SCENARIO
from harness.structure.common import (
    HARNESS_ANNOTATION,
    MAX_ARCHIVE_BYTES,
    MAX_ARCHIVE_MEMBERS,
    MAX_XML_BYTES,
    MODEL_NAME,
    NS,
    OSP_ANNOTATION,
    OSP_FILE,
    OSP_NS,
    PAPER_SCENARIOS,
    SSD_FILE,
    SSP_FILE,
    Structure,
)
from harness.structure.container import CONTAINER_FILE, write_container_fmu
from harness.structure.files import fmu_directory, read, scenario_file, write_structures
from harness.structure.osp import osp_text, write_osp
from harness.structure.ssp import parameter_set_note, ssd_text, ssp_file, validate_ssd, write_ssp

__all__ = [
    "CONTAINER_FILE", "HARNESS_ANNOTATION", "MAIN_SCENARIO", "MAX_ARCHIVE_BYTES", "MAX_ARCHIVE_MEMBERS",
    "MAX_XML_BYTES", "MODEL_NAME", "NS", "OSP_ANNOTATION", "OSP_FILE", "OSP_NS", "PAPER_SCENARIOS", "SSD_FILE",
    "SSP_FILE", "Structure", "fmu_directory", "is_structure_file", "osp_text", "parameter_set_note", "read",
    "scenario_file", "ssd_text", "ssp_file", "validate_ssd", "write_container_fmu", "write_osp", "write_ssp",
    "write_structures",
]
