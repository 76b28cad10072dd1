"""Command line of the harness: ``python -m harness {run,compare,bench,check,study}``."""
from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from harness.paths import DEFAULT_FMUS

from harness.definition.config import ConfigError
from harness.engine.fmu import FmuError
from harness.definition.scenario import DESIGNS, Scenario, parse_override
from harness.engine.files import output_dir
from harness.engine.system import SCHEMES

log = logging.getLogger(__name__)

EPILOG = """\
examples:
  python build_fmu.py --out build/fmus
  python -m harness run scenarios/paper_antiphase.toml --out results/antiphase
  python -m harness run --road antiphase --design passive --duration 5 --out /tmp/run
  python -m harness run scenarios/paper_coordinate.toml --set plant.K_f=30000 \\
      --set record.every=10 --out /tmp/stiff
  python -m harness run --system build/fmus/SemiActiveSuspension.ssp --duration 5 --out /tmp/ssp
  python -m harness run --system build/fmus/OspSystemStructure.xml --scheme jacobi --out /tmp/osp
  python -m harness compare --out results --duration 20
  python -m harness bench --repeat 5
  python -m harness check build/fmus/*.fmu
  python -m harness study damping --out results/damping --quick
"""


def _run(args) -> int:
    from harness import runner

    scenario = Scenario.load(args.scenario) if args.scenario else Scenario.from_data({}, "defaults")
    overrides = dict(parse_override(text) for text in args.set)
    for key, value in (("system", args.system), ("road.phase", args.road), ("design", args.design),
                       ("speed", args.speed), ("duration", args.duration), ("road.seed", args.seed)):
        if value is not None:
            overrides[key] = value
    if overrides:
        scenario = scenario.with_overrides(overrides)
    output_dir(args.out)                # a wrong --out fails now, not after the simulation
    result = runner.run(scenario, args.fmus, progress=True, scheme=args.scheme)
    values = runner.write_outputs(result, scenario, args.out)
    print(f"{args.out}/timeseries.csv, {args.out}/metrics.json")
    print(json.dumps({k: values[k] for k in ("az_wk_rms", "ay_wd_rms", "az_rms", "ay_rms",
                                             "steps", "wall_time_s")}, indent=2))
    return 0


def _compare(args) -> int:
    from harness.compare import compare

    compare(args.out, args.fmus, args.duration, args.seed, progress=True)
    print((Path(args.out) / "metrics.md").read_text())
    return 0


def _study(args) -> int:
    from harness import studies

    output_dir(args.out)                # before the cluster starts and the runs are done
    return studies.run(args)


def _bench(args) -> int:
    from harness.bench import bench, report

    print(report(bench(args.fmus, args.repeat)))
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m harness", epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                description="Co-simulate the semi-active suspension FMUs "
                                            "(road, vehicle plant, controller) with a Gauss-Seidel master.")
    p.add_argument("-v", "--verbose", action="store_true", help="log progress (INFO)")
    sub = p.add_subparsers(dest="command", required=True)

    def fmus(q):
        q.add_argument("--fmus", type=Path, default=DEFAULT_FMUS, metavar="DIR",
                       help=f"directory with the FMUs (default: {DEFAULT_FMUS})")

    run = sub.add_parser("run", help="run one scenario: DIR/timeseries.csv and DIR/metrics.json",
                         epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("scenario", nargs="?", type=Path, metavar="SCENARIO.toml",
                     help="scenario file (default: the built-in defaults, docs/cosimulation.md)")
    run.add_argument("--system", metavar="PATH",
                     help="system: a name of harness/definition/systems, or an SSP archive (.ssp) or "
                          "OspSystemStructure.xml whose components, connections, parameter values, "
                          "step and stop time are the run's defaults (system; the FMUs are the file's)")
    run.add_argument("--scheme", choices=SCHEMES,
                     help="coupling scheme instead of the system's (jacobi: libcosim's and fmpy's order)")
    run.add_argument("--road", choices=("coordinate", "antiphase"), help="road phase (road.phase)")
    run.add_argument("--design", choices=DESIGNS, help="controller design (design)")
    run.add_argument("--speed", type=float, metavar="M_S", help="forward speed [m/s] (speed)")
    run.add_argument("--duration", type=float, metavar="S", help="simulated time [s] (duration)")
    run.add_argument("--seed", type=int, metavar="N", help="road seed (road.seed)")
    run.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                     help="set any scenario key, e.g. plant.K_f=30000, road.class=D, record.every=10 "
                          "(repeatable; the value is read as TOML, else as a string)")
    fmus(run)
    run.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    run.set_defaults(func=_run)

    cmp = sub.add_parser("compare", help="the paper's Figs. 16-18 and a metrics table",
                         epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    cmp.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    fmus(cmp)
    cmp.add_argument("--duration", type=float, default=20.0, metavar="S", help="simulated time [s] (20)")
    cmp.add_argument("--seed", type=int, default=1, metavar="N", help="road seed (1)")
    cmp.set_defaults(func=_compare)

    bench = sub.add_parser("bench", help="co-simulation speed against the monolithic reference",
                           epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    fmus(bench)
    bench.add_argument("--repeat", type=int, default=5, metavar="N", help="repeats, median (5)")
    bench.set_defaults(func=_bench)

    from harness import check
    chk = sub.add_parser("check", help="FMI 2.0 compliance report per FMU; exit 1 on any problem",
                         epilog=check.EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    fmus(chk)
    check.add_arguments(chk)
    chk.set_defaults(func=check.run)

    from harness import studies
    study = sub.add_parser("study", help="a paper study (frequency-response, damping, kw2, comparison) "
                                         "on Dask, resumable", epilog=EPILOG,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    studies.add_arguments(study)
    study.set_defaults(func=_study)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ConfigError, FmuError, OSError, ValueError) as e:    # OSError: --out, disk full, ...
        log.error("%s", e)
    except KeyError as e:
        log.error("%s", e.args[0])
    return 1


if __name__ == "__main__":
    sys.exit(main())
