"""The plant and road FMUs: compliance, agreement with the Python model, refusal of bad input."""
import math
import zipfile
from xml.etree import ElementTree

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from semiactive.parameters import PlantParams
from semiactive.plant import PLANT_OUTPUT_INDEX, DiscretePlant
from semiactive.road import RoadInput, RoadProfile

from harness.engine.fmu import FmuError, Slave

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
        road = RoadInput(RoadProfile.iso8608("C", seed=seed), 16.7, PlantParams().vehicle.wheelbase)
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
    road = RoadInput(RoadProfile.iso8608("D", seed=5), 25.0, PlantParams().vehicle.wheelbase, "antiphase")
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


#: (FMU, parameters, a fragment of the message, the call that refuses them): a value outside
#: its variable's declared min/max, or a String not among its values, is refused by its
#: setter (fmi2Error, docs/fmus.md "Bad input"); what depends on two parameters at
#: initialization.
BAD_PARAMETERS = [
    ("VehiclePlant", {"V": 0.0}, "V = 0.0", "set"),
    ("VehiclePlant", {"V": -16.7}, "V = -16.7", "set"),
    ("VehiclePlant", {"c_min": 5000.0, "c_max": 1000.0}, "c_min = 5000.0 > c_max = 1000.0", "initialization"),
    ("VehiclePlant", {"C_f": -100.0}, "C_f = -100.0", "set"),
    ("VehiclePlant", {"M_b": math.nan}, "M_b = nan", "set"),
    ("Road", {"road_class": "Z"}, "road_class = 'Z' is not allowed: one of A, B, C, D, E, F, G, H", "set"),
    ("Road", {"phase": "sideways"}, "phase = 'sideways' is not allowed: one of coordinate, antiphase", "set"),
    ("HinfController", {"design": "lqr"}, "design = 'lqr' is not allowed: one of passive, hinf_susp", "set"),
    ("HinfController", {"c_min": 5000.0, "c_max": 1000.0}, "c_min = 5000.0 > c_max = 1000.0", "initialization"),
    ("Road", {"V": 0.0}, "V = 0.0 is not allowed: a finite number in [0.5, 100] m/s", "set"),
    # Accepted by a sign check once, and then NaN at the first step: plausibility ranges.
    ("VehiclePlant", {"M_b": 1e-300}, "M_b = 1e-300 is not allowed: a finite number in [50, 100000] kg", "set"),
    ("VehiclePlant", {"f_cut": 1e300}, "f_cut = 1e+300 is not allowed: a finite number in [0.01, 1000] Hz", "set"),
    ("HinfController", {"v_eps": 1e-300}, "v_eps = 1e-300 is not allowed: a finite number in [0.0001, 10] m/s",
     "set"),
    ("Road", {"seed": -1}, "seed = -1 is not allowed: a finite number in [0, 2.14748e+09]", "set"),
]


@pytest.mark.parametrize("name, params, message, refused_by", BAD_PARAMETERS)
def test_bad_parameters_are_refused(fmu_dir, name, params, message, refused_by):
    slave = Slave(fmu_dir / f"{name}.fmu", "bad")
    try:
        slave.instantiate()
        if refused_by == "set":
            with pytest.raises(FmuError) as error:
                slave.set_start_values(params)
            assert error.value.status == 3                       # fmi2Error, from the setter
        else:
            slave.set_start_values(params)
            slave.enter_initialization()
            with pytest.raises(FmuError) as error:
                slave.exit_initialization()
        assert any(message in m and "[error]" in m for m in error.value.messages), error.value.messages
        # The refused instance steps no further (docs/fmus.md) but can be terminated and freed.
        if refused_by == "set":
            slave.enter_initialization()
            slave.exit_initialization()
        with pytest.raises(FmuError) as step_error:
            slave.do_step(0.0, DT)
        assert step_error.value.status == 2 and message in step_error.value.messages[0]
    finally:
        slave.close()


@pytest.mark.parametrize("name", ("VehiclePlant", "Road", "HinfController"))
def test_parameter_ranges_are_declared_as_min_and_max(fmu_dir, name):
    """Every Real and Integer parameter declares its allowed range, its start inside it."""
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    for scalar in root.iter("ScalarVariable"):
        typed = scalar.find("Real") if scalar.find("Real") is not None else scalar.find("Integer")
        if scalar.get("causality") == "parameter" and typed is not None:
            lo, hi, start = (float(typed.get(a)) for a in ("min", "max", "start"))
            assert lo <= start <= hi, scalar.get("name")


def test_plant_refuses_to_publish_a_state_that_is_no_longer_finite(fmu_dir):
    """A road height of 1e308 m overflows the state: the step is refused (fmi2Discard) with
    the output named, the outputs keep their last finite values, and the instance steps no
    further (its state is lost) -- never fmi2OK with inf or NaN outputs."""
    with started(fmu_dir, "VehiclePlant") as plant:
        outputs = plant.vr(*(v.name for v in plant.md.modelVariables if v.causality == "output"))
        plant.do_step(0.0, DT)
        before = plant.fmu.getReal(outputs)
        plant.fmu.setReal(plant.vr("z_r1", "z_r2"), [1e308, -1e308])
        with pytest.raises(FmuError) as error:
            plant.do_step(DT, DT)
        assert error.value.status == 2
        assert any("the state is no longer finite" in m for m in error.value.messages), error.value.messages
        assert plant.fmu.getReal(outputs) == before
        plant.fmu.setReal(plant.vr("z_r1", "z_r2"), [0.0, 0.0])
        with pytest.raises(FmuError):
            plant.do_step(DT, DT)


def _rms_by_step(fmu_dir, phase, names, steps):
    from harness.definition.systems import load_system
    from harness.engine.master import simulate
    out = {}
    for h in steps:
        r = simulate(load_system("road_plant"), fmu_dir, 10.0, step=h, parameters={"road": {"phase": phase}},
                     record=names)
        skip = int(round(1.0 / h))              # after the fade-in
        out[h] = {n: float(np.sqrt(np.mean(r[n][skip:] ** 2))) for n in names}
    return out


@pytest.mark.parametrize("phase, names", (("coordinate", ("plant.a_z", "plant.a_z1", "plant.theta")),
                                          ("antiphase", ("plant.a_y", "plant.a_z1", "plant.phi"))))
def test_plant_and_road_at_other_steps_agree_with_the_1_ms_run(fmu_dir, phase, names):
    """The passive car on 10 s of class-C road at 0.5, 2 and 5 ms: RMS values within 1 % of
    the 1 ms run (measured: within 0.3 % at 5 ms; the road and the commands are held over
    a step, so the input differs by O(h))."""
    rms = _rms_by_step(fmu_dir, phase, names, (1e-3, 5e-4, 2e-3, 5e-3))
    for h in (5e-4, 2e-3, 5e-3):
        for n in names:
            assert rms[h][n] == pytest.approx(rms[1e-3][n], rel=0.01), (h, n)


def test_road_at_2_ms_equals_the_1_ms_road(fmu_dir):
    """The road is a function of time: its heights after a 2 ms step are those of two 1 ms
    steps, to the rounding of the time (t + h) itself."""
    fine, coarse = started(fmu_dir, "Road", instance="fine"), started(fmu_dir, "Road", instance="coarse")
    try:
        z = fine.vr("z_r1", "z_r2", "z_r3", "z_r4")
        for k in range(200):
            fine.do_step(k * DT, DT)
            if k % 2:
                coarse.do_step((k - 1) * DT, 2 * DT)
                assert coarse.fmu.getReal(z) == pytest.approx(fine.fmu.getReal(z), rel=1e-12, abs=1e-15)
    finally:
        fine.close()
        coarse.close()


@pytest.mark.parametrize("n", (2, 5, 32))
def test_controller_at_a_multiple_of_1_ms_is_the_1_ms_controller_with_the_input_held(fmu_dir, n):
    """HinfController at h = n ms runs n sub-steps of 1 ms with the measurement held: bit
    for bit the 1 ms instance given the same measurement n times."""
    params = {"design": "hinf_susp"}
    fine = started(fmu_dir, "HinfController", params, "fine")
    coarse = started(fmu_dir, "HinfController", params, "coarse")
    try:
        inputs = fine.vr(*(f"a_z{i}" for i in range(1, 5)), *(f"v_s{i}" for i in range(1, 5)))
        outputs = fine.vr(*(f"c_cmd{i}" for i in range(1, 5)), *(f"F_cmd{i}" for i in range(1, 5)))
        for j in range(20):
            u = [math.sin(0.7 * j + i) for i in range(4)] + [0.05 * math.cos(0.3 * j + i) for i in range(4)]
            fine.fmu.setReal(inputs, u)
            coarse.fmu.setReal(inputs, u)
            for k in range(n):
                fine.do_step((j * n + k) * DT, DT)
            coarse.do_step(j * n * DT, n * DT)
            assert coarse.fmu.getReal(outputs) == fine.fmu.getReal(outputs)
    finally:
        fine.close()
        coarse.close()


def test_controller_refuses_a_step_that_is_no_multiple_of_1_ms(fmu_dir):
    with started(fmu_dir, "HinfController", {"design": "hinf_susp"}) as controller:
        with pytest.raises(FmuError) as error:
            controller.do_step(0.0, 1.5e-3)
        assert error.value.status == 2
        assert any("an integer multiple of 0.001 s" in m for m in error.value.messages)
        controller.do_step(0.0, 2e-3)           # the refused step alone: the next one runs


def test_parameters_cannot_change_after_initialization(fmu_dir):
    with started(fmu_dir, "VehiclePlant") as plant:
        with pytest.raises(FMICallException) as error:
            plant.fmu.setReal(plant.vr("V"), [99.0])
        assert error.value.status == 3                  # fmi2Error from the setter (the loader's)
        assert any("V is a fixed parameter" in m for m in plant.messages)
        with pytest.raises(FmuError):           # a misuse refuses the instance (docs/fmus.md)
            plant.do_step(0.0, DT)
        assert plant.fmu.getReal(plant.vr("V")) == [16.7]


def test_fmpy_simulate_with_its_own_step_choice_runs_the_controller_to_the_end(fmu_dir):
    """fmpy chooses its step from the DefaultExperiment (1 ms), doubled until a run takes at
    most 1000 steps: 32 ms for 20 s. The controller used to refuse it, and fmpy stopped
    after the first row without a word; now it runs 32 sub-steps a step, to the end."""
    from fmpy import simulate_fmu
    result = simulate_fmu(str(fmu_dir / "HinfController.fmu"), stop_time=20.0,
                          start_values={"design": "hinf_susp"})
    assert len(result) == 626 and result["time"][-1] == pytest.approx(20.0)


BODY_ABOVE_WHEELS = [f"{stem}{i}" for stem in ("v_b", "z_b") for i in range(1, 5)]


def test_plant_fmu_outputs_the_body_motion_above_each_wheel_as_the_python_model(fmu_dir):
    """v_b1..4 [m/s], z_b1..4 [m]: declared outputs without dependencies (no feedthrough),
    0 at the static equilibrium, and bit for bit DiscretePlant's on a rough input."""
    with zipfile.ZipFile(fmu_dir / "VehiclePlant.fmu") as z:
        root = ElementTree.fromstring(z.read("modelDescription.xml"))
    variables = list(root.find("ModelVariables"))
    index = {v.get("name"): k + 1 for k, v in enumerate(variables)}
    unknowns = {int(u.get("index")): u.get("dependencies") for u in root.find("ModelStructure").find("Outputs")}
    for name in BODY_ABOVE_WHEELS:
        scalar = variables[index[name] - 1]
        assert scalar.get("causality") == "output"
        assert scalar.find("Real").get("unit") == ("m/s" if name.startswith("v") else "m")
        assert unknowns[index[name]] == ""
    rng = np.random.default_rng(8)
    n = 400
    z_r = np.cumsum(rng.normal(scale=2e-4, size=(n, 4)), axis=0)
    c_cmd = rng.uniform(0.0, 12000.0, size=(n, 4))
    model = DiscretePlant(PlantParams(), DT)
    rows = [PLANT_OUTPUT_INDEX[name] for name in BODY_ABOVE_WHEELS]
    with started(fmu_dir, "VehiclePlant") as plant:
        inputs = plant.vr(*[f"z_r{i}" for i in range(1, 5)], *[f"c_cmd{i}" for i in range(1, 5)])
        outputs = plant.vr(*BODY_ABOVE_WHEELS)
        assert plant.fmu.getReal(outputs) == [0.0] * 8
        moved = False
        for k in range(n):
            plant.fmu.setReal(inputs, [*z_r[k], *c_cmd[k]])
            plant.do_step(k * DT, DT)
            model.step(z_r[k], c_cmd[k])
            got = plant.fmu.getReal(outputs)
            assert got == model.y[rows].tolist()
            moved |= min(abs(g) for g in got) > 0
        assert moved


def _docs_example():
    """The code block of docs/fmus.md "Driving the plant from your own script", run as is."""
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "docs" / "fmus.md").read_text()
    section = text.split("## Driving the plant from your own script", 1)[1].split("\n## ", 1)[0]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    namespace = {"__name__": "fmus_md_example"}
    exec(compile(code, "docs/fmus.md", "exec"), namespace)
    return namespace


def test_the_skyhook_example_of_the_docs_runs_and_is_the_python_model(fmu_dir):
    """The docs' script: fmpy's FMU2Slave, Road.fmu -> VehiclePlant.fmu -> skyhook from
    v_b at 1 ms. It must be DiscretePlant on RoadInput bit for bit (same code, same
    doubles), switch between c_min and c_sky, and damp the body better than the passive
    dampers: the sign check of v_b (the anti-skyhook law, v_b v_s < 0, gives 3.4 times
    the passive RMS; measured skyhook 0.040 m/s, passive 0.058 m/s)."""
    from semiactive.road import RoadInput
    example = _docs_example()
    y, c = example["skyhook"](fmu_dir)
    assert example["log"] == [] and y.shape == (5001, 8) and c.shape == (5000, 4)
    assert set(np.unique(c)) == {100.0, 4000.0}
    p = PlantParams()
    road = RoadInput(RoadProfile.iso8608("C", seed=1), p.V, p.vehicle.wheelbase, "antiphase")
    rows = [PLANT_OUTPUT_INDEX[f"{stem}{i}"] for stem in ("v_b", "v_s") for i in range(1, 5)]
    for damping in ("skyhook", "passive"):
        model = DiscretePlant(p, DT)
        Y = [model.y[rows].copy()]
        for k in range(len(c)):
            model.step(road.heights(k * DT + DT), c[k] if damping == "skyhook" else p.damper.passive)
            Y.append(model.y[rows].copy())
        if damping == "skyhook":
            assert np.array_equal(np.array(Y), y)
        else:
            passive = np.array(Y)
    sky, still = (np.sqrt(np.mean(v[1000:, :4] ** 2, axis=0)) for v in (y, passive))   # after the fade-in
    assert np.all(sky < 0.8 * still), (sky, still)


def test_the_pitfalls_the_docs_example_guards_against(fmu_dir):
    """docs/fmus.md's list, with fmpy's FMU2Slave: a step that does not continue the last
    is fmi2Discard (FMICallException, status 2), logged, the state unchanged, the right
    step then runs; a parameter set after initialization returns fmi2Error with an error
    message, and then every step is refused; with loggingOn=False errors still arrive."""
    from fmpy.fmi1 import FMICallException
    example = _docs_example()
    log, fmu_path = example["log"], str(fmu_dir / "VehiclePlant.fmu")
    plant, vr, folder = example["open_fmu"](fmu_path, "pitfalls")
    try:
        plant.enterInitializationMode()
        plant.exitInitializationMode()
        plant.doStep(0.0, DT)
        before = plant.getReal([vr["c_1"]])
        with pytest.raises(FMICallException) as error:
            plant.doStep(0.5, DT)
        assert error.value.status == 2
        assert any("the step starts at t = 0.5 s and the last one ended at 0.001 s" in m
                   for _, s, m in log if s == 3), log
        assert plant.getReal([vr["c_1"]]) == before
        plant.doStep(DT, DT)
        seen = len(log)
        with pytest.raises(FMICallException) as error:
            plant.setReal([vr["V"]], [20.0])
        assert error.value.status == 3                      # fmi2Error, from the setter
        with pytest.raises(RuntimeError, match="V is a fixed parameter"):
            example["fail_on_logged_errors"](seen, "set V")
        with pytest.raises(FMICallException) as error:
            plant.doStep(2 * DT, DT)
        assert error.value.status == 2
    finally:
        plant.terminate()
        plant.freeInstance()
        example["shutil"].rmtree(folder, ignore_errors=True)
    # loggingOn=False: the error of a refused parameter reaches the logger all the same.
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(fmu_path)
    folder = extract(fmu_path)
    quiet = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="quiet")
    try:
        quiet.instantiate(callbacks=example["callbacks"], loggingOn=False)
        quiet.setupExperiment(startTime=0.0)
        seen = len(log)
        with pytest.raises(FMICallException) as error:
            quiet.setReal([vr["V"]], [0.0])                 # refused by the setter: fmi2Error
        assert error.value.status == 3
        assert any(name == "quiet" and s == 3 and "V = 0.0 is not allowed" in m for name, s, m in log[seen:]), log
    finally:
        quiet.terminate()
        quiet.freeInstance()
        example["shutil"].rmtree(folder, ignore_errors=True)
