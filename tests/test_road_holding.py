"""Road holding and the body-fixed lateral sensor (docs/model.md §11): static wheel loads,
the dynamic tire load over the static load per axle, the time in tension, and a_y + g·φ."""
import json

import numpy as np
import pytest

from semiactive.closed_loop import simulate_monolithic
from semiactive.controller import PassiveController
from semiactive.iso2631 import weighted_rms
from semiactive.parameters import PlantParams
from semiactive.plant import DiscretePlant
from semiactive.road import RoadInput, RoadProfile
from semiactive.vehicle import corner_geometry, static_wheel_loads

from harness import runner
from harness.definition.metrics import (
    METRIC_SIGNALS,
    T_SKIP,
    measured_lateral_acceleration,
    metrics,
    road_and_wheel_heights,
    road_holding,
)
from harness.definition.scenario import Scenario
from harness.engine.results import Result

DT = 1e-3


def axle_loads_by_balance(p: PlantParams) -> np.ndarray:
    """Static wheel loads from the body's force and pitch-moment balance, solved as a linear
    system (not the lever rule of `static_wheel_loads`), plus each wheel's weight."""
    v = p.vehicle
    # F_front + F_rear = M_b g;  l_f F_front - l_r F_rear = 0 (no pitch moment about the CoG)
    front, rear = np.linalg.solve([[1.0, 1.0], [v.l_f, -v.l_r]], [v.M_b * v.g, 0.0])
    return np.array([front, front, rear, rear]) / 2.0 + v.M_t * v.g


def closed_loop_result(p: PlantParams, profile: RoadProfile, duration: float, phase: str = "coordinate") -> Result:
    """A passive run of the monolithic loop with the metrics' signals and the plant's own
    tire deflections z_t1..4 (which the plant FMU does not output)."""
    road = RoadInput(profile, p.V, p.vehicle.wheelbase, phase)
    out = simulate_monolithic(DiscretePlant(p, DT), road, PassiveController(p.damper.passive), round(duration / DT))
    z_r = road.heights_array(out["time"])
    columns = {f"plant.z_r{i}": z_r[:, i - 1] for i in (1, 2, 3, 4)}
    columns.update({f"plant.{n}": out[n] for n in ("a_z", "a_y", "phi", *(f"{s}{i}" for s in ("z_b", "z_s", "z_t")
                                                                         for i in (1, 2, 3, 4)))})
    return Result(out["time"], tuple(columns), np.column_stack(list(columns.values())), {})


def crafted(z_t: np.ndarray, phi=None, a_y=None) -> Result:
    """A result with tire deflections ``z_t`` (n, 4) (the road heights; wheels and body at
    rest) and, unless given, zero a_z, a_y, phi."""
    n = z_t.shape[0]
    columns = {name: np.zeros(n) for name in METRIC_SIGNALS}
    columns.update({f"plant.z_r{i}": z_t[:, i - 1] for i in (1, 2, 3, 4)})
    columns.update({k: v for k, v in (("plant.phi", phi), ("plant.a_y", a_y)) if v is not None})
    return Result(np.arange(n) * DT, tuple(columns), np.column_stack(list(columns.values())), {})


@pytest.mark.parametrize("values", [{}, {"M_b": 1200.0, "l_f": 1.0, "l_r": 1.9, "M_t": 35.0, "g": 9.0}])
def test_static_wheel_loads_balance_the_weight_and_the_pitch_moment(values):
    p = PlantParams().with_values(**values)
    v = p.vehicle
    F = static_wheel_loads(p)
    np.testing.assert_allclose(F, axle_loads_by_balance(p), rtol=1e-13)
    assert F.sum() == pytest.approx((v.M_b + 4 * v.M_t) * v.g, rel=1e-13)
    assert F[0] == F[1] and F[2] == F[3]
    if not values:                  # Table 1: 5350 N front, 4951 N rear per wheel
        assert F[0] == pytest.approx(5350.0, abs=1.0) and F[2] == pytest.approx(4950.6, abs=1.0)


def test_a_flat_road_gives_no_dynamic_tire_load_and_a_rough_one_does():
    p = PlantParams()
    flat = road_holding(closed_loop_result(p, RoadProfile(np.zeros(64), 0.01), 3.0), p)
    assert flat["tire_load_rms_front"] == 0.0 and flat["tire_load_rms_rear"] == 0.0
    assert flat["tire_tension_fraction_any"] == 0.0
    rough = road_holding(closed_loop_result(p, RoadProfile.iso8608("C", seed=1), 3.0), p)
    assert 0.01 < rough["tire_load_rms_front"] < 1.0 and 0.01 < rough["tire_load_rms_rear"] < 1.0


@pytest.mark.parametrize("phase", ["coordinate", "antiphase"])
def test_the_tire_deflections_from_road_body_and_stroke_are_the_plant_s(phase):
    r = closed_loop_result(PlantParams(), RoadProfile.iso8608("C", seed=2), 2.0, phase)
    z_t = np.column_stack([r[f"plant.z_t{i}"] for i in (1, 2, 3, 4)])
    assert np.abs(z_t).max() > 1e-3
    z_r, z_u = road_and_wheel_heights(r)
    np.testing.assert_allclose(z_r - z_u, z_t, rtol=0, atol=1e-15)    # m: rounding of z_b - z_s


def test_the_axle_rms_is_k_t_times_the_rms_of_z_t_over_the_static_load():
    p = PlantParams().with_values(K_t=200e3, M_b=1700.0)
    r = closed_loop_result(p, RoadProfile.iso8608("D", seed=3), 4.0, phase="antiphase")
    keep = r.time >= T_SKIP - DT / 2
    F = axle_loads_by_balance(p)
    m = road_holding(r, p)
    for axle, (i, j) in (("front", (1, 2)), ("rear", (3, 4))):
        ms = [np.mean(r[f"plant.z_t{k}"][keep] ** 2) for k in (i, j)]
        expected = p.vehicle.K_t * np.sqrt(np.mean(ms)) / F[i - 1]
        assert m[f"tire_load_rms_{axle}"] == pytest.approx(expected, rel=1e-12)


def test_the_time_in_tension_counts_negative_total_loads_after_the_skip():
    p = PlantParams()
    K_t, F = p.vehicle.K_t, static_wheel_loads(p)
    n = 3001
    z_t = np.zeros((n, 4))
    s = round(T_SKIP / DT)                  # the first sample counted
    z_t[s + 100:s + 200, 2] = -2.0 * F[2] / K_t         # wheel 3 in the air: 100 samples
    z_t[s + 150:s + 350, 0] = -1.5 * F[0] / K_t         # wheel 1: 200, 50 of them with wheel 3
    z_t[s + 400:s + 500, 1] = -F[1] / K_t * (1 - 1e-9)  # wheel 2 barely loaded: not in tension
    z_t[s + 600, 1] = -F[1] / K_t                        # ... and at zero load: not in tension
    z_t[10:500, 3] = -3.0 * F[3] / K_t                   # wheel 4 before T_SKIP: not counted
    m = road_holding(crafted(z_t), p)
    counted = n - s
    assert m["tire_tension_fraction_1"] == 200 / counted and m["tire_tension_fraction_3"] == 100 / counted
    assert m["tire_tension_fraction_2"] == 0.0 and m["tire_tension_fraction_4"] == 0.0
    assert m["tire_tension_fraction_any"] == 250 / counted


def test_the_body_fixed_sensor_reads_plus_g_phi_in_a_static_roll():
    p = PlantParams()
    # rel=1e-6 below: the model is linear in phi, sin(phi) = phi (1 - phi²/6) = phi (1 - 1.7e-7).
    phi, g, half_track = 1e-3, p.vehicle.g, p.vehicle.T_f / 2
    # The roll of the model is the right-handed rotation about x (forward): it lifts the
    # left front corner by T_f/2 sin(phi), as corner_geometry's roll column says (linearised).
    R = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(phi), -np.sin(phi)], [0.0, np.sin(phi), np.cos(phi)]])
    assert (R @ [0.0, half_track, 0.0])[2] == pytest.approx(corner_geometry(p)[0, 1] * phi, rel=1e-6)
    # At rest an accelerometer reads the specific force, the reaction to gravity (0, 0, +g),
    # along its axis, the body's y axis R e_y.
    reading = np.array([0.0, 0.0, g]) @ R @ [0.0, 1.0, 0.0]
    assert reading > 0 and measured_lateral_acceleration(0.0, phi, g) == pytest.approx(reading, rel=1e-6)


def test_the_wd_rms_of_the_sensor_adds_g_phi_to_a_y():
    p = PlantParams()
    t = np.arange(6001) * DT
    phi = 0.01 * np.sin(2 * np.pi * 1.0 * t)        # 1 Hz, on the Wd plateau
    g = p.vehicle.g
    # A lateral acceleration that the tilt cancels reads zero; one of the tilt's sign, double.
    cancelled = metrics(crafted(np.zeros((t.size, 4)), phi=phi, a_y=-g * phi), p)
    assert cancelled["ay_meas_wd_rms"] == 0.0 and cancelled["ay_wd_rms"] > 0.05
    doubled = metrics(crafted(np.zeros((t.size, 4)), phi=phi, a_y=g * phi), p)
    assert doubled["ay_meas_wd_rms"] == pytest.approx(2 * doubled["ay_wd_rms"], rel=1e-12)
    assert doubled["ay_wd_rms"] == pytest.approx(weighted_rms(g * phi, DT, "Wd", T_SKIP), rel=1e-15)


def test_run_outputs_use_the_scenario_s_plant_parameters(fmu_dir, tmp_path):
    s = Scenario.from_data({"duration": 3.0, "road": {"phase": "antiphase"}, "plant": {"M_b": 1500.0}}, "test")
    result = runner.reference(s, fmu_dir)
    written = runner.write_outputs(result, s, tmp_path)
    doc = json.loads((tmp_path / "metrics.json").read_text())
    p = s.plant_params()
    keep = result.time >= T_SKIP - DT / 2
    front = p.vehicle.K_t * np.sqrt(np.mean(result["plant.z_t1"][keep] ** 2)) / axle_loads_by_balance(p)[0]
    # wheels 1 and 2 mirror each other on the antiphase road: equal mean squares
    assert doc["tire_load_rms_front"] == pytest.approx(front, rel=1e-9) == written["tire_load_rms_front"]
    assert doc["ay_meas_wd_rms"] > 0 and doc["ay_meas_wd_rms"] != doc["ay_wd_rms"]
    assert {"tire_tension_fraction_any", "tire_load_rms_rear"} <= set(doc)


def test_with_liftoff_a_tire_in_the_air_loses_its_static_load_and_no_more():
    p = PlantParams()
    K_t, F = p.vehicle.K_t, static_wheel_loads(p)
    n, s = 3001, round(T_SKIP / DT)
    z_t = np.zeros((n, 4))
    z_t[s + 100:s + 200, 2] = -2.0 * F[2] / K_t          # wheel 3 two static deflections in the air
    counted = n - s
    linear, liftoff = road_holding(crafted(z_t), p), road_holding(crafted(z_t), p.with_values(tire_liftoff=True))
    # The linear tire pulls with -2 F_static for 100 samples, the lifted one carries nothing (-F_static).
    assert linear["tire_load_rms_rear"] == pytest.approx(np.sqrt(100 * 4.0 / (2 * counted)), rel=1e-12)
    assert liftoff["tire_load_rms_rear"] == pytest.approx(np.sqrt(100 * 1.0 / (2 * counted)), rel=1e-12)
    assert linear["tire_tension_fraction_3"] == liftoff["tire_tension_fraction_3"] == 100 / counted
    assert liftoff["tire_load_rms_front"] == linear["tire_load_rms_front"] == 0.0
