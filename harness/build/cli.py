"""The command line of the builder: ``semiactive build [--out DIR] [NAME ...]`` (and
``python -m harness build``); build_fmu.py is the same command for its checkout's sources."""
from __future__ import annotations

import argparse
from pathlib import Path

from harness.build.design_files import DEFAULT_CACHE, update_designs
from harness.build.fmu import FMUS, build
from harness.paths import DEFAULT_FMUS, FMU_SOURCES


class _Names(argparse.Action):
    """The FMUs to build: names of `FMUS`, else a usage error naming the known ones."""

    def __call__(self, parser, namespace, values, option_string=None):
        unknown = set(values) - set(FMUS)
        if unknown:
            parser.error(f"unknown FMU {', '.join(sorted(unknown))}; known: {', '.join(FMUS)}")
        setattr(namespace, self.dest, values)


def add_arguments(parser: argparse.ArgumentParser, out: Path = DEFAULT_FMUS, cache: Path = DEFAULT_CACHE) -> None:
    """The builder's options on ``parser``, with the defaults ``out`` and ``cache`` (the
    command's, relative to the current folder; build_fmu.py's, in its checkout)."""
    parser.add_argument("--out", type=Path, default=out, help="output directory (default: build/fmus)")
    parser.add_argument("--cache", type=Path, default=cache,
                        help="cache of synthesised controllers (default: build/cache)")
    parser.add_argument("--synthesize", action="store_true",
                        help="synthesise the H-infinity designs now instead of shipping fmu_src/designs "
                             "(needs the [synthesis] extra: control, slycot)")
    parser.add_argument("--update-designs", action="store_true",
                        help="synthesise the designs and write them to fmu_src/designs (then build)")
    parser.add_argument("names", nargs="*", metavar="NAME", action=_Names,
                        help=f"FMUs to build, of {', '.join(FMUS)} (default: all)")


def run(args, sources: Path = FMU_SOURCES) -> int:
    """Build what ``args`` (of `add_arguments`) asks from the FMU sources ``sources``;
    prints each path written."""
    designs = Path(sources) / "designs"
    if args.update_designs:
        for design, key in update_designs(args.cache, designs).items():
            print(f"{designs / design}.npz: key {key[:20]}")
    for path in build(args.out, tuple(args.names) or tuple(FMUS), args.cache, args.synthesize, sources):
        print(path)
    return 0
