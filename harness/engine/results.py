"""Simulation results: recorded time series, the CSV layout fmpy writes, and the metrics."""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

from semiactive.iso2631 import weighted_rms
from semiactive.parameters import PlantParams
from semiactive.vehicle import contact_road, static_wheel_loads

from harness.engine.files import atomic_file

#: Start of the metrics window [s]: the first second holds the ISO filters' start-up and
#: the road's fade-in (docs/model.md §7).
T_SKIP = 1.0
#: What the tire deflections z_t = z_r - z_u are derived from (`road_and_wheel_heights`): the
#: plant FMU does not output z_t, which would depend directly on its input z_r (docs/fmus.md),
#: but its road heights z_r (as recorded: the road's value at that time), the body's
#: displacement z_b above each wheel and the stroke z_s = z_b - z_u.
TIRE_SIGNALS = tuple(f"plant.{s}{i}" for s in ("z_r", "z_b", "z_s") for i in (1, 2, 3, 4))
#: The signals the metrics need.
METRIC_SIGNALS = ("plant.a_z", "plant.a_y", "plant.phi", *TIRE_SIGNALS)
#: The wheels (0-based, wheel i at i - 1) of each axle.
AXLES = (("front", (0, 1)), ("rear", (2, 3)))
#: Rows converted to text at a time by `write_csv` (bounds its memory to a block).
CSV_BLOCK = 4096


class NonFiniteError(ValueError):
    """A run's results hold NaN or infinity: the run failed (and JSON has no NaN).

    Attributes
    ----------
    problems : list of str
        ``"plant.a_z = nan from t = 0.012 s"`` per signal, ``"metric az_rms = inf"`` per
        metric.
    """

    def __init__(self, problems: list[str]):
        shown = "; ".join(problems[:6]) + (f"; and {len(problems) - 6} more" if len(problems) > 6 else "")
        super().__init__(f"non-finite results, the run failed: {shown}")
        self.problems = problems


@dataclass(frozen=True, eq=False)
class Result:
    """Time series of named variables on the communication grid.

    Attributes
    ----------
    time : ndarray, shape (n,)
        s, ``start + k * step``.
    names : tuple of str
        Qualified names "component.variable" of the columns.
    values : ndarray, shape (n, len(names))
    info : dict
        Run facts: ``steps``, ``wall_time_s`` (whole run), ``step_time_s`` (stepping loop),
        ``step_cpu_s`` (its process CPU time).
    """

    time: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray
    info: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"{name!r} was not recorded; recorded: {', '.join(self.names)}") from None

    def select(self, names) -> "Result":
        """The result with only the columns ``names``, in that order."""
        names = tuple(names)
        return Result(self.time, names, np.column_stack([self[n] for n in names]), self.info)

    @property
    def step(self) -> float:
        return float(self.time[1] - self.time[0])


def write_csv(path, result: Result, every: int = 1, before_replace=None) -> str:
    """Write every ``every``-th row in fmpy's layout (``fmpy.util.write_csv``), atomically.

    A header of quoted names, ``"time"`` first, then one row per time, values
    comma-separated in the shortest form that reads back to the same double (what
    fmpy's ``str(numpy.float64)`` gives). The file appears under ``path`` only when
    complete (`harness.engine.files.atomic_file`): ``fmpy.util.read_csv`` reads a cut-off CSV
    without complaint, so a killed write must not leave one under the final name.
    ``before_replace`` is called once the file is complete, right before it replaces
    ``path`` (`harness.engine.files.atomic_file`).

    Returns
    -------
    str
        SHA-256 (hex) of the file written.
    """
    digest = hashlib.sha256()
    rows = range(0, len(result.time), every)
    with atomic_file(path, before_replace=before_replace) as f:
        def write(text: str) -> None:
            f.write(text)
            digest.update(text.encode())
        write(csv_header(result.names))
        for start in range(0, len(rows), CSV_BLOCK):      # a block at a time: no text copy of the run
            index = rows[start:start + CSV_BLOCK]
            write(csv_rows(np.column_stack([result.time[index.start:index.stop:every],
                                            result.values[index.start:index.stop:every]])))
    return digest.hexdigest()


def csv_header(names) -> str:
    """The header line of `write_csv`: the quoted names, ``"time"`` first."""
    return ",".join(f'"{n}"' for n in ("time", *names)) + "\n"


def csv_rows(block: np.ndarray) -> str:
    """The lines of `write_csv` for the rows of ``block`` (time first): each value in the
    shortest form that reads back to the same double (``repr``)."""
    return "".join(",".join(map(repr, row)) + "\n" for row in block.tolist())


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
    skip = int(round(T_SKIP / result.step))
    F_static = static_wheel_loads(p)
    z_r, z_u = (z[skip:] for z in road_and_wheel_heights(result))
    F_linear = p.vehicle.K_t * (z_r - z_u)
    # A tire that can leave the road acts against `contact_road`, not the road itself.
    F_dyn = p.vehicle.K_t * (contact_road(z_r, z_u, F_static / p.vehicle.K_t) - z_u) if p.tire_liftoff else F_linear
    out = {}
    for axle, wheels in AXLES:
        w = list(wheels)
        ratio_ms = np.mean((F_dyn[:, w] / F_static[w]) ** 2) if np.all(F_static[w] > 0) else None
        out[f"tire_load_rms_{axle}"] = None if ratio_ms is None else float(np.sqrt(ratio_ms))
    tension = F_static + F_linear < 0.0
    out["tire_tension_fraction_any"] = float(np.mean(tension.any(axis=1)))
    out.update({f"tire_tension_fraction_{i}": float(np.mean(tension[:, i - 1])) for i in (1, 2, 3, 4)})
    return out


def metrics(result: Result, p: PlantParams) -> dict:
    """Ride and road-holding metrics of a run with plant parameters ``p``, after the first
    `T_SKIP` seconds.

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
    dt = result.step
    skip = int(round(T_SKIP / dt))
    a_z, a_y = result["plant.a_z"], result["plant.a_y"]
    a_y_meas = measured_lateral_acceleration(a_y, result["plant.phi"], p.vehicle.g)
    return {
        "az_wk_rms": weighted_rms(a_z, dt, "Wk", T_SKIP),
        "ay_wd_rms": weighted_rms(a_y, dt, "Wd", T_SKIP),
        "az_rms": float(np.sqrt(np.mean(a_z[skip:] ** 2))),
        "ay_rms": float(np.sqrt(np.mean(a_y[skip:] ** 2))),
        "ay_meas_wd_rms": weighted_rms(a_y_meas, dt, "Wd", T_SKIP),
        **road_holding(result, p),
        **result.info,
    }


def non_finite_signals(result: Result) -> list[str]:
    """``"name = value from t = ... s"`` of every column holding NaN or infinity, by the
    time it first does (the first is where the run went wrong)."""
    bad = ~np.isfinite(result.values)
    columns = np.flatnonzero(bad.any(axis=0))
    first = bad[:, columns].argmax(axis=0)
    return [f"{result.names[c]} = {float(result.values[k, c])!r} from t = {result.time[k]:g} s"
            for k, c in sorted(zip(first.tolist(), columns.tolist()))]


def finite_metrics(result: Result, p: PlantParams) -> dict:
    """`metrics` of a run with plant parameters ``p`` whose recorded
    signals and metrics are all finite.

    Raises
    ------
    NonFiniteError
        Naming each non-finite signal (with the time it first is) or, for finite signals
        whose metric overflows, the metric.
    """
    problems = non_finite_signals(result)
    if problems:
        raise NonFiniteError(problems)
    values = metrics(result, p)
    problems = [f"metric {k} = {v!r}" for k, v in values.items() if isinstance(v, float) and not math.isfinite(v)]
    if problems:
        raise NonFiniteError(problems)
    return values
