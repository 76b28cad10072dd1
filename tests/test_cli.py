"""The command line's messages and help (harness/__main__.py): each subcommand's own
examples, each problem printed once and as it is, the FMU directory named, no empty output
folder after a failure; and the documented defaults and host behaviour."""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from harness import runner
from harness.__main__ import COMMANDS, main

ROOT = Path(__file__).resolve().parents[1]


def _help(capsys, argv) -> str:
    with pytest.raises(SystemExit) as done:
        main(argv)
    assert done.value.code == 0
    return capsys.readouterr().out


# -- 1. Help ---------------------------------------------------------------------------------

@pytest.mark.parametrize("command", list(COMMANDS))
def test_each_subcommand_shows_its_own_examples(capsys, command):
    text = _help(capsys, [command, "--help"])
    examples = text.split("examples:")[1]
    assert f"python -m harness {command} " in examples
    others = [c for c in COMMANDS if c != command and f"python -m harness {c} " in examples]
    assert not others, f"{command} --help shows examples of {others}"
    assert "build_fmu.py" not in examples


def test_the_overview_is_short(capsys):
    text = _help(capsys, ["--help"])
    epilog = text.split("-v, --verbose")[1]
    assert len([line for line in epilog.splitlines() if "python " in line]) <= 3
    assert "COMMAND --help" in epilog and all(c in text for c in COMMANDS)


# -- 2, 3. A bad parameter: printed once, with the status returned ---------------------------

def test_a_bad_parameter_is_printed_once_with_the_status_the_fmu_returned(fmu_dir, tmp_path):
    done = subprocess.run([sys.executable, "-m", "harness", "run", "--system", "road_plant",
                           "--set", "plant.M_b=1e-300", "--duration", "2", "--fmus", str(fmu_dir),
                           "--out", str(tmp_path / "x")], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)
    assert done.returncode == 1
    assert done.stderr.count("M_b = 1e-300 is not allowed: a finite number in [50, 100000] kg") == 1, done.stderr
    assert ("plant: fmi2SetReal (M_b) at t = 0 s returned error\n"         # refused by the setter
            "  [error] fmi2SetReal: M_b = 1e-300 is not allowed") in done.stderr, done.stderr
    assert "WARNING" not in done.stderr


# -- 4. The FMU directory, resolved against the current folder -------------------------------

@pytest.mark.parametrize("command", [["run", "--duration", "2"], ["compare", "--duration", "2"],
                                     ["bench", "--repeat", "1"], ["check"]])
def test_a_missing_fmu_directory_is_named_absolute(tmp_path, monkeypatch, caplog, command):
    monkeypatch.chdir(tmp_path)
    out = ["--out", str(tmp_path / "out")] if command[0] in ("run", "compare") else []
    assert main([*command, *out]) == 1
    looked_for = tmp_path / "build" / "fmus"
    assert (f"FMU directory {looked_for} (--fmus build/fmus, relative to the current folder {tmp_path}) "
            f"not found") in caplog.text, caplog.text
    assert "--fmus DIR" in caplog.text and "semiactive build --out DIR" in caplog.text
    assert "make fmus" in caplog.text and "(build it:" not in caplog.text
    assert not (tmp_path / "out").exists()


def test_a_relative_fmu_directory_is_found_from_the_current_folder(fmu_dir, tmp_path, monkeypatch, caplog):
    monkeypatch.chdir(tmp_path)
    argv = ["run", "--duration", "2", "--out", str(tmp_path / "run")]
    assert main([*argv, "--fmus", fmu_dir.name]) == 1
    assert f"FMU directory {tmp_path / fmu_dir.name} (--fmus {fmu_dir.name}, relative to" in caplog.text
    monkeypatch.chdir(fmu_dir.parent)
    assert main([*argv, "--fmus", fmu_dir.name]) == 0
    assert (tmp_path / "run" / "metrics.json").is_file()


# -- 5. No empty output folder after a failure -----------------------------------------------

def _failing_run(*args, **kwargs):
    raise ValueError("the run failed")


@pytest.mark.parametrize("command", [["run", "--duration", "2"], ["compare", "--duration", "2"]])
def test_a_failed_command_leaves_no_output_folder_it_created(tmp_path, monkeypatch, caplog, command):
    monkeypatch.setattr(runner, "run", _failing_run)
    out = tmp_path / "new" / "deeper"
    assert main([*command, "--fmus", str(tmp_path), "--out", str(out)]) == 1
    assert "the run failed" in caplog.text
    assert not (tmp_path / "new").exists(), "an empty output folder was left"
    # A folder that existed is kept, empty or not, and so is every file.
    (tmp_path / "empty").mkdir()
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine\n")
    for out in (tmp_path / "empty", tmp_path / "full", tmp_path / "full" / "new"):
        assert main([*command, "--fmus", str(tmp_path), "--out", str(out)]) == 1
    assert (tmp_path / "empty").is_dir() and not list((tmp_path / "empty").iterdir())
    assert sorted(p.name for p in (tmp_path / "full").iterdir()) == ["notes.txt"]
    assert (tmp_path / "full" / "notes.txt").read_text() == "mine\n"


# -- 6. Documentation ------------------------------------------------------------------------

def test_the_documented_v_eps_default_is_the_fmus():
    from semiactive.controller import V_EPS

    row = next(line for line in (ROOT / "docs" / "cosimulation.md").read_text().splitlines()
               if line.startswith("| `controller.v_eps` |"))
    assert float(re.search(r"the FMU's \(([^)]+)\)", row).group(1)) == V_EPS, row


FMPY_PROBE = """
import json, sys, fmpy
from fmpy.fmi1 import FMICallException
try:
    result = fmpy.simulate_fmu(sys.argv[1], start_values=json.loads(sys.argv[2]), stop_time=0.1)
    print("times", result["time"].tolist())
except FMICallException as error:
    print("raised", error)
"""


def test_fmpy_with_logging_off_prints_the_error_as_documented(fmu_dir):
    """docs/fmus.md, "Bad input": what a user of fmpy's simulate_fmu sees (debug_logging off):
    a value outside its range raises at the setter; a pair refused at initialization only
    prints the error, and the result has 2 rows."""
    def probe(values):
        done = subprocess.run([sys.executable, "-c", FMPY_PROBE, str(fmu_dir / "VehiclePlant.fmu"),
                               json.dumps(values)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        return done.stdout

    out = probe({"V": 0.0})
    seen = "[ERROR] fmi2SetReal: V = 0.0 is not allowed: a finite number in [0.5, 100] m/s"
    assert seen in out and "raised fmi2SetReal failed with status 3 (error)" in out, out
    out = probe({"c_min": 5000.0, "c_max": 1000.0})
    seen_pair = "[ERROR] c_min = 5000.0 > c_max = 1000.0: need c_min <= c_max"
    assert seen_pair in out and "times [0.0, 0.0]" in out, out       # two rows, both at t = 0
    doc = (ROOT / "docs" / "fmus.md").read_text()
    assert seen in doc and seen_pair in doc
    assert seen in doc and "debug_logging=False" in doc and "logger=" in doc
