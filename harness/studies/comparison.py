"""The comparison study (paper Figs. 16-18): passive and both H-infinity designs on both roads.

One task, the harness's comparison (`harness.studies.runs.compare_run`).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

from harness import design_report
from harness.definition.config import read_toml
from harness.paths import SCENARIOS_DIR
from harness.studies.about import About
from harness.studies.execute import Execution
from harness.studies.store import OK


@dataclass(frozen=True)
class Comparison:
    """Paper Figs. 16-18: passive and both H-infinity designs on both roads.

    One task: the harness's comparison (`harness.design_report.compare`), which writes the
    figures ``fig16_time_histories.png``, ``fig17_lissajous.png``, ``fig18_psd.png`` and ``metrics.md``
    into the study directory. Its spec holds the paper scenarios it starts from.
    """

    name: ClassVar[str] = "comparison"
    #: What ``study comparison --help`` says of it (`harness.studies.about`).
    about: ClassVar[About] = About(
        title="paper Figs. 16-18: passive and the H-infinity designs on both roads",
        varies="nothing: every design the FMUs carry on both paper roads, as python -m harness compare "
               "(one task)",
        outputs=("fig16_time_histories.png", "fig16_time_histories_full.png", "fig17_lissajous.png",
                 "fig18_psd.png", "metrics.md", "metrics.json", "scenarios/"),
        quick_s=14.8, full="7.4 s for its runs (docs/results.md, 2026-12-12)")
    duration: float = 20.0       # s
    seed: int = 1

    def quick(self) -> "Comparison":
        return replace(self, duration=4.0)

    def runs(self) -> list[dict]:
        return [{"kind": "compare", "duration": self.duration, "seed": self.seed,
                 "scenarios": {road: read_toml(SCENARIOS_DIR / f"paper_{road}.toml") for road in design_report.ROADS}}]

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        rec = runs.get(self.runs()[0])
        if rec["status"] != OK:
            return {}, "The comparison failed (see below)."
        table = rec["result"]
        passive = {road: table[road]["passive"] for road in table}
        rows = []
        for road, key in (("coordinate", "az_wk_rms"), ("antiphase", "ay_wd_rms")):
            for design, m in table[road].items():
                rows.append(f"| {road} | {key} | {design} | {m[key]:.4f} | "
                            f"{100 * (m[key] / passive[road][key] - 1):+.1f} % |")
        return table, "\n".join([
            f"{self.duration:g} s per run, seed {self.seed}; figures `fig16_time_histories.png`, "
            "`fig17_lissajous.png`, `fig18_psd.png`; the harness's table in `metrics.md`.", "",
            "| road | metric | design | RMS [m/s²] | vs passive |", "|---|---|---|---|---|", *rows])
