"""The checker on a user's FMU built with plain pythonfmu 0.7 (issue 19 item 6): FMI 2.0
violations are problems (exit status 1), the project's conventions are warnings that say
how to meet them with pythonfmu (exit status 0), each said once; units matched by whole
words; notes on a pass read as a pass."""
import subprocess
import sys
from pathlib import Path

import pytest

from harness.check import inspect_fmu, main

#: An on-off skyhook controller as a user writes it with pythonfmu 0.7: inputs acc_1..acc_4
#: (described as accelerations), no units (pythonfmu cannot declare them), no
#: DefaultExperiment, some variables without description. {initial} is the outputs' extra
#: keyword argument.
SLAVE = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Initial


class OnOffSkyhook(Fmi2Slave):
    author = "a user"
    description = "on-off skyhook controller"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.c_min, self.c_max = 500.0, 5000.0
        self.register_variable(Real("c_min", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("c_max", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        for i in range(1, 5):
            setattr(self, f"acc_{{i}}", 0.0)
            setattr(self, f"c_{{i}}", self.c_min)
            self.register_variable(Real(f"acc_{{i}}", causality=Fmi2Causality.input,
                                        description=f"body acceleration {{i}}"))
            self.register_variable(Real(f"c_{{i}}", causality=Fmi2Causality.output{initial}))

    def do_step(self, t, h):
        for i in range(1, 5):
            setattr(self, f"c_{{i}}", self.c_max if getattr(self, f"acc_{{i}}") > 0 else self.c_min)
        return True
'''


def build(directory: Path, initial: str = "") -> Path:
    directory.mkdir()
    script = directory / "OnOffSkyhook.py"
    script.write_text(SLAVE.format(initial=initial))
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(directory)],
                   check=True, capture_output=True, timeout=120)
    return directory / "OnOffSkyhook.fmu"


@pytest.fixture(scope="module")
def user_fmu(tmp_path_factory) -> Path:
    """As pythonfmu writes it: no InitialUnknowns (an FMI 2.0 violation)."""
    return build(tmp_path_factory.mktemp("user") / "plain")


@pytest.fixture(scope="module")
def fixed_fmu(tmp_path_factory) -> Path:
    """The outputs declared initial=exact, as the checker advises: no InitialUnknowns needed."""
    return build(tmp_path_factory.mktemp("user") / "fixed", ", initial=Fmi2Initial.exact")


def test_the_conventions_are_warnings_with_the_pythonfmu_way(user_fmu):
    report = inspect_fmu(user_fmu, runtime=False)
    rules = [p.split(":")[0] for p in report.problems]
    assert rules == ["model-structure"], report.problems        # the one FMI 2.0 violation
    warned = {w.split(":")[0]: w for w in report.warnings}
    assert set(warned) == {"descriptions", "units", "default-experiment"}, report.warnings
    assert "optional in FMI 2.0" in warned["default-experiment"]
    assert "DefaultExperiment(start_time=" in warned["default-experiment"]
    assert "pythonfmu 0.7's Real takes no unit" in warned["units"]
    assert "description=..." in warned["descriptions"]


def test_the_initial_unknowns_problem_is_said_once_with_the_way_to_fix_it(user_fmu):
    report = inspect_fmu(user_fmu, runtime=False)
    said = [p for p in report.problems if "InitialUnknowns" in p]
    assert len(said) == 1, report.problems                       # fmpy's own message left out
    assert "missing: c_1, c_2, c_3, c_4" in said[0]
    assert "initial=Fmi2Initial.exact" in said[0]


def test_accelerations_are_not_dimensionless(user_fmu):
    from harness.check.units import says_dimensionless  # here: the other tests run without it

    report = inspect_fmu(user_fmu, runtime=False)
    assert not any("acc_" in n for n in report.notes), report.notes
    units = next(w for w in report.warnings if w.startswith("units:"))
    assert all(f"'acc_{i}'" in units for i in range(1, 5)), units
    assert not says_dimensionless("body acceleration 1")
    assert not says_dimensionless("separation")                  # "ratio" inside a word
    assert says_dimensionless("damping ratio of the wheel")
    assert says_dimensionless("sign of the roll angle, [-]")


def test_the_command_line_fails_on_a_violation_and_passes_with_warnings(user_fmu, fixed_fmu, capsys):
    assert main(["--static-only", str(user_fmu)]) == 1
    assert main([str(fixed_fmu)]) == 0
    out = capsys.readouterr().out
    assert f"{fixed_fmu}: compliant, 3 warning(s) on the project's conventions" in out, out
    assert "  warning: default-experiment: there is no DefaultExperiment" in out


def test_a_passed_check_reads_as_a_pass(fmu_dir):
    """The refusal of bytes that are no FMU state is a pass on the project's FMUs: said so."""
    report = inspect_fmu(fmu_dir / "VehiclePlant.fmu")
    assert report.compliant and not report.warnings, report.problems + report.warnings
    refusal = [n for n in report.notes if "no FMU state" in n]
    assert refusal and refusal[0].startswith("passed: 38 bytes that are no FMU state are refused "), refusal
    assert "returned ok" not in refusal[0], refusal
