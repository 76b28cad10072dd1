"""FMU state: get, set, serialize (semiactive.fmi's docstring, docs/fmus.md "FMU state")."""
from __future__ import annotations

import hashlib
import io
import zipfile
from pathlib import Path
from xml.etree.ElementTree import parse

import numpy as np

from .table import MAX_STATE_BYTES, STATE_FORMAT, STATE_VERSION, _pythonfmu_type

#: Every field a state of this project has but the ``runtime.*`` ones, with its dtype
#: kinds (numpy's: U text, i/u integer, f float, b bool). Their shapes are checked where
#: they are compared with the instance (`VariableTable.state_problem`, `state_problem`).
_FIELDS = {"format": "U", "version": "iu", "model": "U", "guid": "U", "interface": "U", "real": "f",
           "integer": "iu", "boolean": "b", "string": "U", "initialized": "b", "refusal": "U",
           "state_refusal": "U", "error": "U", "terminated": "b", "time": "f", "refused": "U"}
#: The dtype kinds a ``runtime.*`` field may have: numbers.
_RUNTIME_KINDS = "biuf"


def field_problem(state: dict) -> str:
    """Why the fields of ``state`` are not those of a state of this project ('' if they
    are): each a numpy array of its dtype kind (`_FIELDS`; ``runtime.*``: numbers), no
    other field, and every text encodable as UTF-8 (a lone surrogate, which bytes from a
    host can carry, cannot go back to the host: pythonfmu 0.7's getString then
    dereferences NULL). Keys and texts are shown with `ascii`, whatever they hold."""
    for key, value in state.items():
        if not isinstance(key, str):
            return f"it has a field named {key!r}; a state of this project names its fields by text"
        kinds = _FIELDS.get(key, _RUNTIME_KINDS if key.startswith("runtime.") else None)
        if kinds is None:
            return f"it has a field {ascii(key)} that no state of this project has"
        if not isinstance(value, np.ndarray):
            return f"its field {ascii(key)} is a {type(value).__name__}, not an array"
        if value.dtype.kind not in kinds:
            return (f"its field {ascii(key)} is {value.dtype}{list(value.shape)}; this project's is of dtype "
                    f"kind {' or '.join(kinds)}")
        if value.dtype.kind == "U":
            for text in value.ravel().tolist():
                try:
                    text.encode("utf-8")
                except UnicodeEncodeError as error:
                    return (f"its field {ascii(key)} holds the text {ascii(text)[:80]}, which is not valid "
                            f"Unicode ({error.reason} at {error.start}): no UTF-8 string can carry it")
    return ""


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
        problem = field_problem(state)             # first: nothing below may read a bad field
        if problem:
            return problem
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

