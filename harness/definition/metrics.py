"""The catalogue of the metrics: every key of a ``metrics.json``, and the code of those computed.

One `Metric` per key, in the order ``metrics.json`` holds them: its unit, the signals it
is computed from, their weighting (ISO 2631-1 Wk, Wd or none), its window, the claim of
docs/results.md it serves, what it means, and where it comes from (`SOURCES`). The
computed ones carry their function of `MetricInputs`; `metrics` evaluates them after the
first `T_SKIP` seconds. Adding a metric is one entry here plus its code; ``compare``'s
tables and docs/cosimulation.md's table of the keys (`markdown_table`) are read from it.

    .venv/bin/python -m harness.definition.metrics --write docs/cosimulation.md

rewrites that table between its markers (tests/test_metrics.py fails while it differs).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Callable

import numpy as np

from semiactive.iso2631 import weighted_rms
from semiactive.parameters import PlantParams
from semiactive.vehicle import contact_road, static_wheel_loads

from harness.engine.results import Result, finite_metrics_of

#: Start of the metrics window [s]: the first second holds the ISO filters' start-up and
#: the road's fade-in (docs/model.md §7).
T_SKIP = 1.0
#: What the tire deflections z_t = z_r - z_u are derived from (`road_and_wheel_heights`): the
#: plant FMU does not output z_t, which would depend directly on its input z_r (docs/fmus.md),
#: but its road heights z_r (as recorded: the road's value at that time), the body's
#: displacement z_b above each wheel and the stroke z_s = z_b - z_u.
TIRE_SIGNALS = tuple(f"plant.{s}{i}" for s in ("z_r", "z_b", "z_s") for i in (1, 2, 3, 4))
#: The wheels (0-based, wheel i at i - 1) of each axle.
AXLES = (("front", (0, 1)), ("rear", (2, 3)))
#: Where a key comes from: computed here (`metrics`), a fact of the run (``Result.info``),
#: a label ``run`` adds (`harness.runner.write_outputs`), an addition of ``compare``.
SOURCES = ("metric", "run fact", "run label", "compare")
#: The windows: the metrics window after `T_SKIP`, the whole run.
AFTER_SKIP, WHOLE_RUN = f"after {T_SKIP:g} s", "whole run"
#: Markers around the generated table in the docs.
BEGIN, END = "<!-- metrics table: begin, generated -->", "<!-- metrics table: end -->"
#: The share of the time [–] a tire may be in tension (``tire_tension_fraction_1..4``) in a
#: run with ``plant.tire_liftoff`` off before `tension_warning` warns; this project's choice.
#: On the paper's class-C roads the H∞ designs' tires are in tension 0.03–0.3 % of the time,
#: and letting them leave the road changes no metric by 0.2 %; on class D, at 1.3–8.9 %, it
#: moves the tire loads by up to 6 % (docs/results.md, "Tire lift-off"): past 1 % the linear
#: tire, which pulls the wheel down to the road, is no longer a detail of the results.
TENSION_WARNING_FRACTION = 0.01
#: The docs file holding the table, and the command that rewrites it.
DOCS_FILE = "docs/cosimulation.md"
COMMAND = f".venv/bin/python -m harness.definition.metrics --write {DOCS_FILE}"


class MetricInputs:
    """What the metrics of one run share, each computed once: the result, the plant
    parameters, the step, the first sample of the window, the tire loads."""

    def __init__(self, result: Result, p: PlantParams):
        self.result, self.p, self.dt = result, p, result.step
        self.skip = int(round(T_SKIP / self.dt))

    def rms(self, x) -> float:
        """Unweighted RMS of ``x`` after `T_SKIP`."""
        return float(np.sqrt(np.mean(x[self.skip:] ** 2)))

    def weighted(self, x, weighting: str) -> float:
        """ISO 2631-1 ``weighting``-weighted RMS of ``x`` after `T_SKIP`."""
        return weighted_rms(x, self.dt, weighting, T_SKIP)

    @cached_property
    def tires(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """N, (F_static (4,), F_dyn (n, 4), in tension (n, 4)) after `T_SKIP`: `road_holding`."""
        p = self.p
        F_static = static_wheel_loads(p)
        z_r, z_u = (z[self.skip:] for z in road_and_wheel_heights(self.result))
        F_linear = p.vehicle.K_t * (z_r - z_u)
        # A tire that can leave the road acts against `contact_road`, not the road itself.
        F_dyn = p.vehicle.K_t * (contact_road(z_r, z_u, F_static / p.vehicle.K_t) - z_u) if p.tire_liftoff else F_linear
        return F_static, F_dyn, F_static + F_linear < 0.0

    def tire_load_rms(self, wheels) -> float | None:
        """The RMS of K_t z_t,i / F_static,i over the samples of ``wheels`` together; None
        if a static load is not positive (g = 0)."""
        F_static, F_dyn, _ = self.tires
        w = list(wheels)
        if not np.all(F_static[w] > 0):
            return None
        return float(np.sqrt(np.mean((F_dyn[:, w] / F_static[w]) ** 2)))


@dataclass(frozen=True)
class Metric:
    """One key of ``metrics.json``.

    Attributes
    ----------
    key : str
    unit : str
        "–" for a ratio, "" for a label.
    meaning : str
        One sentence for the docs' table.
    source : str
        One of `SOURCES`.
    signals : tuple of str
        The recorded signals it is computed from.
    weighting : str or None
        ISO 2631-1 frequency weighting ("Wk", "Wd") of the signal, or None.
    window : str
        `AFTER_SKIP`, `WHOLE_RUN` or "" (a label).
    claims : tuple of str
        The claims of docs/results.md it serves ("C1" .. "C5").
    value : callable or None
        Of `MetricInputs`: its value (the computed ones).
    label : str or None
        Its column in ``compare``'s tables (with the unit).
    direction : str or None
        "vertical" or "lateral": the acceleration direction it measures, zero by symmetry
        on the road that does not excite it (``design_report.SYMMETRY_ZERO``).
    table : str or None
        The table of ``metrics.md`` it is a column of: "ride", "road holding", "tension",
        "facts".
    short : str or None
        Its short name in the studies' tables and figures ("Wk a_z").
    """

    key: str
    unit: str
    meaning: str
    source: str = "metric"
    signals: tuple[str, ...] = ()
    weighting: str | None = None
    window: str = AFTER_SKIP
    claims: tuple[str, ...] = ()
    value: Callable[[MetricInputs], float | None] | None = None
    label: str | None = None
    direction: str | None = None
    table: str | None = None
    short: str | None = None

    def __post_init__(self):
        if self.source not in SOURCES:
            raise ValueError(f"metric {self.key!r}: source = {self.source!r}; allowed: {', '.join(SOURCES)}")
        if (self.source == "metric") != (self.value is not None):
            raise ValueError(f"metric {self.key!r}: a value function is given for computed metrics only")


def _tension(wheel):
    """The share of samples in which wheel ``wheel`` (1..4; "any": at least one) is in tension."""
    def value(run: MetricInputs) -> float:
        tension = run.tires[2]
        return float(np.mean(tension.any(axis=1) if wheel == "any" else tension[:, wheel - 1]))
    return value


_A_Z, _A_Y, _PHI = "plant.a_z", "plant.a_y", "plant.phi"
_FACT = {"source": "run fact", "window": WHOLE_RUN}
_LABEL = {"source": "run label", "window": ""}
_COMPARE = {"source": "compare", "window": ""}

#: The keys of ``metrics.json``, in its order: the computed metrics, the run's facts, the
#: labels ``run`` adds, and what ``compare``'s ``metrics.json`` adds per design.
CATALOGUE = (
    Metric("az_wk_rms", "m/s²", "ISO 2631-1 Wk-weighted RMS of the CoG vertical acceleration `plant.a_z` "
           "(`semiactive.iso2631.weighted_rms`)", signals=(_A_Z,), weighting="Wk", claims=("C1", "C5"),
           value=lambda r: r.weighted(r.result[_A_Z], "Wk"), label="Wk-weighted RMS of a_z [m/s²]",
           direction="vertical", table="ride", short="Wk a_z"),
    Metric("ay_wd_rms", "m/s²", "Wd-weighted RMS of the CoG lateral acceleration `plant.a_y`", signals=(_A_Y,),
           weighting="Wd", claims=("C4", "C5"), value=lambda r: r.weighted(r.result[_A_Y], "Wd"),
           label="Wd-weighted RMS of a_y [m/s²]", direction="lateral", table="ride", short="Wd a_y"),
    Metric("az_rms", "m/s²", "unweighted RMS of `plant.a_z`", signals=(_A_Z,),
           value=lambda r: r.rms(r.result[_A_Z]), label="RMS of a_z [m/s²]", direction="vertical", table="ride"),
    Metric("ay_rms", "m/s²", "unweighted RMS of `plant.a_y`", signals=(_A_Y,),
           value=lambda r: r.rms(r.result[_A_Y]), label="RMS of a_y [m/s²]", direction="lateral", table="ride"),
    Metric("ay_meas_wd_rms", "m/s²", "Wd-weighted RMS of a_y + g φ, what a body-fixed lateral accelerometer at "
           "the CoG reads (docs/model.md §11)", signals=(_A_Y, _PHI), weighting="Wd",
           value=lambda r: r.weighted(measured_lateral_acceleration(r.result[_A_Y], r.result[_PHI],
                                                                    r.p.vehicle.g), "Wd"),
           label="Wd-weighted RMS of a_y + g·φ, body-fixed sensor [m/s²]", direction="lateral",
           table="road holding", short="Wd (a_y + g φ)"),
    *(Metric(f"tire_load_rms_{axle}", "–", f"{axle} axle: RMS of the dynamic over the static tire load "
             "K_t z_t,i / F_static,i over both wheels' samples (docs/model.md §11; null if a static load is zero)",
             signals=TIRE_SIGNALS, value=lambda r, w=wheels: r.tire_load_rms(w),
             label=f"RMS of dynamic / static tire load, {axle} [–]", table="road holding",
             short=f"tire load RMS/static, {axle}")
      for axle, wheels in AXLES),
    *(Metric(f"tire_tension_fraction_{w}", "–",
             f"share of samples in which {'at least one tire' if w == 'any' else f'the tire of wheel {w}'} "
             "is in tension, total load below zero (with lift-off: off the road)", signals=TIRE_SIGNALS,
             value=_tension(w), label=f"{'any tire' if w == 'any' else f'wheel {w}'} in tension [share of time]",
             table="tension", short=f"{'a tire' if w == 'any' else f'wheel {w}'} in tension")
      for w in ("any", 1, 2, 3, 4)),
    Metric("steps", "", "communication steps", label="steps", table="facts", **_FACT),
    Metric("wall_time_s", "s", "the whole run, loading to freeing (this machine)",
           label="wall time [s]", table="facts", **_FACT),
    Metric("step_time_s", "s", "its stepping loop", **_FACT),
    Metric("step_cpu_s", "s", "the stepping loop's process CPU time", **_FACT),
    Metric("fmi_calls", "", "the FMI calls of one co-simulation step, in order: [call, number of variables, "
           "component] (not of the monolithic reference)", **_FACT),
    Metric("design", "", "what commanded the dampers: the design; on a system without the paper's controller, "
           "the components feeding the plant's commands, or `passive`", **_LABEL),
    Metric("road", "", "the road phase (`coordinate`, `antiphase`)", **_LABEL),
    Metric("system", "", "the system the run co-simulated", **_LABEL),
    Metric("scenario", "", "the recorded scenario beside it (`scenario.toml`), which the labels are read from",
           **_LABEL),
    Metric("scenario_source", "", "where the scenario was read from (a file, `defaults`, or "
           "`command line (over FILE)`)", **_LABEL),
    Metric("timeseries_sha256", "", "SHA-256 of the `timeseries.csv` these metrics belong to", **_LABEL),
    Metric("zero_by_symmetry", "", "`compare`: the metrics of this run that are zero by symmetry, i.e. round-off "
           "(`metrics.md` shows them as 0)", **_COMPARE),
    Metric("psd", "", "`compare`: the parameters of the run's Fig. 18 PSD estimate (`design_report.psd_parameters`)",
           **_COMPARE),
    Metric("vs_passive_percent", "%", "`compare`, a controlled design: per metric 100 (value / passive − 1) on "
           "the same road (null where not defined)", **_COMPARE),
    Metric("paper_claims", "", "`compare`, the passive design: the verdict per claim C1..C5 (docs/results.md)",
           **_COMPARE),
)
#: The entries by key.
BY_KEY = {m.key: m for m in CATALOGUE}
#: The metrics `metrics` computes, in order.
COMPUTED = tuple(m for m in CATALOGUE if m.source == "metric")
#: The signals the metrics need, in the order the metrics first name them.
METRIC_SIGNALS = tuple(dict.fromkeys(s for m in COMPUTED for s in m.signals))


def table(name: str) -> tuple[Metric, ...]:
    """The metrics of ``metrics.md``'s table ``name`` (`Metric.table`), in catalogue order."""
    return tuple(m for m in CATALOGUE if m.table == name)


def measured_lateral_acceleration(a_y, phi, g: float):
    """m/s^2, what a body-fixed lateral accelerometer at the CoG reads: a_y + g phi.

    Its axis is the body's y axis, tilted by the roll phi (> 0 lifts the left side, y to
    the left), and it measures the specific force, acceleration minus gravity, so it sees
    g sin(phi) besides a_y cos(phi); linearised as the model is (docs/model.md §11).
    """
    return np.asarray(a_y) + g * np.asarray(phi)


def road_and_wheel_heights(result: Result) -> tuple[np.ndarray, np.ndarray]:
    """m, (n, 4) each: the road heights z_r,i under wheels 1..4 and the wheels' heights
    z_u,i = z_b,i - z_s,i, from the static equilibrium; z_r - z_u is the tire deflection
    (> 0 compressed, paper Eq. 2)."""
    def wheels(stem):
        return np.column_stack([result[f"plant.{stem}{i}"] for i in (1, 2, 3, 4)])
    return wheels("z_r"), wheels("z_b") - wheels("z_s")


def road_holding(result: Result, p: PlantParams) -> dict:
    """Tire-load metrics of a run after the first `T_SKIP` seconds (docs/model.md §11) of
    a plant with parameters ``p``, whose tires leave the road if ``p.tire_liftoff`` (§13).

    The dynamic tire load of wheel i is K_t z_t,i (`road_and_wheel_heights`), with lift-off
    K_t (`contact_road` - z_u,i), never below -F_static,i; its total load adds
    F_static,i (`static_wheel_loads`). The linear tire's load F_static,i + K_t z_t,i < 0
    counts as tension; with lift-off that tire is off the road.

    Returns
    -------
    dict
        ``tire_load_rms_front``, ``tire_load_rms_rear`` [-]: per axle the RMS of the
        dynamic over the static load, K_t z_t,i / F_static,i, over both wheels' samples
        together (the root of the two wheels' mean squares' mean); None if the static
        load is zero (g = 0). ``tire_tension_fraction_any`` [-]: the share of samples in
        which at least one tire's total load is negative (in tension: a real tire would
        leave the road; with lift-off: is off the road), ``tire_tension_fraction_1`` .. ``_4``
        that of each wheel.
    """
    run = MetricInputs(result, p)
    return {m.key: m.value(run) for m in COMPUTED if m.signals == TIRE_SIGNALS}


def tires_in_tension(values: dict, tire_liftoff: bool) -> str | None:
    """The wheels of a run with ``plant.tire_liftoff`` off whose tires were in tension more
    than `TENSION_WARNING_FRACTION` of the time, each with its share, the most first
    ("wheel 3 13.2 %, wheel 1 8.9 %"; ``values``: the run's metrics,
    ``tire_tension_fraction_1..4``). None with lift-off on (the share is then the time
    off the road, which the model handles) or when no tire is past the threshold."""
    if tire_liftoff:
        return None
    shares = ((values.get(f"tire_tension_fraction_{w}") or 0.0, w) for w in (1, 2, 3, 4))
    over = sorted(((share, w) for share, w in shares if share > TENSION_WARNING_FRACTION), key=lambda s: -s[0])
    return ", ".join(f"wheel {w} {100 * share:.1f} %" for share, w in over) or None


def tension_warning(values: dict, tire_liftoff: bool) -> str | None:
    """`tires_in_tension` as one line naming ``plant.tire_liftoff`` and what to do, or None."""
    wheels = tires_in_tension(values, tire_liftoff)
    if wheels is None:
        return None
    return (f"plant.tire_liftoff is off, yet tires were in tension more than {100 * TENSION_WARNING_FRACTION:g} % "
            f"of the time ({wheels}): the linear tire held them to the road, which a real tire cannot; "
            f"set plant.tire_liftoff=true to let them leave it (docs/model.md §13)")


def metrics(result: Result, p: PlantParams) -> dict:
    """The computed metrics (`COMPUTED`) of a run with plant parameters ``p``, after the
    first `T_SKIP` seconds, then the run facts of ``result.info``.

    Returns
    -------
    dict
        ``az_wk_rms``, ``ay_wd_rms`` [m/s^2]: ISO 2631-1 Wk-weighted RMS of the CoG
        vertical acceleration ``plant.a_z`` and Wd-weighted RMS of the lateral
        acceleration ``plant.a_y``; ``az_rms``, ``ay_rms``: their unweighted RMS;
        ``ay_meas_wd_rms`` [m/s^2]: the Wd-weighted RMS of what a body-fixed lateral
        accelerometer reads (`measured_lateral_acceleration`); the tire loads of
        `road_holding`; and the run facts of ``result.info``.
    """
    run = MetricInputs(result, p)
    return {**{m.key: m.value(run) for m in COMPUTED}, **result.info}


def finite_metrics(result: Result, p: PlantParams) -> dict:
    """`metrics` of a run with plant parameters ``p`` whose recorded signals and metrics
    are all finite (`harness.engine.results.finite_metrics_of`).

    Raises
    ------
    NonFiniteError
        Naming each non-finite signal (with the time it first is) or, for finite signals
        whose metric overflows, the metric.
    """
    return finite_metrics_of(result, lambda r: metrics(r, p))


def markdown_table() -> str:
    """The docs' table of the ``metrics.json`` keys: key, unit, meaning (with the window
    and weighting of the computed ones), one row per key of `CATALOGUE`."""
    lines = ["| key | unit | meaning |", "|---|---|---|"]
    for m in CATALOGUE:
        text = m.meaning
        if m.source == "metric":
            text += f", after the first {T_SKIP:g} s" + (f"; claims {', '.join(m.claims)}" if m.claims else "")
        elif m.source == "run label":
            text += " (`run` only)"
        lines.append(f"| `{m.key}` | {m.unit} | {text} |")
    return "\n".join(lines) + "\n"


def docs_with_table(text: str, where: str) -> str:
    """``text`` (the docs file ``where``) with the table between `BEGIN` and `END` replaced
    by `markdown_table`.

    Raises
    ------
    ValueError
        If the markers are missing, or not once each and in order (naming ``where``).
    """
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        raise ValueError(f"{where}: needs the lines {BEGIN!r} and {END!r}, once each, in that order")
    head, rest = text.split(BEGIN)
    return f"{head}{BEGIN}\n{markdown_table()}{END}{rest.split(END, 1)[1]}"


def main(argv=None) -> int:
    """Print `markdown_table`, or with ``--write FILE`` rewrite that file's table."""
    parser = argparse.ArgumentParser(prog="python -m harness.definition.metrics", description=main.__doc__)
    parser.add_argument("--write", metavar="FILE", help=f"the markdown file to rewrite (the docs': {DOCS_FILE})")
    args = parser.parse_args(argv)
    if args.write is None:
        sys.stdout.write(markdown_table())
        return 0
    path = Path(args.write)
    try:
        path.write_text(docs_with_table(path.read_text(encoding="utf-8"), str(path)), encoding="utf-8")
    except (OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
