"""Road.fmu: ISO 8608 road heights under the four wheels, rear delayed by L/V (docs/model.md §7)."""
import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment

from semiactive import fmi
from semiactive.fmi import Variable, VariableTable
from semiactive.road import PHASES, ROAD_CLASSES, RoadInput, RoadProfile

_WHEELS = ("front-left", "front-right", "rear-left", "rear-right")

VARIABLES = (
    Variable("V", "parameter", 16.7, "m/s", "forward speed, > 0"),
    Variable("road_class", "parameter", "C", "", f"ISO 8608 road class, one of {', '.join(ROAD_CLASSES)}"),
    Variable("phase", "parameter", "coordinate", "", f"right track relative to left: {' or '.join(PHASES)}"),
    Variable("seed", "parameter", 1, "", "seed of the random phases; the same seed gives the same road"),
    Variable("wheelbase", "parameter", 2.8, "m", "front-to-rear axle distance L; rear delay L / V"),
    Variable("fade_in", "parameter", 10.0, "m", "distance over which the road rises from flat to the profile"),
) + tuple(Variable(f"z_r{i}", "output", 0.0, "m", f"road height under the {w} wheel")
          for i, w in enumerate(_WHEELS, 1))


@fmi.slave
class Road(Fmi2Slave):
    """Thin adapter over `semiactive.road.RoadInput`; outputs at the end of each step."""

    author = "semiactive-suspension"
    description = "ISO 8608 random road (classes A-H), coordinate or antiphase, exact front-to-rear delay"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.table = VariableTable(self, VARIABLES)
        self.outputs = self.table.group("output")
        self.road = None                       # built by start()
        self.start_time = 0.0

    def runtime_state(self):
        """For `fmi.get_fmu_state`: the road is a function of time and the parameters, and
        its heights are outputs in the table; only the start time is kept (used by
        start())."""
        return {"start_time": np.array(self.start_time, dtype=float)}

    def restore_runtime(self, state):
        self.start_time = float(state["start_time"])

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.start_time = start_time
        self.table.stale = True                # the initial heights are those of the start time

    def start(self):
        """The road of the current parameters, its heights at the start time published
        (`VariableTable`); the parameters' problems."""
        t = self.table
        try:
            profile = RoadProfile.iso8608(t["road_class"], seed=t["seed"])
            self.road = RoadInput(profile, t["V"], t["wheelbase"], t["phase"], t["fade_in"])
        except ValueError as error:      # the message names the parameter, value and range
            return [str(error)]
        self._publish(self.start_time)
        return []

    def terminate(self):
        self.road = None        # the profile is 15 MB: free it now, not at the next GC

    def do_step(self, current_time, step_size):
        if self.table.step_refusal(current_time):
            return False
        self._publish(current_time + step_size)
        return True

    def _publish(self, time):
        self.table.values[self.outputs] = self.road.heights(time)
