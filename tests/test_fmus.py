"""The plant and road FMUs: compliance, agreement with the Python model, refusal of bad input."""
import math
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from harness.fmu import FmuError, Slave
from semiactive.parameters import PlantParams
from semiactive.plant import PLANT_OUTPUT_INDEX, DiscretePlant
from semiactive.road import RoadInput, RoadProfile

FMU_NAMES = ("VehiclePlant", "Road")
DT = 1e-3


def started(fmu_dir, name, params=None, instance=None):
    slave = Slave(fmu_dir / f"{name}.fmu", instance or name.lower())
    slave.instantiate()
    slave.set_start_values(params or {})
    slave.enter_initialization()
    slave.exit_initialization()
    return slave


def test_outputs_in_initialization_mode_are_those_of_the_current_parameters(fmu_dir):
    # FMI 2.0 InitialUnknowns: a host may read the outputs before exitInitializationMode
    # (fmpy's container FMU does, to propagate them); they follow parameter changes.
    def initial(name, params, outputs, start_time=0.0):
        with Slave(fmu_dir / f"{name}.fmu", name.lower()) as slave:
            slave.instantiate(start_time)
            slave.enter_initialization()
            slave.set_start_values(params[0])
            first = slave.fmu.getReal(slave.vr(*outputs))
            slave.set_start_values(params[1])
            second = slave.fmu.getReal(slave.vr(*outputs))
            slave.exit_initialization()
            assert slave.fmu.getReal(slave.vr(*outputs)) == second
        return first, second

    assert initial("VehiclePlant", ({"C_f": 2500.0}, {"C_f": 3100.0}), ["c_1", "c_2", "c_3"]) == \
        ([2500.0, 2500.0, 1300.0], [3100.0, 3100.0, 1300.0])
    # The road's heights at the start time, after the fade-in (10 m at 16.7 m/s).
    t0 = 5.0
    first, second = initial("Road", ({"seed": 1}, {"seed": 2}), ["z_r1", "z_r3"], t0)
    for seed, heights in ((1, first), (2, second)):
        road = RoadInput(RoadProfile.iso8608("C", seed=seed), 16.7)
        assert heights == [road.heights(t0)[0], road.heights(t0)[2]] and heights[0] != 0.0


@pytest.mark.parametrize("name", FMU_NAMES)
def test_fmpy_validation_finds_no_problem(fmu_dir, name):
    assert validate_fmu(str(fmu_dir / f"{name}.fmu")) == []


@pytest.mark.parametrize("name", FMU_NAMES)
def test_units_and_descriptions_are_declared(fmu_dir, name):
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    defined = {u.get("name") for u in root.iter("Unit")}
    variables = list(root.find("ModelVariables"))
    assert all(v.get("description") for v in variables)
    used = {r.get("unit") for v in variables for r in v.iter("Real") if r.get("unit")}
    assert used and used <= defined
    outputs = [i + 1 for i, v in enumerate(variables) if v.get("causality") == "output"]
    structure = root.find("ModelStructure")
    assert [int(u.get("index")) for u in structure.find("Outputs")] == outputs
    assert [int(u.get("index")) for u in structure.find("InitialUnknowns")] == outputs


def test_plant_fmu_equals_the_python_model(fmu_dir):
    rng = np.random.default_rng(7)
    n = 400
    z_r = np.cumsum(rng.normal(scale=2e-4, size=(n, 4)), axis=0)
    c_cmd = rng.uniform(0.0, 12000.0, size=(n, 4))     # also outside [c_min, c_max]
    names = [f"a_z{i}" for i in range(1, 5)] + ["a_y", "phi", "beta", "F_y1", "F_d3", "c_4"]
    params = {"V": 20.0, "C_f": 2500.0, "use_suspension_model": True}
    model = DiscretePlant(PlantParams().with_values(**params), DT)
    rows = [PLANT_OUTPUT_INDEX[name] for name in names]
    with started(fmu_dir, "VehiclePlant", params) as plant:
        inputs = plant.vr(*[f"z_r{i}" for i in range(1, 5)], *[f"c_cmd{i}" for i in range(1, 5)])
        outputs = plant.vr(*names)
        for k in range(n):
            plant.fmu.setReal(inputs, [*z_r[k], *c_cmd[k]])
            plant.do_step(k * DT, DT)
            model.step(z_r[k], c_cmd[k])
            # Same code, same doubles: the FMU must reproduce the model bit for bit.
            assert plant.fmu.getReal(outputs) == model.y[rows].tolist()


def test_road_fmu_equals_the_python_road(fmu_dir):
    road = RoadInput(RoadProfile.iso8608("D", seed=5), 25.0, 2.8, "antiphase")
    params = {"V": 25.0, "road_class": "D", "seed": 5, "phase": "antiphase"}
    with started(fmu_dir, "Road", params) as fmu:
        outputs = fmu.vr("z_r1", "z_r2", "z_r3", "z_r4")
        assert fmu.fmu.getReal(outputs) == list(road.heights(0.0))
        for k in range(300):
            fmu.do_step(k * DT, DT)
            assert fmu.fmu.getReal(outputs) == list(road.heights(k * DT + DT))


@pytest.mark.parametrize("value", (math.nan, math.inf, -math.inf))
def test_plant_refuses_a_non_finite_input(fmu_dir, value):
    plant = started(fmu_dir, "VehiclePlant")
    try:
        plant.fmu.setReal(plant.vr("c_cmd2"), [value])
        with pytest.raises(FmuError) as error:
            plant.do_step(0.0, DT)
        assert error.value.status == 2      # fmi2Discard
        assert any("c_cmd2" in m and repr(value) in m and "finite" in m for m in error.value.messages)
    finally:
        plant.close()                       # terminate and free still work


BAD_PARAMETERS = [
    ("VehiclePlant", {"V": 0.0}, "V = 0.0"),
    ("VehiclePlant", {"V": -16.7}, "V = -16.7"),
    ("VehiclePlant", {"c_min": 5000.0, "c_max": 1000.0}, "c_min = 5000.0 > c_max = 1000.0"),
    ("VehiclePlant", {"C_f": -100.0}, "C_f = -100.0"),
    ("VehiclePlant", {"M_b": math.nan}, "M_b = nan"),
    ("Road", {"road_class": "Z"}, "road_class='Z'"),
    ("Road", {"phase": "sideways"}, "phase='sideways'"),
    ("Road", {"V": 0.0}, "speed=0.0"),
]


@pytest.mark.parametrize("name, params, message", BAD_PARAMETERS)
def test_bad_parameters_are_refused_at_initialization(fmu_dir, name, params, message):
    slave = Slave(fmu_dir / f"{name}.fmu", "bad")
    try:
        slave.instantiate()
        slave.set_start_values(params)
        slave.enter_initialization()
        with pytest.raises(FmuError) as error:
            slave.exit_initialization()
        assert any(message in m and "[error]" in m for m in error.value.messages), error.value.messages
        # The refused instance steps no further (docs/fmus.md) but can be terminated and freed.
        with pytest.raises(FmuError) as step_error:
            slave.do_step(0.0, DT)
        assert step_error.value.status == 2 and message in step_error.value.messages[0]
    finally:
        slave.close()


def test_parameters_cannot_change_after_initialization(fmu_dir):
    with started(fmu_dir, "VehiclePlant") as plant:
        plant.fmu.setReal(plant.vr("V"), [99.0])
        assert any("V is a fixed parameter" in m for m in plant.messages)
        assert plant.fmu.getReal(plant.vr("V")) == [16.7]
