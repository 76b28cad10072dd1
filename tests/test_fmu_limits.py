"""What hosts send at the edges: steps rounded by an ulp, times far from zero, state bytes
with texts no host can take back (issue 17, item 5).

- A step an ulp off the plant's 1 ms is taken with the 1 ms discretisation (rebuilding it
  costs 2-3 ms; libcosim and fmpy's CLI send such steps in 12 800 of 20 000 steps), bit
  for bit the exact step's outputs; a step that really differs rebuilds it.
- The check that a step starts where the last ended is absolute, a fraction of the step:
  at t = 1e9 s a step that skips 0.5 s is refused, and hosts that count or accumulate
  their time still go on.
- FMU state bytes are validated field by field before use: a lone surrogate in a text
  (a String value, a refusal) is refused with the reason instead of crashing the host
  (pythonfmu 0.7's getString dereferences NULL when a text has no UTF-8 form), and a
  field of the wrong type is refused instead of being read as something else.

The slave classes are driven directly where no crash is possible (a mistake raises); the
state bytes go through the FMU's C API in a child process (tests/test_fuzz.py's way).
"""
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
H = 1e-3


def _slave_class(model: str):
    """The slave class from fmu_src under another module name (tests/test_state.py's way)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(f"_limits_test_{model}", ROOT / "fmu_src" / f"{model}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, model)


def _started(model: str, start_time: float = 0.0):
    slave = _slave_class(model)(instance_name="limits", resources=None)
    slave.setup_experiment(start_time)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def _errors(slave) -> list[str]:
    messages = [m.msg for m in slave.log_queue]
    slave.log_queue.clear()
    return messages


def test_a_step_an_ulp_off_keeps_the_discretisation_and_a_new_step_rebuilds_it(monkeypatch):
    from semiactive.plant import DiscretePlant  # what the slave script imports (the source tree)

    rebuilt = []
    plain = DiscretePlant.with_step
    monkeypatch.setattr(DiscretePlant, "with_step", lambda self, dt: rebuilt.append(dt) or plain(self, dt))
    # libcosim's and fmpy's steps near 1 ms: an ulp above or below, as t_k+1 - t_k gives them.
    rounded = [H * (1 + 2 ** -52), H * (1 - 2 ** -53), H, np.nextafter(H, 1.0), np.nextafter(H, 0.0)] * 20
    exact, off = _started("VehiclePlant"), _started("VehiclePlant")
    inputs = list(range(exact.table.input_slice.start, exact.table.input_slice.stop))
    outputs = list(range(exact.table.output_slice.start, exact.table.output_slice.stop))
    t = 0.0
    for k, h in enumerate(rounded):
        u = [0.01 * np.sin(0.1 * k)] * 4 + [3000.0] * 4 + [0.0]
        for slave, step in ((exact, H), (off, h)):
            slave.set_real(inputs, u)
            assert slave.do_step(k * H if slave is exact else t, step), _errors(slave)
        t += h
        # The same discretisation on the same doubles: the same outputs, bit for bit.
        assert off.get_real(outputs) == exact.get_real(outputs), k
    assert rebuilt == []
    assert off.do_step(t, 2 * H) and rebuilt == [2 * H]                   # a new step: rebuilt once
    assert off.do_step(t + 2 * H, 2 * H * (1 + 2 ** -52)) and rebuilt == [2 * H]


def test_the_time_check_is_absolute_at_large_times():
    """At t = 1e9 s (ulp 1.2e-7 s) a step that skips 0.5 s is refused; steps of hosts that
    count (t0 + k h) or accumulate (t += h) their time go on."""
    road = _started("Road", start_time=1e9)
    for k in range(200):                                # a counting host
        assert road.do_step(1e9 + k * H, H), (k, _errors(road))
    t = 1e9 + 200 * H
    for k in range(200):                                # an accumulating host
        assert road.do_step(t, H), (k, _errors(road))
        t += H
    assert road.do_step(t + 0.5, H) is False            # 0.5 s skipped
    (message,) = _errors(road)
    assert "the step starts at t = " in message and "FMI 2.0 needs each step to start where the last ended" in message
    assert road.do_step(t, H) is True                   # refused alone: from the right time it goes on


@pytest.mark.parametrize("gap", (2e-6, -2e-6))
def test_a_gap_of_more_than_a_thousandth_of_the_step_is_refused_near_zero_too(gap):
    road = _started("Road")
    assert road.do_step(0.0, H)
    assert road.do_step(H + 0.5e-6, H)                  # within H / 1000: rounding
    assert road.do_step(2 * H + 0.5e-6 + gap, H) is False
    assert "the step starts at t = " in _errors(road)[-1]


def test_a_state_field_of_another_type_is_refused():
    """'initialized' as the text "no" was read as true (bool of a non-empty text)."""
    cls = _slave_class("Road")
    slave = cls(instance_name="typed", resources=None)
    valid = cls._fmu_state_from_bytes(cls._fmu_state_to_bytes(slave._get_fmu_state()))
    slave._set_fmu_state({**valid, "initialized": np.array("no")})
    (message,) = _errors(slave)
    assert "its field 'initialized' is <U2[]; this project's is of dtype kind b" in message, message


#: The child: a Road state taken before initialization, one text replaced by a lone
#: surrogate in its serialized bytes, de-serialized and set; then the String values read
#: and the instance initialized and stepped. Prints one JSON line.
SURROGATE = r"""
import ctypes, io, json, sys
import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

path, field = sys.argv[1], sys.argv[2]
md = read_model_description(path)
strings = [v.valueReference for v in md.modelVariables if v.type == "String"]
messages = []


def on_log(env, name, status, category, message):
    messages.append((status, message.decode(errors="replace")))


callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(on_log)
callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
addLoggerProxy(ctypes.byref(callbacks))
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="road")
fmu.instantiate(loggingOn=False, callbacks=callbacks)
fmu.setupExperiment(startTime=0.0)
good = fmu.getFMUstate()
fields = dict(np.load(io.BytesIO(bytes(fmu.serializeFMUstate(good)))))
if field == "string":
    fields["string"] = np.array(["\udcff"] + fields["string"].tolist()[1:])
else:
    fields[field] = np.array("\udcff")
buffer = io.BytesIO()
np.savez(buffer, **fields)
fmu.setFMUstate(fmu.deSerializeFMUstate(buffer.getvalue()))
values = fmu.getString(strings)
fmu.setFMUstate(good)                              # a valid state: steps go on
fmu.enterInitializationMode()
fmu.exitInitializationMode()
fmu.doStep(0.0, 1e-3)
print(json.dumps({"values": [v.decode() for v in values], "messages": messages}))
"""


@pytest.mark.parametrize("field", ("string", "refusal", "error"))
def test_state_bytes_with_a_lone_surrogate_are_refused(fmu_dir, field):
    done = subprocess.run([sys.executable, "-c", SURROGATE, str(fmu_dir / "Road.fmu"), field],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])     # -11 before: SIGSEGV
    out = json.loads(done.stdout.splitlines()[-1])
    assert out["values"] == ["C", "coordinate", "fixed"]                    # the instance's own, unchanged
    errors = [m for status, m in out["messages"] if status == 3]
    assert len(errors) == 1 and errors[0].startswith(
        f"fmi2SetFMUstate: state refused: its field '{field}' holds the text '\\udcff', which is not valid "
        f"Unicode"), out["messages"]


def test_bytes_with_a_surrogate_are_read_and_refused_when_set():
    """De-serialization cannot log (pythonfmu calls it on the class): the bytes become a
    state, refused when it is set, with the field named; the instance keeps its values."""
    cls = _slave_class("Road")
    slave = cls(instance_name="bytes", resources=None)
    fields = slave._get_fmu_state()
    fields["string"] = np.array(["\udcff", "coordinate", "fixed"])
    buffer = io.BytesIO()
    np.savez(buffer, **fields)
    state = cls._fmu_state_from_bytes(buffer.getvalue())
    assert "refused" not in state and state["string"].tolist()[0] == "\udcff"
    slave._set_fmu_state(state)
    assert "its field 'string' holds the text '\\udcff'" in _errors(slave)[0]
    assert slave.get_string([slave.table.index["road_class"]]) == ["C"]
