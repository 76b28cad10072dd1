"""The paper's studies as data and code, run on Dask, stored run by run.

Four studies (docs/results.md has their results next to the paper's statements):

- ``frequency-response`` (paper Figs. 3 and 11): antiphase road input to lateral
  acceleration, roll angle and yaw rate, from the linear model, with the exact
  front-to-rear delay and with its 3rd-order Pade approximation;
- ``damping`` (Fig. 8): the passive grid C_f x C_r, Wk-weighted vertical RMS on the
  coordinate-phase road, Wd-weighted lateral RMS on the antiphase road, and their sum;
- ``kw2`` (Fig. 14): the weight gain K_w2 swept for the designs with and without the
  suspension model, each synthesised and co-simulated on the antiphase road;
- ``comparison`` (Figs. 16-18): passive and both H-infinity designs on both roads.

Each study is a frozen dataclass (its parameters; ``quick()`` gives a small version)
with ``runs()``, the full parameter sets of its co-simulations, and ``report()``, which
turns their records into numbers, figures and a summary. `execute` runs every missing
record as a Dask task -- each synthesis and each co-simulation is one task; the FMUs
load inside the worker processes -- and stores each record as it finishes
(`harness.studies.store`), so an interrupted study resumes where it stopped. A failed run is
stored with its error and does not stop the others; on resume it is *not* retried
(its failure is a result: the same parameters fail the same way) unless
``--retry-failed`` is given. ``bench`` measures the throughput of study runs on 1 and 2
workers (docs/performance.md). The command line is `add_arguments` and `run`, for
``python -m harness study`` and ``python -m harness.studies``.

Command line::

    python -m harness.studies damping --out out/damping            # local cluster, one worker per core
    python -m harness.studies kw2 --out out/kw2 --quick --workers 2
    python -m harness.studies damping --out out/damping --scheduler tcp://10.0.0.5:8786
    python -m harness.studies bench --out out/bench --doc docs/performance.md
"""
from __future__ import annotations

import argparse
import hashlib
import logging
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass, field, replace
from datetime import datetime, timezone
from multiprocessing import get_context
from pathlib import Path
from typing import ClassVar

import control
import dask
import numpy as np
from distributed import Client, LocalCluster, as_completed
from matplotlib.figure import Figure      # no pyplot: PNGs through Agg, no display, no global state
from scipy.stats import spearmanr
from tqdm import tqdm

from semiactive import synthesis
from semiactive.domain import DEFAULT_SPEED, FADE_IN, STEP
from semiactive.iso2631 import weighting_gain
from semiactive.parameters import PlantParams
from semiactive.road import displacement_psd
from semiactive.vehicle import passive_model

from harness import compare, runner
from harness.paths import DEFAULT_FMUS, ROOT, SCENARIOS_DIR
from harness.definition.config import read_toml
from harness.engine.results import T_SKIP, NonFiniteError, finite_metrics
from harness.definition.scenario import Scenario
from harness.engine.files import finite_or_none, output_dir, write_atomic, write_json
from harness.studies.store import FAILED, OK, RunStore, run_key

log = logging.getLogger(__name__)

#: Signals each co-simulation records besides the metric signals (a_z, a_y).
ROLL_SIGNALS = ("plant.a_phi", "plant.phi")


# -- Run specifications -------------------------------------------------------------------

def scenario_data(phase: str, duration: float, *, design: str = "passive", speed: float = DEFAULT_SPEED,
                  seed: int = 1, road_class: str = "C", **plant) -> dict:
    """A scenario of the harness (``scenarios/*.toml`` as a dict) with every plant parameter.

    All plant parameters are written out, not only the changed ones, so the scenario is
    the run's full parameter set: a changed default in ``semiactive.parameters`` changes
    its key and the run is redone.

    Parameters
    ----------
    phase : str
        "coordinate" or "antiphase" (paper Fig. 5).
    duration : float
        s.
    design : str
        Controller design; "passive" runs on the system road + plant.
    speed : float
        m/s.
    seed : int
        Road seed.
    road_class : str
        ISO 8608 class.
    **plant
        Plant parameters by flat name (``C_f``, ``use_suspension_model``, ...).
    """
    values = PlantParams().with_values(**plant).flat()
    del values["V"]
    return {"system": "road_plant" if design == "passive" else "closed_loop", "design": design,
            "speed": float(speed), "duration": float(duration), "step": STEP,
            "road": {"phase": phase, "class": road_class, "seed": int(seed), "fade_in": FADE_IN},
            "plant": {k: (v if isinstance(v, bool) else float(v)) for k, v in values.items()},
            "record": {"variables": list(ROLL_SIGNALS)}}


def cosim_spec(scenario: dict, synthesis: dict | None = None) -> dict:
    """A co-simulation run: a scenario, and the synthesis whose controller it runs (or None:
    the design built into the controller FMU, or passive)."""
    return {"kind": "cosim", "scenario": scenario, "synthesis": synthesis}


def synthesis_spec(design: str, K_w2: float, V: float = DEFAULT_SPEED, dt: float = STEP) -> dict:
    """An H-infinity synthesis run (`semiactive.synthesis.synthesize`).

    Besides the arguments, the spec holds what else decides the controller: the weight
    shapes (``synthesis.SHAPES``) and ``source``, the SHA-256 of the model package's
    source (the synthesis's constants and the design model are code), so that a change
    of either changes the run's key.
    """
    package = Path(synthesis.__file__).parent
    source = hashlib.sha256(b"".join(p.read_bytes() for p in sorted(package.glob("*.py")))).hexdigest()
    return {"kind": "synthesis", "design": design, "K_w2": float(K_w2), "V": float(V), "dt": dt,
            "shapes": asdict(synthesis.SHAPES), "source": source}


# -- Tasks (run in the Dask workers) ------------------------------------------------------

class UpstreamError(RuntimeError):
    """The synthesis a co-simulation needs failed."""


def run_one(scenario: dict, fmu_dir, controller_fmu=None) -> dict:
    """Co-simulate one scenario through the FMUs and return its metrics.

    Parameters
    ----------
    scenario : dict
        Scenario data (`scenario_data`).
    fmu_dir : str or Path
        Directory with Road.fmu, VehiclePlant.fmu and HinfController.fmu.
    controller_fmu : str or Path, optional
        A controller FMU to use instead of ``fmu_dir``'s (one built by `controller_fmu`).

    Returns
    -------
    dict
        The harness's metrics (``az_wk_rms``, ``ay_wd_rms``, ``az_rms``, ``ay_rms``,
        ``steps``, ``wall_time_s``, ``step_time_s``) and the RMS of the roll acceleration
        ``a_phi_rms`` [rad/s^2] and of the roll angle ``phi_rms`` [rad] after `T_SKIP`.

    Raises
    ------
    NonFiniteError
        If a recorded signal or a metric is NaN or infinite (the run fails: its record
        names the signal and the time it went non-finite).
    """
    s = Scenario.from_data(scenario, "study run")
    with tempfile.TemporaryDirectory(prefix="study_fmus_") as tmp:
        if controller_fmu is not None:
            for name in ("Road.fmu", "VehiclePlant.fmu"):
                os.symlink(Path(fmu_dir, name).resolve(), Path(tmp, name))
            os.symlink(Path(controller_fmu).resolve(), Path(tmp, runner.CONTROLLER_FMU))
            fmu_dir = tmp
        result = runner.run(s, fmu_dir)
    values = finite_metrics(result)
    skip = int(round(T_SKIP / result.step))
    roll = {f"{n.split('.')[1]}_rms": float(np.sqrt(np.mean(result[n][skip:] ** 2))) for n in ROLL_SIGNALS}
    overflow = [f"metric {k} = {v!r}" for k, v in roll.items() if not math.isfinite(v)]
    if overflow:
        raise NonFiniteError(overflow)
    return {**values, **roll}


def controller_fmu(controller, dest: Path) -> Path:
    """Build ``dest/HinfController.fmu`` carrying one synthesised design under its name.

    The controller FMU carries its designs as data (build_fmu.py); a swept design is
    shipped the same way, one FMU per design, so the co-simulation runs exactly the FMU a
    user would get. pythonfmu's builder runs in a fresh interpreter: in a process that
    has loaded a pythonfmu FMU (a Dask worker), ``import pythonfmu`` yields the copy
    embedded in that FMU, which has no binaries to package. Then, as build_fmu.build
    does, the Linux binary becomes the project's loader (build_fmu.install_loader, which
    needs no pythonfmu). Written atomically.

    Raises
    ------
    RuntimeError
        If the build fails (with pythonfmu's output).
    """
    sources = ROOT / "fmu_src"
    with tempfile.TemporaryDirectory(prefix="controller_fmu_") as tmp:
        tmp = Path(tmp)
        shutil.copytree(sources / "semiactive", tmp / "semiactive",
                        ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        (tmp / "controllers").mkdir()
        controller.save(tmp / "controllers" / f"{controller.design}.npz")
        # --no-variable-step: the capability flag build_fmu.py gives HinfController.fmu (OPTIONS)
        build = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(sources / "HinfController.py"),
                                "-d", str(tmp / "fmu"), "--no-variable-step", str(tmp / "semiactive"),
                                str(tmp / "controllers")], capture_output=True, text=True)
        if build.returncode:
            raise RuntimeError(f"pythonfmu build of the controller FMU failed:\n{build.stdout}{build.stderr}")
        if str(ROOT) not in sys.path:
            sys.path.insert(0, str(ROOT))
        from build_fmu import install_loader     # the binary every FMU of the project ships
        install_loader(tmp / "fmu" / "HinfController.fmu")
        dest.mkdir(parents=True, exist_ok=True)
        staged = dest / ".HinfController.fmu.tmp"
        shutil.copyfile(tmp / "fmu" / "HinfController.fmu", staged)
        os.replace(staged, dest / "HinfController.fmu")
    return dest / "HinfController.fmu"


def synthesize_run(spec: dict, fmu_dir, out_dir, upstream=None) -> dict:
    """Synthesise the spec's controller, check its loop, and build its FMU under ``out_dir``.

    Returns
    -------
    dict
        ``gamma``, ``gamma_opt``, ``order``, ``loop_radius`` (largest |z| of the discrete
        loop with the plant with the suspension model), the continuous controller's own
        poles: ``fastest_pole_hz`` (largest |s| / 2 pi) and ``unstable_poles`` (Re s > 0),
        ``fmu`` (the controller FMU, relative to ``out_dir``) and ``synthesis_s``.
    """
    start = time.perf_counter()
    controller = synthesis.synthesize(spec["design"], spec["K_w2"], V=spec["V"], dt=spec["dt"])
    elapsed = time.perf_counter() - start
    loop = synthesis.closed_loop_poles(controller, PlantParams(V=spec["V"]))
    own = np.linalg.eigvals(controller.A_c)
    fmu = controller_fmu(controller, Path(out_dir) / "controllers" / run_key(spec))
    return {"gamma": controller.gamma, "gamma_opt": controller.gamma_opt, "order": controller.order,
            "loop_radius": float(np.abs(loop).max()), "fastest_pole_hz": float(np.abs(own).max() / (2 * np.pi)),
            "unstable_poles": int((own.real > 0).sum()), "fmu": str(fmu.relative_to(out_dir)),
            "synthesis_s": elapsed}


def cosim_run(spec: dict, fmu_dir, out_dir, upstream: dict | None = None) -> dict:
    """Co-simulate a cosim spec, with the controller of its synthesis record ``upstream``."""
    if upstream is None:
        return run_one(spec["scenario"], fmu_dir)
    if upstream["status"] != OK:
        error = upstream["error"]
        raise UpstreamError(f"synthesis {upstream['key'][:12]} failed: {error['type']}: {error['message']}")
    return run_one(spec["scenario"], fmu_dir, Path(out_dir) / upstream["result"]["fmu"])


def compare_run(spec: dict, fmu_dir, out_dir, upstream=None) -> dict:
    """The harness's comparison (`harness.compare.compare`) into ``out_dir``: its metrics table."""
    return compare.compare(out_dir, fmu_dir, spec["duration"], spec["seed"])


#: The task of each spec kind; called as ``task(spec, fmu_dir, out_dir, upstream)``.
TASKS = {"synthesis": synthesize_run, "cosim": cosim_run, "compare": compare_run}


def attempt(task, spec: dict, fmu_dir: str, out_dir: str, upstream: dict | None) -> dict:
    """Run ``task(spec, fmu_dir, out_dir, upstream)`` (one of `TASKS`) and return its record.

    The record holds the spec, ``status`` and the ``result`` or, if the task raised, the
    ``error`` (type, message, traceback), the run time, the worker (host:pid) and the FMU
    directory it was given.
    """
    start = time.perf_counter()
    try:
        outcome = {"status": OK, "result": task(spec, fmu_dir, out_dir, upstream)}
    except Exception as error:       # recorded with its type, message and traceback
        outcome = {"status": FAILED, "error": error_info(error)}
    return record(spec, **outcome, elapsed_s=time.perf_counter() - start,
                  worker=f"{socket.gethostname()}:{os.getpid()}", fmu_dir=fmu_dir)


def error_info(error: BaseException) -> dict:
    return {"type": type(error).__name__, "message": str(error),
            "traceback": "".join(traceback.format_exception(error))}


def record(spec: dict, **fields) -> dict:
    return {"key": run_key(spec), "spec": spec, **fields,
            "finished": datetime.now(timezone.utc).isoformat(timespec="seconds")}


# -- Execution ----------------------------------------------------------------------------

@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None):
    """A Dask client: on the cluster at ``scheduler``, else on a new local cluster of
    ``workers`` (default one per core) single-threaded worker processes."""
    if scheduler:
        with Client(scheduler) as client:
            yield client
        return
    with LocalCluster(n_workers=workers or os.cpu_count(), threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        yield client


@dataclass
class Execution:
    """What `execute` did (or has done so far): the records by key and the counts.

    ``planned`` is the number of runs asked for, syntheses included; ``records`` holds
    the finished ones, ``reused`` of them from the store and ``executed`` run now.
    """

    records: dict[str, dict] = field(default_factory=dict)
    reused: int = 0
    executed: int = 0
    wall_s: float = 0.0
    planned: int = 0

    def get(self, spec: dict) -> dict:
        return self.records[run_key(spec)]

    def value(self, spec: dict, name: str) -> float:
        """A result value of a run, NaN if the run failed."""
        r = self.get(spec)
        return float(r["result"][name]) if r["status"] == OK else math.nan

    @property
    def failures(self) -> list[dict]:
        return [{"key": r["key"], "spec": r["spec"], "error": {k: r["error"][k] for k in ("type", "message")}}
                for r in self.records.values() if r["status"] != OK]


def execute(specs, out_dir, client, fmu_dir, *, retry_failed: bool = False, label: str = "runs",
            progress: bool = True, on_record=None) -> Execution:
    """Run every spec without a stored record as a Dask task; store each record as it finishes.

    The syntheses the co-simulations need are added (and run first: a co-simulation task
    depends on its synthesis task). Tasks receive paths, never FMU objects: the FMUs load
    inside the worker processes, and every worker must see ``fmu_dir`` and ``out_dir``.
    A stored record that is unreadable or not its run's is set aside and the run done
    again; a result the store cannot hold (NaN) is stored as a failed run
    (`harness.studies.store.RunStore`), so one bad run never stops the others.

    Parameters
    ----------
    specs : iterable of dict
        Co-simulation (`cosim_spec`) and synthesis (`synthesis_spec`) specs.
    out_dir : str or Path
        The study directory (records in ``out_dir/runs``, controller FMUs in
        ``out_dir/controllers``).
    client : distributed.Client
    fmu_dir : str or Path
    retry_failed : bool
        Run again the specs whose stored record is a failure.
    label : str
        Progress-bar label.
    progress : bool
        Show a tqdm progress bar over the finished runs.
    on_record : callable, optional
        Called with the `Execution` so far once the stored records are read and after
        every record stored (`run_study` writes the progress to ``study.json``).

    Returns
    -------
    Execution
    """
    start = time.perf_counter()
    out_dir, fmu_dir = Path(out_dir).resolve(), str(Path(fmu_dir).resolve())
    store, done = RunStore(out_dir), Execution()
    wanted = {}
    for spec in specs:
        if spec.get("synthesis"):
            wanted.setdefault(run_key(spec["synthesis"]), spec["synthesis"])
    for spec in specs:
        wanted.setdefault(run_key(spec), spec)
    done.planned = len(wanted)

    futures, submitted = {}, {}
    for key, spec in wanted.items():        # syntheses first: co-simulations depend on them
        stored = store.get(spec)
        if stored and (stored["status"] == OK or not retry_failed):
            done.records[key] = stored
            done.reused += 1
            continue
        needs = spec.get("synthesis") and run_key(spec["synthesis"])
        upstream = submitted.get(needs) or done.records.get(needs)
        future = client.submit(attempt, TASKS[spec["kind"]], spec, fmu_dir, str(out_dir), upstream, pure=False)
        futures[future], submitted[key] = spec, future

    log.info("%s: %d stored, %d to run", label, done.reused, len(futures))
    if on_record:
        on_record(done)
    bar = tqdm(as_completed(futures), total=len(futures), desc=label, unit="run", disable=not progress,
               smoothing=0.1)
    for future in bar:
        spec = futures[future]
        if future.status == "finished":
            rec = future.result()
        else:                       # the task did not return: e.g. its worker died (KilledWorker)
            rec = record(spec, status=FAILED, error=error_info(future.exception()))
        rec = store.put(rec)            # as stored: a result JSON cannot hold becomes a failure
        done.records[rec["key"]] = rec
        done.executed += 1
        if rec["status"] != OK:
            bar.write(f"{label}: run {rec['key'][:12]} failed: {_brief(rec['error'])}")
        if on_record:
            done.wall_s = time.perf_counter() - start
            on_record(done)
    done.wall_s = time.perf_counter() - start
    return done


# -- Studies ------------------------------------------------------------------------------

def _brief(error: dict) -> str:
    """"Type: first line of the message" of an error record."""
    return f"{error['type']}: {(error['message'].splitlines() or [''])[0]}"


def _json_floats(values):
    """Nested lists of floats with None for NaN (JSON has no NaN)."""
    return np.where(np.isfinite(values), values, None).tolist()


def _figure(rows: int, cols: int, figsize, sharex: bool = False) -> tuple[Figure, np.ndarray]:
    """A figure (saved with ``fig.savefig``) and its axes as a flat array."""
    fig = Figure(figsize=figsize, layout="tight")
    return fig, fig.subplots(rows, cols, squeeze=False, sharex=sharex).ravel()


RESPONSE_OUTPUTS = {"a_y": ("lateral acceleration", "(m/s²)/m"), "phi": ("roll angle", "rad/m"),
                    "gamma": ("yaw rate", "(rad/s)/m")}


def antiphase_response(p: PlantParams, f_hz, delay: str = "exact", pade_order: int = 3) -> dict:
    """Frequency response of the passive vehicle to the antiphase road (paper Eq. 7).

    The input is z_r1 = -z_r2 = w, z_r3 = -z_r4 = D(s) w with D = e^{-sL/V} ("exact") or
    its Pade approximation of ``pade_order`` ("pade", `control.pade`).

    Parameters
    ----------
    p : PlantParams
    f_hz : array_like
        Frequencies [Hz].
    delay : str
        "exact" or "pade".
    pade_order : int

    Returns
    -------
    dict of ndarray
        Complex responses per unit road height w [m] of ``a_y`` [m/s^2], ``phi`` [rad]
        and ``gamma`` [rad/s].
    """
    lin = passive_model(p).select(inputs=[f"z_r{i}" for i in (1, 2, 3, 4)], outputs=list(RESPONSE_OUTPUTS))
    s = 2j * np.pi * np.asarray(f_hz, dtype=float)
    tau = p.vehicle.wheelbase / p.V
    if delay == "exact":
        d = np.exp(-s * tau)
    elif delay == "pade":
        num, den = control.pade(tau, pade_order)
        d = np.polyval(num, s) / np.polyval(den, s)
    else:
        raise ValueError(f"delay={delay!r} is not allowed; allowed: exact, pade")
    u = np.stack([np.ones_like(d), -np.ones_like(d), d, -d], axis=-1)       # (n_f, 4)
    n = lin.A.shape[0]
    x = np.linalg.solve(s[:, None, None] * np.eye(n) - lin.A, (lin.B @ u.T).T[..., None])[..., 0]
    y = x @ lin.C.T + u @ lin.D.T
    return {name: y[:, i] for i, name in enumerate(lin.outputs)}


def _zero(h) -> bool:
    """True for a response that is zero up to rounding (|h| < 1e-9 per metre of road)."""
    return bool(np.abs(h).max() < 1e-9)


def road_rms(h, f_hz, V: float, road_class: str = "C", weight: str | None = None) -> float:
    """RMS of a response to an ISO 8608 road, from its frequency response per metre of road.

    The road height w has the one-sided displacement PSD G(f) = Gd(f/V)/V [m²/Hz]
    (notes §4); the RMS is sqrt(∫ |W(f) h(f)|² G(f) df) over the frequencies ``f_hz``
    (trapezoidal rule), the value a long simulation on that road approaches.

    Parameters
    ----------
    h : array_like
        Complex response per metre of road height at ``f_hz``.
    f_hz : array_like
        Increasing frequencies [Hz].
    V : float
        m/s.
    road_class : str
        ISO 8608 class.
    weight : str, optional
        ISO 2631-1 weighting ("Wd", "Wk", band-limited, as in the co-simulations'
        metrics) applied to the response.
    """
    f = np.asarray(f_hz, dtype=float)
    gain = np.abs(h) * (weighting_gain(weight, f) if weight else 1.0)
    return float(np.sqrt(np.trapezoid(gain ** 2 * displacement_psd(f / V, road_class) / V, f)))


def pade_phase_limit_hz(tau: float, order: int) -> float:
    """Hz at which the exact delay e^{-s tau} lags order·π, the most phase lag an
    order-``order`` Padé approximation (an all-pass with ``order`` poles) can give."""
    return order / (2 * tau)


def wheel_hop_hz(p: PlantParams) -> float:
    """Hz, the lower uncoupled wheel-hop frequency sqrt((K_t + K)/M_t) / 2 pi of the axles."""
    v = p.vehicle
    return min(math.sqrt((v.K_t + K) / v.M_t) for K in (v.K_f, v.K_r)) / (2 * math.pi)


@dataclass(frozen=True)
class FrequencyResponse:
    """Paper Figs. 3 and 11: antiphase road -> a_y, phi, gamma, exact delay and Pade.

    A linear-model computation (no co-simulation): the passive design model at each
    speed, with and without the suspension model, with both delay models. Besides the
    magnitude comparison: the phase lag of the delay itself (exact vs Pade, the bottom
    panel of Fig. 11) and the RMS of each response on the ISO 8608 road (`road_rms`),
    exact vs Pade.
    """

    name: ClassVar[str] = "frequency-response"
    speeds: tuple[float, ...] = (33.3, 16.7)   # m/s: Fig. 3 at 120 km/h, Fig. 11 at 60 km/h
    f_min: float = 0.1                         # Hz
    f_max: float = 30.0                        # Hz
    points: int = 600                          # log-spaced frequencies
    pade_order: int = 3                        # Sec. 3.1
    agree_db: float = 1.0                      # dB: "almost the same" (Fig. 11) when within this
    road_class: str = "C"                      # ISO 8608 road of the RMS comparison (Sec. 2.3)
    phase_deg: float = 10.0                    # deg: Padé phase error listed when it first exceeds this

    def quick(self) -> "FrequencyResponse":
        return replace(self, points=120)

    def runs(self) -> list[dict]:
        return []

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        f = np.geomspace(self.f_min, self.f_max, self.points)
        curves, results = {}, {"f_hz": f.tolist(), "curves": {}, "pade_vs_exact": {}}
        for V in self.speeds:
            for susp in (True, False):
                p = PlantParams(V=V, use_suspension_model=susp)
                for delay in ("exact", "pade"):
                    r = antiphase_response(p, f, delay, self.pade_order)
                    curves[V, susp, delay] = r
                    results["curves"][f"V={V:g} susp={susp} delay={delay}"] = {
                        name: {"magnitude": np.abs(h).tolist(), "peak": float(np.abs(h).max()),
                               "peak_hz": None if _zero(h) else float(f[np.argmax(np.abs(h))])}
                        for name, h in r.items()}
        f_hop = wheel_hop_hz(PlantParams())
        results["wheel_hop_hz"] = f_hop
        rows = []
        for V in self.speeds:
            for susp in (True, False):
                for name in RESPONSE_OUTPUTS:
                    exact, pade = np.abs(curves[V, susp, "exact"][name]), np.abs(curves[V, susp, "pade"][name])
                    if _zero(exact):   # gamma without the suspension model: no road -> yaw path
                        entry = {"identically_zero": True}
                    else:
                        db = np.abs(20 * np.log10(pade / exact))
                        below = f < f_hop
                        off = np.flatnonzero(db > self.agree_db)
                        entry = {"max_db_below_wheel_hop": float(db[below].max()),
                                 "max_db": float(db.max()),
                                 "agree_up_to_hz": float(f[off[0]]) if off.size else self.f_max}
                        rows.append(f"| {V:g} | {'with' if susp else 'without'} | {name} | "
                                    f"{entry['max_db_below_wheel_hop']:.2f} | {entry['agree_up_to_hz']:.2f} |")
                    results["pade_vs_exact"][f"V={V:g} susp={susp} {name}"] = entry

        # What a simulation on the ISO road gives: RMS of each response, exact delay vs Padé.
        rms_outputs = {"a_y": ("a_y", None), "a_y Wd": ("a_y", "Wd"), "phi": ("phi", None),
                       "gamma": ("gamma", None)}
        results["road_rms"], rms_rows = {}, []
        for V in self.speeds:
            for susp in (True, False):
                cells = []
                for label, (name, weight) in rms_outputs.items():
                    exact, pade = (road_rms(curves[V, susp, delay][name], f, V, self.road_class, weight)
                                   for delay in ("exact", "pade"))
                    none = _zero(curves[V, susp, "exact"][name])
                    entry = {"exact": exact, "pade": pade,
                             "difference_percent": None if none else 100 * (pade / exact - 1)}
                    results["road_rms"][f"V={V:g} susp={susp} {label}"] = entry
                    cells.append("0 (none)" if none else
                                 f"{exact:.4g} / {pade:.4g} ({entry['difference_percent']:+.2f} %)")
                rms_rows.append(f"| {V:g} | {'with' if susp else 'without'} | " + " | ".join(cells) + " |")

        # The delay itself: the Padé approximation is an exact all-pass, its phase lag is bounded.
        phase, fd = {}, np.geomspace(self.f_min, self.f_max, 20 * self.points)
        for V in self.speeds:
            tau = PlantParams(V=V).vehicle.wheelbase / V
            num, den = control.pade(tau, self.pade_order)
            d = np.polyval(num, 2j * np.pi * fd) / np.polyval(den, 2j * np.pi * fd)
            lag_pade = -np.unwrap(np.angle(d))
            err = np.degrees(2 * np.pi * fd * tau - lag_pade)
            off = np.flatnonzero(np.abs(err) > self.phase_deg)
            phase[V] = (tau, num, den)
            results.setdefault("delay", {})[f"V={V:g}"] = {
                "tau_s": tau, "phase_error_exceeds_deg": self.phase_deg,
                "phase_error_exceeds_at_hz": float(fd[off[0]]) if off.size else None,
                "pade_max_lag_deg": 180.0 * self.pade_order,
                "exact_lag_reaches_pade_max_at_hz": pade_phase_limit_hz(tau, self.pade_order),
                "exact_lag_at_wheel_hop_deg": float(360 * f_hop * tau),
                "pade_lag_at_wheel_hop_deg": float(np.degrees(np.interp(f_hop, fd, lag_pade)))}

        for V, title, pairs in ((self.speeds[0], "fig3", [((True, "exact"), "with suspension model"),
                                                          ((False, "exact"), "without suspension model")]),
                                (self.speeds[-1], "fig11", [((True, "exact"), "exact delay"),
                                                            ((True, "pade"), f"Padé order {self.pade_order}")])):
            fig, axes = _figure(4 if title == "fig11" else 3, 1, (6.5, 10.5 if title == "fig11" else 8),
                                sharex=True)
            for ax, (name, (label, unit)) in zip(axes, RESPONSE_OUTPUTS.items()):
                for (susp, delay), legend in pairs:
                    h = curves[V, susp, delay][name]
                    if _zero(h):
                        ax.plot([], [], label=f"{legend}: 0")
                    else:
                        ax.loglog(f, np.abs(h), label=legend)
                ax.axvline(f_hop, color="0.6", lw=0.8, ls=":")
                ax.set_ylabel(f"|{name}/w| [{unit}]")
                ax.set_title(f"{label}, V = {V:g} m/s", fontsize=9)
                ax.grid(True, which="both", lw=0.3)
                ax.legend(fontsize=8)
            if title == "fig11":     # the delay's phase lag, which the Padé approximation must follow
                ax = axes[-1]
                tau, num, den = phase[V]
                s = 2j * np.pi * f
                ax.semilogx(f, np.degrees(2 * np.pi * f * tau), label="exact delay")
                ax.semilogx(f, np.degrees(-np.unwrap(np.angle(np.polyval(num, s) / np.polyval(den, s)))),
                            label=f"Padé order {self.pade_order}")
                ax.axhline(180 * self.pade_order, color="0.4", lw=0.8, ls="--",
                           label=f"{180 * self.pade_order}°: Padé's largest lag")
                ax.axvline(f_hop, color="0.6", lw=0.8, ls=":")
                ax.set_ylim(0, 2 * 180 * self.pade_order)
                ax.set_ylabel("phase lag [deg]")
                ax.set_title(f"front-to-rear delay L/V = {tau:.3f} s", fontsize=9)
                ax.grid(True, which="both", lw=0.3)
                ax.legend(fontsize=8)
            axes[-1].set_xlabel("frequency [Hz] (dotted: wheel hop)")
            fig.savefig(out / f"{title}_antiphase_response.png", dpi=110)

        def peak(V, susp, name):
            c = results["curves"][f"V={V:g} susp={susp} delay=exact"][name]
            return "0 (none)" if c["peak_hz"] is None else f"{c['peak']:.3g} at {c['peak_hz']:.2f}"

        peaks = [f"| {V:g} | {'with' if susp else 'without'} | "
                 + " | ".join(peak(V, susp, n) for n in RESPONSE_OUTPUTS) + " |"
                 for V in self.speeds for susp in (True, False)]
        summary = "\n".join([
            "Antiphase road z_r1 = -z_r2 = w, z_r3 = -z_r4 = e^{-sL/V} w; passive design model "
            f"(C_f = {PlantParams().damper.C_f:g}, C_r = {PlantParams().damper.C_r:g} N s/m). "
            "Figures: `fig3_antiphase_response.png` (exact delay, with/without suspension model), "
            "`fig11_antiphase_response.png` (exact delay vs Padé).", "",
            "Largest response (exact delay) per metre of road, at frequency [Hz]:", "",
            "| V [m/s] | suspension model | " + " | ".join(RESPONSE_OUTPUTS) + " |",
            "|---|---|" + "---|" * len(RESPONSE_OUTPUTS), *peaks, "",
            f"Padé order {self.pade_order} vs exact delay (wheel hop at {f_hop:.1f} Hz): largest "
            f"|difference| of the magnitude below the wheel hop, and the frequency up to which it stays "
            f"within {self.agree_db:g} dB:", "",
            "| V [m/s] | suspension model | output | max dB below wheel hop | within "
            f"{self.agree_db:g} dB up to [Hz] |", "|---|---|---|---|---|", *rows, "",
            f"The delay (`fig11_antiphase_response.png`, bottom): the Padé approximation has |D| = 1 "
            f"and at most {180 * self.pade_order}° of lag; its phase is off by more than "
            f"{self.phase_deg:g}° from "
            + ", ".join(f"{d['phase_error_exceeds_at_hz']:.2f} Hz at {V}" for V, d in
                        ((k.split('=')[1] + " m/s", d) for k, d in results["delay"].items()))
            + f"; the exact delay's lag reaches {180 * self.pade_order}° at "
            + ", ".join(f"{d['exact_lag_reaches_pade_max_at_hz']:.2f} Hz at {k.split('=')[1]} m/s"
                        for k, d in results["delay"].items()) + ".", "",
            f"RMS on the ISO 8608 class {self.road_class} antiphase road ({self.f_min:g}–{self.f_max:g} Hz, "
            "from |response|² × road PSD; a_y Wd: ISO 2631-1 Wd-weighted), exact delay / Padé "
            "(difference):", "",
            "| V [m/s] | suspension model | " + " | ".join(f"{k} [{u}]" for k, u in (
                ("a_y", "m/s²"), ("a_y Wd", "m/s²"), ("phi", "rad"), ("gamma", "rad/s"))) + " |",
            "|---|---|---|---|---|---|", *rms_rows, "",
            "Without the suspension model the road does not reach the tire slip, so the yaw rate is "
            "identically zero and a_y is the roll term -H_r d²phi/dt² of Eq. 8 alone."])
        return results, summary


@dataclass(frozen=True)
class Damping:
    """Paper Fig. 8: passive damping grid C_f x C_r on ride and lateral comfort.

    At every grid point two co-simulations of the passive vehicle: the coordinate-phase
    road gives the Wk-weighted vertical RMS, the antiphase road the Wd-weighted lateral
    RMS; the design minimises their sum. The paper's design point is run as well.
    """

    name: ClassVar[str] = "damping"
    c_lo: float = 500.0          # N s/m
    c_hi: float = 5000.0         # N s/m
    spacing: float = 250.0       # N s/m
    duration: float = 20.0       # s
    speed: float = DEFAULT_SPEED  # m/s (Sec. 3.4)
    seed: int = 1
    paper: tuple[float, float] = (2000.0, 1300.0)   # Sec. 2.3: C_f, C_r
    near: float = 1.0            # %: grid points this close to the minimum of the sum are listed

    def quick(self) -> "Damping":
        return replace(self, c_lo=1000.0, c_hi=3000.0, spacing=1000.0, duration=4.0)

    @property
    def values(self) -> np.ndarray:
        n = int(round((self.c_hi - self.c_lo) / self.spacing)) + 1
        return self.c_lo + self.spacing * np.arange(n)

    def spec(self, C_f: float, C_r: float, phase: str) -> dict:
        return cosim_spec(scenario_data(phase, self.duration, speed=self.speed, seed=self.seed,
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
            results[name] = _json_floats(g)
            if np.isfinite(g).any():
                i, j = np.unravel_index(np.nanargmin(g), g.shape)
                minima[name] = {"C_f": float(c[i]), "C_r": float(c[j]), "value": float(g[i, j])}
        results["minimum"] = minima
        az, ay, total = self._values(runs, *self.paper)
        results["paper_point"] = {"C_f": self.paper[0], "C_r": self.paper[1], "az_wk_rms": az,
                                  "ay_wd_rms": ay, "sum": total}
        if "sum" in minima:
            best = minima["sum"]["value"]
            results["paper_point"]["sum_above_minimum_percent"] = 100 * (total / best - 1)
            near = np.argwhere(grids[..., 2] <= (1 + self.near / 100) * best)
            results["sum_within_near_percent"] = {"percent": self.near,
                                                  "points": [[float(c[i]), float(c[j])] for i, j in near]}

        fig, axes = _figure(1, 3, (14, 4.3))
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

        lines = [f"Passive damping grid C_f, C_r = {c[0]:g} ... {c[-1]:g} N s/m, spacing {self.spacing:g} "
                 f"({len(c)}x{len(c)} points, 2 co-simulations each), {self.duration:g} s at "
                 f"{self.speed:g} m/s, ISO 8608 class C, seed {self.seed}; RMS after {T_SKIP:g} s. "
                 "Figure: `fig8_damping_contours.png`.", "",
                 "| quantity | minimum at C_f, C_r [N s/m] | minimum [m/s²] | at the paper's 2000, 1300 [m/s²] |",
                 "|---|---|---|---|"]
        for name, value in zip(names, (az, ay, total)):
            if name in minima:
                m = minima[name]
                lines.append(f"| {name} | {m['C_f']:g}, {m['C_r']:g} | {m['value']:.4f} | {value:.4f} |")
        if "sum" in minima:
            near = results["sum_within_near_percent"]["points"]
            lines += ["", f"The paper's design point is {results['paper_point']['sum_above_minimum_percent']:.1f} % "
                          f"above the grid minimum of the sum; {len(near)} grid points are within {self.near:g} % "
                          f"of it (C_f {min(p[0] for p in near):g} ... {max(p[0] for p in near):g}, "
                          f"C_r {min(p[1] for p in near):g} ... {max(p[1] for p in near):g} N s/m)."]
        return results, "\n".join(lines)


@dataclass(frozen=True)
class Kw2:
    """Paper Fig. 14: the lateral-acceleration weight K_w2 swept for both designs.

    Each (design, K_w2) is synthesised (a Dask task) and its controller co-simulated with
    the plant with the suspension model on the antiphase road. Roll is measured by the
    RMS of the roll acceleration (the paper's "rolling acceleration"); the roll-angle RMS
    is recorded too. The passive vehicle is the reference.
    """

    name: ClassVar[str] = "kw2"
    K_w2: tuple[float, ...] = (1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0, 3000.0, 4000.0, 6000.0)
    designs: tuple[str, ...] = ("hinf_susp", "hinf_nosusp")
    duration: float = 20.0       # s
    speed: float = DEFAULT_SPEED  # m/s (Sec. 3.4)
    seed: int = 1

    def quick(self) -> "Kw2":
        return replace(self, K_w2=(1.0, 100.0, 4000.0), duration=4.0)

    def spec(self, design: str, K_w2: float | None) -> dict:
        scenario = scenario_data("antiphase", self.duration, design=design, speed=self.speed, seed=self.seed)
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
            entry = {m: _json_floats(np.array([runs.value(self.spec(d, k), m) for k in self.K_w2])) for m in measures}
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

        fig, axes = _figure(1, 2, (11, 4.2))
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

        header = "| K_w2 | " + " | ".join(f"{d} {m}" for d in self.designs for m in ("a_phi_rms", "ay_wd_rms", "γ")) + " |"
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


@dataclass(frozen=True)
class Comparison:
    """Paper Figs. 16-18: passive and both H-infinity designs on both roads.

    One task: the harness's comparison (`harness.compare.compare`), which writes the
    figures ``time_histories.png``, ``lissajous.png``, ``psd.png`` and ``metrics.md``
    into the study directory. Its spec holds the paper scenarios it starts from.
    """

    name: ClassVar[str] = "comparison"
    duration: float = 20.0       # s
    seed: int = 1

    def quick(self) -> "Comparison":
        return replace(self, duration=4.0)

    def runs(self) -> list[dict]:
        return [{"kind": "compare", "duration": self.duration, "seed": self.seed,
                 "scenarios": {road: read_toml(SCENARIOS_DIR / f"paper_{road}.toml") for road in compare.ROADS}}]

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        rec = runs.get(self.runs()[0])
        if rec["status"] != OK:
            return {}, "The comparison failed (see below)."
        table = rec["result"]
        passive = {road: table[road]["passive"] for road in table}
        rows = []
        for road, key in (("coordinate", "az_wk_rms"), ("antiphase", "ay_wd_rms")):
            for design, m in table[road].items():
                rows.append(f"| {road} | {key} | {design} | {m[key]:.4f} | "
                            f"{100 * (m[key] / passive[road][key] - 1):+.1f} % |")
        return table, "\n".join([
            f"{self.duration:g} s per run, seed {self.seed}; figures `time_histories.png` (Fig. 16), "
            "`lissajous.png` (Fig. 17), `psd.png` (Fig. 18); the harness's table in `metrics.md`.", "",
            "| road | metric | design | RMS [m/s²] | vs passive |", "|---|---|---|---|---|", *rows])


STUDIES = {s.name: s for s in (FrequencyResponse, Damping, Kw2, Comparison)}


def run_study(study, out_dir, client, fmu_dir, *, quick: bool = False, retry_failed: bool = False,
              progress: bool = True) -> dict:
    """Run a study: its missing runs on Dask, then ``study.json``, figures and ``summary.md``.

    ``study.json`` and ``summary.md`` are rewritten (atomically) once the stored records
    are read and after every finished run, marked ``"complete": false``, with the counts
    so far and no results: a study killed midway leaves files that describe the runs
    done. At the end they get the results and ``"complete": true``. A non-finite value
    in the results (a failed run's) is written as ``null``.

    Parameters
    ----------
    study : FrequencyResponse, Damping, Kw2 or Comparison
    out_dir : str or Path
        The study directory (resumed if it holds records).
    client : distributed.Client or None
        None for a study without runs (frequency-response).
    fmu_dir : str or Path
    quick : bool
        Recorded in ``study.json``: the study is a ``quick()`` one.
    retry_failed, progress : bool
        As for `execute`.

    Returns
    -------
    dict
        The content of ``study.json``: study, quick, complete, parameters, run counts
        (total, done, ok, failed, reused, executed), timing (``execute_s`` of this
        invocation, ``runs_elapsed_s`` summed over all records), results and failures
        (spec, error type and message).

    Raises
    ------
    OutputError
        If ``out_dir`` is not a writable directory (before any run).
    """
    out = output_dir(out_dir)
    start = time.perf_counter()
    specs = study.runs()

    def write(runs: Execution, results=None, summary: str | None = None) -> dict:
        failures = runs.failures
        done = len(runs.records)
        complete = summary is not None
        doc = {"study": study.name, "quick": quick, "complete": complete, "parameters": asdict(study),
               "runs": {"total": runs.planned, "done": done, "ok": done - len(failures), "failed": len(failures),
                        "reused": runs.reused, "executed": runs.executed},
               "timing": {"execute_s": runs.wall_s, "total_s": time.perf_counter() - start,
                          "runs_elapsed_s": sum(r.get("elapsed_s", 0.0) for r in runs.records.values())},
               "results": finite_or_none(results), "failures": failures}
        write_json(out / "study.json", doc)
        failed = [f"- `{f['key'][:12]}`: {_brief(f['error'])}" for f in failures]
        counts = (f"{done} of {runs.planned} runs done: {doc['runs']['ok']} ok, {len(failures)} failed "
                  f"({runs.reused} reused from {out / 'runs'}, {runs.executed} executed in {runs.wall_s:.1f} s).")
        body = [summary] if complete else [
            "**Incomplete**: the study is running or was interrupted; run the same command again to "
            "finish it (the finished runs are reused)."]
        write_atomic(out / "summary.md", "\n".join([
            f"# Study {study.name}{' (quick)' if quick else ''}{'' if complete else ' (incomplete)'}", "",
            counts, "", *body, *(["", "## Failed runs", "", *failed] if failed else [])]) + "\n")
        return doc

    runs = execute(specs, out, client, fmu_dir, retry_failed=retry_failed, label=study.name,
                   progress=progress, on_record=write) if specs else Execution()
    results, summary = study.report(runs, out)
    return write(runs, results, summary)


# -- Benchmark ----------------------------------------------------------------------------

@contextmanager
def _environ(values: dict):
    """Set environment variables for the block (for child processes it starts)."""
    old = {k: os.environ.get(k) for k in values}
    os.environ.update({k: str(v) for k, v in values.items()})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                del os.environ[k]
            else:
                os.environ[k] = v


def bench(fmu_dir, out_dir, workers=(1, 2), runs: int = 24, repeats: int = 3, duration: float = 10.0,
          progress: bool = False) -> dict:
    """Study throughput (runs per second) on local clusters of 1, 2, ... workers.

    All clusters start first and run one run per worker (imports, FMU loading); then,
    ``repeats`` times, each cluster in turn runs a batch of ``runs`` passive
    co-simulations of ``duration`` s (a damping-study run) into a fresh store. The
    batches of the cluster sizes alternate, so that a load from other processes on the
    machine falls on all sizes alike. Between them the same batches run on plain process
    pools of the same sizes (``concurrent.futures``, the workers' environment, no Dask,
    no store): the machine's own scaling, which bounds what Dask can reach.

    Returns
    -------
    dict
        ``dask`` and ``pool``, each ``workers`` -> ``{"runs_per_s": [...],
        "median_runs_per_s"}``, ``speedup`` (median of the largest size over the smallest)
        and ``paired_speedups`` (the ratio within each repeat); the batch parameters,
        ``cpu_count`` and ``load_average_1min`` after each repeat (other processes' load
        shows there).
    """
    out = Path(out_dir)
    seeds = iter(range(10_000, 10_000_000))
    rates = {kind: {n: [] for n in workers} for kind in ("dask", "pool")}
    load = []

    def specs(n):
        return [cosim_spec(scenario_data("antiphase", duration, seed=next(seeds))) for _ in range(n)]

    def on_dask(client, n, where):
        done = execute(specs(n), where, client, fmu_dir, label="bench", progress=progress)
        if done.failures:
            raise RuntimeError(f"bench run failed: {_brief(done.failures[0]['error'])}")
        return done.wall_s

    def on_pool(pool, n, where):
        start = time.perf_counter()
        batch = specs(n)
        records = list(pool.map(attempt, [cosim_run] * n, batch, [str(fmu_dir)] * n, [str(where)] * n, [None] * n))
        failed = [r for r in records if r["status"] != OK]
        if failed:
            raise RuntimeError(f"bench run failed: {_brief(failed[0]['error'])}")
        return time.perf_counter() - start

    with ExitStack() as stack:
        stores = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="study_bench_")))
        runners = {("dask", n): (on_dask, stack.enter_context(dask_client(workers=n))) for n in workers}
        with _environ(dask.config.get("distributed.nanny.pre-spawn-environ")):  # the pools' workers spawn here
            for n in workers:
                pool = stack.enter_context(ProcessPoolExecutor(n, mp_context=get_context("spawn")))
                runners["pool", n] = (on_pool, pool)
            for (kind, n), (run_batch, target) in runners.items():
                run_batch(target, n, stores / f"{kind}{n}" / "warmup")
        for r in range(repeats):
            for (kind, n), (run_batch, target) in runners.items():
                rates[kind][n].append(runs / run_batch(target, runs, stores / f"{kind}{n}" / f"r{r}"))
            load.append(os.getloadavg()[0])
    first, last = workers[0], workers[-1]
    result = {"runs": runs, "repeats": repeats, "duration_s": duration, "cpu_count": os.cpu_count(),
              "load_average_1min": load}
    for kind, by_size in rates.items():
        medians = {n: float(np.median(r)) for n, r in by_size.items()}
        result[kind] = {"workers": {n: {"runs_per_s": r, "median_runs_per_s": medians[n]} for n, r in by_size.items()},
                        "speedup": medians[last] / medians[first],
                        "paired_speedups": [b / a for a, b in zip(by_size[first], by_size[last])]}
    write_json(out / "bench.json", result)
    return result


def bench_markdown(result: dict) -> str:
    """The "Studies on Dask" section of docs/performance.md for a `bench` result."""
    sizes = list(result["dask"]["workers"])
    labels = {"dask": "Dask `LocalCluster`", "pool": "process pool (no Dask)"}
    rows = [f"| {label} | {n} | {r['median_runs_per_s']:.3f} | {', '.join(f'{x:.3f}' for x in r['runs_per_s'])} |"
            for kind, label in labels.items() for n, r in result[kind]["workers"].items()]

    def speedup(kind):
        r = result[kind]
        return (f"**{r['speedup']:.2f}x** (within each repeat: "
                f"{', '.join(f'{x:.2f}' for x in r['paired_speedups'])})")

    return "\n".join([
        "## Studies on Dask", "",
        f"`python -m harness.studies bench` ({result['cpu_count']} cores): batches of {result['runs']} passive "
        f"road + plant co-simulations of {result['duration_s']:g} s (a damping-study run) on `LocalCluster`s of "
        "single-threaded worker processes, each run a task that loads the FMUs in its worker and whose "
        "record the client stores; between them the same batches on plain `concurrent.futures` process "
        "pools (same worker environment, no Dask, no store), the machine's own scaling. After one "
        f"warm-up run per worker, {result['repeats']} repeats, the sizes alternating within each repeat; "
        "medians reported. The scheduler, the progress bar and the store writes run in the client process "
        "on the same cores.", "",
        "| executor | workers | median runs/s | runs/s of the repeats |", "|---|---|---|---|", *rows, "",
        f"Speed-up {sizes[-1]} over {sizes[0]} worker: Dask {speedup('dask')}; process pool {speedup('pool')}. "
        f"1-min load average after each repeat: {', '.join(f'{x:.1f}' for x in result['load_average_1min'])} "
        f"(the bench itself accounts for up to {sizes[-1]}).", ""])


def update_section(path: Path, text: str, heading: str = "## Studies on Dask") -> None:
    """Put ``text`` (starting with ``heading``) into the markdown file ``path`` in place of
    its section under that heading, or append it; the rest of the file is left as it is."""
    path = Path(path)
    old = path.read_text() if path.exists() else "# Performance\n"
    lines = old.splitlines(keepends=True)
    start = next((i for i, l in enumerate(lines) if l.rstrip() == heading), None)
    if start is None:
        new = old.rstrip("\n") + "\n\n" + text
    else:
        end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
        new = "".join(lines[:start]) + text + ("\n" if end < len(lines) else "") + "".join(lines[end:])
    write_atomic(path, new)


# -- Command line -------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``python -m harness study`` (and ``python -m harness.studies``)."""
    parser.add_argument("name", choices=[*STUDIES, "bench"],
                        help="study to run, or bench: study throughput with 1 and 2 workers")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="study directory: study.json, summary.md, figures, runs/ (resumed if present)")
    parser.add_argument("--quick", action="store_true", help="small version (tests): tiny grids, 4 s runs")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="use the Dask cluster at ADDRESS (tcp://HOST:PORT) instead of a local one")
    parser.add_argument("--workers", type=int, metavar="N",
                        help=f"worker processes of the local cluster (default: one per core, {os.cpu_count()})")
    parser.add_argument("--fmus", type=Path, default=DEFAULT_FMUS, metavar="DIR",
                        help="directory with the FMUs, as seen by the workers (default: build/fmus)")
    parser.add_argument("--retry-failed", action="store_true",
                        help="run again the runs stored as failed (default: keep their failure)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    bench_options = parser.add_argument_group("bench")
    bench_options.add_argument("--runs", type=int, default=24, help="runs per batch (default 24)")
    bench_options.add_argument("--repeats", type=int, default=3, help="batches per cluster size (default 3)")
    bench_options.add_argument("--duration", type=float, default=10.0, help="s per run (default 10)")
    bench_options.add_argument("--doc", type=Path, metavar="FILE",
                               help='write the "Studies on Dask" section of FILE (e.g. docs/performance.md)')


def run(args: argparse.Namespace) -> int:
    """Run ``args.name`` as parsed by `add_arguments`; returns the exit status."""
    if args.scheduler and args.workers:
        raise SystemExit("--workers is for the local cluster; a --scheduler cluster has its own workers")
    needed = {"frequency-response": (), "comparison": ("Road.fmu", "VehiclePlant.fmu", "HinfController.fmu")
              }.get(args.name, ("Road.fmu", "VehiclePlant.fmu"))
    missing = [n for n in needed if not (args.fmus / n).is_file()]
    if missing and not args.scheduler:
        raise SystemExit(f"{', '.join(missing)} not in {args.fmus}: build with `python build_fmu.py --out {args.fmus}`")
    if args.name == "bench":
        result = bench(args.fmus, args.out, runs=args.runs, repeats=args.repeats, duration=args.duration,
                       progress=not args.no_progress)
        text = bench_markdown(result)
        print(text)
        if args.doc:
            update_section(args.doc, text)
        return 0
    study = STUDIES[args.name]()
    study = study.quick() if args.quick else study
    if not study.runs():
        doc = run_study(study, args.out, None, args.fmus, quick=args.quick)
    else:
        with dask_client(args.scheduler, args.workers) as client:
            doc = run_study(study, args.out, client, args.fmus, quick=args.quick,
                            retry_failed=args.retry_failed, progress=not args.no_progress)
    print(f"{study.name}: {doc['runs']['ok']} ok, {doc['runs']['failed']} failed; {args.out / 'summary.md'}")
    return 1 if doc["runs"]["failed"] else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m harness.studies", description=__doc__.split("\n\n")[0],
                                     epilog="examples:" + __doc__.split("Command line::")[1],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("distributed").setLevel(logging.WARNING)
    return run(args)

