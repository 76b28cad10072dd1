"""Ctrl-C, and how a study ends (issue 19, item 4); ``study NAME --help`` (item 5).

A Ctrl-C is SIGINT sent to the command's whole process group, as a terminal sends it,
once the command's first output appears (the CSV being written, a stored run, the
comparison's second run): the command ends with status 130 and one line on stderr, no
traceback, saying what it kept and the command that resumes it, which then completes. A
study's local cluster stops without a warning of Dask, also with a worker slow to exit.
``study NAME --help`` describes each study, its run counts those of its specs.
"""
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from harness.studies import STUDIES
from harness.studies.about import COMMON_OUTPUTS
from harness.studies.cli import describe
from harness.studies.execute import planned
from harness.studies.throughput import ABOUT as THROUGHPUT_ABOUT
from harness.studies.throughput import run_count

ROOT = Path(__file__).resolve().parents[1]
#: s, the bound of every wait here (a quick study takes 10-20 s on 2 busy cores).
TIMEOUT_S = 180
#: A progress bar's line on stderr (tqdm), not a message.
BAR = re.compile(r"\d+%\|")
#: What Dask says when it stops workers the hard way, or of runs it lost.
DASK_WORDS = ("distributed", "Worker process", "still alive", "Traceback")


def _as_from_a_terminal() -> None:
    """SIGINT at its default, as a shell starts a command in the foreground: a suite run in
    the background (``make test &``, ``nohup``) inherits SIGINT ignored, and a child that
    ignores it would never see the test's Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(args, tmp: Path, name: str) -> subprocess.Popen:
    """``python -m harness ARGS`` in its own process group, started as from a terminal
    (`_as_from_a_terminal`); stdout, stderr to files in ``tmp``."""
    return subprocess.Popen([sys.executable, "-m", "harness", *map(str, args)], cwd=ROOT, start_new_session=True,
                            preexec_fn=_as_from_a_terminal, stdin=subprocess.DEVNULL,
                            stdout=(tmp / f"{name}.out").open("w"), stderr=(tmp / f"{name}.err").open("w"))


def ctrl_c_once(process: subprocess.Popen, ready, what: str) -> None:
    """SIGINT to ``process``'s group once ``ready()``, as a terminal's Ctrl-C."""
    deadline = time.monotonic() + TIMEOUT_S
    while not ready():
        assert process.poll() is None, f"the command ended before {what}: make it longer"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)
    assert process.poll() is None, f"the command ended before the Ctrl-C ({what}): make it longer"
    os.killpg(process.pid, signal.SIGINT)


def ended(process: subprocess.Popen, tmp: Path, name: str) -> tuple[int, str, list[str]]:
    """Exit status, stdout and the stderr lines that are not a progress bar's."""
    try:
        rc = process.wait(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        pytest.fail(f"{name} did not end within {TIMEOUT_S} s")
    lines = [line for line in (tmp / f"{name}.err").read_text().replace("\r", "\n").splitlines()
             if line.strip() and not BAR.search(line)]
    return rc, (tmp / f"{name}.out").read_text(), lines


def the_one_line(rc: int, lines: list[str], start_of_line: str) -> str:
    assert rc == 130, (rc, lines)
    assert len(lines) == 1, "\n".join(lines)
    assert start_of_line in lines[0] and "Traceback" not in lines[0], lines[0]
    return lines[0]


def same_command(line: str) -> list[str]:
    """The command the line ends with, run by this interpreter."""
    words = shlex.split(line.split("the same command: ", 1)[1])
    assert words[:3] == ["python", "-m", "harness"], words
    return [sys.executable, *words[1:]]


@pytest.mark.slow      # child processes
def test_ctrl_c_stops_a_run_between_steps_in_one_line_and_its_command_runs_it(fmu_dir, tmp_path):
    # Before: the KeyboardInterrupt raised inside the FMU's Python code made it return
    # fmi2Fatal ("plant: fmi2GetReal ... returned fatal", status 1), or a traceback.
    out = tmp_path / "run"
    command = ["run", ROOT / "scenarios/paper_antiphase.toml", "--duration", "60", "--fmus", fmu_dir, "--out", out]
    process = start(command, tmp_path, "run")
    ctrl_c_once(process, lambda: any(out.glob(".timeseries.csv.*.tmp")) or "|" in (tmp_path / "run.err").read_text(),
                "the run's CSV or progress bar")
    rc, _, lines = ended(process, tmp_path, "run")
    line = the_one_line(rc, lines, "run interrupted (Ctrl-C): nothing of it kept")
    assert not out.exists() or not list(out.iterdir()), "an interrupted run leaves no file"
    again = subprocess.run(same_command(line), cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert again.returncode == 0, again.stderr
    assert json.loads((out / "metrics.json").read_text())["steps"] == 60000


@pytest.mark.slow      # child processes
def test_ctrl_c_stops_a_comparison_in_one_line_saying_it_does_not_resume(fmu_dir, tmp_path):
    out = tmp_path / "compare"
    process = start(["-v", "compare", "--duration", "2", "--fmus", fmu_dir, "--out", out], tmp_path, "compare")
    ctrl_c_once(process, lambda: (tmp_path / "compare.err").read_text().count("running ") >= 2,
                "the comparison's second run")
    rc, _, lines = ended(process, tmp_path, "compare")
    messages = [line for line in lines if not line.startswith("INFO ")]      # -v: the runs logged
    line = the_one_line(rc, messages, "compare interrupted (Ctrl-C) after ")
    assert re.search(r"after [1-9]\d* of its \d+ runs: nothing of it kept", line) and "does not resume" in line
    assert not out.exists() or not list(out.iterdir())


@pytest.mark.slow      # child processes
def test_ctrl_c_stops_a_study_in_one_line_and_its_command_resumes_it_to_a_quiet_end(fmu_dir, tmp_path):
    # Before: each Dask worker stopped with a KeyboardInterrupt traceback, the scheduler
    # warned of the tasks lost, and the client's traceback ended it (status -2).
    out = tmp_path / "damping"
    process = start(["study", "damping", "--quick", "--workers", "2", "--no-progress", "--fmus", fmu_dir,
                     "--out", out], tmp_path, "study")
    ctrl_c_once(process, lambda: len(list(out.glob("runs/*.json"))) >= 4, "4 stored runs")
    rc, _, lines = ended(process, tmp_path, "study")
    line = the_one_line(rc, lines, "study damping interrupted (Ctrl-C): ")
    stored = len(list(out.glob("runs/*.json")))
    assert f"{stored} of 20 runs done and stored in {out / 'runs'}, the {20 - stored} others not" in line, line
    assert stored < 20
    assert not any(word in line for word in DASK_WORDS)
    again = subprocess.run(same_command(line), cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert again.returncode == 0, again.stderr
    doc = json.loads((out / "study.json").read_text())
    assert doc["complete"] and doc["runs"]["reused"] == stored and doc["runs"]["executed"] == 20 - stored
    noise = [word for word in DASK_WORDS if word in again.stderr]
    assert not noise, again.stderr          # a study's normal end: no Dask warning
    # the outputs its --help names are the files it wrote
    named = describe("damping").split("outputs in --out: ")[1].replace("\n  ", " ").split(", ")
    assert sorted(named) == sorted(p.name + "/" * p.is_dir() for p in out.iterdir())


#: A worker whose process takes 6 s to exit (a loaded machine's slow shutdown), in a local
#: cluster that then stops; cloudpickle sends the function from ``__main__`` by value.
SLOW_EXIT = """
import atexit, time
from harness.studies import dask_client

def slow_exit(seconds):
    atexit.register(time.sleep, seconds)

if __name__ == "__main__":
    with dask_client(workers=1) as client:
        client.run(slow_exit, 6.0)
    print("stopped")
"""


@pytest.mark.slow      # child processes
def test_the_local_cluster_stops_without_a_dask_warning_when_a_worker_is_slow_to_exit(tmp_path):
    # Before: "Worker process still alive after 4.0 seconds, killing" (distributed.nanny),
    # as a loaded machine showed at the end of every study.
    script = tmp_path / "slow_exit.py"
    script.write_text(SLOW_EXIT)
    done = subprocess.run([sys.executable, script], cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})     # this checkout's harness
    assert done.returncode == 0 and done.stdout.strip() == "stopped", done.stderr
    assert not any(word in done.stderr for word in DASK_WORDS), done.stderr


@pytest.mark.parametrize("name", [*STUDIES, "throughput"])
def test_study_help_describes_the_study_with_the_run_counts_of_its_specs(name):
    # Before: the same text for every study.
    text = " ".join(describe(name).split())          # unwrapped
    assert f"study {name}: " in text and "varies: " in text and "time: " in text, text
    assert ("docs/performance.md" if name == "throughput" else "measured on 2 cores") in text, text
    if name == "throughput":
        assert f"runs: {run_count()} co-simulations" in text
        assert all(f in text for f in THROUGHPUT_ABOUT.outputs)
        return
    cls = STUDIES[name]
    for label, study in (("full", cls()), ("--quick", cls().quick())):
        n = len(planned(study.runs()))
        assert (f"{label} {n} (" in text) if n else "runs: none on Dask" in text, (label, n, text)
    assert all(f in text for f in (*cls.about.outputs, *COMMON_OUTPUTS)), text


@pytest.mark.slow      # child processes
@pytest.mark.parametrize("command", [("harness", "study", "damping"), ("harness.studies", "kw2")])
def test_study_name_help_prints_the_description_and_the_options(command):
    done = subprocess.run([sys.executable, "-m", *command, "--help"], cwd=ROOT, capture_output=True, text=True,
                          timeout=TIMEOUT_S)
    assert done.returncode == 0, done.stderr
    assert describe(command[-1]) in done.stdout and "--out DIR" in done.stdout, done.stdout


@pytest.mark.slow      # child processes
def test_study_help_of_a_study_without_runs_names_the_files_it_writes(fmu_dir, tmp_path):
    out = tmp_path / "frequency-response"
    done = subprocess.run([sys.executable, "-m", "harness", "study", "frequency-response", "--quick", "--fmus",
                           fmu_dir, "--out", out], cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert done.returncode == 0, done.stderr
    named = describe("frequency-response").split("outputs in --out: ")[1].replace("\n  ", " ").split(", ")
    assert sorted(named) == sorted(p.name for p in out.iterdir())
