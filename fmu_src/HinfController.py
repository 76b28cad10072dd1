"""HinfController.fmu: the paper's semi-active controller, passive or H-infinity, and the
simple laws it is compared with, skyhook and SH-ADD (docs/controller.md).

The H-infinity designs travel inside the FMU as data (``resources/controllers/*.npz``,
written by build_fmu.py from ``semiactive.synthesis``), so the FMU needs numpy only; the
laws are code (``semiactive.simple_laws``).
"""
from pathlib import Path

from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment

from semiactive import assembly, fmi, simple_laws
from semiactive.controller import V_EPS, V_EPS_RANGE
from semiactive.domain import CONTROLLER_RESOURCES, DESIGNS, STEP, WHEELS
from semiactive.fmi import Variable, VariableTable
from semiactive.parameters import FLAT_FIELDS, DamperParams

#: s, the longest communication step: taken as sub-steps of STEP with the measurement held.
MAX_STEP = 10.0
_D = DamperParams()


def _damper(name: str, description: str) -> Variable:
    """A damper parameter with the plant's default and range (both FMUs take the same values)."""
    lo, hi = FLAT_FIELDS[name][1].metadata["range"]
    return Variable(name, "parameter", getattr(_D, name), "N.s/m", description, min=lo, max=hi)


VARIABLES = (
    Variable("design", "parameter", "passive", "",
             f"controller: {', '.join(DESIGNS)} (passive = constant C_f front, C_r rear; "
             "skyhook, sh_add: the simple laws of docs/controller.md)", allowed=tuple(DESIGNS)),
    _damper("C_f", "passive front damping; the H-infinity force adds to it"),
    _damper("C_r", "passive rear damping; the H-infinity force adds to it"),
    _damper("c_min", "lowest damping coefficient commanded"),
    _damper("c_max", "highest damping coefficient commanded"),
    Variable("v_eps", "parameter", V_EPS, "m/s",
             "stroke velocity below which the converter fades its force command out",
             min=V_EPS_RANGE[0], max=V_EPS_RANGE[1]),
    *(Variable(name, "parameter", default, unit, text, min=lo, max=hi)
      for name, (default, (lo, hi), unit, text) in simple_laws.PARAMETERS.items()),
) + tuple(Variable(f"a_z{i}", "input", 0.0, "m/s2", f"body vertical acceleration above the {w} wheel")
          for i, w in enumerate(WHEELS, 1)) \
  + tuple(Variable(f"v_s{i}", "input", 0.0, "m/s", f"{w} suspension stroke velocity")
          for i, w in enumerate(WHEELS, 1)) \
  + tuple(Variable(f"c_cmd{i}", "output", 0.0, "N.s/m", f"damping-coefficient command of the {w} damper")
          for i, w in enumerate(WHEELS, 1)) \
  + tuple(Variable(f"F_cmd{i}", "output", 0.0, "N",
                   f"force command at the {w} corner: H-infinity, the actuator force on the body added to "
                   "the passive damping's; skyhook, sh_add: the damper force c_cmd * v_s asked for "
                   "(> 0 resisting extension)")
          for i, w in enumerate(WHEELS, 1))


@fmi.slave
class HinfController(Fmi2Slave):
    """Thin adapter over `semiactive.controller` and `semiactive.simple_laws` (the runtime of
    the design built by `semiactive.assembly.controller`): measurements in, damping
    commands out."""

    author = "semiactive-suspension"
    description = ("Disturbance-accommodating H-infinity semi-active suspension controller with "
                   "linear-bilinear converter, passive damping, or the skyhook and SH-ADD laws")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=STEP)
    step_multiple, max_step = STEP, MAX_STEP

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.table = VariableTable(self, VARIABLES, kwargs)
        self.controller = None                 # built by start()

    def runtime_state(self):
        """The controller's internal state for `fmi.get_fmu_state` ({} before initialization)."""
        return self.controller.state() if self.table.frozen and self.controller is not None else {}

    def restore_runtime(self, state):
        if self.table.frozen and self.controller is not None:
            self.controller.restore(state)

    def start(self):
        """The controller of the current parameters at rest, its command published
        (`VariableTable`); the parameters' problems."""
        t = self.table
        controller, problems = assembly.controller(t, Path(self.resources or ".") / CONTROLLER_RESOURCES)
        if problems:
            return problems
        self.controller = controller
        c_cmd, F_cmd = controller.output()
        t.values[t.output_slice] = c_cmd + F_cmd
        return []

    def advance(self, time, step, u):
        """The command after ``step``: `VariableTable.substeps` steps of STEP with the
        measurement u = a_z1..4, v_s1..4 held."""
        a_z, v_s, n = u[0:4], u[4:8], self.table.substeps
        c_cmd, F_cmd = self.controller.step(a_z, v_s)
        if n > 1:
            for _ in range(n - 1):
                c_cmd, F_cmd = self.controller.step(a_z, v_s)
        return c_cmd + F_cmd
