"""The co-simulation master: fixed-step Gauss-Seidel or Jacobi over a `System` of FMI 2.0 CS FMUs.

Coupling schemes (docs/cosimulation.md), in the macro step from t_k to t_k+1:

- **Gauss-Seidel** (the default): per component in the system's order, its connected
  inputs are set from the latest outputs, it does ``fmi2DoStep(t_k, h)``, and its outputs
  are read. With the order road -> plant -> controller this is exactly the loop of
  `semiactive.closed_loop.simulate_monolithic`: the plant steps with the heights of t_k+1 and the
  command c_cmd(t_k), the controller answers the measurement of t_k+1, and its command
  is held by the plant over the next step.
- **Jacobi**: every input is set from the outputs of t_k, then every component steps,
  then every output is read (libcosim's fixed-step algorithm, fmpy's container FMU):
  one step more of delay on every connection.

Time is ``start + k * h`` from the integer step counter k. After
``fmi2ExitInitializationMode`` the connections are propagated once in the coupling
order, so the first step sees the initial outputs (e.g. the controller's rest command).

Each component's outputs (connected and recorded) are read with one ``fmi2GetReal``
into its slice of one preallocated ctypes array, the "bus"; each component's connected
inputs are set with one ``fmi2SetReal`` straight from the bus, or, when they come from
several components, from a small buffer the bus runs are first copied into. Every row
of the recording is a copy of the bus.
"""
from __future__ import annotations

import ctypes
import itertools
import logging
import time as clock
from contextlib import ExitStack
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from tempfile import TemporaryDirectory

import numpy as np
from tqdm import tqdm

from harness.engine.fmu import Slave
from harness.engine.results import Result
from harness.engine.system import System, split

log = logging.getLogger(__name__)
#: Steps between progress-bar updates.
_CHUNK = 1000


@dataclass(frozen=True)
class Event:
    """Set the Real input ``variable`` ("component.input") to ``value`` at ``time``.

    Applied before the macro step that starts at ``time`` (a communication point) and
    held until the next event on it; the input must not be connected.
    """

    time: float
    variable: str
    value: float


def step_count(start: float, stop: float, step: float) -> int:
    """Number of steps ``step`` from ``start`` to ``stop``, which must be a whole number."""
    n = round((stop - start) / step)
    if n < 1 or abs(start + n * step - stop) > 1e-9 * max(1.0, abs(stop)):
        raise ValueError(f"stop time {stop} s is not start {start} s plus a positive whole "
                         f"number of steps of {step} s")
    return n


_MEMMOVE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t)(
    ctypes.cast(ctypes.memmove, ctypes.c_void_p).value)    # returns None: "no error" in the step loop


class _Plan:
    """The value references, the bus and the FMI calls of one macro step, resolved once.

    Parameters
    ----------
    system : System
    slaves : dict
        The instances by component name, in coupling order.
    record : list of str
        Qualified names to record.
    step : float
        Communication step [s].
    """

    def __init__(self, system: System, slaves: dict[str, Slave], record, step: float):
        order = system.names
        self.scheme = system.scheme
        self.slaves = slaves
        feeds = {}                            # destination -> source
        for c in system.connections:
            problem = _connection_problem(slaves, c)
            if problem:
                raise UnconnectableError(f"system {system.name}: connection {c.source} -> {c.destination}: "
                                         f"{problem}")
            feeds[c.destination] = c.source
        self.feeds = feeds
        if self.scheme == "gauss-seidel":
            self._check_feedthrough(order, feeds, record)

        self.reads = {}                       # component -> (bus offset, qualified names)
        index = {}                            # qualified variable -> bus index
        n = 0
        for name, names in _bus_layout(order, feeds, record):
            index.update((q, n + i) for i, q in enumerate(names))
            self.reads[name] = (n, names)
            n += len(names)
        # Per destination, its connected inputs ordered by their sources' bus positions,
        # so that the values are a few contiguous runs of the bus.
        self.sets = {}                        # component -> (inputs, bus indices)
        for name in order:
            inputs = sorted((split(d)[1] for d in feeds if split(d)[0] == name),
                            key=lambda v: index[feeds[f"{name}.{v}"]])
            if inputs:
                self.sets[name] = (inputs, [index[feeds[f"{name}.{v}"]] for v in inputs])
        self.bus = (ctypes.c_double * n)()
        self.bus_array = np.frombuffer(self.bus)              # a view, not a copy
        # A recorded connected input shows its source's value, the value the input gets
        # for the next macro step.
        self.columns = [index[feeds.get(q, q)] for q in record]
        self.time = ctypes.c_double()         # the communication point fmi2DoStep reads
        self.step = ctypes.c_double(step)
        self._buffers = []                    # keeps the gathered-input arrays alive

    def _check_feedthrough(self, order, feeds, record) -> None:
        """Refuse outputs that depend directly on an input set after their component's
        doStep in the macro step (an algebraic loop Gauss-Seidel does not resolve)."""
        position = {name: i for i, name in enumerate(order)}
        outputs = set(feeds.values()) | {q for q in record
                                         if self.slaves[split(q)[0]].causality(split(q)[1]) == "output"}
        for qualified in sorted(outputs):
            component, variable = split(qualified)
            for dep in self.slaves[component].feedthrough(variable):
                source = feeds.get(f"{component}.{dep}")
                if source and position[split(source)[0]] >= position[component]:
                    raise ValueError(f"{qualified} depends directly on {component}.{dep}, which is set "
                                     f"from {source} after {component} steps: an algebraic loop the "
                                     f"Gauss-Seidel order {' -> '.join(order)} cannot resolve")

    def _values(self, start: int, length: int):
        """``length`` doubles of the bus from ``start``, without a copy."""
        return (ctypes.c_double * length).from_buffer(self.bus, start * ctypes.sizeof(ctypes.c_double))

    def _refs(self, slave: Slave, names):
        vrs = slave.vr(*names)
        return (ctypes.c_uint * len(vrs))(*vrs)

    def _set_inputs(self, name: str) -> list:
        """The calls that set a component's connected inputs from the bus: one
        ``fmi2SetReal``, straight from the bus if the values are one contiguous run,
        else from a buffer the runs are first copied into (``memmove``, no FMI call)."""
        if name not in self.sets:
            return []
        inputs, positions = self.sets[name]
        target = self.slaves[name]
        runs = []                             # (bus start, buffer start, length)
        for i, p in enumerate(positions):
            if runs and p == runs[-1][0] + runs[-1][2]:
                runs[-1] = (runs[-1][0], runs[-1][1], runs[-1][2] + 1)
            else:
                runs.append((p, i, 1))
        ops = []
        if len(runs) == 1:
            values = self._values(positions[0], len(inputs))
        else:
            values = (ctypes.c_double * len(inputs))()
            self._buffers.append(values)
            size = ctypes.sizeof(ctypes.c_double)
            bus, buffer = ctypes.addressof(self.bus), ctypes.addressof(values)
            for start, offset, length in runs:
                ops.append((partial(_MEMMOVE, buffer + offset * size, bus + start * size, length * size),
                            target, "memmove", (), False))
        ops.append((target.bound_call("fmi2SetReal", self._refs(target, inputs), len(inputs), values),
                    target, "fmi2SetReal", tuple(inputs), False))
        return ops

    def _get_outputs(self, name: str) -> list:
        """The ``fmi2GetReal`` of a component's connected and recorded outputs into the bus."""
        start, names = self.reads[name]
        if not names:
            return []
        slave = self.slaves[name]
        variables = tuple(split(q)[1] for q in names)
        return [(slave.bound_call("fmi2GetReal", self._refs(slave, variables), len(names),
                                  self._values(start, len(names))),
                 slave, "fmi2GetReal", variables, True)]

    def _do_step(self, name: str) -> list:
        slave = self.slaves[name]
        return [(slave.bound_call("fmi2DoStep", self.time, self.step, 1),
                 slave, "fmi2DoStep", (), False)]

    def propagation(self):
        """The calls of the initial propagation: in coupling order, each component's inputs
        set, then its outputs read (the ``at_end`` flags are meaningless here)."""
        return [op for name in self.slaves for op in self._set_inputs(name) + self._get_outputs(name)]

    def calls(self):
        """The calls of one macro step, in order, as (function, slave, call name, variables,
        at_end: whether a failure is reported at the end of the step). Every function takes
        no argument and returns 0 or None on success (``fmi2DoStep`` reads the
        communication point from `time`, which the loop sets).

        Gauss-Seidel: per component in order, set its inputs, doStep, get its outputs, so
        a component sees the outputs of the components before it at t_k+1. Jacobi: set
        every input, then every doStep, then get every output: all see the values of t_k.
        """
        names = list(self.slaves)
        if self.scheme == "jacobi":
            return ([op for n in names for op in self._set_inputs(n)]
                    + [op for n in names for op in self._do_step(n)]
                    + [op for n in names for op in self._get_outputs(n)])
        return [op for n in names for op in self._set_inputs(n) + self._do_step(n) + self._get_outputs(n)]


def _bus_layout(order, feeds: dict, record, limit: int = 5040) -> list[tuple[str, list[str]]]:
    """The bus as (component, its qualified outputs) blocks: each block is read by one
    ``fmi2GetReal``; blocks, and the groups inside them (outputs by the set of components
    they feed, then the other recorded ones), are ordered so that every component's
    connected inputs are as few contiguous runs of the bus as possible (one run: one
    ``fmi2SetReal`` straight from the bus). The first ``limit`` orderings are searched,
    coupling order first, so a tie keeps it."""
    blocks = {}
    for name in order:
        groups: dict[frozenset, list[str]] = {}
        for source in dict.fromkeys(s for s in feeds.values() if split(s)[0] == name):
            fed = frozenset(split(d)[0] for d, s in feeds.items() if s == source)
            groups.setdefault(fed, []).append(source)
        extra = [q for q in record if split(q)[0] == name and q not in feeds.values() and q not in feeds]
        blocks[name] = list(groups.values()) + ([list(dict.fromkeys(extra))] if extra else [])

    def count(layout) -> int:
        position, k = {}, 0
        for _, names in layout:
            for q in names:
                position[q] = k
                k += 1
        total = 0
        for dest in order:
            p = sorted(position[s] for d, s in feeds.items() if split(d)[0] == dest)
            total += sum(1 for i in range(len(p)) if i == 0 or p[i] != p[i - 1] + 1)
        return total

    candidates = ([(name, [q for g in inner[i] for q in g]) for i, name in enumerate(names)]
                  for names in itertools.permutations(order)
                  for inner in itertools.product(*(itertools.permutations(blocks[n]) for n in names)))
    return min(itertools.islice(candidates, limit), key=count)


class UnconnectableError(ValueError):
    """A connection the master cannot make (`_connection_problem`)."""


def _connection_problem(slaves, connection) -> str | None:
    """Why the master cannot connect ``connection``, or None: an end that is not an
    output, respectively an input, or types that differ (FMI 2.0 connects variables of
    one type only) or are not Real (the master's bus holds Reals)."""
    ends = []
    for qualified, causality in ((connection.source, "output"), (connection.destination, "input")):
        component, variable = split(qualified)
        slave = slaves[component]
        if slave.causality(variable) != causality:
            return f"{qualified} is a {slave.causality(variable)}, not an {causality}"
        ends.append((qualified, slave.variables[variable].type))
    (source, source_type), (destination, destination_type) = ends
    if source_type != destination_type:
        return (f"{source} is a {source_type}, {destination} a {destination_type}: types that cannot be "
                f"connected (FMI 2.0 connects variables of the same type)")
    if source_type != "Real":
        return f"both are {source_type}s; this master connects Real variables only"
    return None


def _expand(record, slaves) -> list[str]:
    """Qualified names to record: "all" is every Real input and output of every component."""
    if record == "all":
        return [f"{name}.{v.name}" for name, s in slaves.items() for v in s.md.modelVariables
                if v.causality in ("input", "output") and v.type == "Real"]
    names = list(dict.fromkeys(record))
    for qualified in names:
        component, variable = split(qualified)
        if component not in slaves:
            raise KeyError(f"cannot record {qualified!r}: no component {component!r}; "
                           f"components: {', '.join(slaves)}")
        if slaves[component].causality(variable) not in ("input", "output", "parameter") or \
                slaves[component].variables[variable].type != "Real":
            raise ValueError(f"cannot record {qualified}: only Real inputs, outputs and parameters")
    return names


def _events(events, start: float, step: float, n_steps: int, slaves, feeds):
    """{step index: [(slave, input, value)]} of the events, checked."""
    out: dict[int, list] = {}
    for e in events:
        component, variable = split(e.variable)
        if component not in slaves or slaves[component].causality(variable) != "input" \
                or slaves[component].variables[variable].type != "Real":
            raise ValueError(f"event at t = {e.time} s: {e.variable} is not a Real input of a component")
        if e.variable in feeds:
            raise ValueError(f"event at t = {e.time} s: {e.variable} is connected to {feeds[e.variable]}, "
                             f"which sets it before every step; only unconnected inputs take events")
        k = round((e.time - start) / step)
        if not (0 <= k < n_steps and abs(start + k * step - e.time) <= 1e-9 * max(1.0, abs(e.time))):
            raise ValueError(f"event at t = {e.time} s: not a communication point start + k * {step} s "
                             f"before the stop time")
        out.setdefault(k, []).append((slaves[component], variable, float(e.value)))
    return out


def _doubles(buffer) -> memoryview:
    """A flat, writable memoryview of the doubles of ``buffer`` (a C-contiguous numpy array or
    ctypes array of doubles; an empty one may hold no doubles at all)."""
    view = memoryview(buffer)
    return view.cast("B").cast("d") if view.nbytes else memoryview(bytearray()).cast("d")


def _failed(ops, i: int, status: int, start_time: float, k: int, h: float) -> None:
    """Step k's call ``i`` returned ``status``, not fmi2OK: check it (`Slave.check` raises
    for worse than fmi2Warning) and, after a warning, make the rest of the step's calls,
    each checked."""
    for j, (op, slave, call, variables, at_end) in enumerate(ops[i:], i):
        if j > i:
            status = op()
        if status:
            slave.check(status, call, start_time + (k + 1 if at_end else k) * h, variables)


def simulate(system: System, fmu_dir, stop_time: float, *, start_time: float = 0.0,
             step: float | None = None, parameters: dict | None = None, record="all",
             events=(), progress: bool = False, on_rows=None) -> Result:
    # long: the 1 ms step loop and its set-up stay in one function: a call per step
    # costs more than the FMI calls it would organise (docs/performance.md).
    """Co-simulate ``system`` from ``start_time`` to ``stop_time`` in the system's coupling scheme.

    ``system.scheme`` (`harness.engine.system.SCHEMES`) is "gauss-seidel" (the default) or
    "jacobi"; the module docstring says what each does in a macro step.

    Parameters
    ----------
    system : System
    fmu_dir : str or Path
        Directory with the components' FMU files.
    stop_time : float
        s; ``stop_time - start_time`` must be a whole number of steps.
    start_time : float
        s.
    step : float, optional
        Communication step [s]; default the system's.
    parameters : dict, optional
        Start values by component, then variable name: ``{"plant": {"V": 20.0}}``.
    record : "all" or sequence of str
        Qualified names to record at every communication point; "all" records every Real
        input and output.
    events : sequence of Event
        Inputs set at given communication points.
    progress : bool
        Show a tqdm progress bar on stderr for runs that take more than two seconds.
    on_rows : callable, optional
        Called as ``on_rows(names, time, values)`` with the recorded rows as they are
        made: row 0 after the initial propagation, then every chunk of steps; ``names``
        are the recorded variables, ``time`` and ``values`` the rows' slice of the
        result's ``time`` and ``values`` (e.g. to write them while the run goes on,
        `harness.engine.csv_stream`).

    Returns
    -------
    Result
        ``info`` holds ``steps``, ``wall_time_s`` (loading to freeing), ``step_time_s``
        (the stepping loop), ``step_cpu_s`` (its process CPU time) and ``fmi_calls``
        (the FMI calls of one step in order, as (name, number of values, component)).

    Raises
    ------
    FmuError
        An FMI call failed: the message names the component, the call, the variables
        where known, the time and the FMU's log messages. Every instance is terminated
        and freed before it propagates.
    FileNotFoundError, KeyError, ValueError
        A missing FMU file, an unknown component or variable, a wrong connection.
    """
    t_wall = clock.perf_counter()
    h = system.step if step is None else float(step)
    n_steps = step_count(start_time, stop_time, h)
    parameters = parameters or {}
    unknown = set(parameters) - set(system.names)
    if unknown:
        raise KeyError(f"parameters for unknown components {sorted(unknown)}; "
                       f"components of {system.name}: {', '.join(system.names)}")
    with ExitStack() as stack:
        tmp = Path(stack.enter_context(TemporaryDirectory(prefix="harness_")))
        slaves = {}
        for c in system.components:
            path = c.path(fmu_dir)
            if not path.is_file():
                raise FileNotFoundError(f"component {c.name} of system {system.name}: no FMU {path}")
            slave = Slave(path, c.name, extract_into=tmp / c.name)    # checks the FMU, naming it
            stack.callback(slave.close)         # runs in reverse order, after errors too
            slaves[c.name] = slave
        record = _expand(record, slaves)
        plan = _Plan(system, slaves, record, h)
        scheduled = _events(events, start_time, h, n_steps, slaves, plan.feeds)

        for name, slave in slaves.items():
            slave.instantiate(start_time, stop_time)
            slave.set_start_values(parameters.get(name, {}))
        for slave in slaves.values():
            slave.enter_initialization()
        for slave in slaves.values():
            slave.exit_initialization()

        for op, slave, call, variables, _ in plan.propagation():
            slave.check(op(), call, start_time, variables)
        ops = plan.calls()
        calls = [op for op, *_ in ops]
        rows = np.empty((n_steps + 1, len(plan.bus_array)))
        rows[0] = plan.bus_array
        times = start_time + np.arange(n_steps + 1) * h
        if on_rows is not None:
            on_rows(tuple(record), times[:1], rows[:1, plan.columns])
        log.info("%s: %d steps of %g s, %d variables recorded", system.name, n_steps, h, len(record))

        # A recorded row: one slice assignment between two memoryviews of doubles (a memcpy,
        # 0.6 of the instructions of numpy's row assignment).
        width, flat, bus = len(plan.bus_array), _doubles(rows), _doubles(plan.bus)
        t_loop, cpu_loop = clock.perf_counter(), clock.process_time()
        time, next_event = plan.time, min(scheduled, default=n_steps)
        with tqdm(total=n_steps, unit="step", disable=not progress, delay=2.0, mininterval=0.5,
                  leave=False) as bar:
            for k0 in range(0, n_steps, _CHUNK):
                for k in range(k0, min(k0 + _CHUNK, n_steps)):
                    time.value = t = start_time + k * h
                    if k == next_event:
                        for slave, variable, value in scheduled.pop(k):
                            slave.time = t
                            slave.set_start_values({variable: value})
                        next_event = min(scheduled, default=n_steps)
                    for op in calls:                    # the step path: the calls alone
                        status = op()
                        if status:
                            _failed(ops, calls.index(op), status, start_time, k, h)
                            break
                    j = (k + 1) * width
                    flat[j:j + width] = bus
                if on_rows is not None:
                    done = slice(k0 + 1, min(k0 + _CHUNK, n_steps) + 1)
                    on_rows(tuple(record), times[done], rows[done][:, plan.columns])
                bar.update(min(_CHUNK, n_steps - k0))
        t_done, cpu_done = clock.perf_counter(), clock.process_time()
    info = {"steps": n_steps, "wall_time_s": clock.perf_counter() - t_wall,
            "step_time_s": t_done - t_loop, "step_cpu_s": cpu_done - cpu_loop,
            "fmi_calls": tuple((call, len(variables), slave.name) for _, slave, call, variables, _ in ops
                               if call.startswith("fmi2"))}
    log.info("%s: %d steps in %.3f s (%.1f x real time)", system.name, n_steps, t_done - t_loop,
             n_steps * h / (t_done - t_loop))
    return Result(time=times, names=tuple(record),
                  values=rows[:, plan.columns], info=info)
