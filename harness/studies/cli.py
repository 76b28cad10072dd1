"""The paper's studies on Dask, resumable, and the throughput of study runs.

The studies (docs/results.md has their results next to the paper's statements):
``frequency-response`` (Figs. 3, 10 and 11, the linear model's antiphase response, exact
delay and Pade), ``damping`` (Fig. 8, the passive grid C_f x C_r), ``kw2`` (Fig. 14,
the weight gain K_w2 swept for both designs, each synthesised and co-simulated),
``comparison`` (Figs. 16-18, passive and both H-infinity designs on both roads),
``figures`` (Figs. 4, 5, 7, 13 and 15: road, weights, damper), ``robustness`` (every
design on many random roads and speeds, the claims graded by `verdicts`), ``ablation``
(what the central claim depends on: one design choice changed at a time),
``reduction`` (the balanced-truncation order of the reduced designs) and ``baselines``
(not in the paper: the simple laws skyhook and SH-ADD tuned and set against the
H-infinity designs).
``throughput`` measures the runs per second of study runs on 1 and 2 workers
(docs/performance.md); ``python -m harness bench`` is the other benchmark, co-simulation
against the monolithic reference. `add_arguments` and `run` are the command line of
``python -m harness study`` and of ``python -m harness.studies`` (`main`). The exit
status is 0, 1 if a run failed, 3 if a fault of the Dask cluster stopped the study
(`harness.studies.faults`; the one line it ends with names the command that resumes it),
130 if Ctrl-C did (a line of the same form: the runs stored, the command that resumes it).

Command line::

    python -m harness.studies damping --out out/damping            # local cluster, one worker per core
    python -m harness.studies kw2 --out out/kw2 --quick --workers 2
    python -m harness.studies damping --out out/damping --scheduler tcp://10.0.0.5:8786
    python -m harness.studies throughput --out out/throughput --doc docs/performance.md
    python -m harness.studies damping --out out/stiff --quick --set plant.K_f=30000
"""
from __future__ import annotations

import argparse
import logging
import os
import shlex
from pathlib import Path

from harness.paths import DEFAULT_FMUS
from harness.studies.ablation import Ablation
from harness.studies.about import describe as describe_study
from harness.studies.about import paragraph
from harness.studies.baselines import Baselines
from harness.studies.comparison import Comparison
from harness.studies.damping import Damping
from harness.studies.execute import dask_client, planned
from harness.studies.faults import ClusterFault
from harness.studies.figures import Figures
from harness.studies.frequency_response import FrequencyResponse
from harness.studies.kw2 import Kw2
from harness.studies.reduction import Reduction
from harness.studies.robustness import Robustness
from harness.studies.study import COSIMULATING, overriding, run_study, with_designs
from harness.studies.throughput import ABOUT as THROUGHPUT_ABOUT
from harness.studies.throughput import run_count, throughput, throughput_markdown, update_section

log = logging.getLogger(__name__)
#: The exit status of a study stopped by a cluster fault (1: runs failed; 2: a usage error).
CLUSTER_FAULT = 3
#: The exit status of a study stopped by Ctrl-C: 128 + SIGINT, as a shell reports a process
#: the signal ended (and ``python -m harness`` for its other commands).
INTERRUPTED = 130
#: The studies by command-line name.
STUDIES = {s.name: s for s in (FrequencyResponse, Damping, Kw2, Comparison, Reduction, Baselines, Figures,
                                Ablation, Robustness)}
#: The FMUs each command needs in --fmus (a study not named: road and plant).
_NEEDED = {"frequency-response": (), "figures": (), "reduction": (),
           "comparison": ("Road.fmu", "VehiclePlant.fmu", "HinfController.fmu"),
           "baselines": ("Road.fmu", "VehiclePlant.fmu", "HinfController.fmu"),
           "robustness": ("Road.fmu", "VehiclePlant.fmu", "HinfController.fmu")}


#: The options of throughput only: (type, default, help); their argparse default is None,
#: so that one given to another study is seen and refused.
THROUGHPUT_OPTIONS = {
    "--runs": (int, 24, "runs per batch"),
    "--repeats": (int, 3, "batches per cluster size"),
    "--duration": (float, 10.0, "s per run"),
    "--doc": (Path, None, 'write the "Studies on Dask" section of FILE (e.g. docs/performance.md)'),
}
#: The options throughput does not take (it runs its own local clusters and runs).
NOT_THROUGHPUT = {"--quick": "quick", "--scheduler": "scheduler", "--workers": "workers",
                  "--retry-failed": "retry_failed", "--scenario": "scenario", "--set": "set", "--system": "system",
                  "--designs": "designs"}


class _Help(argparse.Action):
    """``-h``, ``--help``: the usage and options; after a study's name, that study's
    description first (`describe`: computed only when asked)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        name = getattr(namespace, "name", None)     # a positional before the option is parsed first
        if name:
            parser.description = describe(name)
        parser.print_help()
        parser.exit()


def describe(name: str) -> str:
    """What study ``name`` varies, its runs full and --quick, their times and its outputs
    (`harness.studies.about`)."""
    if name == "throughput":
        info, given = THROUGHPUT_ABOUT, {_dest(f): d for f, (_, d, _) in THROUGHPUT_OPTIONS.items()}
        return "\n".join(map(paragraph, [
            f"study throughput: {info.title}", "", f"varies: {info.varies}",
            f"runs: {run_count(runs=given['runs'], repeats=given['repeats'])} co-simulations of "
            f"{given['duration']:g} s with the default options (no --quick)",
            f"time: {info.full}",
            f"outputs in --out: {', '.join(info.outputs)}; with --doc FILE, its section \"Studies on Dask\""]))
    return describe_study(name, STUDIES[name].about, STUDIES[name](), STUDIES[name]().quick())


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``python -m harness study`` (and ``python -m harness.studies``); its
    ``-h``, ``--help`` describes the study named before it (`describe`), if the parser was
    made without one of its own (``add_help=False``)."""
    if not parser.add_help:
        parser.add_argument("-h", "--help", action=_Help,
                            help="show this help (after NAME: what the study varies, its runs and times) and exit")
    parser.add_argument("name", choices=[*STUDIES, "throughput"],
                        help="study to run, or throughput: runs per second of study runs with 1 and 2 workers "
                             "(not `python -m harness bench`)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="study directory: study.json, summary.md, figures, runs/ (resumed if present)")
    parser.add_argument("--quick", action="store_true", help="small version (tests): tiny grids, 4 s runs")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="use the Dask cluster at ADDRESS (tcp://HOST:PORT) instead of a local one")
    parser.add_argument("--workers", type=int, metavar="N",
                        help=f"worker processes of the local cluster (default: one per core, {os.cpu_count()})")
    parser.add_argument("--fmus", type=Path, default=DEFAULT_FMUS, metavar="DIR",
                        help="directory with the FMUs, as seen by the workers (default: build/fmus)")
    parser.add_argument("--retry-failed", action="store_true",
                        help="run again the runs stored as failed (default: keep their failure)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    runs = parser.add_argument_group(f"the co-simulations of a study ({COSIMULATING})")
    runs.add_argument("--scenario", type=Path, metavar="FILE",
                      help="scenario file whose keys are set in every run (not the keys the study sweeps)")
    runs.add_argument("--system", metavar="PATH",
                      help="system of every run, as run --system (the scenario key system); refused, naming what "
                           "it lacks, where the study needs more of it (damping: nothing but passive damping "
                           "commands the dampers; kw2, ablation, robustness, baselines: the project's controller)")
    runs.add_argument("--designs", type=lambda text: [d for d in text.split(",") if d], metavar="A,B,...",
                      help="robustness only: the designs to run, among its own, with passive, hinf_susp and "
                           "hinf_nosusp, which it grades (default: every design the controller FMU carries)")
    runs.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                      help="set a scenario key in every run, e.g. plant.K_f=30000 (repeatable; as run --set; "
                           "not the keys the study sweeps, e.g. plant.C_f and plant.C_r of damping)")
    options = parser.add_argument_group("throughput")
    for flag, (kind, default, text) in THROUGHPUT_OPTIONS.items():
        options.add_argument(flag, type=kind, metavar="FILE" if kind is Path else None,
                             help=text + (f" (default {default:g})" if default is not None else ""))


def _dest(flag: str) -> str:
    return flag.lstrip("-").replace("-", "_")


def refuse_options(args: argparse.Namespace) -> None:
    """Refuse the options that do not apply to study ``args.name``, naming the option, the
    study and where it applies.

    Raises
    ------
    SystemExit
    """
    if args.name != "throughput":
        for flag in THROUGHPUT_OPTIONS:
            if getattr(args, _dest(flag)) is not None:
                raise SystemExit(f"{flag} does not apply to study {args.name}: it is an option of "
                                 f"study throughput only")
        return
    for flag, dest in NOT_THROUGHPUT.items():
        if getattr(args, dest):
            where = (COSIMULATING if dest in ("scenario", "set", "system") else "robustness" if dest == "designs"
                     else ", ".join(STUDIES))
            raise SystemExit(f"{flag} does not apply to study throughput (it runs its own local clusters of "
                             f"1 and 2 workers and passive runs): it is an option of the studies {where}")


def overrides(args: argparse.Namespace) -> dict:
    """The scenario keys ``--scenario``, ``--set`` and ``--system`` give (in that order: a later one
    wins), parsed as ``run --set``."""
    from harness.definition.config import read_toml
    from harness.definition.scenario import Scenario, parse_override
    from harness.structure import scenario_file
    from harness.studies.study import scenario_overrides

    out = {}
    if args.scenario:
        data = read_toml(args.scenario)
        Scenario.from_data(data, str(args.scenario), scenario_file)     # its errors name the file
        out.update(scenario_overrides(data))
    out.update(parse_override(text) for text in args.set)
    if args.system is not None:
        out["system"] = args.system
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``args.name`` as parsed by `add_arguments`; returns the exit status.

    Raises
    ------
    SystemExit
        With `CLUSTER_FAULT` once the one line of a cluster fault is logged (`fault_line`).
    """
    refuse_options(args)
    if args.scheduler and args.workers:
        raise SystemExit("--workers is for the local cluster; a --scheduler cluster has its own workers")
    missing = [n for n in _NEEDED.get(args.name, ("Road.fmu", "VehiclePlant.fmu")) if not (args.fmus / n).is_file()]
    if missing and not args.scheduler:
        raise SystemExit(f"{', '.join(missing)} not in {args.fmus}: build with `semiactive build --out {args.fmus}`")
    if args.name == "throughput":
        try:
            return _throughput(args)
        except KeyboardInterrupt:
            log.error("study throughput interrupted (Ctrl-C): nothing of it kept (its results are written only "
                      "at its end); run it again with the same command: %s", resume_command(args))
            raise SystemExit(INTERRUPTED) from None
    study = STUDIES[args.name]()
    study = study.quick() if args.quick else study
    study = with_designs(study, args.designs) if args.designs else study
    inputs = {"overrides": overrides(args), "scenario": args.scenario}
    apply = overriding(study, study.runs(), inputs["overrides"])      # its errors before a cluster starts
    try:
        if not study.runs():
            doc = run_study(study, args.out, None, args.fmus, quick=args.quick, **inputs)
        else:
            with dask_client(args.scheduler, args.workers) as client:
                doc = run_study(study, args.out, client, args.fmus, quick=args.quick,
                                retry_failed=args.retry_failed, progress=not args.no_progress, **inputs)
    except ClusterFault as fault:
        log.error("%s", fault_line(study.name, fault, args))
        raise SystemExit(CLUSTER_FAULT) from None     # an exit: `harness study` removes an --out left empty
    except KeyboardInterrupt:
        log.error("%s", interrupted_line(study.name, planned([apply(spec) for spec in study.runs()]), args))
        raise SystemExit(INTERRUPTED) from None
    print(f"{study.name}: {doc['runs']['ok']} ok, {doc['runs']['failed']} failed; {args.out / 'summary.md'}")
    return 1 if doc["runs"]["failed"] else 0


def _throughput(args: argparse.Namespace) -> int:
    given = {_dest(flag): default if getattr(args, _dest(flag)) is None else getattr(args, _dest(flag))
             for flag, (_, default, _) in THROUGHPUT_OPTIONS.items()}
    text = throughput_markdown(throughput(args.fmus, args.out, runs=given["runs"], repeats=given["repeats"],
                                          duration=given["duration"], progress=not args.no_progress))
    print(text)
    if args.doc:
        update_section(args.doc, text)
    return 0


def resume_command(args: argparse.Namespace) -> str:
    """The command line of ``args`` (the study's options as given), to run it again."""
    words = ["python", "-m", "harness", "study", args.name, "--out", str(args.out)]
    words += ["--quick"] * args.quick + ["--retry-failed"] * args.retry_failed + ["--no-progress"] * args.no_progress
    for flag in ("--scheduler", "--workers", "--fmus", "--scenario", "--system"):
        if getattr(args, _dest(flag)) is not None and not (flag == "--fmus" and args.fmus == DEFAULT_FMUS):
            words += [flag, str(getattr(args, _dest(flag)))]
    for text in args.set:
        words += ["--set", text]
    if args.designs:
        words += ["--designs", ",".join(args.designs)]
    return shlex.join(words)


def fault_line(name: str, fault: ClusterFault, args: argparse.Namespace) -> str:
    """The one line a study stopped by a cluster fault ends with: the fault, the runs done
    and not recorded, and the command that resumes it."""
    runs = fault.execution
    done = (f"{len(runs.records)} of {runs.planned} runs done and stored, the {runs.planned - len(runs.records)} "
            "others not recorded" if runs is not None else "no run done")
    return (f"study {name} stopped by a fault of the Dask cluster, not of its runs: {fault.what}; {done}; "
            f"resume with the same command: {resume_command(args)}")


def interrupted_line(name: str, wanted: dict, args: argparse.Namespace) -> str:
    """The one line a study stopped by Ctrl-C ends with (as `fault_line`): the runs of
    ``wanted`` (`harness.studies.execute.planned`) stored in ``args.out`` -- each record is
    written whole, so a file is a finished run -- and the command that resumes it."""
    folder = args.out / "runs"
    stored = sum((folder / f"{key}.json").is_file() for key in wanted)
    if not wanted:
        kept = "it stores no runs (its results are written at its end), so it starts again"
    elif stored == len(wanted):
        kept = f"all {stored} runs done and stored in {folder}, its report not written"
    else:
        kept = f"{stored} of {len(wanted)} runs done and stored in {folder}, the {len(wanted) - stored} others not"
    return f"study {name} interrupted (Ctrl-C): {kept}; resume with the same command: {resume_command(args)}"


def main(argv=None) -> int:
    """``python -m harness.studies``; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m harness.studies", description=__doc__.split("\n\n")[0],
                                     epilog="examples:" + __doc__.split("Command line::")[1],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, add_help=False)
    add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("distributed").setLevel(logging.WARNING)
    return run(args)
