"""The runtime checks: instances of the FMU, run (`runtime_checks`).

The rules ``binary`` (exports, version, platform), ``start`` (values after
fmi2Instantiate), ``runtime`` (the smoke test), ``capabilities`` (each claimed flag
exercised) and ``reset``. The instances are the engine's `harness.engine.fmu.Slave`,
called through `Slave.try_call` (a status, not an exception) with the messages of all
instances in one journal, in the order logged.

An FMU can crash its host here, so `harness.check.process.runtime_report` runs these
checks in a child process; `_phase` marks the progress on stderr for its report.
"""
from __future__ import annotations

import ctypes
import math
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

from harness.check.fmi2 import FMI2_COMMON, FMI2_CS
from harness.engine.fmu import STATUS, Slave

SMOKE_STEPS = 10
#: Bytes that are no serialized FMU state, for `_refusal_problems`.
NOT_A_STATE = b"this is not a serialized FMU state \x00\xff\x7f"


def _phase(text: str) -> None:
    """Mark progress on stderr, so that a crash can be located."""
    sys.stderr.write(f"phase: {text}\n")
    sys.stderr.flush()


@dataclass
class _Run:
    """What the runtime checks of one FMU share: its model description and extraction, its
    instances, the messages of all of them as ``(status, text)`` in the order logged, and
    the problems and notes found."""

    path: Path
    md: object                      # fmpy's ModelDescription
    unzip_dir: str
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    messages: list[tuple[int, str]] = field(default_factory=list)
    instances: list[Slave] = field(default_factory=list)
    t0: float = 0.0                 # the default experiment's start time and step
    h: float = 1e-3
    names: list[str] = field(default_factory=list)      # the Real outputs, as in a run's rows

    def read_experiment(self) -> None:
        """`t0`, `h` and `names` from the model description."""
        experiment = self.md.defaultExperiment
        self.t0 = float(experiment.startTime or 0.0) if experiment else 0.0
        self.h = float(experiment.stepSize) if experiment and experiment.stepSize else 1e-3
        self.names = [v.name for v in self.md.modelVariables if v.causality == "output" and v.type == "Real"]

    def instance(self, name: str) -> Slave:
        """A new instance (not instantiated yet), logging to `messages`."""
        slave = Slave(self.path, name, unzip_dir=self.unzip_dir, model_description=self.md,
                      journal=self.messages, count_memory=True)
        self.instances.append(slave)
        return slave

    def errors(self) -> list[str]:
        """The messages logged with status error or fatal."""
        return [m for status, m in self.messages if status >= 3]

    def result(self) -> dict:
        return {"problems": self.problems, "notes": self.notes, "messages": [m for _, m in self.messages]}


def runtime_checks(path) -> dict:
    """The runtime checks, in this process; ``{"problems", "notes", "messages"}``.

    Use `harness.check.process.runtime_report`, which runs this in a child process.
    """
    from fmpy import extract, read_model_description

    md = read_model_description(str(path), validate=False)
    if md.coSimulation is None:
        return {"problems": ["runtime: no CoSimulation interface to run"], "notes": [], "messages": []}
    run = _Run(Path(path), md, extract(str(path)))
    try:
        _phase("loading the binary")
        so = Path(run.unzip_dir, "binaries", "linux64", f"{md.coSimulation.modelIdentifier}.so")
        library = ctypes.CDLL(str(so))
        missing = [f for f in FMI2_COMMON + FMI2_CS if not hasattr(library, f)]
        if missing:
            return {"problems": [f"binary: {so.name} does not export {', '.join(missing)}"],
                    "notes": run.notes, "messages": []}
        run.read_experiment()
        _instance_checks(run)
        return run.result()
    finally:
        for instance in run.instances:
            instance.release()
        shutil.rmtree(run.unzip_dir, ignore_errors=True)


def _instance_checks(run: _Run) -> None:
    """Every check on instances, in order; stops early where later checks mean nothing."""
    md, problems = run.md, run.problems
    a = run.instance("check_a")
    version, platform = a.fmu.getVersion(), a.fmu.getTypesPlatform()
    if version != "2.0" or platform != "default":
        problems.append(f"binary: fmi2GetVersion = '{version}', fmi2GetTypesPlatform = "
                        f"'{platform}'; expected '2.0' and 'default'")
    _phase("fmi2Instantiate")
    if not a.try_instantiate():
        problems.append("runtime: fmi2Instantiate returned NULL")
        return

    _phase("start values after fmi2Instantiate")
    problems += _start_problems(a, md)

    _phase(f"smoke test: initialization and {SMOKE_STEPS} steps of {run.h:g} s")
    first = _run_steps(a, md, SMOKE_STEPS, run.h, run.t0, problems, "smoke test")
    errors = run.errors()
    if errors:
        problems.append("runtime: the FMU logged errors with its default parameters: "
                        + _first_messages(errors))
    if first is None or errors:
        return

    _step_size_checks(run, a)
    problems += _optional_capabilities(a, md)
    _second_instance_checks(run, a, first)
    if not md.coSimulation.canGetAndSetFMUstate:
        run.notes.append("not exercised: fmi2GetFMUstate and fmi2SetFMUstate (canGetAndSetFMUstate is false)")
    _reset_checks(run, a, first)

    _phase("fmi2Terminate / fmi2FreeInstance")
    _free_checks(run)
    errors = run.errors()
    if errors:
        problems.append("runtime: the FMU logged errors: " + _first_messages(errors))
    _phase("done")


def _typed_values(instance, variables):
    """The current values of `variables` (fmpy ModelVariables), each read with its type's getter."""
    getters = {"Real": "getReal", "Integer": "getInteger", "Enumeration": "getInteger",
               "Boolean": "getBoolean", "String": "getString"}
    values = {}
    for kind, getter in getters.items():
        group = [v for v in variables if v.type == kind]
        if group:
            status, result = instance.try_call(getter, [v.valueReference for v in group])
            for v, value in zip(group, result or [None] * len(group)):
                if isinstance(value, bytes):
                    value = value.decode("utf-8", errors="replace")
                values[v.name] = value if status == 0 else f"<fmi2{getter[0].upper()}{getter[1:]} {STATUS[status]}>"
    return values


def _declared_start(v):
    if v.type == "Real":
        return float(v.start)
    if v.type in ("Integer", "Enumeration"):
        return int(v.start)
    if v.type == "Boolean":
        return v.start in ("true", "1", True)
    return v.start


def _start_problems(instance, md) -> list[str]:
    """After fmi2Instantiate each variable with a start value reports exactly that value."""
    problems = []
    declared = [v for v in md.modelVariables if v.start is not None]
    actual = _typed_values(instance, declared)
    for v in declared:
        expected = _declared_start(v)
        if actual.get(v.name) != expected:
            problems.append(f"start: '{v.name}' declares start {v.start!r} but after "
                            f"fmi2Instantiate the FMU reports {actual.get(v.name)!r}")
    return problems


def _excite(instance, md, k) -> int:
    """Set every Real input for step k: start * (1 + 0.01 p) + 0.01 p, p in {-1, -1/3, 1/3, 1}.

    A small deterministic excitation, so that a stateful FMU leaves its equilibrium and
    a comparison of two runs means something. Returns the status of fmi2SetReal.
    """
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    if not inputs:
        return 0
    p = ((k % 4) - 1.5) / 1.5
    values = [float(v.start or 0.0) * (1.0 + 0.01 * p) + 0.01 * p for v in inputs]
    return instance.try_call("setReal", [v.valueReference for v in inputs], values)[0]


def _run_steps(instance, md, steps, h, t0, problems, label):
    """setupExperiment, initialize, `steps` excited steps of h; the Real outputs after each
    (None, with a problem appended, if a call fails or an output is not finite)."""
    stop = md.defaultExperiment.stopTime if md.defaultExperiment else None
    for call, args in (("setupExperiment", (None, t0, float(stop) if stop else None)),
                       ("enterInitializationMode", ()), ("exitInitializationMode", ())):
        status, _ = instance.try_call(call, *args)
        if status:
            problems.append(f"runtime: {label}: fmi2{call[0].upper()}{call[1:]} returned {STATUS[status]}")
            return None
    outputs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    vrs = [v.valueReference for v in outputs]
    trace = []
    for k in range(steps):
        if _excite(instance, md, k):
            problems.append(f"runtime: {label}: fmi2SetReal of the inputs returned an error")
            return None
        status, _ = instance.try_call("doStep", t0 + k * h, h)
        if status:
            problems.append(f"runtime: {label}: fmi2DoStep at t = {t0 + k * h:g} s returned "
                            f"{STATUS[status]}")
            return None
        status, values = instance.try_call("getReal", vrs)
        if status:
            problems.append(f"runtime: {label}: fmi2GetReal of the outputs returned {STATUS[status]}")
            return None
        bad = [v.name for v, x in zip(outputs, values) if not math.isfinite(x)]
        if bad:
            problems.append(f"runtime: {label}: non-finite outputs after step {k + 1}: {', '.join(bad)}")
            return None
        trace.append(list(values))
    return trace


def _first_messages(messages, n: int = 3) -> str:
    more = f" | ... and {len(messages) - n} more" if len(messages) > n else ""
    return " | ".join(messages[:n]) + more


def _first_difference(a, b, names) -> str:
    for k, (row_a, row_b) in enumerate(zip(a, b)):
        for name, x, y in zip(names, row_a, row_b):
            if x != y:
                return f"{name} at step {k + 1}: {x!r} vs {y!r}"
    return "different lengths"


def _step_size_checks(run: _Run, a) -> None:
    """canHandleVariableCommunicationStepSize: steps of h/2 and 2h after the smoke test."""
    if not run.md.coSimulation.canHandleVariableCommunicationStepSize:
        run.notes.append("not exercised: steps of other sizes than the default "
                         "(canHandleVariableCommunicationStepSize is false)")
        return
    _phase("two steps of different sizes")
    h, t = run.h, run.t0 + SMOKE_STEPS * run.h
    for start, size in ((t, h / 2), (t + h / 2, 2 * h)):
        status, _ = a.try_call("doStep", start, size)
        if status:
            run.problems.append(f"capabilities: canHandleVariableCommunicationStepSize is true "
                                f"but fmi2DoStep(t = {start:g}, h = {size:g}) returned "
                                f"{STATUS[status]}")
            break


def _optional_capabilities(instance, md) -> list[str]:
    """Call the functions that canInterpolateInputs, maxOutputDerivativeOrder and
    providesDirectionalDerivative promise; each must return fmi2OK."""
    cs = md.coSimulation
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    calls = []
    if cs.canInterpolateInputs and inputs:
        calls.append(("canInterpolateInputs", "setRealInputDerivatives",
                      (inputs, [1] * len(inputs), [0.0] * len(inputs))))
    if (cs.maxOutputDerivativeOrder or 0) >= 1 and outputs:
        calls.append(("maxOutputDerivativeOrder", "getRealOutputDerivatives", (outputs, [1] * len(outputs))))
    if getattr(cs, "providesDirectionalDerivative", False) and inputs and outputs:
        calls.append(("providesDirectionalDerivative", "getDirectionalDerivative",
                      (outputs, inputs[:1], [1.0])))
    problems = []
    for flag, function, args in calls:
        _phase(f"{flag}: {function}")
        status, _ = instance.try_call(function, *args)
        if status:
            problems.append(f"capabilities: {flag} is claimed but fmi2{function[0].upper()}"
                            f"{function[1:]} returned {STATUS[status]}")
    return problems


def _second_instance_checks(run: _Run, a, first) -> None:
    """canBeInstantiatedOnlyOncePerProcess false: a second instance, alive with `a`,
    reproduces `a`'s smoke test `first`; then the FMU state checks on it."""
    cs = run.md.coSimulation
    if cs.canBeInstantiatedOnlyOncePerProcess:
        if cs.canGetAndSetFMUstate:
            run.notes.append("not exercised: fmi2GetFMUstate and fmi2SetFMUstate (they are checked "
                             "on a second instance; canBeInstantiatedOnlyOncePerProcess is true)")
        return
    _phase("a second instance while the first is alive")
    b = run.instance("check_b")
    if not b.try_instantiate():
        run.problems.append("capabilities: canBeInstantiatedOnlyOncePerProcess is false but a "
                            "second fmi2Instantiate returned NULL")
        return
    second = _run_steps(b, run.md, SMOKE_STEPS, run.h, run.t0, run.problems, "second instance")
    if second is not None and second != first:
        run.problems.append("capabilities: a second instance, alive with the first, does "
                            "not reproduce the first one's run: "
                            + _first_difference(first, second, run.names))
    if second is not None and cs.canGetAndSetFMUstate:
        _phase("fmi2GetFMUstate / fmi2SetFMUstate")
        run.problems += _state_problems(b, a, run.md, run.h, run.t0 + SMOKE_STEPS * run.h,
                                        cs.canSerializeFMUstate, run.messages, run.notes)


def _reset_checks(run: _Run, a, first) -> None:
    """After fmi2Reset, `a` reproduces its smoke test `first` bit for bit."""
    _phase("fmi2Reset")
    status, _ = a.try_call("reset") if not a.fatal else (0, None)
    if a.fatal:
        run.notes.append("not exercised: fmi2Reset (check_a returned fmi2Fatal before)")
    elif status:
        run.problems.append(f"reset: fmi2Reset returned {STATUS[status]}")
    else:
        again = _run_steps(a, run.md, SMOKE_STEPS, run.h, run.t0, run.problems, "after fmi2Reset")
        if again is not None and again != first:
            run.problems.append("reset: after fmi2Reset the FMU does not reproduce its first run: "
                                + _first_difference(first, again, run.names))


def _free_checks(run: _Run) -> None:
    """fmi2Terminate and fmi2FreeInstance of every instance; canNotUseMemoryManagementFunctions."""
    for instance in run.instances:
        if instance.fatal:          # pythonfmu released its objects already
            run.notes.append(f"{instance.name} not freed after fmi2Fatal (pythonfmu 0.7 would "
                             f"release its objects twice)")
        status = instance.release()
        if status:
            run.problems.append(f"runtime: {instance.name}: fmi2Terminate returned {STATUS[status]}")
    calls = sum(i.memory_calls for i in run.instances)
    if run.md.coSimulation.canNotUseMemoryManagementFunctions and calls:
        run.problems.append(f"capabilities: canNotUseMemoryManagementFunctions is true but the "
                            f"FMU called allocateMemory/freeMemory {calls} times")


def _state_problems(instance, other, md, h, t, serialize, messages, notes) -> list[str]:
    """Get the state, step 5 times, set it back, step again: the same outputs, bit for bit.

    With canSerializeFMUstate also: the same through serialize/deserialize, in this
    instance and in `other` (another instance of the FMU, initialized with the same
    parameters); and bytes that are no FMU state must be refused without fmi2Fatal
    (`_refusal_problems`).
    """
    problems = []
    vrs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]

    def steps(fmu, start):
        rows = []
        for k in range(5):
            if _excite(fmu, md, k) or fmu.try_call("doStep", start + k * h, h)[0]:
                return None
            rows.append(fmu.try_call("getReal", vrs)[1])
        return rows

    status, state = instance.try_call("getFMUstate")
    if status:
        return [f"capabilities: canGetAndSetFMUstate is true but fmi2GetFMUstate returned {STATUS[status]}"]
    ahead = steps(instance, t)
    status, _ = instance.try_call("setFMUstate", state)
    if status:
        problems.append(f"capabilities: fmi2SetFMUstate returned {STATUS[status]}")
    elif ahead is not None and steps(instance, t) != ahead:
        problems.append("capabilities: after fmi2SetFMUstate the FMU does not repeat the steps "
                        "taken from that state")
    if serialize and not instance.fatal:
        problems += _serialized_state_problems(instance, other, state, lambda fmu: steps(fmu, t), ahead,
                                               messages, notes)
    if not instance.fatal:
        instance.try_call("freeFMUstate", state)
    return problems


def _serialized_state_problems(instance, other, state, steps, ahead, messages, notes) -> list[str]:
    """`state` serialized, de-serialized and set in `instance` and in `other`: `steps(fmu)`
    must repeat `ahead`; then the refusal of bytes that are no state."""
    problems = []
    status, data = instance.try_call("serializeFMUstate", state)
    if status:
        return [f"capabilities: canSerializeFMUstate is true but fmi2SerializeFMUstate "
                f"returned {STATUS[status]}"]
    for fmu, where in ((instance, ""), (other, " in another instance")):
        if fmu is None or fmu.fatal:
            continue
        _phase(f"fmi2DeSerializeFMUstate / fmi2SetFMUstate{where}")
        status, copy = fmu.try_call("deSerializeFMUstate", data)
        if status or fmu.try_call("setFMUstate", copy)[0] or steps(fmu) != ahead:
            problems.append(f"capabilities: a de-serialized FMU state{where} does not "
                            f"repeat the steps taken from the original state")
        if not status and not fmu.fatal:
            fmu.try_call("freeFMUstate", copy)
    if not instance.fatal:
        _phase("fmi2DeSerializeFMUstate of bytes that are no FMU state")
        problems += _refusal_problems(instance, state, lambda: steps(instance), ahead, messages, notes)
    return problems


def _refusal_problems(instance, state, steps, ahead, messages, notes) -> list[str]:
    """fmi2DeSerializeFMUstate (and fmi2SetFMUstate) of `NOT_A_STATE`: refused by an error
    status or a logged error, not fmi2Fatal nor a crash; afterwards the valid `state` is
    set and must still repeat `ahead`. The refusal's messages are expected, so their status
    is lowered to ok (they stay in the report's messages)."""
    n = len(messages)
    status, junk = instance.try_call("deSerializeFMUstate", NOT_A_STATE)
    deserialize_status = status
    how = f"fmi2DeSerializeFMUstate returned {STATUS[status]}"
    if status == 0:
        status, _ = instance.try_call("setFMUstate", junk)
        how = f"fmi2DeSerializeFMUstate returned ok, fmi2SetFMUstate {STATUS[status]}"
        if not instance.fatal:
            instance.try_call("freeFMUstate", junk)
    if instance.fatal:
        return [f"capabilities: {len(NOT_A_STATE)} bytes that are no FMU state: {how}; refuse "
                f"them with fmi2Error or a logged error, so that the instance stays usable"]
    logged = [m for s, m in messages[n:] if s >= 3]
    if not status and not logged:
        return [f"capabilities: {len(NOT_A_STATE)} bytes that are no FMU state were accepted: "
                f"{how} and no error was logged"]
    messages[n:] = [(min(s, 0), m) for s, m in messages[n:]]      # in place: the journal is shared
    if instance.try_call("setFMUstate", state)[0] or steps() != ahead:
        return ["capabilities: after refusing bytes that are no FMU state, fmi2SetFMUstate of a "
                "valid state does not repeat the steps taken from it"]
    # Worded as the pass it is: how the bytes were refused (pythonfmu 0.7 lets fmi2SetFMUstate
    # return no status but ok, so a refusal by message is as good as it gets).
    refused = (f"fmi2DeSerializeFMUstate returned {STATUS[deserialize_status]}" if deserialize_status
               else f"fmi2SetFMUstate returned {STATUS[status]}" if status else "by a logged error")
    notes.append(f"passed: {len(NOT_A_STATE)} bytes that are no FMU state are refused ({refused}"
                 + (f": {logged[0]}" if logged else "") + ") and the instance stays usable")
    return []
