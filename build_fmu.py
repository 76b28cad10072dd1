"""Build the project's FMUs with pythonfmu: ``python build_fmu.py [--out DIR]``.

A thin script over the installed package's builder (`harness.build`, whose docstring
says what each FMU carries and how it is made; ``semiactive build`` is the same command
with the installed sources): this one builds the sources of its own checkout
(``fmu_src/`` beside it), its default output ``build/fmus`` and cache ``build/cache``
there too. The builder's names are importable from here, as tests and scripts use them.
"""
from __future__ import annotations

import argparse
import logging
from pathlib import Path

from harness.build import cli, design_files
from harness.build.design_files import controller_designs  # noqa: F401  (re-exported)
from harness.build.fmu import FMUS, OPTIONS, build_fmu, local_modules, model_package  # noqa: F401
from harness.build.fmu import build as _build
from harness.build.isolate import (  # noqa: F401
    HASH_DIGITS,
    SHARED_NAMES,
    SLAVE_MODULE,
    _imports_of,
    _rewrite_imports,
    content_hash,
    isolate,
)
from harness.build.loader import REAL_SUFFIX, install_loader  # noqa: F401

HERE = Path(__file__).resolve().parent
#: This checkout's FMU sources: slave scripts, the model package, designs/ and native/.
SOURCES = HERE / "fmu_src"
DEFAULT_CACHE = HERE / "build" / "cache"
#: The H-infinity designs the controller FMU ships, kept in the repository so that a
#: default install builds the FMUs without python-control and slycot; made by
#: ``python build_fmu.py --update-designs`` ([synthesis] extra), ``designs.json`` holding
#: the key each was made for (a synthesis's `semiactive.synthesis.design_key`, a reduced
#: design's `semiactive.balanced_truncation.reduced_key`)
#: (tests/test_controller.py checks they are this code's).
DESIGNS_DIR = SOURCES / "designs"


def build(out: Path, names=tuple(FMUS), cache: Path = DEFAULT_CACHE, synthesize: bool = False) -> list[Path]:
    """`harness.build.fmu.build` of this checkout's sources."""
    return _build(out, names, cache, synthesize, SOURCES)


def update_designs(cache: Path = DEFAULT_CACHE) -> dict[str, str]:
    """`harness.build.design_files.update_designs` into `DESIGNS_DIR` (read when called)."""
    return design_files.update_designs(cache, DESIGNS_DIR)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_arguments(parser, out=HERE / "build" / "fmus", cache=DEFAULT_CACHE)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    return cli.run(args, SOURCES)


if __name__ == "__main__":
    raise SystemExit(main())
