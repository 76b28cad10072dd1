"""What a hostile or careless host hands the FMUs' C API: answered, never a crash.

Each case runs in a child process (a crash is a failed case, not a dead pytest), through
tests/c_host/probe.c, a C host compiled here, or through fmpy. The loader in front of
pythonfmu's binary (fmu_src/native/pythonfmu_loader.c) checks what pythonfmu 0.7 takes on
trust; before it did, each case below crashed the host or passed unnoticed:

- message text as the host's printf format: a String value with '%' in an error message
  (Road's ``road_class`` = ``x%d%d%d%d%s``) printed stack words or ended in SIGSEGV, in
  the C host, in ``fmpy.simulate_fmu(debug_logging=True)``, in ``FMU2Slave(loggingOn=True)``
  and in ``harness run --set ctl.design=hinf_%s``;
- resource locations: fmpy's percent-encoded URI of a folder with ``é`` or ``#`` (exit
  139), ``file://localhost/``, ``http://``, another host, a missing folder, a folder without
  slavemodule.txt, a bad slavemodule.txt, a NULL location (segfault or abort);
- NULL arguments (arrays with n > 0, state and size pointers, debug categories, the
  component) and a NULL instance name: segfault, abort or fmi2Fatal;
- a wrong or NULL GUID and fmuType fmi2ModelExchange were accepted;
- fmi2GetStatus gave fmi2Error with no message; value reference 0xFFFFFFFF was reported
  as [-1]; a non-UTF-8 fmi2SetString value gave fmi2Fatal;
- a Python package that fails to import (here a planted ``scipy``) gave NULL with no
  message while logging was off.
"""
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description

HERE = Path(__file__).resolve().parent / "c_host"
GCC = shutil.which("gcc")
BARE = {"PATH": "/usr/bin:/bin"}
#: A String value that, used as a printf format, reads stack words (%d) and a pointer (%s).
PERCENT = "x%d%d%d%d%s"

pytestmark = pytest.mark.skipif(GCC is None, reason="gcc is needed to build the C host")


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    """tests/c_host/probe.c, compiled with the FMI 2.0 headers fmpy ships."""
    headers = Path(fmpy.__file__).parent / "c-code"
    path = tmp_path_factory.mktemp("probe") / "probe"
    done = subprocess.run([GCC, "-std=c99", "-O2", "-Wall", "-Wextra", f"-I{headers}", "-o", str(path),
                           str(HERE / "probe.c"), "-ldl"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return path


@pytest.fixture(scope="module")
def road(fmu_dir, tmp_path_factory):
    """Road.fmu extracted: (folder, guid, value references by name)."""
    unzip = tmp_path_factory.mktemp("road")
    with zipfile.ZipFile(fmu_dir / "Road.fmu") as z:
        z.extractall(unzip)
    md = read_model_description(str(fmu_dir / "Road.fmu"))
    return unzip, md.guid, {v.name: v.valueReference for v in md.modelVariables}


def run_probe(probe, unzip, guid, *case, model="Road"):
    """The probe's run of ``case``: (exit status, stdout lines)."""
    done = subprocess.run([str(probe), str(unzip), model, guid, *case], env=BARE, capture_output=True,
                          text=True, errors="replace", timeout=120)
    return done.returncode, done.stdout.splitlines()


def logs(lines, status=None):
    return [line.split(": ", 1)[1] for line in lines
            if line.startswith("log ") and (status is None or line.split()[1] == status)]


def results(lines):
    """CALL -> STATUS lines as (call text, status)."""
    return [tuple(line.rsplit(" -> ", 1)) for line in lines if " -> " in line]


@pytest.mark.parametrize("case", ["set-string", "set-string-logging-on"])
def test_a_percent_in_a_value_reaches_the_c_hosts_logger_as_text(probe, road, case):
    """With logging off the slave's errors reach the host past pythonfmu (table._HostLogger),
    with it on through pythonfmu's logger: '%' arrives as text both ways."""
    unzip, guid, vrs = road
    rc, lines = run_probe(probe, unzip, guid, case, f"{vrs['road_class']}={PERCENT}")
    assert rc == 0, lines
    errors = logs(lines, "error")
    assert any(f"road_class = '{PERCENT}' is not allowed" in e for e in errors), lines
    assert lines[-1] == "done"


#: A child: Road through fmpy with debug logging, road_class with '%'. fmpy's logger
#: formats each message (its C logging proxy: printf with no arguments) and prints it.
FMPY_PERCENT = r"""
import sys
import fmpy
from fmpy.fmi2 import FMU2Slave
from fmpy import extract, read_model_description
path, value, how = sys.argv[1], sys.argv[2], sys.argv[3]
if how == "simulate_fmu":
    try:
        fmpy.simulate_fmu(path, stop_time=0.01, output_interval=1e-3, debug_logging=True,
                          start_values={"road_class": value})
    except Exception:                   # the refused parameter fails the run: not the point
        pass
else:
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="Road", instanceName="road")
    fmu.instantiate(loggingOn=True)
    vr = next(v.valueReference for v in md.modelVariables if v.name == "road_class")
    try:
        fmu.setString([vr], [value])    # refused: fmi2Error (docs/fmus.md, "Bad input")
    except Exception:
        pass
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.terminate()
    fmu.freeInstance()
print("done")
"""


@pytest.mark.parametrize("how", ["simulate_fmu", "FMU2Slave"])
def test_a_percent_in_a_value_reaches_fmpys_logger_as_text(fmu_dir, how):
    done = subprocess.run([sys.executable, "-c", FMPY_PERCENT, str(fmu_dir / "Road.fmu"), PERCENT, how],
                          capture_output=True, text=True, errors="replace", timeout=120)
    assert done.returncode == 0, (done.returncode, done.stderr[-3000:])
    messages = [line for line in done.stdout.splitlines() if line.startswith("[")]
    # Exactly the value, once: neither formatted (stack words) nor escaped twice ('%%').
    assert any(f"road_class = '{PERCENT}' is not allowed" in m for m in messages), messages
    assert not any("%%" in m for m in messages), messages
    assert done.stdout.splitlines()[-1] == "done"


def uri_cases(unzip: Path) -> dict:
    resources = unzip / "resources"
    return {
        "file:///": (resources.as_uri(), True),
        "file://localhost/": ("file://localhost" + str(resources), True),
        "file:/": ("file:" + str(resources), True),
        "percent-escapes": ("file://" + str(resources).replace("resources", "re%73ources"), True),
        "http": ("http://example.com/resources", False),
        "other-host": ("file://elsewhere" + str(resources), False),
        "relative": ("resources", False),
        "bad-escape": (resources.as_uri() + "%4", False),
        "escaped-nul": (resources.as_uri() + "%00", False),
        "missing-folder": ((unzip / "nowhere").as_uri(), False),
        "no-slavemodule": (unzip.as_uri(), False),
        "null": ("null", False),
    }


@pytest.mark.parametrize("case", list(uri_cases(Path("/x"))))
def test_resource_locations_are_file_uris_or_refused_with_a_message(probe, road, case):
    unzip, guid, _ = road
    uri, accepted = uri_cases(unzip)[case]
    rc, lines = run_probe(probe, unzip, guid, "instantiate", uri)
    assert rc == 0, lines
    assert ("instance created" in lines) == accepted, lines
    if not accepted:
        assert any("fmuResourceLocation" in m for m in logs(lines, "error")), lines


@pytest.mark.parametrize("folder", ["tmp_café", "tmp_#1", "tmp 20%20", "tmp_bad_slavemodule",
                                    "tmp_slavemodule_names_nothing"])
def test_awkward_folders_through_fmpy(fmu_dir, tmp_path, folder):
    """fmpy's own URI (pathlib's percent-encoding) of an extraction folder: é and # run;
    a literal %20 (pythonfmu would read a space) and a broken slavemodule.txt are refused."""
    unzip = tmp_path / folder
    with zipfile.ZipFile(fmu_dir / "Road.fmu") as z:
        z.extractall(unzip)
    runs = folder in ("tmp_café", "tmp_#1")
    if folder == "tmp_bad_slavemodule":
        (unzip / "resources" / "slavemodule.txt").write_text("../../etc/passwd\n")
    if folder == "tmp_slavemodule_names_nothing":
        (unzip / "resources" / "slavemodule.txt").write_text("NoSuchModule\n")
    child = ("import sys, fmpy\n"
             "msgs = []\n"
             "def log(c, i, s, cat, m): msgs.append(m.decode())\n"
             "try:\n"
             "    fmpy.simulate_fmu(sys.argv[1], stop_time=0.01, output_interval=1e-3, logger=log)\n"
             "    print('ran')\n"
             "except Exception as e:\n"
             "    print('refused', msgs)\n")
    done = subprocess.run([sys.executable, "-c", child, str(unzip)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    if runs:
        assert done.stdout.strip() == "ran", done.stdout
    else:
        assert done.stdout.startswith("refused") and "fmuResourceLocation" in done.stdout, done.stdout


@pytest.mark.parametrize("case", ["null-name", "model-exchange", "null-guid", "wrong-guid"])
def test_instantiate_refuses_what_is_not_this_fmu(probe, road, case):
    unzip, guid, _ = road
    rc, lines = run_probe(probe, unzip, guid, case)
    assert rc == 0 and "instance NULL" in lines, lines
    message = {"null-name": "instanceName is NULL", "model-exchange": "co-simulation only",
               "null-guid": "GUID NULL", "wrong-guid": "{not-the-guid}"}[case]
    assert any(message in m for m in logs(lines, "error")), lines
    if "guid" in case:
        assert any(guid in m for m in logs(lines, "error")), lines      # names the right one


#: The calls of probe.c's null-arguments case that are no misuse (an empty array, a NULL
#: state to free, a valid state taken) or that use the instance after the misuses.
NOT_MISUSED = {"F(fmi2GetReal)(c, NULL, 0, NULL)", "F(fmi2FreeFMUstate)(c, &state)", "F(fmi2GetFMUstate)(c, &state)",
               "F(fmi2SetupExperiment)(c, fmi2False, 0.0, 0.0, fmi2False, 0.0)", "F(fmi2EnterInitializationMode)(c)",
               "F(fmi2ExitInitializationMode)(c)", "F(fmi2DoStep)(c, 0.0, 1e-3, fmi2True)", "F(fmi2Terminate)(c)"}


def test_null_arguments_are_errors_with_messages_and_the_instance_goes_on(probe, road):
    unzip, guid, _ = road
    rc, lines = run_probe(probe, unzip, guid, "null-arguments")
    assert rc == 0 and lines[-1] == "done", lines
    calls = results(lines)
    for call, status in calls:
        assert status == ("ok" if call in NOT_MISUSED else "error"), (call, status)
    # One message per misuse on a live instance, naming the call; NULL components have
    # no instance (no logger) to say it through.
    misused = [call for call, _ in calls if call not in NOT_MISUSED and "(NULL," not in call]
    errors = logs(lines, "error")
    assert len(errors) == len(misused), (errors, misused)
    assert all(e.startswith("fmi2") for e in errors), errors
    assert "state after free NULL" in lines            # fmi2FreeFMUstate sets it to NULL (FMI 2.0)


def test_status_inquiries_follow_fmi_2(probe, road):
    """FMI 2.0 4.2.3: a status the slave cannot give is fmi2Discard; fmi2LastSuccessfulTime
    and fmi2Terminated are answered."""
    unzip, guid, _ = road
    rc, lines = run_probe(probe, unzip, guid, "status")
    assert rc == 0 and lines[-1] == "done", lines
    for call, status in results(lines):
        if "Status" not in call:
            continue
        answered = ("GetRealStatus" in call and "kind" in call) or ("GetBooleanStatus" in call)
        assert status in (("ok", "discard") if answered else ("discard",)), (call, status)
    assert "last successful time 0.001 terminated 0" in lines, lines
    assert all(m.startswith("fmi2Get") for m in logs(lines, "discard"))


def test_an_out_of_range_value_reference_is_named_unsigned(probe, road):
    unzip, guid, _ = road
    rc, lines = run_probe(probe, unzip, guid, "get-real", "4294967295")
    assert rc == 0, lines
    assert any("[4294967295]" in m for m in logs(lines, "error")), lines


def test_a_non_utf8_string_is_an_error_with_a_message(probe, road):
    unzip, guid, vrs = road
    rc, lines = run_probe(probe, unzip, guid, "set-string", f"{vrs['road_class']}=\\xff\\xfe")
    assert rc == 0 and lines[-1] == "done", lines
    assert results(lines)[0][1] == "error", lines
    assert any("not UTF-8" in m and f"value reference {vrs['road_class']}" in m for m in logs(lines, "error"))
    assert all(status in ("ok", "discard") for _, status in results(lines)[1:]), lines


#: A Python host whose sys.path holds a scipy that fails to import: the FMU cannot start,
#: and says why although logging is off (fmpy prints the messages: "[FATAL] ...").
BROKEN_SCIPY = r"""
import sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
path = sys.argv[1]
md = read_model_description(path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier="VehiclePlant", instanceName="p")
try:
    fmu.instantiate(loggingOn=False)
    print("instantiated")
except Exception:
    print("refused")
"""


def test_a_failing_import_is_logged_with_logging_off(fmu_dir, tmp_path):
    (tmp_path / "scipy").mkdir()
    (tmp_path / "scipy" / "__init__.py").write_text("raise ImportError('planted scipy, 100% broken')\n")
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    done = subprocess.run([sys.executable, "-c", BROKEN_SCIPY, str(fmu_dir / "VehiclePlant.fmu")], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-3000:]
    lines = done.stdout.splitlines()
    assert lines[-1] == "refused", lines
    fatal = done.stdout[done.stdout.index("[FATAL]"):]          # a message of two lines
    assert "planted scipy, 100% broken" in fatal, lines


def test_a_percent_in_a_design_through_the_harness(fmu_dir, tmp_path):
    """`harness run --set ctl.design=hinf_%s` of a system of the controller alone: one
    named error (exit 1), where it ended in SIGSEGV."""
    shutil.copy(fmu_dir / "HinfController.fmu", tmp_path)
    (tmp_path / "ctl.toml").write_text('description = "the controller alone"\nscheme = "jacobi"\nstep = 1e-3\n'
                                       'connections = []\n\n[[components]]\nname = "ctl"\n'
                                       'fmu = "HinfController.fmu"\n')
    done = subprocess.run([sys.executable, "-m", "harness", "run", "--system", str(tmp_path / "ctl.toml"),
                           "--fmus", str(tmp_path), "--set", "ctl.design=hinf_%s", "--duration", "1.5",
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert done.returncode == 1, (done.returncode, done.stderr[-3000:])
    assert "design = 'hinf_%s' is not allowed" in done.stderr, done.stderr[-3000:]
