"""Studies on Dask: each study in --quick mode, resume after a kill (and past a damaged
record), failure isolation (NaN results included), a study on a real scheduler with
two workers started here, lean co-simulation workers, and the throughput command."""
import argparse
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from distributed import Client

from semiactive.domain import DESIGNS
from semiactive.parameters import PlantParams

from harness import studies
from harness.engine.results import NonFiniteError, Result
from harness.studies import (
    Comparison,
    Damping,
    FrequencyResponse,
    Kw2,
    add_arguments,
    antiphase_response,
    cosim_spec,
    dask_client,
    execute,
    main,
    run_one,
    run_study,
    runs,
    study_scenario,
)
from harness.studies.store import FAILED, OK, UNSTORABLE, RunStore

pytestmark = pytest.mark.slow      # studies on Dask clusters and in child processes (docs/testing.md)

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "fmu_src"), str(ROOT)])}


@pytest.fixture(scope="module")
def client():
    """A local cluster of two single-threaded worker processes, shared by the tests here."""
    with dask_client(workers=2) as c:
        yield c


def worker_pids(records):
    return {int(r["worker"].rsplit(":", 1)[1]) for r in records}


def stored(out: Path) -> dict[str, int]:
    """Record file -> modification time [ns] of a study directory's runs."""
    return {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.json")}


def test_frequency_response_pade_matches_exact_delay_at_low_frequency(tmp_path):
    doc = run_study(FrequencyResponse().quick(), tmp_path, None, None, quick=True)
    f = np.geomspace(0.1, 1.0, 50)
    p = PlantParams(V=16.7)
    exact, pade = antiphase_response(p, f, "exact"), antiphase_response(p, f, "pade")
    for name in ("a_y", "phi", "gamma"):
        # The (3,3) Pade phase error grows as (w tau)^7: below 1 Hz (w tau < 1.05) it is
        # < 1e-4 rad, far inside 0.01 dB of magnitude.
        np.testing.assert_allclose(np.abs(pade[name]), np.abs(exact[name]), rtol=1e-3)
    # Without the suspension model the road does not reach the tire slip: no yaw.
    assert doc["results"]["pade_vs_exact"]["V=33.3 susp=False gamma"] == {"identically_zero": True}
    assert doc["results"]["road_rms"]["V=33.3 susp=False gamma"]["difference_percent"] is None
    # On the ISO road the roll angle's energy lies below ~2 Hz (road PSD ~ f^-2, roll response
    # flat to the roll resonance), where the Pade approximation is exact: equal RMS.
    rms = doc["results"]["road_rms"]["V=16.7 susp=True phi"]
    assert rms["exact"] > 0 and abs(rms["difference_percent"]) < 0.1
    # A 3rd-order Pade lags at most 3 pi: the exact delay L/V gets there at 1.5 V/L.
    delay = doc["results"]["delay"]["V=16.7"]
    assert delay["exact_lag_reaches_pade_max_at_hz"] == pytest.approx(1.5 * 16.7 / p.vehicle.wheelbase)
    assert delay["pade_lag_at_wheel_hop_deg"] < 540 < delay["exact_lag_at_wheel_hop_deg"]
    assert {"fig3_antiphase_response.png", "fig11_antiphase_response.png", "study.json",
            "summary.md"} <= {p.name for p in tmp_path.iterdir()}


def test_damping_quick_runs_every_grid_point_in_the_workers(tmp_path, fmu_dir, client):
    doc = run_study(Damping().quick(), tmp_path, client, fmu_dir, quick=True)
    assert doc["complete"] and doc["runs"] == {"total": 20, "done": 20, "ok": 20, "failed": 0, "reused": 0,
                                               "executed": 20}
    r = doc["results"]
    total = np.array(r["sum"])
    assert total.shape == (3, 3)
    np.testing.assert_allclose(total, np.array(r["az_wk_rms"]) + np.array(r["ay_wd_rms"]), rtol=1e-12)
    i, j = np.unravel_index(np.argmin(total), total.shape)
    assert r["minimum"]["sum"] == {"C_f": r["C_values"][i], "C_r": r["C_values"][j], "value": total[i, j]}
    records = [json.loads(p.read_text()) for p in (tmp_path / "runs").glob("*.json")]
    assert len(records) == 20 and os.getpid() not in worker_pids(records)   # FMUs ran in the workers
    assert (tmp_path / "fig8_damping_contours.png").stat().st_size > 0
    assert "2000, 1300" in (tmp_path / "summary.md").read_text()


def test_kw2_quick_synthesises_and_cosimulates_each_design(tmp_path, fmu_dir, client):
    doc = run_study(Kw2().quick(), tmp_path, client, fmu_dir, quick=True)
    assert doc["runs"]["total"] == 13 and doc["runs"]["failed"] == 0   # 6 syntheses, 6 + 1 runs
    for design in ("hinf_susp", "hinf_nosusp"):
        entry = doc["results"]["designs"][design]
        assert all(radius < 1.0 for radius in entry["loop_radius"])    # discrete loop stable
        assert all(np.isfinite(entry[m]).all() for m in ("a_phi_rms", "phi_rms", "ay_wd_rms"))
    assert len(list((tmp_path / "controllers").glob("*/HinfController.fmu"))) == 6
    assert (tmp_path / "fig14_kw2.png").stat().st_size > 0


def test_comparison_quick_calls_the_harness_compare(tmp_path, fmu_dir, client):
    doc = run_study(Comparison().quick(), tmp_path, client, fmu_dir, quick=True)
    assert doc["runs"]["failed"] == 0
    assert set(doc["results"]) == {"coordinate", "antiphase"}
    assert set(doc["results"]["antiphase"]) == set(DESIGNS)          # every design the controller FMU carries
    for figure in ("fig16_time_histories.png", "fig17_lissajous.png", "fig18_psd.png"):
        assert (tmp_path / figure).stat().st_size > 0


def test_a_failing_run_is_recorded_and_the_others_finish(tmp_path, fmu_dir, client):
    good = [cosim_spec(study_scenario("antiphase", 2.0, seed=seed)) for seed in (1, 2)]
    bad_speed = cosim_spec({**study_scenario("antiphase", 2.0), "speed": -1.0})   # refused by the scenario
    bad_spring = cosim_spec(study_scenario("antiphase", 2.0, K_f=-1.0))           # refused by the plant FMU
    done = execute([good[0], bad_speed, bad_spring, good[1]], tmp_path, client, fmu_dir, progress=False)
    assert [done.get(s)["status"] for s in good] == [OK, OK]
    speed, spring = done.get(bad_speed), done.get(bad_spring)
    assert (speed["status"], speed["error"]["type"]) == (FAILED, "ConfigError")
    assert "speed: -1.0 is not allowed" in speed["error"]["message"]
    assert (spring["status"], spring["error"]["type"]) == (FAILED, "FmuError")
    assert "K_f = -1.0 is not allowed" in spring["error"]["message"]
    assert RunStore(tmp_path).get(bad_spring) == spring                      # stored with its error

    again = execute([*good, bad_speed, bad_spring], tmp_path, client, fmu_dir, progress=False)
    assert (again.reused, again.executed) == (4, 0)                          # failures kept by default
    retried = execute([*good, bad_speed, bad_spring], tmp_path, client, fmu_dir, progress=False,
                      retry_failed=True)
    assert (retried.reused, retried.executed) == (2, 2)


def test_a_run_whose_result_json_cannot_hold_is_stored_as_failed(tmp_path, client, monkeypatch):
    # The task runs in the workers: a local function travels there by value (cloudpickle).
    def task(spec, fmu_dir, out_dir, upstream=None):
        return {"az_rms": math.nan if spec["scenario"]["road"]["seed"] == 2 else 0.5}
    monkeypatch.setitem(studies.TASKS, "cosim", task)
    specs = [cosim_spec(study_scenario("antiphase", 2.0, seed=seed)) for seed in (1, 2, 3)]
    done = execute(specs, tmp_path, client, "unused", progress=False)
    assert [done.get(s)["status"] for s in specs] == [OK, FAILED, OK]
    error = done.get(specs[1])["error"]
    assert error["type"] == UNSTORABLE and error["message"] == "result not stored: JSON has no result.az_rms = nan"
    assert RunStore(tmp_path).get(specs[1]) == done.get(specs[1]) and len(RunStore(tmp_path)) == 3


def test_a_run_with_non_finite_signals_fails_naming_them(monkeypatch):
    def nan_run(scenario, fmu_dir, **kwargs):
        values = np.zeros((2001, 4))
        values[700:, 1] = math.nan
        return Result(np.arange(2001) * 1e-3, ("plant.a_z", "plant.a_y", "plant.a_phi", "plant.phi"), values)
    monkeypatch.setattr(runs.runner, "run", nan_run)        # where run_one calls it
    with pytest.raises(NonFiniteError, match=r"plant\.a_y = nan from t = 0\.7 s"):
        run_one(study_scenario("antiphase", 2.0), "unused")


def test_a_study_with_failed_runs_writes_null_for_their_values(tmp_path, client, monkeypatch):
    # The paper's design point fails: its sum, and its distance to the minimum, are NaN.
    def task(spec, fmu_dir, out_dir, upstream=None):
        plant = spec["scenario"]["plant"]
        if (plant["C_f"], plant["C_r"]) == (2000.0, 1300.0):
            raise RuntimeError("this point fails")
        return {"az_wk_rms": plant["C_f"] / 1e4, "ay_wd_rms": plant["C_r"] / 1e4}
    monkeypatch.setitem(studies.TASKS, "cosim", task)
    doc = run_study(Damping().quick(), tmp_path, client, "unused", quick=True, progress=False)
    assert doc["runs"]["failed"] == 2 and doc["results"]["paper_point"]["sum"] is None
    stored = json.loads((tmp_path / "study.json").read_text(), parse_constant=lambda name: pytest.fail(name))
    assert stored["complete"] and stored["results"]["paper_point"]["az_wk_rms"] is None


def test_an_interrupted_study_resumes_without_redoing_finished_runs(tmp_path, fmu_dir):
    out = tmp_path / "study"
    command = [sys.executable, "-m", "harness", "study", "damping", "--quick", "--out", str(out),
               "--fmus", str(fmu_dir), "--workers", "1", "--no-progress"]
    process = subprocess.Popen(command, cwd=ROOT, env=ENV, start_new_session=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(stored(out)) < 3 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)            # the study, its scheduler and its worker
    process.wait()
    before = stored(out)
    assert 3 <= len(before) < 20
    for name in before:                               # every record whole, under its own key
        record = json.loads((out / "runs" / name).read_text())
        assert record["key"] == name.removesuffix(".json") and record["status"] == OK
    # study.json tells the runs done so far (the kill may fall between a record and it).
    progress = json.loads((out / "study.json").read_text())
    assert not progress["complete"] and progress["results"] is None
    assert progress["runs"]["total"] == 20 and len(before) - 1 <= progress["runs"]["done"] <= len(before)
    assert "(incomplete)" in (out / "summary.md").read_text()

    # One record cut off by hand: set aside with a warning naming it, and run again.
    damaged = out / "runs" / sorted(before)[0]
    damaged.write_text(damaged.read_text()[:40])
    rerun = subprocess.run(command, cwd=ROOT, env=ENV, check=True, capture_output=True, text=True)
    assert f"run record {damaged} set aside" in rerun.stderr and "not valid JSON" in rerun.stderr
    assert [p.name.startswith(damaged.stem) for p in (out / "runs" / "rejected").iterdir()] == [True]
    after = stored(out)
    assert len(after) == 20
    kept = {name: before[name] for name in before if name != damaged.name}
    assert {name: after[name] for name in kept} == kept                         # not rewritten
    assert json.loads(damaged.read_text())["status"] == OK
    doc = json.loads((out / "study.json").read_text())
    assert doc["complete"] and (doc["runs"]["reused"], doc["runs"]["executed"]) == (len(kept), 20 - len(kept))


def test_a_study_on_a_real_scheduler_with_two_workers(tmp_path, fmu_dir):
    address_file = tmp_path / "scheduler.json"
    dask = [sys.executable, "-m", "dask"]
    processes = [subprocess.Popen([*dask, "scheduler", "--port", "0", "--no-dashboard",
                                   "--scheduler-file", str(address_file)], env=ENV,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not address_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        processes += [subprocess.Popen([*dask, "worker", "--scheduler-file", str(address_file), "--nthreads",
                                        "1", "--no-dashboard", "--name", f"worker-{i}"], env=ENV,
                                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for i in range(2)]
        with Client(scheduler_file=str(address_file)) as c:
            c.wait_for_workers(2, timeout=60)
            address = c.scheduler.address
            pids = set(c.run(os.getpid).values())
        out = tmp_path / "study"
        assert main(["damping", "--quick", "--out", str(out), "--fmus", str(fmu_dir),
                     "--scheduler", address, "--no-progress"]) == 0
        records = [json.loads(p.read_text()) for p in (out / "runs").glob("*.json")]
        assert len(records) == 20 and worker_pids(records) == pids          # both workers ran runs
    finally:
        for p in processes:
            p.terminate()
        for p in processes:
            p.wait(timeout=30)
    assert all(p.returncode is not None for p in processes)


def test_a_cosimulation_task_imports_neither_control_nor_slycot(tmp_path, fmu_dir):
    """A worker that only co-simulates stays lean: the task run as a Dask worker runs it
    (the package imported, `attempt` of `cosim_run`), in a fresh interpreter."""
    probe = textwrap.dedent("""
        import json, sys
        from harness.studies import attempt, cosim_run, cosim_spec, study_scenario
        record = attempt(cosim_run, cosim_spec(study_scenario("antiphase", 2.0)), sys.argv[1], sys.argv[2], None)
        print(json.dumps({"status": record["status"], "error": record.get("error"),
                          "heavy": sorted(m for m in sys.modules if m.split(".")[0] in ("control", "slycot")),
                          "synthesis": "semiactive.synthesis" in sys.modules}))
    """)
    done = subprocess.run([sys.executable, "-c", probe, str(fmu_dir), str(tmp_path)], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {"status": OK, "error": None, "heavy": [],
                                                                 "synthesis": False}


def test_the_study_benchmark_is_throughput_not_bench(tmp_path):
    """``python -m harness bench`` is the co-simulation benchmark; the studies' is ``throughput``."""
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert parser.parse_args(["throughput", "--out", str(tmp_path), "--runs", "4"]).name == "throughput"
    with pytest.raises(SystemExit):
        parser.parse_args(["bench", "--out", str(tmp_path)])
