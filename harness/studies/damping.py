"""The damping study (paper Fig. 8): the passive damping grid C_f x C_r.

At every grid point two co-simulations of the passive vehicle, one on each road phase;
the design minimises the sum of the vertical and the lateral comfort measures.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from semiactive.domain import DEFAULT_SPEED

from harness.definition.metrics import T_SKIP
from harness.studies.about import About
from harness.studies.execute import Execution
from harness.studies.runs import cosim_spec, study_scenario
from harness.studies.study import figure, json_floats
from harness.studies.verdicts import MARGIN_PERCENT


@dataclass(frozen=True)
class Damping:
    """Paper Fig. 8: passive damping grid C_f x C_r on ride and lateral comfort.

    At every grid point two co-simulations of the passive vehicle: the coordinate-phase
    road gives the Wk-weighted vertical RMS, the antiphase road the Wd-weighted lateral
    RMS; the design minimises their sum. The paper's design point is run as well.
    """

    name: ClassVar[str] = "damping"
    #: What ``study damping --help`` says of it (`harness.studies.about`).
    about: ClassVar[About] = About(
        title="paper Fig. 8: the passive damping grid C_f x C_r on ride and lateral comfort",
        varies="the passive dampers C_f x C_r over a square grid, and the paper's point: each on the "
               "coordinate road (Wk a_z RMS) and the antiphase road (Wd a_y RMS)",
        outputs=("fig8_damping_contours.png",),
        quick_s=14.3, full="724 co-simulations of 20 s, 411 s on 2 workers (docs/results.md, 2026-12-12)")
    #: What it needs of a system (`harness.studies.study.NEEDS`): its grid is passive damping.
    system_need: ClassVar[str] = "passive"
    c_lo: float = 500.0          # N s/m
    c_hi: float = 5000.0         # N s/m
    spacing: float = 250.0       # N s/m
    duration: float = 20.0       # s
    speed: float = DEFAULT_SPEED  # m/s (Sec. 3.4)
    seed: int = 1
    paper: tuple[float, float] = (2000.0, 1300.0)   # Sec. 2.3: C_f, C_r
    #: %: grid points this close to the minimum of the sum are listed (the verdicts' margin, this
    #: project's choice: the paper names no tolerance of its optimum)
    near: float = MARGIN_PERCENT

    def quick(self) -> "Damping":
        return replace(self, c_lo=1000.0, c_hi=3000.0, spacing=1000.0, duration=4.0)

    @property
    def values(self) -> np.ndarray:
        n = int(round((self.c_hi - self.c_lo) / self.spacing)) + 1
        return self.c_lo + self.spacing * np.arange(n)

    def spec(self, C_f: float, C_r: float, phase: str) -> dict:
        return cosim_spec(study_scenario(phase, self.duration, speed=self.speed, seed=self.seed,
                                         C_f=float(C_f), C_r=float(C_r)))

    def points(self):
        grid = [(cf, cr) for cf in self.values for cr in self.values]
        return grid + ([self.paper] if self.paper not in grid else [])

    def runs(self) -> list[dict]:
        return [self.spec(cf, cr, phase) for cf, cr in self.points() for phase in ("coordinate", "antiphase")]

    def _values(self, runs, cf, cr):
        az = runs.value(self.spec(cf, cr, "coordinate"), "az_wk_rms")
        ay = runs.value(self.spec(cf, cr, "antiphase"), "ay_wd_rms")
        return az, ay, az + ay

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        c = self.values
        grids = np.array([[self._values(runs, cf, cr) for cr in c] for cf in c])   # [i_f, j_r, metric]
        names = ("az_wk_rms", "ay_wd_rms", "sum")
        results = {"C_values": c.tolist(), "grid_axes": "[index of C_f][index of C_r]"}
        minima = {}
        for k, name in enumerate(names):
            g = grids[..., k]
            results[name] = json_floats(g)
            if np.isfinite(g).any():
                i, j = np.unravel_index(np.nanargmin(g), g.shape)
                minima[name] = {"C_f": float(c[i]), "C_r": float(c[j]), "value": float(g[i, j])}
        results["minimum"] = minima
        # A failed run leaves a hole: the minima are over the points that ran, and say so.
        ok = int(np.isfinite(grids[..., 2]).sum())
        results["grid_points"] = {"total": len(c) ** 2, "ok": ok}
        az, ay, total = self._values(runs, *self.paper)
        results["paper_point"] = {"C_f": self.paper[0], "C_r": self.paper[1], "az_wk_rms": az,
                                  "ay_wd_rms": ay, "sum": total}
        if "sum" in minima:
            best = minima["sum"]["value"]
            results["paper_point"]["sum_above_minimum_percent"] = 100 * (total / best - 1)
            near = np.argwhere(grids[..., 2] <= (1 + self.near / 100) * best)
            results["sum_within_near_percent"] = {"percent": self.near,
                                                  "points": [[float(c[i]), float(c[j])] for i, j in near]}

        fig, axes = figure(1, 3, (14, 4.3))
        titles = ("(a) vertical, Wk, coordinate road", "(b) lateral, Wd, antiphase road", "(c) sum")
        for k, (ax, title) in enumerate(zip(axes, titles)):
            g = grids[..., k]
            if np.isfinite(g).sum() >= 4 and len(c) > 1:
                cs = ax.contourf(c, c, g, levels=14, cmap="viridis")   # x: C_r (columns), y: C_f
                ax.contour(c, c, g, levels=14, colors="k", linewidths=0.3)
                fig.colorbar(cs, ax=ax, label="RMS [m/s²]")
            if names[k] in minima:
                m = minima[names[k]]
                ax.plot(m["C_r"], m["C_f"], "o", mfc="none", mec="w", ms=10, mew=2, label="minimum")
            ax.plot(self.paper[1], self.paper[0], "x", color="r", ms=9, mew=2, label="paper (2000, 1300)")
            ax.set(xlabel="C_r [N s/m]", ylabel="C_f [N s/m]", title=title)
            ax.legend(fontsize=7, loc="upper right")
        fig.savefig(out / "fig8_damping_contours.png", dpi=110)

        # The road and speed as they ran (--set may change them), from a run's own spec.
        ran = runs.get(self.spec(*self.paper, "coordinate"))["spec"]["scenario"]
        lines = [f"Passive damping grid C_f, C_r = {c[0]:g} ... {c[-1]:g} N s/m, spacing {self.spacing:g} "
                 f"({len(c)}x{len(c)} points, 2 co-simulations each), {ran['duration']:g} s at "
                 f"{ran['speed']:g} m/s, ISO 8608 class {ran['road']['class']}, seed {ran['road']['seed']}; "
                 f"RMS after {T_SKIP:g} s. "
                 "Figure: `fig8_damping_contours.png`.", "",
                 "| quantity | minimum at C_f, C_r [N s/m] | minimum [m/s²] | at the paper's 2000, 1300 [m/s²] |",
                 "|---|---|---|---|"]
        for name, value in zip(names, (az, ay, total)):
            if name in minima:
                m = minima[name]
                at_paper = f"{value:.4f}" if np.isfinite(value) else "failed"
                lines.append(f"| {name} | {m['C_f']:g}, {m['C_r']:g} | {m['value']:.4f} | {at_paper} |")
        grid = "grid" if ok == len(c) ** 2 else f"{ok} of {len(c) ** 2} grid points that ran"
        if ok < len(c) ** 2:
            lines += ["", f"**Partial grid**: {len(c) ** 2 - ok} of the {len(c) ** 2} grid points failed (below); "
                          f"the minima are over the {ok} that ran, and the grid's minimum may lie at a failed point."]
        if "sum" in minima:
            near = results["sum_within_near_percent"]["points"]
            span = (f"(C_f {min(p[0] for p in near):g} ... {max(p[0] for p in near):g}, "
                    f"C_r {min(p[1] for p in near):g} ... {max(p[1] for p in near):g} N s/m)")
            if np.isfinite(total):
                text = (f"The paper's design point is {results['paper_point']['sum_above_minimum_percent']:.1f} % "
                        f"above the minimum of the sum over the {grid}; {len(near)} grid points are within "
                        f"{self.near:g} % of it {span}.")
            else:
                text = (f"The paper's design point failed (no distance to the minimum). {len(near)} grid points are "
                        f"within {self.near:g} % of the minimum of the sum over the {grid} {span}.")
            lines += ["", text]
        return results, "\n".join(lines)
