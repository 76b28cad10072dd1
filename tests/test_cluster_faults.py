"""A fault of the Dask cluster is not a failure of a run (harness.studies.faults).

With real ``dask scheduler`` and ``dask worker`` processes started here (127.0.0.1, a
free port, no nanny: a killed worker stays dead): a worker killed mid-study is survived
and nothing is lost; the scheduler killed mid-study ends the study in one line (the
fault, the command that resumes it, a non-zero status), only the runs that ran are
stored, and that command on a new scheduler does the rest, and only the rest, to the
uninterrupted study's results; a scheduler that cannot be reached ends it the same way.
In-process: a scheduler left without workers stops the study instead of waiting for
ever, and so does a task its workers cannot run; a run that kills every worker that
runs it is recorded as its own failure (KilledWorker); records an earlier version stored
as failed for runs that never ran are run again; a damping grid with failed points says
its minima are over the points that ran.
"""
import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import dask
import numpy as np
import pytest
from distributed import Client

from harness import studies
from harness.studies import Damping, cosim_spec, dask_client, execute, run_study, study_scenario
from harness.studies.execute import record
from harness.studies.faults import KILLED, ClusterFault
from harness.studies.store import FAILED, OK, RunStore

ROOT = Path(__file__).resolve().parents[1]
DASK = str(Path(sys.executable).parent / "dask")
#: s, the bound of every wait here (a study of 20 short runs takes 10-20 s on 2 busy cores).
TIMEOUT_S = 120
#: The runs of ``study damping --quick`` (9 grid points and the paper's, 2 roads each).
RUNS = 20
#: Records stored before the kill: the study is under way, most of it still to run.
KILL_AFTER = 4


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(condition, what: str, timeout: float = TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


class Cluster:
    """A ``dask scheduler`` on 127.0.0.1:``port`` and ``dask worker`` processes, each in
    its own process group, all killed by `close`."""

    def __init__(self, port: int):
        self.port, self.address = port, f"tcp://127.0.0.1:{port}"
        self.processes = []
        self.scheduler = self._start([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                      "--no-dashboard"])
        self.workers = []

    def _start(self, command) -> subprocess.Popen:
        process = subprocess.Popen(command, start_new_session=True, stdin=subprocess.DEVNULL,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.processes.append(process)
        return process

    def add_workers(self, n: int) -> None:
        self.workers += [self._start([DASK, "worker", self.address, "--nthreads", "1", "--no-nanny",
                                      "--host", "127.0.0.1", "--no-dashboard", "--name", f"w{i}"])
                         for i in range(len(self.workers), len(self.workers) + n)]
        with Client(self.address, timeout=TIMEOUT_S) as c:
            c.wait_for_workers(len(self.workers), timeout=TIMEOUT_S)

    @staticmethod
    def kill(process: subprocess.Popen) -> None:
        try:
            os.killpg(process.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        process.wait(timeout=TIMEOUT_S)

    def close(self) -> None:
        for process in self.processes:
            self.kill(process)


@contextmanager
def cluster(workers: int, port: int | None = None):
    c = Cluster(port or free_port())
    try:
        c.add_workers(workers)
        yield c
    finally:
        c.close()


def records(out: Path) -> dict[str, dict]:
    return {p.name: json.loads(p.read_text()) for p in (out / "runs").glob("*.json")}


def study(out: Path, fmu_dir: Path, scheduler: str, tmp: Path) -> subprocess.Popen:
    """``study damping --quick`` on ``scheduler`` in the background; output to files in ``tmp``."""
    command = [sys.executable, "-m", "harness", "study", "damping", "--quick", "--out", str(out),
               "--fmus", str(fmu_dir), "--scheduler", scheduler, "--no-progress"]
    return subprocess.Popen(command, cwd=ROOT, start_new_session=True, stdin=subprocess.DEVNULL,
                            stdout=(tmp / "stdout").open("w"), stderr=(tmp / "stderr").open("w"))


def kill_after(process: subprocess.Popen, out: Path, victim, k: int = KILL_AFTER) -> int:
    """Kill ``victim`` once ``out`` holds ``k`` records; returns the records then."""
    wait_until(lambda: len(list((out / "runs").glob("*.json"))) >= k or process.poll() is not None,
               f"{k} records in {out}")
    assert process.poll() is None, "the study ended before the kill: make its runs slower"
    victim()
    return len(list((out / "runs").glob("*.json")))


def ended(process: subprocess.Popen, tmp: Path) -> tuple[int, str, str]:
    try:
        rc = process.wait(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        pytest.fail(f"the study did not end within {TIMEOUT_S} s of the kill")
    return rc, (tmp / "stdout").read_text(), (tmp / "stderr").read_text()


def assert_same_results(got, want, where="results"):
    """Equal results: the same keys, lists and texts; floats to 1e-12 relative (the same runs
    in other worker processes of the same machine, whose BLAS may split sums otherwise)."""
    assert type(got) is type(want), where
    if isinstance(want, dict):
        assert got.keys() == want.keys(), where
        for k in want:
            assert_same_results(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want)):
            assert_same_results(g, w, f"{where}[{i}]")
    elif isinstance(want, float):
        np.testing.assert_allclose(got, want, rtol=1e-12, err_msg=where)
    else:
        assert got == want, where


@pytest.fixture(scope="module")
def uninterrupted(fmu_dir, tmp_path_factory) -> dict:
    """study.json of ``study damping --quick`` run through, on a local cluster."""
    with dask_client(workers=2) as client:
        return run_study(Damping().quick(), tmp_path_factory.mktemp("uninterrupted"), client, fmu_dir,
                         quick=True, progress=False)


@pytest.mark.slow
def test_a_worker_killed_mid_study_is_survived_and_nothing_is_lost(tmp_path, fmu_dir, uninterrupted):
    out = tmp_path / "study"
    with cluster(workers=2) as c:
        process = study(out, fmu_dir, c.address, tmp_path)
        try:
            at_kill = kill_after(process, out, lambda: c.kill(c.workers[0]))
            rc, stdout, stderr = ended(process, tmp_path)
        finally:
            Cluster.kill(process)
    assert at_kill < RUNS
    assert rc == 0, stderr[-2000:]
    assert stdout.strip().endswith(f"damping: {RUNS} ok, 0 failed; {out / 'summary.md'}")
    stored = records(out)
    assert len(stored) == RUNS and {r["status"] for r in stored.values()} == {OK}
    doc = json.loads((out / "study.json").read_text())
    assert doc["complete"] and doc["fault"] is None and (doc["runs"]["executed"], doc["runs"]["failed"]) == (RUNS, 0)
    assert_same_results(doc["results"], uninterrupted["results"])


@pytest.mark.slow
def test_a_scheduler_killed_mid_study_ends_it_cleanly_and_the_same_command_resumes_it(tmp_path, fmu_dir,
                                                                                        uninterrupted):
    out, port = tmp_path / "study", free_port()
    with cluster(workers=2, port=port) as c:
        process = study(out, fmu_dir, c.address, tmp_path)
        try:
            kill_after(process, out, lambda: c.kill(c.scheduler))
            rc, stdout, stderr = ended(process, tmp_path)
        finally:
            Cluster.kill(process)
    # One line, naming the fault and the command that resumes; no traceback, no failed run.
    assert rc == 3 and stdout == ""
    line, = stderr.strip().splitlines()
    assert f"lost the connection to the Dask scheduler at tcp://127.0.0.1:{port}" in line
    before = records(out)
    n = len(before)
    assert KILL_AFTER <= n < RUNS and {r["status"] for r in before.values()} == {OK}      # only runs that ran
    assert f"{n} of {RUNS} runs done and stored, the {RUNS - n} others not recorded" in line
    resume = shlex.split(line.split("resume with the same command: ")[1])
    assert resume[:4] == ["python", "-m", "harness", "study"]
    doc = json.loads((out / "study.json").read_text())
    assert not doc["complete"] and doc["results"] is None and "scheduler" in doc["fault"]
    assert (doc["runs"]["done"], doc["runs"]["total"], doc["runs"]["failed"]) == (n, RUNS, 0)
    summary = (out / "summary.md").read_text()
    assert "(incomplete)" in summary and f"{n} of {RUNS} runs done" in summary and "minimum" not in summary

    # The same command, on a new scheduler at the same address: the rest, and only the rest.
    mtimes = {name: (out / "runs" / name).stat().st_mtime_ns for name in before}
    with cluster(workers=2, port=port):
        again = subprocess.run([sys.executable, *resume[1:]], cwd=ROOT, capture_output=True, text=True,
                               timeout=TIMEOUT_S)
    assert again.returncode == 0, again.stderr[-2000:]
    doc = json.loads((out / "study.json").read_text())
    assert doc["complete"] and (doc["runs"]["reused"], doc["runs"]["executed"], doc["runs"]["ok"]) == (n, RUNS - n,
                                                                                                      RUNS)
    assert {name: (out / "runs" / name).stat().st_mtime_ns for name in before} == mtimes    # not rewritten
    assert_same_results(doc["results"], uninterrupted["results"])


def slow_task():
    """A run of half a second (a local function: it travels to the workers by value, cloudpickle)."""
    def task(spec, fmu_dir, out_dir, upstream=None):
        time.sleep(0.5)
        return {"az_rms": spec["scenario"]["road"]["seed"] / 10}
    return task


def specs(n: int) -> list[dict]:
    return [cosim_spec(study_scenario("antiphase", 2.0, seed=seed)) for seed in range(1, n + 1)]


@pytest.mark.slow
def test_a_scheduler_left_without_workers_stops_the_study(tmp_path, monkeypatch):
    monkeypatch.setitem(studies.TASKS, "cosim", slow_task())
    with cluster(workers=1) as c, Client(c.address, timeout=TIMEOUT_S) as client:
        def kill_the_worker(done):
            if done.executed == 2:
                c.kill(c.workers[0])
        start = time.monotonic()
        with pytest.raises(ClusterFault, match=f"the Dask scheduler at {c.address} has had no worker for 2 s") as e:
            execute(specs(8), tmp_path, client, "unused", progress=False, on_record=kill_the_worker,
                    no_workers_s=2.0)
    assert time.monotonic() - start < TIMEOUT_S
    stored = records(tmp_path)
    assert len(stored) == e.value.execution.executed >= 2 and {r["status"] for r in stored.values()} == {OK}


def crashing_task():
    """Seed 3 ends its worker process (as a segfault in an FMU would); the others are runs."""
    def task(spec, fmu_dir, out_dir, upstream=None):
        if spec["scenario"]["road"]["seed"] == 3:
            os._exit(1)
        return {"az_rms": 0.5}
    return task


@pytest.mark.slow
def test_a_run_that_kills_every_worker_that_runs_it_is_recorded_as_its_failure(tmp_path, monkeypatch):
    monkeypatch.setitem(studies.TASKS, "cosim", crashing_task())
    runs = specs(3)            # the crashing run last: on one worker, the others are done before it
    # Two deaths make a KilledWorker (the default, 3 allowed failures, takes four restarts).
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), dask_client(workers=1) as client:
        done = execute(runs, tmp_path, client, "unused", progress=False)
        assert [done.get(s)["status"] for s in runs] == [OK, OK, FAILED]
        error = done.get(runs[2])["error"]
        assert error["type"] == KILLED and "each of the 2 workers that ran it died while running it" in error["message"]
        assert RunStore(tmp_path).get(runs[2]) == done.get(runs[2])
        again = execute(runs, tmp_path, client, "unused", progress=False)       # a failure: kept
    assert (again.reused, again.executed) == (3, 0)


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=1) as c:
        yield c


def test_failures_stored_by_an_earlier_version_for_runs_that_never_ran_are_run_again(tmp_path, monkeypatch,
                                                                                       client):
    monkeypatch.setitem(studies.TASKS, "cosim", slow_task())
    runs, store = specs(3), RunStore(tmp_path)
    # As the earlier client stored the runs a lost scheduler left undone: no worker, "NoneType: None".
    store.put(record(runs[0], status=FAILED, error={"type": "NoneType", "message": "None", "traceback": ""}))
    store.put(record(runs[1], status=FAILED, error={"type": "RuntimeError", "message": "the run's", "traceback": ""},
                     worker="host:1", elapsed_s=0.1))
    done = execute(runs, tmp_path, client, "unused", progress=False)
    assert (done.reused, done.executed) == (1, 2)
    assert [done.get(s)["status"] for s in runs] == [OK, FAILED, OK]


def task_of_this_module(spec, fmu_dir, out_dir, upstream=None):
    """Pickled by reference: a ``dask worker`` cannot import this test module."""
    return {"az_rms": 0.5}


@pytest.mark.slow
def test_a_task_the_workers_cannot_run_stops_the_study_and_records_nothing(tmp_path, monkeypatch):
    monkeypatch.setitem(studies.TASKS, "cosim", task_of_this_module)
    with cluster(workers=1) as c, Client(c.address, timeout=TIMEOUT_S) as client:
        with pytest.raises(ClusterFault, match=r"Dask could not run the task of run \w{12} \(the error is not the "
                                               r"run's own\): RuntimeError: Error during deserialization"):
            execute(specs(3), tmp_path, client, "unused", progress=False)
    assert records(tmp_path) == {}


def test_a_damping_grid_with_failed_points_says_its_minima_are_over_the_points_that_ran(tmp_path, monkeypatch,
                                                                                         client):
    # The lowest sum of this synthetic grid is at (1000, 1000); that point fails.
    def task(spec, fmu_dir, out_dir, upstream=None):
        plant = spec["scenario"]["plant"]
        if (plant["C_f"], plant["C_r"]) == (1000.0, 1000.0):
            raise RuntimeError("this point fails")
        return {"az_wk_rms": plant["C_f"] / 1e4, "ay_wd_rms": plant["C_r"] / 1e4}
    monkeypatch.setitem(studies.TASKS, "cosim", task)
    doc = run_study(Damping().quick(), tmp_path, client, "unused", quick=True, progress=False)
    assert doc["results"]["grid_points"] == {"total": 9, "ok": 8}
    summary = (tmp_path / "summary.md").read_text()
    assert "**Partial grid**: 1 of the 9 grid points failed (below); the minima are over the 8 that ran" in summary
    assert "above the minimum of the sum over the 8 of 9 grid points that ran" in summary


def test_a_scheduler_that_cannot_be_reached_ends_the_study_in_one_line(tmp_path):
    out, port = tmp_path / "new" / "study", free_port()          # nothing listens there
    env = {**os.environ, "DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"}   # not 30 s
    done = subprocess.run([sys.executable, "-m", "harness", "study", "damping", "--quick", "--out", str(out),
                           "--scheduler", f"tcp://127.0.0.1:{port}", "--no-progress"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=TIMEOUT_S)
    assert done.returncode == 3 and done.stdout == ""
    line, = done.stderr.strip().splitlines()
    assert f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}" in line and "; no run done; resume with the " \
        f"same command: python -m harness study damping --out {out} --quick --no-progress --scheduler" in line
    assert not (tmp_path / "new").exists()          # the folders it made, still empty, removed


def test_a_comm_closed_under_a_result_is_the_scheduler_lost_when_it_no_longer_answers():
    """The client learns of a dead scheduler by its futures cancelled or by the comm
    closing under a result (CommClosedError), whichever it handles first: both are
    the scheduler lost if it no longer answers, and a lost connection of the cluster
    otherwise."""
    from distributed.comm import CommClosedError

    from harness.studies.faults import fault_of

    error = CommClosedError("in <TCP (closed) ConnectionPool.gather local=tcp://127.0.0.1:1>: Stream is closed")
    with socket.socket() as listening:
        listening.bind(("127.0.0.1", 0))
        listening.listen()
        alive = f"tcp://127.0.0.1:{listening.getsockname()[1]}"
        assert fault_of(error, "k" * 40, alive).what.startswith("lost a connection of the Dask cluster: "
                                                                "CommClosedError")
    dead = f"tcp://127.0.0.1:{free_port()}"
    assert fault_of(error, "k" * 40, dead).what.startswith(f"lost the connection to the Dask scheduler at {dead} "
                                                          "(CommClosedError: in <TCP (closed)")
