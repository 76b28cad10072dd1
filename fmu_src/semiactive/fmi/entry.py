"""The FMI entry points every slave shares (`semiactive.fmi.slave` gives them): none
lets an exception out."""
from __future__ import annotations

import math
from xml.etree.ElementTree import Element

from pythonfmu import Fmi2Slave

from .description import complete_model_description
from .table import _CAST, _NO_STEP, _NO_VALUE, INITIALIZATION, INSTANTIATED, STEP_MODE, TERMINATED

_isfinite = math.isfinite             # the step path: one lookup fewer


def _getter(kind: str):
    def get(slave, vrs):
        table = slave.table
        try:
            problem = table.wrong_references(kind, vrs)
            if problem:
                table.misuse(f"fmi2Get{kind.capitalize()}", problem)
                return [table.values[vr] if 0 <= vr < len(table.values) and table.kind_of[vr] == kind
                        else _NO_VALUE[kind] for vr in vrs]
            if table.stale and not table.frozen:
                table.initial_outputs()
            return [_CAST[kind](table.values[vr]) for vr in vrs]
        except Exception as error:
            table.crash(f"fmi2Get{kind.capitalize()}", error)
            return [_NO_VALUE[kind]] * len(vrs)
    get.__name__ = get.__qualname__ = f"get_{kind}"
    get.__doc__ = f"``Fmi2Slave.get_{kind}`` on the slave's `VariableTable`."
    return get


def _setter(kind: str):
    def set_(slave, vrs, values):
        table = slave.table
        try:
            problem = table.wrong_references(kind, vrs)
            if problem:
                return table.misuse(f"fmi2Set{kind.capitalize()}", problem)
            if table.mode == TERMINATED:
                return table.misuse(f"fmi2Set{kind.capitalize()}", "the instance is terminated")
            for vr, value in zip(vrs, values):
                table.set(vr, value)
        except Exception as error:
            table.crash(f"fmi2Set{kind.capitalize()}", error)
    set_.__name__ = set_.__qualname__ = f"set_{kind}"
    set_.__doc__ = f"``Fmi2Slave.set_{kind}`` on the slave's `VariableTable`."
    return set_


def get_real(slave, vrs) -> list[float]:
    """``Fmi2Slave.get_real`` on the slave's `VariableTable` (``slave.table``); before
    initialization has ended, the outputs of the current parameters."""
    table = slave.table
    try:
        if vrs != table.checked_get:         # a host asks for the same references every step
            if table.wrong_references("real", vrs):
                return _get_other_real(slave, vrs)
            table.checked_get = vrs
        if table.stale and not table.frozen:
            table.initial_outputs()
        v = table.values
        return [v[vr] for vr in vrs]
    except Exception as error:
        table.crash("fmi2GetReal", error)
        return [math.nan] * len(vrs)


_get_other_real = _getter("real")
_set_other_real = _setter("real")


def set_real(slave, vrs, values) -> None:
    """``Fmi2Slave.set_real`` on the slave's `VariableTable`."""
    table = slave.table
    if vrs == table.checked_set or table.inputs.issuperset(vrs):   # the step path: inputs
        table.checked_set = vrs                                      # need no moment check
        v = table.values
        for vr, value in zip(vrs, values):
            v[vr] = value
    else:
        _set_other_real(slave, vrs, values)


def setup_experiment(slave, start_time, stop_time=None, tolerance=None) -> None:
    """``Fmi2Slave.setup_experiment``: the start time (the road's first heights use it)."""
    table = slave.table
    try:
        if table.mode != INSTANTIATED:
            return table.misuse("fmi2SetupExperiment", f"is allowed only before fmi2EnterInitializationMode "
                                                      f"(the instance is in {table.mode})")
        if not math.isfinite(start_time):
            return table.misuse("fmi2SetupExperiment", f"startTime = {start_time!r} is not allowed: finite")
        if stop_time is not None and not (math.isfinite(stop_time) and stop_time >= start_time):
            return table.misuse("fmi2SetupExperiment", f"stopTime = {stop_time!r} is not allowed: finite "
                                                      f"and >= startTime = {start_time!r}")
        table.start_time = table.next_time = float(start_time)
        table.stale = True
    except Exception as error:
        table.crash("fmi2SetupExperiment", error)


def enter_initialization_mode(slave) -> None:
    """``Fmi2Slave.enter_initialization_mode``."""
    table = slave.table
    if table.mode != INSTANTIATED:
        return table.misuse("fmi2EnterInitializationMode", f"is allowed only once, after fmi2Instantiate "
                                                          f"(the instance is in {table.mode})")
    table.mode = INITIALIZATION
    table._update()


def exit_initialization_mode(slave) -> None:
    """``Fmi2Slave.exit_initialization_mode``: `VariableTable.exit_initialization`."""
    table = slave.table
    if table.mode != INITIALIZATION:
        return table.misuse("fmi2ExitInitializationMode", f"is allowed only in Initialization Mode "
                                                         f"(the instance is in {table.mode})")
    try:
        table.exit_initialization()
    except Exception as error:
        table.crash("fmi2ExitInitializationMode", error)


def do_step(slave, current_time, step_size) -> bool:
    """``Fmi2Slave.do_step``: the slave's ``advance(time, step, inputs)`` -> outputs (a
    list or tuple of floats), if the instance and the step allow it and the outputs are
    finite; else fmi2Discard."""
    table = slave.table
    values = table.values
    u = values[table.input_slice]
    # The step path: one test in the usual case. A host's time may differ from the end of
    # the last step by rounding (t = k h against (k - 1) h + h): within `slack` it goes on.
    if (table.blocked or step_size != table.step
            or not -table.slack <= current_time - table.next_time <= table.slack
            or not _isfinite(sum(u))):
        if table.mode != STEP_MODE and not table.error:       # a misuse: refuses the instance
            table.misuse("fmi2DoStep", _NO_STEP[table.mode])
            return False
        problem = (table.blocked or table.step_problem(current_time, step_size)
                   or table.non_finite_input(table.input_slice))
        if problem:
            return table.refuse_step(current_time, problem)
    try:
        y = slave.advance(current_time, step_size, u)
    except Exception as error:
        table.crash(f"fmi2DoStep(t = {current_time!r})", error)
        return False
    if not _isfinite(sum(y)):
        i = max(range(len(y)), key=lambda i: abs(y[i]) if math.isfinite(y[i]) else math.inf)
        table.misuse(f"fmi2DoStep(t = {current_time!r})",
                     f"output {table.variables[table.output_slice.start + i].name} would be {y[i]!r}: the "
                     f"state is no longer finite (parameters that make the system unstable, or inputs "
                     f"too large); the outputs keep their values of t = {current_time!r}")
        return False
    values[table.output_slice] = y
    table.next_time = current_time + step_size
    return True


def terminate(slave) -> None:
    """``Fmi2Slave.terminate``: no step after it; the slave's ``release()`` frees what it
    holds (allowed in any mode: hosts terminate after failures too)."""
    table = slave.table
    table.mode = TERMINATED
    table._update()
    try:
        release = getattr(slave, "release", None)
        if release is not None:
            release()
    except Exception as error:
        table.crash("fmi2Terminate", error)


def to_xml(slave, model_options=None) -> Element:
    """``Fmi2Slave.to_xml`` completed by `complete_model_description`."""
    return complete_model_description(Fmi2Slave.to_xml(slave, model_options or {}), slave.table.variables)

