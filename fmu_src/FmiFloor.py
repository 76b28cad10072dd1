"""FmiFloor.fmu: a pythonfmu slave that does nothing, to time the FMI calls themselves.

``python -m harness bench`` builds it (build_fmu.build_fmu) and makes the FMI calls of
one co-simulated step on it (docs/performance.md): what a step costs before any model
code runs. Its get/set are as lean as the project's slaves' (`semiactive.fmi.VariableTable`).
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Real

N_INPUTS, N_OUTPUTS = 64, 64    # more than any call of the project's systems moves


def _run(vrs):
    """slice of ``vrs`` if they are a contiguous ascending run, else None."""
    first = vrs[0] if vrs else 0
    return slice(first, first + len(vrs)) if vrs == list(range(first, first + len(vrs))) else None


class FmiFloor(Fmi2Slave):
    """Real inputs u0.., outputs y0..; doStep returns at once."""

    description = "Does nothing: the cost of FMI calls into a pythonfmu FMU"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.values = [0.0] * (N_INPUTS + N_OUTPUTS)
        for i in range(N_INPUTS + N_OUTPUTS):
            output = i >= N_INPUTS
            self.register_variable(Real(
                f"y{i - N_INPUTS}" if output else f"u{i}",
                causality=Fmi2Causality.output if output else Fmi2Causality.input,
                getter=lambda i=i: self.values[i],
                setter=None if output else lambda value, i=i: self.values.__setitem__(i, value)))

    # As the project's slaves do on the step path (`semiactive.fmi.entry`): the references
    # compared with the last ones, a contiguous run read or written as one slice.
    checked_get = checked_set = None

    def get_real(self, vrs):
        if vrs != self.checked_get:
            self.checked_get, self.get_run = vrs, _run(vrs)
        run = self.get_run
        if run is not None:
            return self.values[run]
        v = self.values
        return [v[vr] for vr in vrs]

    def set_real(self, vrs, values):
        if vrs != self.checked_set:
            self.checked_set, self.set_run = vrs, _run(vrs)
        run = self.set_run
        if run is not None:
            self.values[run] = values
        else:
            v = self.values
            for vr, value in zip(vrs, values):
                v[vr] = value

    def do_step(self, current_time, step_size):
        return True
