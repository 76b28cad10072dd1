"""One FMU instance for the master: fmpy's FMU2Slave with names, logging and clear errors.

Value references are resolved by name from the model description (never hard-coded:
pythonfmu assigns them in registration order). Every FMI call that does not return
fmi2OK raises `FmuError` naming the FMU, the call, the variables and the time, with the
FMU's own log messages attached.

Two layers, as in FMPy: the life-cycle calls go through fmpy's ``FMU2Slave`` wrappers;
the master's step path calls the library's ``fmi2DoStep``/``fmi2GetReal``/``fmi2SetReal``
directly (`function`) with preallocated ctypes arrays and checks the returned status with
`check` (docs/performance.md).

The compliance checker (harness/check/) runs its instances on the same class, with what
a checker needs and the master does not: `try_call` returns the status instead of
raising, `journal` collects the messages of several instances in the order logged,
`count_memory` counts the memory callbacks, `release` frees an instance without
unloading its library.
"""
from __future__ import annotations

import ctypes
import itertools
import logging
import os
import shutil
import weakref
import zipfile
import zlib
from functools import partial
from pathlib import Path

import fmpy
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)

from harness.engine.fmi2 import SETTABLE, settable_before_initialization

log = logging.getLogger(__name__)
#: A C function returning an int, with no declared arguments (`Slave.bound_call`).
_UNTYPED = ctypes.CFUNCTYPE(ctypes.c_int)
#: The names of the FMI 2.0 status codes fmi2OK (0) to fmi2Pending (5).
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")

#: A start value's type check (`Slave.start_value_problem`) and its words, by FMI type: a
#: Real takes any number (TOML's ``2500`` is an integer), an Integer a whole number; bool
#: is an int in Python, and is refused for both.
_TYPE_OK = {
    "Real": lambda x: isinstance(x, (int, float)) and not isinstance(x, bool),
    "Integer": lambda x: isinstance(x, int) and not isinstance(x, bool) or isinstance(x, float) and x.is_integer(),
    "Boolean": lambda x: isinstance(x, bool),
    "String": lambda x: isinstance(x, str),
    "Enumeration": lambda x: False,
}
_TYPE_WORDS = {"Real": "a number (a Real)", "Integer": "a whole number (an Integer)",
               "Boolean": "true or false (a Boolean)", "String": "a string (a String)",
               "Enumeration": "none: the harness sets no Enumeration"}


class StartValueError(ValueError):
    """A start value an FMU cannot take (`Slave.start_value_problem`).

    Attributes
    ----------
    component, variable : str
        The component's name in the system and the variable's.
    problem, allowed : str
        What is wrong, and what the variable allows.
    """

    def __init__(self, slave: "Slave", variable: str, problem: str, allowed: str):
        super().__init__(f"{slave.name}.{variable} ({slave.path.name}): {problem}; allowed: {allowed}")
        self.component, self.variable, self.problem, self.allowed = slave.name, variable, problem, allowed


#: Bytes of an FMU's modelDescription.xml read at most: far above real ones (kB to tens
#: of MB), far below what fills the memory.
MAX_DESCRIPTION_BYTES = 256 * 2**20
#: What the harness runs, for the errors of `read_description`.
FMU_ALLOWED = "an FMI 2.0 co-simulation FMU (a zip archive with an FMI 2.0 modelDescription.xml)"


class FmuFileError(ValueError):
    """A file that is not an FMU the harness can run: not a zip archive, no or a bad
    modelDescription.xml, another FMI version than 2.0, no co-simulation, no binary for
    this platform or one that does not load.

    Attributes
    ----------
    path : str
        The file as the user knows it (an archive member: ``"x.ssp: resources/Road.fmu"``).
    component : str or None
        The component of the system whose FMU it is.
    element, problem, allowed : str
        The part of the FMU (``"(file)"``, ``"modelDescription.xml"``, a binary's member
        name), what is wrong with it, what is allowed.
    """

    def __init__(self, path, component: str | None, element: str, problem: str, allowed: str = FMU_ALLOWED):
        who = f" (component {component})" if component else ""
        super().__init__(f"{path}{who}: {element}: {problem}; allowed: {allowed}")
        self.path, self.component, self.element, self.problem, self.allowed = \
            str(path), component, element, problem, allowed

    def named(self, path: str) -> "FmuFileError":
        """The same error, the file named ``path`` (e.g. the member of an archive it came from)."""
        return FmuFileError(path, self.component, self.element, self.problem, self.allowed)


def binary_member(md) -> str:
    """The archive member of the co-simulation binary for this platform, e.g.
    ``binaries/linux64/Road.so``."""
    return f"binaries/{fmpy.platform}/{md.coSimulation.modelIdentifier}{fmpy.sharedLibraryExtension}"


def read_description(path, component: str | None = None, binary: bool = False):
    """The model description of the FMU ``path`` (fmpy's, validated against the FMI 2.0
    schema), once the file is an FMI 2.0 co-simulation FMU: a zip archive whose
    modelDescription.xml is at most `MAX_DESCRIPTION_BYTES`, well-formed without a
    DOCTYPE (which could declare entities: no entity is expanded), of ``fmiVersion``
    2.0, with ``CoSimulation``; with ``binary``, also with the binary for this platform.

    Raises
    ------
    FmuFileError
        Naming the file, ``component`` (the system's name for it, if given), the part of
        the FMU and the reason.
    """
    from lxml import etree

    def error(element, problem, allowed=FMU_ALLOWED):
        return FmuFileError(path, component, element, problem, allowed)

    md_file = "modelDescription.xml"
    try:
        with zipfile.ZipFile(path) as z:
            members = set(z.namelist())
            if md_file not in members:
                raise error(md_file, "missing from the archive")
            size = z.getinfo(md_file).file_size
            if size > MAX_DESCRIPTION_BYTES:
                raise error(md_file, f"{size} bytes is too large", f"at most {MAX_DESCRIPTION_BYTES} bytes")
            with z.open(md_file) as member:
                data = member.read(MAX_DESCRIPTION_BYTES + 1)
    except zipfile.BadZipFile:
        raise error("(file)", "not a zip archive") from None
    except (zlib.error, EOFError, NotImplementedError, RuntimeError) as e:    # bad CRC, encrypted, truncated
        raise error(md_file, f"cannot be read ({e})") from None
    except OSError as e:
        raise error("(file)", f"cannot be read ({e.strerror or e})") from None
    if len(data) > MAX_DESCRIPTION_BYTES:
        raise error(md_file, "inflates to more than its header declares", "an archive whose headers are true")
    parser = etree.XMLParser(resolve_entities=False, load_dtd=False, no_network=True, huge_tree=False)
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as e:
        raise error(md_file, f"not well-formed XML ({e})") from None
    if root.getroottree().docinfo.doctype:
        raise error(md_file, "a DOCTYPE is not allowed (it could declare entities)", "a model description without one")
    if root.tag != "fmiModelDescription":
        raise error(md_file, f"its root element is {root.tag!r}", "an fmiModelDescription root element")
    version = root.get("fmiVersion")
    if version != "2.0":
        raise error(f"{md_file}: fmiModelDescription/@fmiVersion", f"FMI version {version!r} is not supported",
                    FMU_ALLOWED)
    try:
        md = read_model_description(str(path))
    except Exception as e:          # fmpy's ValidationError, or what a malformed description makes it raise
        first = str(e).strip().splitlines()
        shown = "; ".join(line.strip("- ") for line in first[:4]) + ("; ..." if len(first) > 4 else "")
        raise error(md_file, f"not a valid FMI 2.0 model description ({type(e).__name__}: {shown})") from None
    if md.coSimulation is None:
        raise error(f"{md_file}: CoSimulation", "missing (a Model Exchange FMU)", FMU_ALLOWED)
    if binary and binary_member(md) not in members:
        raise error(binary_member(md), "missing from the archive",
                    f"an FMU with a co-simulation binary for this platform ({fmpy.platform})")
    return md


#: Live instances by the componentEnvironment their FMU passes back to the logger.
_INSTANCES: weakref.WeakValueDictionary = weakref.WeakValueDictionary()
_KEYS = itertools.count(1)


def _route(env, instance, status, category, message):
    """The one logger of all instances: fmpy's logger proxy (which formats the variadic
    message) keeps a single, process-wide target, so messages are routed to their
    instance by componentEnvironment."""
    slave = _INSTANCES.get(env)
    if slave is None:
        log.warning("%s: [%s] %s", instance.decode(errors="replace"), status_name(status),
                    message.decode(errors="replace"))
    else:
        slave._log(status, message, instance)


_LOGGER = fmi2CallbackLoggerTYPE(_route)


def status_name(status: int) -> str:
    """"ok", "warning", ... of an FMI status code; the number itself if it is none."""
    return STATUS[status] if 0 <= status < len(STATUS) else str(status)


class FmuError(RuntimeError):
    """An FMI call failed; the message names the FMU, the call, the variables and the time.

    Parameters
    ----------
    fmu, call : str
        The instance name and the FMI function, e.g. "plant", "fmi2DoStep".
    status : int
        The status the call returned. A status of fmi2OK or fmi2Warning is a call the FMU
        logged an error in (pythonfmu FMUs cannot return fmi2Error, docs/fmus.md): the
        message then says so, "returned ok but the FMU logged 1 error:".
    time : float, optional
        The simulation time of the call.
    variables : sequence of str
        The variables of a get or set call.
    messages : sequence of str
        The FMU's log messages since the last error, as "[status] text".
    """

    def __init__(self, fmu: str, call: str, status: int, time: float | None = None,
                 variables=(), messages=()):
        where = f" at t = {time:.6g} s" if time is not None else ""
        names = f" ({', '.join(variables)})" if variables else ""
        detail = "".join(f"\n  {m}" for m in messages)
        outcome = f"returned {status_name(status)}"
        if status in (0, 1):
            errors = sum(m.startswith(("[error]", "[fatal]")) for m in messages)
            outcome += f" but the FMU logged {errors} error{'s' if errors != 1 else ''}:"
        super().__init__(f"{fmu}: {call}{names}{where} {outcome}{detail}")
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
    model_description : fmpy.model_description.ModelDescription, optional
        The FMU's model description, read already (the checker reads it without
        validation, to run an FMU whose XML it reports); default: read from `path`.
    journal : list, optional
        A list, which several instances may share, to which each message is also
        appended as ``(status, "[status] instance: text")`` in the order logged; the
        instance is named as the FMU names itself.
    count_memory : bool, default False
        Count the FMU's calls of allocateMemory/freeMemory in `memory_calls` (through a
        Python callback: slower, if an FMU allocates in its steps).
    extract_into : str or Path, optional
        Where to extract the FMU (a directory of the caller's, which removes it), if
        ``unzip_dir`` is not given; default: a temporary directory that `close` removes.

    Raises
    ------
    FmuFileError
        If ``path`` is not an FMI 2.0 co-simulation FMU with a binary for this platform
        that loads (`read_description`), naming the file, the part of it and the reason.
    """

    def __init__(self, path, name: str, unzip_dir=None, model_description=None,
                 journal: list | None = None, count_memory: bool = False, extract_into=None):
        self.path, self.name = Path(path), name
        self.md = (model_description if model_description is not None
                   else read_description(path, name, binary=unzip_dir is None))
        self._own_dir = not (unzip_dir or extract_into)     # an extraction of our own is removed by close()
        self.unzip_dir = str(unzip_dir) if unzip_dir else extract(str(path), extract_into and str(extract_into))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.messages: list[str] = []
        self.journal = journal
        self._memory = [0]          # a list, not self: the callbacks must not keep self alive
        self.fatal = False          # an fmi2Fatal was returned: nothing may be called any more
        self.time = None
        key = next(_KEYS)
        _INSTANCES[key] = self
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = _LOGGER
        self._callbacks.componentEnvironment = key
        if count_memory:
            self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(
                partial(_counted, self._memory, calloc))
            self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(partial(_counted, self._memory, free))
        else:
            self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy  # formats the variadic message
            addLoggerProxy(ctypes.byref(self._callbacks))
        except ImportError:   # pragma: no cover - older fmpy
            pass
        cwd = os.getcwd()
        try:
            self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                                 modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        except Exception as e:      # fmpy's "Cannot find shared library", ctypes' OSError or missing symbols
            self.fmu = None
            os.chdir(cwd)           # fmpy 0.3.32 leaves the process in the binary's folder when loading fails
            if self._own_dir:
                shutil.rmtree(self.unzip_dir, ignore_errors=True)
            raise FmuFileError(path, name, binary_member(self.md), f"cannot be loaded ({e})",
                               f"a co-simulation binary for this platform ({fmpy.platform}) with the FMI 2.0 "
                               "functions") from None
        self.instantiated = False
        self._reported = 0         # messages up to this index are attached to an error already

    @property
    def memory_calls(self) -> int:
        """The FMU's calls of allocateMemory and freeMemory (with ``count_memory`` only)."""
        return self._memory[0]

    def _log(self, status: int, message: bytes, instance: bytes | None = None) -> None:
        """Keep one message of the FMU (`messages`, `journal`) and log it.

        A message with status fmi2Error or fmi2Fatal is logged at DEBUG only: it is a
        part of the `FmuError` its call raises (`check`, `_call`, `exit_initialization`
        attach the messages since the last error), so it is printed once, with the
        call. Warnings and discards are logged as WARNING, informational messages at DEBUG.
        """
        label, text = status_name(status), message.decode(errors="replace")
        self.messages.append(f"[{label}] {text}")
        if self.journal is not None:
            who = instance.decode(errors="replace") if instance else "?"
            self.journal.append((status, f"[{label}] {who}: {text}"))
        (log.warning if status in (1, 2) else log.debug)("%s: %s", self.name, self.messages[-1])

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
        """Names of the variables an output depends on directly (ModelStructure).

        As FMI 2.0 defines it (section 2.2.8): an output whose ``<Unknown>`` has no
        ``dependencies`` attribute depends on all inputs (a stock pythonfmu FMU lists
        none); an output missing from ``<Outputs>`` is read the same way.
        """
        unknown = next((u for u in self.md.outputs if u.variable.name == output), None)
        if unknown is None or unknown.dependencies is None:
            return {v.name for v in self.md.modelVariables if v.causality == "input"}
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
            self.fatal = self.fatal or e.status == 4
            raise self._error(call, e.status, self.time, variables) from None

    def try_call(self, method: str, *args):
        """``(status, result)`` of fmpy's ``FMU2Slave`` method `method` (e.g. "doStep"):
        the status instead of `FmuError`, for a checker; result is None unless fmi2OK.
        An fmi2Fatal sets `fatal`."""
        try:
            return 0, getattr(self.fmu, method)(*args)
        except FMICallException as e:
            self.fatal = self.fatal or e.status == 4
            return e.status, None

    # Life cycle -----------------------------------------------------------------
    def instantiate(self, start_time: float = 0.0, stop_time: float | None = None) -> None:
        if not self.try_instantiate():
            raise FmuError(self.name, "fmi2Instantiate", 3, None, (), self.messages)
        self.time = start_time
        self._call("fmi2SetupExperiment", self.fmu.setupExperiment, None, start_time, stop_time)

    def try_instantiate(self) -> bool:
        """fmi2Instantiate (logging on) and nothing else; False if it returned NULL."""
        try:
            self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        except Exception:              # fmpy raises a bare Exception when the component is NULL
            return False
        self.instantiated = True
        return True

    def enter_initialization(self) -> None:
        self._call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)

    def exit_initialization(self) -> None:
        """Leave initialization; parameters the FMU refused raise `FmuError` here.

        The project's pythonfmu FMUs cannot return fmi2Error (docs/fmus.md): they return
        fmi2OK and log the refusal with status fmi2Error, which this call raises with the
        status returned, e.g. "plant: fmi2ExitInitializationMode at t = 0 s returned ok
        but the FMU logged 1 error:" and the FMU's messages.
        """
        n = len(self.messages)
        status = self._call("fmi2ExitInitializationMode", self.fmu.exitInitializationMode)
        errors = [m for m in self.messages[n:] if m.startswith(("[error]", "[fatal]"))]
        if errors:
            self._reported = len(self.messages)
            raise FmuError(self.name, "fmi2ExitInitializationMode", status, self.time, (), errors)

    def start_value_problem(self, name: str, value) -> StartValueError | None:
        """Why ``value`` cannot be the start value of variable ``name``, or None: an
        unknown name, a variable FMI 2.0 does not let a host set before initialization
        (`harness.engine.fmi2.SETTABLE`), or a value of another type (a Real takes a
        number, an Integer a whole number, a Boolean true or false, a String a string)."""
        v = self.variables.get(name)
        if v is None:
            return StartValueError(self, name, "no such variable", f"its variables {', '.join(self.variables)}")
        if not settable_before_initialization(v.variability, v.causality, v.initial):
            return StartValueError(self, name, f"a {v.variability} {v.causality} with initial = {v.initial}, "
                                   "which a host cannot set", SETTABLE)
        if not _TYPE_OK[v.type](value):
            return StartValueError(self, name, f"{value!r} ({type(value).__name__}) is not allowed",
                                   _TYPE_WORDS[v.type])
        return None

    def set_start_values(self, values: dict) -> None:
        """Set variables by name (parameters, inputs: `start_value_problem` says which),
        each with the setter of its type.

        Raises
        ------
        StartValueError
            For an unknown name, a variable that cannot be set, or a value of another
            type (`start_value_problem`).
        """
        for name, value in values.items():
            problem = self.start_value_problem(name, value)
            if problem:
                raise problem
            kind = self.variables[name].type
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}[kind]
            cast = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[kind]
            self._call(f"fmi2Set{kind}", setter, self.vr(name), [cast(value)], variables=(name,))

    def do_step(self, time: float, step: float) -> None:
        self.time = time
        self._call("fmi2DoStep", self.fmu.doStep, time, step)

    def release(self) -> int | None:
        """fmi2Terminate and fmi2FreeInstance, the library staying loaded (unlike `close`).

        Returns
        -------
        int or None
            The status of fmi2Terminate; None if nothing was called: not instantiated, or
            after fmi2Fatal, when pythonfmu 0.7 has released its objects already (a second
            release is a double free), so the instance is given up.
        """
        if not self.instantiated:
            return None
        self.instantiated = False
        if self.fatal:
            return None
        status, _ = self.try_call("terminate")
        self.fmu.fmi2FreeInstance(self.fmu.component)
        return status

    def close(self) -> None:
        """Terminate (if instantiated), free the instance and unload the library; safe to
        call after any error, and more than once."""
        if self.instantiated:
            self.instantiated = False
            try:
                self.fmu.terminate()
            except FMICallException as e:
                log.warning("%s: fmi2Terminate returned %s", self.name, status_name(e.status))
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


def _counted(counter: list, function, *args):
    """`function(*args)`, counted in ``counter[0]`` (`Slave`'s ``count_memory``)."""
    counter[0] += 1
    return function(*args)
