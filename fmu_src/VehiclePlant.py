"""VehiclePlant.fmu: the paper's full vehicle with four semi-active dampers (docs/model.md)."""
from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment

from semiactive import assembly, fmi
from semiactive.domain import STEP, WHEELS
from semiactive.fmi import Variable, VariableTable
from semiactive.parameters import FLAT_FIELDS, PlantParams
from semiactive.plant import PLANT_OUTPUT_INFO

#: Outputs: all of the plant's but the tire deflections, which would feed the road
#: through directly (docs/fmus.md).
OUTPUTS = {n: info for n, info in PLANT_OUTPUT_INFO.items() if not n.startswith("z_t")}

#: s, the longest communication step: the road and the commands are held over a step, and
#: the damper force follows a first-order hold, so accuracy fades beyond a few ms
#: (docs/fmus.md); 0.1 s still resolves the 1-2 Hz body modes.
MAX_STEP = 0.1
#: A step within this fraction of the one the plant is discretised for is taken with that
#: discretisation; a step further off rebuilds it (2-3 ms). Hosts compute the step from
#: times they round: libcosim's and fmpy's 1 ms differs from 1e-3 by an ulp in 12 800 of
#: 20 000 steps, and t_k+1 - t_k of times near t carries about t * 2.2e-16 s of error, which
#: stays below 1e-6 * 1 ms up to t = 4.5e6 s (52 days). Far above an ulp (2.2e-16), far
#: below any step a tool chooses (steps differ in their third digit, 1e-3, not in the
#: sixth): a run at h(1 + 1e-6) taken as h ages the plant 1 ppm slow, well below the 0.03 %
#: the step size itself makes between 1 ms and 0.5 ms (docs/fmus.md).
STEP_RTOL = 1e-6
_DEFAULTS = PlantParams().flat()

VARIABLES = (
    tuple(Variable(name, "parameter", _DEFAULTS[name], f.metadata["unit"], f.metadata["description"],
                   **dict(zip(("min", "max"), f.metadata["range"] or ())))
          for name, (_, f) in FLAT_FIELDS.items())
    + tuple(Variable(f"z_r{i}", "input", 0.0, "m", f"road height under the {w} wheel")
            for i, w in enumerate(WHEELS, 1))
    + tuple(Variable(f"c_cmd{i}", "input", _DEFAULTS["C_f" if i < 3 else "C_r"], "N.s/m",
                     f"damping-coefficient command of the {w} damper, clamped to [c_min, c_max]")
            for i, w in enumerate(WHEELS, 1))
    + (Variable("delta_f", "input", 0.0, "rad", "front-wheel steer angle (0 in the paper)"),)
    + tuple(Variable(name, "output", 0.0, unit, description)
            for name, (unit, description) in OUTPUTS.items())
)


@fmi.slave
class VehiclePlant(Fmi2Slave):
    """Thin adapter: FMI variables in, `DiscretePlant.step` (built by
    `semiactive.assembly.plant`), FMI variables out."""

    author = "semiactive-suspension"
    description = ("Full vehicle with road-induced tire side forces (toe change, scuff, compliance "
                   "steer) and four semi-active dampers; paper Eqs. 1-8")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=STEP)
    max_step = MAX_STEP

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.table = VariableTable(self, VARIABLES, kwargs)
        self.plant = None                      # built by start()

    def runtime_state(self):
        """The plant's internal state for `fmi.get_fmu_state` ({} before initialization)."""
        return self.plant.state() if self.table.frozen and self.plant is not None else {}

    def restore_runtime(self, state):
        if self.table.frozen and self.plant is not None:
            self.plant = self.plant.restore(state)

    def start(self):
        """The plant of the current parameters at its static equilibrium, its outputs
        published (`VariableTable`); the parameters' problems."""
        plant, problems = assembly.plant(self.table, STEP, OUTPUTS)
        if plant is not None:
            self.plant = plant
            self.table.values[self.table.output_slice] = plant.y.tolist()
        return problems

    def advance(self, time, step, u):
        """One step with u = z_r1..4, c_cmd1..4, delta_f held; the outputs at its end."""
        dt = self.plant.dt
        if step != dt and abs(step - dt) > STEP_RTOL * dt:     # a new step, not the old one rounded
            self.plant = self.plant.with_step(step)
        self.plant.step_held(u)
        return self.plant.y.tolist()
