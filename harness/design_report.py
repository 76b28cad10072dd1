# long: one module holds the comparison's runs, figures, both tables, the claims they answer and
# what a system offers and what ran; the claims (about 150 lines) and that part (about 150) are the
# parts to move out when it grows further.
"""The paper's comparison (Sec. 4.2, Figs. 16-18): the designs on two roads.

Runs passive ("non control"), hinf_susp and hinf_nosusp, and the simple laws skyhook and
sh_add they are set against (not in the paper), on the coordinate and the antiphase road
of ``scenarios/paper_*.toml`` and writes the figures, ``metrics.md`` and ``metrics.json``,
each atomically and ``metrics.json`` last. On the user's system (``system``) the components
of theirs that command the dampers run as a design (`commanders`); ``designs`` chooses the
designs. Off the paper's scenario (`what_ran`) the outputs name the keys that differ, say
"drawn as paper Fig. N" and grade no claim. `system_problem` is what a system lacks for a
study (`harness.studies.study.NEEDS`).

Figures, named by the paper's figure numbers (its captions: Fig. 16 "Time history",
Fig. 17 "Lissajous figure (Suspension velocity and damping force)", Fig. 18 "PSD values"):

- ``fig16_time_histories.png``: a_z on the coordinate road, a_y on the antiphase road,
  in the 2 s window `WINDOW` after the road's fade-in and the filters' start-up;
  ``fig16_time_histories_full.png``: the same over the whole run.
- ``fig17_lissajous.png``: front-left damper force F_d1 against stroke velocity v_s1, both
  roads, in the same window.
- ``fig18_psd.png``: PSDs of a_z (coordinate road) and a_y (antiphase road), a
  two-resolution estimate (`psd_parameters`).
"""
from __future__ import annotations

import io
import json
import logging
import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure  # no pyplot: PNGs through Agg, no display needed
from scipy.signal import welch

from semiactive.designs import LABELS, PAPER_DESIGNS, STYLES
from semiactive.domain import DESIGNS, LAW_DESIGNS

from harness import runner
from harness.definition import metrics as catalogue
from harness.definition.config import ConfigError
from harness.definition.metrics import T_SKIP, finite_metrics, tension_warning, tires_in_tension
from harness.definition.scenario import Scenario
from harness.engine.files import atomic_file, output_dir, write_atomic
from harness.engine.results import NonFiniteError
from harness.paths import SCENARIOS_DIR
from harness.structure import scenario_file

log = logging.getLogger(__name__)
ROADS = ("coordinate", "antiphase")
#: The designs the figures draw, those with a line style in the catalogue (`semiactive.designs`):
#: not the reduced-order ones, which lie within 1 % of their full designs (docs/controller.md)
#: and would hide them; metrics.md has their rows.
PLOTTED = tuple(STYLES)
#: The figures by paper figure number.
FIGURES = {16: "fig16_time_histories.png", 17: "fig17_lissajous.png", 18: "fig18_psd.png"}
FIG16_FULL = "fig16_time_histories_full.png"
#: The time window of Figs. 16 and 17 [s]: 2 s after the first T_SKIP s (road fade-in, filter start-up).
WINDOW = (T_SKIP, T_SKIP + 2.0)

#: PSD (Fig. 18), two resolutions joined at PSD_SPLIT_HZ. Below it: Hann segments of
#: PSD_LOW_SEGMENT_S (or the whole record if shorter), zero-padded to a grid of
#: PSD_LOW_BIN_HZ; above it: Welch with NPERSEG-sample segments (0.24 Hz at 1 ms), 50 % overlap.
PSD_SPLIT_HZ = 2.0
PSD_LOW_BIN_HZ = 0.05
PSD_LOW_SEGMENT_S = 1.0 / PSD_LOW_BIN_HZ
NPERSEG = 4096
PSD_BAND_HZ = (0.2, 50.0)

#: The metrics table: key, label with unit, direction (`harness.definition.metrics`, table "ride").
METRICS = tuple((m.key, m.label, m.direction) for m in catalogue.table("ride"))
#: ... its run facts: key, label.
RUN_FACTS = tuple((m.key, m.label) for m in catalogue.table("facts"))
#: The road-holding table (docs/model.md §11): key, label with unit, direction (None: both
#: roads excite it); then the shares of time in tension, without a change against passive (often 0).
ROAD_HOLDING = tuple((m.key, m.label, m.direction) for m in catalogue.table("road holding"))
TENSION = tuple((m.key, m.label) for m in catalogue.table("tension"))
#: The direction a road does not excite: its CoG acceleration cancels by symmetry.
SYMMETRY_ZERO = {"coordinate": "lateral", "antiphase": "vertical"}
#: ... and is shown as zero when below this fraction of the same metric on the other road.
SYMMETRY_TOL = 1e-9
ZERO_CELL = "0 (by symmetry)"
#: Two controllers' RMS values are "equal" within this share of the passive value [%]: this
#: project's choice (the paper gives no tolerance), and the margin of every study verdict
#: (`harness.studies.verdicts.MARGIN_PERCENT`).
SAME_TOL_PERCENT = 1.0
#: Two controllers' histories "differ" (paper Sec. 4.2) when the RMS of their difference
#: exceeds this share of the passive design's RMS [%]; below it there is "few difference".
#: This project's choice: the paper says "few difference" / "differences" without a size.
HISTORY_TOL_PERCENT = 5.0
#: A PSD counts as reduced where its band mean is below this share of passive's (−1.5 dB);
#: closer to passive it is "about equal". This project's choice: the paper reads its Fig. 18 by eye.
REDUCED_RATIO = 0.7
#: What the claims table says of its verdicts: each is one road realisation, with no interval.
ONE_REALISATION = ("one realisation, no interval: not graded by the rule of `harness.studies.verdicts` "
                   "(the robustness study grades C1, C4, C5 over 20)")
#: PSD bands of the claims [Hz] (docs/results.md).
BODY_BAND = (1.0, 1.5)       # body's vertical resonance
HEAD_BAND = (4.0, 8.0)       # head's vertical resonance
WD_BAND = (0.5, 2.0)         # the Wd plateau, where the lateral sensitivity is high


# -- What a system has, and what ran ------------------------------------------------------

#: The plant inputs a design commands: the dampers' damping commands.
COMMANDS = tuple(f"plant.c_cmd{i}" for i in range(1, 5))
#: The project's controller component: the one that runs the designs of `DESIGNS`.
CONTROLLER = "controller"
#: The line style of a design of the user's own (a component of their system), not in the catalogue.
OWN_STYLE = {"color": "tab:purple", "linestyle": "-", "lw": 1.3}
#: The keys of a run that say how long and on which realisation it ran, not what: stated in every
#: heading, not counted as differing from the paper's scenario (the paper gives no seed).
NOT_SCENARIO = ("description", "record", "duration", "road.seed")


def commanders(scenario: Scenario) -> tuple[str, ...]:
    """The components of ``scenario``'s system whose outputs command the dampers
    (`COMMANDS`), in coupling order; none: the commands hold their start value (passive)."""
    system = scenario.loaded_system
    fed = {c.source.split(".", 1)[0] for c in system.connections if c.destination in COMMANDS}
    return tuple(name for name in system.names if name in fed)


def system_problem(scenario: Scenario, need: str) -> str | None:
    """What ``scenario``'s system lacks for ``need`` (None: nothing): "road and plant" (a
    component ``road`` and a component ``plant``), "passive" (those, and nothing commanding the
    dampers but the project's controller, whose passive design holds them at C_f, C_r) or
    "controller" (those, and the dampers commanded by the project's controller alone)."""
    names, own = scenario.loaded_system.names, [c for c in commanders(scenario) if c != CONTROLLER]
    missing = [n for n in ("road", "plant") if n not in names]
    if missing:
        return f"it has no component {' and no '.join(map(repr, missing))} (its components: {', '.join(names)})"
    if need == "passive" and own:
        return (f"its component {', '.join(own)} commands the dampers ({COMMANDS[0]}..4): the runs would be "
                "that controller's, not the passive damping C_f, C_r the study varies")
    if need == "controller" and (own or CONTROLLER not in names):
        return (f"the dampers are commanded by {', '.join(own) or 'nothing'}, not by the project's component "
                f"{CONTROLLER!r} (HinfController.fmu) that runs the study's designs")
    return None


def own_name(component: str) -> str:
    """The design key of a component of the user's that commands the dampers: its name, or
    "NAME_own" where it is also a design of the project (a file name too: `write_inputs`)."""
    return f"{component}_own" if component in DESIGNS else component


def _leaves(data: dict, prefix: str = ""):
    """(dotted key, value) of every non-table value of a scenario's data."""
    for key, value in data.items():
        yield from _leaves(value, f"{prefix}{key}.") if isinstance(value, dict) else ((prefix + key, value),)


def differences(ran: Scenario, paper: Scenario) -> dict:
    """{dotted key: (value that ran, the paper's)} of every key of ``ran`` that differs from
    ``paper`` (the same design on the paper's scenario), but `NOT_SCENARIO`."""
    def flat(s: Scenario) -> dict:      # the plant by all its parameters: a default is no difference
        data = {k: v for k, v in s.resolved().items() if k != "plant"}
        return {**dict(_leaves(data)), **{f"plant.{k}": v for k, v in s.plant_params().flat().items() if k != "V"}}

    a, b = flat(ran), flat(paper)
    return {k: (a.get(k), b.get(k)) for k in sorted(set(a) | set(b))
            if a.get(k) != b.get(k) and not any(k == n or k.startswith(n + ".") for n in NOT_SCENARIO)}


def available_designs(fmu_dir) -> tuple[str, ...]:
    """The designs that can run: all of `DESIGNS` with the controller FMU, else passive only."""
    if (Path(fmu_dir) / runner.CONTROLLER_FMU).is_file():
        return DESIGNS
    log.warning("%s not in %s: comparing the passive design only", runner.CONTROLLER_FMU, fmu_dir)
    return ("passive",)


#: The scenario keys compare sets on each run itself: refused in its overrides.
SETS = ("design", "road.phase")
#: The signals the figures and claims read besides the metrics' (recorded if a scenario
#: does not record everything).
FIGURE_SIGNALS = ("plant.a_z", "plant.a_y", "plant.v_s1", "plant.F_d1")
#: The folder of an output directory with the scenarios compare ran, one file per run.
INPUTS_DIR = "scenarios"


def _paper(road: str) -> Scenario:
    return Scenario.load(SCENARIOS_DIR / f"paper_{road}.toml", scenario_file)


def _unknown_design(name: str, own: tuple, system) -> ConfigError:
    return ConfigError("--designs", name, "no such design",
                       f"the project's designs {', '.join(DESIGNS)}"
                       + (f" or a component of {system} that commands the dampers: {', '.join(own)}" if own else ""))


def _recorded(s: Scenario) -> Scenario:
    if s.record != "all" and not set(FIGURE_SIGNALS) <= set(s.record):
        s = s.with_overrides({"record.variables": list(dict.fromkeys((*s.record, *FIGURE_SIGNALS)))})
    return s


def scenarios(fmu_dir, duration: float | None = 20.0, seed: int | None = 1, scenario=None,
              overrides: dict | None = None, designs=None, system=None) -> dict:
    """{road: {design: Scenario}}: the runs of the comparison, each design on both roads,
    from the paper's scenarios (``scenarios/paper_{road}.toml``) or, with ``scenario`` (a
    file), from that one with its ``road.phase`` set per road. ``overrides`` (dotted keys, as
    ``run --set``) apply to every run, then ``duration`` and the road seed where not None.

    ``system`` (a system as the scenario key ``system`` takes it; default: the scenario's)
    is the system of the runs. The components of it that command the dampers (`commanders`),
    but the project's ``controller``, are one design of the user's, keyed `own_name`. The
    project's designs run in it where it can run them (it has the project's controller, or
    nothing commands its dampers: passive), else in the paper's scenario's system with the
    same keys. ``designs`` (names: the project's, or a component of the user's, which comes
    first where the names are the same) chooses among them; default: every design available
    (`available_designs`) and the user's.

    Raises
    ------
    ConfigError
        If ``overrides`` sets a key of `SETS` (compare sets it itself), ``designs`` names no
        design, or a value is not allowed.
    """
    overrides = dict(overrides or {})
    for key in overrides:
        if key in SETS:
            raise ConfigError("command line", key, "compare sets it itself: every design runs on both roads",
                              f"any scenario key but {', '.join(SETS)}")
    if system is not None:
        overrides["system"] = str(system)
    fixed = {**({} if duration is None else {"duration": duration}), **({} if seed is None else {"road.seed": seed})}
    runs, available = {}, available_designs(fmu_dir)
    for road in ROADS:
        base = Scenario.load(scenario, scenario_file) if scenario is not None else _paper(road)
        phase = {"road.phase": road} if scenario is not None else {}
        mine = base.with_overrides({**overrides, **phase, "design": "passive", **fixed})
        by_commander = commanders(mine)
        own = tuple(c for c in by_commander if c != CONTROLLER)
        runnable = available if CONTROLLER in mine.names else () if own else ("passive",)
        keys = {own_name(c): c for c in own}
        chosen = tuple(designs) if designs else (*available, *keys)
        for name in chosen:
            if name in own or name in keys:
                runs.setdefault(road, {})[own_name(name)] = _recorded(mine)
            elif name not in DESIGNS:
                raise _unknown_design(name, own, overrides.get("system", base.system))
            elif name in runnable:
                runs.setdefault(road, {})[name] = _recorded(mine.with_overrides({"design": name}))
            else:       # the user's system cannot run it: the paper's system, with the same keys
                runs.setdefault(road, {})[name] = _recorded(
                    mine.with_overrides({"system": _paper(road).system, "design": name}))
    return runs


def what_ran(runs: dict) -> dict:
    """What the comparison ``runs`` ({road: {design: Scenario}}) are: ``paper`` (True: every
    run is the paper's scenario with one of the project's designs, but `NOT_SCENARIO`),
    ``differs`` ({key: (the values that ran, the paper's)}), ``systems`` ({system: designs})
    and ``road_class``, ``speed`` (the values that ran)."""
    differs, systems, classes, speeds = {}, {}, set(), set()
    for road, by_design in runs.items():
        for design, s in by_design.items():
            paper = _paper(road).with_overrides({"design": design if design in DESIGNS else "passive"})
            for key, (value, theirs) in differences(s, paper).items():
                if key == "design" and design not in DESIGNS:     # its system says what commands
                    continue
                differs.setdefault(key, ([], theirs))[0].append(value)
            systems.setdefault(s.system, []).append(design)
            classes.add(s.road.road_class)
            speeds.add(s.speed)
    own = any(d not in DESIGNS for by_design in runs.values() for d in by_design)
    return {"paper": not differs and not own,
            "differs": {k: (list(dict.fromkeys(v)), p) for k, (v, p) in differs.items()},
            "systems": {k: list(dict.fromkeys(v)) for k, v in systems.items()},
            "road_class": sorted(classes), "speed": sorted(speeds)}


def _shown(value) -> str:
    return "(unset)" if value is None else f"{value:g}" if isinstance(value, float) else str(value)


def differing(ran: dict, short: bool = False) -> str:
    """The keys `what_ran` found differing from the paper's scenario, as "key = value (paper:
    value)"; ``short``: "key=value", the system by its file name."""
    if short:
        return ", ".join(f"{k}={'|'.join(Path(_shown(x)).name if k == 'system' else _shown(x) for x in v)}"
                         for k, (v, _) in ran["differs"].items())
    return "; ".join(f"`{k}` = {' or '.join(_shown(x) for x in v)} (paper: {_shown(p)})"
                     for k, (v, p) in ran["differs"].items())


def _scenario_text(ran: dict, duration: float, seed) -> str:
    """metrics.md's statement of a scenario that is not the paper's."""
    systems = "; ".join(f"{system} ({', '.join(designs)})" for system, designs in ran["systems"].items())
    return (f"**Not the paper's scenario** (Sec. 4.2, `scenarios/paper_*.toml`). What ran: system {systems}; "
            f"ISO 8608 road class {', '.join(ran['road_class'])}, coordinate and antiphase phase; speed "
            f"{', '.join(f'{v:g}' for v in ran['speed'])} m/s; {duration:g} s, road seed {seed}. Keys that differ "
            f"from the paper's scenario: {differing(ran) or 'none but the systems above'}. The paper's "
            "claims are not graded on it; the figures are drawn as the paper's Figs. 16-18 are, of these runs.")


def run_all(fmu_dir, duration: float | None = 20.0, seed: int | None = 1, progress: bool = False,
            runs: dict | None = None) -> dict:
    """{road: {design: Result}} for `scenarios` (or ``runs``, as it gives them)."""
    runs = scenarios(fmu_dir, duration, seed) if runs is None else runs
    results = {}
    try:
        for road, by_design in runs.items():
            for design, scenario in by_design.items():
                log.info("running %s on the %s road", design, road)
                results.setdefault(road, {})[design] = runner.run(scenario, fmu_dir, progress)
    except KeyboardInterrupt:
        raise CompareInterrupted(sum(map(len, results.values())), sum(map(len, runs.values()))) from None
    return results


class CompareInterrupted(KeyboardInterrupt):
    """Ctrl-C during the comparison's runs: ``done`` of its ``total`` runs were made (in
    memory: none is kept, `interrupted_line`)."""

    def __init__(self, done: int, total: int):
        super().__init__(done, total)
        self.done, self.total = done, total


def interrupted_line(out_dir, command: str, interrupt: KeyboardInterrupt | None = None) -> str:
    """The one line a comparison stopped by Ctrl-C ends with: it keeps nothing and does
    not resume (its runs are held in memory until all are done); how to run it again."""
    done = (f" after {interrupt.done} of its {interrupt.total} runs" if isinstance(interrupt, CompareInterrupted)
            else "")
    return (f"compare interrupted (Ctrl-C){done}: nothing of it kept (its files are written into {out_dir} only "
            f"once all its runs are done; an earlier comparison's files there are as they were); it does not "
            f"resume: the same command runs every run again: {command}")


def write_inputs(out: Path, runs: dict, fmu_dir) -> None:
    """The scenarios of ``runs`` as ``INPUTS_DIR/{road}_{design}.toml`` (`harness.runner.write_inputs`,
    each runnable by ``python -m harness run``); an old file of a run not made is removed."""
    folder = out / INPUTS_DIR
    names = set()
    for road, by_design in runs.items():
        for design, scenario in by_design.items():
            names.add(f"{road}_{design}.toml")
            runner.write_inputs(folder / f"{road}_{design}.toml", scenario, runner.start_values(scenario, fmu_dir))
    for old in folder.glob("*.toml"):
        if old.name not in names:
            old.unlink()


# -- PSD ------------------------------------------------------------------------------------

def psd_parameters(n: int, dt: float) -> dict:
    """The two Welch estimates of Fig. 18 for a record of ``n`` samples at ``dt`` s.

    Returns
    -------
    dict
        ``split_hz``; below it ``low_nperseg`` (samples per Hann segment), ``low_nfft`` and
        ``low_bin_hz`` = 1 / (low_nfft dt), the frequency grid (≤ PSD_LOW_BIN_HZ), and
        ``low_segment_s`` = low_nperseg dt (whose inverse is the spectral resolution);
        above it ``high_nperseg``, ``high_bin_hz``.
    """
    low = min(int(round(PSD_LOW_SEGMENT_S / dt)), n)
    nfft = max(low, int(math.ceil(1.0 / (PSD_LOW_BIN_HZ * dt))))
    high = min(NPERSEG, n)
    return {"split_hz": PSD_SPLIT_HZ, "low_nperseg": low, "low_nfft": nfft,
            "low_bin_hz": 1.0 / (nfft * dt), "low_segment_s": low * dt,
            "high_nperseg": high, "high_bin_hz": 1.0 / (high * dt)}


def psd(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Two-resolution PSD of ``x`` [unit²/Hz]: `psd_parameters`' fine estimate below
    PSD_SPLIT_HZ, the 4096-sample Welch estimate from there on."""
    p = psd_parameters(x.size, dt)
    f_lo, p_lo = welch(x, fs=1.0 / dt, nperseg=p["low_nperseg"], nfft=p["low_nfft"])
    f_hi, p_hi = welch(x, fs=1.0 / dt, nperseg=p["high_nperseg"])
    lo, hi = f_lo < PSD_SPLIT_HZ, f_hi >= PSD_SPLIT_HZ
    return np.concatenate([f_lo[lo], f_hi[hi]]), np.concatenate([p_lo[lo], p_hi[hi]])


def _psd_of(r, name: str):
    return psd(r[name][r.time >= T_SKIP], r.step)


def _band_mean(f, p, band) -> float:
    keep = (f >= band[0]) & (f <= band[1])
    return float(np.mean(p[keep])) if keep.any() else math.nan


# -- Figures --------------------------------------------------------------------------------

def _plot(ax, x, y, design, **kw):
    ax.plot(x, y, label=LABELS.get(design, f"{design} (your component)"), **{**STYLES.get(design, OWN_STYLE), **kw})


def _plotted(runs: dict):
    """The runs drawn: the designs of `PLOTTED` and the user's own."""
    return [(design, r) for design, r in runs.items() if design in PLOTTED or design not in DESIGNS]


def _fig(n: int, ran: dict | None) -> str:
    """A figure's name in its title: the paper's figure, or what it is drawn as, and on what."""
    return (f"Paper Fig. {n}" if ran is None or ran["paper"] else
            f"Not the paper's scenario: {differing(ran, short=True) or 'designs of your own'}\ndrawn as paper Fig. {n}")


def _window(duration: float) -> tuple[float, float]:
    return WINDOW[0], min(WINDOW[1], duration)


def _time_histories(results, full: bool, ran: dict | None = None) -> Figure:
    """Paper Fig. 16: a_z on the coordinate road, a_y on the antiphase road."""
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    duration = float(next(iter(results[ROADS[0]].values())).time[-1])
    t0, t1 = (0.0, duration) if full else _window(duration)
    for ax, road, name, label in ((axes[0], "coordinate", "plant.a_z", "vertical a_z"),
                                  (axes[1], "antiphase", "plant.a_y", "lateral a_y")):
        for design, r in _plotted(results[road]):
            keep = (r.time >= t0) & (r.time <= t1)
            _plot(ax, r.time[keep], r[name][keep], design, lw=0.6 if full else STYLES.get(design, OWN_STYLE)["lw"])
        ax.set(ylabel=f"{label} [m/s²]", title=f"{road} road", xlim=(t0, t1))
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("time [s]")
    fig.suptitle(f"{_fig(16, ran)}, time history: the whole run, 0–{duration:g} s (window of "
                 f"{FIGURES[16]}: {WINDOW[0]:g}–{min(WINDOW[1], duration):g} s)" if full else
                 f"{_fig(16, ran)}, time history: {t0:g}–{t1:g} s, after the road's fade-in and the "
                 f"filters' start-up (whole run: {FIG16_FULL})", fontsize=10)
    return fig


def _lissajous(results, ran: dict | None = None) -> Figure:
    """Paper Fig. 17: front-left damper force F_d1 against stroke velocity v_s1."""
    fig = Figure(figsize=(11, 5), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    duration = float(next(iter(results[ROADS[0]].values())).time[-1])
    t0, t1 = _window(duration)
    for ax, road in zip(axes, ROADS):
        for design, r in _plotted(results[road]):
            keep = (r.time >= t0) & (r.time <= t1)
            _plot(ax, r["plant.v_s1"][keep], r["plant.F_d1"][keep], design, lw=0.8)
        ax.set(xlabel="front-left suspension velocity v_s1 [m/s]", title=f"{road} road")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("front-left damper force F_d1 [N]")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{_fig(17, ran)}, Lissajous figure (suspension velocity and damping force): "
                 f"{t0:g}–{t1:g} s", fontsize=10)
    return fig


def _psd_figure(results, ran: dict | None = None) -> Figure:
    """Paper Fig. 18: PSDs of a_z (coordinate road) and a_y (antiphase road)."""
    fig = Figure(figsize=(11, 5), layout="constrained")
    axes = fig.subplots(1, 2)
    r0 = next(iter(results[ROADS[0]].values()))
    par = psd_parameters(int(np.count_nonzero(r0.time >= T_SKIP)), r0.step)
    for ax, road, name, label in ((axes[0], "coordinate", "plant.a_z", "a_z"),
                                  (axes[1], "antiphase", "plant.a_y", "a_y")):
        for design, r in _plotted(results[road]):
            f, p = _psd_of(r, name)
            band = (f >= PSD_BAND_HZ[0]) & (f <= PSD_BAND_HZ[1])
            _plot(ax, f[band], p[band], design, lw=0.9)
        ax.set(xscale="log", yscale="log", xlabel="frequency [Hz]",
               ylabel=f"PSD of {label} [(m/s²)²/Hz]", title=f"{road} road")
        ax.axvline(PSD_SPLIT_HZ, color="0.6", lw=0.6)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{_fig(18, ran)}, PSD values (after the first {T_SKIP:g} s). Below {PSD_SPLIT_HZ:g} Hz: "
                 f"Hann segment of {par['low_segment_s']:g} s, grid {par['low_bin_hz']:.3g} Hz; "
                 f"above (grey line): Welch, {par['high_nperseg']}-sample segments, "
                 f"{par['high_bin_hz']:.3g} Hz", fontsize=9)
    return fig


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    return buf.getvalue()


def _save(data: bytes, path: Path) -> None:
    """PNG bytes, written atomically."""
    with atomic_file(path, "wb") as f:
        f.write(data)


# -- Metrics --------------------------------------------------------------------------------

def _checked(results, runs) -> dict:
    """{road: {design: metrics}}, all finite; ``runs``: the {road: {design: Scenario}} of
    ``results`` (their plant parameters).

    Raises
    ------
    NonFiniteError
        Naming the road and design of every run with a non-finite signal or metric.
    """
    table, problems = {}, []
    for road, by_design in results.items():
        for design, r in by_design.items():
            try:
                table.setdefault(road, {})[design] = finite_metrics(r, runs[road][design].plant_params())
            except NonFiniteError as e:
                problems += [f"{design} on the {road} road: {p}" for p in e.problems]
    if problems:
        raise NonFiniteError(problems)
    return table


def zero_by_symmetry(table: dict, road: str, design: str, key: str) -> bool:
    """Whether ``table[road][design][key]`` is zero by symmetry: a metric of the direction
    the road does not excite (`SYMMETRY_ZERO`) and below `SYMMETRY_TOL` times the same
    metric of the same design on the other road (a real non-zero is never hidden)."""
    direction = {k: d for k, _, d in METRICS + ROAD_HOLDING}.get(key)
    others = [table[o][design][key] for o in table if o != road and design in table[o]]
    return (direction is not None and SYMMETRY_ZERO.get(road) == direction and bool(others)
            and abs(table[road][design][key]) < SYMMETRY_TOL * max(others))


def change_percent(table: dict, road: str, design: str, key: str) -> float | None:
    """100 (value / passive − 1), or None for the passive design, a missing passive run,
    a value zero by symmetry and a missing (None) or zero passive value."""
    if design == "passive" or "passive" not in table[road] or zero_by_symmetry(table, road, design, key):
        return None
    if table[road][design][key] is None or not table[road]["passive"][key]:
        return None
    return 100.0 * (table[road][design][key] / table[road]["passive"][key] - 1.0)


def _pct(x: float) -> str:
    return f"{x:+.1f} %".replace("-", "−")


def _value(v) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


#: The paper's claims (Sec. 4.2 and the conclusion), as in docs/results.md.
CLAIMS = {
    "C1": "Coordinate road (Figs. 16, 17): “few difference” between the two controllers in the "
          "time history and the Lissajous figure",
    "C2": "Coordinate road (Fig. 18): both controllers reduce the vibration below the non-controlled "
          "one near the body's vertical resonance and the head's resonance",
    "C3": "Antiphase road (Figs. 16, 17): the time histories and Lissajous figures differ",
    "C4": "Antiphase road (Fig. 18): both controllers reduce a_y where the lateral sensitivity is "
          "high, the one with the suspension model more",
    "C5": "Conclusion: the proposed controller reduces both vertical vibration and lateral motion, "
          "better than the controller without the suspension characteristic",
}
ANSWERS = {"coordinate": "C1, C2, C5 (vertical)", "antiphase": "C3, C4, C5 (lateral)"}
#: ... and every design's on a scenario that is not the paper's.
NOT_GRADED = "– (not the paper's scenario: not graded)"
#: ... and the simple laws' cell: they answer no claim of the paper.
LAW_ANSWER = "– (a simple law, not in the paper)"


def _difference_percent(results, road, name) -> float:
    """RMS of the difference of ``name`` between the two H∞ designs, in % of the passive
    design's RMS of ``name`` (after the first T_SKIP s)."""
    rs = results[road]
    keep = rs["passive"].time >= T_SKIP
    diff = rs["hinf_susp"][name][keep] - rs["hinf_nosusp"][name][keep]
    return 100.0 * float(np.sqrt(np.mean(diff ** 2)) / np.sqrt(np.mean(rs["passive"][name][keep] ** 2)))


#: The paper's two designs, whose claims are checked (`semiactive.designs.PAPER_DESIGNS`); the
#: simple laws (LAW_DESIGNS) run in the tables and figures only (the baselines study sets them
#: against these on many roads).
H_INF = PAPER_DESIGNS


def _coordinate_claims(results, table) -> dict:
    """C1 and C2."""
    out, h, tol = {}, H_INF, SAME_TOL_PERCENT
    # C1: the designs' Wk a_z and their a_z and F_d1 histories within tol % of passive.
    c, a = table["coordinate"], {n: _difference_percent(results, "coordinate", n) for n in ("plant.a_z", "plant.F_d1")}
    wk = 100.0 * abs(c["hinf_susp"]["az_wk_rms"] - c["hinf_nosusp"]["az_wk_rms"]) / c["passive"]["az_wk_rms"]
    same = wk < tol and max(a.values()) < HISTORY_TOL_PERCENT
    out["C1"] = {"values": {"az_wk_rms_difference_percent": wk, "az_history_difference_percent": a["plant.a_z"],
                            "Fd1_history_difference_percent": a["plant.F_d1"]},
                 "here": f"Wk a_z {c['hinf_susp']['az_wk_rms']:.4g} vs {c['hinf_nosusp']['az_wk_rms']:.4g} m/s² "
                         f"({wk:.2g} % of passive apart); RMS difference of the a_z histories {a['plant.a_z']:.2g} %, "
                         f"of F_d1 {a['plant.F_d1']:.2g} % of passive's RMS",
                 "rule": f"reproduced if the Wk a_z values are within {tol:g} % of passive and the histories' "
                         f"differences below {HISTORY_TOL_PERCENT:g} %, else not reproduced",
                 "verdict": "reproduced" if same else "not reproduced"}

    # C2: band-mean a_z PSD of both designs below passive's, in the body and the head band.
    ratios = {}
    p_pass = _psd_of(results["coordinate"]["passive"], "plant.a_z")
    for d in h:
        f, p = _psd_of(results["coordinate"][d], "plant.a_z")
        ratios[d] = {band: _band_mean(f, p, rng) / _band_mean(*p_pass, rng)
                     for band, rng in (("body", BODY_BAND), ("head", HEAD_BAND))}
    ok = {band: all(ratios[d][band] < REDUCED_RATIO for d in h) for band in ("body", "head")}
    out["C2"] = {"values": {f"{d}_{band}_psd_ratio": ratios[d][band] for d in h for band in ("body", "head")},
                 "here": "band-mean a_z PSD / passive's: body resonance "
                         f"{BODY_BAND[0]:g}–{BODY_BAND[1]:g} Hz {ratios['hinf_susp']['body']:.2f} (with) / "
                         f"{ratios['hinf_nosusp']['body']:.2f} (without), head resonance "
                         f"{HEAD_BAND[0]:g}–{HEAD_BAND[1]:g} Hz {ratios['hinf_susp']['head']:.2f} / "
                         f"{ratios['hinf_nosusp']['head']:.2f}",
                 "rule": f"reproduced if both designs' ratios are below {REDUCED_RATIO:g} (−1.5 dB) in both bands, "
                         "partly reproduced if in one band, else not reproduced",
                 "verdict": "reproduced" if all(ok.values()) else
                            "partly reproduced" if any(ok.values()) else "not reproduced"}

    return out


def _antiphase_claims(results, rel) -> dict:
    """C3 and C4."""
    out, h = {}, H_INF
    # C3: the designs' F_d1 (and a_y) histories differ by more than tol % of passive.
    b = {n: _difference_percent(results, "antiphase", n) for n in ("plant.a_y", "plant.F_d1")}
    out["C3"] = {"values": {"ay_history_difference_percent": b["plant.a_y"],
                            "Fd1_history_difference_percent": b["plant.F_d1"]},
                 "here": f"RMS difference of the two designs' a_y histories {b['plant.a_y']:.2g} %, "
                         f"of F_d1 {b['plant.F_d1']:.2g} % of passive's RMS",
                 "rule": f"reproduced if both differences exceed {HISTORY_TOL_PERCENT:g} % of passive, "
                         "else not reproduced",
                 "verdict": "reproduced" if min(b.values()) > HISTORY_TOL_PERCENT else "not reproduced"}

    # C4: band-mean a_y PSD over the Wd plateau and Wd a_y: both below passive, with < without.
    p_pass = _psd_of(results["antiphase"]["passive"], "plant.a_y")
    wd = {d: _band_mean(*_psd_of(results["antiphase"][d], "plant.a_y"), WD_BAND) / _band_mean(*p_pass, WD_BAND)
          for d in h}
    ay = rel["antiphase"]["ay_wd_rms"]
    lower = all(wd[d] < REDUCED_RATIO for d in h) and all(ay[d] < 0 for d in h)
    more = wd["hinf_susp"] < wd["hinf_nosusp"] and ay["hinf_susp"] < ay["hinf_nosusp"]
    out["C4"] = {"values": {f"{d}_wd_band_psd_ratio": wd[d] for d in h},
                 "here": f"band-mean a_y PSD / passive's over the Wd plateau {WD_BAND[0]:g}–{WD_BAND[1]:g} Hz "
                         f"{wd['hinf_susp']:.2f} (with) / {wd['hinf_nosusp']:.2f} (without); Wd a_y "
                         f"{_pct(ay['hinf_susp'])} / {_pct(ay['hinf_nosusp'])}",
                 "rule": "reproduced if both are below passive in both measures "
                         f"(the PSD ratio below {REDUCED_RATIO:g}) "
                         "and the design with the "
                         "suspension model is lower in both; partly reproduced if only the first holds; "
                         "else not reproduced",
                 "verdict": "reproduced" if lower and more else "partly reproduced" if lower else "not reproduced"}

    return out


def _conclusion(rel) -> dict:
    """C5."""
    out, tol, ay = {}, SAME_TOL_PERCENT, rel["antiphase"]["ay_wd_rms"]
    # C5: per direction, the proposed design below passive and below the general one by ≥ tol % of passive.
    parts = {}
    for direction, road, key in (("vertical vibration", "coordinate", "az_wk_rms"),
                                 ("lateral motion", "antiphase", "ay_wd_rms")):
        s, g = rel[road][key]["hinf_susp"], rel[road][key]["hinf_nosusp"]
        parts[direction] = ("reproduced" if s < 0 and g - s >= tol else
                            "equal" if s < 0 and abs(g - s) < tol else "not reproduced")
    done = [k for k, v in parts.items() if v == "reproduced"]
    equal = [k for k, v in parts.items() if v == "equal"]
    if len(done) == 2:
        verdict = "reproduced"
    elif done:
        verdict = f"reproduced for the {done[0]}; " + (
            f"for the {equal[0]} the two controllers are equal" if equal else
            f"not reproduced for the {next(k for k in parts if k not in done)}")
    else:
        verdict = "not reproduced"
    wk_s, wk_g = rel["coordinate"]["az_wk_rms"].values()
    out["C5"] = {"values": {},
                 "here": f"vertical (Wk a_z): {_pct(wk_s)} (with) vs {_pct(wk_g)} (without); "
                         f"lateral (Wd a_y): {_pct(ay['hinf_susp'])} vs {_pct(ay['hinf_nosusp'])}",
                 "rule": f"per direction: reproduced if the design with the suspension model is below passive "
                         f"and at least {tol:g} % of passive below the one without; equal if within {tol:g} %",
                 "verdict": verdict}
    return out


def claims(results, table, ran: dict | None = None) -> dict:
    """{claim id: {"claim", "here", "verdict", "rule", "values"}} from the runs (the
    verdict words of docs/results.md); on a scenario that is not the paper's (``ran``,
    `what_ran`), "not graded" and the keys that differ."""
    if ran is not None and not ran["paper"]:
        why = f"not graded: not the paper's scenario ({differing(ran, short=True) or 'designs of your own'})"
        return {c: {"claim": text, "here": "", "values": {}, "rule": "", "verdict": why} for c, text in CLAIMS.items()}
    if not all(set(DESIGNS) <= set(table.get(road, {})) for road in ROADS):
        return {c: {"claim": text, "here": "only the passive design ran", "values": {}, "rule": "",
                    "verdict": "not checkable (no HinfController.fmu: the H∞ designs did not run)"}
                for c, text in CLAIMS.items()}
    rel = {road: {key: {d: change_percent(table, road, d, key) for d in H_INF} for key, _, _ in METRICS}
           for road in ROADS}
    out = {**_coordinate_claims(results, table), **_antiphase_claims(results, rel), **_conclusion(rel)}

    return {cid: {"claim": CLAIMS[cid], **out[cid]} for cid in CLAIMS}


def _table(table: dict, metrics=METRICS, facts=RUN_FACTS, answers: bool = True, graded: bool = True) -> str:
    """Per road and design each of ``metrics`` and its change against passive, the
    ``facts`` and, with ``answers``, the claims the row answers, "not graded" where not
    ``graded`` (without ``answers``, a row starts with "<road> road": only the ride
    table's start with "| <road> |")."""
    head = ["road", "design"]
    for _, label, _ in metrics:
        head += [label, "vs passive"]
    head += [label for _, label in facts] + ["answers claim"] * answers
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * (len(head) - 2 - answers) + "---|" * answers]
    for road, by_design in table.items():
        for design, m in by_design.items():
            cells = [road if answers else f"{road} road", design]
            for key, _, _ in metrics:
                cells.append(ZERO_CELL if zero_by_symmetry(table, road, design, key) else
                             "–" if m[key] is None else _value(m[key]))
                pct = change_percent(table, road, design, key)
                cells.append("" if pct is None else _pct(pct))
            cells += [_value(m[k]) for k, _ in facts]
            if answers:
                cells.append(NOT_GRADED if not graded else f"baseline of {ANSWERS[road]}" if design == "passive" else
                             LAW_ANSWER if design in LAW_DESIGNS else ANSWERS[road])
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def tension_warnings(table: dict, runs: dict) -> dict:
    """{"<road> road, <design>": `tires_in_tension`} of the runs whose tires were in tension past
    the threshold with ``plant.tire_liftoff`` off (``runs``: their scenarios), each logged as
    a warning (`tension_warning`)."""
    found = {}
    for road, by_design in table.items():
        for design, m in by_design.items():
            liftoff = runs[road][design].plant_params().tire_liftoff
            if (wheels := tires_in_tension(m, liftoff)) is not None:
                found[f"{road} road, {design}"] = wheels
                log.warning("%s road, %s: %s", road, design, tension_warning(m, liftoff))
    return found


def _tension_note(over: dict) -> list[str]:
    """metrics.md's warning of `tension_warnings`, or nothing."""
    if not over:
        return []
    return [f"**Warning: tires in tension.** `plant.tire_liftoff` is off, yet in these runs tires were in "
            f"tension more than {100 * catalogue.TENSION_WARNING_FRACTION:g} % of the time: the linear tire held "
            "them to the road, which a real tire cannot. Set `plant.tire_liftoff=true` to let them leave it "
            "(docs/model.md §13).", "", *(f"- {run}: {wheels}" for run, wheels in over.items()), ""]


def _claims_table(found: dict) -> str:
    lines = [f"| claim | paper | here | verdict on this run ({ONE_REALISATION}) | rule |", "|---|---|---|---|---|"]
    lines += [f"| {cid} | {c['claim']} | {c['here']} | **{c['verdict']}** | {c['rule']} |"
              for cid, c in found.items()]
    return "\n".join(lines) + "\n"


def _markdown(table, found, results, duration, seed, over=None, ran=None) -> str:  # long: the page, in order
    r0 = next(iter(results[ROADS[0]].values()))
    par = psd_parameters(int(np.count_nonzero(r0.time >= T_SKIP)), r0.step)
    paper = ran is None or ran["paper"]
    as_paper = "paper" if paper else "drawn as paper"
    return "\n".join([
        f"# Paper Sec. 4.2: designs on both roads ({duration:g} s, seed {seed})" if paper else
        f"# Designs on both roads, not the paper's scenario ({duration:g} s, seed {seed})", "",
        *([] if paper else [_scenario_text(ran, duration, seed), ""]),
        *_tension_note(over or {}),
        f"ISO 2631-1 weighted (Wk vertical, Wd lateral) and plain RMS of the CoG accelerations a_z "
        f"(vertical) and a_y (lateral) after the first {T_SKIP:g} s. “vs passive”: the change of each "
        f"controlled design against the passive design (non control) on the same road, 100 (value / passive − 1). "
        f"“{ZERO_CELL}”: the road does not excite that direction — on the coordinate road (both tracks "
        f"equal) a_y cancels, on the antiphase road (right = − left) a_z does — and the value is below "
        f"{SYMMETRY_TOL:g} times the same metric of the same design on the other road, i.e. round-off "
        f"(metrics.json keeps the computed value). Wall time: the whole run, this machine.", "",
        _table(table, graded=paper),
        "## Road holding and the body-fixed lateral sensor", "",
        f"Not in the paper (docs/model.md §11), after the first {T_SKIP:g} s. Dynamic tire load K_t z_t over the "
        "static "
        "load (body weight split by l_f, l_r, plus the wheel's), RMS per axle over both wheels' samples; in "
        "tension: total load below zero, where a real tire would leave the road; a_y + g·φ: what a "
        "body-fixed lateral accelerometer at the CoG reads (tilted with the roll), next to Eq. 8's a_y.", "",
        _table(table, ROAD_HOLDING, TENSION, answers=False),
        *(["## The paper's claims", "",
        "Verdicts as in docs/results.md (**reproduced**, **partly reproduced**, **not reproduced**, "
        "**not checkable**), decided by the stated rule (its tolerances this project's choice, none the "
        "paper's) from this run: one road realisation, no interval, so not a verdict of the rule of "
        "`harness.studies.verdicts` (`python -m harness study robustness` grades them on 20 at four speeds, "
        "docs/results.md \"Robustness\"). PSDs: as in Fig. 18 "
        f"(below {par['split_hz']:g} Hz one Hann segment of {par['low_segment_s']:g} s on a "
        f"{par['low_bin_hz']:.3g} Hz grid, above it {par['high_nperseg']}-sample Welch segments).", "",
        _claims_table(found)] if paper else
          ["## The paper's claims: not graded", "", "The scenario is not the paper's (the keys above): the "
           "paper's claims (docs/results.md) are about its scenario and are not graded on this one.", ""]),
        "## Figures", "",
        f"- `{FIGURES[16]}`: {as_paper} Fig. 16 (time history), a_z on the coordinate road and a_y on the "
        f"antiphase road, {WINDOW[0]:g}–{WINDOW[1]:g} s; `{FIG16_FULL}`: the whole run.",
        f"- `{FIGURES[17]}`: {as_paper} Fig. 17 (Lissajous figure), front-left damper force F_d1 against "
        f"suspension velocity v_s1, both roads, {WINDOW[0]:g}–{WINDOW[1]:g} s.",
        f"- `{FIGURES[18]}`: {as_paper} Fig. 18 (PSD values) of a_z (coordinate road) and a_y (antiphase road).",
        "- Line styles: passive solid black, H∞ with the suspension model dashed red, without it dotted blue; "
        "the simple laws (docs/controller.md) skyhook dash-dotted green, SH-ADD dash-dot-dotted orange"
        + ("; a design of your own (a component of your system) solid purple." if not paper else "."), ""])


def _json(table, found, results) -> dict:
    """metrics.json: {road: {design: metrics}} as `compare` returns it, plus per design
    ``vs_passive_percent`` (the controlled designs), ``zero_by_symmetry`` (metric keys) and ``psd``
    (`psd_parameters` of its Fig. 18 estimate), and on each road's passive entry
    ``paper_claims``: {claim id: verdict}."""
    doc = {}
    for road, by_design in table.items():
        for design, m in by_design.items():
            r = results[road][design]
            keys = [k for k, _, _ in METRICS + ROAD_HOLDING]
            extra = {"zero_by_symmetry": [k for k in keys if zero_by_symmetry(table, road, design, k)],
                     "psd": psd_parameters(int(np.count_nonzero(r.time >= T_SKIP)), r.step)}
            if design != "passive":
                extra["vs_passive_percent"] = {k: change_percent(table, road, design, k) for k in keys}
            doc.setdefault(road, {})[design] = {**m, **extra}
    for road in doc:
        if "passive" in doc[road]:
            doc[road]["passive"]["paper_claims"] = {c: v["verdict"] for c, v in found.items()}
    return doc


def compare(out_dir, fmu_dir, duration: float | None = 20.0, seed: int | None = 1, progress: bool = False, *,
            scenario=None, overrides: dict | None = None, designs=None, system=None) -> dict:
    """Run the comparison (`scenarios`: ``duration``, ``seed``, ``scenario``, ``overrides``,
    ``designs`` and ``system`` as there) and write the scenarios it ran (`write_inputs`), the figures (`FIGURES`,
    `FIG16_FULL`), ``metrics.md`` and ``metrics.json`` into
    ``out_dir``.

    Titles, ``metrics.md`` and the claims say what ran (`what_ran`): on a scenario that is
    not the paper's, the keys that differ, no "Paper Fig. N" and no graded claim.

    Runs whose tires were in tension past the threshold with ``plant.tire_liftoff`` off are
    logged as warnings and named at the top of ``metrics.md`` (`tension_warnings`).

    Every file is written atomically; ``metrics.json`` is removed before the others are
    replaced and written last, so it always belongs to the scenarios, figures and table
    beside it.

    Returns
    -------
    dict
        {road: {design: metrics}}.
    """
    out = output_dir(out_dir)           # a wrong directory fails before the runs
    runs = scenarios(fmu_dir, duration, seed, scenario, overrides, designs, system)
    first, ran = next(iter(next(iter(runs.values())).values())), what_ran(runs)
    results = run_all(fmu_dir, progress=progress, runs=runs)
    table = _checked(results, runs)
    over = tension_warnings(table, runs)
    found = claims(results, table, ran)
    with runner.sigint_ignored():      # the files all written, or none replaced: not stopped half-way
        # metrics.json goes first and comes back last: while it exists, the files beside it are its run's.
        (out / "metrics.json").unlink(missing_ok=True)
        write_inputs(out, runs, fmu_dir)
        pngs = {FIGURES[16]: _png(_time_histories(results, full=False, ran=ran)),
                FIG16_FULL: _png(_time_histories(results, full=True, ran=ran)),
                FIGURES[17]: _png(_lissajous(results, ran)),
                FIGURES[18]: _png(_psd_figure(results, ran))}
        for name, data in pngs.items():
            _save(data, out / name)
        write_atomic(out / "metrics.md", _markdown(table, found, results, first.duration, first.road.seed, over, ran))
        write_atomic(out / "metrics.json", json.dumps(_json(table, found, results), indent=2, allow_nan=False) + "\n")
    return table
