"""The co-simulation harness: equality with the monolithic loop, CSV layout, scenario
errors, FMU errors mid-run, the command line."""
import ctypes
import json
import math
from pathlib import Path

import numpy as np
import pytest
from fmpy.util import read_csv

from harness import runner
from harness.__main__ import main
from harness.definition.config import ConfigError
from harness.definition.metrics import METRIC_SIGNALS
from harness.definition.scenario import DESIGNS, Scenario
from harness.definition.systems import load_system
from harness.engine import master
from harness.engine.fmu import FmuError
from harness.engine.master import Event, simulate
from harness.engine.results import Result, write_csv
from harness.engine.system import SCHEMES
from harness.paths import SYSTEMS_DIR

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
#: Signals compared with the monolithic loop; commands exist in both systems as plant inputs.
SIGNALS = ("plant.a_z", "plant.a_y", *(f"plant.{s}{i}" for s in ("a_z", "v_s", "F_d", "c_", "c_cmd")
                                        for i in (1, 2, 3, 4)))
#: Same equations, same doubles, same order of operations (the reference samples the road
#: at the Road FMU's times): the loops agree to the last bit, so 1e-9 of the signal's
#: largest value on either road leaves room only for a changed order of float operations.
RTOL = 1e-9


def has_controller(fmu_dir) -> bool:
    return (fmu_dir / runner.CONTROLLER_FMU).is_file()


def both_roads(design, duration=3.0, **data):
    return [Scenario.from_data({"design": design, "duration": duration, "road": {"phase": phase}, **data},
                               f"test {phase}") for phase in ("coordinate", "antiphase")]


def assert_equal_loops(scenarios, fmu_dir, signals, scheme="gauss-seidel"):
    runs = [(runner.run(s, fmu_dir, scheme=scheme), runner.reference(s, fmu_dir, scheme)) for s in scenarios]
    for name in signals:
        scale = max(np.max(np.abs(ref[name])) for _, ref in runs)
        assert scale > 0, name
        for cosim, ref in runs:
            np.testing.assert_array_equal(cosim.time, ref.time)
            np.testing.assert_allclose(cosim[name], ref[name], rtol=0, atol=RTOL * scale, err_msg=name)


@pytest.mark.slow
@pytest.mark.parametrize("design", DESIGNS)
def test_cosimulation_equals_the_monolithic_loop(fmu_dir, design):
    if not has_controller(fmu_dir):
        pytest.skip("HinfController.fmu not built")
    commands = [f"controller.{s}{i}" for s in ("c_cmd", "F_cmd") for i in (1, 2, 3, 4)]
    signals = SIGNALS + tuple(commands[:4] if design == "passive" else commands)   # passive F_cmd = 0
    assert_equal_loops(both_roads(design), fmu_dir, signals)


@pytest.mark.slow
def test_jacobi_cosimulation_equals_the_monolithic_jacobi_loop(fmu_dir):
    # Every connection one step later than in Gauss-Seidel: an independent loop with that
    # timing gives the same doubles, and the schemes differ by more than rounding.
    if not has_controller(fmu_dir):
        pytest.skip("HinfController.fmu not built")
    scenarios = both_roads("hinf_susp", duration=2.0)
    signals = SIGNALS + tuple(f"controller.F_cmd{i}" for i in (1, 2, 3, 4))
    assert_equal_loops(scenarios, fmu_dir, signals, scheme="jacobi")
    jacobi, seidel = (runner.run(scenarios[1], fmu_dir, scheme=s) for s in ("jacobi", "gauss-seidel"))
    scale = np.max(np.abs(seidel["plant.a_y"]))
    assert np.max(np.abs(jacobi["plant.a_y"] - seidel["plant.a_y"])) > 1e-4 * scale


def test_the_master_s_docstring_names_every_scheme_it_runs():
    # simulate runs the system's scheme, whichever of SCHEMES; its summary says so.
    summary = simulate.__doc__.split("Parameters")[0]
    assert [scheme for scheme in SCHEMES if scheme not in summary.lower()] == []


def test_road_and_plant_equal_the_monolithic_loop(fmu_dir):
    # The passive loop without a controller FMU: the plant holds the passive commands.
    assert_equal_loops(both_roads("passive", system="road_plant"), fmu_dir, SIGNALS)


def test_inputs_fed_from_scattered_bus_places_are_gathered(fmu_dir, tmp_path, monkeypatch):
    # One road output feeding two plant inputs: no bus layout makes the plant's inputs
    # one run, so the master copies them into a buffer before its fmi2SetReal. On the
    # coordinate road z_r2 = z_r1 and z_r4 = z_r3, so the run must equal road_plant's.
    text = (SYSTEMS_DIR / "road_plant.toml").read_text()
    fanned = text.replace('["road.z_r2", "plant.z_r2"]', '["road.z_r1", "plant.z_r2"]') \
                 .replace('["road.z_r4", "plant.z_r4"]', '["road.z_r3", "plant.z_r4"]')
    assert fanned != text
    path = tmp_path / "fanned.toml"
    path.write_text(fanned)
    copies = []

    def memmove(dst, src, size):
        copies.append(size)
        ctypes.memmove(dst, src, size)
    monkeypatch.setattr(master, "_MEMMOVE", memmove)
    record = ["plant.a_z1", "plant.v_s2", "plant.v_s4", "plant.phi"]
    runs = []
    for system in ("road_plant", path):
        copies.clear()
        runs.append(simulate(load_system(system), fmu_dir, 2.0, record=record,
                             parameters={"road": {"phase": "coordinate"}}))
        assert bool(copies) == (system == path)      # gathered only where needed
    np.testing.assert_array_equal(runs[1].values, runs[0].values)
    assert np.max(np.abs(runs[0]["plant.v_s2"])) > 0


def test_time_comes_from_the_step_counter(fmu_dir):
    result = runner.run(Scenario.from_data({"duration": 1.5, "record": {"variables": ["plant.a_z", "plant.a_y"]}},
                                           "test"), fmu_dir)
    assert result.time.tolist() == [k * 1e-3 for k in range(1501)]
    # the recorded variables, then the rest of the metrics' signals
    assert result.info["steps"] == 1500 and result.names == tuple(dict.fromkeys(("plant.a_z", "plant.a_y",
                                                                                 *METRIC_SIGNALS)))


def test_csv_is_fmpy_layout(tmp_path):
    rng = np.random.default_rng(3)
    result = Result(np.arange(21) * 1e-3, ("plant.a_z", "road.z_r1"), rng.normal(size=(21, 2)))
    write_csv(tmp_path / "all.csv", result)
    assert (tmp_path / "all.csv").read_text().splitlines()[0] == '"time","plant.a_z","road.z_r1"'
    data = read_csv(tmp_path / "all.csv")
    assert data.dtype.names == ("time", "plant.a_z", "road.z_r1")
    # Shortest round-trip decimal: every double reads back exactly.
    assert data["time"].tolist() == result.time.tolist()
    assert data["road.z_r1"].tolist() == result["road.z_r1"].tolist()
    write_csv(tmp_path / "every5.csv", result, every=5)
    assert read_csv(tmp_path / "every5.csv")["time"].tolist() == result.time[::5].tolist()


BAD_SCENARIOS = [
    ('colour = "red"', "colour", "unknown key", "description, system, scheme, design"),
    ('design = "lqr"', "design", "'lqr'", "passive, hinf_susp, hinf_nosusp"),
    ('system = "other"', "system", "'other'", "closed_loop, road_plant"),
    ("speed = -3.0", "speed", "-3.0", "a finite number > 0"),
    ("duration = 0.5", "duration", "0.5", "a finite number > 1"),
    ('speed = "fast"', "speed", "wrong type", "a finite number > 0"),
    ('[road]\nphase = "sideways"', "road.phase", "'sideways'", "coordinate, antiphase"),
    ('[road]\nclass = "Z"', "road.class", "'Z'", "A, B, C, D, E, F, G, H"),
    ("[road]\nlanes = 2", "road.lanes", "unknown key", "phase, class, seed, fade_in"),
    ("[plant]\nK_x = 1.0", "plant.K_x", "unknown key", "M_b, M_t"),
    ("[plant]\nuse_suspension_model = 1", "plant.use_suspension_model", "wrong type", "true or false"),
    ("[controller]\nC_f = 1.0", "controller.C_f", "unknown key", "v_eps"),
    ("[record]\nevery = 0", "record.every", "0", "an integer >= 1"),
    ('[record]\nvariables = ["a_z"]', "record.variables", "['a_z']", '"component.variable"'),
    ('duration = 2.0\n[[events]]\ntime = 2.0\nvariable = "plant.delta_f"\nvalue = 0.1',
     "events[0].time", "2.0", "0 <= time < duration = 2 s"),
]


@pytest.mark.parametrize("text, key, problem, allowed", BAD_SCENARIOS)
def test_scenario_errors_name_file_key_and_allowed_values(tmp_path, text, key, problem, allowed):
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError) as error:
        Scenario.load(path)
    message = str(error.value)
    assert message.startswith(f"{path}: {key}: ") and problem in message and allowed in message
    assert error.value.key == key


def test_command_line_errors_name_the_command_line():
    base = Scenario.load(SCENARIOS / "paper_antiphase.toml")
    with pytest.raises(ConfigError, match=r"^command line \(over .*paper_antiphase.toml\): road.phase: "
                                          r"'up' is not allowed; allowed: coordinate, antiphase"):
        base.with_overrides({"road.phase": "up"})


def test_system_file_errors_name_file_and_key(tmp_path):
    path = tmp_path / "loop.toml"
    path.write_text('step = 1e-3\nconnections = [["road.z_r1", "car.z_r1"]]\n'
                    '[[components]]\nname = "road"\nfmu = "Road.fmu"\n')
    with pytest.raises(ConfigError, match=rf"^{path}: connections\[0\]: .* with a component of road"):
        load_system(path)


@pytest.fixture
def closed(monkeypatch):
    """Names of the instances the master closed, in order."""
    names = []
    close = master.Slave.close

    def spy(self):
        names.append(self.name)
        close(self)
    monkeypatch.setattr(master.Slave, "close", spy)
    return names


def test_event_on_a_connected_input_is_refused(fmu_dir, closed):
    # Its source sets it before every step, so the event would have no effect.
    with pytest.raises(ValueError, match=r"plant.z_r1 is connected to road.z_r1"):
        simulate(load_system("road_plant"), fmu_dir, 1.0, events=[Event(0.5, "plant.z_r1", 0.1)])
    assert sorted(closed) == ["plant", "road"]


def test_fmu_error_mid_run_names_fmu_call_and_time_and_frees_all(fmu_dir, closed):
    system = load_system("closed_loop" if has_controller(fmu_dir) else "road_plant")
    with pytest.raises(FmuError) as error:
        simulate(system, fmu_dir, 1.0, events=[Event(0.5, "plant.delta_f", math.nan)])
    message = str(error.value)
    assert message.startswith("plant: fmi2DoStep at t = 0.5 s returned discard")
    # The plant's own log message, although the controller was instantiated after it
    # (fmpy's logger proxy has one process-wide target; harness.engine.fmu routes the messages).
    assert "input delta_f = nan is not allowed" in message
    assert error.value.fmu == "plant" and error.value.time == 0.5
    assert sorted(closed) == sorted(system.names)          # every instance terminated and freed
    # Nothing is left over: the same process runs the next simulation.
    assert simulate(system, fmu_dir, 0.1).info["steps"] == 100


def test_bad_parameter_from_the_command_line(fmu_dir, tmp_path, caplog, closed):
    argv = ["run", "--duration", "1.5", "--fmus", str(fmu_dir), "--out", str(tmp_path)]
    assert main([*argv, "--set", "plant.M_b=nan"]) == 1
    assert "plant: fmi2SetReal (M_b) at t = 0 s returned error" in caplog.text     # refused by the setter
    assert "M_b = nan is not allowed: " in caplog.text      # the FMU's message; its range wording is the FMU's
    assert "plant" in closed and not (tmp_path / "metrics.json").exists()
    assert main(argv) == 0


def test_cli_run_writes_timeseries_and_metrics(fmu_dir, tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", str(SCENARIOS / "paper_antiphase.toml"), "--design", "passive", "--duration", "2",
                 "--seed", "4", "--set", "record.every=10", "--fmus", str(fmu_dir), "--out", str(out)])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert {"az_wk_rms", "ay_wd_rms", "az_rms", "ay_rms", "steps", "wall_time_s"} <= set(metrics)
    assert metrics["steps"] == 2000 and metrics["road"] == "antiphase" and metrics["design"] == "passive"
    # Antiphase road: the lateral motion is excited; the vertical CoG motion cancels by
    # symmetry up to rounding (about 1e-14 m/s^2).
    assert metrics["ay_wd_rms"] > 0.05 and metrics["az_wk_rms"] < 1e-9
    data = read_csv(out / "timeseries.csv")
    assert len(data) == 201 and data["time"][-1] == 2.0
    assert "plant.a_y" in data.dtype.names and "az_wk_rms" in capsys.readouterr().out


@pytest.mark.slow
def test_compare_writes_the_figures_and_the_table(fmu_dir, tmp_path):
    assert main(["compare", "--out", str(tmp_path), "--duration", "1.5", "--fmus", str(fmu_dir)]) == 0
    table = json.loads((tmp_path / "metrics.json").read_text())
    designs = DESIGNS if has_controller(fmu_dir) else ("passive",)
    assert list(table) == ["coordinate", "antiphase"] and all(list(t) == list(designs) for t in table.values())
    lines = (tmp_path / "metrics.md").read_text().splitlines()
    assert sum(line.startswith(("| coordinate |", "| antiphase |")) for line in lines) == 2 * len(designs)
    for name in ("fig16_time_histories", "fig17_lissajous", "fig18_psd"):
        assert (tmp_path / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_road_fmu_s_random_amplitudes_are_the_python_road_s(fmu_dir):
    from semiactive.road import RoadInput, RoadProfile
    h, n = 1e-3, 1000
    params = {"road": {"amplitudes": "random", "seed": 3, "road_class": "D"}}
    r = simulate(load_system("road_plant"), fmu_dir, n * h, step=h, parameters=params, record=["road.z_r1"])
    road = RoadInput(RoadProfile.iso8608("D", seed=3, amplitudes="random"), 16.7, 2.8)
    expected = [road.heights(0.0)[0]] + [road.heights(k * h + h)[0] for k in range(n)]
    assert r["road.z_r1"].tolist() == expected                       # same code, same doubles
    fixed = RoadInput(RoadProfile.iso8608("D", seed=3), 16.7, 2.8)
    assert not np.allclose(expected, [fixed.heights(k * h)[0] for k in range(n + 1)])
    with pytest.raises(FmuError, match=r"amplitudes = 'rayleigh' is not allowed: one of fixed, random"):
        simulate(load_system("road_plant"), fmu_dir, 0.01, parameters={"road": {"amplitudes": "rayleigh"}})


def test_road_holding_metrics_of_the_cosimulation_equal_the_monolithic_loop_s(fmu_dir):
    from harness.definition.metrics import metrics
    s = Scenario.from_data({"duration": 3.0, "road": {"phase": "antiphase", "class": "D"}}, "test")
    cosim = metrics(runner.run(s, fmu_dir), s.plant_params())
    ref = metrics(runner.reference(s, fmu_dir), s.plant_params())
    keys = ("ay_meas_wd_rms", "tire_load_rms_front", "tire_load_rms_rear", "tire_tension_fraction_any")
    assert cosim["tire_load_rms_front"] > 0.1
    for key in keys:
        assert cosim[key] == pytest.approx(ref[key], rel=RTOL, abs=1e-15), key


def test_the_plant_fmu_s_tire_liftoff_is_the_python_plant_s(fmu_dir):
    from semiactive.parameters import PlantParams
    from semiactive.plant import PLANT_OUTPUT_INDEX, DiscretePlant

    from harness.engine.fmu import Slave
    h, n = 1e-3, 600
    p = PlantParams()
    x = p.V * (np.arange(n) + 1) * h            # a 10 cm bump under the front wheels at 5 m
    s = (x - 5.0) / 1.0
    bump = np.where((s > 0) & (s < 1), 0.05 * (1 - np.cos(2 * np.pi * s)), 0.0)
    names = ["z_b1", "z_s1", "F_y1", "a_z1"]          # the FMU has no z_t (docs/fmus.md)
    for liftoff in (False, True):
        model = DiscretePlant(p.with_values(tire_liftoff=liftoff), h)
        with Slave(fmu_dir / "VehiclePlant.fmu", "plant") as plant:
            plant.instantiate()
            plant.set_start_values({"tire_liftoff": liftoff})
            plant.enter_initialization()
            plant.exit_initialization()
            inputs, outputs = plant.vr("z_r1", "z_r2", *(f"c_cmd{i}" for i in (1, 2, 3, 4))), plant.vr(*names)
            lowest = math.inf
            for k in range(n):
                plant.fmu.setReal(inputs, [bump[k], bump[k], *p.damper.passive])
                plant.do_step(k * h, h)
                model.step([bump[k], bump[k], 0.0, 0.0], p.damper.passive)
                assert plant.fmu.getReal(outputs) == [model.y[PLANT_OUTPUT_INDEX[m]] for m in names]
                lowest = min(lowest, model.y[PLANT_OUTPUT_INDEX["z_t1"]])
        assert lowest < -0.03          # the wheel leaves the road (static deflection 2 cm)
