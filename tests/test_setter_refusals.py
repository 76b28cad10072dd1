"""Setters refuse what the FMU will refuse (issue 19 item 7): a value outside its variable's
declared min/max is refused by fmi2Set* with fmi2Error and a message naming variable, value
and range, and is not stored; a host such as fmpy's command line then fails at once
instead of writing a 2-row result (docs/fmus.md, "Bad input")."""
import subprocess
import sys
from pathlib import Path

import pytest

from harness.engine.fmu import FmuError, Slave


def test_fmpy_simulate_fails_on_a_value_outside_the_range(fmu_dir, tmp_path):
    out = tmp_path / "result.csv"
    fmpy = Path(sys.executable).with_name("fmpy")                    # fmpy's command line
    done = subprocess.run([str(fmpy), "simulate",
                           str(fmu_dir / "VehiclePlant.fmu"), "--start-values", "V", "0",
                           "--output-file", str(out)],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode != 0, done.stdout + done.stderr
    assert ("[ERROR] fmi2SetReal: V = 0.0 is not allowed: a finite number in [0.5, 100] m/s; "
            "the value is not set (V keeps 16.7)") in done.stdout, done.stdout
    assert "fmi2SetReal failed with status 3 (error)" in done.stderr, done.stderr
    assert not out.exists()


@pytest.mark.parametrize("name, variable, value, kept, message", [
    ("VehiclePlant", "V", 0.0, 16.7, "fmi2SetReal: V = 0.0 is not allowed: a finite number in [0.5, 100] m/s"),
    ("Road", "seed", -1, 1, "fmi2SetInteger: seed = -1 is not allowed: a finite number in [0, 2.14748e+09]"),
])
def test_a_refused_value_is_not_stored(fmu_dir, name, variable, value, kept, message):
    with Slave(fmu_dir / f"{name}.fmu", "refused") as slave:
        slave.instantiate()
        with pytest.raises(FmuError) as error:
            slave.set_start_values({variable: value})
        assert error.value.status == 3                               # fmi2Error
        assert any(message in m for m in error.value.messages), error.value.messages
        getter = slave.fmu.getReal if isinstance(kept, float) else slave.fmu.getInteger
        assert getter(slave.vr(variable)) == [kept]                  # the old value


def test_a_value_in_range_is_set_and_a_pair_is_checked_at_initialization(fmu_dir):
    """FMI 2.0 lets a host set parameters in any order before initialization: c_max below
    the current c_min is accepted by the setter (c_min may follow), the pair is checked at
    fmi2ExitInitializationMode."""
    with Slave(fmu_dir / "VehiclePlant.fmu", "pair") as slave:
        slave.instantiate()
        slave.set_start_values({"c_max": 200.0, "c_min": 100.0})
        assert slave.fmu.getReal(slave.vr("c_max", "c_min")) == [200.0, 100.0]
        slave.enter_initialization()
        slave.exit_initialization()
