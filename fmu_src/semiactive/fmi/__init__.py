"""FMI plumbing shared by the project's pythonfmu slaves, so that each slave stays a thin adapter.

A slave declares its interface as a tuple of `Variable` (data), registered in that
order: parameters, then inputs, then outputs, so each group has contiguous value
references and the step path reads and writes plain list slices.

`VariableTable` holds every value in one list indexed by value reference, and the
instance's FMI state (mode, refusals, time). The `slave` decorator gives a slave every
entry point pythonfmu 0.7 dispatches -- the typed getters and setters, the life-cycle
calls, fmi2DoStep, the FMU state hooks -- implemented here on the table; the slave
itself provides only ``start()`` (its runtime objects from the parameters) and
``advance(time, step, inputs)`` (one communication step: the new outputs).
`complete_model_description` adds what pythonfmu 0.7 does not write: units
(UnitDefinitions and ``unit`` attributes), ``min``/``max`` of the parameters and a
complete ModelStructure (Outputs with their dependencies, InitialUnknowns).

Errors (docs/fmus.md, "Bad input"): pythonfmu 0.7 reports every Python exception as
fmi2Fatal, after which the host may only free the instance, and the next instantiation
of the same FMU in that process may crash. So no entry point here lets an exception out,
whatever the call order or the values. A misuse -- an unknown value reference, a
variable of another type, a call in the wrong mode, a non-finite time, a fixed parameter
set after initialization, a value outside its variable's min/max or allowed values -- is
logged with status fmi2Error (the call itself returns fmi2OK: the only non-OK status
pythonfmu lets Python return is fmi2Discard from fmi2DoStep; the Linux loader turns a
setter that logged an error into fmi2Error) and refuses the instance: every later
fmi2DoStep returns fmi2Discard with the reason, until fmi2Reset (pythonfmu then makes a
new instance) or a valid fmi2SetFMUstate. A refused value is not stored. Bad parameters
that only their set can show (c_min > c_max), found at exitInitializationMode, refuse
the instance the same way. A step that cannot be taken as asked (a non-finite input, a
step size the FMU cannot take, a time that does not continue the last step) is refused
alone with fmi2Discard, the state unchanged; a step whose outputs would not be finite is
refused and refuses the instance (its state is lost). Error messages reach the host's
logger even when it instantiated with loggingOn = false (`_HostLogger`), as the FMI
Reference FMUs log errors at every logging level.

FMU state (fmi2GetFMUstate/SetFMUstate, Serialize/DeSerialize): `get_fmu_state` returns
the whole state as named numpy arrays (copies): the FMU's identity, the table's values
by type and its flags, and the runtime objects' internal state (``runtime.*``, from the
slave's ``runtime_state()``). `set_fmu_state` checks a state against the instance before
it changes anything, and refuses a state of another FMU, another build, another
parameter set or another mode with a logged error; the refusal then refuses every step
until a valid state is set. The serialized form is an ``np.savez`` archive read with
``allow_pickle=False``, never pickle: the bytes come from the host. pythonfmu calls
the two serialization hooks on the class, without the instance, so they cannot log:
`fmu_state_from_bytes` never raises and turns bytes that are no state into a state
that carries the reason, which `set_fmu_state` refuses with that reason.
"""
from __future__ import annotations

import abc

from .description import BASE_UNITS, complete_model_description
from .entry import (
    _getter,
    _setter,
    do_step,
    enter_initialization_mode,
    exit_initialization_mode,
    get_real,
    set_real,
    setup_experiment,
    terminate,
    to_xml,
)
from .state import fmu_state_from_bytes, fmu_state_to_bytes, get_fmu_state, set_fmu_state, state_problem
from .table import (
    INITIALIZATION,
    INSTANTIATED,
    MAX_STATE_BYTES,
    STATE_FORMAT,
    STATE_VERSION,
    STEP_MODE,
    TERMINATED,
    Variable,
    VariableTable,
)

__all__ = ["BASE_UNITS", "INITIALIZATION", "INSTANTIATED", "MAX_STATE_BYTES", "STATE_FORMAT", "STATE_VERSION",
           "STEP_MODE", "TERMINATED", "Variable", "VariableTable", "complete_model_description",
           "fmu_state_from_bytes", "fmu_state_to_bytes", "get_fmu_state", "set_fmu_state", "slave",
           "state_problem"]


def slave(cls):
    """Class decorator: the entry points every slave of the project shares.

    The typed getters and setters on the slave's `VariableTable` (``slave.table``), the
    life-cycle calls, ``do_step``, ``to_xml`` (the completed modelDescription) and the
    FMU state hooks. A decorator, not a mixin: pythonfmu finds the slave class by a
    class statement whose only base is ``Fmi2Slave``. The slave provides ``table``,
    ``start()`` (`VariableTable`), ``advance(time, step, inputs) -> outputs`` (`do_step`),
    ``runtime_state()`` and ``restore_runtime(state)``, optionally ``release()`` (called
    by fmi2Terminate) and the class attributes ``max_step`` and ``step_multiple``
    (`VariableTable.step_problem`).
    """
    cls.get_real, cls.set_real, cls.to_xml = get_real, set_real, to_xml
    for kind in ("integer", "boolean", "string"):
        setattr(cls, f"get_{kind}", _getter(kind))
        setattr(cls, f"set_{kind}", _setter(kind))
    cls.setup_experiment, cls.enter_initialization_mode = setup_experiment, enter_initialization_mode
    cls.exit_initialization_mode, cls.do_step, cls.terminate = exit_initialization_mode, do_step, terminate
    cls._get_fmu_state, cls._set_fmu_state = get_fmu_state, set_fmu_state
    cls._fmu_state_to_bytes = staticmethod(fmu_state_to_bytes)
    cls._fmu_state_from_bytes = staticmethod(fmu_state_from_bytes)
    return abc.update_abstractmethods(cls)     # do_step, abstract in Fmi2Slave, is given here
