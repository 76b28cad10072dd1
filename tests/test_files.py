"""The files the harness writes: atomic outputs that survive a kill, no NaN in JSON, an
unusable --out refused before the run, the bounds of duration and road seed, and the
study store's handling of records it cannot trust."""
import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from fmpy.util import read_csv

from semiactive.road import SEED_RANGE

from harness import runner
from harness.__main__ import main
from harness.definition.config import ConfigError
from harness.definition.metrics import METRIC_SIGNALS
from harness.definition.scenario import Scenario
from harness.engine.files import OutputError, atomic_file, output_dir, remove_stale_temporaries
from harness.engine.results import NonFiniteError, Result
from harness.studies.store import FAILED, OK, UNSTORABLE, RunStore, run_key

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "fmu_src"), str(ROOT)])}
SIGNALS = METRIC_SIGNALS           # a_z, a_y, phi first (the tests below index them), z_t1..4
#: What compare's figures plot besides a_z and a_y.
FIGURE_SIGNALS = ("plant.v_s1", "plant.F_d1")


def strict_json(path: Path):
    """The JSON content of ``path``; NaN and Infinity, which JSON does not have, raise."""
    def refuse(name):
        raise ValueError(f"{path}: {name} is not JSON")
    return json.loads(path.read_text(), parse_constant=refuse)


def fake_result(duration: float = 2.0, step: float = 1e-3, seed: int = 0, names=SIGNALS) -> Result:
    n = round(duration / step)
    rng = np.random.default_rng(seed)
    return Result(np.arange(n + 1) * step, names, rng.normal(size=(n + 1, len(names))),
                  {"steps": n, "wall_time_s": 0.0})


def scenario(duration: float = 2.0, **data) -> Scenario:
    return Scenario.from_data({"duration": duration, "record": {"variables": list(SIGNALS)}, **data}, "test")


def assert_consistent(out: Path, complete=()):
    """The run directory's promise: timeseries.csv is a whole CSV (one of ``complete``, if
    given, byte for byte), and a metrics.json, if there is one, describes that CSV."""
    csv = out / "timeseries.csv"
    data = read_csv(csv)
    if complete:
        assert csv.read_bytes() in complete, "timeseries.csv is neither the old nor the new file"
    metrics = out / "metrics.json"
    if metrics.exists():
        m = strict_json(metrics)
        assert m["steps"] == len(data) - 1, "metrics.json is another run's than timeseries.csv"
        assert m["timeseries_sha256"] == hashlib.sha256(csv.read_bytes()).hexdigest()


# -- Atomic outputs ---------------------------------------------------------------------------

def test_outputs_are_complete_and_metrics_name_their_csv(tmp_path):
    values = runner.write_outputs(fake_result(), scenario(), tmp_path)
    assert_consistent(tmp_path)
    assert values["timeseries_sha256"] == strict_json(tmp_path / "metrics.json")["timeseries_sha256"]
    assert (tmp_path / "timeseries.csv").stat().st_mode & 0o777 == 0o666 & ~current_umask()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []     # no temporary left


def current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: A child process that writes a run's outputs over an older pair and stops at ``stage``
#: (telling the parent by creating the file ``stopped``) until it is killed.
WRITER = textwrap.dedent("""
    import json, sys, time
    from pathlib import Path
    import numpy as np
    from harness import runner
    from harness.engine import results
    from harness.engine.results import Result
    from harness.definition.metrics import METRIC_SIGNALS
    from harness.definition.scenario import Scenario

    out, stage = Path(sys.argv[1]), sys.argv[2]

    def stop():
        (out.parent / "stopped").touch()
        time.sleep(600)

    if stage == "csv":          # while the CSV is being written: after its first block of rows
        results.CSV_BLOCK = 100
        stack, calls = np.column_stack, []
        def slow_stack(arrays):
            calls.append(1)
            if len(calls) == 3:
                stop()
            return stack(arrays)
        results.np.column_stack = slow_stack
    elif stage == "metrics":    # the CSV written, the metrics not yet: json.dumps makes them
        dumps = json.dumps
        def slow_dumps(data, **kw):
            if isinstance(data, dict) and "az_rms" in data:
                stop()
            return dumps(data, **kw)
        runner.json.dumps = slow_dumps
    n = 3000
    result = Result(np.arange(n + 1) * 1e-3, METRIC_SIGNALS,
                    np.random.default_rng(1).normal(size=(n + 1, len(METRIC_SIGNALS))), {"steps": n})
    runner.write_outputs(result, Scenario.from_data({"duration": 3.0}, "new run"), out)
""")


@pytest.mark.parametrize("stage", ["csv", "metrics"])
def test_a_write_killed_midway_leaves_a_whole_csv_and_no_stale_metrics(tmp_path, stage):
    out = tmp_path / "run"
    runner.write_outputs(fake_result(2.0), scenario(2.0), out)
    old = (out / "timeseries.csv").read_bytes()
    child = subprocess.Popen([sys.executable, "-c", WRITER, str(out), stage], cwd=ROOT, env=ENV)
    deadline = time.monotonic() + 60
    while not (tmp_path / "stopped").exists() and child.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert child.poll() is None, "the writer ended before its stop"
    child.send_signal(signal.SIGKILL)
    child.wait()
    assert_consistent(out)
    if stage == "csv":
        # The old pair, untouched: the new CSV only exists as a temporary file so far.
        assert (out / "timeseries.csv").read_bytes() == old and (out / "metrics.json").exists()
    else:
        # The new CSV in place: the old metrics, which described the old CSV, are gone.
        assert len(read_csv(out / "timeseries.csv")) == 3001 and not (out / "metrics.json").exists()


@pytest.mark.slow          # a 30 s run of every variable in a child process
def test_a_killed_harness_run_never_leaves_a_cut_off_csv(fmu_dir, tmp_path):
    out = tmp_path / "run"
    base = [sys.executable, "-m", "harness", "run", "--fmus", str(fmu_dir), "--out", str(out),
            "--set", 'record.variables="all"']
    subprocess.run([*base, "--duration", "2"], cwd=ROOT, env=ENV, check=True, capture_output=True)
    old, before = (out / "timeseries.csv").read_bytes(), (out / "timeseries.csv").stat()
    # 30 s of every variable (not the default recording's four): a CSV of about 40 MB, a
    # second or more of writing.
    child = subprocess.Popen([*base, "--duration", "30"], cwd=ROOT, env=ENV,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def writing() -> bool:
        now = (out / "timeseries.csv").stat()
        return any(out.glob(".timeseries.csv.*")) or (now.st_ino, now.st_size, now.st_mtime_ns) != \
            (before.st_ino, before.st_size, before.st_mtime_ns)
    deadline = time.monotonic() + 120
    while not writing() and child.poll() is None and time.monotonic() < deadline:
        time.sleep(0.001)
    assert child.poll() is None, "the run ended before it was seen writing"
    child.send_signal(signal.SIGKILL)
    child.wait()
    assert_consistent(out)
    rows = len(read_csv(out / "timeseries.csv"))
    assert rows == 2001 and (out / "timeseries.csv").read_bytes() == old or rows == 30001
    # The next run replaces whatever the killed one left.
    subprocess.run([*base, "--duration", "3"], cwd=ROOT, env=ENV, check=True, capture_output=True)
    assert_consistent(out)
    assert strict_json(out / "metrics.json")["steps"] == 3000


def _reaped() -> int:
    """The PID of a process that has ended and been reaped."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_stale_temporaries_are_those_of_dead_writers_only(tmp_path):
    import fcntl

    path = tmp_path / "timeseries.csv"
    dead = _reaped()
    stale = tmp_path / f".timeseries.csv.{dead}.abc123.tmp"
    live = tmp_path / f".timeseries.csv.{os.getpid()}.def456.tmp"          # this process writes it
    locked = tmp_path / f".timeseries.csv.{dead}.ghi789.tmp"               # a writer's fork holds it
    others = [tmp_path / f".timeseries.csv.{dead}.tmp",                     # not an atomic_file name
              tmp_path / ".timeseries.csv.x7_k2.tmp",                       # before PIDs: undecidable
              tmp_path / f".metrics.json.{dead}.abc123.tmp",                # another file's
              tmp_path / f".timeseries.csv.{dead}.old.abc123.tmp"]          # "timeseries.csv.<dead>"'s
    for p in (stale, live, locked, *others):
        p.write_text("rows\n")
    with open(locked) as holder:
        fcntl.flock(holder, fcntl.LOCK_EX)
        assert remove_stale_temporaries(path) == [stale]
    assert sorted(tmp_path.iterdir()) == sorted([live, locked, *others])
    assert remove_stale_temporaries(path) == [locked]                      # its lock is released


def test_atomic_file_names_its_temporary_by_pid_holds_its_lock_and_removes_stale_ones(tmp_path):
    import fcntl

    stale = tmp_path / f".out.txt.{_reaped()}.abc123.tmp"
    stale.write_text("cut off")
    with atomic_file(tmp_path / "out.txt") as f:
        assert not stale.exists()
        assert f.temporary.name.startswith(f".out.txt.{os.getpid()}.") and f.temporary.name.endswith(".tmp")
        with open(f.temporary) as other, pytest.raises(BlockingIOError):
            fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
        f.write("whole\n")
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


# -- Non-finite results -------------------------------------------------------------------

def test_non_finite_signals_fail_the_run_naming_signal_and_time(tmp_path):
    runner.write_outputs(fake_result(), scenario(), tmp_path)
    old = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    bad = fake_result()
    bad.values[1500:, 1] = math.nan
    bad.values[1700, 2] = math.inf
    with pytest.raises(NonFiniteError, match=r"plant\.a_y = nan from t = 1\.5 s; plant\.phi = inf from t = 1\.7 s"):
        runner.write_outputs(bad, scenario(), tmp_path)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == old          # nothing written


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_an_overflowing_metric_fails_the_run_naming_the_metric(tmp_path):
    big = fake_result()
    big.values[:, 0] *= 1e200       # finite signals, infinite mean square
    with pytest.raises(NonFiniteError, match=r"metric az_rms = inf"):
        runner.write_outputs(big, scenario(), tmp_path)
    assert not (tmp_path / "metrics.json").exists()


def nan_run(*args, **kwargs):
    bad = fake_result(names=SIGNALS + FIGURE_SIGNALS)
    bad.values[1:, :] = math.nan
    return bad


def test_cli_run_with_non_finite_results_exits_1_and_writes_no_json(tmp_path, monkeypatch, caplog):
    # Stands for an FMU that returns NaN without refusing the step (the harness's own check).
    monkeypatch.setattr(runner, "run", nan_run)
    out = tmp_path / "run"
    assert main(["run", "--duration", "2", "--fmus", str(tmp_path), "--out", str(out)]) == 1
    assert "non-finite results, the run failed: plant.a_z = nan from t = 0.001 s" in caplog.text
    assert not (out / "metrics.json").exists()


def test_compare_with_non_finite_results_exits_1_and_writes_no_json(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(runner, "run", nan_run)
    assert main(["compare", "--duration", "2", "--fmus", str(tmp_path), "--out", str(tmp_path / "cmp")]) == 1
    assert "passive on the coordinate road: plant.a_z = nan from t = 0.001 s" in caplog.text
    assert not (tmp_path / "cmp" / "metrics.json").exists()


# -- An unusable --out ------------------------------------------------------------------------

@pytest.mark.parametrize("command", [["run", "--duration", "2"], ["compare", "--duration", "2"],
                                     ["study", "damping", "--quick"]])
@pytest.mark.parametrize("where", ["file", "below a file"])
def test_an_unusable_out_is_refused_before_anything_runs(tmp_path, monkeypatch, caplog, command, where):
    def no_run(*args, **kwargs):
        raise AssertionError("simulated although --out is unusable")
    monkeypatch.setattr(runner, "run", no_run)
    (tmp_path / "taken").write_text("not a directory\n")
    out = tmp_path / "taken" if where == "file" else tmp_path / "taken" / "run"
    assert main([*command, "--fmus", str(tmp_path), "--out", str(out)]) == 1
    assert f"output directory {out}: " in caplog.text
    assert ("is a file" if where == "file" else "cannot be written") in caplog.text
    assert (tmp_path / "taken").read_text() == "not a directory\n"


def test_output_dir_creates_a_missing_directory(tmp_path):
    assert output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b" and (tmp_path / "a" / "b").is_dir()
    with pytest.raises(OutputError, match="is a file"):
        output_dir(Path(__file__))


# -- Bounds ----------------------------------------------------------------------------------

@pytest.mark.parametrize("seed", [-1, 2 ** 31, 2 ** 32 + 1])
def test_road_seeds_outside_the_fmi_integer_range_are_refused(seed):
    with pytest.raises(ConfigError) as error:
        Scenario.from_data({}, "defaults").with_overrides({"road.seed": seed})
    assert error.value.key == "road.seed"
    assert str(error.value) == (f"command line (over defaults): road.seed: {seed} is not allowed; "
                                f"allowed: an integer from 0 to {2 ** 31 - 1}")
    assert Scenario.from_data({"road": {"seed": SEED_RANGE[1]}}, "test").road.seed == SEED_RANGE[1]


def test_cli_refuses_a_seed_that_fmi2integer_would_wrap(tmp_path, caplog):
    assert main(["run", "--seed", str(2 ** 32 + 1), "--fmus", str(tmp_path), "--out", str(tmp_path)]) == 1
    assert "road.seed: 4294967297 is not allowed; allowed: an integer from 0 to 2147483647" in caplog.text


def test_a_recording_beyond_the_budget_is_refused_before_the_run(tmp_path):
    s = scenario(2.0)                          # 2000 steps, 2001 rows
    runner.check_recording(s, 10, budget=2001 * 10 * 8)
    with pytest.raises(ConfigError) as error:
        runner.check_recording(s, 10, budget=2001 * 10 * 8 - 1)
    assert error.value.key == "duration" and error.value.source == "test"
    assert "allowed: at most 1999 steps: duration <= 1.999 s" in str(error.value)
    # road + plant, 3 signals recorded: no FMU needed to count the columns, none loaded.
    huge = scenario(1e9, system="road_plant")
    with pytest.raises(ConfigError, match=r"^test: duration: 1e\+09 s is 1e\+12 steps of 0.001 s; recording "
                                          r"\d+ columns of them takes .* GiB; allowed: at most \d+ steps"):
        runner.run(huge, tmp_path)
    with pytest.raises(ConfigError, match=r"^test: duration: "):
        runner.reference(huge, tmp_path)


def test_cli_refuses_an_oversized_duration(fmu_dir, tmp_path, caplog):
    # Every variable recorded: the columns come from the FMUs' model descriptions.
    assert main(["run", "--duration", "1e9", "--fmus", str(fmu_dir), "--out", str(tmp_path / "run")]) == 1
    assert "command line (over defaults): duration: 1e+09 s is 1e+12 steps of 0.001 s" in caplog.text
    assert "a recording budget of 2 GiB" in caplog.text and not (tmp_path / "run" / "metrics.json").exists()


# -- The study store ---------------------------------------------------------------------------

def spec(seed: int) -> dict:
    return {"kind": "test", "seed": seed}


def rec(seed: int, **fields) -> dict:
    return {"key": run_key(spec(seed)), "spec": spec(seed), "status": OK, "result": {"x": float(seed)},
            **fields}


def test_a_truncated_record_is_set_aside_with_a_warning_and_rerun(tmp_path, caplog):
    store = RunStore(tmp_path)
    path = store.dir / f"{run_key(spec(1))}.json"
    store.put(rec(1))
    text = path.read_text()
    path.write_text(text[:len(text) // 2])
    assert store.get(spec(1)) is None
    assert f"run record {path} set aside as " in caplog.text and "not valid JSON" in caplog.text
    assert not path.exists() and len(store) == 0
    [moved] = (store.dir / "rejected").iterdir()
    assert moved.name.startswith(path.stem) and moved.read_text() == text[:len(text) // 2]
    store.put(rec(1))                   # the rerun's record
    assert store.get(spec(1)) == rec(1)


@pytest.mark.parametrize("damage", ["copied", "spec edited", "not a record"])
def test_a_record_that_is_not_its_runs_is_set_aside(tmp_path, caplog, damage):
    store = RunStore(tmp_path)
    store.put(rec(1))
    store.put(rec(2))
    path = store.dir / f"{run_key(spec(2))}.json"
    if damage == "copied":              # run 1's record under run 2's key
        shutil.copyfile(store.dir / f"{run_key(spec(1))}.json", path)
    elif damage == "spec edited":
        path.write_text(json.dumps({**rec(2), "spec": spec(3)}))
    else:
        path.write_text("[1, 2]\n")
    assert store.get(spec(2)) is None
    assert f"run record {path} set aside" in caplog.text
    assert {"copied": "copied from another run", "spec edited": "its spec is that of run",
            "not a record": "not a run record"}[damage] in caplog.text
    assert store.get(spec(1)) == rec(1) and len(store) == 1


def test_a_record_json_cannot_hold_is_stored_as_a_failed_run(tmp_path):
    store = RunStore(tmp_path)
    stored = store.put(rec(1, result={"az_rms": math.nan, "ay_rms": 0.5, "psd": [1.0, math.inf]}))
    assert stored["status"] == FAILED and "result" not in stored
    assert stored["error"]["type"] == UNSTORABLE
    assert stored["error"]["message"] == "result not stored: JSON has no result.az_rms = nan, result.psd[1] = inf"
    assert strict_json(store.dir / f"{run_key(spec(1))}.json") == stored == store.get(spec(1))
