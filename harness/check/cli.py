"""The checker's command line: `add_arguments` and `run` (also ``python -m harness check``)
and `main` (``python -m harness.check``)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from harness.check.report import inspect_fmu
from harness.check.structure_files import check_structure
from harness.paths import DEFAULT_FMUS
from harness.structure import is_structure_file

EPILOG = """\
examples:
  python -m harness.check build/fmus/*.fmu
  python -m harness.check --fmus build/fmus --messages
  python -m harness.check --static-only my_copy.fmu
"""


def _fmu_paths(args) -> list[Path]:
    paths = []
    for item in args.paths or [args.fmus]:
        item = Path(item)
        paths += (sorted(item.glob("*.fmu")) + sorted(item.glob("*.ssp"))
                  + sorted(item.glob("OspSystemStructure.xml"))) if item.is_dir() else [item]
    return paths


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the checker's arguments (FMU paths, ``--fmus``, ``--static-only``, ``--messages``).

    ``--fmus`` is kept if the parser has it already (``python -m harness``'s subcommands).
    """
    parser.add_argument("paths", nargs="*", metavar="FMU",
                        help="FMU files, system structure files (.ssp, OspSystemStructure.xml) "
                             "or directories of them (default: --fmus)")
    try:
        parser.add_argument("--fmus", type=Path, default=DEFAULT_FMUS,
                            help=f"directory with the FMUs when no FMU is named (default: {DEFAULT_FMUS})")
    except argparse.ArgumentError:       # added by the caller already
        pass
    parser.add_argument("--static-only", action="store_true",
                        help="check the files only; do not load and run the FMUs")
    parser.add_argument("--messages", action="store_true",
                        help="print the FMUs' log messages from the runtime checks")


def _print_structure(path) -> bool:
    """Check and print one system structure file; True if it has problems."""
    problems = check_structure(path)
    print(f"{path}: {'valid' if not problems else f'{len(problems)} problem(s)'}")
    for problem in problems:
        print(f"  problem: {problem}")
    return bool(problems)


def _print_fmu(path, args) -> bool:
    """Check and print one FMU; True if it is not compliant."""
    report = inspect_fmu(path, runtime=not args.static_only)
    verdict = "compliant" if report.compliant else f"not compliant, {len(report.problems)} problem(s)"
    if report.warnings:
        verdict += f", {len(report.warnings)} warning(s) on the project's conventions"
    print(f"{path}: {verdict}")
    for problem in report.problems:
        print(f"  problem: {problem}")
    for warning in report.warnings:
        print(f"  warning: {warning}")
    for note in report.notes:
        print(f"  note: {note}")
    if args.messages:
        for message in report.messages:
            print(f"  message: {message}")
    return not report.compliant


def run(args) -> int:
    """Check the FMUs named by `args` (from `add_arguments`); 0 if all are compliant (with
    warnings or without), else 1."""
    paths = _fmu_paths(args)
    if not paths:
        print(f"no FMU found in {', '.join(map(str, args.paths or [args.fmus]))}", file=sys.stderr)
        return 1
    failed = 0
    for path in paths:
        if not path.is_file():
            print(f"{path}: no such file", file=sys.stderr)
            failed += 1
        elif is_structure_file(path):
            failed += _print_structure(path)
        else:
            failed += _print_fmu(path, args)
    return 1 if failed else 0


def main(argv=None) -> int:
    """``python -m harness.check``: parse `argv` (default: the command line), run; the exit status."""
    parser = argparse.ArgumentParser(prog="python -m harness.check", epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     description="FMI 2.0 compliance of FMUs: fmpy validation, "
                                                 "the FMI 2.0 schema, the FMI 2.0 rules and a run "
                                                 "of each FMU (problems: exit status 1), and the "
                                                 "project's conventions (warnings: exit status 0).")
    add_arguments(parser)
    return run(parser.parse_args(argv))
