"""Misuse of the FMUs through their C API: never fmi2Fatal, never a crash, always a message.

pythonfmu 0.7 turns any Python exception into fmi2Fatal, and after fmi2Fatal and
fmi2FreeInstance the next fmi2Instantiate of the same FMU in that process may segfault
(docs/fmus.md). So each case runs in a child process, through fmpy's ctypes binding of
the FMU's binary as any host would call it, with ``loggingOn = false`` (fmpy's default):

- every call of the case returns fmi2OK, fmi2Warning or fmi2Discard (the strongest
  non-fatal status pythonfmu lets a slave give) -- never fmi2Fatal, and fmi2Error only
  from a setter that refused its value (the loader's, docs/fmus.md "Bad input");
- a misuse logs at least one error message naming the call or the variable, and it
  reaches the host's logger although logging is off;
- a misused instance refuses its later steps (fmi2Discard) until fmi2Reset;
- afterwards a fresh instance of the same FMU in the same process runs 50 valid steps
  with fmi2OK and finite outputs;
- the child exits 0 (no crash, at exit either).
"""
import json
import subprocess
import sys

import pytest

FMUS = ("VehiclePlant", "Road", "HinfController")
pytestmark = pytest.mark.slow      # every case in a child process (docs/testing.md)

CHILD = r"""
import json, math, sys
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
from fmpy import calloc, free
from fmpy.logging import addLoggerProxy
import ctypes

path, case = sys.argv[1], sys.argv[2]
md = read_model_description(path)
unzip = extract(path)
by_type = {}
for v in md.modelVariables:
    by_type.setdefault(v.type, []).append(v)
inputs = [v.valueReference for v in md.modelVariables if v.causality == "input"]
outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
reals = [v for v in md.modelVariables if v.type == "Real" and v.causality == "parameter"]
messages, statuses, error_calls = [], [], []

def on_log(env, name, status, category, message):
    messages.append((status, message.decode(errors="replace")))

callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(on_log)
callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
addLoggerProxy(ctypes.byref(callbacks))

def new(name):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    fmu.instantiate(loggingOn=False, callbacks=callbacks)
    return fmu

def call(f, *args):
    try:
        result = f(*args)
        statuses.append(0)
        return result
    except FMICallException as e:
        statuses.append(e.status)
        if e.status >= 3:
            error_calls.append(f.__name__)
        return None

def init(fmu, start=0.0):
    call(fmu.setupExperiment, None, start)
    call(fmu.enterInitializationMode)
    call(fmu.exitInitializationMode)

def steps(fmu, n, t=0.0, h=1e-3):
    for k in range(n):
        call(fmu.doStep, t + k * h, h)

OTHER = {"Real": "Integer", "Integer": "Boolean", "Boolean": "String", "String": "Real"}
SETTER = {"Real": ("setReal", 1.0), "Integer": ("setInteger", 1), "Boolean": ("setBoolean", True),
          "String": ("setString", "x")}
GETTER = {"Real": "getReal", "Integer": "getInteger", "Boolean": "getBoolean", "String": "getString"}

fmu = new("fuzzed")
expect_refused = True
if case == "step-before-initialization":
    steps(fmu, 2)
elif case == "step-in-initialization-mode":
    call(fmu.setupExperiment, None, 0.0); call(fmu.enterInitializationMode); steps(fmu, 2)
elif case == "step-after-terminate":
    init(fmu); steps(fmu, 3); call(fmu.terminate); steps(fmu, 2, t=3e-3)
elif case == "step-after-reset":
    init(fmu); steps(fmu, 3); call(fmu.reset); steps(fmu, 2)
elif case == "initialization-twice":
    init(fmu); call(fmu.enterInitializationMode); call(fmu.exitInitializationMode)
elif case == "setup-experiment-late":
    init(fmu); call(fmu.setupExperiment, None, 0.0)
elif case == "unknown-references":
    for kind, (setter, value) in SETTER.items():
        call(getattr(fmu, setter), [10**6], [value])
        call(getattr(fmu, GETTER[kind]), [10**6, 0])
    init(fmu)
elif case == "wrong-types":
    for kind, variables in by_type.items():
        vr = variables[0].valueReference
        for other in SETTER:
            if other != kind:
                setter, value = SETTER[other]
                call(getattr(fmu, setter), [vr], [value])
                call(getattr(fmu, GETTER[other]), [vr])
    init(fmu)
elif case == "set-fixed-parameter-and-output":
    init(fmu)
    p = next(v for v in md.modelVariables if v.causality == "parameter")
    setter, value = SETTER[p.type]
    start = {"Real": float, "Integer": int, "Boolean": lambda s: s == "true", "String": str}[p.type](p.start)
    call(getattr(fmu, setter), [p.valueReference], [start])
    call(fmu.setReal, [outputs[0]], [1.0])
elif case == "non-finite-times":
    call(fmu.setupExperiment, None, float("nan"))
    call(fmu.enterInitializationMode); call(fmu.exitInitializationMode)
    call(fmu.doStep, float("inf"), 1e-3)
elif case.startswith("step-size="):
    h = float(case.split("=")[1])
    init(fmu); steps(fmu, 2); call(fmu.doStep, 2e-3, h)
    expect_refused = False              # a refused step alone: the instance goes on
elif case == "time-backwards":
    init(fmu); steps(fmu, 5); call(fmu.doStep, 1e-3, 1e-3)
    expect_refused = False
elif case == "non-finite-inputs":
    init(fmu)
    if inputs:
        call(fmu.setReal, inputs[:1], [float("nan")])
        steps(fmu, 1)
        call(fmu.setReal, inputs[:1], [0.0])
    else:
        call(fmu.doStep, 0.0, float("nan"))
    expect_refused = False
elif case.startswith("parameter="):
    value = float(case.split("=")[1])
    call(fmu.setupExperiment, None, 0.0); call(fmu.enterInitializationMode)
    for p in reals:
        call(fmu.setReal, [p.valueReference], [value])
    call(fmu.exitInitializationMode)
    steps(fmu, 2)
else:
    raise SystemExit(f"unknown case {case}")

errors = [m for s, m in messages if s >= 3]
refused_after = None
if expect_refused:                   # the instance refuses steps now (a new sequence if reset)
    n = len(statuses)
    call(fmu.doStep, 0.0, 1e-3)
    refused_after = statuses[n:]
call(fmu.terminate)
fmu.freeInstance()

fresh = new("fresh")
n = len(statuses)
init(fresh)
steps(fresh, 50)
fresh_statuses = statuses[n:]
fresh_outputs = call(fresh.getReal, outputs)
call(fresh.terminate)
fresh.freeInstance()
print(json.dumps({"statuses": statuses, "error_calls": error_calls, "errors": errors,
                  "refused_after": refused_after,
                  "fresh_ok": fresh_statuses == [0] * len(fresh_statuses),
                  "fresh_finite": all(math.isfinite(x) for x in fresh_outputs)}))
"""

CASES = ("step-before-initialization", "step-in-initialization-mode", "step-after-terminate",
         "step-after-reset", "initialization-twice", "setup-experiment-late", "unknown-references",
         "wrong-types", "set-fixed-parameter-and-output", "non-finite-times",
         "step-size=0", "step-size=-0.001", "step-size=nan", "step-size=inf", "step-size=1e300",
         "step-size=0.0015", "time-backwards", "non-finite-inputs",
         "parameter=nan", "parameter=inf", "parameter=0", "parameter=-1", "parameter=1e300",
         "parameter=1e-300")


#: Steps that are no misuse for that FMU: the plant takes any step up to 0.1 s (rebuilding
#: its discretisation), the road any step (it is a function of time).
ACCEPTED = {"VehiclePlant": ("step-size=0.0015",), "Road": ("step-size=0.0015", "step-size=1e300")}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("model", FMUS)
def test_misuse_is_refused_with_a_message_never_fatal(fmu_dir, model, case):
    done = subprocess.run([sys.executable, "-c", CHILD, str(fmu_dir / f"{model}.fmu"), case],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"child exited {done.returncode}:\n{done.stderr[-3000:]}"
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert max(out["statuses"]) <= 3, f"a call returned fmi2Fatal: {out['statuses']}"
    assert set(out["error_calls"]) <= {"setReal", "setInteger", "setBoolean", "setString"}, \
        f"fmi2Error from a call other than a setter: {out['error_calls']}"
    assert out["fresh_ok"] and out["fresh_finite"], "a fresh instance in the same process did not work"
    if case in ACCEPTED.get(model, ()):
        assert not out["errors"], out["errors"]
        return
    assert out["errors"], "the misuse was not logged (logging off: errors must reach the host anyway)"
    if out["refused_after"] is not None:
        assert out["refused_after"] == [2], f"the misused instance stepped: {out['refused_after']}"
