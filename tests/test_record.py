"""Every output folder records its inputs: ``scenario.toml`` of ``run`` (which reproduces
the run bit for bit), the scenarios ``compare`` ran, ``study.toml`` of a study; ``--set``
and a scenario file for ``compare`` and ``study``; options refused where they do not
apply; the default recording."""
import json
import math
import tempfile
import tomllib
from pathlib import Path

import pytest
from fmpy.util import read_csv

from harness import design_report as cmp
from harness import runner
from harness.__main__ import main
from harness.definition.config import ConfigError, toml_text
from harness.definition.metrics import METRIC_SIGNALS
from harness.definition.scenario import DEFAULT_RECORD, Scenario
from harness.definition.systems import load_system
from harness.studies.cli import run as study_run
from harness.studies.damping import Damping
from harness.studies.kw2 import Kw2
from harness.studies.study import overriding, run_study

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


# -- The TOML writer -------------------------------------------------------------------------

def test_toml_text_reads_back_to_the_same_values():
    data = {"description": 'quote " backslash \\ tab \t newline \n del \x7f nul \x00 é 😀',
            "int": -3, "big": 2 ** 62, "yes": True, "no": False,
            "floats": [0.1, 16.7, 1e-300, 5e-324, 1.7976931348623157e308, -0.0, 1e16, 2.5e-7],
            "special": [math.inf, -math.inf], "names": ["plant.a_z", "road.z_r1"], "empty": [],
            "odd key": 1, "plant": {"K_f": 30000.0, "use_suspension_model": True},
            "empty_table": {}, "parameters": {"road": {"phase": "antiphase"}, "plant": {"V": 16.7}},
            "events": [{"time": 1.0, "variable": "plant.c_cmd1", "value": 100.0},
                       {"time": 2.0, "variable": "plant.c_cmd2", "value": math.inf}]}
    back = tomllib.loads(toml_text(data))
    assert back == data
    assert all(math.copysign(1.0, a) == math.copysign(1.0, b) for a, b in zip(back["floats"], data["floats"]))
    assert math.isnan(tomllib.loads(toml_text({"x": math.nan}))["x"])


def test_toml_text_refuses_a_value_it_has_no_form_for_naming_the_key():
    with pytest.raises(TypeError, match=r"plant\.K_f"):
        toml_text({"plant": {"K_f": None}})


# -- run: scenario.toml ------------------------------------------------------------------------

def test_run_records_its_resolved_scenario_which_reproduces_the_run_bit_for_bit(fmu_dir, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    assert main(["run", str(SCENARIOS / "paper_antiphase.toml"), "--design", "passive", "--duration", "2",
                 "--seed", "3", "--set", "plant.K_f=30000", "--set", "record.every=2",
                 "--fmus", str(fmu_dir), "--out", str(first)]) == 0
    recorded = tomllib.loads((first / "scenario.toml").read_text())
    assert recorded["design"] == "passive" and recorded["duration"] == 2.0 and recorded["road"]["seed"] == 3
    assert recorded["plant"]["K_f"] == 30000 and recorded["record"]["every"] == 2
    assert recorded["road"]["phase"] == "antiphase" and recorded["speed"] == 16.7
    assert recorded["parameters"]["plant"]["K_f"] == 30000.0         # the start values set
    assert main(["run", str(first / "scenario.toml"), "--fmus", str(fmu_dir), "--out", str(second)]) == 0
    a, b = (json.loads((d / "metrics.json").read_text()) for d in (first, second))
    for key in ("timeseries_sha256", "az_wk_rms", "ay_wd_rms", "az_rms", "ay_rms", "steps"):
        assert a[key] == b[key], key
    assert (first / "timeseries.csv").read_bytes() == (second / "timeseries.csv").read_bytes()
    assert (first / "scenario.toml").read_text() == (second / "scenario.toml").read_text()
    # The labels come from the recorded scenario.
    assert (a["design"], a["road"], a["scenario"]) == ("passive", "antiphase", "scenario.toml")


def test_a_recorded_scenario_whose_start_values_changed_is_refused_naming_the_value():
    scenario = Scenario.load(SCENARIOS / "paper_coordinate.toml")
    system = load_system(scenario.system)
    data = scenario.resolved(scenario.parameters(system))
    assert Scenario.from_data(data, "recorded").parameters(system) == scenario.parameters(system)
    data["parameters"]["road"]["wheelbase"] = 2.9
    with pytest.raises(ConfigError, match=r"parameters\.road\.wheelbase: recorded 2\.9"):
        Scenario.from_data(data, "recorded").parameters(system)
    # An override makes a new scenario: the old start values no longer apply.
    changed = Scenario.from_data(data, "recorded").with_overrides({"plant.K_f": 30000.0})
    assert changed.parameters(system)["plant"]["K_f"] == 30000.0


def test_the_resolved_scenario_is_the_same_scenario():
    for path in SCENARIOS.glob("*.toml"):
        scenario = Scenario.load(path)
        again = Scenario.from_data(tomllib.loads(toml_text(scenario.resolved())), "again")
        for field in ("description", "system", "design", "speed", "duration", "step", "road", "plant",
                      "controller", "record", "every", "events"):
            assert getattr(again, field) == getattr(scenario, field), (path.name, field)


# -- The default recording ---------------------------------------------------------------------

def test_without_record_variables_the_outputs_hold_the_metrics_and_figures_signals(fmu_dir, tmp_path):
    assert set(METRIC_SIGNALS) | set(cmp.FIGURE_SIGNALS) == set(DEFAULT_RECORD)
    assert main(["run", "--duration", "2", "--fmus", str(fmu_dir), "--out", str(tmp_path / "d")]) == 0
    assert read_csv(str(tmp_path / "d" / "timeseries.csv")).dtype.names == ("time", *DEFAULT_RECORD)
    assert main(["run", "--duration", "2", "--set", 'record.variables="all"', "--fmus", str(fmu_dir),
                 "--out", str(tmp_path / "all")]) == 0
    assert len(read_csv(str(tmp_path / "all" / "timeseries.csv")).dtype.names) > 20
    # The paper's scenarios keep the variables they list.
    listed = tomllib.loads((SCENARIOS / "paper_antiphase.toml").read_text())["record"]["variables"]
    assert Scenario.load(SCENARIOS / "paper_antiphase.toml").record == tuple(listed)


def test_a_name_recorded_twice_is_refused_naming_the_file_the_key_and_the_names(tmp_path, caplog):
    path = tmp_path / "twice.toml"
    path.write_text('[record]\nvariables = ["plant.a_z", "plant.a_y", "plant.a_z", "road.z_r1", "plant.a_y", '
                    '"plant.a_z"]\n')
    with pytest.raises(ConfigError) as error:
        Scenario.load(path)
    assert str(error.value) == (f"{path}: record.variables: 'plant.a_z' (3 times), 'plant.a_y' (2 times) given more "
                                "than once; allowed: each name once")
    # 2000 copies of one name: refused before any FMU is loaded, not an 80 MB CSV.
    copies = "[" + ", ".join(['"plant.a_z"'] * 2000) + "]"
    assert main(["run", "--set", f"record.variables={copies}", "--fmus", str(tmp_path), "--out",
                 str(tmp_path / "run")]) == 1
    assert "record.variables: 'plant.a_z' (2000 times) given more than once; allowed: each name once" in caplog.text
    assert not (tmp_path / "run").exists()


# -- compare -----------------------------------------------------------------------------------

@pytest.mark.slow          # compare: every design on both roads
def test_compare_sets_keys_in_every_run_and_records_the_scenarios_it_ran(fmu_dir, tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", "--duration", "2", "--set", "plant.K_f=30000", "--fmus", str(fmu_dir),
                 "--out", str(out)]) == 0
    files = sorted(p.name for p in (out / cmp.INPUTS_DIR).glob("*.toml"))
    designs = cmp.available_designs(fmu_dir)
    assert files == sorted(f"{road}_{d}.toml" for road in cmp.ROADS for d in designs)
    table = json.loads((out / "metrics.json").read_text())
    recorded = out / cmp.INPUTS_DIR / "antiphase_passive.toml"
    assert tomllib.loads(recorded.read_text())["plant"]["K_f"] == 30000
    # A recorded scenario reproduces its run of the comparison.
    assert main(["run", str(recorded), "--fmus", str(fmu_dir), "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "metrics.json").read_text())
    assert again["ay_wd_rms"] == table["antiphase"]["passive"]["ay_wd_rms"]


def test_compare_refuses_to_set_what_it_sets_itself(fmu_dir, tmp_path, caplog):
    assert main(["compare", "--set", "design=passive", "--fmus", str(fmu_dir), "--out", str(tmp_path / "x")]) == 1
    assert "design: compare sets it itself" in caplog.text and not (tmp_path / "x").exists()
    with pytest.raises(ConfigError, match=r"plant\.K_f: 'stiff' has the wrong type"):
        cmp.scenarios(fmu_dir, 2.0, 1, overrides={"plant.K_f": "stiff"})


def test_compare_runs_from_a_scenario_file_on_both_roads(fmu_dir, tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('duration = 3.0\n[road]\nclass = "D"\nseed = 4\n')
    runs = cmp.scenarios(fmu_dir, None, None, scenario=path)
    assert set(runs) == set(cmp.ROADS)
    for road, by_design in runs.items():
        for design, s in by_design.items():
            assert (s.road.phase, s.design, s.road.road_class, s.road.seed, s.duration) == (road, design, "D", 4, 3.0)


# -- study -------------------------------------------------------------------------------------

def _study_args(*argv):
    from argparse import ArgumentParser

    from harness.studies.cli import add_arguments

    p = ArgumentParser()
    add_arguments(p)
    return p.parse_args(list(argv))


@pytest.mark.parametrize("argv, message", [
    (["damping", "--duration", "5"], "--duration does not apply to study damping: it is an option of study throughput"),
    (["kw2", "--runs", "4"], "--runs does not apply to study kw2"),
    (["throughput", "--quick"], "--quick does not apply to study throughput"),
    (["throughput", "--set", "plant.K_f=1"], "--set does not apply to study throughput"),
])
def test_a_study_refuses_an_option_that_does_not_apply_to_it(tmp_path, argv, message):
    with pytest.raises(SystemExit, match=message):
        study_run(_study_args(*argv, "--out", str(tmp_path)))


def test_a_study_refuses_to_set_a_key_it_sweeps_naming_it():
    study = Damping().quick()
    with pytest.raises(ConfigError, match=r"plant\.C_f: study damping sets it itself"):
        overriding(study, study.runs(), {"plant.C_f": 100.0})
    with pytest.raises(ConfigError, match=r"design: study kw2 sets it itself"):
        overriding(Kw2().quick(), Kw2().quick().runs(), {"design": "passive"})
    with pytest.raises(ConfigError, match=r"plant\.K_f: 'stiff' has the wrong type"):
        overriding(study, study.runs(), {"plant.K_f": "stiff"})


@pytest.mark.slow
def test_a_study_sets_keys_in_every_run_and_records_its_inputs(tmp_path, monkeypatch):
    """A real Dask client with its worker in this process (threads), so that the task
    replaced here is the one the worker runs; what each run was given is read back from
    its stored record."""
    from distributed import Client

    from harness import studies

    def task(spec, fmu_dir, out_dir, upstream=None):
        plant = spec["scenario"]["plant"]
        return {"az_wk_rms": plant["C_f"] / plant["K_f"], "ay_wd_rms": plant["C_r"] / plant["K_f"]}

    monkeypatch.setitem(studies.TASKS, "cosim", task)
    scenario = tmp_path / "s.toml"
    scenario.write_text("[road]\nclass = \"D\"\n")
    with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as client:
        doc = run_study(Damping().quick(), tmp_path / "st", client, "unused", quick=True, progress=False,
                        overrides={"road.class": "D", "plant.K_f": 30000.0}, scenario=scenario)
    assert doc["runs"]["ok"] == doc["runs"]["total"] > 0
    seen = [json.loads(path.read_text())["spec"] for path in (tmp_path / "st" / "runs").glob("*.json")]
    assert len(seen) == doc["runs"]["total"]
    assert all(s["scenario"]["plant"]["K_f"] == 30000.0 and s["scenario"]["road"]["class"] == "D" for s in seen)
    inputs = tomllib.loads((tmp_path / "st" / "study.toml").read_text())
    assert inputs["study"]["name"] == "damping" and inputs["study"]["quick"] is True
    assert inputs["study"]["parameters"]["duration"] == 4.0
    assert inputs["overrides"] == {"road.class": "D", "plant.K_f": 30000.0}
    assert inputs["scenario"] == str(scenario)


def test_the_coupling_scheme_is_a_scenario_key_that_the_record_keeps(fmu_dir, tmp_path):
    out = tmp_path / "jacobi"
    assert main(["run", "--design", "hinf_susp", "--duration", "2", "--scheme", "jacobi",
                 "--fmus", str(fmu_dir), "--out", str(out)]) == 0
    recorded = tomllib.loads((out / "scenario.toml").read_text())
    assert recorded["scheme"] == "jacobi"
    again = csv_sha(Scenario.load(out / "scenario.toml"), fmu_dir)
    seidel = csv_sha(Scenario.load(out / "scenario.toml").with_overrides({"scheme": "gauss-seidel"}), fmu_dir)
    assert json.loads((out / "metrics.json").read_text())["timeseries_sha256"] == again
    assert seidel != again
    with pytest.raises(ConfigError, match=r"scheme: 'sideways' is not allowed; allowed: gauss-seidel, jacobi"):
        Scenario.from_data({"scheme": "sideways"}, "s")


def csv_sha(scenario, fmu_dir) -> str:
    """The SHA-256 of the CSV a run of ``scenario`` writes."""
    with tempfile.TemporaryDirectory() as out:
        return runner.write_outputs(runner.run(scenario, fmu_dir), scenario, out, fmu_dir)["timeseries_sha256"]
