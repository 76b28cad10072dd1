"""The robustness study: the paper's claims on many road realisations and speeds, graded.

Every design of `semiactive.domain.DESIGNS` runs on both roads, on ``seeds`` ISO 8608
class C realisations with random line amplitudes (``road.amplitudes = "random"``: each
realisation has its own RMS, docs/model.md §12), at each of ``speeds``. At a speed other
than the design speed (16.7 m/s, the shipped designs) each H-infinity design also runs as
synthesised for that speed (`harness.studies.runs.synthesis_spec`: the paper's Sec. 3.1 /
Fig. 10 (b), the speed enters the design). At the design speed the lateral claim is also
run at equal K_w2 (both designs at 4000, and both at 6000), a few passive damping points
around the paper's (Fig. 8's optimum) run on the same realisations, and the shipped
designs run once more on the same seeds with fixed amplitudes (only the phases random,
as the other studies' runs) to set their one-seed numbers in context.

Each claim is a paired effect per realisation (the same road under both sides), in % of
the passive value (or of the paper's damping point), graded cell by cell (speeds, K_w2
pairs, damping points) by the rule of `harness.studies.verdicts`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import ClassVar

import numpy as np

from semiactive.designs import PAPER_DESIGNS as H_INF
from semiactive.designs import STYLES
from semiactive.domain import DEFAULT_SPEED, DESIGNS, MATRIX_DESIGNS, PHASES

from harness.definition.metrics import BY_KEY, T_SKIP
from harness.paths import DESIGNS_DIR
from harness.studies.about import About
from harness.studies.execute import Execution
from harness.studies.runs import cosim_spec, study_scenario, synthesis_spec
from harness.studies.store import OK, run_key
from harness.studies.study import figure, ran_scenario
from harness.studies.verdicts import HOLDS, MARGIN_PERCENT, REVERSED, RULE, cell, combine, grade, mean_ci, verdict_word

#: The metric each road is judged by (the other direction is round-off there).
MAIN = {"coordinate": "az_wk_rms", "antiphase": "ay_wd_rms"}
LABEL = {phase: BY_KEY[key].short for phase, key in MAIN.items()}


def _column(key: str, unit: str | None = None) -> tuple[str, str]:
    """(key, its short name from the catalogue with ``unit``, that of the catalogue if None)."""
    m = BY_KEY[key]
    unit = m.unit if unit is None else unit
    return key, f"{m.short} [{unit}]" if unit not in ("", "–") else m.short


#: The metrics of the tables, by road, with their labels (`harness.definition.metrics`), where
#: the runs return them (the road-holding ones of `harness.definition.metrics.road_holding`).
TABLE_METRICS = {
    "coordinate": (_column("az_wk_rms"), _column("tire_load_rms_front"), _column("tire_load_rms_rear"),
                   _column("tire_tension_fraction_any", "% of time")),
    "antiphase": (_column("ay_wd_rms"), _column("ay_meas_wd_rms"), _column("tire_load_rms_front"),
                  _column("tire_load_rms_rear"), _column("tire_tension_fraction_any", "% of time")),
}
#: Shares of time: shown in %, compared with passive by their difference (passive's is often 0).
FRACTIONS = ("tire_tension_fraction_any",)
#: The designs also run with fixed amplitudes: those of docs/results.md's one-seed comparison.
PHASE_ONLY = ("passive", *H_INF)
#: The paper's statements this study grades (ids as in docs/results.md's re-grading table).
CLAIMS = {
    "C1": "Coordinate road: “few difference” between the two controllers (graded on Wk a_z; the histories "
          "are not stored per run)",
    "C4": "Antiphase road: both controllers reduce the lateral acceleration, the one with the suspension "
          "model more (graded on Wd a_y; the PSD is not stored per run)",
    "C5": "Conclusion: the proposed controller reduces both vertical vibration and lateral motion, better "
          "than the controller without the suspension characteristic",
    "C4_shipped": "C4 with the 16.7 m/s designs driven at every speed (not re-designed for it)",
    "C5_shipped": "C5 with the 16.7 m/s designs driven at every speed (not re-designed for it)",
    "Fig14b": "Fig. 14 (b): the design with the suspension model reduces the lateral acceleration compared "
              "with the general design",
    "Fig10b": "Sec. 3.1 / Fig. 10 (b): the speed enters the design, i.e. a design made for the driven speed "
              "does better than the 16.7 m/s design driven at that speed",
    "Fig8": "Fig. 8: the minimum of Wk a_z (coordinate) + Wd a_y (antiphase) is at C_f = 2000, C_r = 1300 N s/m",
}


def shipped_designs() -> tuple[str, ...]:
    """The designs of `DESIGNS` the controller FMU carries: every design but a matrix
    design whose matrices are not shipped (fmu_src/designs/D.npz: one being added)."""
    return tuple(d for d in DESIGNS if d not in MATRIX_DESIGNS or (DESIGNS_DIR / f"{d}.npz").is_file())


@lru_cache(maxsize=None)
def _synthesis(design: str, K_w2: float, V: float) -> dict:
    """`synthesis_spec`, once per design (it hashes the model's source); not to be mutated."""
    return synthesis_spec(design, K_w2, V)


def _pct(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{x:+.2f}".replace("-", "−")


def _cell_text(label: str, c: dict) -> str:
    """"label: mean [low, high], holds in f % of n" of one graded cell."""
    if c["n"] == 0:
        return f"{label}: no run"
    mark = {HOLDS: " ✓", REVERSED: " ✗"}.get(verdict_word(c), "")     # not shown: no mark
    return (f"{label}: {_pct(c['mean'])} [{_pct(c['low'])}, {_pct(c['high'])}]{mark}, "
            f"{100 * c['fraction']:.0f} % of {c['n']}")


@dataclass(frozen=True)
class Robustness:
    """The paper's claims on ``seeds`` random-amplitude realisations at each of ``speeds``.

    A *variant* of an H-infinity design is None (the shipped design, made for
    ``design_speed`` at its own K_w2) or (K_w2, V): the design synthesised for speed V.
    """

    name: ClassVar[str] = "robustness"
    #: What ``study robustness --help`` says of it (`harness.studies.about`).
    about: ClassVar[About] = About(
        title="the paper's claims on many random roads and four speeds, graded by one rule",
        varies="the road realisation (random amplitudes, road seeds) and the speed, for every design; the "
               "H-infinity designs also synthesised for each speed and at equal K_w2, passive at damping "
               "points around the paper's; the paper's claims graded by one rule",
        outputs=("robustness_speeds.png",),
        quick_s=55.2, full="1728 runs of 8 s, 713 s on 2 workers, 12 min 20 s with the cluster's start and stop "
                           "(docs/results.md, 2026-12-15)")
    #: What it needs of a system (`harness.studies.study.NEEDS`): it runs the project's designs.
    system_need: ClassVar[str] = "controller"
    speeds: tuple[float, ...] = (10.0, 16.7, 25.0, 33.3)   # m/s
    seeds: tuple[int, ...] = tuple(range(1, 21))
    duration: float = 8.0        # s per run: the full study in 15 min on 2 workers of this shared machine
    #: Every design of DESIGNS the controller FMU carries, fixed when the study is made (it is
    #: one of the study's recorded parameters).
    designs: tuple[str, ...] = field(default_factory=shipped_designs)
    #: The designs its claims are graded on: ``--designs`` keeps them (`harness.studies.study.with_designs`).
    graded_designs: ClassVar[tuple[str, ...]] = PHASE_ONLY
    design_speed: float = DEFAULT_SPEED    # m/s: the shipped designs'
    equal_K_w2: tuple[float, ...] = (4000.0, 6000.0)
    #: Fig. 8: the paper's point and its neighbours at the damping study's spacing (250 N s/m),
    #: plus that study's seed-1 grid minimum (2250, 1000).
    paper_damping: tuple[float, float] = (2000.0, 1300.0)
    damping_points: tuple[tuple[float, float], ...] = ((1750.0, 1300.0), (2250.0, 1300.0), (2000.0, 1050.0),
                                                       (2000.0, 1550.0), (2250.0, 1000.0))
    #: % of the reference: the margin of every verdict (`harness.studies.verdicts`): "equal" within it
    tolerance: float = MARGIN_PERCENT

    def quick(self) -> "Robustness":
        return replace(self, speeds=(16.7, 33.3), seeds=(1, 2, 3), duration=4.0, equal_K_w2=(4000.0,),
                       damping_points=((2250.0, 1000.0),))

    @property
    def chosen(self) -> dict[str, float]:
        """The shipped designs' K_w2 (`semiactive.synthesis.DESIGNS`; client side only)."""
        from semiactive.synthesis import DESIGNS as SHIPPED  # control and slycot: never in a cosim task

        return {d: SHIPPED[d].K_w2 for d in H_INF}

    def spec(self, design: str, phase: str, seed: int, speed: float, variant=None, amplitudes: str = "random",
             damping=None) -> dict:
        """One co-simulation: ``design`` (its ``variant``) on road ``phase`` of ``seed`` at ``speed``."""
        plant = {} if damping is None else {"C_f": float(damping[0]), "C_r": float(damping[1])}
        data = study_scenario(phase, self.duration, design=design, speed=speed, seed=seed, amplitudes=amplitudes,
                              **plant)
        return cosim_spec(data, None if variant is None else _synthesis(design, *variant))

    def _variants(self) -> list[tuple[str, str, tuple | None]]:
        """(label, design, variant) of every H-infinity controller besides the shipped ones:
        the speed designs, then the equal-K_w2 designs (antiphase road only)."""
        out = [(f"{d}@{v:g}", d, (self.chosen[d], v)) for v in self.speeds if v != self.design_speed for d in H_INF]
        out += [(f"{d} K_w2={k:g}", d, (k, self.design_speed)) for k in self.equal_K_w2 for d in H_INF
                if k != self.chosen[d]]
        return out

    def runs(self) -> list[dict]:
        s, v0 = self.seeds, self.design_speed
        specs = [self.spec(d, ph, n, v) for v in self.speeds for ph in PHASES for d in self.designs for n in s]
        specs += [self.spec(d, ph, n, v0, amplitudes="fixed") for ph in PHASES for d in PHASE_ONLY for n in s]
        for label, d, variant in self._variants():
            phases = PHASES if "@" in label else ("antiphase",)
            specs += [self.spec(d, ph, n, variant[1], variant) for ph in phases for n in s]
        specs += [self.spec("passive", ph, n, v0, damping=p) for p in self.damping_points for ph in PHASES for n in s]
        return list({run_key(spec): spec for spec in specs}.values())

    # -- Values per realisation --------------------------------------------------------

    def values(self, runs: Execution, key: str, phase: str, speed: float, design: str = "passive", variant=None,
               amplitudes: str = "random", damping=None) -> np.ndarray:
        """``key`` of each seed's run, NaN where the run failed or has no such (finite) value."""
        out = []
        for n in self.seeds:
            rec = runs.get(self.spec(design, phase, n, speed, variant, amplitudes, damping))
            v = rec["result"].get(key) if rec["status"] == OK else None
            out.append(math.nan if v is None else float(v))
        return np.array(out)

    def _main(self, runs, phase, speed, design="passive", variant=None, amplitudes="random") -> np.ndarray:
        return self.values(runs, MAIN[phase], phase, speed, design, variant, amplitudes)

    def _speed_design(self, design: str, speed: float):
        """The variant made for ``speed``: the shipped design at the design speed."""
        return None if speed == self.design_speed else (self.chosen[design], speed)

    # -- Claims ------------------------------------------------------------------------

    def _comfort_claims(self, runs, speeds, amplitudes: str, own: bool = True) -> dict:
        """C1, C4 and C5 per speed cell, each H-infinity design the one made for that speed
        (not ``own``: the shipped one at every speed): {claim: {part: (cells, sense)}},
        effects in % of passive."""
        lower, apart = {}, {}      # {(phase, design): cells}, {phase: cells}
        for phase in PHASES:
            x = {v: {d: self._main(runs, phase, v, d, self._speed_design(d, v) if own else None, amplitudes)
                     for d in H_INF} for v in speeds}
            ref = {v: self._main(runs, phase, v, amplitudes=amplitudes) for v in speeds}
            for d in H_INF:
                lower[phase, d] = {f"{v:g} m/s": 100 * (x[v][d] / ref[v] - 1) for v in speeds}
            apart[phase] = {f"{v:g} m/s": 100 * (x[v]["hinf_susp"] - x[v]["hinf_nosusp"]) / ref[v] for v in speeds}
        name = {(ph, d): f"{ph}: {d} / passive − 1 ({LABEL[ph]}, %)" for ph in PHASES for d in H_INF}
        diff = {ph: f"{ph}: (hinf_susp − hinf_nosusp) / passive ({LABEL[ph]}, %)" for ph in PHASES}
        return {"C1": {diff["coordinate"] + f" within ±{self.tolerance:g} %":
                       (apart["coordinate"], "within")},
                "C4": {**{name["antiphase", d]: (lower["antiphase", d], "below") for d in H_INF},
                       diff["antiphase"]: (apart["antiphase"], "below")},
                "C5": {k: part for ph in PHASES for k, part in (
                    (name[ph, "hinf_susp"], (lower[ph, "hinf_susp"], "below")),
                    (diff[ph], (apart[ph], "below")))}}

    def _fig14b(self, runs) -> dict:
        v0, ref = self.design_speed, self._main(runs, "antiphase", self.design_speed)

        def wd(d, k):
            return self._main(runs, "antiphase", v0, d, None if k == self.chosen[d] else (k, v0))

        pairs = {f"chosen ({self.chosen['hinf_susp']:g} vs {self.chosen['hinf_nosusp']:g})":
                 (self.chosen["hinf_susp"], self.chosen["hinf_nosusp"])}
        pairs.update({f"equal K_w2 = {k:g}": (k, k) for k in self.equal_K_w2})
        cells = {label: 100 * (wd("hinf_susp", ks) - wd("hinf_nosusp", kg)) / ref for label, (ks, kg) in pairs.items()}
        return {"hinf_susp − hinf_nosusp (Wd a_y, % of passive), 16.7 m/s": (cells, "below")}

    def _fig10b(self, runs) -> dict:
        parts = {}
        for phase in PHASES:
            for d in H_INF:
                cells = {}
                for v in self.speeds:
                    if v == self.design_speed:
                        continue
                    own = self._main(runs, phase, v, d, (self.chosen[d], v))
                    cells[f"{v:g} m/s"] = 100 * (own - self._main(runs, phase, v, d)) / self._main(runs, phase, v)
                label = f"{phase}: {d} made for V − made for {self.design_speed:g} ({MAIN[phase]}, % of passive)"
                parts[label] = (cells, "below")
        return parts

    def _fig8(self, runs) -> dict:
        v0 = self.design_speed

        def total(point):
            point = None if point == self.paper_damping else point
            return sum(self.values(runs, MAIN[ph], ph, v0, damping=point) for ph in PHASES)

        paper = total(self.paper_damping)
        cells = {f"({cf:g}, {cr:g})": 100 * (total((cf, cr)) / paper - 1) for cf, cr in self.damping_points}
        return {"sum at the point − at (2000, 1300), % of the latter": (cells, "above")}

    def claims(self, runs: Execution, amplitudes: str = "random") -> dict:
        """{claim id: {claim, verdict, parts: {part: `harness.studies.verdicts.grade`}}}; with fixed amplitudes
        C1, C4 and C5 at the design speed only."""
        speeds = self.speeds if amplitudes == "random" else (self.design_speed,)
        groups = self._comfort_claims(runs, speeds, amplitudes)
        if amplitudes == "random":
            fixed = self._comfort_claims(runs, speeds, amplitudes, own=False)
            groups.update(C4_shipped=fixed["C4"], C5_shipped=fixed["C5"], Fig14b=self._fig14b(runs),
                          Fig10b=self._fig10b(runs) if len(self.speeds) > 1 else {}, Fig8=self._fig8(runs))
        out = {}
        for cid, parts in groups.items():
            graded = {k: grade(cells, sense, self.tolerance) for k, (cells, sense) in parts.items()}
            out[cid] = {"claim": CLAIMS[cid], "verdict": combine(g["verdict"] for g in graded.values()),
                        "parts": graded}
        return out

    # -- Tables ------------------------------------------------------------------------

    def _controllers(self, phase: str, speed: float):
        """(label, design, variant) of every controller run on ``phase`` at ``speed``."""
        rows = [(d, d, None) for d in self.designs]
        rows += [(label, d, var) for label, d, var in self._variants()
                 if var[1] == speed and ("@" in label or phase == "antiphase")]
        return rows

    def tables(self, runs: Execution, amplitudes: str = "random") -> dict:
        """{phase: {speed: {controller: {metric: {mean, low, high, n, vs_passive}}}}}:
        ``vs_passive`` the paired change 100 (x / passive − 1) (of a share of `FRACTIONS`: the
        difference 100 (x − passive), in points), its `harness.studies.verdicts.cell` and the share of
        realisations below passive. Metrics the runs do not return are left out."""
        speeds = self.speeds if amplitudes == "random" else (self.design_speed,)
        out = {}
        for phase in PHASES:
            for v in speeds:
                rows = {}
                controllers = (self._controllers(phase, v) if amplitudes == "random" else
                               [(d, d, None) for d in PHASE_ONLY])
                for label, d, var in controllers:
                    row = {}
                    for key, _ in TABLE_METRICS[phase]:
                        x = self.values(runs, key, phase, v, d, var, amplitudes)
                        if not np.isfinite(x).any():
                            continue
                        m, lo, hi, n = mean_ci(x)
                        row[key] = {"mean": m, "low": lo, "high": hi, "n": n}
                        if d != "passive" or var is not None:
                            p = self.values(runs, key, phase, v, amplitudes=amplitudes)
                            change = 100 * (x - p) if key in FRACTIONS else 100 * (x / p - 1)
                            row[key]["vs_passive"] = cell(change, "below", self.tolerance)
                    rows[label] = row
                out.setdefault(phase, {})[f"{v:g}"] = rows
        return out

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        results = {"seeds": list(self.seeds), "speeds": list(self.speeds), "duration_s": self.duration,
                   "rule": RULE,
                   "claims": self.claims(runs), "phase_only": self.claims(runs, "fixed"),
                   "tables": self.tables(runs), "phase_only_tables": self.tables(runs, "fixed")}
        self._figure(results["tables"], out)
        return results, "\n".join(self._summary(results, ran_scenario(runs, self.runs())["road"]["class"]))

    def _figure(self, tables: dict, out: Path) -> None:
        """``robustness_speeds.png``: each controller's paired change against passive (mean and
        95 % interval) over the speeds; dashed: the H-infinity designs made for the driven speed,
        dotted: the reduced designs (each in its design's colour)."""
        fig, axes = figure(1, 2, (11, 4.4))
        v = np.array(self.speeds)
        lines = [(d, d, ":" if d.endswith("_reduced") else "-") for d in self.designs if d != "passive"]
        lines += [(f"{d} made for V", d, "--") for d in H_INF]
        for ax, phase in zip(axes, PHASES):
            for label, d, style in lines:
                name = [d if style != "--" or x == self.design_speed else f"{d}@{x:g}" for x in self.speeds]
                m = [tables[phase][f"{x:g}"].get(n, {}).get(MAIN[phase], {}).get("vs_passive") for x, n in
                     zip(self.speeds, name)]
                y = np.array([c["mean"] if c else math.nan for c in m])
                e = np.array([c["high"] - c["mean"] if c else math.nan for c in m])
                ax.errorbar(v, y, yerr=e, fmt="o" + style, ms=3, lw=1.6 if d in H_INF else 0.8, capsize=2,
                            color=STYLES.get(d.removesuffix("_reduced"), {}).get("color"), label=label)
            ax.axhline(0.0, color="0.4", lw=0.6)
            ax.set(xlabel="speed [m/s]", ylabel=f"{LABEL[phase]}: change against passive [%]",
                   title=f"{phase} road, {len(self.seeds)} realisations, mean and 95 % CI")
            ax.grid(True, lw=0.3)
        axes[0].legend(fontsize=7)
        fig.savefig(out / "robustness_speeds.png", dpi=110)

    # -- Summary -----------------------------------------------------------------------

    @staticmethod
    def _claims_table(claims: dict) -> list[str]:
        lines = ["| claim | part (effect per realisation) | cells: mean [95 % CI], ✓ holds / ✗ opposite, "
                 "share of realisations where it holds | part verdict | verdict |", "|---|---|---|---|---|"]
        for cid, c in claims.items():
            for i, (part, g) in enumerate(c["parts"].items()):
                cells = "; ".join(_cell_text(label, s) for label, s in g["cells"].items())
                m = f"{g['margin']:g}"
                sense = {"below": f"< −{m}", "above": f"> +{m}", "within": ""}[g["sense"]]
                lines.append(f"| {cid if i == 0 else ''} | {part} {sense} | {cells} | {g['verdict']} | "
                             f"{'**' + c['verdict'] + '**' if i == 0 else ''} |")
        return lines

    def _table_lines(self, tables: dict) -> list[str]:
        lines = []
        for phase, by_speed in tables.items():
            labels = [label for key, label in TABLE_METRICS[phase]
                      if any(key in row for rows in by_speed.values() for row in rows.values())]
            keys = [key for key, label in TABLE_METRICS[phase] if label in labels]
            lines += [f"#### {phase} road", "", "| V [m/s] | controller | " + " | ".join(labels) + " |",
                      "|---|---|" + "---|" * len(labels)]
            for v, rows in by_speed.items():
                for name, row in rows.items():
                    cells = []
                    for key in keys:
                        m = row.get(key)
                        if m is None:
                            cells.append("–")
                            continue
                        k = 100 if key in FRACTIONS else 1
                        text = f"{k * m['mean']:.4g}" + (f" ± {k * (m['high'] - m['mean']):.2g}" if m["n"] > 1 else "")
                        if "vs_passive" in m:
                            text += f" ({_pct(m['vs_passive']['mean'])}{' pt' if k == 100 else ' %'})"
                        cells.append(text)
                    lines.append(f"| {v} | {name} | " + " | ".join(cells) + " |")
            lines.append("")
        return lines

    def _summary(self, results: dict, road_class: str = "C") -> list[str]:
        n = len(self.seeds)
        lines = [f"{n} ISO 8608 class {road_class} realisations per cell (seeds {self.seeds[0]}…{self.seeds[-1]}), "
                 f"random line amplitudes, {self.duration:g} s per run, RMS after {T_SKIP:g} s; speeds "
                 f"{', '.join(f'{v:g}' for v in self.speeds)} m/s. Designs: {', '.join(self.designs)}; "
                 f"`D@V`: design D synthesised for V m/s at its own K_w2 (without: the shipped {self.design_speed:g} "
                 "m/s design); `D K_w2=K`: synthesised at K for the design speed. Effects are paired (the same "
                 "road for both sides), in % of passive on that road (Fig. 8: of the paper's damping point). "
                 "Interval: Student t over the realisations. Figure: `robustness_speeds.png`.", "",
                 "Verdict rule (harness/studies/verdicts.py): " + results["rule"], "",
                 "### Claims, random amplitudes", "", *self._claims_table(results["claims"]), "",
                 f"### Claims, fixed amplitudes (phases only random), {self.design_speed:g} m/s", "",
                 *self._claims_table(results["phase_only"]), "",
                 "### Metrics: mean ± 95 % half-width (change against passive, paired mean)", "",
                 *self._table_lines(results["tables"]),
                 f"### Metrics with fixed amplitudes, {self.design_speed:g} m/s", "",
                 *self._table_lines(results["phase_only_tables"])]
        return lines
