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
  ``fmpy.simulate_fmu``;
- and per paper scenario, from its own archive: libcosim, and Ecos (ecospy, and its
  ``ecos simulate`` command line) with the archive's parameter set named, as Ecos needs.

The readers' refusals of untrusted files (sources outside the archive or directory,
zip bombs, oversized XML) are tested on crafted copies of the built files.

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
#: Tolerance of a tool that passes the harness's times (fmpy's container) but runs in the
#: child, with OPENBLAS_NUM_THREADS=1 where this process has the default: OpenBLAS may split
#: a product across threads and sum it in another order, so the last bits differ and the
#: loop carries them on; measured: 1.6e-14 (c_cmd4, 1 vs 2 threads) after 2 s. Bit for bit is asked
#: only of the same code in the same process (tests/test_harness.py).
RTOL_PROCESS = 1e-12


# The child process: one tool, one run ----------------------------------------------

def _trace_do_step(trace: dict) -> None:
    """Record (t, h) of every fmi2DoStep of every pythonfmu slave instantiated from now on.

    Each project FMU ships pythonfmu under a name of its own (``pythonfmu_<MODEL>_<h>``,
    build_fmu.isolate), imported when the FMU is first instantiated: an import hook gives
    every such copy's `Fmi2Slave.__init__` (and the host's pythonfmu's, if imported) a
    wrapper that sees every slave instance. It wraps the instance's class's ``do_step`` at
    its first instance: by then a class decorator (``semiactive.fmi.slave``) has given it,
    if the class body did not.
    """
    import importlib.abc
    import importlib.machinery
    import re

    def hook(slave_class):
        plain_init = slave_class.__init__

        def init(self, **kwargs):
            plain_init(self, **kwargs)
            cls = type(self)
            if "_traced_do_step" not in cls.__dict__:
                step, times = cls.do_step, trace.setdefault(cls.__name__, [])

                def do_step(self, current_time, step_size):
                    times.append((current_time, step_size))
                    return step(self, current_time, step_size)
                cls.do_step, cls._traced_do_step = do_step, True

        slave_class.__init__ = init

    class Hook(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if not re.fullmatch(r"pythonfmu(_\w+)?\.fmi2slave", name):
                return None
            spec = importlib.machinery.PathFinder.find_spec(name, path)
            if spec is not None:
                run = spec.loader.exec_module            # a loader of this file alone

                def exec_module(module):
                    run(module)
                    hook(module.Fmi2Slave)
                spec.loader.exec_module = exec_module
            return spec

    if "pythonfmu.fmi2slave" in sys.modules:
        hook(sys.modules["pythonfmu.fmi2slave"].Fmi2Slave)
    sys.meta_path.insert(0, Hook())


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


def _drive_ecos(path: str, parameter_set: str):
    """Ecos (ecospy) from the SSP, its parameter set named as ``ecos simulate
    --parameterSet`` names it ("-": none), one step at a time, every Real output read
    after each step (Ecos names variables ``component::variable``)."""
    from ecospy import EcosLib, EcosSimulation
    from lxml import etree

    from harness.structure import NS, SSD_FILE

    EcosLib.set_log_level("warn")
    with zipfile.ZipFile(path) as z:
        ssd = etree.fromstring(z.read(SSD_FILE))
    names = [f"{c.get('name')}.{k.get('name')}" for c in ssd.iterfind(".//ssd:Component", NS)
             for k in c.iterfind("ssd:Connectors/ssd:Connector[@kind='output']", NS)
             if k.find("ssc:Real", NS) is not None]
    ids = [name.replace(".", "::", 1) for name in names]
    sim = EcosSimulation(step_size=STEP, ssp_path=path)
    if not sim.init(parameter_set=None if parameter_set == "-" else parameter_set):
        raise RuntimeError(f"Ecos init failed: {EcosLib.get_last_error()}")
    rows = []
    for _ in range(N):
        sim.step()
        rows.append([sim.get_real(i) for i in ids])
    sim.terminate()
    sim.free()
    return names, np.array(rows)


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
    trace: dict = {}
    _trace_do_step(trace)
    if tool == "libcosim":
        names, values = _drive_libcosim(*args)
    elif tool == "simulate_ssp":
        names, values = _drive_simulate_ssp(args[0], args[1] == "align")
    elif tool == "container":
        names, values = _drive_container(args[0])
    elif tool == "ecos":
        names, values = _drive_ecos(*args)
    else:
        raise SystemExit(f"unknown tool {tool}")
    np.savez(out, names=np.array(names), values=values,
             **{f"trace_{name}": np.array(steps) for name, steps in trace.items()})
    return 0


if __name__ == "__main__":
    sys.path[:0] = [str(ROOT), str(ROOT / "fmu_src")]
    sys.exit(main(sys.argv[1:]))


# The tests ---------------------------------------------------------------------------

import tempfile  # noqa: E402

import pytest  # noqa: E402
from fmpy import read_model_description  # noqa: E402

from harness import runner, structure  # noqa: E402
from harness.__main__ import main as cli  # noqa: E402
from harness.check import check_structure  # noqa: E402
from harness.definition.config import ConfigError  # noqa: E402
from harness.definition.scenario import Scenario  # noqa: E402
from harness.definition.systems import load_system  # noqa: E402

FMU_NAMES = ("Road.fmu", "VehiclePlant.fmu", "HinfController.fmu")
SLAVES = ("Road", "VehiclePlant", "HinfController")


STEMS = tuple(p.stem for p in structure.PAPER_SCENARIOS)


def _scenario(path=structure.MAIN_SCENARIO, **overrides) -> Scenario:
    return Scenario.load(path, structure.scenario_file).with_overrides(
        {"duration": DURATION, "record.variables": "all", **overrides})


@pytest.fixture(scope="module")
def archives(fmu_dir):
    """The SSP archive build_fmu.py wrote for each paper scenario, by scenario name."""
    paths = {stem: fmu_dir / structure.ssp_file(stem) for stem in STEMS}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    assert not missing, f"build_fmu.build did not write {missing}"
    return paths


@pytest.fixture(scope="module")
def jacobi_of(fmu_dir):
    """The harness's Jacobi run of a paper scenario (by name), 2 s, every variable; cached."""
    runs = {}

    def run(stem):
        if stem not in runs:
            runs[stem] = runner.run(_scenario(ROOT / "scenarios" / f"{stem}.toml"), fmu_dir, scheme="jacobi")
        return runs[stem]
    return run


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
    back = Scenario.from_data(st.as_scenario_data(), str(files[kind]))
    for key in ("design", "speed", "duration", "step", "road", "plant", "controller"):
        assert getattr(back, key) == getattr(scenario, key), key


@pytest.mark.slow
def test_the_harness_runs_from_either_file(fmu_dir, files, tmp_path):
    toml = runner.run(_scenario(), fmu_dir)
    for path in files.values():
        # Everything from the file: system, FMUs, parameter values, step.
        data = {"system": str(path), "duration": DURATION, "record": {"variables": "all"}}
        scenario = Scenario.from_data(data, "test", structure.scenario_file)
        result = runner.run(scenario, tmp_path / "unused")
        assert result.names == toml.names
        np.testing.assert_array_equal(result.values, toml.values, err_msg=str(path))
    # The command line: the file's values, the other options on top.
    assert cli(["run", "--system", str(files["osp"]), "--duration", "1.5", "--design", "passive",
                "--out", str(tmp_path / "cli")]) == 0
    metrics = (tmp_path / "cli" / "metrics.json").read_text()
    assert '"design": "passive"' in metrics and '"road": "antiphase"' in metrics and '"steps": 1500' in metrics


@pytest.mark.parametrize("kind", ["ssp", "osp"])
def test_a_run_reads_its_system_structure_file_once(files, tmp_path, monkeypatch, kind):
    """`harness run --system FILE --set ...`: the file is read where the scenario is made
    and handed down; neither the overrides, the run nor its recorded scenario read it again."""
    from harness.structure import files as structure_files

    reads = []
    name = f"read_{kind}"
    real = getattr(structure_files, name)
    monkeypatch.setattr(structure_files, name, lambda path: reads.append(path) or real(path))
    assert cli(["run", "--system", str(files[kind]), "--duration", "1.5", "--set", "plant.K_f=30000",
                "--out", str(tmp_path / "run")]) == 0
    assert reads == [files[kind]]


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
    with pytest.raises(ConfigError, match="system: no file 'missing.ssp'; allowed: a system of harness/definition/sys"):
        _scenario(system="missing.ssp")


# Parameter sets: one archive per scenario ------------------------------------------

@pytest.mark.parametrize("stem", STEMS)
def test_each_scenario_has_an_archive_whose_parameter_set_is_named_after_it(archives, stem):
    from lxml import etree

    with zipfile.ZipFile(archives[stem]) as z:
        root = etree.fromstring(z.read(structure.SSD_FILE))
    components = root.findall(".//ssd:Component", structure.NS)
    sets = [c.findall("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet",
                      structure.NS) for c in components]
    # One binding, one set per component, all named after the scenario.
    assert [[s.get("name") for s in per] for per in sets] == [[stem]] * len(components)
    # The name is where a user of a tool that needs it looks: both descriptions.
    for el in (root, root.find("ssd:System", structure.NS)):
        assert f"Parameter set: {stem}." in el.get("description")
        assert f"--parameterSet {stem}" in el.get("description")
    # Read back: the set's name and the scenario's values.
    st = structure.read(archives[stem])
    assert st.parameter_set == stem
    scenario = Scenario.load(ROOT / "scenarios" / f"{stem}.toml")
    back = Scenario.from_data(st.as_scenario_data(), str(archives[stem]))
    for key in ("design", "speed", "duration", "step", "road", "plant", "controller"):
        assert getattr(back, key) == getattr(scenario, key), key


def test_the_harness_runs_each_scenario_from_its_archive(archives, jacobi_of, tmp_path):
    for stem, path in archives.items():
        data = {"system": str(path), "duration": DURATION, "record": {"variables": "all"}}
        result = runner.run(Scenario.from_data(data, "test", structure.scenario_file), tmp_path / "unused",
                            scheme="jacobi")
        np.testing.assert_array_equal(result.values, jacobi_of(stem).values, err_msg=stem)


def _ssd_with(files, change) -> bytes:
    with zipfile.ZipFile(files["ssp"]) as z:
        return change(z.read(structure.SSD_FILE).decode()).encode()


def _archive(path: Path, files, ssd: bytes | None = None, members: dict | None = None) -> Path:
    """A copy of the built SSP with its SSD replaced by ``ssd`` and ``members`` (name ->
    bytes) added or replacing the built ones."""
    members = dict(members or {})
    with zipfile.ZipFile(files["ssp"]) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if info.filename not in members:
                data = ssd if ssd is not None and info.filename == structure.SSD_FILE else src.read(info)
                dst.writestr(info.filename, data)
        for name, data in members.items():
            dst.writestr(name, data)
    return path


def test_several_parameter_sets_are_refused_with_their_names(files, tmp_path):
    # A second binding on the road (SSP 1.0 would apply both, libcosim the first).
    def second_binding(text):
        start = text.index("<ssd:ParameterBinding ")
        end = text.index("</ssd:ParameterBinding>", start) + len("</ssd:ParameterBinding>")
        return text[:end] + text[start:end].replace('name="paper_antiphase"', 'name="other"') + text[end:]
    path = _archive(tmp_path / "two.ssp", files, _ssd_with(files, second_binding))
    with pytest.raises(ConfigError, match=r"ssd:Component\[@name='road'\]/ssd:ParameterBindings: 2 parameter "
                                          r"bindings; allowed: one ssd:ParameterBinding per component"):
        structure.read(path)
    # Sets of different names on different components: listed.
    text = _ssd_with(files, lambda t: t.replace('name="paper_antiphase"', 'name="other"', 1))
    with pytest.raises(ConfigError, match=r"parameter sets 'other' \(component road\), 'paper_antiphase' "
                                          r"\(component plant\); allowed: one parameter set name"):
        structure.read(_archive(tmp_path / "names.ssp", files, text))


# Untrusted files ------------------------------------------------------------------

@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """tempfile's directory for the test: whatever a reader extracts lands here."""
    directory = tmp_path / "tempdir"
    directory.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(directory))
    return directory


def _written(directory: Path) -> list[str]:
    return sorted(str(p.relative_to(directory)) for p in directory.rglob("*"))


@pytest.mark.parametrize("kind", ["relative", "absolute"])
def test_an_ssp_component_source_outside_the_archive_is_refused(fmu_dir, files, tmp_path, private_tmp, kind):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "Road.fmu").write_bytes((fmu_dir / "Road.fmu").read_bytes())
    source = (f"resources/{'../' * len(outside.parts)}{outside.relative_to('/')}/Road.fmu" if kind == "relative"
              else f"{outside}/Road.fmu")
    # The archive even has a member of that name: the source passes "is a member".
    ssd = _ssd_with(files, lambda t: t.replace('source="resources/Road.fmu"', f'source="{source}"'))
    path = _archive(tmp_path / "escape.ssp", files, ssd, {source: (fmu_dir / "Road.fmu").read_bytes()})
    reason = "has a '.' or '..' segment" if kind == "relative" else "is absolute or a URI"
    with pytest.raises(ConfigError) as error:
        structure.read(path)
    message = str(error.value)
    assert message.startswith(f"{path}: {structure.SSD_FILE}: ssd:System/ssd:Elements/ssd:Component"
                              f"[@name='road']/@source: {source!r} {reason}"), message
    assert "resources/<name>.fmu, a member of the archive" in error.value.allowed
    assert cli(["run", "--system", str(path), "--duration", "1", "--out", str(tmp_path / "run")]) == 1
    assert _written(private_tmp) == [] and not (tmp_path / "run").exists()


@pytest.mark.parametrize("source, reason", [
    ("../Road.fmu", "has a '.' or '..' segment"),
    ("sub/../../Road.fmu", "has a '.' or '..' segment"),
    ("/tmp/Road.fmu", "is absolute or a URI"),
    ("file:///tmp/Road.fmu", "is absolute or a URI"),
    ("%2e%2e/Road.fmu", "has the segment '%2e%2e'"),
])
def test_an_osp_simulator_source_outside_its_directory_is_refused(files, tmp_path, source, reason):
    path = _edited_osp(files, tmp_path, 'source="Road.fmu"', f'source="{source}"')
    with pytest.raises(ConfigError) as error:
        structure.read(path)
    assert str(error.value).startswith(f"{path}: Simulators/Simulator[@name='road']/@source: "
                                       f"{source!r} {reason}"), str(error.value)
    assert "relative to the file's directory" in error.value.allowed


# A system file's own fmu may name any file (tests/test_system_paths.py).


BOMB_BYTES = structure.MAX_ARCHIVE_BYTES + 2**26      # 576 MiB of zeros: ~0.6 MB deflated


@pytest.fixture(scope="module")
def bomb(files, tmp_path_factory):
    """The built SSP whose resources/Road.fmu is `BOMB_BYTES` zeros, deflated (headers true)."""
    path = tmp_path_factory.mktemp("bomb") / "bomb.ssp"
    with zipfile.ZipFile(files["ssp"]) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED,
                                                                 compresslevel=9) as dst:
        for info in src.infolist():
            if info.filename != "resources/Road.fmu":
                dst.writestr(info.filename, src.read(info))
        with dst.open("resources/Road.fmu", "w") as member:
            for _ in range(BOMB_BYTES // 2**20):
                member.write(bytes(2**20))
    assert path.stat().st_size < 2**21
    return path


def test_a_zip_bomb_is_refused_from_its_headers(bomb, private_tmp):
    total = sum(i.file_size for i in zipfile.ZipFile(bomb).infolist())
    with pytest.raises(ConfigError) as error:
        structure.read(bomb)
    assert str(error.value) == (f"{bomb}: resources/Road.fmu: its {BOMB_BYTES} bytes uncompressed bring the "
                                f"archive to {total} bytes uncompressed; allowed: at most "
                                f"{structure.MAX_ARCHIVE_BYTES} bytes uncompressed in all members")
    assert check_structure(bomb) == [f"structure: {error.value}"]
    assert _written(private_tmp) == []


def _lie_about_size(path: Path, name: str, size: int) -> None:
    """Write ``size`` as the uncompressed size of member ``name`` into its local header
    and its central directory entry (a zip without comment, data descriptors, zip64)."""
    data = bytearray(path.read_bytes())
    u16, u32 = (lambda at: int.from_bytes(data[at:at + 2], "little")), \
        (lambda at: int.from_bytes(data[at:at + 4], "little"))
    info = zipfile.ZipFile(path).getinfo(name)
    assert not info.flag_bits & 0x08 and info.file_size < 2**32 and data[-22:-18] == b"PK\x05\x06"
    data[info.header_offset + 22:info.header_offset + 26] = size.to_bytes(4, "little")
    entry = u32(len(data) - 6)                 # end of central directory: its offset
    while data[entry + 46:entry + 46 + u16(entry + 28)] != name.encode():
        entry += 46 + u16(entry + 28) + u16(entry + 30) + u16(entry + 32)
    data[entry + 24:entry + 28] = size.to_bytes(4, "little")
    path.write_bytes(bytes(data))


def test_a_zip_bomb_whose_header_lies_is_stopped_while_extracting(bomb, tmp_path, private_tmp):
    liar = tmp_path / "liar.ssp"
    liar.write_bytes(bomb.read_bytes())
    _lie_about_size(liar, "resources/Road.fmu", 2**20)
    st = structure.read(liar)           # the headers are within the limits
    assert zipfile.ZipFile(liar).getinfo("resources/Road.fmu").file_size == 2**20
    with pytest.raises(ConfigError) as error:
        with structure.fmu_directory(st):
            pytest.fail("extracted")
    assert str(error.value).startswith(f"{liar}: resources/Road.fmu: cannot be read (Bad CRC-32"), str(error.value)
    assert "whose data match its header" in error.value.allowed
    assert _written(private_tmp) == []      # the partial extraction is removed
    # ... and the checker reports it.
    assert check_structure(liar) == [f"structure: {error.value}"]


def test_an_archive_with_too_many_members_is_refused(files, tmp_path):
    extra = {f"resources/doc/{i}.txt": b"" for i in range(structure.MAX_ARCHIVE_MEMBERS)}
    path = _archive(tmp_path / "many.ssp", files, members=extra)
    with pytest.raises(ConfigError, match=rf"^{path}: \(file\): the archive has {structure.MAX_ARCHIVE_MEMBERS + 4} "
                                          rf"members; allowed: at most {structure.MAX_ARCHIVE_MEMBERS} members$"):
        structure.read(path)


def test_oversized_xml_is_refused(files, tmp_path):
    padding = "<!--" + " " * structure.MAX_XML_BYTES + "-->"
    ssd = _ssd_with(files, lambda t: t.replace("<ssd:System ", padding + "<ssd:System ", 1))
    path = _archive(tmp_path / "big.ssp", files, ssd)
    with pytest.raises(ConfigError, match=rf"^{path}: {structure.SSD_FILE}: {len(ssd)} bytes uncompressed is too "
                                          rf"large; allowed: an SSD of at most {structure.MAX_XML_BYTES} bytes$"):
        structure.read(path)
    osp = _edited_osp(files, tmp_path, "<StartTime>", padding + "<StartTime>")
    with pytest.raises(ConfigError, match=rf"^{osp}: \(file\): more than {structure.MAX_XML_BYTES} bytes"):
        structure.read(osp)


def test_xml_with_a_doctype_is_refused(files, tmp_path):
    """No DTD: its entities could read files (XXE) or expand without bound."""
    doctype = '<!DOCTYPE x [<!ENTITY e SYSTEM "file:///etc/hostname">]>\n'
    osp = _edited_osp(files, tmp_path, "<OspSystemStructure", doctype + "<OspSystemStructure")
    with pytest.raises(ConfigError, match=rf"^{osp}: \(file\): a DOCTYPE is not allowed"):
        structure.read(osp)
    root = "<ssd:SystemStructureDescription"
    ssd = _ssd_with(files, lambda t: t.replace(root, doctype.replace("x", root[1:], 1) + root, 1))
    with pytest.raises(ConfigError, match=f"{structure.SSD_FILE}: not valid SSP 1.0: {structure.SSD_FILE}: "
                                          "a DOCTYPE is not allowed"):
        structure.read(_archive(tmp_path / "doctype.ssp", files, ssd))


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


def test_fmpy_container_fmu(fmu_dir, files, jacobi, units, outputs, tmp_path):
    st = structure.read(files["osp"])
    path = structure.write_container_fmu(tmp_path / structure.CONTAINER_FILE, st.system, st.parameters,
                                          fmu_dir, stop=DURATION)
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(path)) == []
    values, trace = run_tool(tmp_path, "container", path)
    assert_all_outputs(values, outputs)
    # The container passes fmpy's t_k = k * fl(0.001) and its own fixed step fl(0.001):
    # the same times as the harness, exactly, and the same code on the same inputs, but in
    # another process with another BLAS thread count (run_tool), so to RTOL_PROCESS.
    _times(trace, K * STEP, np.full(N, STEP))
    diff = differences(values, jacobi, units)
    assert max(diff.values()) <= RTOL_PROCESS, sorted(diff.items(), key=lambda x: -x[1])[:5]


# Each scenario's parameter set in the tools -------------------------------------------

def _require_ecos():
    """Skip without ecospy or without the TBB runtime its library links (libtbb12):
    importing ecospy loads the library, which raises OSError, not ImportError."""
    try:
        import ecospy  # noqa: F401
    except ImportError:
        pytest.skip("ecospy (Ecos) is not installed")
    except OSError as e:
        pytest.skip(f"ecospy's library does not load ({e}; Debian: apt-get install libtbb12)")


@pytest.mark.parametrize("stem", STEMS)
@pytest.mark.parametrize("tool", ["libcosim", "ecos"])
def test_each_scenario_parameter_set_applied_by_a_tool_reproduces_the_harness(archives, jacobi_of, units, outputs,
                                                                             tmp_path, tool, stem):
    """libcosim applies the archive's (only) set unnamed; Ecos only when it is named."""
    if tool == "libcosim":
        pytest.importorskip("libcosimpy", reason="libcosimpy (the test extra) has wheels for Linux x86-64 only")
        values, _ = run_tool(tmp_path, "libcosim", archives[stem])
    else:
        _require_ecos()
        values, trace = run_tool(tmp_path, "ecos", archives[stem], stem)
        # Ecos accumulates time as simulate_ssp does (t_k+1 = t_k + h) and passes h exactly.
        _times(trace, np.cumsum(np.r_[0.0, np.full(N - 1, STEP)]), np.full(N, STEP))
        assert len(trace["Road"]) == N
    assert_all_outputs(values, outputs)
    diff = differences(values, jacobi_of(stem), units)
    assert max(diff.values()) <= RTOL, sorted(diff.items(), key=lambda x: -x[1])[:5]
    if tool == "ecos":
        # Unnamed, Ecos applies nothing: the FMUs' defaults, the passive controller (and
        # the coordinate road), with no warning.
        unnamed, _ = run_tool(tmp_path, "ecos", archives[stem], "-")
        c_f = structure.read(archives[stem]).parameters["controller"]["C_f"]
        assert np.all(unnamed["controller.c_cmd1"] == c_f)
        assert max(differences(unnamed, jacobi_of(stem), units).values()) > 0.1


@pytest.fixture(scope="module")
def ecos_command(tmp_path_factory):
    """The ``ecos`` executable ecospy ships (its wheel installs it without the executable
    bit). The FMUs carry their own loader, so it runs with nothing of Python in its
    environment, as any C/C++ host does (docs/interoperability.md)."""
    _require_ecos()
    import shutil

    import ecospy
    ecos = tmp_path_factory.mktemp("ecos") / "ecos"
    shutil.copy(Path(ecospy.__file__).parent / "binaries" / "ecos", ecos)
    ecos.chmod(0o755)
    return ecos


@pytest.mark.parametrize("stem", STEMS)
def test_the_ecos_command_line_with_the_archives_parameter_set(archives, jacobi_of, units, ecos_command, tmp_path,
                                                               stem):
    """``ecos simulate --parameterSet NAME``, the name the archive's description gives:
    the set is applied, and the CSV (6 decimals) agrees with the harness to its last digit."""
    import csv

    scenario = Scenario.load(ROOT / "scenarios" / f"{stem}.toml")
    command = [str(ecos_command), "simulate", "--path", str(archives[stem]), "--stepSize", "0.001",
               "--stopTime", str(DURATION), "--parameterSet", stem]
    done = subprocess.run(command, cwd=tmp_path, env={"PATH": "/usr/bin:/bin"}, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    with open(tmp_path / f"{archives[stem].stem}.csv", newline="") as f:
        header, *rows = list(csv.reader(f, skipinitialspace=True))
    header = [h.split("[")[0].replace("::", ".", 1) for h in header]
    first = dict(zip(header, rows[0]))
    assert (first["controller.design"], first["road.phase"]) == (scenario.design, scenario.road.phase)
    # Row k: after step k, t_0..t_N (row 0: after initialization).
    harness = jacobi_of(stem)
    columns = [i for i, h in enumerate(header) if h in harness.names and h != "time"]
    table = np.array([[float(row[i]) for i in columns] for row in rows])
    assert len(table) == N + 1 and len(columns) > 60
    for j, i in enumerate(columns):
        name = header[i]
        scale = max(float(np.max(np.abs(harness[n]))) for n in harness.names if units.get(n) == units[name])
        error = float(np.max(np.abs(table[1:, j] - harness[name][1:])))
        # The CSV's rounding (half a unit of the 6th decimal) and the tools' tolerance.
        assert error <= 5e-7 + RTOL * scale, (name, error)
