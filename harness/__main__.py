"""Command line of the harness: ``python -m harness {build,run,compare,bench,check,study,plot}``
(the console script ``semiactive``).

A lean start: only the subcommand that runs has its arguments defined and its modules
imported, so ``--help`` imports nothing of the simulation and ``run`` none of the
studies' (Dask, python-control, slycot) or the checker's (docs/performance.md).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
from pathlib import Path

from harness.paths import DEFAULT_FMUS

log = logging.getLogger(__name__)

#: The top-level help's overview; each subcommand's ``--help`` has its own examples.
OVERVIEW = """\
first build the FMUs, then run a command (python -m harness COMMAND --help: its examples):
  python -m harness build --out build/fmus      (or: make fmus)
  python -m harness run --out /tmp/run
"""
#: The examples of each subcommand's ``--help``.
EXAMPLES = {
    "build": """\
examples:
  python -m harness build --out build/fmus
  python -m harness build --out /tmp/fmus Road VehiclePlant
  python -m harness build --synthesize --cache /tmp/cache --out /tmp/fmus
""",
    "run": """\
examples:
  python -m harness run scenarios/paper_antiphase.toml --out results/antiphase
  python -m harness run --road antiphase --design passive --duration 5 --out /tmp/run
  python -m harness run scenarios/paper_coordinate.toml --set plant.K_f=30000 \\
      --set record.every=10 --out /tmp/stiff
  python -m harness run --system build/fmus/SemiActiveSuspension.ssp --duration 5 --out /tmp/ssp
  python -m harness run --system build/fmus/OspSystemStructure.xml --scheme jacobi --out /tmp/osp
  python -m harness run --system my/skyhook.toml --set skyhook.c_max=2500 --out /tmp/skyhook
""",
    "compare": """\
examples:
  python -m harness compare --out results --duration 20
  python -m harness compare --out /tmp/compare --duration 5 --seed 2 --fmus /tmp/fmus
  python -m harness compare --out /tmp/stiff --set plant.K_f=30000 --duration 5
  python -m harness compare my_scenario.toml --out /tmp/mine
  python -m harness compare --system my/onoff.toml --designs passive,hinf_susp,onoff --out /tmp/mine
""",
    "bench": """\
examples:
  python -m harness bench --repeat 5
  python -m harness bench --fmus /tmp/fmus --repeat 1
  python -m harness bench --start --repeat 5
""",
    "check": """\
examples:
  python -m harness check build/fmus/*.fmu
  python -m harness check --fmus build/fmus --messages
  python -m harness check --static-only my_copy.fmu build/fmus/SemiActiveSuspension.ssp
""",
    "study": """\
examples:
  python -m harness study damping --out results/damping --quick
  python -m harness study comparison --out results/comparison --workers 4
  python -m harness study throughput --out /tmp/throughput --doc docs/performance.md
""",
    "plot": """\
examples:
  python -m harness plot results/antiphase                  (a_z, a_y, phi -> results/antiphase/signals.png)
  python -m harness plot /tmp/run plant.F_d1 v_s1 --out /tmp/damper.png
""",
}


#: The distribution whose version ``--version`` prints (pyproject.toml's ``name``).
DISTRIBUTION = "semiactive-suspension"


def version() -> str:
    """The package's version: the installed distribution's (importlib.metadata), whose one
    home is pyproject.toml's ``version``; read from that file where the project runs from
    its source tree without being installed (``PYTHONPATH``, as on a Dask worker)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed(DISTRIBUTION)
    except PackageNotFoundError:
        import tomllib

        source = Path(__file__).resolve().parents[1] / "pyproject.toml"     # the source tree's
        try:
            return tomllib.loads(source.read_text(encoding="utf-8"))["project"]["version"]
        except (OSError, tomllib.TOMLDecodeError, KeyError):
            return f"unknown (not installed, and no version in {source})"


class _Version(argparse.Action):
    """``--version``: `version`, looked up only when asked (a lean start)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"{DISTRIBUTION} {version()}")
        parser.exit()


def fmu_directory(path: Path) -> Path:
    """``--fmus`` as an absolute path, resolved against the current folder.

    Raises
    ------
    FileNotFoundError
        If it is not a directory, naming the absolute path looked for and how to give or
        build one.
    """
    path = Path(path).expanduser()
    found = Path.cwd() / path
    if not found.is_dir():
        given = "" if path.is_absolute() else f" {path}, relative to the current folder {Path.cwd()}"
        raise FileNotFoundError(
            f"FMU directory {found} (--fmus{given}) not found; give the folder of the built FMUs "
            f"with --fmus DIR, or build them: semiactive build --out DIR (in a checkout: python build_fmu.py "
            f"--out DIR; make fmus writes build/fmus in the project's folder)")
    return found


@contextlib.contextmanager
def _output_kept_only_if_written(path):
    """Remove, after an error in the ``with`` block, the folders of ``path`` it created
    that are still empty; a folder that existed before, and any file, is never removed."""
    path = Path.cwd() / Path(path)
    created = []
    for folder in (path, *path.parents):
        if folder.exists():
            break
        created.append(folder)
    try:
        yield
    except BaseException:
        for folder in created:                  # deepest first
            try:
                folder.rmdir()                  # only an empty folder
            except OSError:
                break
        raise


def _build(args) -> int:
    from harness.build import cli

    try:
        with _output_kept_only_if_written(args.out):
            return cli.run(args)
    except RuntimeError as e:           # no compiler, pythonfmu's builder failed: its output
        log.error("%s", e)
        return 1


def _run(args) -> int:
    from harness import runner
    from harness.definition.scenario import Scenario, parse_override
    from harness.engine.files import output_dir
    from harness.structure import is_structure_file, scenario_file

    # The structure layer's reader, passed down: a system structure file is read once.
    scenario = (Scenario.load(args.scenario, scenario_file) if args.scenario
                else Scenario.from_data({}, "defaults", scenario_file))
    overrides = dict(parse_override(text) for text in args.set)
    for key, value in (("system", args.system), ("scheme", args.scheme), ("road.phase", args.road),
                       ("design", args.design), ("speed", args.speed), ("duration", args.duration),
                       ("road.seed", args.seed)):
        if value is not None:
            overrides[key] = value
    if overrides:
        scenario = scenario.with_overrides(overrides)
    fmus = args.fmus if is_structure_file(scenario.system) else fmu_directory(args.fmus)
    with _output_kept_only_if_written(args.out):
        output_dir(args.out)            # a wrong --out fails now, not after the simulation
        with runner.csv_stream(scenario, args.out) as stream:    # the CSV written while it runs
            result = runner.run(scenario, fmus, progress=True, on_rows=stream)     # Ctrl-C: stops it
            with runner.sigint_ignored():       # the files whole, not a part (well under a second)
                values = runner.write_outputs(result, scenario, args.out, fmus, stream)
    print(f"{args.out}/scenario.toml, {args.out}/timeseries.csv, {args.out}/metrics.json")
    print(json.dumps({k: values[k] for k in ("az_wk_rms", "ay_wd_rms", "az_rms", "ay_rms",
                                             "steps", "wall_time_s")}, indent=2))
    return 0


def _compare(args) -> int:
    from harness.definition.scenario import parse_override
    from harness.design_report import compare

    overrides = dict(parse_override(text) for text in args.set)
    fmus = fmu_directory(args.fmus)
    with _output_kept_only_if_written(args.out):
        compare(args.out, fmus, args.duration, args.seed, progress=True, scenario=args.scenario,
                overrides=overrides, designs=args.designs, system=args.system)
    print((Path(args.out) / "metrics.md").read_text())
    return 0


def _bench(args) -> int:
    from harness import bench

    if args.start:
        print(bench.start_report(bench.start(fmu_directory(args.fmus), args.repeat)))
    else:
        print(bench.report(bench.bench(fmu_directory(args.fmus), args.repeat)))
    return 0


def _check(args) -> int:
    from harness import check

    if not args.paths:                  # the FMUs of --fmus
        args.fmus = fmu_directory(args.fmus)
    return check.run(args)


def _study(args) -> int:
    from harness import studies
    from harness.engine.files import output_dir

    if not args.scheduler:              # a cluster's workers may see other folders
        args.fmus = fmu_directory(args.fmus)
    with _output_kept_only_if_written(args.out):
        output_dir(args.out)            # before the cluster starts and the runs are done
        return studies.run(args)


def _plot(args) -> int:
    from harness import api

    print(api.plot(args.run_dir, args.signals, args.out))
    return 0


def _fmus(q) -> None:
    q.add_argument("--fmus", type=Path, default=DEFAULT_FMUS, metavar="DIR",
                   help=f"directory with the FMUs (default: {DEFAULT_FMUS})")


def _build_arguments(build) -> None:
    from harness.build import cli

    cli.add_arguments(build)
    build.set_defaults(func=_build)


def _run_arguments(run) -> None:
    from semiactive.domain import DESIGNS, PHASES

    from harness.engine.system import SCHEMES

    run.add_argument("scenario", nargs="?", type=Path, metavar="SCENARIO.toml",
                     help="scenario file (default: the built-in defaults, docs/cosimulation.md)")
    run.add_argument("--system", metavar="PATH",
                     help="system: a name of harness/definition/systems; a system file (.toml) of your own, "
                          "its FMUs beside it or in --fmus; or an SSP archive (.ssp) or "
                          "OspSystemStructure.xml whose components, connections, parameter values, "
                          "step and stop time are the run's defaults (system; the FMUs are the file's)")
    run.add_argument("--scheme", choices=SCHEMES,
                     help="coupling scheme instead of the system's (jacobi: libcosim's and fmpy's order)")
    run.add_argument("--road", choices=PHASES, help="road phase (road.phase)")
    run.add_argument("--design", choices=DESIGNS, help="controller design (design)")
    run.add_argument("--speed", type=float, metavar="M_S", help="forward speed [m/s] (speed)")
    run.add_argument("--duration", type=float, metavar="S", help="simulated time [s] (duration)")
    run.add_argument("--seed", type=int, metavar="N", help="road seed (road.seed)")
    run.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                     help="set any scenario key, e.g. plant.K_f=30000, road.class=D, record.every=10 "
                          "(repeatable; the value is read as TOML, else as a string)")
    _fmus(run)
    run.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    run.set_defaults(func=_run)


def _compare_arguments(cmp) -> None:
    cmp.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    _fmus(cmp)
    cmp.add_argument("scenario", nargs="?", type=Path, metavar="SCENARIO.toml",
                     help="scenario every run starts from, its road.phase and design set per run "
                          "(default: scenarios/paper_{coordinate,antiphase}.toml)")
    cmp.add_argument("--duration", type=float, metavar="S", help="simulated time [s] (the scenario's: 20)")
    cmp.add_argument("--seed", type=int, metavar="N", help="road seed (the scenario's: 1)")
    cmp.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                     help="set a scenario key in every run, e.g. plant.K_f=30000 (repeatable; as run --set; "
                          "not design or road.phase, which compare sets)")
    cmp.add_argument("--system", metavar="PATH",
                     help="system of the runs, as run --system (default: the scenario's); the components of "
                          "yours that command the dampers (plant.c_cmd1..4) run as a design named by the component")
    cmp.add_argument("--designs", type=lambda text: [d for d in text.split(",") if d], metavar="A,B,...",
                     help="the designs to compare: the project's (passive, hinf_susp, ...) and the components of "
                          "--system's that command the dampers, by name (default: every one available)")
    cmp.set_defaults(func=_compare)


def _bench_arguments(bench) -> None:
    _fmus(bench)
    bench.add_argument("--repeat", type=int, default=5, metavar="N", help="repeats, median (5)")
    bench.add_argument("--start", action="store_true",
                       help="the lean start instead: --help, and run of the paper scenario against its "
                            "simulation time, the CSV written while it runs and after (docs/performance.md)")
    bench.set_defaults(func=_bench)


def _check_arguments(chk) -> None:
    from harness import check

    _fmus(chk)
    check.add_arguments(chk)
    chk.set_defaults(func=_check)


def _study_arguments(study) -> None:
    from harness import studies

    studies.add_arguments(study)
    study.set_defaults(func=_study)


def _plot_arguments(plot) -> None:
    plot.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a run's output folder (run --out DIR)")
    plot.add_argument("signals", nargs="*", metavar="SIGNAL",
                      help="recorded variables of its timeseries.csv, plant.a_z or a_z (default: the ride "
                           "metrics' signals plant.a_z, plant.a_y, plant.phi)")
    plot.add_argument("--out", type=Path, metavar="FILE.png", help="the PNG (default: RUN_DIR/signals.png)")
    plot.set_defaults(func=_plot)


#: The subcommands: their one-line help and the function that defines their arguments
#: (called only for the subcommand given, so only its modules are imported).
COMMANDS = {
    "build": ("build the FMUs, and the paper scenarios' SSP/OSP files, into --out", _build_arguments),
    "run": ("run one scenario: DIR/timeseries.csv and DIR/metrics.json", _run_arguments),
    "compare": ("the paper's Figs. 16-18 and a metrics table", _compare_arguments),
    "bench": ("co-simulation speed against the monolithic reference", _bench_arguments),
    "check": ("FMI 2.0 compliance report per FMU; exit 1 on any problem", _check_arguments),
    "study": ("a study (frequency-response, damping, kw2, comparison, figures, robustness, ablation, reduction, "
              "baselines) on Dask, resumable",
              _study_arguments),
    "plot": ("draw one run's signals (time history and PSD) to a PNG", _plot_arguments),
}


def parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line, with the arguments of ``command`` only (None: the overview)."""
    p = argparse.ArgumentParser(prog="python -m harness", epilog=OVERVIEW,
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                description="Co-simulate the semi-active suspension FMUs "
                                            "(road, vehicle plant, controller) with a Gauss-Seidel master.")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress (INFO)")
    p.add_argument("--version", action=_Version, help=f"print the version of {DISTRIBUTION} and exit")
    sub = p.add_subparsers(dest="command", required=True)
    for name, (help_text, arguments) in COMMANDS.items():
        # study's own -h describes the study named before it (harness.studies.cli)
        q = sub.add_parser(name, help=help_text, description=help_text, epilog=EXAMPLES[name],
                           formatter_class=argparse.RawDescriptionHelpFormatter,
                           add_help=name != "study" or name != command)
        if name == command:
            arguments(q)
    return p


#: The exit status after a Ctrl-C: 128 + SIGINT, as a shell reports a process the signal
#: ended (harness.studies.cli.INTERRUPTED, a study's).
INTERRUPTED = 130


def interrupted_line(args, argv, interrupt: KeyboardInterrupt) -> str:
    """The one line a command stopped by Ctrl-C ends with: what it kept, and the command
    that gives it again (``argv`` as given)."""
    import shlex

    again = shlex.join(["python", "-m", "harness", *map(str, argv)])
    if args.command == "run":
        from harness.runner import interrupted_line as run_line

        return run_line(args.out, again)
    if args.command == "compare":
        from harness.design_report import interrupted_line as compare_line

        return compare_line(args.out, again, interrupt)
    return f"{args.command} interrupted (Ctrl-C) before its end; run it again with the same command: {again}"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    args = parser(command if command in COMMANDS else None).parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except KeyboardInterrupt as e:      # Ctrl-C: one line, what was kept and how to go on (a study's: its own)
        log.error("%s", interrupted_line(args, argv, e))
        return INTERRUPTED
    except Exception as e:
        from harness.definition.config import ConfigError
        from harness.engine.fmu import FmuError

        if isinstance(e, (ConfigError, FmuError, OSError, ValueError)):   # OSError: --out, disk full
            log.error("%s", e)
        elif isinstance(e, KeyError):
            log.error("%s", e.args[0])
        else:
            raise
    return 1


if __name__ == "__main__":
    sys.exit(main())
