"""A user's own FMU in a system: a plain pythonfmu skyhook controller (no ModelStructure
dependencies, pythonfmu's defaults throughout) and a system file in a folder of the
user's, run by the harness with the project's Road and VehiclePlant and checked against a
hand-written fmpy loop; component tables of the scenario, FMI 2.0's defaults, and the
errors a user meets first."""
import json
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from semiactive.parameters import PlantParams

from harness import runner
from harness.__main__ import main
from harness.definition.config import ConfigError
from harness.definition.mapping import PAPER_FMUS
from harness.definition.scenario import Scenario
from harness.definition.systems import load_system
from harness.engine.fmu import Slave
from harness.engine.master import UnconnectableError, simulate

SKYHOOK = '''
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Skyhook(Fmi2Slave):
    """Semi-active skyhook: the damping that makes each damper's force -c_sky * v_b."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.c_sky, self.c_min, self.c_max, self.on = 2500.0, 300.0, 4000.0, True
        for name in ("c_sky", "c_min", "c_max"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        self.register_variable(Boolean("on", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete))
        for i in range(1, 5):
            for name, causality in (("v_b", Fmi2Causality.input), ("v_s", Fmi2Causality.input),
                                    ("c_cmd", Fmi2Causality.output)):
                setattr(self, f"{name}{i}", 0.0)
                self.register_variable(Real(f"{name}{i}", causality=causality))

    def do_step(self, current_time, step_size):
        for i in range(1, 5):
            v_b, v_s = getattr(self, f"v_b{i}"), getattr(self, f"v_s{i}")
            # The damper's force is -c * v_s: it pulls against the body's motion v_b when
            # both have one sign, and then c = c_sky * v_b / v_s gives -c_sky * v_b.
            c = self.c_sky * v_b / v_s if self.on and v_b * v_s > 0 else self.c_min
            setattr(self, f"c_cmd{i}", min(max(c, self.c_min), self.c_max))
        return True
'''

CORNERS = range(1, 5)


def _system_text(controller: str = "skyhook", order=("road", "plant", "controller"), extra=()) -> str:
    connections = [*(f'["road.z_r{i}", "plant.z_r{i}"]' for i in CORNERS),
                   *(f'["plant.{v}{i}", "{controller}.{v}{i}"]' for v in ("v_b", "v_s") for i in CORNERS),
                   *(f'["{controller}.c_cmd{i}", "plant.c_cmd{i}"]' for i in CORNERS), *extra]
    fmus = {"road": "Road.fmu", "plant": "VehiclePlant.fmu", "controller": "Skyhook.fmu"}
    components = "".join(f'\n[[components]]\nname = "{controller if c == "controller" else c}"\nfmu = "{fmus[c]}"\n'
                         for c in order)
    return 'description = "a skyhook of my own"\nconnections = [\n  ' + ",\n  ".join(connections) + "\n]\n" + components


@pytest.fixture(scope="module")
def own(tmp_path_factory):
    """A folder of the user's: Skyhook.py, the Skyhook.fmu pythonfmu builds from it, and
    a system file beside them."""
    folder = tmp_path_factory.mktemp("mine")
    (folder / "Skyhook.py").write_text(SKYHOOK)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "Skyhook.py", "-d", "."], cwd=folder,
                   check=True, capture_output=True)
    (folder / "skyhook.toml").write_text(_system_text())
    return folder


def _scenario(system, duration=2.0, **tables) -> Scenario:
    return Scenario.from_data({"system": str(system), "duration": duration, **tables}, "my scenario")


def test_the_plain_pythonfmu_fmu_has_the_fmi_defaults_this_test_is_about(own):
    md = read_model_description(str(own / "Skyhook.fmu"))
    assert md.outputs and all(u.dependencies is None for u in md.outputs)   # "depends on all inputs"
    with Slave(own / "Skyhook.fmu", "skyhook") as s:
        assert s.feedthrough("c_cmd1") == {f"{v}{i}" for v in ("v_b", "v_s") for i in CORNERS} | {"on"}


def _hand_loop(own, fmu_dir, n: int, c_max: float):
    """The closed loop written out with fmpy: road -> plant -> skyhook each 1 ms step, the
    plant's commands those the skyhook gave at the step before, the start values only
    those the scenario implies (speed, the road's wheelbase, the skyhook's c_max)."""
    p = PlantParams()
    paths = {"road": fmu_dir / "Road.fmu", "plant": fmu_dir / "VehiclePlant.fmu", "skyhook": own / "Skyhook.fmu"}
    mds = {k: read_model_description(str(v)) for k, v in paths.items()}
    vr = {k: {v.name: v.valueReference for v in md.modelVariables} for k, md in mds.items()}
    fmus = {}
    for name, path in paths.items():
        fmu = FMU2Slave(guid=mds[name].guid, unzipDirectory=extract(str(path)), instanceName=name,
                        modelIdentifier=mds[name].coSimulation.modelIdentifier)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0, stopTime=n * 1e-3)
        fmus[name] = fmu
    road, plant, sky = fmus["road"], fmus["plant"], fmus["skyhook"]
    road.setReal([vr["road"]["V"], vr["road"]["wheelbase"]], [16.7, p.vehicle.wheelbase])
    plant.setReal([vr["plant"]["V"]], [16.7])
    sky.setReal([vr["skyhook"]["c_max"]], [c_max])
    for fmu in fmus.values():
        fmu.enterInitializationMode()
    for fmu in fmus.values():
        fmu.exitInitializationMode()
    z_r = [vr["road"][f"z_r{i}"] for i in CORNERS]
    plant_in = [vr["plant"][f"{v}{i}"] for v in ("z_r", "c_cmd") for i in CORNERS]
    plant_out = [vr["plant"][f"{v}{i}"] for v in ("v_b", "v_s") for i in CORNERS] + [vr["plant"]["a_z"]]
    sky_in = [vr["skyhook"][f"{v}{i}"] for v in ("v_b", "v_s") for i in CORNERS]
    c_cmd = [vr["skyhook"][f"c_cmd{i}"] for i in CORNERS]
    a_z = []
    command = sky.getReal(c_cmd)
    for k in range(n):
        t = k * 1e-3
        road.doStep(t, 1e-3)
        plant.setReal(plant_in, road.getReal(z_r) + command)
        plant.doStep(t, 1e-3)
        y = plant.getReal(plant_out)
        sky.setReal(sky_in, y[:8])
        sky.doStep(t, 1e-3)
        command = sky.getReal(c_cmd)
        a_z.append(y[8])
    for fmu in fmus.values():
        fmu.terminate()
        fmu.freeInstance()
    return np.array(a_z)


def test_the_harness_runs_a_users_fmu_and_system_as_a_hand_written_fmpy_loop_does(own, fmu_dir):
    scenario = _scenario(own / "skyhook.toml", skyhook={"c_max": 2500.0})
    result = runner.run(scenario, fmu_dir)
    expected = _hand_loop(own, fmu_dir, 2000, 2500.0)
    assert np.array_equal(result["plant.a_z"][1:], expected)
    assert np.std(expected) > 0.05                               # a road was driven
    # The skyhook acted: its commands span its range, which differs from the passive run's.
    commands = result["skyhook.c_cmd1"][1:]                      # row 0: its value before any step
    assert commands.min() == 300.0 and commands.max() == 2500.0
    passive = runner.run(_scenario("road_plant"), fmu_dir)
    assert not np.array_equal(passive["plant.a_z"], result["plant.a_z"])


def test_the_harness_sets_only_what_the_scenario_names_on_a_users_component(own, fmu_dir):
    values = runner.start_values(_scenario(own / "skyhook.toml", skyhook={"c_max": 2500}), fmu_dir)
    assert values["skyhook"] == {"c_max": 2500}
    assert runner.start_values(_scenario(own / "skyhook.toml"), fmu_dir)["skyhook"] == {}
    # The paper's components keep their meaning: the road's wheelbase is the plant's.
    assert values["road"]["wheelbase"] == PlantParams().vehicle.wheelbase and values["plant"]["V"] == 16.7


def test_the_output_folder_records_and_labels_a_users_run(own, fmu_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(own)                          # the system as a path relative to the current folder
    out = tmp_path / "out"
    assert main(["run", "--system", "skyhook.toml", "--set", "skyhook.c_max=2500", "--duration", "2",
                 "--fmus", str(fmu_dir), "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["design"] == "skyhook" and metrics["system"] == str(own / "skyhook.toml")
    recorded = tomllib.loads((out / "scenario.toml").read_text())
    assert recorded["skyhook"] == {"c_max": 2500} and "design" not in recorded
    assert recorded["parameters"]["skyhook"] == {"c_max": 2500}
    # Run again from its record, in another folder: the same run, bit for bit.
    monkeypatch.chdir(tmp_path)
    again = runner.run(Scenario.load(out / "scenario.toml"), fmu_dir)
    first = runner.run(_scenario(own / "skyhook.toml", skyhook={"c_max": 2500}), fmu_dir)
    assert np.array_equal(again["plant.a_z"], first["plant.a_z"])


def test_a_users_fmu_is_found_beside_the_system_file_and_the_others_in_the_fmu_directory(own):
    system = load_system(own / "skyhook.toml")
    places = {c.name: c.base for c in system.components}
    assert places == {"road": None, "plant": None, "skyhook": own.resolve()}


@pytest.mark.parametrize("value, allowed", [('"stiff"', r"a number \(a Real\)"), ("true", r"a number \(a Real\)")])
def test_a_start_value_of_the_wrong_type_is_refused_naming_the_variable(own, fmu_dir, value, allowed):
    scenario = _scenario(own / "skyhook.toml").with_overrides({"skyhook.c_max": tomllib.loads(f"v = {value}")["v"]})
    with pytest.raises(ConfigError, match=rf"skyhook\.c_max: .* is not allowed; allowed: {allowed}"):
        runner.run(scenario, fmu_dir)


def test_an_unknown_variable_of_a_users_component_is_named_with_the_known_ones(own, fmu_dir):
    with pytest.raises(ConfigError, match=r"skyhook\.c_maxx: no such variable; allowed: its variables c_sky, "):
        runner.run(_scenario(own / "skyhook.toml", skyhook={"c_maxx": 1.0}), fmu_dir)


def test_an_output_cannot_be_given_a_start_value(own, fmu_dir):
    with pytest.raises(ConfigError, match=r"skyhook\.c_cmd1: a continuous output with initial = calculated"):
        runner.run(_scenario(own / "skyhook.toml", skyhook={"c_cmd1": 1.0}), fmu_dir)


def test_a_users_fmu_named_like_the_papers_controller_is_told_why_it_gets_its_parameters(own, fmu_dir, tmp_path):
    (tmp_path / "Skyhook.fmu").write_bytes((own / "Skyhook.fmu").read_bytes())
    (tmp_path / "mine.toml").write_text(_system_text("controller"))
    with pytest.raises(ConfigError, match=r"controller\.design: no such variable; .*the harness gives a component "
                                          r"named 'controller' the start values of the project's HinfController\.fmu"):
        runner.run(_scenario(tmp_path / "mine.toml"), fmu_dir)


def test_connections_between_types_that_cannot_be_connected_are_refused_by_name(own, fmu_dir, tmp_path):
    (tmp_path / "Skyhook.fmu").write_bytes((own / "Skyhook.fmu").read_bytes())
    (tmp_path / "typed.toml").write_text(_system_text(extra=['["plant.a_z", "skyhook.on"]']))
    with pytest.raises(UnconnectableError, match=r"connection plant\.a_z -> skyhook\.on: plant\.a_z is a Real, "
                                                 r"skyhook\.on a Boolean: types that cannot be connected"):
        simulate(load_system(tmp_path / "typed.toml"), fmu_dir, 0.01)


def test_missing_dependencies_mean_all_inputs_so_a_controller_stepped_first_is_an_algebraic_loop(own, fmu_dir,
                                                                                                  tmp_path):
    (tmp_path / "Skyhook.fmu").write_bytes((own / "Skyhook.fmu").read_bytes())
    (tmp_path / "first.toml").write_text(_system_text(order=("controller", "road", "plant")))
    with pytest.raises(ValueError, match=r"skyhook\.c_cmd1 depends directly on skyhook\.v_[bs]\d, which is set "
                                         r"from plant\.v_[bs]\d after skyhook steps"):
        simulate(load_system(tmp_path / "first.toml"), fmu_dir, 0.01)


def test_a_component_named_like_a_scenario_key_is_refused(own, tmp_path):
    (tmp_path / "record.toml").write_text(_system_text("record"))
    with pytest.raises(ConfigError, match=r"component named 'record', a key of the scenario itself"):
        _scenario(tmp_path / "record.toml")


def test_a_table_for_a_component_the_system_does_not_have_is_refused(own):
    with pytest.raises(ConfigError, match=r"my scenario: groundhook: unknown key; allowed: .*skyhook"):
        _scenario(own / "skyhook.toml", groundhook={"c_max": 1.0})


def test_the_paper_fmus_are_the_closed_loops_components():
    assert {c.name: c.fmu for c in load_system("closed_loop").components} == PAPER_FMUS


def test_the_paper_scenarios_keep_their_start_values(fmu_dir):
    """A system file of the paper's components, given by path, runs as the shipped name does."""
    from harness.paths import SYSTEMS_DIR

    by_name = runner.start_values(Scenario.from_data({"design": "hinf_susp"}, "s"), fmu_dir)
    by_path = runner.start_values(
        Scenario.from_data({"design": "hinf_susp", "system": str(SYSTEMS_DIR / "closed_loop.toml")}, "s"), fmu_dir)
    assert by_name == by_path and set(by_name) == {"road", "plant", "controller"}
    assert by_name["controller"]["design"] == "hinf_susp"


def test_the_system_file_of_the_docs_is_this_tests():
    """docs/cosimulation.md shows this test's system file, abridged: valid TOML, the same
    components, connections that this one makes."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "cosimulation.md").read_text()
    block = doc[doc.index("    # my/skyhook.toml"):doc.index("    python -m harness run --system my/skyhook.toml")]
    shown = tomllib.loads(textwrap.dedent(block))
    mine = tomllib.loads(_system_text())
    assert shown["components"] == mine["components"]
    assert shown["connections"] and all(c in mine["connections"] for c in shown["connections"])


def test_a_missing_fmu_is_named_with_where_it_was_looked_for(own, fmu_dir, tmp_path):
    (tmp_path / "lost.toml").write_text(_system_text())
    with pytest.raises(FileNotFoundError, match=rf"component skyhook: no Skyhook.fmu beside {tmp_path}/lost.toml or "
                                                rf"in {fmu_dir} \(--fmus\)$"):
        runner.run(_scenario(tmp_path / "lost.toml"), fmu_dir)
    with pytest.raises(FileNotFoundError, match=r"component plant: no VehiclePlant.fmu .*; component skyhook: .*; "
                                                r"build the project's FMUs with semiactive build --out DIR"):
        runner.run(_scenario(tmp_path / "lost.toml"), tmp_path)
