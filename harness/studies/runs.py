"""The runs of the studies: their specs, and the tasks that run them in the Dask workers.

A run is a JSON spec (its full parameter set, keyed by `harness.studies.store.run_key`)
of one kind -- a co-simulation (`cosim_spec`), an H-infinity synthesis (`synthesis_spec`)
or the harness's comparison -- and `TASKS` maps each kind to the function that runs it,
called as ``task(spec, fmu_dir, out_dir, upstream)``. A co-simulation task imports
neither control nor slycot: `semiactive.synthesis` is imported by the synthesis task
and the synthesis spec alone, so a worker that only co-simulates stays lean.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from semiactive.domain import CONTROLLER_RESOURCES, DEFAULT_SPEED, FADE_IN, STEP
from semiactive.parameters import PlantParams

from harness import design_report, runner, structure
from harness.definition.metrics import T_SKIP, finite_metrics
from harness.definition.scenario import Scenario
from harness.engine.results import NonFiniteError
from harness.paths import FMU_SOURCES
from harness.studies.store import OK, run_key

#: Signals each co-simulation records besides the metric signals (a_z, a_y).
ROLL_SIGNALS = ("plant.a_phi", "plant.phi")


# -- Run specifications -------------------------------------------------------------------

def study_scenario(phase: str, duration: float, *, design: str = "passive", speed: float = DEFAULT_SPEED,
                   seed: int = 1, road_class: str = "C", amplitudes: str = "fixed", **plant) -> dict:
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
    amplitudes : str
        The road's line amplitudes, ``road.amplitudes``: "fixed" (only the phases random)
        or "random" (docs/model.md §12).
    **plant
        Plant parameters by flat name (``C_f``, ``use_suspension_model``, ...).
    """
    values = PlantParams().with_values(**plant).flat()
    del values["V"]
    return {"system": "road_plant" if design == "passive" else "closed_loop", "design": design,
            "speed": float(speed), "duration": float(duration), "step": STEP,
            "road": {"phase": phase, "class": road_class, "seed": int(seed), "fade_in": FADE_IN,
                     "amplitudes": amplitudes},
            "plant": {k: (v if isinstance(v, bool) else float(v)) for k, v in values.items()},
            "record": {"variables": list(ROLL_SIGNALS)}}


def cosim_spec(scenario: dict, synthesis: dict | None = None) -> dict:
    """A co-simulation run: a scenario, and the synthesis whose controller it runs (or None:
    the design built into the controller FMU, or passive)."""
    return {"kind": "cosim", "scenario": scenario, "synthesis": synthesis}


def synthesis_spec(design: str, K_w2: float, V: float = DEFAULT_SPEED, dt: float = STEP, *,
                   shapes: dict | None = None, force_lag: bool = True, plant: dict | None = None) -> dict:
    """An H-infinity synthesis run (`semiactive.synthesis.synthesize`).

    The spec is `semiactive.synthesis.design_inputs`, the key of build_fmu.py's design
    cache too: besides the arguments it holds what else decides the controller (the
    design model's parameters, the weight shapes, the hash of the synthesis's and the
    model's source), so that a change of any of them changes the run's key. ``shapes``
    (fields of `semiactive.synthesis.WeightShapes` changed), ``force_lag`` and ``plant``
    (design-model parameters by flat name) are the design variants of the ablation study.
    """
    from dataclasses import replace

    from semiactive import synthesis  # here: control and slycot only where a synthesis is

    return {"kind": "synthesis", **synthesis.design_inputs(
        design, K_w2, V, dt, shapes=replace(synthesis.SHAPES, **(shapes or {})), force_lag=force_lag, plant=plant)}


# -- Tasks (run in the Dask workers) ------------------------------------------------------

class UpstreamError(RuntimeError):
    """The synthesis a co-simulation needs failed."""


def run_one(scenario: dict, fmu_dir, controller_fmu=None) -> dict:
    """Co-simulate one scenario through the FMUs and return its metrics.

    Parameters
    ----------
    scenario : dict
        Scenario data (`study_scenario`).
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
    s = Scenario.from_data(scenario, "study run", structure.scenario_file)
    p = s.plant_params()
    with tempfile.TemporaryDirectory(prefix="study_fmus_") as tmp:
        if controller_fmu is not None:
            for name in ("Road.fmu", "VehiclePlant.fmu"):
                os.symlink(Path(fmu_dir, name).resolve(), Path(tmp, name))
            os.symlink(Path(controller_fmu).resolve(), Path(tmp, runner.CONTROLLER_FMU))
            fmu_dir = tmp
        result = runner.run(s, fmu_dir)
    values = finite_metrics(result, p)
    skip = int(round(T_SKIP / result.step))
    roll = {f"{n.split('.')[1]}_rms": float(np.sqrt(np.mean(result[n][skip:] ** 2))) for n in ROLL_SIGNALS}
    overflow = [f"metric {k} = {v!r}" for k, v in roll.items() if not math.isfinite(v)]
    if overflow:
        raise NonFiniteError(overflow)
    return {**values, **roll}


def controller_fmu(controller, dest: Path) -> Path:
    """Build ``dest/HinfController.fmu`` carrying one synthesised design under its name.

    The controller FMU carries its designs as data (harness.build); a swept design is
    shipped the same way, one FMU per design, built by harness.build.fmu.build_fmu with the
    controller's options, so the co-simulation runs exactly the FMU a user would get,
    its code under names of its own (`harness.build.isolate`: each design's FMU has others,
    so the FMUs a Dask worker loads never share code). Written atomically.

    Raises
    ------
    RuntimeError
        If the build fails (with pythonfmu's output).
    """
    from harness.build.fmu import OPTIONS, build_fmu  # the one builder of the project's FMUs

    with tempfile.TemporaryDirectory(prefix="controller_fmu_") as tmp:
        designs = Path(tmp) / CONTROLLER_RESOURCES
        designs.mkdir()
        controller.save(designs / f"{controller.design}.npz")
        return build_fmu(FMU_SOURCES / "HinfController.py", Path(dest) / "HinfController.fmu",
                         project_files=[designs], options=OPTIONS["HinfController"])


def synthesize_run(spec: dict, fmu_dir, out_dir, upstream=None) -> dict:
    """Synthesise the spec's controller, check its loop, and build its FMU under ``out_dir``.

    Returns
    -------
    dict
        ``gamma``, ``gamma_opt``, ``order``, ``loop_radius`` (largest |z| of the discrete
        loop with the plant with the suspension model and the spec's parameters), the
        continuous controller's own poles: ``fastest_pole_hz`` (largest |s| / 2 pi) and
        ``unstable_poles`` (Re s > 0),
        ``fmu`` (the controller FMU, relative to ``out_dir``) and ``synthesis_s``.
    """
    from semiactive import synthesis  # here: only a synthesis task needs control and slycot

    # The spec's design model and shapes as the synthesis's arguments (JSON lists back to tuples).
    plant = {k: v for k, v in spec["plant"].items() if k not in ("V", "use_suspension_model")}
    shapes = synthesis.WeightShapes(**{k: tuple(v) if isinstance(v, list) else v for k, v in spec["shapes"].items()})
    start = time.perf_counter()
    controller = synthesis.synthesize(spec["design"], spec["K_w2"], V=spec["V"], dt=spec["dt"], shapes=shapes,
                                      force_lag=spec["force_lag"], plant=plant)
    elapsed = time.perf_counter() - start
    loop = synthesis.closed_loop_poles(controller, PlantParams(V=spec["V"]).with_values(**plant))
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
    """The harness's comparison (`harness.design_report.compare`) into ``out_dir``: its metrics table."""
    return design_report.compare(out_dir, fmu_dir, spec["duration"], spec["seed"])


#: The task of each spec kind; called as ``task(spec, fmu_dir, out_dir, upstream)``.
TASKS = {"synthesis": synthesize_run, "cosim": cosim_run, "compare": compare_run}
