"""Road.fmu: ISO 8608 road heights under the four wheels, rear delayed by L/V (docs/model.md §7)."""
from pythonfmu import Fmi2Slave
from pythonfmu.default_experiment import DefaultExperiment

from semiactive import assembly, fmi
from semiactive.domain import DEFAULT_SPEED, FADE_IN, STEP, WHEELS
from semiactive.fmi import Variable, VariableTable
from semiactive.parameters import FLAT_FIELDS, PlantParams
from semiactive.road import AMPLITUDES, FADE_IN_RANGE, PHASES, ROAD_CLASSES, SEED_RANGE

#: The plant's speed range; the wheelbase that of l_f + l_r.
SPEED_RANGE = FLAT_FIELDS["V"][1].metadata["range"]
WHEELBASE_RANGE = (0.2, 20.0)
#: m, the wheelbase of the plant's default parameters (l_f + l_r).
WHEELBASE = PlantParams().vehicle.wheelbase

VARIABLES = (
    Variable("V", "parameter", DEFAULT_SPEED, "m/s", "forward speed", min=SPEED_RANGE[0], max=SPEED_RANGE[1]),
    Variable("road_class", "parameter", "C", "", f"ISO 8608 road class, one of {', '.join(ROAD_CLASSES)}",
             allowed=ROAD_CLASSES),
    Variable("phase", "parameter", "coordinate", "", f"right track relative to left: {' or '.join(PHASES)}",
             allowed=PHASES),
    Variable("seed", "parameter", 1, "",
             "seed of the random phases (and amplitudes); the same seed gives the same road",
             min=SEED_RANGE[0], max=SEED_RANGE[1]),
    Variable("wheelbase", "parameter", WHEELBASE, "m", "front-to-rear axle distance L; rear delay L / V",
             min=WHEELBASE_RANGE[0], max=WHEELBASE_RANGE[1]),
    Variable("fade_in", "parameter", FADE_IN, "m", "distance over which the road rises from flat to the profile",
             min=FADE_IN_RANGE[0], max=FADE_IN_RANGE[1]),
) + tuple(Variable(f"z_r{i}", "output", 0.0, "m", f"road height under the {w} wheel")
          for i, w in enumerate(WHEELS, 1)) + (
    # Last, so that the variables before it keep their value references.
    Variable("amplitudes", "parameter", "fixed", "",
             f"ISO 8608 line amplitudes, one of {', '.join(AMPLITUDES)}: fixed (exact, only the phases random) "
             "or random (Rayleigh with the same mean square: a Gaussian road)", allowed=AMPLITUDES),
)


@fmi.slave
class Road(Fmi2Slave):
    """Thin adapter over `semiactive.road.RoadInput` (built by `semiactive.assembly.road`);
    outputs at the end of each step."""

    author = "semiactive-suspension"
    description = "ISO 8608 random road (classes A-H), coordinate or antiphase, exact front-to-rear delay"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=STEP)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.table = VariableTable(self, VARIABLES, kwargs)
        self.road = None                       # built by start()

    def runtime_state(self):
        """For `fmi.get_fmu_state`: nothing beyond the table (times, heights): the road is a
        function of time and the parameters."""
        return {}

    def restore_runtime(self, state):
        pass

    def start(self):
        """The road of the current parameters, its heights at the start time published
        (`VariableTable`); the parameters' problems."""
        t = self.table
        try:
            self.road = assembly.road(t)
        except ValueError as error:      # the message names the parameter, value and range
            return [str(error)]
        t.values[t.output_slice] = self.road.heights(t.start_time)
        return []

    def release(self):
        self.road = None        # the profile is 15 MB: free it now, not at the next GC

    def advance(self, time, step, u):
        return self.road.heights(time + step)
