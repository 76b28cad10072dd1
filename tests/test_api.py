"""The Python API (`harness.api`) and ``harness plot``: every example of docs/cosimulation.md's
section "Python API" runs, the API writes the files ``harness run`` writes, and its errors
are the command line's."""
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harness import api
from harness.__main__ import main
from harness.definition.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "cosimulation.md"
#: The PNG file signature.
PNG = b"\x89PNG\r\n\x1a\n"


def _section_blocks() -> list[str]:
    """The fenced ``python`` blocks of the docs' section "Python API", in order."""
    text = DOCS.read_text(encoding="utf-8")
    start = text.index("\n## Python API")
    end = text.find("\n## ", start + 1)
    return re.findall(r"^```python\n(.*?)^```$", text[start:end if end >= 0 else None], re.S | re.M)


BLOCKS = _section_blocks()


def test_the_docs_section_has_its_examples():
    # A section whose fences were renamed would leave the test below with nothing to run.
    assert len(BLOCKS) >= 4 and all("harness" in block for block in BLOCKS)


@pytest.mark.parametrize("index", [pytest.param(i, marks=[pytest.mark.slow] * ("run_study" in block))
                                   for i, block in enumerate(BLOCKS)])
def test_every_example_of_the_docs_runs(index, fmu_dir, tmp_path, monkeypatch):
    """Each block in a fresh namespace (as a script: ``__name__`` is ``"__main__"``), in an
    empty folder whose ``build/fmus`` is the test's FMUs, the API's default ``fmus``."""
    (tmp_path / "build").mkdir()
    (tmp_path / "build" / "fmus").symlink_to(fmu_dir, target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    exec(compile(BLOCKS[index], f"{DOCS.name}, Python API, block {index + 1}", "exec"), {"__name__": "__main__"})


def test_a_scenario_from_a_dict_a_file_keywords_or_a_scenario(tmp_path):
    data = {"design": "hinf_susp", "road": {"phase": "antiphase"}}
    from_dict = api.load_scenario(data, duration=4, plant={"K_f": 30000})
    assert data == {"design": "hinf_susp", "road": {"phase": "antiphase"}}     # the caller's dict is not changed
    assert (from_dict.design, from_dict.road.phase, from_dict.duration, from_dict.plant) == \
        ("hinf_susp", "antiphase", 4.0, {"K_f": 30000})
    (tmp_path / "s.toml").write_text('design = "hinf_susp"\n[road]\nphase = "antiphase"\n')
    from_file = api.load_scenario(tmp_path / "s.toml", duration=4, plant={"K_f": 30000})
    assert from_file.resolved() == from_dict.resolved()
    assert api.load_scenario(str(tmp_path / "s.toml")).source == str(tmp_path / "s.toml")
    assert api.load_scenario(from_file) is from_file
    assert api.load_scenario().source == "defaults" and isinstance(api.load_scenario(), Scenario)
    with pytest.raises(TypeError, match="int is not allowed; allowed: None .*a dict, a TOML file's path"):
        api.load_scenario(3)


def test_a_bad_key_is_refused_as_on_the_command_line(tmp_path):
    with pytest.raises(api.ConfigError, match=r"speeed: unknown key; allowed: description, system, .*speed"):
        api.load_scenario(speeed=20)
    with pytest.raises(api.ConfigError, match=r"^dict: road.phase: 'sideways' is not allowed; allowed: .*antiphase"):
        api.load_scenario({"road": {"phase": "sideways"}})
    with pytest.raises(api.ConfigError, match=r"^command line \(over defaults\): road: 'antiphase' is not a table"):
        api.load_scenario(road="antiphase")


def test_run_writes_what_harness_run_writes(fmu_dir, tmp_path, monkeypatch):
    """The same scenario through the API and the command line: the same CSV (its hash),
    the same recorded scenario, the same metrics but the times."""
    monkeypatch.chdir(tmp_path)
    keys = ["design=hinf_susp", "duration=2", "road.phase=antiphase", "plant.K_f=30000"]
    assert main(["run", *[w for k in keys for w in ("--set", k)], "--fmus", str(fmu_dir), "--out", "cli"]) == 0
    r = api.run(design="hinf_susp", duration=2, road={"phase": "antiphase"}, plant={"K_f": 30000}, fmus=fmu_dir,
                out="api")
    cli = json.loads((tmp_path / "cli" / "metrics.json").read_text())
    ours = json.loads(json.dumps(r.metrics))           # as JSON holds them: fmi_calls' tuples are lists
    timing = ("wall_time_s", "step_time_s", "step_cpu_s")
    assert {k: v for k, v in ours.items() if k not in timing} == {k: v for k, v in cli.items() if k not in timing}
    assert (tmp_path / "api" / "scenario.toml").read_text() == (tmp_path / "cli" / "scenario.toml").read_text()
    assert r.directory == Path("api") and r.scenario.design == "hinf_susp"
    back = api.load_run(tmp_path / "api")
    assert back.metrics == ours and back.scenario is None
    for name in back.names:             # the CSV's columns read back to the same doubles
        assert np.array_equal(back[name], r[name]), name
    assert np.array_equal(back.time, r.time)


def test_the_reference_couples_in_the_scenarios_scheme(fmu_dir):
    """``scheme`` is the scenario's key for both: the reference reproduces the run it names."""
    keys = {"design": "hinf_susp", "duration": 1.5, "fmus": fmu_dir, "record": {"variables": ["plant.a_z"]}}
    jacobi, seidel = api.run(scheme="jacobi", **keys), api.reference(**keys)
    assert np.array_equal(api.reference(scheme="jacobi", **keys)["plant.a_z"], jacobi["plant.a_z"])
    assert not np.array_equal(seidel["plant.a_z"], jacobi["plant.a_z"])      # the schemes differ: a test that can fail


def test_the_metrics_are_the_catalogues_computed_ones_and_the_facts(fmu_dir):
    from harness.definition.metrics import COMPUTED

    r = api.run(duration=2, fmus=fmu_dir)
    assert [m.key for m in COMPUTED] == list(r.metrics)[:len(COMPUTED)]
    assert {"steps", "wall_time_s", "step_time_s", "step_cpu_s", "fmi_calls"} <= set(r.metrics)
    assert r.metrics["steps"] == 2000 and r.time.shape == (2001,) and r["plant.a_z"].shape == (2001,)


def test_a_bare_name_means_the_one_component_recording_it(fmu_dir):
    r = api.run(duration=2, fmus=fmu_dir, record={"variables": ["plant.a_z", "road.z_r1", "plant.z_r1"]})
    assert r["a_z"] is r["plant.a_z"]
    with pytest.raises(KeyError, match=r"'z_r1' is recorded by several components \(road.z_r1, plant.z_r1\)"):
        r["z_r1"]
    with pytest.raises(KeyError, match=r"^\"run: 'plant.nope' was not recorded; recorded: plant.a_z, "):
        r["plant.nope"]


def test_to_dataframe_without_pandas_says_how_to_install_it(monkeypatch):
    r = api.Run(np.arange(3.0), {"plant.a_z": np.zeros(3)}, {})
    monkeypatch.setitem(sys.modules, "pandas", None)         # import pandas then raises ImportError
    with pytest.raises(ImportError, match="needs pandas, which semiactive-suspension does not install: "
                                          "pip install pandas"):
        r.to_dataframe()


def test_to_dataframe_has_a_column_per_variable_indexed_by_time():
    pandas = pytest.importorskip("pandas")
    r = api.Run(np.arange(3.0) * 0.001, {"plant.a_z": np.array([0.0, 1.0, 2.0]), "plant.a_y": np.ones(3)}, {})
    frame = r.to_dataframe()
    assert isinstance(frame, pandas.DataFrame) and list(frame.columns) == ["plant.a_z", "plant.a_y"]
    assert frame.index.name == "time" and np.array_equal(frame.index.to_numpy(), r.time)
    assert np.array_equal(frame["plant.a_z"].to_numpy(), r["plant.a_z"])


def test_load_run_names_what_is_missing(tmp_path):
    with pytest.raises(FileNotFoundError, match=re.escape(f"{tmp_path / 'nothing' / 'timeseries.csv'}: not found")):
        api.load_run(tmp_path / "nothing")


@pytest.fixture(scope="module")
def run_dir(fmu_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plotted") / "run"
    api.run(duration=2, design="hinf_susp", fmus=fmu_dir, out=out)
    return out


def test_harness_plot_draws_the_ride_signals_by_default(run_dir, capsys):
    assert main(["plot", str(run_dir)]) == 0
    assert (run_dir / "signals.png").read_bytes().startswith(PNG)
    assert capsys.readouterr().out.strip() == str(run_dir / "signals.png")
    assert api.PLOT_SIGNALS == ("plant.a_z", "plant.a_y", "plant.phi")


def test_harness_plot_draws_the_signals_named_into_out(run_dir, tmp_path):
    assert main(["plot", str(run_dir), "plant.F_d1", "v_s1", "--out", str(tmp_path / "d.png")]) == 0
    assert (tmp_path / "d.png").read_bytes().startswith(PNG)


def test_harness_plot_names_the_file_the_signal_and_the_recorded_ones(run_dir, caplog):
    assert main(["plot", str(run_dir), "plant.a_z", "plant.F_y9"]) == 1
    assert (f"{run_dir / 'timeseries.csv'}: 'plant.F_y9' was not recorded; recorded: plant.a_z, plant.a_y, "
            "plant.phi, ") in caplog.text, caplog.text
    assert "Traceback" not in caplog.text


def test_plot_of_a_run_without_a_folder_needs_out(fmu_dir, tmp_path):
    r = api.run(duration=1.5, fmus=fmu_dir)
    with pytest.raises(ValueError, match="a run without an output folder needs out=FILE.png"):
        api.plot(r)
    assert api.plot(r, ["a_z"], out=tmp_path / "a_z.png").read_bytes().startswith(PNG)


def test_harness_plot_names_a_folder_that_is_no_run(tmp_path, caplog):
    assert main(["plot", str(tmp_path)]) == 1
    assert f"{tmp_path / 'timeseries.csv'}: not found; a run's output folder" in caplog.text


def test_run_study_refuses_as_the_command_line(fmu_dir, tmp_path):
    with pytest.raises(ValueError, match=r"'nope' is not a study; allowed: frequency-response, damping, "):
        api.run_study("nope", tmp_path / "x")
    # A key the study sweeps is refused before a cluster starts, with the command line's message.
    with pytest.raises(ValueError, match=r"plant.C_f: study damping sets it itself in its runs"):
        api.run_study("damping", tmp_path / "d", quick=True, fmus=fmu_dir, plant={"C_f": 2000})


def test_importing_the_api_loads_neither_dask_nor_matplotlib():
    code = ("import sys, harness.api; print(sorted(m for m in ('dask', 'distributed', 'matplotlib', 'pandas', "
            "'control') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
