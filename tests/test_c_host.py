"""The FMUs in any FMI host, with no help from its environment (docs/interoperability.md).

pythonfmu 0.7.0's binary calls the Python C API without linking libpython, lets the
interpreter guess its installation from the first ``python3`` on PATH, and corrupts the
heap at exit (a use-after-free of its static ``shared_ptr<PyState>``). The project's FMUs
therefore ship a loader as ``binaries/linux64/<MODEL>.so`` (fmu_src/native/pythonfmu_loader.c,
installed by build_fmu.install_loader) with pythonfmu's binary next to it. Checked here,
each in a child process, with nothing set in the child's environment (no LD_PRELOAD, no
PYTHONHOME/PYTHONPATH, PATH=/usr/bin:/bin):

- tests/c_host/host.c, a minimal FMI 2.0 host compiled here with gcc, dlopen()s
  VehiclePlant's binary with RTLD_LOCAL, steps it, exits 0, and its outputs equal fmpy's
  **bit for bit**: both processes run the FMU's own copy of `semiactive` on the same numpy
  and scipy files (checked: the embedded interpreter reports its numpy, which must be this
  environment's), with the same input doubles (the triangle wave uses only IEEE-exact
  + - * /, and host.c is compiled with -ffp-contract=off), on the same CPU. A difference
  would be a real one (another numpy, a lost digit: 17 significant digits round-trip
  every double);
- the host's PYTHONHOME (the base installation, a missing folder, /usr), PYTHONPATH (a
  planted numpy.py, also in the working directory) and PYTHONIOENCODING=bogus change
  nothing: the interpreter the loader starts is isolated (before, these ended the host
  with exit 1, gave NULL without a word, or ran the planted numpy);
- a failed load is reported through the host's logger, naming what is missing;
- the fmpy command line simulates each FMU, repeatedly, and exits 0;
- a plain Python process (fmpy only, no harness code) loads and frees all three FMUs
  several times and exits 0;
- under valgrind (if installed), no invalid memory access in an FMU binary at exit, in
  fmpy and in the C host (where the loader finalizes the interpreter it started).

On pythonfmu's own binaries these fail: the C host cannot load the FMU (``undefined
symbol: _Py_NoneStruct``), with libpython preloaded it finds the wrong standard library
(``No module named 'math'``), with the environment's bin on PATH too it aborts at exit
(every run, status 134); valgrind reports the invalid read in finalizePythonInterpreter in
every fmpy run tried, a heap corruption that aborts some runs (depending on the heap: none
of more than 60 plain runs on the machine these tests were written on).
"""
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import fmpy
import numpy
import pytest
from fmpy import read_model_description

HERE = Path(__file__).resolve().parent / "c_host"
GCC = shutil.which("gcc")
FMUS = ("VehiclePlant", "Road", "HinfController")
STEP, N_STEPS = 1e-3, 300
PARAMETERS = {"V": 20.0, "C_f": 2500.0}
#: Real input -> (offset, amplitude) of host.c's triangle wave: road heights of +-1 cm,
#: damping commands from -1000 to 11000 N.s/m (clamped inside to [c_min, c_max]), steer.
INPUTS = {**{f"z_r{i}": (0.0, 0.01) for i in range(1, 5)},
          **{f"c_cmd{i}": (5000.0, 6000.0) for i in range(1, 5)},
          "delta_f": (0.0, 0.02)}
#: The environment a host gets: the system's directories, nothing of Python.
BARE = {"PATH": "/usr/bin:/bin"}

needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc is needed to build the C host")
pytestmark = pytest.mark.slow      # child processes: the C host, fmpy's command line, valgrind (docs/testing.md)


def bare_environment(**extra) -> dict:
    """Only PATH=/usr/bin:/bin (and a temporary directory), plus ``extra``."""
    env = dict(BARE, **({"TMPDIR": os.environ["TMPDIR"]} if "TMPDIR" in os.environ else {}))
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    """The C host, compiled with the FMI 2.0 headers fmpy ships."""
    if GCC is None:
        pytest.skip("gcc is needed to build the C host")
    headers = Path(fmpy.__file__).parent / "c-code"
    assert (headers / "fmi2FunctionTypes.h").is_file(), headers
    path = tmp_path_factory.mktemp("c_host") / "host"
    done = subprocess.run([GCC, "-std=c99", "-O2", "-Wall", "-Wextra", "-ffp-contract=off", f"-I{headers}",
                           "-o", str(path), str(HERE / "host.c"), "-ldl"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return path


@pytest.fixture(scope="module")
def plant(fmu_dir, tmp_path_factory):
    """VehiclePlant.fmu extracted, its model description and the host's arguments."""
    path = fmu_dir / "VehiclePlant.fmu"
    unzip = tmp_path_factory.mktemp("plant")
    with zipfile.ZipFile(path) as z:
        z.extractall(unzip)
    md = read_model_description(str(path))
    variables = {v.name: v for v in md.modelVariables}
    outputs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    inputs = ",".join(f"{variables[n].valueReference}:{o!r}:{a!r}" for n, (o, a) in INPUTS.items())
    arguments = [str(unzip.resolve()), md.coSimulation.modelIdentifier, md.guid, repr(STEP), str(N_STEPS),
                 inputs, ",".join(str(v.valueReference) for v in outputs),
                 *(f"{variables[n].valueReference}={value!r}" for n, value in PARAMETERS.items())]
    return path, md, outputs, arguments


#: fmpy's run of host.c's experiment, in a child: one JSON row of the Real outputs per step.
REFERENCE = r"""
import json, sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

path, unzip, spec = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
md = read_model_description(path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="reference")
fmu.instantiate()
h, n = spec["step"], spec["steps"]
fmu.setupExperiment(startTime=0.0, stopTime=n * h)
fmu.setReal(spec["parameters"], spec["values"])
fmu.enterInitializationMode()
fmu.exitInitializationMode()


def triangle(k, j):          # host.c's triangle(k, j), operation for operation
    phase = ((k + 37 * j) % 200) / 200.0
    return 4.0 * phase - 1.0 if phase < 0.5 else 3.0 - 4.0 * phase


for k in range(n):
    fmu.setReal(spec["inputs"], [o + a * triangle(k, j) for j, (o, a) in enumerate(spec["waves"])])
    fmu.doStep(k * h, h)
    print(json.dumps(fmu.getReal(spec["outputs"])))
fmu.terminate()
fmu.freeInstance()
"""


@pytest.fixture(scope="module")
def reference(plant):
    """The same run through fmpy, in a plain Python child process."""
    path, md, outputs, arguments = plant
    variables = {v.name: v for v in md.modelVariables}
    spec = {"step": STEP, "steps": N_STEPS,
            "parameters": [variables[n].valueReference for n in PARAMETERS], "values": list(PARAMETERS.values()),
            "inputs": [variables[n].valueReference for n in INPUTS], "waves": list(INPUTS.values()),
            "outputs": [v.valueReference for v in outputs]}
    done = subprocess.run([sys.executable, "-c", REFERENCE, str(path), arguments[0], json.dumps(spec)],
                          env=bare_environment(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = [json.loads(line) for line in done.stdout.splitlines()]
    assert len(rows) == N_STEPS
    return rows


def run_host(host, arguments, env, python_info=True):
    return subprocess.run([str(host), *(["--python-info"] if python_info else []), *arguments], env=env,
                          capture_output=True, text=True, timeout=300)


def rows_of(stdout: str):
    lines = stdout.strip().splitlines()
    return [[float(x) for x in line.split(",")] for line in lines[1:]]


def python_info(stderr: str) -> dict:
    return dict(line[len("# python: "):].split("=", 1) for line in stderr.splitlines()
                if line.startswith("# python: "))


READELF = shutil.which("readelf")


def test_every_fmu_ships_the_loader(fmu_dir, tmp_path):
    """binaries/linux64/<MODEL>.so is the loader, pythonfmu's binary is next to it."""
    for name in FMUS:
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            names = set(z.namelist())
            loader = z.read(f"binaries/linux64/{name}.so")
        assert f"binaries/linux64/{name}.pythonfmu.so" in names, sorted(n for n in names if "binaries" in n)
        # The loader needs no libpython: it looks the Python C API up at run time (dlsym),
        # and has no undefined Py* symbol of its own.
        assert b"finalizePythonInterpreter" in loader and b"libpython" in loader
        assert b"_Py_NoneStruct" not in loader
        if READELF:
            (tmp_path / name).write_bytes(loader)
            symbols = subprocess.run([READELF, "--dyn-syms", "-W", str(tmp_path / name)], capture_output=True,
                                     text=True, check=True).stdout
            undefined = [line.split()[-1] for line in symbols.splitlines() if " UND " in line]
            assert undefined and not [u for u in undefined if u.startswith(("Py", "_Py"))], undefined


#: A numpy.py that leaves a mark when it is executed, planted on the host's PYTHONPATH.
PLANTED_NUMPY = "open(__file__ + '.executed', 'w').close()\nraise ImportError('the planted numpy')\n"

ENVIRONMENTS = {
    # Nothing: the loader loads the build environment's libpython and points the
    # interpreter at the environment's python (its pyvenv.cfg, its site-packages).
    "bare": lambda planted: bare_environment(),
    # The loader's interpreter is isolated (like python -I): the host's PYTHONHOME,
    # PYTHONPATH and PYTHONIOENCODING change nothing. Before: a PYTHONHOME of the base
    # installation was used, a wrong one or PYTHONIOENCODING=bogus ended the host
    # (exit 1), PYTHONHOME=/usr gave NULL without a word, a numpy.py on PYTHONPATH ran.
    "pythonhome-pythonpath": lambda planted: bare_environment(
        PYTHONHOME=sys.base_prefix,
        PYTHONPATH=os.pathsep.join(dict.fromkeys((sysconfig.get_paths()["purelib"],
                                                  sysconfig.get_paths()["platlib"])))),
    "pythonhome-missing": lambda planted: bare_environment(PYTHONHOME="/nonexistent/python"),
    "pythonhome-usr": lambda planted: bare_environment(PYTHONHOME="/usr"),
    "pythonioencoding-bogus": lambda planted: bare_environment(PYTHONIOENCODING="bogus"),
    "planted-numpy": lambda planted: bare_environment(PYTHONPATH=str(planted)),
}


@needs_gcc
@pytest.mark.parametrize("setting", ENVIRONMENTS)
def test_c_host_steps_the_plant_like_fmpy_and_exits_cleanly(host, plant, reference, setting, tmp_path):
    (tmp_path / "numpy.py").write_text(PLANTED_NUMPY)
    env = ENVIRONMENTS[setting](tmp_path)
    for run in range(3 if setting == "bare" else 1):      # the old exit crash was every run
        done = subprocess.run([str(host), "--python-info", *plant[3]], env=env, cwd=tmp_path,
                              capture_output=True, text=True, timeout=300)   # numpy.py in the CWD too
        assert done.returncode == 0, (run, done.returncode, done.stderr[-3000:])
        info = python_info(done.stderr)
        # The embedded interpreter runs this environment's numpy (the reference's binary):
        assert info["numpy"] == numpy.__file__, info
        assert info["prefix"] == sys.prefix, info
        assert not (tmp_path / "numpy.py.executed").exists()
        rows = rows_of(done.stdout)
        assert len(rows) == N_STEPS
        assert [row[0] for row in rows] == [(k + 1) * STEP for k in range(N_STEPS)]
        assert [row[1:] for row in rows] == reference          # bit for bit (module docstring)


@needs_gcc
def test_a_failed_load_is_logged_with_what_is_missing(host, plant, tmp_path):
    """Without pythonfmu's binary next to the loader, fmi2Instantiate logs why and returns NULL."""
    unzip = tmp_path / "plant"
    shutil.copytree(plant[3][0], unzip)
    missing = unzip / "binaries" / "linux64" / "VehiclePlant.pythonfmu.so"
    missing.unlink()
    done = run_host(host, [str(unzip), *plant[3][1:]], bare_environment(), python_info=False)
    assert done.returncode == 4, (done.returncode, done.stderr[-3000:])
    assert "[fatal]" in done.stderr and str(missing) in done.stderr, done.stderr
    assert "fmi2Instantiate failed" in done.stderr, done.stderr


def fmpy_cli() -> list[str]:
    """fmpy's command line of this environment."""
    script = Path(sys.executable).parent / "fmpy"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "fmpy"]


#: Start values of each FMU's command-line run.
CLI_START = {"HinfController": ["--start-values", "design", "hinf_susp"]}


@pytest.mark.parametrize("name", FMUS)
def test_fmpy_command_line_runs_exit_cleanly(fmu_dir, name, tmp_path):
    """``fmpy simulate`` 5 times, with fmpy's own step choice (the DefaultExperiment's 1 ms
    doubled until the run takes at most 1000 steps: 2 ms): a complete 2 s run and exit
    status 0 every time (pythonfmu's binary aborted some of them after the run, and
    HinfController refused the 2 ms step, so fmpy stopped after t = 0 without a word)."""
    for run in range(5):
        out = tmp_path / f"run{run}.csv"
        done = subprocess.run([*fmpy_cli(), "simulate", str(fmu_dir / f"{name}.fmu"), *CLI_START.get(name, []),
                               "--stop-time", "2", "--output-file", str(out)],
                              env=bare_environment(), capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, (run, done.returncode, done.stderr[-3000:])
        lines = out.read_text().splitlines()
        assert len(lines) == 1 + 1001 and float(lines[-1].split(",")[0]) == pytest.approx(2.0), lines[-1]


#: A plain Python host: fmpy only, FMUs loaded, stepped and freed several times, from one
#: extraction each and from fresh ones; exits by falling off the end.
CYCLES = r"""
import shutil, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

fmu_dir, rounds = sys.argv[1], int(sys.argv[2])
names = ("VehiclePlant", "Road", "HinfController")
kept = {name: extract(f"{fmu_dir}/{name}.fmu") for name in names}
for r in range(rounds):
    for name in names:
        path = f"{fmu_dir}/{name}.fmu"
        md = read_model_description(path)
        fresh = r % 2 == 1
        unzip = extract(path) if fresh else kept[name]
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName=f"{name}{r}")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        for k in range(20):
            fmu.doStep(k * 1e-3, 1e-3)
        fmu.terminate()
        fmu.freeInstance()               # fmi2FreeInstance and dlclose
        if fresh:
            shutil.rmtree(unzip, ignore_errors=True)
for unzip in kept.values():
    shutil.rmtree(unzip, ignore_errors=True)
assert not any(m == "harness" or m.startswith("harness.") for m in sys.modules)
print("cycles done")
"""


def test_a_python_process_loads_and_frees_all_fmus_and_exits_cleanly(fmu_dir):
    for run in range(3):
        done = subprocess.run([sys.executable, "-c", CYCLES, str(fmu_dir), "4"], env=bare_environment(),
                              capture_output=True, text=True, timeout=600)
        assert done.returncode == 0 and "cycles done" in done.stdout, (run, done.returncode, done.stderr[-3000:])


VALGRIND = shutil.which("valgrind")


@pytest.mark.slow
@pytest.mark.skipif(VALGRIND is None, reason="valgrind detects the exit use-after-free deterministically")
def test_no_invalid_memory_access_in_the_fmu_at_exit(fmu_dir):
    """memcheck's errors whose stack runs through an FMU binary: none. With pythonfmu's
    binary: "Invalid read of size 4 at finalizePythonInterpreter ... free'd by
    __run_exit_handlers", in every run, whether or not glibc then aborts."""
    cli = fmpy_cli()
    cli = [sys.executable, *cli] if len(cli) == 1 else cli           # valgrind runs python itself
    done = subprocess.run([VALGRIND, "--error-limit=no", *cli, "simulate", str(fmu_dir / "VehiclePlant.fmu"),
                           "--stop-time", "0.01", "--output-interval", "1e-3"],
                          env=bare_environment(), capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    blocks = re.split(r"\n==\d+== \n", done.stderr)
    in_fmu = [b for b in blocks if re.search(r"==\d+== (Invalid|Conditional|Use of|Syscall|Mismatched)", b)
              and ("binaries/linux64/" in b or "finalizePythonInterpreter" in b)]
    assert not in_fmu, "\n\n".join(in_fmu)[-4000:]


@pytest.mark.slow
@pytest.mark.skipif(VALGRIND is None, reason="valgrind checks the exit of the interpreter the loader started")
def test_no_invalid_memory_access_in_the_fmu_at_exit_of_a_c_host(host, plant):
    """The C host: the loader starts Python in a thread of its own and finalizes it from its
    exit handler; memcheck's errors whose stack runs through an FMU binary: none."""
    done = subprocess.run([VALGRIND, "--error-limit=no", str(host), plant[3][0], *plant[3][1:4], "10",
                           *plant[3][5:]], env=bare_environment(), capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    blocks = re.split(r"\n==\d+== \n", done.stderr)
    in_fmu = [b for b in blocks if re.search(r"==\d+== (Invalid|Conditional|Use of|Syscall|Mismatched)", b)
              and ("binaries/linux64/" in b or "finalizePythonInterpreter" in b)]
    assert not in_fmu, "\n\n".join(in_fmu)[-4000:]
