"""FMI plumbing shared by the project's pythonfmu slaves, so that each slave stays a thin adapter.

A slave declares its interface as a tuple of `Variable` (data), registered in that
order: parameters, then inputs, then outputs, so each group has contiguous value
references and the step path reads and writes plain list slices.

`VariableTable` holds every value in one list indexed by value reference; the slaves'
``get_real``/``set_real`` use it directly instead of pythonfmu's per-variable lambdas
(the 1 ms step path). `complete_model_description` adds what pythonfmu 0.7 does not
write: units (UnitDefinitions and ``unit`` attributes) and a complete ModelStructure
(Outputs with their dependencies, InitialUnknowns).

Errors: pythonfmu 0.7 reports every Python exception as fmi2Fatal, after which the host
may only free the instance, and its clean-up of the exception releases the instance's
Python objects twice. So nothing here raises at run time. A refused value is logged
through the FMI logger with status fmi2Error, naming the variable, its value and what is
allowed; bad parameters, found at exitInitializationMode, put the instance in a refused
state in which every fmi2DoStep returns fmi2Discard with the same message; a non-finite
input refuses that step with fmi2Discard (docs/fmus.md).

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

import hashlib
import io
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree.ElementTree import Element, SubElement, parse

import numpy as np

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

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
    empty means it depends on the state only (no direct feedthrough).
    """

    name: str
    causality: str                 # "parameter" | "input" | "output"
    start: float | int | bool | str
    unit: str
    description: str
    depends_on: tuple[str, ...] = ()


_TYPES = ((bool, Boolean), (int, Integer), (float, Real), (str, String))   # bool before int


def _pythonfmu_type(start):
    return next(cls for t, cls in _TYPES if isinstance(start, t))


#: The FMU state's format: its name and version travel in every state.
STATE_FORMAT, STATE_VERSION = "semiactive-fmu-state", 1
#: Serialized states larger than this are refused unread (the project's take 3 to 6 kB).
MAX_STATE_BYTES = 1 << 20
#: The table's values in a state: one array per FMI type, in value-reference order.
_STATE_KINDS = {"real": (Real, np.float64), "integer": (Integer, np.int64),
                "boolean": (Boolean, np.bool_), "string": (String, np.str_)}


class VariableTable:
    """The values of a slave's variables in one list indexed by value reference.

    Parameters may be set only before `exit_initialization` (exitInitializationMode);
    outputs never by the master. Until then the outputs are those of the current
    parameters (FMI 2.0 InitialUnknowns): the first fmi2GetReal after a parameter changed
    has the slave's ``start()`` build its runtime objects and publish their initial
    outputs; ``start()`` returns the parameters' problems, [] if they are usable.
    """

    def __init__(self, slave, variables: tuple[Variable, ...]):
        self.slave = slave
        self.variables = variables
        self.values = [v.start for v in variables]
        self.index = {v.name: i for i, v in enumerate(variables)}
        self.frozen = False
        self.stale = True          # the outputs are not yet those of the current parameters
        self.problems: list[str] = []   # what start() found wrong with the parameters
        self.refusal = ""          # why the parameters were refused, '' if they were accepted
        self.state_refusal = ""    # why the last fmi2SetFMUstate was refused, '' if it was not
        self.kinds = {kind: [i for i, v in enumerate(variables) if _pythonfmu_type(v.start) is cls]
                      for kind, (cls, _) in _STATE_KINDS.items()}
        self.real = frozenset(i for i, v in enumerate(variables) if _pythonfmu_type(v.start) is Real)
        self.inputs = frozenset(i for i, v in enumerate(variables) if v.causality == "input")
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

    def group(self, causality: str) -> slice:
        """The contiguous value-reference range of one causality."""
        vrs = [i for i, v in enumerate(self.variables) if v.causality == causality]
        assert vrs == list(range(vrs[0], vrs[-1] + 1)), f"{causality} variables are not contiguous"
        return slice(vrs[0], vrs[-1] + 1)

    def __getitem__(self, name: str):
        return self.values[self.index[name]]

    def set(self, vr: int, value) -> None:
        var = self.variables[vr]
        if var.causality == "output" or (var.causality == "parameter" and self.frozen):
            what = "an output" if var.causality == "output" else "a fixed parameter after initialization"
            self.slave.log(f"{var.name} is {what} and cannot be set; value {value!r} ignored",
                           Fmi2Status.error)
            return
        self.values[vr] = value
        self.stale = self.stale or var.causality == "parameter"

    def _not_real(self, vrs) -> bool:
        wrong = sorted(set(vrs) - self.real)
        if wrong:
            self.slave.log(f"value references {wrong} are not Real variables", Fmi2Status.error)
        return bool(wrong)

    def non_finite_input(self, inputs: slice) -> str:
        """A message naming the first non-finite input in ``inputs``, or '' if all are finite."""
        if math.isfinite(sum(self.values[inputs])):     # the step path: one test for all
            return ""
        for vr in range(inputs.start, inputs.stop):
            value = self.values[vr]
            if not math.isfinite(value):
                return f"input {self.variables[vr].name} = {value!r} is not allowed: a finite number"
        return ""

    def initial_outputs(self) -> None:
        """The outputs of the current parameters (``slave.start()``), if not yet computed."""
        if self.stale:
            self.problems = self.slave.start()
            self.stale = False

    def exit_initialization(self) -> None:
        """End initialization: parameters become fixed. Their problems, if any, are logged
        as fmi2Error messages and refuse every later step."""
        self.initial_outputs()
        self.frozen = True
        for problem in self.problems:
            self.slave.log(problem, Fmi2Status.error)
        self.refusal = "; ".join(self.problems)

    def step_inputs(self, time: float, inputs: slice) -> list | None:
        """The values of ``inputs`` for the step starting at ``time``, or None if the step
        must be refused (`step_refusal` logs why). The step path: one test in the usual case."""
        u = self.values[inputs]
        if not (self.refusal or self.state_refusal) and math.isfinite(sum(u)):
            return u
        self.step_refusal(time, inputs)
        return None

    def step_refusal(self, time: float, inputs: slice | None = None) -> str:
        """Why the step starting at ``time`` must be refused ('' if it may run); logged."""
        problem = (self.refusal and f"parameters refused at initialization: {self.refusal}"
                   or self.state_refusal)
        if not problem and inputs is not None:
            problem = self.non_finite_input(inputs)
        if problem:
            self.slave.log(f"t = {time}: {problem}; step refused", Fmi2Status.error)
        return problem

    def state(self) -> dict[str, np.ndarray]:
        """The values, one array per FMI type (`_STATE_KINDS`), and the flags (copies)."""
        v = self.values
        state = {kind: np.array([v[vr] for vr in self.kinds[kind]], dtype=dtype)
                 for kind, (_, dtype) in _STATE_KINDS.items()}
        state.update(initialized=np.array(self.frozen), refusal=np.array(self.refusal),
                     state_refusal=np.array(self.state_refusal))
        return state

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Back to a `state` of this table (checked by `state_problem` first)."""
        for kind, vrs in self.kinds.items():
            for vr, value in zip(vrs, state[kind].tolist()):
                self.values[vr] = value
        self.frozen = bool(state["initialized"])
        self.stale = not self.frozen       # before initialization: outputs from start() again
        self.refusal = str(state["refusal"])
        self.state_refusal = str(state["state_refusal"])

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
        for flag in ("initialized", "refusal", "state_refusal"):
            if not (isinstance(state.get(flag), np.ndarray) and state[flag].shape == ()):
                return f"its flag {flag!r} is missing or not a scalar"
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


# Methods every slave shares, given to it by the `slave` decorator.

def exit_initialization_mode(slave) -> None:
    """``Fmi2Slave.exit_initialization_mode``: `VariableTable.exit_initialization`."""
    slave.table.exit_initialization()


def get_real(slave, vrs) -> list[float]:
    """``Fmi2Slave.get_real`` on the slave's `VariableTable` (``slave.table``); before
    initialization has ended, the outputs of the current parameters."""
    table = slave.table
    if vrs != table.checked_get:         # a host asks for the same references every step
        if not table.real.issuperset(vrs) and table._not_real(vrs):
            return [math.nan] * len(vrs)
        table.checked_get = vrs
    if table.stale and not table.frozen:
        table.initial_outputs()
    v = table.values
    return [v[vr] for vr in vrs]


def set_real(slave, vrs, values) -> None:
    """``Fmi2Slave.set_real`` on the slave's `VariableTable`."""
    table = slave.table
    if vrs == table.checked_set or table.inputs.issuperset(vrs):   # the step path: inputs
        table.checked_set = vrs                                      # need no moment check
        v = table.values
        for vr, value in zip(vrs, values):
            v[vr] = value
    elif not table._not_real(vrs):
        for vr, value in zip(vrs, values):
            table.set(vr, value)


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
    state = {"format": np.array(STATE_FORMAT), "version": np.array(STATE_VERSION), **_identity(slave),
             **slave.table.state()}
    state.update((f"runtime.{key}", value) for key, value in slave.runtime_state().items())
    return state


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
    slave.log(f"fmi2SetFMUstate: state refused: {problem}; every step is refused until "
              f"a valid state is set", Fmi2Status.error)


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
    """Class decorator: the methods every slave of the project shares.

    ``get_real``/``set_real`` on the slave's `VariableTable` (``cls().table``),
    ``exit_initialization_mode``, ``to_xml`` (the completed modelDescription) and the FMU
    state hooks. A decorator, not a mixin: pythonfmu finds the slave class by a class
    statement whose only base is ``Fmi2Slave``. The slave provides ``table``, ``start()``
    (`VariableTable`), ``runtime_state()`` and ``restore_runtime(state)``.
    """
    cls.get_real, cls.set_real, cls.to_xml = get_real, set_real, to_xml
    cls.exit_initialization_mode = exit_initialization_mode
    cls._get_fmu_state, cls._set_fmu_state = get_fmu_state, set_fmu_state
    cls._fmu_state_to_bytes = staticmethod(fmu_state_to_bytes)
    cls._fmu_state_from_bytes = staticmethod(fmu_state_from_bytes)
    return cls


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
