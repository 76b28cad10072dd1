"""The K_w2 study (paper Fig. 14): the lateral-acceleration weight swept for both designs.

Each (design, K_w2) is a synthesis run and a co-simulation of its controller; the
synthesis runs in its own Dask task (`harness.studies.runs.synthesize_run`).
`semiactive.synthesis` (control, slycot) is imported only by that task and, in the
client, by the synthesis specs (`harness.studies.runs.synthesis_spec`).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
from scipy.stats import spearmanr

from semiactive.domain import DEFAULT_SPEED

from harness.studies.about import About
from harness.studies.execute import Execution
from harness.studies.runs import cosim_spec, study_scenario, synthesis_spec
from harness.studies.store import OK
from harness.studies.study import figure, json_floats


@dataclass(frozen=True)
class Kw2:
    """Paper Fig. 14: the lateral-acceleration weight K_w2 swept for both designs.

    Each (design, K_w2) is synthesised (a Dask task) and its controller co-simulated with
    the plant with the suspension model on the antiphase road. Roll is measured by the
    RMS of the roll acceleration (the paper's "rolling acceleration"); the roll-angle RMS
    is recorded too. The passive vehicle is the reference.
    """

    name: ClassVar[str] = "kw2"
    #: What ``study kw2 --help`` says of it (`harness.studies.about`).
    about: ClassVar[About] = About(
        title="paper Fig. 14: the lateral weight K_w2 swept for both H-infinity designs",
        varies="the lateral weight K_w2 of both H-infinity designs, each synthesised and co-simulated on the "
               "antiphase road, against passive: roll acceleration and roll angle RMS",
        outputs=("fig14_kw2.png",),
        quick_s=22.1, full="41 tasks, 50.5 s on 1 worker (docs/results.md, 2026-12-12)")
    #: What it needs of a system (`harness.studies.study.NEEDS`): it runs the project's designs.
    system_need: ClassVar[str] = "controller"
    K_w2: tuple[float, ...] = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 4000.0, 6000.0)
    designs: tuple[str, ...] = ("hinf_susp", "hinf_nosusp")
    duration: float = 20.0       # s
    speed: float = DEFAULT_SPEED  # m/s (Sec. 3.4)
    seed: int = 1

    def quick(self) -> "Kw2":
        return replace(self, K_w2=(1.0, 100.0, 4000.0), duration=4.0)

    def spec(self, design: str, K_w2: float | None) -> dict:
        scenario = study_scenario("antiphase", self.duration, design=design, speed=self.speed, seed=self.seed)
        return cosim_spec(scenario, None if K_w2 is None else synthesis_spec(design, K_w2, self.speed))

    def runs(self) -> list[dict]:
        return [self.spec("passive", None)] + [self.spec(d, k) for d in self.designs for k in self.K_w2]

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        measures = {"a_phi_rms": "roll acceleration RMS [rad/s²]", "phi_rms": "roll angle RMS [rad]",
                    "ay_wd_rms": "Wd-weighted lateral acceleration RMS [m/s²]"}
        passive = {m: runs.value(self.spec("passive", None), m) for m in measures}
        results = {"K_w2": list(self.K_w2), "passive": passive, "designs": {}}
        for d in self.designs:
            synth = [runs.get(self.spec(d, k)["synthesis"]) for k in self.K_w2]
            entry = {m: json_floats(np.array([runs.value(self.spec(d, k), m) for k in self.K_w2])) for m in measures}
            entry["gamma"] = [s["result"]["gamma"] if s["status"] == OK else None for s in synth]
            for name in ("loop_radius", "fastest_pole_hz", "unstable_poles"):
                entry[name] = [s["result"][name] if s["status"] == OK else None for s in synth]
            entry["trend"] = {}
            for m in measures:
                y = np.array(entry[m], dtype=float)
                ok = np.isfinite(y)
                if ok.sum() >= 3:
                    rho = spearmanr(np.log(np.array(self.K_w2)[ok]), y[ok]).statistic
                    K = np.array(self.K_w2)[ok]
                    entry["trend"][m] = {"spearman_rho": float(rho), "K_w2": [float(K[0]), float(K[-1])],
                                         "first": float(y[ok][0]), "last": float(y[ok][-1]),
                                         "change_percent": float(100 * (y[ok][-1] / y[ok][0] - 1))}
            ay = np.array(entry["ay_wd_rms"], dtype=float)
            if np.isfinite(ay).any():        # the paper picks the K_w2 of the smallest RMS in Fig. 14 b
                entry["best"] = {"K_w2": self.K_w2[int(np.nanargmin(ay))], "ay_wd_rms": float(np.nanmin(ay))}
            results["designs"][d] = entry

        fig, axes = figure(1, 2, (11, 4.2))
        for ax, m in zip(axes, ("a_phi_rms", "ay_wd_rms")):
            for d in self.designs:
                ax.semilogx(self.K_w2, np.array(results["designs"][d][m], dtype=float), "o-", label=d)
            ax.axhline(passive[m], color="0.4", ls="--", label="passive")
            ax.set(xlabel="K_w2", ylabel=measures[m])
            ax.grid(True, which="both", lw=0.3)
            ax.legend(fontsize=8)
        axes[0].set_title("(a) roll acceleration", fontsize=9)
        axes[1].set_title("(b) lateral acceleration, Wd", fontsize=9)
        fig.savefig(out / "fig14_kw2.png", dpi=110)

        header = ("| K_w2 | " + " | ".join(f"{d} {m}" for d in self.designs for m in ("a_phi_rms", "ay_wd_rms", "γ"))
                  + " |")
        rows = [header, "|---|" + "---|" * (3 * len(self.designs))]
        for i, k in enumerate(self.K_w2):
            cells = [format(v, f) if v is not None else "failed" for d in self.designs
                     for v, f in zip((results["designs"][d][m][i] for m in ("a_phi_rms", "ay_wd_rms", "gamma")),
                                     (".4f", ".4f", ".3g"))]
            rows.append(f"| {k:g} | " + " | ".join(cells) + " |")
        trends = [f"- {d}, {m}: Spearman ρ(log K_w2, RMS) = {t['spearman_rho']:.2f}, "
                  f"K_w2 = {t['K_w2'][0]:g} → {t['K_w2'][1]:g}: {t['change_percent']:+.1f} %"
                  for d in self.designs for m, t in results["designs"][d]["trend"].items()]
        unstable = [f"{d} at K_w2 = {', '.join(f'{k:g}' for k, n in zip(self.K_w2, e['unstable_poles']) if n)}"
                    for d, e in results["designs"].items() if any(e["unstable_poles"])]
        best = [f"{d} {e['best']['ay_wd_rms']:.4f} m/s² at K_w2 = {e['best']['K_w2']:g}"
                for d, e in results["designs"].items() if "best" in e]
        trends += ["", f"Smallest Wd-weighted lateral RMS: {'; '.join(best) or 'none'}.", "",
                   "Controllers with poles in the right half plane (their linear loop is stable; the "
                   f"damper's passivity limit breaks that loop): {'; '.join(unstable) or 'none'}."]
        summary = [f"Antiphase road, {self.duration:g} s at {self.speed:g} m/s, seed {self.seed}; plant with the "
                   "suspension model; roll measured by the roll-acceleration RMS (a_phi). Passive: "
                   f"a_phi_rms = {passive['a_phi_rms']:.4f} rad/s², ay_wd_rms = {passive['ay_wd_rms']:.4f} m/s². "
                   "Figure: `fig14_kw2.png`.", "", *rows, "", "Trend with K_w2 (ρ < 0: decreasing):", "", *trends]
        return results, "\n".join(summary)
