"""The reduction study: the order of the balanced-truncated H-infinity controllers.

For each full design (fmu_src/designs/*.npz) and each candidate order r, the balanced
truncation `semiactive.balanced_truncation.reduce` is checked (stable, discrete at 1 ms, its poles)
and run in the monolithic loop (`semiactive.closed_loop.simulate_monolithic`: the FMUs' model
objects, no FMI) on the same road realisations as the full design: ISO 8608 class C,
seeds 1..20, in two samples -- random line amplitudes (each realisation its own RMS: the
robustness study's realisations at the design speed, driven 20 s instead of its 8 s) and
fixed amplitudes (only the phases random: the other studies' roads) -- each on the
coordinate road (Wk a_z RMS) and on the antiphase road (Wd a_y RMS). An order is within
when the 95 % confidence interval of the mean per-realisation ratio reduced / full lies
inside 1 +- 1 % for both metrics in both samples; the chosen order is the smallest from
which every larger order tried is within (an order that passes between failing ones is
not taken). The shipped orders (`semiactive.balanced_truncation.REDUCED`) are this study's result,
data, not re-chosen at build time; the summary flags a difference. No co-simulation
runs, so no Dask cluster; `control` and `slycot` are imported by the report only.
"""
from __future__ import annotations

import timeit
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from semiactive import assembly
from semiactive.closed_loop import simulate_monolithic
from semiactive.controller import V_EPS, DiscreteController, HinfRuntime
from semiactive.domain import DEFAULT_SPEED, PHASES, STEP
from semiactive.iso2631 import weighted_rms
from semiactive.parameters import PlantParams
from semiactive.plant import DiscretePlant

from harness.definition.metrics import BY_KEY, T_SKIP
from harness.definition.scenario import Scenario
from harness.definition.systems import load_system
from harness.engine.master import step_count
from harness.paths import DESIGNS_DIR
from harness.studies.about import About
from harness.studies.execute import Execution
from harness.studies.study import figure
from harness.studies.verdicts import HOLDS, MARGIN_PERCENT, mean_ci, word_of

#: The metric of each road phase, the closed loop's output it weights and its weighting
#: (`harness.definition.metrics`): the other one is round-off there (docs/results.md).
METRICS = {phase: (key, BY_KEY[key].signals[0].removeprefix("plant."), BY_KEY[key].weighting)
           for phase, key in (("coordinate", "az_wk_rms"), ("antiphase", "ay_wd_rms"))}


def loop_metric(controller: DiscreteController, phase: str, seed: int, duration: float,
                amplitudes: str = "random") -> float:
    """The phase's metric [m/s^2] of the closed loop of the real vehicle (with the suspension
    model) and ``controller`` on the class-C road of ``seed`` (line ``amplitudes`` as
    `semiactive.road.RoadProfile.iso8608`): the road and the controller's runtime built by
    the FMUs' assembly (`semiactive.assembly`) from the start values of the default
    scenario on that road, as `harness.runner.reference` builds them."""
    scenario = Scenario.from_data({"road": {"class": "C", "phase": phase, "seed": seed, "amplitudes": amplitudes}},
                                  "reduction study")
    values = scenario.parameters(load_system("closed_loop"))
    road = assembly.road(values["road"])
    runtime = assembly.hinf_runtime(controller, {"v_eps": V_EPS, **values["controller"]})   # the FMU's default v_eps
    out = simulate_monolithic(DiscretePlant(scenario.plant_params(), STEP), road, runtime,
                              step_count(0.0, duration, STEP))
    _, signal, weight = METRICS[phase]
    return weighted_rms(out[signal], STEP, weight, T_SKIP)


def step_cost(controllers: dict, repeats: int, number: int) -> dict:
    """Median time of one `HinfRuntime.step` [s] per controller, measured interleaved in
    this process (``repeats`` rounds of ``number`` steps each, every controller per round)."""
    rng = np.random.default_rng(0)
    a_z, v_s = rng.normal(0, 1.0, 4).tolist(), rng.normal(0, 0.2, 4).tolist()
    d = PlantParams().damper
    runtimes = {k: HinfRuntime(c, d.passive, d.c_min, d.c_max, V_EPS) for k, c in controllers.items()}
    times = {k: [] for k in controllers}
    for _ in range(repeats):
        for k, rt in runtimes.items():
            times[k].append(timeit.timeit(lambda rt=rt: rt.step(a_z, v_s), number=number) / number)
    return {k: float(np.median(t)) for k, t in times.items()}


def _first_of_the_rest(rows, key: str):
    """The smallest order from which every row has ``key`` true (None if the last has not):
    an order that passes between failing ones is not taken."""
    chosen = None
    for row in reversed(rows):
        if not row.get(key):
            break
        chosen = row["order"]
    return chosen


@dataclass(frozen=True)
class Reduction:
    """Balanced truncation order of each H-infinity design, by closed-loop comfort."""

    name: ClassVar[str] = "reduction"
    #: What ``study reduction --help`` says of it (`harness.studies.about`).
    about: ClassVar[About] = About(
        title="the balanced-truncation order of the reduced H-infinity designs (not in the paper)",
        varies="the order of the balanced truncation of each H-infinity design: its closed loop (the "
               "monolithic loop, no FMU) on road seeds with random and with fixed line amplitudes, both "
               "roads, against the full design's",
        outputs=("reduction_orders.png",),
        quick_s=26.7, full="995 s in one process (docs/results.md, 2026-12-15)")
    designs: tuple[str, ...] = ("hinf_susp", "hinf_nosusp")
    orders: tuple[int, ...] = (*range(1, 25), 28, 32, 40)
    seeds: tuple[int, ...] = tuple(range(1, 21))
    #: The road samples, by line amplitudes: "random" the robustness study's realisations,
    #: "fixed" (only the phases random) the other studies' and the comparison's.
    samples: tuple[str, ...] = ("random", "fixed")
    duration: float = 20.0       # s per run, as the paper's
    #: %: the CI of the ratio reduced / full must lie within it (the verdicts' margin, this project's choice)
    tolerance: float = MARGIN_PERCENT
    step_repeats: int = 9        # rounds of the step-cost measurement
    step_number: int = 20000     # steps per round

    def quick(self) -> "Reduction":
        return replace(self, orders=(5, 14, 40), seeds=(1, 2, 3), duration=3.0, step_repeats=3, step_number=2000)

    def runs(self) -> list[dict]:
        return []

    def _metrics(self, controller) -> dict:
        """{sample: {metric: per-seed values}}."""
        return {a: {METRICS[ph][0]: np.array([loop_metric(controller, ph, s, self.duration, a) for s in self.seeds])
                    for ph in PHASES} for a in self.samples}

    def _order_row(self, full, r: int, reference: dict) -> dict:
        """One candidate order: its checks, poles and ratios to the full design."""
        from semiactive import balanced_truncation, synthesis  # build time: control, slycot

        reduced = balanced_truncation.reduce(full, r)
        row = {"order": r}
        try:
            facts = balanced_truncation.check(reduced, full)
        except balanced_truncation.ReductionError as e:
            return {**row, "stable": False, "error": str(e)}
        loop = np.abs(synthesis.closed_loop_poles(reduced, PlantParams(V=full.V))).max()
        row.update(stable=bool(loop < 1.0), max_abs_z=facts["max_abs_z"], loop_max_abs_z=float(loop),
                   fastest_pole_hz=facts["fastest_pole_hz"])
        if not row["stable"]:
            return row
        tol, devs, inside = self.tolerance / 100, [], []
        for sample, metrics in self._metrics(reduced).items():
            row[sample] = {}
            for key, values in metrics.items():
                rat = values / reference[sample][key]
                mean, lo, hi, _ = mean_ci(rat)
                row[sample][key] = {"mean": mean, "ci95": [lo, hi], "worst": float(rat[np.argmax(np.abs(rat - 1))])}
                devs.append(abs(mean - 1))
                inside.append(word_of(lo - 1, hi - 1, "within", tol) == HOLDS)     # the rule of verdicts
        row.update(max_abs_mean_dev=max(devs), mean_within=max(devs) <= tol, within=all(inside))
        return row

    def _design(self, design: str) -> dict:
        from semiactive import balanced_truncation

        full = DiscreteController.load(DESIGNS_DIR / f"{design}.npz")
        reference = self._metrics(full)
        rows = [self._order_row(full, r, reference) for r in self.orders if r < full.order]
        hsv = balanced_truncation.hankel_singular_values(full)
        out = {"full_order": full.order, "hsv": hsv.tolist(),
               "full": {a: {k: {"mean": float(v.mean()), "values": v.tolist()} for k, v in m.items()}
                        for a, m in reference.items()},
               "orders": rows, "chosen": _first_of_the_rest(rows, "within"),
               "chosen_by_mean": _first_of_the_rest(rows, "mean_within"),
               "smallest_within": next((row["order"] for row in rows if row.get("within")), None)}
        name = f"{design}_reduced"
        shipped = balanced_truncation.REDUCED.get(name)
        out["shipped"] = None if shipped is None else shipped.order
        order = out["chosen"] if out["chosen"] is not None else out["shipped"]
        if order is not None:
            reduced = balanced_truncation.reduce(full, order, name)
            out["reduced"] = balanced_truncation.check(reduced, full)
            cost = step_cost({"full": full, "reduced": reduced}, self.step_repeats, self.step_number)
            out["step_s"] = {**cost, "ratio": cost["reduced"] / cost["full"]}
        return out

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        results = {d: self._design(d) for d in self.designs}
        self._figure(results, out / "reduction_orders.png")
        return results, self._summary(results)

    def _figure(self, results: dict, path: Path) -> None:
        fig, axes = figure(1, len(results), (6.5 * len(results), 4.4))
        markers = iter("osD^v<>")
        for ax, (design, res) in zip(axes, results.items()):
            for sample in self.samples:
                for ph in PHASES:
                    key = METRICS[ph][0]
                    rows = [r for r in res["orders"] if sample in r]
                    x = np.array([r["order"] for r in rows], dtype=float)
                    m = np.array([r[sample][key]["mean"] for r in rows])
                    ci = np.array([r[sample][key]["ci95"] for r in rows]).reshape(-1, 2)
                    ax.errorbar(x + (0.2 if sample == self.samples[-1] else 0.0), 100 * (m - 1),
                                yerr=100 * np.abs(ci.T - m), fmt=next(markers, "o"), ms=3.5, capsize=2,
                                label=f"{key}, {ph} road, {sample} amplitudes")
            markers = iter("osD^v<>")
            ax.axhspan(-self.tolerance, self.tolerance, color="0.85", label=f"±{self.tolerance:g} %")
            if res["chosen"] is not None:
                ax.axvline(res["chosen"], color="tab:red", lw=0.8, label=f"chosen r = {res['chosen']}")
            ax.set_yscale("symlog", linthresh=self.tolerance)     # linear inside the band, log outside
            ax.set(xlabel="order r", ylabel="reduced / full − 1 [%]",
                   title=f"{design} (full order {res['full_order']}), mean and 95 % CI")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6)
        fig.savefig(path, dpi=110)

    def _summary(self, results: dict) -> str:
        lines = [f"Balanced truncation (SLICOT AB09MD) of the continuous controller, Tustin at {STEP * 1e3:g} ms; "
                 f"each order run in the monolithic loop on {len(self.seeds)} class-C roads per phase and sample "
                 "(seeds "
                 f"{self.seeds[0]}..{self.seeds[-1]}; samples: {', '.join(self.samples)} line amplitudes), "
                 f"{self.duration:g} s at {DEFAULT_SPEED:g} m/s, RMS after {T_SKIP:g} s. Ratio reduced / full per "
                 f"realisation: mean and 95 % CI (Student t). Within: every CI inside ±{self.tolerance:g} %; chosen: "
                 "the smallest stable order from which every larger order tried is within. "
                 "Figure `reduction_orders.png`."]
        cols = [f"{k} ({a})" for a in self.samples for k in ("Wk a_z", "Wd a_y")]
        for design, res in results.items():
            lines += ["", f"## {design} (full order {res['full_order']})", "",
                      "| order | " + " | ".join(f"{c} [95 % CI]" for c in cols) + " | max \\|mean ratio − 1\\| | "
                      "worst realisation | controller max \\|z\\| | loop max \\|z\\| | within |",
                      "|---|" + "---|" * (len(cols) + 5)]
            for r in res["orders"]:
                lines.append(self._row_text(r, len(cols)))
            lines += ["", f"Chosen order: {res['chosen']} (by the means alone: {res['chosen_by_mean']}; smallest "
                          f"within: {res['smallest_within']}); shipped "
                          f"(`semiactive.balanced_truncation.REDUCED`): {res['shipped']}"
                      + ("" if res["chosen"] == res["shipped"] else " — **differs: update REDUCED and the docs**")
                      + "."]
            if "step_s" in res:
                c = res["step_s"]
                lines.append(f"HinfRuntime.step: full {1e6 * c['full']:.2f} µs, reduced {1e6 * c['reduced']:.2f} µs "
                             f"(ratio {c['ratio']:.2f}; median of {self.step_repeats} rounds of {self.step_number}).")
            if "reduced" in res:
                z = res["reduced"]
                lines.append(f"Reduced design: max |z| {z['max_abs_z']:.6f}, max Re s {z['max_re_s']:.4g} 1/s, "
                             f"fastest pole {z['fastest_pole_hz']:.1f} Hz, {z['unstable']} unstable poles.")
        return "\n".join(lines)

    def _row_text(self, r: dict, n_cols: int) -> str:
        """One order's row of the summary table."""
        z, loop = r.get("max_abs_z", float("nan")), r.get("loop_max_abs_z", float("nan"))
        if not r["stable"]:
            return f"| {r['order']} |" + " – |" * (n_cols + 2) + f" {z:.6f} | {loop:.6f} (unstable) | no |"
        cells = [r[a][k] for a in self.samples for k in ("az_wk_rms", "ay_wd_rms")]
        worst = max((c["worst"] for c in cells), key=lambda v: abs(v - 1))
        return (f"| {r['order']} | " + " | ".join(f"{c['mean']:.4f} [{c['ci95'][0]:.4f}, {c['ci95'][1]:.4f}]"
                                                 for c in cells)
                + f" | {100 * r['max_abs_mean_dev']:.2f} % | {worst:.4f} | {z:.6f} | {loop:.6f} | "
                  f"{'**yes**' if r['within'] else 'no'} |")
