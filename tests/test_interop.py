"""The system structure files (SSP, OSP) and the closed loop in other tools.

Each tool runs the paper's main scenario (antiphase class-C road, seed 1, 16.7 m/s,
design hinf_susp; 2 s) from the files build_fmu.py writes, in a child process (this
file run as a script, see `main`), so that a crash of the tool fails one test instead of
killing pytest; the child writes the outputs at t_1..t_N and, for every FMU, the
(t, h) of each of its fmi2DoStep calls. Every result is compared with the harness's
Jacobi run of the same scenario (the tools' coupling order, docs/interoperability.md):

- libcosim (libcosimpy) from OspSystemStructure.xml and from the SSP;
- fmpy's ``simulate_ssp`` from the SSP;
- the closed loop as one container FMU (``fmpy.container_fmu``), run with
  ``fmpy.simulate_fmu``.

Signals are compared relative to the largest value of the signals of the same unit
(a heave-type signal is round-off noise on the antiphase road, ~1e-25, and is judged
against the other signals of its unit, not against itself).
"""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DURATION = 2.0            # s: 2000 steps, enough for the H-infinity loop to show any mismatch
STEP = 1e-3
N = round(DURATION / STEP)
#: Tolerance of the tools that pass other time values than the harness (libcosim,
#: simulate_ssp), relative to the largest signal of the same unit; measured: 2e-13
#: (libcosim) and 6e-11 (simulate_ssp) after 2 s.
RTOL = 1e-9


# The child process: one tool, one run ----------------------------------------------

def _trace_do_step(trace: dict) -> None:
    """Record (t, h) of every fmi2DoStep of every pythonfmu slave loaded from now on.

    The slave scripts import ``pythonfmu`` from the host's modules when the host has
    imported it (docs/interoperability.md), so a hook on `Fmi2Slave` sees every slave
    class as its script defines it.
    """
    from pythonfmu import Fmi2Slave

    def hook(cls, **kwargs):
        step = cls.__dict__.get("do_step")
        if step is not None:
            times = trace.setdefault(cls.__name__, [])

            def do_step(self, current_time, step_size):
                times.append((current_time, step_size))
                return step(self, current_time, step_size)
            cls.do_step = do_step

    Fmi2Slave.__init_subclass__ = classmethod(hook)


def _drive_libcosim(path: str):
    """libcosimpy: the execution from the file, one step at a time, all Real outputs
    read from a last-value observer after each step."""
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    execution = (CosimExecution.from_ssp_file(path) if path.endswith(".ssp")
                 else CosimExecution.from_osp_config_file(path))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    outputs = {}
    for info in execution.slave_infos():
        outputs[info.index] = [(f"{info.name.decode()}.{v.name.decode()}", v.reference)
                               for v in execution.slave_variables(info.index)
                               if v.type == CosimVariableType.REAL.value
                               and v.causality == CosimVariableCausality.OUTPUT.value]
    names = [name for refs in outputs.values() for name, _ in refs]
    rows = []
    for _ in range(N):
        if not execution.step(1):
            raise RuntimeError(f"libcosim step failed: {execution.status()}")
        rows.append([x for index, refs in outputs.items()
                     for x in observer.last_real_values(index, [r for _, r in refs])])
    del observer, execution          # libcosim removes its FMU cache directory here
    return names, np.array(rows)


def _drive_simulate_ssp(path: str, align: bool):
    """fmpy's simulate_ssp with the SSD's parameter sets, String and Boolean values
    applied correctly (fmpy 0.3.32 refuses String and sets every Boolean true), and
    with ``align``: the initial outputs propagated after instantiation, as the harness
    does (simulate_ssp starts every connector at 0.0)."""
    from fmpy.ssp import simulation as ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    plain_set_value = ssp.set_value

    def set_value(component, name, value):
        variable = component.variables[name]
        if variable.type == "String":
            component.fmu.setString([variable.valueReference], [str(value)])
        elif variable.type == "Boolean":
            component.fmu.setBoolean([variable.valueReference], [str(value).strip() in ("true", "1")])
        else:
            plain_set_value(component, name, value)
    ssp.set_value = set_value

    plain_instantiate = ssp.instantiate_fmu
    ready = []

    def instantiate_fmu(component, *args, **kwargs):
        plain_instantiate(component, *args, **kwargs)
        ready.append(component)
        root = component.parent
        if align and len(ready) == len(ssp.find_components(root)):
            for c in ready:
                for connector in c.connectors:
                    if connector.kind == "output":
                        connector.value = ssp.get_value(c, connector.name)
            for start, end in ssp.get_connections(root):
                end.value = start.value
    ssp.instantiate_fmu = instantiate_fmu

    parameters = ParameterSet(name="SSD")
    for element in read_ssd(path).system.elements:
        for binding in element.parameterBindings:
            for p in binding.parameterValues[0].parameters:
                qualified = f"{element.name}.{p.name}"
                parameters.parameters.append(Parameter(name=qualified, type=p.type, value=p.value))
    result = ssp.simulate_ssp(path, stop_time=DURATION, step_size=STEP, parameter_set=parameters)
    names = [n for n in result.dtype.names if n != "time"]
    # Row k holds the values after the step from t_k: t_1..t_N are rows 0..N-1.
    return names, np.column_stack([result[n][:N] for n in names])


def _drive_container(path: str):
    """fmpy.simulate_fmu on the container FMU, as a user would run it. The container
    propagates its connections in initialization mode, where the project's FMUs already
    show the outputs of their parameters (docs/fmus.md), so nothing needs aligning."""
    from fmpy import read_model_description, simulate_fmu

    md = read_model_description(path)
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    result = simulate_fmu(path, stop_time=DURATION, output_interval=STEP, output=outputs)
    return outputs, np.column_stack([result[n][1:N + 1] for n in outputs])


def main(argv) -> int:
    """``python tests/test_interop.py TOOL OUT.npz ARGS...``"""
    tool, out, *args = argv
    from harness import pythonfmu_exit

    pythonfmu_exit.install()
    trace: dict = {}
    _trace_do_step(trace)
    if tool == "libcosim":
        names, values = _drive_libcosim(*args)
    elif tool == "simulate_ssp":
        names, values = _drive_simulate_ssp(args[0], args[1] == "align")
    elif tool == "container":
        names, values = _drive_container(args[0])
    else:
        raise SystemExit(f"unknown tool {tool}")
    np.savez(out, names=np.array(names), values=values,
             **{f"trace_{name}": np.array(steps) for name, steps in trace.items()})
    return 0


if __name__ == "__main__":
    sys.path[:0] = [str(ROOT), str(ROOT / "fmu_src")]
    sys.exit(main(sys.argv[1:]))


# The tests ---------------------------------------------------------------------------

import pytest  # noqa: E402
from fmpy import read_model_description  # noqa: E402

from harness import runner, structure  # noqa: E402
from harness.__main__ import main as cli  # noqa: E402
from harness.config import ConfigError  # noqa: E402
from harness.scenario import Scenario  # noqa: E402
from harness.system import load_system  # noqa: E402

FMU_NAMES = ("Road.fmu", "VehiclePlant.fmu", "HinfController.fmu")
SLAVES = ("Road", "VehiclePlant", "HinfController")


def _scenario(**overrides) -> Scenario:
    return Scenario.load(structure.MAIN_SCENARIO).with_overrides(
        {"duration": DURATION, "record.variables": "all", **overrides})


@pytest.fixture(scope="module")
def files(fmu_dir):
    """The structure files build_fmu.py wrote next to the FMUs."""
    ssp, osp = fmu_dir / structure.SSP_FILE, fmu_dir / structure.OSP_FILE
    assert ssp.is_file() and osp.is_file(), "build_fmu.build did not write the structure files"
    return {"ssp": ssp, "osp": osp}


@pytest.fixture(scope="module")
def jacobi(fmu_dir):
    """The harness's Jacobi run of the main scenario, 2 s, every input and output."""
    return runner.run(_scenario(), fmu_dir, scheme="jacobi")


@pytest.fixture(scope="module")
def variables(fmu_dir):
    """The closed loop's variables by qualified name."""
    system = load_system("closed_loop")
    return {f"{c.name}.{v.name}": v for c in system.components
            for v in read_model_description(str(fmu_dir / c.fmu)).modelVariables}


@pytest.fixture(scope="module")
def units(variables):
    return {name: v.unit for name, v in variables.items()}


@pytest.fixture(scope="module")
def outputs(variables):
    return [name for name, v in variables.items() if v.causality == "output" and v.type == "Real"]


def run_tool(tmp_path, tool, *args):
    """Run a tool in a child process; its outputs (rows t_1..t_N) and do_step trace."""
    out = tmp_path / f"{tool}.npz"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(ROOT), str(ROOT / "fmu_src"), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, __file__, tool, str(out), *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, f"{tool} child exited with {proc.returncode}:\n{proc.stderr[-3000:]}"
    data = np.load(out)
    values = {name: data["values"][:, i] for i, name in enumerate(data["names"])}
    trace = {name: data[f"trace_{name}"] for name in SLAVES}
    return values, trace


def differences(values: dict, harness, units) -> dict:
    """Per signal: max |tool - harness| over t_1..t_N, relative to the largest |value| of
    the harness's signals of the same unit."""
    names = [n for n in values if n in harness.names]
    scale = {}
    for n in names:
        scale[units[n]] = max(scale.get(units[n], 0.0), float(np.max(np.abs(harness[n][1:]))))
    return {n: float(np.max(np.abs(values[n] - harness[n][1:])) / scale[units[n]]) for n in names}


def assert_all_outputs(values, outputs):
    missing = sorted(set(outputs) - set(values))
    assert not missing, f"outputs the tool did not report: {missing}"


# The files ------------------------------------------------------------------------

def test_ssd_is_valid_ssp_1_0_and_carries_the_fmus(fmu_dir, files):
    with zipfile.ZipFile(files["ssp"]) as z:
        assert sorted(z.namelist()) == sorted([structure.SSD_FILE] + [f"resources/{n}" for n in FMU_NAMES])
        assert structure.validate_ssd(z.read(structure.SSD_FILE)) == []
        for name in FMU_NAMES:
            assert z.read(f"resources/{name}") == (fmu_dir / name).read_bytes()
    # The checker finds schema violations (here: a connector without a kind).
    with zipfile.ZipFile(files["ssp"]) as z:
        broken = z.read(structure.SSD_FILE).replace(b' kind="output"', b"", 1)
    assert any("kind" in p for p in structure.validate_ssd(broken))


@pytest.mark.parametrize("kind", ["ssp", "osp"])
def test_files_hold_the_system_and_the_scenario(files, kind):
    system = load_system("closed_loop")
    scenario = Scenario.load(structure.MAIN_SCENARIO)
    st = structure.read(files[kind])
    assert st.system.names == system.names
    assert [Path(c.fmu).name for c in st.system.components] == [c.fmu for c in system.components]
    assert st.system.connections == system.connections
    assert (st.start, st.stop, st.step) == (0.0, scenario.duration, scenario.step)
    assert st.parameters == scenario.parameters(system)
    # ... and read back, the scenario of the main run.
    back = Scenario.from_data(st.scenario_data(), str(files[kind]))
    for key in ("design", "speed", "duration", "step", "road", "plant", "controller"):
        assert getattr(back, key) == getattr(scenario, key), key


def test_the_harness_runs_from_either_file(fmu_dir, files, tmp_path):
    toml = runner.run(_scenario(), fmu_dir)
    for path in files.values():
        # Everything from the file: system, FMUs, parameter values, step.
        data = {"system": str(path), "duration": DURATION, "record": {"variables": "all"}}
        scenario = Scenario.from_data(data, "test")
        result = runner.run(scenario, tmp_path / "unused")
        assert result.names == toml.names
        np.testing.assert_array_equal(result.values, toml.values, err_msg=str(path))
    # The command line: the file's values, the other options on top.
    assert cli(["run", "--system", str(files["osp"]), "--duration", "1.5", "--design", "passive",
                "--out", str(tmp_path / "cli")]) == 0
    metrics = (tmp_path / "cli" / "metrics.json").read_text()
    assert '"design": "passive"' in metrics and '"road": "antiphase"' in metrics and '"steps": 1500' in metrics


def _edited_osp(files, tmp_path, old: str, new: str) -> Path:
    text = files["osp"].read_text()
    assert old in text
    path = tmp_path / structure.OSP_FILE
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize("old, new, key, allowed", [
    ('<Real value="2.8"/>', '<Real value="3.0"/>',
     "Simulator[@name='road']/InitialValues/InitialValue[@variable='wheelbase']", "2.8"),
    ('<Integer value="1"/>', '<Integer value="one"/>', "InitialValue[@variable='seed']", "an xs:int"),
    ('<InitialValue variable="use_suspension_model">',
     ('<InitialValue variable="delta_f"><Real value="0.0"/></InitialValue>'
      '<InitialValue variable="use_suspension_model">'),
     "Simulator[@name='plant']/InitialValues/InitialValue[@variable='delta_f']", "V, "),
    ("<BaseStepSize>0.001</BaseStepSize>", "<BaseStepSize>-1</BaseStepSize>", "BaseStepSize", "> 0"),
    ('<Simulator name="plant"', '<Simulator name="pl.ant"', "Simulator[@name='pl.ant']/@name", "identifier"),
])
def test_structure_file_errors_name_file_element_and_allowed(files, tmp_path, old, new, key, allowed):
    path = _edited_osp(files, tmp_path, old, new)
    with pytest.raises(ConfigError) as error:
        _scenario(system=str(path))
    message = str(error.value)
    assert message.startswith(str(path)) and key in message and allowed in error.value.allowed, message


def test_a_system_that_is_no_file_is_refused():
    with pytest.raises(ConfigError, match="system: no file 'missing.ssp'; allowed: a system of harness/sys"):
        _scenario(system="missing.ssp")


# The tools -------------------------------------------------------------------------

def _times(trace, expected_t, expected_h):
    for name in SLAVES:
        t, h = trace[name][:, 0], trace[name][:, 1]
        assert len(t) >= N, name
        np.testing.assert_array_equal(t[:N], expected_t, err_msg=name)
        np.testing.assert_array_equal(h[:N], expected_h, err_msg=name)


K = np.arange(N)


@pytest.mark.parametrize("kind", ["osp", "ssp"])
def test_libcosim(files, jacobi, units, outputs, tmp_path, kind):
    pytest.importorskip("libcosimpy", reason="libcosimpy (the test extra) has wheels for Linux x86-64 only")
    values, trace = run_tool(tmp_path, "libcosim", files[kind])
    assert_all_outputs(values, outputs)
    # libcosim's time is integer nanoseconds: it passes t_k = fl(k / 1000) (282 of the
    # 2000 differ from the harness's k * fl(0.001) in the last bit) and
    # h_k = fl(t_k+1) - fl(t_k), which is not fl(0.001) at 1992 of the 2000 steps (the
    # plant rediscretises whenever h changes: 1049 times).
    t = K / 1000
    _times(trace, t, (K + 1) / 1000 - t)
    assert np.sum(t != K * STEP) > 0 and np.sum((K + 1) / 1000 - t != STEP) > 0
    diff = differences(values, jacobi, units)
    assert max(diff.values()) <= RTOL, sorted(diff.items(), key=lambda x: -x[1])[:5]


def test_fmpy_simulate_ssp(files, jacobi, units, outputs, tmp_path):
    values, trace = run_tool(tmp_path, "simulate_ssp", files["ssp"], "align")
    assert_all_outputs(values, outputs)
    # simulate_ssp accumulates time (t_k+1 = t_k + h: 1988 of the 2000 differ from k h, by
    # up to 1.1e-13 s) and passes h exactly; it makes one step more than N because the
    # accumulated time stays below the stop time.
    t = np.cumsum(np.r_[0.0, np.full(N - 1, STEP)])
    _times(trace, t, np.full(N, STEP))
    assert len(trace["Road"]) == N + 1 and np.sum(t != K * STEP) > 0
    diff = differences(values, jacobi, units)
    assert max(diff.values()) <= RTOL, sorted(diff.items(), key=lambda x: -x[1])[:5]
    # Unaligned (every connector starts at 0.0): the plant's first step has c_cmd = 0,
    # so the damper coefficients differ from t_1 on.
    raw, _ = run_tool(tmp_path, "simulate_ssp", files["ssp"], "raw")
    assert raw["plant.c_1"][0] != jacobi["plant.c_1"][1]


def test_fmpy_container_fmu(fmu_dir, files, jacobi, outputs, tmp_path):
    st = structure.read(files["osp"])
    path = structure.write_container_fmu(tmp_path / structure.CONTAINER_FILE, st.system, st.parameters,
                                          fmu_dir, stop=DURATION)
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(path)) == []
    values, trace = run_tool(tmp_path, "container", path)
    assert_all_outputs(values, outputs)
    # The container passes fmpy's t_k = k * fl(0.001) and its own fixed step fl(0.001):
    # the same doubles as the harness, so the results are the same bit for bit.
    _times(trace, K * STEP, np.full(N, STEP))
    for name, x in values.items():
        np.testing.assert_array_equal(x, jacobi[name][1:], err_msg=name)
