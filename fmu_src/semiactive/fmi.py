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
of the same FMU in that process may crash. So no entry point here lets an exception
out, whatever the call order or the values. A misuse -- an unknown value reference, a
variable of another type, a call in the wrong mode, a non-finite time, a fixed
parameter set after initialization -- is logged with status fmi2Error (the call itself
must return fmi2OK: the only non-OK status pythonfmu lets Python return is fmi2Discard
from fmi2DoStep) and refuses the instance: every later fmi2DoStep returns fmi2Discard
with the reason, until fmi2Reset (pythonfmu then makes a new instance) or a valid
fmi2SetFMUstate. Bad parameters, found at exitInitializationMode, refuse the instance
the same way. A step that cannot be taken as asked (a non-finite input, a step size
the FMU cannot take, a time that does not continue the last step) is refused alone
with fmi2Discard, the state unchanged; a step whose outputs would not be finite is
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
import ctypes
import hashlib
import io
import math
import re
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, parse

import numpy as np

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from .parameters import range_problem

#: SI base-unit exponents of every unit the FMUs use (FMI 2.0 UnitDefinitions).
BASE_UNITS = {
    "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2}, "N/m": {"kg": 1, "s": -2}, "N.s/m": {"kg": 1, "s": -1},
    "N/rad": {"kg": 1, "m": 1, "s": -2, "rad": -1}, "rad/m": {"rad": 1, "m": -1},
    "rad/N": {"rad": 1, "kg": -1, "m": -1, "s": 2}, "m/N": {"kg": -1, "s": 2},
    "kg": {"kg": 1}, "kg.m2": {"kg": 1, "m": 2}, "Hz": {"s": -1}, "s": {"s": 1},
}


@dataclass(frozen=True)
class Variable:
    """One FMI scalar variable: its type is that of ``start``.

    ``depends_on`` lists the inputs an output depends on directly (FMI ModelStructure);
    empty means it depends on the state only (no direct feedthrough). ``min`` and
    ``max`` (Real and Integer parameters, both or neither) are the allowed range:
    declared in the model description and enforced at exitInitializationMode.
    """

    name: str
    causality: str                 # "parameter" | "input" | "output"
    start: float | int | bool | str
    unit: str
    description: str
    depends_on: tuple[str, ...] = ()
    min: float | None = None
    max: float | None = None


_TYPES = ((bool, Boolean), (int, Integer), (float, Real), (str, String))   # bool before int


def _pythonfmu_type(start):
    return next(cls for t, cls in _TYPES if isinstance(start, t))


#: The FMU state's format: its name and version travel in every state.
STATE_FORMAT, STATE_VERSION = "semiactive-fmu-state", 2
#: Serialized states larger than this are refused unread (the project's take 3 to 6 kB).
MAX_STATE_BYTES = 1 << 20
#: The table's values in a state: one array per FMI type, in value-reference order.
_STATE_KINDS = {"real": (Real, np.float64), "integer": (Integer, np.int64),
                "boolean": (Boolean, np.bool_), "string": (String, np.str_)}
#: What a getter of each kind returns for a reference it refuses: a value of the right
#: type, so that pythonfmu's C++ side can convert it.
_NO_VALUE = {"real": math.nan, "integer": 0, "boolean": False, "string": ""}
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*(e[-+]?\d+)?|nan|inf)")
_CAST = {"real": float, "integer": int, "boolean": bool, "string": str}

#: The modes of an instance (FMI 2.0 co-simulation state machine, as far as the slave
#: sees it: pythonfmu forwards the calls without checking their order).
INSTANTIATED, INITIALIZATION, STEP_MODE, TERMINATED = (
    "Instantiated", "Initialization Mode", "Step Mode", "Terminated")
#: Why fmi2DoStep is refused in each mode other than Step Mode.
_NO_STEP = {INSTANTIATED: "is allowed only after fmi2EnterInitializationMode and fmi2ExitInitializationMode",
            INITIALIZATION: "is allowed only after fmi2ExitInitializationMode",
            TERMINATED: "is not allowed after fmi2Terminate"}


class _HostLogger:
    """The host's fmi2CallbackLogger, for error messages when the host set loggingOn = false.

    pythonfmu 0.7 passes the messages a slave logs to the host only while debug logging
    is on, so an FMU instantiated with loggingOn = false (fmpy's default) refuses a step
    without a word. The Reference FMUs log errors whatever loggingOn says; to do the
    same, this reads pythonfmu's logger object (the ``logger`` address it passes to the
    slave's constructor) with the layout of pythonfmu 0.7.0's ``Fmi2Logger`` compiled
    by GCC/libstdc++ on Linux: vtable pointer, ``bool debugLogging_`` at 8,
    ``std::string instanceName_`` at 16, ``std::vector categories_`` at 48,
    ``const fmi2CallbackFunctions* f_`` at 72. The layout is accepted only if the name
    found there is the instance's own; otherwise (another platform or pythonfmu) errors
    go through pythonfmu's logger alone, as before.
    """

    _CALLBACK = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                 ctypes.c_char_p)

    def __init__(self, address, instance_name: str):
        self.debug_logging = None           # the host's loggingOn, a ctypes view; None: unknown
        try:
            if not address or sys.platform != "linux":
                return
            name = instance_name.encode()
            size = ctypes.c_size_t.from_address(address + 24).value
            text = ctypes.c_void_p.from_address(address + 16).value
            if size != len(name) or (size < 16 and text != address + 32):   # 32: the short-string buffer
                return
            functions = ctypes.c_void_p.from_address(address + 72).value
            if ctypes.string_at(text, size) != name or not functions:
                return
            logger = ctypes.c_void_p.from_address(functions).value     # fmi2CallbackFunctions.logger
            if logger:
                self._log = self._CALLBACK(logger)
                self._environment = ctypes.c_void_p.from_address(functions + 32).value
                self._name = name
                self.debug_logging = ctypes.c_bool.from_address(address + 8)
        except Exception:        # unreadable: keep pythonfmu's logging only
            self.debug_logging = None

    def error(self, message: str) -> bool:
        """Send an error message straight to the host if its debug logging is off; whether sent."""
        if self.debug_logging is None or self.debug_logging.value:
            return False
        # The message is a printf format for the host: '%' written as '%%'.
        self._log(self._environment, self._name, 3, b"logStatusError", message.replace("%", "%%").encode())
        return True


class VariableTable:
    """The values of a slave's variables in one list indexed by value reference, and the
    instance's FMI state: its mode, why it is refused, its time.

    Parameters may be set only before `exit_initialization` (exitInitializationMode);
    outputs never by the master. Until then the outputs are those of the current
    parameters (FMI 2.0 InitialUnknowns): the first fmi2GetReal after a parameter changed
    has the slave's ``start()`` build its runtime objects and publish their initial
    outputs; ``start()`` returns the parameters' problems, [] if they are usable.

    Parameters
    ----------
    slave : Fmi2Slave
    variables : tuple of Variable
    options : dict
        The keyword arguments pythonfmu gave the slave (``instance_name``, ``logger``).
    """

    def __init__(self, slave, variables: tuple[Variable, ...], options: dict | None = None):
        options = options or {}
        self.slave = slave
        self.variables = variables
        self.values = [v.start for v in variables]
        self.index = {v.name: i for i, v in enumerate(variables)}
        self.host = _HostLogger(options.get("logger"), str(options.get("instance_name", "")))
        self.mode = INSTANTIATED
        self.frozen = False        # parameters fixed: after exitInitializationMode
        self.stale = True          # the outputs are not yet those of the current parameters
        self.problems: list[str] = []   # what start() found wrong with the parameters
        self.refusal = ""          # why the parameters were refused, '' if they were accepted
        self.state_refusal = ""    # why the last fmi2SetFMUstate was refused, '' if it was not
        self.error = ""            # the first misuse of this instance, '' if none
        self.blocked = ""          # why every step is refused now ('' in Step Mode, unrefused)
        self.start_time = 0.0      # fmi2SetupExperiment's
        self.next_time = 0.0       # the time the next fmi2DoStep must start at
        self.step = math.nan       # the last step size accepted, and its sub-steps
        self.substeps = 1
        self._last_refusal = ""    # a refusal repeated step after step is logged once
        self.kinds = {kind: [i for i, v in enumerate(variables) if _pythonfmu_type(v.start) is cls]
                      for kind, (cls, _) in _STATE_KINDS.items()}
        self.kind_of = [next(k for k, (cls, _) in _STATE_KINDS.items() if _pythonfmu_type(v.start) is cls)
                        for v in variables]
        self.real = frozenset(self.kinds["real"])
        self.inputs = frozenset(i for i, v in enumerate(variables) if v.causality == "input")
        self.input_slice = self.group("input") if self.inputs else slice(0, 0)
        self.output_slice = self.group("output")
        # The last value references found to be Real (get) and inputs (set): the step
        # path compares a list instead of testing every reference again.
        self.checked_get: list[int] = []
        self.checked_set: list[int] = []
        for vr, var in enumerate(variables):
            cls = _pythonfmu_type(var.start)
            continuous = cls is Real and var.causality != "parameter"
            fmu_var = cls(
                var.name,
                causality=getattr(Fmi2Causality, var.causality),
                variability=Fmi2Variability.continuous if continuous
                else Fmi2Variability.fixed if var.causality == "parameter" else Fmi2Variability.discrete,
                initial=Fmi2Initial.exact if var.causality == "parameter" else None,
                description=var.description,
                getter=lambda vr=vr: self.values[vr],
                setter=lambda value, vr=vr: self.set(vr, value))
            slave.register_variable(fmu_var)
            assert fmu_var.value_reference == vr, "variables must be the slave's only registrations"
        self._update()

    def group(self, causality: str) -> slice:
        """The contiguous value-reference range of one causality."""
        vrs = [i for i, v in enumerate(self.variables) if v.causality == causality]
        assert vrs == list(range(vrs[0], vrs[-1] + 1)), f"{causality} variables are not contiguous"
        return slice(vrs[0], vrs[-1] + 1)

    def __getitem__(self, name: str):
        return self.values[self.index[name]]

    # -- Refusals ----------------------------------------------------------------------
    def _update(self) -> None:
        """`blocked` from the mode and the refusals (the step path tests it alone)."""
        self.blocked = (self.error or self.state_refusal
                        or (self.refusal and f"parameters refused at initialization: {self.refusal}")
                        or (self.mode != STEP_MODE and f"fmi2DoStep {_NO_STEP[self.mode]}"))

    def log_error(self, message: str) -> None:
        """Log an error message; it reaches the host whatever its logging level."""
        if not self.host.error(message):
            self.slave.log(message, Fmi2Status.error)

    def misuse(self, call: str, problem: str) -> None:
        """A call the instance cannot honour: logged, and the instance refused (the first
        misuse is the reason every later step gives) until fmi2Reset."""
        message = f"{call}: {problem}"
        self.log_error(f"{message}; the instance refuses every step until fmi2Reset")
        if not self.error:
            self.error = message
            self._update()

    def crash(self, call: str, error: Exception) -> None:
        """An exception inside the FMU (a defect, or values no check foresaw): a misuse."""
        self.misuse(call, f"internal error {type(error).__name__}: {error}")

    def refuse_step(self, time: float, problem: str) -> bool:
        """Log why the step starting at ``time`` is refused (once while the same kind of
        refusal repeats: its message but for the numbers); False."""
        kind = _NUMBER.sub("#", problem)
        if kind != self._last_refusal:
            self._last_refusal = kind
            self.log_error(f"t = {time!r}: {problem}; step refused (fmi2Discard; later steps "
                           f"refused for the same reason are not logged)")
        return False

    # -- Values --------------------------------------------------------------------------
    def wrong_references(self, kind: str, vrs) -> str:
        """'' if every reference in ``vrs`` is a variable of ``kind``; else the problem."""
        n = len(self.variables)
        unknown = [vr for vr in vrs if not 0 <= vr < n]
        if unknown:
            return f"value references {unknown} are unknown: this FMU has 0 to {n - 1}"
        wrong = [f"{vr} ({self.variables[vr].name}, {self.kind_of[vr].capitalize()})"
                 for vr in vrs if self.kind_of[vr] != kind]
        return f"value references {', '.join(wrong)} are not {kind.capitalize()} variables" if wrong else ""

    def set(self, vr: int, value) -> None:
        """Set one variable, by the FMI rules of its causality and the instance's mode."""
        var = self.variables[vr]
        if var.causality == "output":
            return self.misuse("fmi2Set", f"{var.name} is an output and cannot be set; value {value!r} ignored")
        if var.causality == "parameter" and self.frozen:
            return self.misuse("fmi2Set", f"{var.name} is a fixed parameter and cannot be set after "
                                          f"initialization; value {value!r} ignored")
        if value is None:                       # a NULL fmi2String
            return self.misuse("fmi2SetString", f"{var.name} was given a NULL string")
        self.values[vr] = value
        self.stale = self.stale or var.causality == "parameter"

    def non_finite_input(self, inputs: slice) -> str:
        """A message naming the first non-finite input in ``inputs``, or '' if all are finite."""
        if math.isfinite(sum(self.values[inputs])):     # the step path: one test for all
            return ""
        for vr in range(inputs.start, inputs.stop):
            value = self.values[vr]
            if not math.isfinite(value):
                return f"input {self.variables[vr].name} = {value!r} is not allowed: a finite number"
        return ""

    def range_problems(self) -> list[str]:
        """The parameters outside their declared [min, max], each naming value and range."""
        return [problem for vr, var in enumerate(self.variables)
                if var.causality == "parameter" and var.min is not None
                for problem in [range_problem(var.name, self.values[vr], var.min, var.max, var.unit)] if problem]

    # -- Life cycle ------------------------------------------------------------------------
    def initial_outputs(self) -> None:
        """The outputs of the current parameters (``slave.start()``), if not yet computed."""
        if self.stale:
            self.stale = False
            problems = self.range_problems()
            try:
                problems += self.slave.start()
            except Exception as error:         # e.g. a design file that cannot be read
                problems.append(f"the FMU could not start ({type(error).__name__}: {error})")
            self.problems = list(dict.fromkeys(problems))   # a rule checked twice is said once

    def exit_initialization(self) -> None:
        """End initialization: parameters become fixed. Their problems, if any, are logged
        as fmi2Error messages and refuse every later step."""
        self.initial_outputs()
        self.frozen = True
        self.mode = STEP_MODE
        for problem in self.problems:
            self.log_error(problem)
        self.refusal = "; ".join(self.problems)
        self._update()

    def step_problem(self, time: float, step: float) -> str:
        """Why a step (time, step) cannot be taken ('' if it can); sets `substeps`.

        The slave's class may declare ``max_step`` [s] and ``step_multiple`` [s] (the
        step must then be an integer multiple of it, taken in that many sub-steps).
        """
        slave = type(self.slave)
        if not (math.isfinite(time) and math.isfinite(step) and step > 0.0):
            return (f"fmi2DoStep(t = {time!r}, h = {step!r}) is not allowed: finite t and a "
                    f"finite step h > 0")
        if abs(time - self.next_time) > 1e-9 * max(1.0, abs(self.next_time)):
            return (f"the step starts at t = {time!r} s and the last one ended at {self.next_time!r} s: "
                    f"FMI 2.0 needs each step to start where the last ended")
        max_step = getattr(slave, "max_step", math.inf)
        if step > max_step:
            return f"step size h = {step!r} s is not allowed: at most {max_step:g} s"
        multiple = getattr(slave, "step_multiple", None)
        if multiple:
            n = round(step / multiple)
            if n < 1 or abs(step - n * multiple) > 1e-6 * multiple:
                return (f"step size h = {step!r} s is not allowed: an integer multiple of "
                        f"{multiple:g} s (the step the FMU is discretised for), at most {max_step:g} s")
            self.substeps = n
        self.step = step
        return ""

    # -- FMU state -------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """The values, one array per FMI type (`_STATE_KINDS`), the mode, the flags and
        the time (copies)."""
        v = self.values
        state = {kind: np.array([v[vr] for vr in self.kinds[kind]], dtype=dtype)
                 for kind, (_, dtype) in _STATE_KINDS.items()}
        state.update(initialized=np.array(self.frozen), refusal=np.array(self.refusal),
                     state_refusal=np.array(self.state_refusal), error=np.array(self.error),
                     terminated=np.array(self.mode == TERMINATED),
                     time=np.array([self.start_time, self.next_time], dtype=float))
        return state

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Back to a `state` of this table (checked by `state_problem` first)."""
        for kind, vrs in self.kinds.items():
            for vr, value in zip(vrs, state[kind].tolist()):
                self.values[vr] = value
        self.frozen = bool(state["initialized"])
        self.stale = not self.frozen       # before initialization: outputs from start() again
        if self.frozen:
            self.mode = TERMINATED if bool(state["terminated"]) else STEP_MODE
        self.refusal = str(state["refusal"])
        self.state_refusal = str(state["state_refusal"])
        self.error = str(state["error"])
        self.start_time, self.next_time = state["time"].tolist()
        self.step, self._last_refusal = math.nan, ""
        self._update()

    def state_problem(self, state: dict[str, np.ndarray]) -> str:
        """Why this table cannot take the values and flags of `state` ('' if it can)."""
        for kind, vrs in self.kinds.items():
            a = state.get(kind)
            expected = _STATE_KINDS[kind][1]
            if not (isinstance(a, np.ndarray) and a.shape == (len(vrs),)
                    and a.dtype.kind == np.dtype(expected).kind):
                what = f"{a.dtype}{list(a.shape)}" if isinstance(a, np.ndarray) else "missing"
                return (f"its {kind} values are {what}; this FMU has {len(vrs)} "
                        f"{np.dtype(expected).name} values")
        for flag in ("initialized", "refusal", "state_refusal", "error", "terminated"):
            if not (isinstance(state.get(flag), np.ndarray) and state[flag].shape == ()):
                return f"its flag {flag!r} is missing or not a scalar"
        times = state.get("time")
        if not (isinstance(times, np.ndarray) and times.shape == (2,) and times.dtype.kind == "f"
                and np.isfinite(times).all()):
            return "its time is missing or not two finite numbers"
        initialized = bool(state["initialized"])
        if initialized and not self.frozen:
            return ("it was taken after exitInitializationMode and this instance is not "
                    "initialized yet: initialize it, with the same parameters, first")
        if not initialized and self.frozen:
            return ("it was taken before exitInitializationMode and this instance is "
                    "initialized: such a state can be set only before initialization")
        if initialized:
            saved = {vr: value for kind, vrs in self.kinds.items()
                     for vr, value in zip(vrs, state[kind].tolist())}
            for vr, var in enumerate(self.variables):
                ours, theirs = self.values[vr], saved[vr]
                if var.causality == "parameter" and not (ours == theirs or ours != ours and theirs != theirs):
                    return (f"it was taken with {var.name} = {theirs!r} and this instance has "
                            f"{var.name} = {ours!r}: initialize it with the same parameters")
        return ""


# The entry points every slave shares, given to it by the `slave` decorator. None lets
# an exception out (pythonfmu would make it fmi2Fatal).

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
    u = table.values[table.input_slice]
    # The step path: one test in the usual case. A host's time may differ from the end of
    # the last step by rounding (t = k h against (k - 1) h + h): within 1e-9 s it goes on.
    if (table.blocked or step_size != table.step or not -1e-9 <= current_time - table.next_time <= 1e-9
            or not math.isfinite(sum(u))):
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
    if not math.isfinite(sum(y)):
        i = max(range(len(y)), key=lambda i: abs(y[i]) if math.isfinite(y[i]) else math.inf)
        table.misuse(f"fmi2DoStep(t = {current_time!r})",
                     f"output {table.variables[table.output_slice.start + i].name} would be {y[i]!r}: the "
                     f"state is no longer finite (parameters that make the system unstable, or inputs "
                     f"too large); the outputs keep their values of t = {current_time!r}")
        return False
    table.values[table.output_slice] = y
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


def to_xml(slave, model_options=dict()) -> Element:
    """``Fmi2Slave.to_xml`` completed by `complete_model_description`."""
    return complete_model_description(Fmi2Slave.to_xml(slave, model_options), slave.table.variables)


# FMU state (pythonfmu's ``_get_fmu_state`` and co., given by `slave`). The slave provides
# ``runtime_state() -> dict[str, ndarray]`` (copies) and ``restore_runtime(state)``, its
# runtime objects' internal state.

def _identity(slave) -> dict[str, np.ndarray]:
    """What a state must match: the model, its build (the guid of the modelDescription.xml
    next to the resources; pythonfmu's own ``slave.guid`` is new in every instance) and a
    fingerprint of the variables (names, causalities, types)."""
    table = slave.table
    if getattr(table, "identity", None) is None:
        guid = ""
        try:
            guid = parse(Path(slave.resources).parent / "modelDescription.xml").getroot().get("guid", "")
        except Exception:            # no modelDescription.xml where expected: check the rest
            pass
        interface = hashlib.sha256(repr([(v.name, v.causality, _pythonfmu_type(v.start).__name__)
                                         for v in table.variables]).encode()).hexdigest()[:16]
        table.identity = {"model": np.array(type(slave).__name__), "guid": np.array(guid),
                          "interface": np.array(interface)}
    return table.identity


def get_fmu_state(slave) -> dict[str, np.ndarray]:
    """``Fmi2Slave._get_fmu_state``: the slave's whole state as named arrays (copies).

    pythonfmu keeps the returned object as the fmi2FMUstate (fmi2FreeFMUstate releases it).
    """
    try:
        state = {"format": np.array(STATE_FORMAT), "version": np.array(STATE_VERSION), **_identity(slave),
                 **slave.table.state()}
        state.update((f"runtime.{key}", value) for key, value in slave.runtime_state().items())
        return state
    except Exception as error:
        slave.table.crash("fmi2GetFMUstate", error)
        return _refused(f"fmi2GetFMUstate failed ({type(error).__name__}: {error})")


def _runtime_part(state) -> dict[str, np.ndarray]:
    return {key[len("runtime."):]: value for key, value in state.items() if key.startswith("runtime.")}


def _text(state, key: str) -> str:
    value = state.get(key)
    return str(value.item()) if isinstance(value, np.ndarray) and value.shape == () else ""


def state_problem(slave, state) -> str:
    """Why `state` cannot be set into `slave` ('' if it can); never raises."""
    try:
        if not isinstance(state, dict):
            return f"it is a {type(state).__name__}, not an FMU state of this project"
        if "refused" in state:                     # made by fmu_state_from_bytes
            return _text(state, "refused")
        if _text(state, "format") != STATE_FORMAT:
            return f"it is not an FMU state in this project's format ({STATE_FORMAT!r})"
        if _text(state, "version") != str(STATE_VERSION):
            return (f"its format version is {_text(state, 'version')!r}; this FMU reads "
                    f"version {STATE_VERSION}")
        ours = {key: str(value) for key, value in _identity(slave).items()}
        if _text(state, "model") != ours["model"]:
            return f"it is a state of {_text(state, 'model')!r}, not of {ours['model']!r}"
        if _text(state, "interface") != ours["interface"]:
            return f"it was taken from a {ours['model']} with other variables"
        if ours["guid"] and _text(state, "guid") and _text(state, "guid") != ours["guid"]:
            return (f"it was taken from another build of {ours['model']} (guid "
                    f"{_text(state, 'guid')}; this FMU's is {ours['guid']})")
        problem = slave.table.state_problem(state)
        if problem:
            return problem
        expected, given = slave.runtime_state(), _runtime_part(state)
        for key in sorted(set(expected) | set(given)):
            a, b = expected.get(key), given.get(key)
            if a is None or not isinstance(b, np.ndarray) or a.shape != b.shape or a.dtype != b.dtype:
                what = f"{b.dtype}{list(b.shape)}" if isinstance(b, np.ndarray) else "missing"
                want = f"{a.dtype}{list(a.shape)}" if a is not None else "none"
                return f"its internal state {key!r} is {what}; this instance's is {want}"
            if b.dtype.kind == "f" and not np.isfinite(b).all():
                return f"its internal state {key!r} is not finite"
        return ""
    except Exception as error:    # a host may pass anything, and nothing here may raise
        return f"it is not a valid FMU state ({type(error).__name__}: {error})"


def set_fmu_state(slave, state) -> None:
    """``Fmi2Slave._set_fmu_state``: back to `state`, or refuse it.

    A refused state changes nothing but the refusal: it is logged with status fmi2Error
    (pythonfmu 0.7 cannot return it) and every later fmi2DoStep is refused (fmi2Discard)
    until a valid state is set, so that a host which misses the message cannot go on
    from the wrong state.
    """
    problem = state_problem(slave, state)
    if not problem:
        before = slave.table.state()
        slave.table.restore(state)
        try:
            slave.restore_runtime(_runtime_part(state))
            return
        except Exception as error:   # values no state of this FMU has (e.g. a step <= 0)
            slave.table.restore(before)
            problem = f"its internal state cannot be restored ({type(error).__name__}: {error})"
    slave.table.state_refusal = f"FMU state refused: {problem}"
    slave.table._update()
    slave.table.log_error(f"fmi2SetFMUstate: state refused: {problem}; every step is refused until "
                          f"a valid state is set")


def _refused(reason: str) -> dict[str, np.ndarray]:
    return {"refused": np.array(reason)}


def fmu_state_to_bytes(state) -> bytes:
    """``Fmi2Slave._fmu_state_to_bytes`` (pythonfmu calls it on the class: a staticmethod).

    An ``np.savez`` archive of the state's arrays; never raises: an object that is no
    state of this project gives the bytes of a state that carries the reason.
    """
    try:
        if not isinstance(state, dict):
            raise TypeError(f"{type(state).__name__!r} is not a dict of arrays")
        buffer = io.BytesIO()
        np.savez(buffer, allow_pickle=False, **state)
        return buffer.getvalue()
    except Exception as error:
        return fmu_state_to_bytes(_refused(f"fmi2SerializeFMUstate was given no FMU state of this "
                                           f"project ({type(error).__name__}: {error})"))


def fmu_state_from_bytes(data: bytes) -> dict[str, np.ndarray]:
    """``Fmi2Slave._fmu_state_from_bytes`` (called on the class: a staticmethod).

    Reads an archive written by `fmu_state_to_bytes` with ``allow_pickle=False``. Never
    raises (pythonfmu would make it fmi2Fatal) and cannot log (no instance): bytes that
    are no such archive give a state carrying the reason, refused by `set_fmu_state`.
    """
    size = len(data) if isinstance(data, (bytes, bytearray)) else 0   # pythonfmu passes bytes
    try:
        if size > MAX_STATE_BYTES:
            return _refused(f"the {size} bytes given to fmi2DeSerializeFMUstate are more than "
                            f"any state of this project ({MAX_STATE_BYTES} bytes at most)")
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            members = archive.infolist()
        unpacked = sum(m.file_size for m in members)
        if unpacked > MAX_STATE_BYTES or not all(m.filename.endswith(".npy") for m in members):
            return _refused(f"the {size} bytes given to fmi2DeSerializeFMUstate are a zip archive "
                            f"but not a serialized FMU state of this project")
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            return {key: archive[key] for key in archive.files}
    except Exception as error:
        return _refused(f"the {size} bytes given to fmi2DeSerializeFMUstate are not a "
                        f"serialized FMU state of this project ({type(error).__name__}: {error})")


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


def complete_model_description(root: Element, variables: tuple[Variable, ...]) -> Element:
    """Add units and a complete ModelStructure to the XML pythonfmu generated."""
    units = sorted({v.unit for v in variables if v.unit})
    unknown = set(units) - set(BASE_UNITS)
    assert not unknown, f"units without a definition: {unknown}"
    # FMI 2.0 element order: CoSimulation, UnitDefinitions, ..., ModelVariables, ModelStructure.
    unit_defs = Element("UnitDefinitions")
    for name in units:
        unit = SubElement(unit_defs, "Unit", name=name)
        SubElement(unit, "BaseUnit", {k: str(e) for k, e in BASE_UNITS[name].items()})
    position = list(root).index(root.find("CoSimulation")) + 1
    root.insert(position, unit_defs)

    by_name = {v.name: v for v in variables}
    for scalar in root.find("ModelVariables"):
        var = by_name[scalar.get("name")]
        real = scalar.find("Real")
        if real is not None and var.unit:
            real.set("unit", var.unit)
        typed = real if real is not None else scalar.find("Integer")
        for bound in ("min", "max"):
            if typed is not None and getattr(var, bound) is not None:
                typed.set(bound, repr(getattr(var, bound)))

    index = {v.name: i + 1 for i, v in enumerate(variables)}    # 1-based, in XML order
    root.remove(root.find("ModelStructure"))
    structure = SubElement(root, "ModelStructure")
    outputs = [v for v in variables if v.causality == "output"]
    if outputs:
        out_node = SubElement(structure, "Outputs")
        init_node = SubElement(structure, "InitialUnknowns")
        for v in outputs:
            deps = " ".join(str(index[n]) for n in v.depends_on)
            SubElement(out_node, "Unknown", index=str(index[v.name]), dependencies=deps)
            # Initial values are computed from the parameters and the start values of the inputs.
            SubElement(init_node, "Unknown", index=str(index[v.name]))
    return root
