"""The variables of a slave and the instance's FMI state: `Variable`, `VariableTable`
(semiactive.fmi's docstring says how the pieces fit)."""
from __future__ import annotations

import ctypes
import math
import re
import sys
from dataclasses import dataclass

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from ..parameters import range_problem


@dataclass(frozen=True)
class Variable:
    """One FMI scalar variable: its type is that of ``start``.

    ``depends_on`` lists the inputs an output depends on directly (FMI ModelStructure);
    empty means it depends on the state only (no direct feedthrough). ``min`` and
    ``max`` (Real and Integer parameters, both or neither) are the allowed range:
    declared in the model description and enforced by the setter (a value outside is
    not set, `VariableTable.set`) and again at exitInitializationMode. ``allowed`` (String
    parameters) are its values, refused by the setter otherwise; FMI 2.0 cannot declare
    them in the model description, so the description should list them.
    """

    name: str
    causality: str                 # "parameter" | "input" | "output"
    start: float | int | bool | str
    unit: str
    description: str
    depends_on: tuple[str, ...] = ()
    min: float | None = None
    max: float | None = None
    allowed: tuple[str, ...] = ()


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

#: A step may start this fraction of its size h away from where the last one ended
#: (absolute: h / 1000 at any t). Hosts round their times: t_k = k h and t_k-1 + h differ
#: by an ulp or two of t (t * 2.2e-16), below h / 1000 up to t = 4.5e9 s (140 years) at
#: h = 1 ms; a real gap or overlap (a step skipped or taken twice) is a whole step. The
#: inputs are held over a step, so a start h / 1000 off changes nothing the FMU computes.
#: (Relative to t, as before, it let a step skip 0.5 s at t = 1e9.)
TIME_TOLERANCE = 1e-3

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
        # The logger found is the loader's, which doubles '%' for the host (its printf format).
        self._log(self._environment, self._name, 3, b"logStatusError", message.encode())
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
        self.slack = 0.0           # TIME_TOLERANCE * step: how far a step's start may be off
        self._last_refusal = ""    # a refusal repeated step after step is logged once
        self.kinds = {kind: [i for i, v in enumerate(variables) if _pythonfmu_type(v.start) is cls]
                      for kind, (cls, _) in _STATE_KINDS.items()}
        self.kind_of = [next(k for k, (cls, _) in _STATE_KINDS.items() if _pythonfmu_type(v.start) is cls)
                        for v in variables]
        self.inputs = frozenset(i for i, v in enumerate(variables) if v.causality == "input")
        self.input_slice = self.group("input") if self.inputs else slice(0, 0)
        self.output_slice = self.group("output")
        # The last value references found to be Real (get) and inputs (set): the step
        # path compares a list instead of testing every reference again; and how it reads
        # and writes them (`entry._access`: a slice of a contiguous run; else an itemgetter, or
        # one by one).
        self.checked_get: list[int] = []
        self.checked_set: list[int] = []
        self.get_run: slice | None = slice(0, 0)
        self.set_run: slice | None = slice(0, 0)
        self.get_items = None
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
        unknown = [vr & 0xFFFFFFFF for vr in vrs if not 0 <= vr < n]   # pythonfmu passes them as C ints
        if unknown:
            return f"value references {unknown} are unknown: this FMU has 0 to {n - 1}"
        wrong = [f"{vr} ({self.variables[vr].name}, {self.kind_of[vr].capitalize()})"
                 for vr in vrs if self.kind_of[vr] != kind]
        return f"value references {', '.join(wrong)} are not {kind.capitalize()} variables" if wrong else ""

    def set(self, vr: int, value) -> None:
        """Set one variable, by the FMI rules of its causality and the instance's mode and
        its own (``min``/``max``, ``allowed``): a value they refuse is a misuse, not stored."""
        var = self.variables[vr]
        if var.causality == "output":
            return self.misuse("fmi2Set", f"{var.name} is an output and cannot be set; value {value!r} ignored")
        if var.causality == "parameter" and self.frozen:
            return self.misuse("fmi2Set", f"{var.name} is a fixed parameter and cannot be set after "
                                          f"initialization; value {value!r} ignored")
        if value is None:                       # a NULL fmi2String
            return self.misuse("fmi2SetString", f"{var.name} was given a NULL string")
        # A value the variable's own rule refuses is refused here, where the host sees it
        # (fmi2Error through the loader), not first at initialization.
        problem = (range_problem(var.name, value, var.min, var.max, var.unit) if var.min is not None
                   else f"{var.name} = {value!r} is not allowed: one of {', '.join(var.allowed)}"
                   if var.allowed and value not in var.allowed else "")
        if problem:
            return self.misuse(f"fmi2Set{self.kind_of[vr].capitalize()}",
                               f"{problem}; the value is not set ({var.name} keeps {self.values[vr]!r})")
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
        # next_time is the host's own time + step of the last step: nothing accumulates here.
        if not abs(time - self.next_time) <= TIME_TOLERANCE * step:
            return (f"the step starts at t = {time!r} s and the last one ended at {self.next_time!r} s: "
                    f"FMI 2.0 needs each step to start where the last ended (to {TIME_TOLERANCE:g} of "
                    f"the step, {TIME_TOLERANCE * step:g} s)")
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
        self.step, self.slack = step, TIME_TOLERANCE * step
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


