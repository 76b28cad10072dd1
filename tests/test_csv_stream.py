"""The CSV written while the run goes on (`harness.engine.csv_stream`): the file
`write_csv` writes, byte for byte, at any ``record.every``; nothing left after a failed
run; a child that fails is an error naming the file; a full disk is one line naming the
file; a killed or interrupted run leaves no process, no temporary file and no caller
waiting on its output."""
import hashlib
import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from harness import runner
from harness.__main__ import main
from harness.definition.scenario import Scenario
from harness.engine import csv_stream
from harness.engine.csv_stream import CsvStream
from harness.engine.master import _CHUNK
from harness.engine.results import Result, write_csv

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "fmu_src"), str(ROOT)])}

pytestmark = pytest.mark.skipif(not csv_stream.available(), reason="needs fork and a second CPU")


@pytest.mark.parametrize("record", [{}, {"every": 3}, {"variables": "all", "every": 7},
                                    {"variables": ["plant.a_y", "road.z_r3", "plant.a_z"]}])
def test_the_streamed_csv_is_the_one_write_csv_writes_byte_for_byte(fmu_dir, tmp_path, record):
    scenario = Scenario.from_data({"design": "hinf_susp", "duration": 2.5, "record": record}, "s")
    with runner.csv_stream(scenario, tmp_path / "streamed") as stream:
        result = runner.run(scenario, fmu_dir, on_rows=stream)
        assert list((tmp_path / "streamed").glob(".timeseries.csv.*.tmp"))      # written during the run
        sha = stream.finish()
    names = runner.file_columns(scenario, result.names)
    expected = write_csv(tmp_path / "after.csv", result.select(names), scenario.every)
    streamed = (tmp_path / "streamed" / "timeseries.csv").read_bytes()
    assert streamed == (tmp_path / "after.csv").read_bytes()
    assert sha == expected == hashlib.sha256(streamed).hexdigest()
    assert list((tmp_path / "streamed").iterdir()) == [tmp_path / "streamed" / "timeseries.csv"]


def test_a_stream_left_without_finish_leaves_no_file_and_no_child(fmu_dir, tmp_path):
    scenario = Scenario.from_data({"duration": 2.0}, "s")
    with pytest.raises(RuntimeError, match="the run failed"):
        with runner.csv_stream(scenario, tmp_path) as stream:
            runner.run(scenario, fmu_dir, on_rows=stream)
            raise RuntimeError("the run failed")
    assert not stream._child.is_alive()
    assert list(tmp_path.iterdir()) == []


def test_a_child_that_ends_early_is_an_error_naming_the_file(tmp_path):
    import numpy as np

    with CsvStream(tmp_path / "t.csv", lambda names: names) as stream:
        stream(("a",), np.zeros(3), np.zeros((3, 1)))
        stream._child.kill()
        stream._child.join()
        with pytest.raises(OSError, match=r"t\.csv: cannot be written \(the process writing its rows ended with "
                                          r"exit code -9\); the file there before, if any, is kept"):
            stream.finish()
    assert list(tmp_path.iterdir()) == []


def test_the_cli_run_writes_the_same_files_with_and_without_the_stream(fmu_dir, tmp_path, monkeypatch):
    args = ["run", "--design", "hinf_susp", "--duration", "2", "--set", "record.every=2", "--fmus", str(fmu_dir)]
    assert main([*args, "--out", str(tmp_path / "streamed")]) == 0
    monkeypatch.setattr(runner, "csv_stream_available", lambda: False)
    assert main([*args, "--out", str(tmp_path / "after")]) == 0
    for name in ("timeseries.csv", "scenario.toml"):
        assert (tmp_path / "streamed" / name).read_bytes() == (tmp_path / "after" / name).read_bytes()
    timing = ("wall_time_s", "step_time_s", "step_cpu_s")
    a, b = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("streamed", "after"))
    assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}


# -- Any record.every -------------------------------------------------------------------------

@pytest.mark.parametrize("every", [1, 7, _CHUNK, _CHUNK + 1, 5 * _CHUNK, 2501])
def test_every_accepted_every_streams_the_file_write_csv_writes(tmp_path, every):
    # Chunks as the master makes them (row 0, then _CHUNK rows at a time); 2001 rows, so
    # that every = 2501 writes row 0 only and a larger every leaves whole chunks empty.
    rng = np.random.default_rng(3)
    result = Result(np.arange(2001) * 1e-3, ("a", "b"), rng.normal(size=(2001, 2)))
    with CsvStream(tmp_path / "streamed.csv", lambda names: names, every) as stream:
        for rows in [slice(0, 1), *(slice(k + 1, min(k + _CHUNK, 2000) + 1) for k in range(0, 2000, _CHUNK))]:
            stream(result.names, result.time[rows], result.values[rows])
        sha = stream.finish()
    assert sha == write_csv(tmp_path / "after.csv", result, every)
    assert (tmp_path / "streamed.csv").read_bytes() == (tmp_path / "after.csv").read_bytes()


def test_the_cli_runs_a_record_every_above_a_chunk(fmu_dir, tmp_path):
    out = tmp_path / "run"
    assert main(["run", "--duration", "2.5", "--set", f"record.every={_CHUNK + 1}", "--fmus", str(fmu_dir),
                 "--out", str(out)]) == 0
    lines = (out / "timeseries.csv").read_text().splitlines()
    assert [float(line.split(",")[0]) for line in lines[1:]] == [k * (_CHUNK + 1) * 1e-3 for k in range(3)]


# -- A write that fails -----------------------------------------------------------------------

def _limited(max_bytes: int, one_cpu: bool):
    """preexec_fn of a child whose files cannot grow beyond ``max_bytes`` (RLIMIT_FSIZE,
    SIGXFSZ ignored: the write fails with EFBIG, as one on a full disk fails with ENOSPC),
    on one CPU if ``one_cpu`` (then the CSV is written after the run)."""
    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))
        if one_cpu:
            os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    return limit


@pytest.mark.parametrize("one_cpu", [False, True], ids=["streamed", "after the run"])
def test_a_csv_that_cannot_be_written_is_one_line_naming_the_file_and_the_old_run_is_kept(
        fmu_dir, tmp_path, one_cpu):
    out = tmp_path / "run"
    base = [sys.executable, "-m", "harness", "run", "--fmus", str(fmu_dir), "--out", str(out)]
    subprocess.run([*base, "--duration", "2"], cwd=ROOT, env=ENV, check=True, capture_output=True)
    old = {p.name: p.read_bytes() for p in out.iterdir()}
    assert max(map(len, old.values())) < 1_000_000
    # Every variable for 3 s: a CSV of about 4 MB, which may not grow beyond 1 MB (the
    # FMUs' files, 0.35 MB at most, may). The same on a full disk (a 512 kB tmpfs, by
    # hand): "cannot be written (No space left on device)".
    done = subprocess.run([*base, "--duration", "3", "--set", 'record.variables="all"'], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, preexec_fn=_limited(1_000_000, one_cpu))
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1:] == [
        f"ERROR __main__: {out / 'timeseries.csv'}: cannot be written (File too large); the file there "
        "before, if any, is kept"], done.stderr
    assert "Traceback" not in done.stderr and "Broken pipe" not in done.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old        # no temporary file either


# -- A killed or interrupted run --------------------------------------------------------------

def _state(pid: int) -> str | None:
    """The process's state letter (R, S, Z, ...), None if there is no such process."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return None


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
        except (OSError, IndexError):
            continue
    return found


def _temporaries(out: Path) -> list[Path]:
    return list(out.glob(".timeseries.csv.*.tmp"))


def _start_run(fmu_dir, out: Path):
    """A 100 s run in a session of its own, reading its output through pipes, once its
    writer runs and its temporary file exists: (process, the writer's PID)."""
    run = subprocess.Popen([sys.executable, "-m", "harness", "run", "--duration", "100", "--fmus", str(fmu_dir),
                            "--out", str(out)], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, start_new_session=True,
                           # SIGINT at its default, as from a terminal: a suite run in the
                           # background inherits it ignored, and the Ctrl-C case would test nothing.
                           preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while run.poll() is None and time.monotonic() < deadline:
        writers = _children(run.pid)
        if writers and _temporaries(out):
            return run, writers[0]
        time.sleep(0.05)
    run.kill()
    raise AssertionError(f"the run did not start writing: {run.communicate()[1][-2000:]!r}")


def _kill_left(*pids: int) -> None:
    """SIGKILL those of ``pids`` still alive (not gone, not zombies): a failed test leaves no process."""
    for pid in pids:
        if _state(pid) not in (None, "Z"):
            os.kill(pid, signal.SIGKILL)


def _ended(pid: int, timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while _state(pid) not in (None, "Z") and time.monotonic() < deadline:
        time.sleep(0.05)
    return _state(pid) in (None, "Z")


def _next_run(fmu_dir, out: Path) -> None:
    subprocess.run([sys.executable, "-m", "harness", "run", "--duration", "1.5", "--fmus", str(fmu_dir),
                    "--out", str(out)], cwd=ROOT, env=ENV, check=True, capture_output=True)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("signal_name, group", [("SIGTERM", False), ("SIGKILL", False), ("SIGINT", True)],
                         ids=["SIGTERM", "SIGKILL", "Ctrl-C"])
def test_a_killed_or_interrupted_run_leaves_no_process_and_no_temporary_file(fmu_dir, tmp_path, signal_name,
                                                                              group):
    out = tmp_path / "run"
    run, writer = _start_run(fmu_dir, out)
    try:
        sig = getattr(signal, signal_name)
        if group:                       # Ctrl-C: the terminal signals the whole process group
            os.killpg(run.pid, sig)
        else:
            run.send_signal(sig)
        run.communicate(timeout=30)     # the caller reading the run's output is not left waiting
        assert _ended(writer), f"the writer {writer} outlived its run"
        assert _temporaries(out) == []
        _next_run(fmu_dir, out)
        assert _temporaries(out) == []
    finally:
        _kill_left(run.pid, writer)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_later_run_removes_a_dead_runs_temporary_file_and_keeps_a_live_ones(fmu_dir, tmp_path):
    out = tmp_path / "run"
    run, writer = _start_run(fmu_dir, out)
    try:
        [live] = _temporaries(out)
        _next_run(fmu_dir, out)         # beside a live run: its file stays
        assert _temporaries(out) == [live]
        os.killpg(run.pid, signal.SIGKILL)      # the run and its writer, before either can clean up
        run.communicate(timeout=30)
        assert _ended(writer) and _temporaries(out) == [live]
        _next_run(fmu_dir, out)
        assert _temporaries(out) == []
    finally:
        _kill_left(run.pid, writer)
