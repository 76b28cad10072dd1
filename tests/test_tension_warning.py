"""The warning of tires in tension with ``plant.tire_liftoff`` off (issue 19 item 10): `run`
and `compare` name ``plant.tire_liftoff``, the wheels and their shares when a tire is in
tension more than `TENSION_WARNING_FRACTION` of the time; not on the paper's scenario,
whose tires are in tension less than that; never with lift-off on."""
import json
import logging
import subprocess
import sys

import pytest

from harness import design_report as cmp
from harness.definition.metrics import TENSION_WARNING_FRACTION, tension_warning, tires_in_tension
from harness.paths import SCENARIOS_DIR

#: A scenario that puts tires in tension: passive on a class-E road at 25 m/s (its tires are
#: in tension 8-14 % of the time; docs/results.md: 1.3-8.9 % already on class D at 16.7 m/s).
ROUGH = ["--set", "road.class=E", "--set", "speed=25", "--duration", "3"]


def shares(**by_wheel) -> dict:
    return {f"tire_tension_fraction_{w}": by_wheel.get(f"w{w}", 0.0) for w in (1, 2, 3, 4)}


def test_only_the_wheels_past_the_threshold_are_named_the_most_first():
    values = shares(w1=TENSION_WARNING_FRACTION, w2=0.0101, w3=0.2, w4=0.005)
    assert tires_in_tension(values, tire_liftoff=False) == "wheel 3 20.0 %, wheel 2 1.0 %"
    line = tension_warning(values, tire_liftoff=False)
    assert "plant.tire_liftoff" in line and "wheel 3 20.0 %, wheel 2 1.0 %" in line and "\n" not in line
    # At the threshold itself, with lift-off (the share is then the time off the road) or
    # without the tire metrics (a system without the plant): nothing.
    assert tension_warning(shares(w1=TENSION_WARNING_FRACTION), tire_liftoff=False) is None
    assert tension_warning(values, tire_liftoff=True) is None
    assert tension_warning({}, tire_liftoff=False) is None


def run(fmu_dir, out, *args) -> tuple[list[str], dict]:
    """`python -m harness run` as a user types it: the warning lines of its console output
    and the run's metrics."""
    done = subprocess.run([sys.executable, "-m", "harness", "run", *args, "--fmus", str(fmu_dir), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = [line for line in (done.stdout + done.stderr).splitlines() if "plant.tire_liftoff" in line]
    return lines, json.loads((out / "metrics.json").read_text())


def test_run_warns_once_naming_each_wheel_in_tension_and_its_share(fmu_dir, tmp_path):
    lines, m = run(fmu_dir, tmp_path, "--design", "passive", *ROUGH)
    over = [w for w in (1, 2, 3, 4) if m[f"tire_tension_fraction_{w}"] > TENSION_WARNING_FRACTION]
    assert over, "the scenario no longer puts a tire in tension: choose a rougher one"
    assert len(lines) == 1 and lines[0].startswith("WARNING")
    for w in over:
        assert f"wheel {w} {100 * m[f'tire_tension_fraction_{w}']:.1f} %" in lines[0]


def test_run_with_lift_off_does_not_warn(fmu_dir, tmp_path):
    lines, m = run(fmu_dir, tmp_path, "--design", "passive", *ROUGH, "--set", "plant.tire_liftoff=true")
    assert m["tire_tension_fraction_any"] > TENSION_WARNING_FRACTION    # off the road, as the model lets them
    assert lines == []


def test_the_paper_s_scenario_does_not_warn(fmu_dir, tmp_path):
    # The design whose tires are most in tension on the paper's roads (docs/results.md):
    # in tension, but less than the threshold.
    lines, m = run(fmu_dir, tmp_path, str(SCENARIOS_DIR / "paper_antiphase.toml"), "--design", "hinf_nosusp")
    assert 0 < m["tire_tension_fraction_any"] <= TENSION_WARNING_FRACTION
    assert lines == []


@pytest.fixture
def road_and_plant(fmu_dir, tmp_path):
    """An FMU directory without the controller: compare runs the passive design only."""
    folder = tmp_path / "fmus"
    folder.mkdir()
    for name in ("Road.fmu", "VehiclePlant.fmu"):
        (folder / name).symlink_to(fmu_dir / name)
    return folder


def test_compare_warns_on_the_console_and_in_metrics_md(road_and_plant, tmp_path, caplog):
    overrides = {"road.class": "E", "speed": 25.0}
    with caplog.at_level(logging.WARNING, logger="harness.design_report"):
        table = cmp.compare(tmp_path / "out", road_and_plant, duration=3.0, overrides=overrides)
    md = (tmp_path / "out" / "metrics.md").read_text()
    logged = [r.getMessage() for r in caplog.records if "plant.tire_liftoff" in r.getMessage()]
    assert "**Warning: tires in tension.**" in md and "`plant.tire_liftoff`" in md
    for road in cmp.ROADS:
        wheels = tires_in_tension(table[road]["passive"], tire_liftoff=False)
        assert wheels is not None
        assert f"- {road} road, passive: {wheels}\n" in md
        assert sum(line.startswith(f"{road} road, passive: ") and wheels in line for line in logged) == 1

    caplog.clear()
    cmp.compare(tmp_path / "liftoff", road_and_plant, duration=3.0,
                overrides={**overrides, "plant.tire_liftoff": True})
    assert "Warning" not in (tmp_path / "liftoff" / "metrics.md").read_text()
    assert not [r for r in caplog.records if "plant.tire_liftoff" in r.getMessage()]


@pytest.mark.slow       # compare: every design on both roads, 20 s each
def test_the_paper_s_comparison_does_not_warn(fmu_dir, tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="harness.design_report"):
        table = cmp.compare(tmp_path, fmu_dir)             # what make demo runs
    most = max(m[f"tire_tension_fraction_{w}"] for by_design in table.values() for m in by_design.values()
               for w in (1, 2, 3, 4))
    assert 0 < most <= TENSION_WARNING_FRACTION            # some tension, less than the threshold
    assert "Warning" not in (tmp_path / "metrics.md").read_text()
    assert not [r for r in caplog.records if "plant.tire_liftoff" in r.getMessage()]
