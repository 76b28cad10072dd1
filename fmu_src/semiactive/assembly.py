"""From the start values of an FMU to the model objects it runs: the one assembly.

Each of the project's FMUs (fmu_src/Road.py, VehiclePlant.py, HinfController.py) hands its
start values -- its variables by name, as they are after the host's fmi2SetXXX calls --
to one function here when it initializes: `road`, `plant`, `controller`. The harness's
monolithic reference (`harness.runner.reference`) and the studies that model a run of a
scenario call the same functions with the same values, so they run the same objects, and
the co-simulation equals the reference bit for bit by construction (docs/cosimulation.md).

``values`` is any mapping of variable names to values (a dict, an FMU's `VariableTable`);
names a function does not read are ignored. The model modules are imported by the
function that builds from them: an FMU loads only its own model (the road needs numpy
only, the plant loads scipy).
"""
from __future__ import annotations

from pathlib import Path

from .domain import DESIGNS, LAW_DESIGNS, MATRIX_DESIGNS, STEP
from .parameters import FLAT_FIELDS, PlantParams, check_plant_params

#: The controller's damper parameters: the plant's own, checked by the plant's rules
#: (`check_plant_params`), so both FMUs accept and refuse the same values with the same
#: messages.
DAMPER_PARAMETERS = ("C_f", "C_r", "c_min", "c_max")


def road(values):
    """The `semiactive.road.RoadInput` of the Road FMU's start values ``road_class``,
    ``seed``, ``amplitudes``, ``V``, ``wheelbase``, ``phase``, ``fade_in``.

    Raises
    ------
    ValueError
        Naming the parameter, its value and what is allowed.
    """
    from .road import RoadInput, RoadProfile

    profile = RoadProfile.iso8608(values["road_class"], seed=values["seed"], amplitudes=values["amplitudes"])
    return RoadInput(profile, values["V"], values["wheelbase"], values["phase"], values["fade_in"])


def plant_params(values) -> PlantParams:
    """The plant's parameters of the VehiclePlant FMU's start values (every name of
    `semiactive.parameters.FLAT_FIELDS`)."""
    return PlantParams().with_values(**{name: values[name] for name in FLAT_FIELDS})


def plant(values, dt: float = STEP, outputs=None):
    """The `semiactive.plant.DiscretePlant` of the VehiclePlant FMU's start values
    (`plant_params`), discretised for ``dt``, with ``outputs`` (default: all of them).

    Returns
    -------
    (DiscretePlant or None, list of str)
        The plant at its static equilibrium and no problem, or None and the parameters'
        problems (`check_plant_params`), each naming the parameter, value and range.
    """
    from .plant import PLANT_OUTPUT_NAMES, DiscretePlant

    params = plant_params(values)
    problems = check_plant_params(params)
    if problems:
        return None, problems
    return DiscretePlant(params, dt, PLANT_OUTPUT_NAMES if outputs is None else outputs), []


def matrix_designs(designs_dir) -> set[str]:
    """The names of the matrix designs in ``designs_dir`` (its ``NAME.npz``; none if there
    is no such folder)."""
    return {path.stem for path in Path(designs_dir).glob("*.npz")}


def controller_problems(values, designs_available) -> list[str]:
    """Problems with the HinfController FMU's start values, each naming parameter, value
    and what is allowed: the ``design`` (one of `semiactive.domain.DESIGNS`, a matrix
    design only if in ``designs_available``) and the damper parameters, by the plant's
    rules (`DAMPER_PARAMETERS`)."""
    problems = []
    if values["design"] not in DESIGNS:
        problems.append(f"design = {values['design']!r} is not allowed: one of {', '.join(DESIGNS)}")
    elif values["design"] in MATRIX_DESIGNS and values["design"] not in designs_available:
        problems.append(f"design = {values['design']!r}: this FMU was built without it")
    problems += check_plant_params(PlantParams().with_values(**{n: values[n] for n in DAMPER_PARAMETERS}))
    return problems


def passive_damping(values) -> tuple[float, float, float, float]:
    """N s/m, the passive damping of the four corners (C_f front, C_r rear)."""
    return (values["C_f"], values["C_f"], values["C_r"], values["C_r"])


def hinf_runtime(matrices, values):
    """The `semiactive.controller.HinfRuntime` of the H-infinity controller ``matrices``
    (a `DiscreteController`) with the controller FMU's start values ``C_f``, ``C_r``,
    ``c_min``, ``c_max``, ``v_eps``."""
    from .controller import HinfRuntime

    return HinfRuntime(matrices, passive_damping(values), values["c_min"], values["c_max"], values["v_eps"])


def controller(values, designs_dir):
    """The runtime of the HinfController FMU's start values: the one place that turns a
    design name into a controller.

    ``passive`` is constant damping (`PassiveController`); a law of
    `semiactive.domain.LAW_DESIGNS` is code (`semiactive.simple_laws.law_runtime`, with its
    tuning parameters `semiactive.simple_laws.PARAMETERS`), stepped at the exchange step
    `STEP`; a matrix design is ``designs_dir/NAME.npz`` run by `hinf_runtime`.

    Returns
    -------
    (runtime or None, list of str)
        The controller at rest and no problem, or None and the problems
        (`controller_problems`).
    """
    from . import simple_laws
    from .controller import DiscreteController, PassiveController

    problems = controller_problems(values, matrix_designs(designs_dir))
    if problems:
        return None, problems
    design = values["design"]
    if design == "passive":
        return PassiveController(passive_damping(values)), []
    if design in LAW_DESIGNS:
        return simple_laws.law_runtime(design, passive_damping(values), values["c_min"], values["c_max"], STEP,
                                       **{name: values[name] for name in simple_laws.PARAMETERS}), []
    return hinf_runtime(DiscreteController.load(Path(designs_dir) / f"{design}.npz"), values), []
