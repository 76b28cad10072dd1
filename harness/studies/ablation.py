"""The ablation study: what the paper's central claim depends on (docs/results.md).

The central claim (paper Sec. 4.2): the H-infinity design with the suspension model
lowers the Wd-weighted lateral acceleration on the antiphase road against the design
without it. Each variant changes one of this project's choices (docs/controller.md §3,
docs/model.md §2-3) and both designs are synthesised with it (a Dask task each, cached
by `harness.studies.runs.synthesis_spec`, whose key holds the variant) and co-simulated
on the same road realisations (random ISO 8608 amplitudes and phases, one per seed).
The effect is the ratio Wd a_y(with) / Wd a_y(without), paired per realisation, graded
by the rule of `harness.studies.verdicts`. A variant that only changes the controller's
runtime (``v_eps``) reuses the baseline's syntheses; one of the paper's model readings
(``h_rf``, the sign of Eq. 4) changes the design model and the simulated plant alike.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path
from typing import ClassVar

import numpy as np

from semiactive.domain import DEFAULT_SPEED

from harness.studies.about import About
from harness.studies.execute import Execution
from harness.studies.runs import cosim_spec, study_scenario, synthesis_spec
from harness.studies.store import OK
from harness.studies.study import figure
from harness.studies.verdicts import MARGIN_PERCENT, mean_ci, shifted_cell, verdict_word


@dataclass(frozen=True)
class Variant:
    """One design choice changed: weight shapes, the design plant's force lag, the
    converter's v_eps (runtime only) or plant parameters (design model and plant)."""

    what: str                                   # the change, for the table
    shapes: tuple[tuple[str, object], ...] = ()  # WeightShapes fields changed
    force_lag: bool = True
    v_eps: float | None = None                  # m/s; None: the controller FMU's (0.1)
    plant: tuple[tuple[str, float], ...] = ()   # flat plant parameters changed


#: The variants by name; each changes one choice of docs/controller.md §3 or model.md §2-3.
VARIANTS = {
    "baseline": Variant("none: the project's design"),
    "w5_single_sym": Variant("one W5 shape on all force patterns: 3 → 30 Hz (§3.6)",
                             shapes=(("w5_anti_hz", (3.0, 30.0)),)),
    "w5_single_anti": Variant("one W5 shape on all force patterns: 0.2 → 2 Hz (§3.6)",
                              shapes=(("w5_sym_hz", (0.2, 2.0)),)),
    "antiphase_1": Variant("antiphase weight 1 (independent left/right tracks) instead of 0.6 (§3.8)",
                           shapes=(("antiphase", 1.0),)),
    "no_pade_error": Variant("no Padé-error disturbance: the design trusts Padé₃ (§3.7)",
                             shapes=(("pade_error", 0.0),)),
    "no_force_lag": Variant("no 10 Hz force lag in the design plant (§2)", force_lag=False),
    "noise_x0.5": Variant("sensor-noise weight 0.075 instead of 0.15 (§3.8)", shapes=(("noise", 0.075),)),
    "noise_x2": Variant("sensor-noise weight 0.3 instead of 0.15 (§3.8)", shapes=(("noise", 0.3),)),
    "v_eps_0.05": Variant("converter v_eps = 0.05 m/s instead of 0.1 (§6; no resynthesis)", v_eps=0.05),
    "v_eps_0.2": Variant("converter v_eps = 0.2 m/s instead of 0.1 (§6; no resynthesis)", v_eps=0.2),
    "h_rf_0.62": Variant("h_rf = 0.62 m as Table 1 prints, not 0.062 (model.md §3; design model and plant)",
                         plant=(("h_rf", 0.62),)),
    "eq4_printed": Variant("Eq. 4 sign as printed, K_C/(1 − K_C K_SF) (model.md §2; design model and plant)",
                           plant=(("compliance_sign", -1.0),)),
}
#: The sizes graded besides the claim itself, as fractions of the reference (the design without the
#: suspension model; passive for the vertical claim). The paper states no size for either claim
#: ("can reduce"): both are this project's choice, graded by the rule with the size as the margin.
LATERAL_SIZE = 0.05
VERTICAL_SIZE = 0.10


#: The two designs compared by the claim and their K_w2 (paper Sec. 4.1).
DESIGNS = (("hinf_susp", 4000.0), ("hinf_nosusp", 6000.0))


@cache
def _synthesis(variant: str, design: str, K_w2: float, speed: float) -> dict:
    """The synthesis spec of a variant, made once per process: it holds the hash of the model's
    source, so the report finds the runs the study started with even if the source changed since.
    """
    v = VARIANTS[variant]
    return synthesis_spec(design, K_w2, speed, shapes=dict(v.shapes), force_lag=v.force_lag, plant=dict(v.plant))


@dataclass(frozen=True)
class Ablation:
    """One design choice at a time: the with/without-suspension-model ratio of Wd a_y on the
    antiphase road and, with ``coordinate``, each design's Wk a_z against passive on the
    coordinate road (the vertical claim), both paired per road realisation."""

    name: ClassVar[str] = "ablation"
    #: What ``study ablation --help`` says of it (`harness.studies.about`).
    about: ClassVar[About] = About(
        title="what the central claim depends on: one design choice changed at a time",
        varies="one design choice at a time (the variants of harness.studies.ablation.VARIANTS), both "
               "H-infinity designs synthesised with it and co-simulated on road seeds: the suspension model's "
               "lateral gain and the vertical claim against passive",
        outputs=("ablation.png",),
        quick_s=40.1, full="1040 runs, 557.6 s on 2 workers (docs/results.md, 2026-12-15)")
    #: What it needs of a system (`harness.studies.study.NEEDS`): it runs the project's designs.
    system_need: ClassVar[str] = "controller"
    variants: tuple[str, ...] = tuple(VARIANTS)
    seeds: tuple[int, ...] = tuple(range(1, 21))
    coordinate: bool = True       # also the vertical claim (coordinate road, passive reference)
    duration: float = 20.0        # s
    speed: float = DEFAULT_SPEED  # m/s

    def quick(self) -> "Ablation":
        return replace(self, variants=("baseline", "w5_single_sym"), seeds=(1, 2, 3), duration=4.0)

    def synthesis(self, variant: str, design: str, K_w2: float) -> dict:
        return _synthesis(variant, design, K_w2, self.speed)

    def spec(self, variant: str, design: str, K_w2: float | None, seed: int, phase: str = "antiphase") -> dict:
        """A co-simulation of ``design`` with the variant (``K_w2`` None: passive, no synthesis)."""
        v = VARIANTS[variant]
        scenario = study_scenario(phase, self.duration, design=design, speed=self.speed, seed=seed,
                                  amplitudes="random", **dict(v.plant))
        if K_w2 is None:
            return cosim_spec(scenario)
        if v.v_eps is not None:
            scenario["controller"] = {"v_eps": float(v.v_eps)}
        return cosim_spec(scenario, self.synthesis(variant, design, K_w2))

    def runs(self) -> list[dict]:
        specs = [self.spec(v, d, k, s) for v in self.variants for d, k in DESIGNS for s in self.seeds]
        if self.coordinate:     # passive runs repeat across variants of one plant: one run each (same key)
            specs += [self.spec(v, d, k, s, "coordinate") for v in self.variants
                      for d, k in (*DESIGNS, ("passive", None)) for s in self.seeds]
        return specs

    def values(self, runs: Execution, variant: str, design: str, K_w2: float | None, phase: str, name: str):
        return np.array([runs.value(self.spec(variant, design, K_w2, s, phase), name) for s in self.seeds])

    def variant_result(self, runs: Execution, variant: str, baseline: np.ndarray | None) -> dict:
        """The syntheses, per-seed values, the graded ratios and the change against ``baseline``."""
        synth = {d: runs.get(self.synthesis(variant, d, k)) for d, k in DESIGNS}
        ay = {d: self.values(runs, variant, d, k, "antiphase", "ay_wd_rms") for d, k in DESIGNS}
        ratio = ay["hinf_susp"] / ay["hinf_nosusp"]
        out = {"what": VARIANTS[variant].what, "ratio": shifted_cell(ratio, 1.0, "below", MARGIN_PERCENT / 100),
               "ratio_5pct": shifted_cell(ratio, 1.0, "below", LATERAL_SIZE), "ratios": ratio,
               "ay_wd_rms": {d: dict(zip(("mean", "low", "high", "n"), mean_ci(a))) for d, a in ay.items()},
               "failed_cosims": int(sum((~np.isfinite(a)).sum() for a in ay.values())), "synthesis": {}}
        if self.coordinate:     # the vertical claim at this project's size: each design >= 10 % below passive
            passive = self.values(runs, variant, "passive", None, "coordinate", "az_wk_rms")
            out["vertical"] = {d: shifted_cell(self.values(runs, variant, d, k, "coordinate", "az_wk_rms") / passive,
                                               1.0, "below", VERTICAL_SIZE) for d, k in DESIGNS}
        for d, rec in synth.items():
            ok = rec["status"] == OK
            res = rec["result"] if ok else {}
            out["synthesis"][d] = {"ok": ok, "error": None if ok else rec["error"]["message"].splitlines()[0],
                                   **{n: res.get(n) for n in ("gamma", "order", "loop_radius", "unstable_poles",
                                                               "fastest_pole_hz")}}
        if baseline is not None:
            out["change"] = shifted_cell(ratio - baseline, 0.0, "below", MARGIN_PERCENT / 100)
        return out

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        base = self.variant_result(runs, "baseline", None)["ratios"] if "baseline" in self.variants else None
        results = {"seeds": list(self.seeds), "variants": {}}
        for v in self.variants:
            r = self.variant_result(runs, v, None if v == "baseline" else base)
            results["variants"][v] = {**r, "ratios": [None if not np.isfinite(x) else float(x) for x in r["ratios"]]}
        fig, (ax,) = figure(1, 1, (9, 0.45 * len(self.variants) + 1.5))
        for i, r in enumerate(results["variants"].values()):
            c, x = r["ratio"], [x for x in r["ratios"] if x is not None]
            ax.plot(x, np.full(len(x), i), "o", color="0.7", ms=3)
            if c["n"] >= 2:
                ax.errorbar(c["mean"], i, xerr=[[c["mean"] - c["low"]], [c["high"] - c["mean"]]], fmt="ks", capsize=3)
        ax.axvline(1.0, color="r", lw=0.8)
        ax.axvline(0.95, color="r", lw=0.8, ls=":")
        ax.set_yticks(range(len(self.variants)), list(results["variants"]))
        ax.invert_yaxis()
        ax.set_xlabel("Wd a_y RMS, with / without suspension model (per realisation; mean, 95 % CI)")
        fig.savefig(out / "ablation.png", dpi=110)
        return results, self.summary(results)

    def summary(self, results: dict) -> str:
        """The tables of `report` as markdown."""
        def ci(c, fmt=".3f"):
            return "—" if c["n"] < 2 else f"{c['mean']:{fmt}} [{c['low']:{fmt}}, {c['high']:{fmt}}]"

        m = MARGIN_PERCENT / 100
        rows = ["| variant | what changes | γ with / without | loop stable | ratio with/without, mean [95 % CI] "
                f"| fraction < 1 | n | claim (CI < {1 - m:g}) | ≥ {100 * LATERAL_SIZE:g} %, this project's size "
                f"(CI < {1 - LATERAL_SIZE:g}) | change vs baseline [95 % CI] |",
                "|---|---|---|---|---|---|---|---|---|---|"]
        vertical = ["| variant | Wk a_z hinf_susp / passive | Wk a_z hinf_nosusp / passive | "
                    f"≥ {100 * VERTICAL_SIZE:g} %, this project's size (CI < {1 - VERTICAL_SIZE:g}), with / without |",
                    "|---|---|---|---|"]
        for v, r in results["variants"].items():
            s = r["synthesis"]
            gam = " / ".join(f"{s[d]['gamma']:.1f}" if s[d]["ok"] else "failed" for d, _ in DESIGNS)
            stable = " / ".join("—" if not s[d]["ok"] else ("yes" if s[d]["loop_radius"] < 1 else "no")
                                for d, _ in DESIGNS)
            c = r["ratio"]
            x = [x for x in r["ratios"] if x is not None]     # the share of roads with a ratio < 1, no margin
            frac = "—" if not x else f"{np.mean(np.array(x) < 1):.2f}"
            change = ci(r["change"], "+.3f") if "change" in r else ""
            rows.append(f"| {v} | {r['what']} | {gam} | {stable} | {ci(c)} | {frac} | {c['n']} | {verdict_word(c)} "
                        f"| {verdict_word(r['ratio_5pct'])} | {change} |")
            if "vertical" in r:
                w = r["vertical"]
                vertical.append(f"| {v} | {ci(w['hinf_susp'])} | {ci(w['hinf_nosusp'])} | "
                                f"{verdict_word(w['hinf_susp'])} / {verdict_word(w['hinf_nosusp'])} |")
        head = (f"Verdicts by the rule of `harness.studies.verdicts` (the 95 % interval beyond the margin: "
                f"{MARGIN_PERCENT:g} % of the reference for the claim, the size for a size). Class C road, random "
                f"ISO 8608 amplitudes and phases, seeds {self.seeds[0]}–{self.seeds[-1]} "
                f"({len(self.seeds)} realisations), {self.duration:g} s at {self.speed:g} m/s; hinf_susp (K_w2 4000) "
                "against hinf_nosusp (K_w2 6000), both designed and run with the variant. Figure: `ablation.png`.")
        return "\n".join([head, "", "Antiphase road, Wd a_y:", "", *rows,
                          *(["", "Coordinate road, Wk a_z against passive (the same plant):", "", *vertical]
                            if self.coordinate else [])])
