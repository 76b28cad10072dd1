"""The FMUs' step path (`semiactive.fmi.entry`): fmi2GetReal and fmi2SetReal of the
references a host asked for the step before cost the same whatever their number, and
read and write the right values.

Such a call is one comparison with the last references and one slice of the table's list
(a contiguous run of references) or one itemgetter (any other list), instead of a value at
a time (docs/performance.md, "The step back near the limit"). The cost is counted in
bytecodes executed (``sys.settrace`` opcode events), which depend on the code, not on the
processor. On the slave class directly, as tests/test_state.py does.
"""
import importlib.util
import math
import sys
from pathlib import Path

import pytest

from semiactive.fmi import entry

ROOT = Path(__file__).resolve().parents[1]
H = 1e-3


def _plant():
    """A VehiclePlant slave (from fmu_src, under another module name) after initialization."""
    spec = importlib.util.spec_from_file_location("_step_path_VehiclePlant", ROOT / "fmu_src" / "VehiclePlant.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    slave = module.VehiclePlant(instance_name="step_path", resources=None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return slave


def _bytecodes(call) -> int:
    """The bytecodes ``call()`` executes in `semiactive.fmi.entry` (its comprehensions included)."""
    count = 0

    def local(frame, event, arg):
        nonlocal count
        count += event == "opcode"
        return local

    def calls(frame, event, arg):
        if frame.f_code.co_filename != entry.__file__:
            return None
        frame.f_trace_opcodes = True
        return local

    sys.settrace(calls)
    try:
        call()
    finally:
        sys.settrace(None)
    return count


def _repeated(call) -> int:
    """Bytecodes of the second of two equal calls (the first validates the references)."""
    call()
    return _bytecodes(call)


@pytest.mark.parametrize("order", ["contiguous", "scattered"])
def test_get_real_of_the_last_references_costs_the_same_for_4_and_30_values(order):
    slave = _plant()
    outputs = list(range(slave.table.output_slice.start, slave.table.output_slice.stop))
    pick = (lambda n: outputs[:n]) if order == "contiguous" else (lambda n: outputs[::-1][:2 * n:2])
    few, many = pick(4), pick(30 if order == "contiguous" else 20)
    # pythonfmu passes a new list each call: equal references, not the same object
    assert _repeated(lambda: slave.get_real(list(few))) == _repeated(lambda: slave.get_real(list(many)))


def test_set_real_of_the_last_inputs_costs_the_same_for_1_and_9_values():
    slave = _plant()
    inputs = list(range(slave.table.input_slice.start, slave.table.input_slice.stop))
    assert len(inputs) == 9
    assert _repeated(lambda: slave.set_real(list(inputs[:1]), [0.0])) == \
        _repeated(lambda: slave.set_real(list(inputs), [0.0] * 4 + [3000.0] * 4 + [0.0]))


def test_the_step_path_reads_and_writes_the_values_asked_for():
    slave = _plant()
    table = slave.table
    inputs = list(range(table.input_slice.start, table.input_slice.stop))
    outputs = list(range(table.output_slice.start, table.output_slice.stop))
    for k in range(3):
        slave.set_real(list(inputs), [0.01 * k] * 4 + [3000.0 + k] * 4 + [0.0])
        assert table.values[table.input_slice] == [0.01 * k] * 4 + [3000.0 + k] * 4 + [0.0]
        assert slave.do_step(k * H, H) is True
    scattered = [outputs[3], outputs[0], outputs[7], outputs[7], outputs[20]]
    for refs in (outputs, outputs[5:9], scattered, outputs[::-1], [outputs[2]], [], outputs[5:9]):
        for _ in range(2):             # the first call validates, the second takes the step path
            assert slave.get_real(list(refs)) == [table.values[vr] for vr in refs]
    # inputs out of order, then a contiguous part of them: each value where it was asked to go
    for refs in ([inputs[8], inputs[0], inputs[4]], inputs[4:8], inputs[4:8]):
        values = [2000.0 + vr for vr in refs]
        slave.set_real(list(refs), values)
        assert [table.values[vr] for vr in refs] == values
    assert not table.error
    # an output among the references is still refused, whatever was set before
    slave.set_real([outputs[0]], [1.0])
    assert "is an output and cannot be set" in table.error
    assert not math.isnan(table.values[outputs[1]])
