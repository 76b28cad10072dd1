"""One FMU instance for the master: fmpy's FMU2Slave with names, logging and clear errors.

Value references are resolved by name from the model description (never hard-coded:
pythonfmu assigns them in registration order). Every FMI call that does not return
fmi2OK raises `FmuError` naming the FMU, the call, the variables and the time, with the
FMU's own log messages attached.

Two layers, as in FMPy: the life-cycle calls go through fmpy's ``FMU2Slave`` wrappers;
the master's step path calls the library's ``fmi2DoStep``/``fmi2GetReal``/``fmi2SetReal``
directly (`function`) with preallocated ctypes arrays and checks the returned status with
`check` (docs/performance.md).
"""
from __future__ import annotations

import ctypes
import itertools
import logging
import shutil
import weakref
from functools import partial
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, free

log = logging.getLogger(__name__)
#: A C function returning an int, with no declared arguments (`Slave.bound_call`).
_UNTYPED = ctypes.CFUNCTYPE(ctypes.c_int)
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")

#: Live instances by the componentEnvironment their FMU passes back to the logger.
_INSTANCES: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
_KEYS = itertools.count(1)


def _route(env, instance, status, category, message):
    """The one logger of all instances: fmpy's logger proxy (which formats the variadic
    message) keeps a single, process-wide target, so messages are routed to their
    instance by componentEnvironment."""
    slave = _INSTANCES.get(env)
    if slave is None:
        log.warning("%s: [%s] %s", instance.decode(errors="replace"), STATUS[status] if 0 <= status < 6
                    else status, message.decode(errors="replace"))
    else:
        slave._log(status, message)


_LOGGER = fmi2CallbackLoggerTYPE(_route)


class FmuError(RuntimeError):
    """An FMI call failed; the message names the FMU, the call, the variables and the time."""

    def __init__(self, fmu: str, call: str, status: int, time: float | None = None,
                 variables=(), messages=()):
        where = f" at t = {time:.6g} s" if time is not None else ""
        names = f" ({', '.join(variables)})" if variables else ""
        detail = "".join(f"\n  {m}" for m in messages)
        super().__init__(f"{fmu}: {call}{names}{where} returned {STATUS[status] if 0 <= status < 6 else status}"
                         f"{detail}")
        self.fmu, self.call, self.status, self.time = fmu, call, status, time
        self.messages = list(messages)


class Slave:
    """A co-simulation instance of one FMU, addressed by variable names.

    Parameters
    ----------
    path : str or Path
        The .fmu file.
    name : str
        Instance name, used in messages (e.g. "plant").
    unzip_dir : str or Path, optional
        An already extracted copy, to avoid extracting the same FMU again.
    """

    def __init__(self, path, name: str, unzip_dir=None):
        self.path, self.name = Path(path), name
        self.md = read_model_description(str(path))
        self._own_dir = not unzip_dir         # an extraction of our own is removed by close()
        self.unzip_dir = str(unzip_dir) if unzip_dir else extract(str(path))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[str] = []
        self.time = None
        key = next(_KEYS)
        _INSTANCES[key] = self
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _LOGGER
        self._callbacks.componentEnvironment = key
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy   # formats the variadic message
            addLoggerProxy(ctypes.byref(self._callbacks))
        except ImportError:   # pragma: no cover - older fmpy
            pass
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.instantiated = False
        self._reported = 0         # messages up to this index are attached to an error already

    def _log(self, status: int, message: bytes) -> None:
        text = f"[{STATUS[status] if 0 <= status < 6 else status}] {message.decode(errors='replace')}"
        self.messages.append(text)
        (log.warning if status > 0 else log.debug)("%s: %s", self.name, text)

    def vr(self, *names: str) -> list[int]:
        """Value references of the named variables (KeyError lists the known names)."""
        try:
            return [self.variables[n].valueReference for n in names]
        except KeyError as e:
            raise KeyError(f"{self.name} ({self.path.name}) has no variable {e.args[0]!r}; "
                           f"it has {', '.join(self.variables)}") from None

    def causality(self, name: str) -> str:
        """"parameter", "input", "output", ... of a variable (KeyError lists the known names)."""
        self.vr(name)
        return self.variables[name].causality

    def feedthrough(self, output: str) -> set[str]:
        """Names of the variables an output depends on directly (ModelStructure)."""
        unknown = next(u for u in self.md.outputs if u.variable.name == output)
        return {v.name for v in unknown.dependencies}

    def bound_call(self, name: str, *args):
        """The library's FMI function ``name`` (e.g. "fmi2DoStep") on this instance, as a
        call without arguments: the step path's form of an FMI call.

        ``args`` follow the instance argument and are converted once to the C types of
        fmpy's prototype; ctypes objects (arrays, a ``c_double`` the caller updates) are
        passed as they are. The call goes through a pointer without a prototype, which
        skips ctypes' conversion of every argument on every call (0.1-0.5 us of the
        1-1.7 us an FMI call into a pythonfmu FMU costs, docs/performance.md). Pass the
        returned status to `check`.
        """
        function = getattr(self.fmu.dll, name)
        typed = [a if isinstance(a, (t, ctypes.Array)) else t(a)
                 for a, t in zip((self.fmu.component, *args), function.argtypes, strict=True)]
        return partial(_UNTYPED(ctypes.cast(function, ctypes.c_void_p).value), *typed)

    def check(self, status: int, call: str, time: float | None = None, variables=()) -> None:
        """Raise `FmuError` if a status returned by `bound_call` is worse than fmi2Warning."""
        if status == 1:
            log.warning("%s: %s at t = %.6g s returned warning", self.name, call, time)
        elif status:
            raise self._error(call, status, time, variables)

    def _error(self, call, status, time, variables=()) -> FmuError:
        messages, self._reported = self.messages[self._reported:], len(self.messages)
        return FmuError(self.name, call, status, time, variables, messages)

    def _call(self, call: str, function, *args, variables=()):
        try:
            return function(*args)
        except FMICallException as e:
            raise self._error(call, e.status, self.time, variables) from None

    # Life cycle -----------------------------------------------------------------
    def instantiate(self, start_time: float = 0.0, stop_time: float | None = None) -> None:
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception:
            raise FmuError(self.name, "fmi2Instantiate", 3, None, (), self.messages) from None
        self.instantiated = True
        self.time = start_time
        self._call("fmi2SetupExperiment", self.fmu.setupExperiment, None, start_time, stop_time)

    def enter_initialization(self) -> None:
        self._call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)

    def exit_initialization(self) -> None:
        """Leave initialization; parameters the FMU refused raise `FmuError` here.

        The project's pythonfmu FMUs cannot return fmi2Error (docs/fmus.md): they log the
        refusal with status fmi2Error, which this call turns into the error it stands for.
        """
        n = len(self.messages)
        self._call("fmi2ExitInitializationMode", self.fmu.exitInitializationMode)
        errors = [m for m in self.messages[n:] if m.startswith(("[error]", "[fatal]"))]
        if errors:
            self._reported = len(self.messages)
            raise FmuError(self.name, "fmi2ExitInitializationMode", 3, self.time, (), errors)

    def set_start_values(self, values: dict) -> None:
        """Set parameters or inputs by name, each with the setter of its type.

        Raises
        ------
        KeyError
            For an unknown name (the message lists the known ones).
        ValueError
            For a variable that is neither a parameter nor an input.
        """
        for name, value in values.items():
            if self.causality(name) not in ("parameter", "input"):
                raise ValueError(f"{self.name} ({self.path.name}): {name} is {self.causality(name)} "
                                 f"and cannot be set; settable: parameters and inputs")
            kind = self.variables[name].type
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}[kind]
            cast = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[kind]
            self._call(f"fmi2Set{kind}", setter, self.vr(name), [cast(value)], variables=(name,))

    def do_step(self, time: float, step: float) -> None:
        self.time = time
        self._call("fmi2DoStep", self.fmu.doStep, time, step)

    def close(self) -> None:
        """Terminate (if instantiated), free the instance and unload the library; safe to
        call after any error, and more than once."""
        if self.instantiated:
            self.instantiated = False
            try:
                self.fmu.terminate()
            except FMICallException as e:
                log.warning("%s: fmi2Terminate returned %s", self.name, STATUS[e.status])
            self.fmu.freeInstance()          # also unloads the library
        elif self.fmu is not None:
            self.fmu.freeLibrary()
        self.fmu = None
        if self._own_dir:
            shutil.rmtree(self.unzip_dir, ignore_errors=True)
            self._own_dir = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
