"""FMI 2.0 compliance checker for any FMU (the project's or a user's) and the system
structure files (a tool layer, ``python -m harness.check FMU...`` or ``python -m harness
check``): FMI 2.0 violations are problems, the project's conventions (units, descriptions,
a DefaultExperiment) warnings. Static checks of the file (`description`: fmpy's
validation, the FMI 2.0 schema, the FMI 2.0 tables in `fmi2`, the rules in `variables`,
`units`, `model_structure`), runtime checks on
instances of the engine's `harness.engine.fmu.Slave` (`runtime`) in a child process
(`process`), the SSP/OSP checks (`structure_files`), one FMU's `Report` (`report`) and the
command line (`cli`); docs/interoperability.md lists every rule. It may import
harness.engine, harness.definition, harness.structure, harness.paths and semiactive, never
harness.studies, harness.runner, control, slycot or dask (``import harness.check`` stays
light: lxml and fmpy.validation are imported where used).

Examples
--------
>>> check_fmu("build/fmus/Road.fmu")                  # doctest: +SKIP
[]
$ python -m harness.check build/fmus/*.fmu
$ python -m harness.check --static-only broken.fmu
"""
from __future__ import annotations

from harness.check.cli import EPILOG, add_arguments, main, run
from harness.check.description import static_problems
from harness.check.fmi2 import ALLOWED_CAUSALITIES, INITIAL_CASE, INITIAL_VALUES
from harness.check.process import RUNTIME_TIMEOUT, runtime_report
from harness.check.report import Report, check_fmu, inspect_fmu
from harness.check.runtime import runtime_checks
from harness.check.structure_files import check_structure
from harness.check.units import DIMENSIONLESS_WORDS, UNIT_SYMBOLS

__all__ = ["ALLOWED_CAUSALITIES", "DIMENSIONLESS_WORDS", "EPILOG", "INITIAL_CASE", "INITIAL_VALUES",
           "RUNTIME_TIMEOUT", "Report", "UNIT_SYMBOLS", "add_arguments", "check_fmu", "check_structure",
           "inspect_fmu", "main", "run", "runtime_checks", "runtime_report", "static_problems"]
