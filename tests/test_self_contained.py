"""Every FMU self-contained (issue 17, item 4; docs/fmus.md, "Self-contained").

All pythonfmu FMUs of a process share one interpreter and one ``sys.modules``. Each FMU
therefore ships its code under names no other FMU has (build_fmu.isolate): the model
package as ``semiactive_<MODEL>_<h>``, pythonfmu as ``pythonfmu_<MODEL>_<h>``, the slave
script as ``<MODEL>_<h>``, h a hash of what the FMU ships. Before, each shipped only the
modules it imports under the one name ``semiactive``: in a Python without the project
the FMU instantiated second failed (``No module named 'semiactive.plant'``), and where the
project is installed in editable mode it ran the source tree's modules, not its own.

Checked here:

- the built FMUs: no shared name left, no import of one (AST), names that change with the
  content and only with it; the model package imports itself relatively;
- in a fresh virtual environment with only fmpy, numpy and scipy (the versions of this
  one, from the same pip cache; made once per module): the closed loop road -> plant ->
  controller through fmpy's FMU2Slave in each of the 6 orders of instantiation, equal to
  the harness's run (the same FMU code on the same doubles, the same numpy and scipy
  versions, in another process: to `RTOL_PROCESS`); the loop as fmpy's container
  FMU, equal to the harness's Jacobi run; the loop in a C host
  (tests/c_loop/loop_host.c) whose FMUs' loader starts that environment's Python;
- VehiclePlant FMUs built from two checkouts that differ in one constant (the default of
  ``f_cut``), side by side in one process in either order: each has its own constant and
  runs as it does alone, in the fresh environment and in this (editable) one;
- in this environment, after loading all the FMUs, no module of ``fmu_src/`` is imported.
"""
import importlib.metadata
import itertools
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import build_fmu
from harness import runner, structure
from harness.definition.scenario import Scenario
from harness.definition.systems import load_system

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ROOT / "fmu_src"
DURATION, STEP = 2.0, 1e-3
N = round(DURATION / STEP)
COMPONENTS = ("road", "plant", "controller")
#: The constant the second checkout changes: the default of the damper lag's cut-off.
F_CUT, F_CUT_OTHER = "f_cut: float = _param(10.0,", "f_cut: float = _param(12.5,"
#: A run in another process against the harness's in this one, relative to the largest
#: value of the harness's signals of the same unit (as tests/test_interop.py's
#: RTOL_PROCESS; a signal zero by symmetry, the antiphase road's heave a_z, is 1e-12 of
#: noise): the same FMU code on the same doubles, but OpenBLAS may split a product across
#: threads and sum it in another order when the processes' threading differs (a fresh
#: clone's full suite: 4e-15 m/s2 on a_z1 and a_z after 2 s, 1.5e-14 of the largest
#: acceleration). Bit for bit is asked only within one process.
RTOL_PROCESS = 1e-12


def assert_same_run(values: dict, reference, units: dict):
    """Each signal of ``values`` (name -> array) equals ``reference[name]`` to `RTOL_PROCESS`
    of the largest |value| of the reference's signals of its unit (``units``: name -> unit)."""
    scale = {}
    for name in values:
        scale[units[name]] = max(scale.get(units[name], 0.0), float(np.max(np.abs(reference[name]))))
    for name, x in values.items():
        np.testing.assert_allclose(x, reference[name], rtol=0, atol=RTOL_PROCESS * scale[units[name]], err_msg=name)


def _scenario(**overrides) -> Scenario:
    return Scenario.load(structure.MAIN_SCENARIO).with_overrides(
        {"duration": DURATION, "record.variables": "all", **overrides})


def _child_env() -> dict:
    """This process's environment without PYTHONPATH (nothing of the checkout on the path)."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")}


def run_child(python, script: str, *args, cwd) -> dict:
    """``python -c script args`` in ``cwd`` (outside the checkout); its last stdout line as JSON."""
    done = subprocess.run([str(python), "-c", script, *map(str, args)], cwd=cwd, env=_child_env(),
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"exit {done.returncode}:\n{done.stdout[-2000:]}\n{done.stderr[-4000:]}"
    return json.loads(done.stdout.splitlines()[-1])


# The built FMUs ----------------------------------------------------------------------

def _resources(path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as z:
        return {n[len("resources/"):]: z.read(n) for n in z.namelist() if n.startswith("resources/")}


@pytest.mark.parametrize("name", tuple(build_fmu.FMUS))
def test_each_fmu_ships_its_code_under_names_of_its_own(fmu_dir, name):
    files = _resources(fmu_dir / f"{name}.fmu")
    script = files["slavemodule.txt"].decode()
    h = script.removeprefix(f"{name}_")
    assert len(h) == build_fmu.HASH_DIGITS and f"{script}.py" in files, sorted(files)
    tops = {f.split("/")[0] for f in files}
    assert tops >= {f"semiactive_{name}_{h}", f"pythonfmu_{name}_{h}"}, tops
    assert not tops & {"semiactive", "pythonfmu", f"{name}.py"}, tops
    for file, data in files.items():
        if file.endswith(".py"):
            imported = build_fmu._imports_of(data, {"semiactive", "pythonfmu", name}, file)
            assert imported == [], (file, imported)


def test_the_model_package_imports_itself_relatively():
    """Only relative imports inside ``semiactive``: the FMU's renamed copy needs no rewrite
    of them, and no module of it can reach the source tree's package by name."""
    found = [f"{path.relative_to(SOURCES)}: {line}" for path in sorted((SOURCES / "semiactive").rglob("*.py"))
             for line in build_fmu._imports_of(path.read_bytes(), {"semiactive"}, str(path))]
    assert found == []


def test_the_names_follow_the_content(fmu_dir, tmp_path):
    """The same sources give the same names (two builds of one version share them, and
    run the same code); another design file, another name."""
    again = build_fmu.build(tmp_path / "again", ("Road",))[0]
    assert _resources(again)["slavemodule.txt"] == _resources(fmu_dir / "Road.fmu")["slavemodule.txt"]
    designs = tmp_path / "controllers"
    designs.mkdir()
    shutil.copyfile(build_fmu.DESIGNS_DIR / "hinf_susp.npz", designs / "hinf_susp.npz")
    one = build_fmu.build_fmu(SOURCES / "HinfController.py", tmp_path / "one" / "HinfController.fmu", [designs],
                              build_fmu.OPTIONS["HinfController"])
    assert _resources(one)["slavemodule.txt"] != _resources(fmu_dir / "HinfController.fmu")["slavemodule.txt"]


def test_an_import_that_binds_the_shared_name_is_refused():
    with pytest.raises(RuntimeError, match=r"x.py:2: 'import semiactive.plant' binds the name semiactive"):
        build_fmu._rewrite_imports(b"import math\nimport semiactive.plant\n", {"semiactive": "s_1"}, "x.py")
    text = (b"from semiactive.fmi import (Variable,\n    VariableTable)  # kept\n"
            b"import semiactive.plant as plant, math\nfrom .x import semiactive\n")
    assert build_fmu._rewrite_imports(text, {"semiactive": "s_1"}, "y.py") == (
        b"from s_1.fmi import (Variable,\n    VariableTable)  # kept\n"
        b"import s_1.plant as plant, math\nfrom .x import semiactive\n")


# A fresh virtual environment ------------------------------------------------------------

@pytest.fixture(scope="module")
def clean_python(tmp_path_factory) -> Path:
    """The python of a fresh virtual environment outside the checkout with only fmpy,
    numpy and scipy, at this environment's versions (pip's cache makes it ~1 min)."""
    venv = tmp_path_factory.mktemp("clean") / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True, timeout=300)
    python = venv / "bin" / "python"
    pins = [f"{name}=={importlib.metadata.version(name)}" for name in ("fmpy", "numpy", "scipy")]
    done = subprocess.run([str(python), "-m", "pip", "install", "--quiet", *pins], env=_child_env(),
                          capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    present = run_child(python, "import importlib.util as u, json; print(json.dumps([n for n in "
                        "('semiactive', 'harness', 'pythonfmu', 'build_fmu') if u.find_spec(n)]))", cwd=venv)
    assert present == [], f"the clean environment can import {present}"
    return python


@pytest.fixture(scope="module")
def harness_run(fmu_dir):
    """The harness's run of the paper's main scenario (Gauss-Seidel), 2 s, every variable."""
    return runner.run(_scenario(), fmu_dir)


@pytest.fixture(scope="module")
def real_outputs(fmu_dir) -> dict[str, str]:
    """The closed loop's Real outputs, qualified, sorted: name -> unit."""
    from fmpy import read_model_description

    return dict(sorted((f"{c.name}.{v.name}", v.unit or "") for c in load_system("closed_loop").components
                       for v in read_model_description(str(c.path(fmu_dir))).modelVariables
                       if v.causality == "output" and v.type == "Real"))


@pytest.fixture(scope="module")
def loop_spec(fmu_dir, tmp_path_factory) -> Path:
    """The closed loop as the harness runs it: FMUs, start values, connections, step."""
    system = load_system("closed_loop")
    spec = {"fmus": {c.name: str(c.path(fmu_dir)) for c in system.components},
            "coupling": list(system.names), "step": STEP, "steps": N,
            "start": runner.start_values(_scenario(), fmu_dir),
            "connections": [[*c.source.split("."), *c.destination.split(".")] for c in system.connections]}
    assert spec["coupling"] == list(COMPONENTS)
    path = tmp_path_factory.mktemp("loop") / "spec.json"
    path.write_text(json.dumps(spec))
    return path


#: The child: the closed loop through fmpy's FMU2Slave, the FMUs instantiated in a given
#: order, coupled Gauss-Seidel as harness/engine/master.py does (after initialization the
#: connections propagated once in coupling order, a connection not yet read giving 0.0;
#: then per step and component in coupling order: inputs set, fmi2DoStep(k h, h), every
#: Real output read). Writes every Real output at t_0..t_N to an .npz file.
LOOP = r"""
import json, sys
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

spec, order, out = json.load(open(sys.argv[1])), sys.argv[2].split(","), sys.argv[3]
h, n, coupling = spec["step"], spec["steps"], spec["coupling"]
fmus, variables, outputs = {}, {}, {}
for name in order:
    md = read_model_description(spec["fmus"][name])
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(spec["fmus"][name]),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0, stopTime=n * h)
    variables[name] = {v.name: v for v in md.modelVariables}
    outputs[name] = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    for var, value in spec["start"].get(name, {}).items():
        v = variables[name][var]
        set_ = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
                "String": fmu.setString}[v.type]
        set_([v.valueReference], [value])
    fmus[name] = fmu
for name in order:
    fmus[name].enterInitializationMode()
for name in order:
    fmus[name].exitInitializationMode()
bus = {}
feeds = {name: [(f"{sc}.{sv}", variables[name][dv].valueReference)
                for sc, sv, dc, dv in spec["connections"] if dc == name] for name in coupling}
columns = [f"{name}.{v.name}" for name in coupling for v in outputs[name]]


def set_inputs(name):
    if feeds[name]:
        fmus[name].setReal([vr for _, vr in feeds[name]], [bus.get(source, 0.0) for source, _ in feeds[name]])


def get_outputs(name):
    values = fmus[name].getReal([v.valueReference for v in outputs[name]])
    bus.update((f"{name}.{v.name}", x) for v, x in zip(outputs[name], values))


for name in coupling:
    set_inputs(name)
    get_outputs(name)
rows = [[bus[c] for c in columns]]
for k in range(n):
    for name in coupling:
        set_inputs(name)
        fmus[name].doStep(k * h, h)
        get_outputs(name)
    rows.append([bus[c] for c in columns])
for name in order:
    fmus[name].terminate()
    fmus[name].freeInstance()
np.savez(out, names=np.array(columns), values=np.array(rows))
print(json.dumps({"columns": len(columns), "rows": len(rows)}))
"""


def _columns(path) -> dict[str, np.ndarray]:
    data = np.load(path)
    return {str(name): data["values"][:, i] for i, name in enumerate(data["names"])}


@pytest.mark.slow
@pytest.mark.parametrize("order", [",".join(p) for p in itertools.permutations(COMPONENTS)])
def test_the_closed_loop_runs_in_a_clean_python_in_every_order(clean_python, loop_spec, harness_run, real_outputs,
                                                               order, tmp_path):
    out = tmp_path / "loop.npz"
    run_child(clean_python, LOOP, loop_spec, order, out, cwd=tmp_path)
    values = _columns(out)
    assert sorted(values) == list(real_outputs) and all(len(x) == N + 1 for x in values.values())
    # The same FMU code on the same input doubles, numpy and scipy of the same versions
    # (wheels from the same cache), in another process: to RTOL_PROCESS.
    assert_same_run(values, harness_run, real_outputs)


#: The child: fmpy.simulate_fmu on the container FMU of the loop (tests/test_interop.py's
#: `_drive_container`), every output at t_1..t_N.
CONTAINER = r"""
import json, sys
import numpy as np
from fmpy import read_model_description, simulate_fmu

path, duration, step, out = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
md = read_model_description(path)
outputs = [v.name for v in md.modelVariables if v.causality == "output"]
n = round(duration / step)
result = simulate_fmu(path, stop_time=duration, output_interval=step, output=outputs)
np.savez(out, names=np.array(outputs), values=np.column_stack([result[o][1:n + 1] for o in outputs]))
print(json.dumps({"outputs": len(outputs)}))
"""


@pytest.mark.slow
def test_the_container_fmu_of_the_loop_runs_in_a_clean_python(clean_python, fmu_dir, real_outputs, tmp_path):
    st = structure.read(fmu_dir / structure.OSP_FILE)
    path = structure.write_container_fmu(tmp_path / structure.CONTAINER_FILE, st.system, st.parameters,
                                         fmu_dir, stop=DURATION)
    out = tmp_path / "container.npz"
    run_child(clean_python, CONTAINER, path, DURATION, STEP, out, cwd=tmp_path)
    values = _columns(out)
    jacobi = runner.run(_scenario(), fmu_dir, scheme="jacobi")
    assert sorted(values) == list(real_outputs)
    # The container steps the FMUs from fmpy's C code with the harness's doubles (t_k =
    # k * fl(0.001), h = fl(0.001)), in another process: to RTOL_PROCESS.
    assert_same_run(values, {name: jacobi[name][1:] for name in values}, real_outputs)


# Two checkouts side by side -------------------------------------------------------------

@pytest.fixture(scope="module")
def two_plants(fmu_dir, tmp_path_factory) -> tuple[Path, Path]:
    """VehiclePlant.fmu of this checkout, and of a copy whose ``f_cut`` default is 12.5 Hz,
    built there by its own build_fmu.py."""
    other = tmp_path_factory.mktemp("checkout")
    shutil.copy2(ROOT / "build_fmu.py", other)
    shutil.copytree(SOURCES, other / "fmu_src", ignore=shutil.ignore_patterns("__pycache__"))
    parameters = other / "fmu_src" / "semiactive" / "parameters.py"
    text = parameters.read_text()
    assert text.count(F_CUT) == 1
    parameters.write_text(text.replace(F_CUT, F_CUT_OTHER))
    done = subprocess.run([sys.executable, str(other / "build_fmu.py"), "--out", str(other / "fmus"), "VehiclePlant"],
                          cwd=other, env=_child_env(), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return fmu_dir / "VehiclePlant.fmu", other / "fmus" / "VehiclePlant.fmu"


#: The child: the given plant FMUs instantiated in that order, initialized, then stepped
#: in turn with the same road and commands; prints each one's f_cut and a_z1.
SIDE = r"""
import json, math, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

paths = sys.argv[1:]
fmus, report = [], []
for i, path in enumerate(paths):
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=f"fmu{i}")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmus.append((fmu, vr))
    report.append({"f_cut": fmu.getReal([vr["f_cut"]])[0], "a_z1": []})
for k in range(200):
    for (fmu, vr), r in zip(fmus, report):
        fmu.setReal([vr[f"z_r{j}"] for j in range(1, 5)], [0.01 * math.sin(0.05 * k)] * 4)
        fmu.setReal([vr[f"c_cmd{j}"] for j in range(1, 5)], [3000.0 + 2000.0 * math.sin(0.3 * k)] * 4)
        fmu.doStep(k * 1e-3, 1e-3)
        r["a_z1"].append(fmu.getReal([vr["a_z1"]])[0])
for fmu, _ in fmus:
    fmu.terminate()
    fmu.freeInstance()
print(json.dumps({"fmus": report}))
"""


def _side_by_side(python, plants, cwd):
    return run_child(python, SIDE, *plants, cwd=cwd)


def _assert_each_its_own(python, two_plants, tmp_path):
    mine, other = two_plants
    alone = [_side_by_side(python, [p], tmp_path)["fmus"][0] for p in (mine, other)]
    assert [a["f_cut"] for a in alone] == [10.0, 12.5]
    assert alone[0]["a_z1"] != alone[1]["a_z1"]                 # the constant reaches the outputs
    for plants, expected in (([mine, other], alone), ([other, mine], alone[::-1])):
        # Each as it runs alone: bit for bit, the same code on the same doubles in child
        # processes of one environment.
        assert _side_by_side(python, plants, tmp_path) == {"fmus": expected}


@pytest.mark.slow
def test_fmus_of_two_checkouts_run_side_by_side_in_a_clean_python(clean_python, two_plants, tmp_path):
    _assert_each_its_own(clean_python, two_plants, tmp_path)


@pytest.mark.slow
def test_fmus_of_two_checkouts_run_side_by_side_where_the_project_is_installed(two_plants, tmp_path):
    _assert_each_its_own(sys.executable, two_plants, tmp_path)


def test_the_reference_is_built_from_the_start_values_of_the_fmus_it_runs_against(fmu_dir, two_plants, tmp_path):
    """The other checkout's plant FMU (its f_cut default 12.5 Hz) with this one's road and
    controller: the reference takes that FMU's defaults, not the harness's, and equals
    the co-simulation bit for bit (one process, the same code on the same doubles)."""
    folder = tmp_path / "fmus"
    folder.mkdir()
    for name in ("Road.fmu", "HinfController.fmu"):
        os.symlink(fmu_dir / name, folder / name)
    shutil.copy2(two_plants[1], folder / "VehiclePlant.fmu")
    scenario = _scenario(duration=1.5)
    assert runner.fmu_start_values(scenario, folder)["plant"]["f_cut"] == 12.5
    cosim, ref = runner.run(scenario, folder), runner.reference(scenario, folder)
    shared = [name for name in ref.names if name in cosim.names]        # all but the tire deflections z_t
    assert len(shared) == len(ref.names) - 4 and [n for n in shared if not np.array_equal(cosim[n], ref[n])] == []


#: The child: each FMU given instantiated, initialized and stepped (start values, no
#: inputs), all kept alive; prints the imported modules whose files lie in the checkout
#: given, and those under the names the FMUs used to share.
MODULES = r"""
import json, sys
from pathlib import Path
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

checkout, paths = Path(sys.argv[1]).resolve(), sys.argv[2:]
fmus = []
for i, path in enumerate(paths):
    md = read_model_description(path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=f"fmu{i}")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for k in range(10):
        fmu.doStep(k * 1e-3, 1e-3)
    fmus.append(fmu)
inside = sorted(name for name, m in list(sys.modules.items())
                if getattr(m, "__file__", None) and Path(m.__file__).resolve().is_relative_to(checkout))
shared = sorted(n for n in sys.modules if n.split(".")[0] in ("semiactive", "pythonfmu"))
for fmu in fmus:
    fmu.terminate()
    fmu.freeInstance()
print(json.dumps({"inside": inside, "shared": shared}))
"""


def test_no_module_of_the_source_tree_runs_in_the_fmus(fmu_dir, two_plants, tmp_path):
    """Here ``semiactive`` can be imported from fmu_src/ (the editable install): with all
    three FMUs and the other checkout's plant loaded, no module of this checkout is
    imported, nor any under the names the FMUs used to share."""
    paths = [fmu_dir / f"{name}.fmu" for name in build_fmu.FMUS] + [two_plants[1]]
    out = run_child(sys.executable, MODULES, SOURCES, *paths, cwd=tmp_path)
    assert out == {"inside": [], "shared": []}, out


# The loop in a C host ---------------------------------------------------------------------

C_LOOP = Path(__file__).resolve().parent / "c_loop" / "loop_host.c"


@pytest.fixture(scope="module")
def loop_host(tmp_path_factory) -> Path:
    """tests/c_loop/loop_host.c compiled with the FMI 2.0 headers fmpy ships."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is needed to build the C host")
    import fmpy
    path = tmp_path_factory.mktemp("loop_host") / "loop_host"
    done = subprocess.run([gcc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off",
                           f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(path), str(C_LOOP), "-ldl"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return path


def _c_spec(fmu_dir: Path, unzip: Path) -> tuple[str, list[str]]:
    """loop_host's spec of the harness's closed loop with the FMUs of ``fmu_dir``
    (extracted to ``unzip``); and the qualified names of its output columns."""
    from fmpy import read_model_description

    system = load_system("closed_loop")
    start = runner.start_values(_scenario(), fmu_dir)
    lines, values, columns, index, variables = [], [], [], {}, {}
    for i, c in enumerate(system.components):
        path = c.path(fmu_dir)
        with zipfile.ZipFile(path) as z:
            z.extractall(unzip / c.name)
        md = read_model_description(str(path))
        index[c.name], variables[c.name] = i, {v.name: v for v in md.modelVariables}
        lines.append(f"fmu {unzip / c.name} {md.coSimulation.modelIdentifier} {md.guid} {c.name}")
        for name, value in start.get(c.name, {}).items():
            v = variables[c.name][name]
            text = {"Boolean": lambda x: str(int(bool(x))), "Real": repr}.get(v.type, str)(value)
            values.append(f"{v.type.lower()} {i} {v.valueReference} {text}")
    for c in system.components:
        for v in variables[c.name].values():
            if v.causality == "output" and v.type == "Real":
                lines.append(f"output {index[c.name]} {v.valueReference}")
                columns.append(f"{c.name}.{v.name}")
    for con in system.connections:
        (s, sv), (d, dv) = con.source.split("."), con.destination.split(".")
        lines.append(f"connect {index[s]} {variables[s][sv].valueReference} {index[d]} "
                     f"{variables[d][dv].valueReference}")
    return "\n".join(lines + values + [f"run {STEP!r} {N}"]) + "\n", columns


@pytest.mark.slow
def test_the_closed_loop_runs_in_a_c_host_with_a_clean_python(clean_python, loop_host, fmu_dir, harness_run,
                                                              real_outputs, tmp_path):
    """The FMUs' loader pointed at the clean environment's python (build_fmu.install_loader's
    ``python``): a C host has no interpreter of its own, and the loader starts that one,
    which cannot import the project. Nothing of Python in the host's environment."""
    fmus = tmp_path / "fmus"
    fmus.mkdir()
    for name in build_fmu.FMUS:
        shutil.copyfile(fmu_dir / f"{name}.fmu", fmus / f"{name}.fmu")
        assert build_fmu.install_loader(fmus / f"{name}.fmu", python=str(clean_python))
    text, columns = _c_spec(fmus, tmp_path / "unzip")
    (tmp_path / "spec.txt").write_text(text)
    # Only the system's PATH; the BLAS threading of this process, for the same arithmetic.
    env = {"PATH": "/usr/bin:/bin", **{k: v for k, v in os.environ.items() if k.startswith(("OPENBLAS", "OMP_"))}}
    done = subprocess.run([str(loop_host), str(tmp_path / "spec.txt")], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, (done.returncode, done.stderr[-4000:])
    rows = np.array([[float(x) for x in line.split(",")] for line in done.stdout.splitlines()])
    assert rows.shape == (N + 1, 1 + len(columns))
    np.testing.assert_array_equal(rows[:, 0], np.arange(N + 1) * STEP)
    # The FMUs' code on the same doubles (17 digits round-trip), numpy and scipy of the
    # same versions, in another process: to RTOL_PROCESS.
    assert_same_run({name: rows[:, j] for j, name in enumerate(columns, 1)}, harness_run, real_outputs)
