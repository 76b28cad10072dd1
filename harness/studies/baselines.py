"""The baselines study: the simple semi-active laws tuned, and set against the H-infinity designs.

Each law's one tuning parameter (skyhook ``zeta_sky``, SH-ADD ``f_cross``,
`semiactive.simple_laws`) is swept on several road realisations, by the damping study's
criterion: the Wk-weighted vertical RMS on the coordinate road plus the Wd-weighted
lateral RMS on the antiphase road. The laws at their shipped defaults then run next to
passive and the H-infinity designs on the same realisations: means with 95 % confidence
intervals, and per-realisation ratios (paired, so the road's own spread cancels).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
from matplotlib.ticker import NullFormatter

from semiactive import simple_laws
from semiactive.designs import CATALOGUE
from semiactive.designs import PAPER_DESIGNS as H_INF
from semiactive.domain import DEFAULT_SPEED, LAW_DESIGNS

from harness.definition.metrics import T_SKIP
from harness.studies.about import About
from harness.studies.execute import Execution
from harness.studies.runs import cosim_spec, study_scenario
from harness.studies.store import OK, run_key
from harness.studies.study import figure, ran_scenario
from harness.studies.verdicts import MARGIN_PERCENT, mean_halfwidth, word_of

#: The tuning parameter of each law (a HinfController parameter, scenario key controller.NAME),
#: its first in the catalogue (`semiactive.designs`).
TUNING = {d.name: d.parameters[0] for d in CATALOGUE if d.kind == "law"}
#: (result key, road it is taken on, label) of the tables; the criterion is the sum of the first two.
MEASURES = (("az_wk_rms", "coordinate", "Wk a_z, coordinate [m/s²]"),
            ("ay_wd_rms", "antiphase", "Wd a_y, antiphase [m/s²]"),
            ("tire_load_rms_front", "coordinate", "tire load RMS / static, front, coordinate"),
            ("tire_load_rms_rear", "coordinate", "tire load RMS / static, rear, coordinate"),
            ("tire_load_rms_front", "antiphase", "tire load RMS / static, front, antiphase"),
            ("tire_load_rms_rear", "antiphase", "tire load RMS / static, rear, antiphase"))
CRITERION = "comfort sum (Wk a_z coordinate + Wd a_y antiphase) [m/s²]"


def mean_ci(x) -> tuple[float, float]:
    """Mean over realisations and the half-width of its 95 % confidence interval
    (`harness.studies.verdicts.mean_halfwidth`)."""
    mean, half = mean_halfwidth(x)
    return float(mean), float(half)


def _cell(m: tuple[float, float], digits: int = 4) -> str:
    return f"{m[0]:.{digits}f} ± {m[1]:.{digits}f}" if math.isfinite(m[0]) else "failed"


def _ratio_cell(m: tuple[float, float]) -> str:
    """A paired ratio and the word of the claim "the first design is lower" by the rule
    (`harness.studies.verdicts`: its interval below 1 − the margin)."""
    low, high = m[0] - m[1] - 1, m[0] + m[1] - 1
    return f"{_cell(m, 3)}, {word_of(low, high, 'below', MARGIN_PERCENT / 100)}" if math.isfinite(m[0]) else "failed"


@dataclass(frozen=True)
class Baselines:
    """Skyhook and SH-ADD: each tuning parameter swept over ``seeds``, then both laws at
    their shipped defaults against passive and the H-infinity designs.

    Every run is a co-simulation through the FMUs, the law's parameter set by the
    scenario key ``controller.zeta_sky`` or ``controller.f_cross``.
    """

    name: ClassVar[str] = "baselines"
    #: What ``study baselines --help`` says of it (`harness.studies.about`).
    about: ClassVar[About] = About(
        title="the simple laws skyhook and SH-ADD tuned and set against the H-infinity designs (not in the paper)",
        varies="the tuning parameter of skyhook (zeta_sky) and of SH-ADD (f_cross) on several road seeds, "
               "then both laws at their defaults against passive and the H-infinity designs, both roads",
        outputs=("baselines_sweep.png",),
        quick_s=30.7, full="420 runs, 374 s on 2 workers (docs/results.md, 2026-12-15)")
    #: What it needs of a system (`harness.studies.study.NEEDS`): it runs the project's designs.
    system_need: ClassVar[str] = "controller"
    zeta_sky: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0, 1.5)
    f_cross: tuple[float, ...] = (0.25, 0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0, 8.0)     # Hz
    seeds: tuple[int, ...] = tuple(range(1, 11))
    duration: float = 20.0       # s
    speed: float = DEFAULT_SPEED  # m/s

    def quick(self) -> "Baselines":
        return replace(self, zeta_sky=(0.2, 0.5), f_cross=(1.0, 4.0), seeds=(1, 2), duration=4.0)

    @property
    def grid(self) -> dict[str, tuple[float, ...]]:
        return {"skyhook": self.zeta_sky, "sh_add": self.f_cross}

    @property
    def designs(self) -> tuple[str, ...]:
        """The designs of the comparison: passive, the H-infinity designs, the laws."""
        return ("passive", *H_INF, *LAW_DESIGNS)

    def spec(self, design: str, phase: str, seed: int, value: float | None = None) -> dict:
        """A run: ``design`` on road ``phase`` of ``seed``; a law with its tuning parameter
        at ``value`` (default: the shipped default, `semiactive.simple_laws.PARAMETERS`,
        written out so that a changed default is another run)."""
        data = study_scenario(phase, self.duration, design=design, speed=self.speed, seed=seed)
        if design in TUNING:
            value = simple_laws.PARAMETERS[TUNING[design]][0] if value is None else value
            data["controller"] = {TUNING[design]: float(value)}
        return cosim_spec(data)

    def runs(self) -> list[dict]:
        specs = [self.spec(d, phase, s) for d in self.designs for phase in ("coordinate", "antiphase")
                 for s in self.seeds]
        specs += [self.spec(law, phase, s, v) for law, values in self.grid.items() for v in values
                  for phase in ("coordinate", "antiphase") for s in self.seeds]
        return list({run_key(spec): spec for spec in specs}.values())     # a default on the grid once

    def _per_seed(self, runs: Execution, key: str, phase: str, design: str, value=None) -> np.ndarray:
        out = []
        for s in self.seeds:
            rec = runs.get(self.spec(design, phase, s, value))
            out.append(rec["result"].get(key, math.nan) if rec["status"] == OK else math.nan)
        return np.array([math.nan if v is None else v for v in out], dtype=float)

    def _criterion(self, runs, design, value=None) -> np.ndarray:
        return (self._per_seed(runs, "az_wk_rms", "coordinate", design, value)
                + self._per_seed(runs, "ay_wd_rms", "antiphase", design, value))

    def _sweep(self, runs: Execution) -> dict:
        out = {}
        for law, values in self.grid.items():
            rows = [{"value": v, "criterion": mean_ci(self._criterion(runs, law, v)),
                     **{f"{k}@{road}": mean_ci(self._per_seed(runs, k, road, law, v)) for k, road, _ in MEASURES}}
                    for v in values]
            means = np.array([r["criterion"][0] for r in rows])
            best = int(np.nanargmin(means)) if np.isfinite(means).any() else None
            default = simple_laws.PARAMETERS[TUNING[law]][0]
            out[law] = {"parameter": TUNING[law], "rows": rows, "optimum": None if best is None else values[best],
                        "default": default, "default_is_optimum": best is not None and values[best] == default}
        return out

    def _comparison(self, runs: Execution) -> dict:
        per = {d: {f"{k}@{road}": self._per_seed(runs, k, road, d) for k, road, _ in MEASURES} for d in self.designs}
        for d in self.designs:
            per[d]["criterion"] = self._criterion(runs, d)
        table = {d: {m: mean_ci(x) for m, x in per[d].items()} for d in self.designs}
        # Paired per-realisation ratios: each H-infinity design over each law, every design over passive.
        pairs = [(d, "passive") for d in self.designs[1:]] + [(h, law) for h in H_INF for law in LAW_DESIGNS]
        ratios = {f"{a}/{b}": {m: mean_ci(per[a][m] / per[b][m]) for m in ("az_wk_rms@coordinate",
                                                                          "ay_wd_rms@antiphase", "criterion")}
                  for a, b in pairs}
        return {"designs": table, "ratios": ratios}

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        sweep, comparison = self._sweep(runs), self._comparison(runs)
        rule = {"skyhook_critical_damping_N_s_per_m": simple_laws.skyhook_damping(1.0),
                "corner_body_hz": simple_laws.corner_frequencies()[0].tolist(),
                "corner_wheel_hop_hz": simple_laws.corner_frequencies()[1].tolist(),
                "f_cross_rule_hz": simple_laws.crossover_hz()}
        results = {"seeds": list(self.seeds), "rule": rule, "sweep": sweep, **comparison}
        self._figure(sweep, comparison, out)
        return results, "\n".join(self._summary(sweep, comparison, rule, ran_scenario(runs, self.runs())))

    def _figure(self, sweep, comparison, out: Path) -> None:
        fig, axes = figure(1, 2, (11, 4.2))
        for ax, (law, s) in zip(axes, sweep.items()):
            x = [r["value"] for r in s["rows"]]
            y, e = np.array([r["criterion"] for r in s["rows"]]).T
            ax.errorbar(x, y, yerr=e, fmt="o-", capsize=3, label=law)
            for d, style in (("passive", "k--"), (H_INF[0], "r:")):
                ax.axhline(comparison["designs"][d]["criterion"][0], color=style[0], ls=style[1:], label=d)
            ax.axvline(s["default"], color="0.6", lw=0.8, label="shipped default")
            ax.set(xscale="log", xlabel=f"{s['parameter']}" + (" [Hz]" if law == "sh_add" else " [-]"),
                   ylabel="Wk a_z (coordinate) + Wd a_y (antiphase) [m/s²]" if law == "skyhook" else "",
                   title=f"{law}: mean over the roads, 95 % CI")
            ax.set_xticks(x, [f"{v:g}" for v in x])
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.grid(True, which="both", lw=0.3)
            ax.legend(fontsize=8)
        fig.savefig(out / "baselines_sweep.png", dpi=110)

    def _summary(self, sweep, comparison, rule, ran: dict) -> list[str]:
        """``ran``: a run's scenario (`ran_scenario`), the road class and speed that ran."""
        n = len(self.seeds)
        lines = [f"{n} road realisations (seeds {self.seeds[0]}…{self.seeds[-1]}), ISO 8608 class "
                 f"{ran['road']['class']}, {self.duration:g} s at {ran['speed']:g} m/s, RMS after {T_SKIP:g} s; "
                 "mean ± half-width of the 95 % confidence interval (Student t). Criterion: " + CRITERION + ". Figure: "
                 "`baselines_sweep.png`.", "",
                 f"Tuning rules: skyhook c_sky = zeta_sky × 2√(K m) per corner (critical damping "
                 f"{rule['skyhook_critical_damping_N_s_per_m'][0]:.0f} N s/m front, "
                 f"{rule['skyhook_critical_damping_N_s_per_m'][2]:.0f} rear); SH-ADD f_cross, a priori the "
                 f"geometric mean of body ({rule['corner_body_hz'][0]:.2f} Hz) and wheel-hop "
                 f"({rule['corner_wheel_hop_hz'][0]:.1f} Hz) frequencies, {rule['f_cross_rule_hz']:.2f} Hz.", ""]
        for law, s in sweep.items():
            lines += [f"### {law}: {s['parameter']} swept (optimum {s['optimum']}, shipped default {s['default']:g}, "
                      f"{'the same' if s['default_is_optimum'] else 'NOT the optimum'})", "",
                      f"| {s['parameter']} | criterion | " + " | ".join(label for _, _, label in MEASURES) + " |",
                      "|---|" + "---|" * (len(MEASURES) + 1)]
            lines += [f"| {r['value']:g}{' (opt.)' if r['value'] == s['optimum'] else ''} | {_cell(r['criterion'])} | "
                      + " | ".join(_cell(r[f'{k}@{road}']) for k, road, _ in MEASURES) + " |" for r in s["rows"]]
            lines.append("")
        table = comparison["designs"]
        lines += ["### The designs on the same realisations (laws at their shipped defaults)", "",
                  "| design | criterion | " + " | ".join(label for _, _, label in MEASURES) + " |",
                  "|---|" + "---|" * (len(MEASURES) + 1)]
        lines += [f"| {d} | {_cell(m['criterion'])} | " + " | ".join(_cell(m[f'{k}@{road}']) for k, road, _ in MEASURES)
                  + " |" for d, m in table.items()]
        lines += ["", "Per-realisation ratios (mean ± 95 % CI) and the claim \"the first design is lower\" by the rule "
                  f"of `harness.studies.verdicts` (holds: the interval below {1 - MARGIN_PERCENT / 100:g}; reversed: "
                  f"above {1 + MARGIN_PERCENT / 100:g}; else not shown):", "",
                  "| ratio | Wk a_z, coordinate | Wd a_y, antiphase | criterion |", "|---|---|---|---|"]
        lines += [f"| {pair} | {_ratio_cell(r['az_wk_rms@coordinate'])} | {_ratio_cell(r['ay_wd_rms@antiphase'])} | "
                  f"{_ratio_cell(r['criterion'])} |" for pair, r in comparison["ratios"].items()]
        return lines
