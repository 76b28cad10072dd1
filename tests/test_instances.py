"""Several instances of each FMU in one process, and many instances one after the other.

1. Two instances side by side, with different parameters and inputs, step exactly as each
   does alone (bit for bit: the same code on the same doubles, so any difference is state
   shared between instances).
2. 200 load / instantiate / initialize / step / terminate / free / unload cycles in a child
   process (a crash cannot take pytest down). After the first 20 cycles (imports,
   first-use caches, allocator pools) the resident memory (VmRSS of /proc/self/status,
   after gc.collect) may grow by at most ``RSS_BOUND_KIB`` = 2 MiB, and the number of
   live slave classes and the length of sys.path may not grow.

   Why 2 MiB: a leak-free cycle frees what it allocates and the allocators reuse it;
   what remains is their granularity -- a pymalloc arena is 1 MiB, and one extra arena
   was seen once in 12 runs (Road, reset cycles: 1012 KiB; otherwise 4-8 KiB) -- so two
   arenas.

   pythonfmu 0.7.0 alone leaks here (docs/interoperability.md): every fmi2Instantiate
   re-executes the slave script (its findClass) and keeps the new class alive, and
   inserts the resources directory into sys.path again (measured before the loader took
   this over: 180 classes, +180 sys.path entries, +2.8 MiB over cycles 21-200 for
   VehiclePlant). The project's loader hands findClass the module's existing slave class
   instead and takes its folders out of sys.path (fmu_src/native/pythonfmu_loader.c), so
   both cycles, instantiate/free and fmi2Reset, are held to the same bound.
"""
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import extract, read_model_description

import build_fmu
from harness.engine.fmu import Slave

ROOT = Path(__file__).resolve().parents[1]
NAMES = tuple(build_fmu.FMUS)
CYCLES, WARM_UP = 200, 20
RSS_BOUND_KIB = 2048
N_STEPS = 200

#: Parameters of the two instances (missing: the start values). The controller runs its
#: H-infinity designs (DESIGNS of fmu_src/HinfController.py), which have a state.
PARAMETERS = {
    "VehiclePlant": ({}, {"V": 25.0, "C_f": 2600.0, "K_f": 35000.0}),
    "Road": ({}, {"V": 22.0, "seed": 7, "road_class": "D", "phase": "antiphase"}),
    "HinfController": ({"design": "hinf_susp"}, {"design": "hinf_nosusp", "C_f": 2400.0}),
}
#: Amplitude of the inputs around their start value, by unit.
AMPLITUDE = {"m": 0.01, "N.s/m": 3000.0, "rad": 0.01, "m/s2": 2.0, "m/s": 0.3}


def inputs_at(inputs, k: int, shift: int) -> list[float]:
    """A deterministic excitation of the Real inputs for step k; `shift` makes another one."""
    return [float(v.start or 0.0)
            + AMPLITUDE.get(v.unit, 1.0) * math.sin(0.05 * (k + 1) * (j + 1 + shift))
            for j, v in enumerate(inputs)]


class Run:
    """One instance with its parameters and excitation, stepped one step at a time."""

    def __init__(self, path, name, parameters, shift, unzip_dir):
        self.slave = Slave(path, name, unzip_dir=unzip_dir)
        md = read_model_description(str(path))
        self.inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
        self.outputs = [v.valueReference for v in md.modelVariables
                        if v.causality == "output" and v.type == "Real"]
        self.shift, self.rows = shift, []
        self.slave.instantiate(0.0, N_STEPS * 1e-3)
        self.slave.set_start_values(parameters)
        self.slave.enter_initialization()
        self.slave.exit_initialization()

    def step(self, k: int) -> None:
        if self.inputs:
            self.slave.fmu.setReal([v.valueReference for v in self.inputs],
                                   inputs_at(self.inputs, k, self.shift))
        self.slave.do_step(k * 1e-3, 1e-3)
        self.rows.append(self.slave.fmu.getReal(self.outputs))


@pytest.mark.parametrize("name", NAMES)
def test_two_instances_side_by_side_equal_each_alone(fmu_dir, tmp_path, name):
    path = fmu_dir / f"{name}.fmu"
    unzip_dir = extract(str(path), str(tmp_path / name))      # one extraction, removed by pytest
    first, second = PARAMETERS.get(name, ({}, {}))
    settings = [(first, 0), (second, 3)]
    alone = []
    for i, (parameters, shift) in enumerate(settings):
        run = Run(path, f"alone{i}", parameters, shift, unzip_dir)
        for k in range(N_STEPS):
            run.step(k)
        run.slave.close()
        alone.append(run.rows)
    assert alone[0] != alone[1], "the two settings must differ for the test to mean anything"
    together = [Run(path, f"together{i}", parameters, shift, unzip_dir)
                for i, (parameters, shift) in enumerate(settings)]
    for k in range(N_STEPS):
        for run in together:
            run.step(k)
    for run in together:
        run.slave.close()
    assert [run.rows for run in together] == alone          # bit for bit


# The child process of the cycle tests: prints one JSON line.
CYCLE_SCRIPT = r"""
import gc, json, shutil, sys, time
from fmpy import extract
from harness.engine.fmu import Slave

path, mode, cycles, warm_up = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
model = path.rsplit("/", 1)[-1][:-4]
unzip_dir = extract(path)               # one extraction for all cycles (removed at the end)

def rss_kib():
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS:"))

def slave_classes():
    return sum(1 for o in gc.get_objects() if isinstance(o, type) and o.__name__ == model)

def run(slave):
    slave.fmu.setupExperiment(None, 0.0, 1.0)
    slave.fmu.enterInitializationMode()
    slave.fmu.exitInitializationMode()
    slave.fmu.doStep(0.0, 1e-3)
    outputs = [v.valueReference for v in slave.md.modelVariables if v.causality == "output"
               and v.type == "Real"]
    values = slave.fmu.getReal(outputs)
    slave.fmu.terminate()
    return values

samples, first, same = {}, None, True
t0 = time.perf_counter()
if mode == "reset":
    slave = Slave(path, "cycle", unzip_dir=unzip_dir)
    slave.fmu.instantiate(callbacks=slave._callbacks, loggingOn=True)
for i in range(1, cycles + 1):
    if mode == "instantiate":           # load, instantiate, run, free, unload
        slave = Slave(path, f"cycle{i}", unzip_dir=unzip_dir)
        slave.fmu.instantiate(callbacks=slave._callbacks, loggingOn=True)
        values = run(slave)
        slave.fmu.freeInstance()        # fmi2FreeInstance and dlclose
        del slave
    else:                               # one instance, fmi2Reset between runs
        values = run(slave)
        slave.fmu.reset()
    first = values if first is None else first
    same = same and values == first
    gc.collect()                        # count leaks, not the cyclic GC's timing
    if i in (warm_up, cycles):
        samples[i] = {"rss_kib": rss_kib(), "classes": slave_classes(), "sys_path": len(sys.path)}
if mode == "reset":
    slave.fmu.freeInstance()
shutil.rmtree(unzip_dir)
print(json.dumps({"samples": samples, "same_results": same,
                  "seconds": time.perf_counter() - t0}))
"""


@pytest.fixture(scope="module")
def cycles(fmu_dir):
    """The cycle child's report per (FMU, mode). All children start at once (they only
    compete for CPU, and each measures its own RSS), so the tests take the longest one.
    One BLAS thread each: idle OpenBLAS threads spin, and several children would starve."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    children = {(name, mode): subprocess.Popen(
        [sys.executable, "-c", CYCLE_SCRIPT, str(fmu_dir / f"{name}.fmu"), mode, str(CYCLES), str(WARM_UP)],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for name in NAMES for mode in ("instantiate", "reset")}
    reports = {}

    def report(name, mode):
        if (name, mode) not in reports:
            child = children[name, mode]
            out, err = child.communicate(timeout=300)
            assert child.returncode == 0, (f"{name} {mode} cycles: exit status {child.returncode}\n"
                                           f"stdout: {out[-500:]}\nstderr: {err[-3000:]}")
            data = json.loads(out.strip().splitlines()[-1])
            warm, last = data["samples"][str(WARM_UP)], data["samples"][str(CYCLES)]
            data.update(growth_kib=last["rss_kib"] - warm["rss_kib"],
                        leaked_classes=last["classes"] - warm["classes"],
                        sys_path_growth=last["sys_path"] - warm["sys_path"])
            reports[name, mode] = data
        return reports[name, mode]

    yield report
    for child in children.values():
        if child.poll() is None:
            child.kill()
            child.communicate()


@pytest.mark.parametrize("name", NAMES)
def test_instantiate_free_cycles_neither_crash_nor_grow(cycles, name):
    r = cycles(name, "instantiate")           # asserts the child did not crash
    assert r["same_results"], "a fresh instance did not reproduce the first one's step"
    assert r["leaked_classes"] == 0 and r["sys_path_growth"] == 0, r
    assert r["growth_kib"] <= RSS_BOUND_KIB, r


@pytest.mark.parametrize("name", NAMES)
def test_reset_cycles_stay_within_the_bound(cycles, name):
    """The harness's work-around: one instance per FMU and process, fmi2Reset between runs."""
    r = cycles(name, "reset")
    assert r["same_results"], "after fmi2Reset the FMU did not reproduce its first run"
    assert r["leaked_classes"] == 0 and r["sys_path_growth"] == 0, r
    assert r["growth_kib"] <= RSS_BOUND_KIB, r
