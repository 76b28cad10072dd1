"""The paper's comparison (Sec. 4.2, Figs. 16-18): three designs on two roads.

Runs passive ("non control"), hinf_susp and hinf_nosusp on the coordinate and the
antiphase road of ``scenarios/paper_*.toml`` and writes the figures, ``metrics.md`` and
``metrics.json``, each atomically and ``metrics.json`` last.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

from matplotlib.figure import Figure      # no pyplot: PNGs through Agg, no display needed
from scipy.signal import welch

from harness import runner
from harness.paths import SCENARIOS_DIR
from harness.engine.results import T_SKIP, NonFiniteError, finite_metrics
from harness.definition.scenario import Scenario
from semiactive.domain import DESIGNS
from harness.engine.files import atomic_file, output_dir, write_atomic

log = logging.getLogger(__name__)
ROADS = ("coordinate", "antiphase")
LABELS = {"passive": "passive (non control)", "hinf_susp": "H∞ with susp. model",
          "hinf_nosusp": "H∞ without susp. model"}
#: Welch segment: 4096 samples at 1 ms = 4.1 s, 0.24 Hz resolution.
NPERSEG = 4096
TABLE_KEYS = ("az_wk_rms", "ay_wd_rms", "az_rms", "ay_rms", "steps", "wall_time_s")


def available_designs(fmu_dir) -> tuple[str, ...]:
    """The designs that can run: all three with the controller FMU, else passive only."""
    if (Path(fmu_dir) / runner.CONTROLLER_FMU).is_file():
        return DESIGNS
    log.warning("%s not in %s: comparing the passive design only", runner.CONTROLLER_FMU, fmu_dir)
    return ("passive",)


def run_all(fmu_dir, duration: float, seed: int, progress: bool = False) -> dict:
    """{road: {design: Result}} for the paper's scenarios, every available design."""
    designs, results = available_designs(fmu_dir), {}
    for road in ROADS:
        base = Scenario.load(SCENARIOS_DIR / f"paper_{road}.toml")
        for design in designs:
            scenario = base.with_overrides({"design": design, "duration": duration, "road.seed": seed})
            log.info("running %s on the %s road", design, road)
            results.setdefault(road, {})[design] = runner.run(scenario, fmu_dir, progress)
    return results


def _time_histories(results, path: Path) -> None:
    """Paper Fig. 16: a_z on the coordinate road, a_y on the antiphase road."""
    fig = Figure(figsize=(9, 6), layout="tight")
    axes = fig.subplots(2, 1, sharex=True)
    for ax, road, name, label in ((axes[0], "coordinate", "plant.a_z", "vertical a_z"),
                                  (axes[1], "antiphase", "plant.a_y", "lateral a_y")):
        for design, r in results[road].items():
            ax.plot(r.time, r[name], lw=0.7, label=LABELS[design])
        ax.set(ylabel=f"{label} [m/s²]", title=f"{road} road")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("time [s]")
    _save(fig, path)


def _lissajous(results, path: Path) -> None:
    """Paper Fig. 17: front-left damper force F_d1 against stroke velocity v_s1."""
    fig = Figure(figsize=(10, 4.5), layout="tight")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, road in zip(axes, ROADS):
        for design, r in results[road].items():
            keep = r.time >= T_SKIP
            ax.plot(r["plant.v_s1"][keep], r["plant.F_d1"][keep], lw=0.4, label=LABELS[design])
        ax.set(xlabel="front suspension velocity v_s1 [m/s]", title=f"{road} road")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("damper force F_d1 [N]")
    axes[0].legend(fontsize=8)
    _save(fig, path)


def _psd(results, path: Path) -> None:
    """Paper Fig. 18: Welch PSDs of a_z (coordinate road) and a_y (antiphase road)."""
    fig = Figure(figsize=(10, 4.5), layout="tight")
    axes = fig.subplots(1, 2)
    for ax, road, name, label in ((axes[0], "coordinate", "plant.a_z", "a_z"),
                                  (axes[1], "antiphase", "plant.a_y", "a_y")):
        for design, r in results[road].items():
            x = r[name][r.time >= T_SKIP]
            f, p = welch(x, fs=1.0 / r.step, nperseg=min(NPERSEG, x.size))
            band = (f >= 0.5) & (f <= 50.0)
            ax.loglog(f[band], p[band], lw=0.9, label=LABELS[design])
        ax.set(xlabel="frequency [Hz]", ylabel=f"PSD of {label} [(m/s²)²/Hz]", title=f"{road} road")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    _save(fig, path)


def _save(fig: Figure, path: Path) -> None:
    """The figure as a PNG, written atomically."""
    with atomic_file(path, "wb") as f:
        fig.savefig(f, format="png", dpi=120)


def _checked(results) -> dict:
    """{road: {design: metrics}}, all finite.

    Raises
    ------
    NonFiniteError
        Naming the road and design of every run with a non-finite signal or metric.
    """
    table, problems = {}, []
    for road, by_design in results.items():
        for design, r in by_design.items():
            try:
                table.setdefault(road, {})[design] = finite_metrics(r)
            except NonFiniteError as e:
                problems += [f"{design} on the {road} road: {p}" for p in e.problems]
    if problems:
        raise NonFiniteError(problems)
    return table


def _table(table: dict) -> str:
    lines = ["| road | design | " + " | ".join(TABLE_KEYS) + " |",
             "|---|---|" + "---:|" * len(TABLE_KEYS)]
    for road, by_design in table.items():
        for design, m in by_design.items():
            cells = [f"{m[k]:.4g}" if isinstance(m[k], float) else str(m[k]) for k in TABLE_KEYS]
            lines.append(f"| {road} | {design} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def compare(out_dir, fmu_dir, duration: float = 20.0, seed: int = 1, progress: bool = False) -> dict:
    """Run the comparison and write ``time_histories.png`` (Fig. 16), ``lissajous.png``
    (Fig. 17), ``psd.png`` (Fig. 18), ``metrics.md`` and ``metrics.json`` into ``out_dir``.

    Every file is written atomically; ``metrics.json`` is removed before the others are
    replaced and written last, so it always belongs to the figures and table beside it.

    Returns
    -------
    dict
        {road: {design: metrics}}.
    """
    out = output_dir(out_dir)           # a wrong directory fails before the runs
    results = run_all(fmu_dir, duration, seed, progress=progress)
    table = _checked(results)
    # metrics.json goes first and comes back last: while it exists, the files beside it are its run's.
    (out / "metrics.json").unlink(missing_ok=True)
    _time_histories(results, out / "time_histories.png")
    _lissajous(results, out / "lissajous.png")
    _psd(results, out / "psd.png")
    write_atomic(out / "metrics.md",
                 f"# Paper Sec. 4.2: designs on both roads ({duration:g} s, seed {seed})\n\n"
                 f"ISO 2631-1 weighted (Wk vertical, Wd lateral) and plain RMS of the CoG accelerations "
                 f"after the first {T_SKIP:g} s [m/s²].\n\n" + _table(table))
    write_atomic(out / "metrics.json", json.dumps(table, indent=2, allow_nan=False) + "\n")
    return table

