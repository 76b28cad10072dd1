"""What ``python -m harness study NAME --help`` says of a study: its `About` (data, a
ClassVar of each study class; `harness.studies.throughput.ABOUT`) and the run counts,
computed from the study's own specs, full and ``--quick`` (`describe`).
"""
from __future__ import annotations

import textwrap
from dataclasses import dataclass

from harness.studies.execute import planned

#: When and how the ``quick_s`` of the studies were measured: ``/usr/bin/time`` of
#: ``python -m harness study NAME --quick --out DIR --no-progress`` (the interpreter's and
#: the local cluster's start included), on this project's 2-core machine shared with
#: other jobs (load average 3-4).
QUICK_MEASURED = "measured on 2 cores, 2026-12-22, with the interpreter's start and the cluster's"
#: Columns of the description (`describe`).
WIDTH = 100
#: The files every study writes into its ``--out`` (`harness.studies.study.run_study`).
COMMON_OUTPUTS = ("study.json", "study.toml", "summary.md")


@dataclass(frozen=True)
class About:
    """A study's description for its ``--help``.

    Parameters
    ----------
    title : str
        What the study is, in a line.
    varies : str
        What the study varies and what it measures, in a sentence or two.
    outputs : tuple of str
        The files it writes into ``--out`` besides `COMMON_OUTPUTS`, ``runs/`` and
        ``controllers/`` (which `describe` adds where the study has runs, syntheses).
    quick_s : float
        s, the wall time of its ``--quick`` (`QUICK_MEASURED`); NaN: it has none.
    full : str
        The full study's time on 2 cores and where it was measured (docs/results.md,
        docs/performance.md), with that run's date.
    """

    title: str
    varies: str
    outputs: tuple[str, ...]
    quick_s: float
    full: str


def counts(specs) -> str:
    """"N (k co-simulations, m syntheses)" of ``specs`` as `execute` runs them (`planned`)."""
    wanted = planned(specs)
    if not wanted:
        return "no Dask runs (it computes in its own process)"
    kinds: dict[str, int] = {}
    for spec in wanted.values():
        kinds[spec["kind"]] = kinds.get(spec["kind"], 0) + 1
    names = {"cosim": "co-simulations", "synthesis": "syntheses",
             "compare": "comparison: python -m harness compare, every design on both roads"}
    return f"{len(wanted)} ({', '.join(f'{n} {names.get(kind, kind)}' for kind, n in kinds.items())})"


def outputs(about: About, specs) -> list[str]:
    """The files and folders a study writes into ``--out``: its own, the common ones,
    ``runs/`` (a record per run) and ``controllers/`` (the synthesised controller FMUs)."""
    kinds = {spec["kind"] for spec in planned(specs).values()}
    return [*about.outputs, *COMMON_OUTPUTS, *(["runs/"] if kinds else []),
            *(["controllers/"] if "synthesis" in kinds else [])]


def paragraph(text: str) -> str:
    """``text`` wrapped to `WIDTH` columns, its lines after the first indented."""
    return textwrap.fill(text, WIDTH, subsequent_indent="  ", break_on_hyphens=False)


def describe(name: str, about: About, full, quick) -> str:
    """The description of ``study NAME --help``: what it is and varies, its runs full and
    ``--quick`` (``full`` and ``quick`` are the study objects; their ``runs()`` are made,
    not run), the times and its outputs."""
    full_specs = full.runs()
    return "\n".join([
        paragraph(f"study {name}: {about.title}"), "",
        paragraph(f"varies: {about.varies}"),
        paragraph(f"runs: full {counts(full_specs)}; --quick {counts(quick.runs())}" if full_specs or quick.runs()
                  else "runs: none on Dask, full or --quick (it computes in its own process)"),
        paragraph(f"time: --quick {about.quick_s:.0f} s ({QUICK_MEASURED}); full: {about.full}"),
        paragraph(f"outputs in --out: {', '.join(outputs(about, full_specs))}")])
