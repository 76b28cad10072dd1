"""One FMU's compliance: the static checks, then the runtime checks in a child process
(`inspect_fmu`, `check_fmu`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from harness.check.description import static_problems
from harness.check.process import RUNTIME_TIMEOUT, runtime_report


@dataclass
class Report:
    """What `inspect_fmu` found in one FMU.

    ``problems`` break FMI 2.0 and compliance (each starts with its rule name);
    ``warnings`` miss one of the project's conventions (units, descriptions, a
    DefaultExperiment), each saying how to meet it with pythonfmu 0.7, and leave the FMU
    compliant; ``notes`` are for the reader (dimensionless Reals, what was exercised and
    passed, flags not exercised); ``messages`` are the FMU's own log messages from the
    runtime checks, as ``"[status] instance: text"``.
    """

    path: Path
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)

    @property
    def compliant(self) -> bool:
        return not self.problems


def inspect_fmu(path, runtime: bool = True, timeout: float = RUNTIME_TIMEOUT) -> Report:
    """Every check on one FMU (`runtime=False`: the static checks only)."""
    report = Report(Path(path))
    report.problems, report.warnings, report.notes = static_problems(path)
    if runtime:
        if any(p.startswith(("zip:", "binary:")) for p in report.problems):
            report.notes.append("runtime checks skipped: no loadable linux64 binary")
        else:
            result = runtime_report(path, timeout)
            report.problems += result["problems"]
            report.notes += result["notes"]
            report.messages = result["messages"]
    return report


def check_fmu(path, runtime: bool = True) -> list[str]:
    """The compliance problems of one FMU, each starting with its rule name; [] if compliant
    (warnings, `Report.warnings`, do not count).

    Parameters
    ----------
    path : str or Path
        The .fmu file.
    runtime : bool, default True
        Also load the FMU and run it (in a child process); False: the file only.

    Returns
    -------
    list of str
        Problems such as ``"units: unit 'm/s' (line 12) is defined but no variable or type
        uses it"``.
    """
    return inspect_fmu(path, runtime).problems
