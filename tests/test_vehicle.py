"""Physics of the linear vehicle model (paper Eqs. 1-8) and its matrices."""
import numpy as np
import pytest

from semiactive.parameters import PlantParams, SuspensionParams
from semiactive.vehicle import (
    INPUT_NAMES,
    N_STATES,
    OUTPUT_INDEX,
    State,
    passive_model,
    stability_factor,
    vehicle_equations,
    vehicle_model,
)

SPEEDS = (16.7, 33.3)   # m/s: the paper's 60 km/h (Sec. 4) and 120 km/h (Fig. 3)


@pytest.mark.parametrize("V", SPEEDS)
@pytest.mark.parametrize("use_suspension_model", (True, False))
def test_passive_vehicle_is_stable(V, use_suspension_model):
    poles = passive_model(PlantParams(V=V, use_suspension_model=use_suspension_model)).poles()
    assert poles.real.max() < -0.1   # margin: the slowest mode decays in well under 10 s


def test_printed_compliance_sign_is_unstable_at_120_kmh():
    # The evidence for model.md §2: Eq. 4 as printed oversteers past its critical speed.
    printed = PlantParams(V=33.3, suspension=SuspensionParams(compliance_sign=-1.0))
    assert passive_model(printed).poles().real.max() > 0
    assert stability_factor(printed) < 0


@pytest.mark.parametrize("V", SPEEDS)
@pytest.mark.parametrize("use_suspension_model", (True, False))
def test_stability_factor(V, use_suspension_model):
    # 1.40e-3 s^2/m^2 from the bicycle-model formula with K' of Eq. 4 (model-notes §1);
    # the paper quotes 1.43e-3. 3 % covers roll steer, which the full model includes.
    A = stability_factor(PlantParams(V=V, use_suspension_model=use_suspension_model))
    assert A == pytest.approx(1.40e-3, rel=0.03)


def _modes(p):
    """(frequency [Hz], dominant state) of each oscillatory mode."""
    w, v = np.linalg.eig(passive_model(p).A)
    # Displacements z_u1..4, z_cg, phi, theta; rotations weighted to corner displacements.
    to_corner = np.array([1, 1, 1, 1, 1, p.vehicle.T_f / 2, p.vehicle.l_f])
    return [(abs(w[k]) / (2 * np.pi), State(int(np.argmax(np.abs(v[:7, k]) * to_corner))).name)
            for k in np.flatnonzero(w.imag > 0)]


def test_bounce_and_wheel_hop_frequencies():
    # Typical passenger car, and what Table 1 gives by hand: sqrt(k_eff / M_b) -> 1.2 Hz,
    # sqrt((K + K_t) / M_t) -> 12 Hz; +-10 % covers the coupling to pitch and damping.
    modes = _modes(PlantParams())
    bounce = [f for f, s in modes if s == "z_cg"]
    hop = [f for f, s in modes if s.startswith("z_u")]
    assert len(bounce) == 1 and bounce[0] == pytest.approx(1.2, rel=0.1)
    assert len(hop) == 4 and all(f == pytest.approx(12.0, rel=0.1) for f in hop)


@pytest.mark.parametrize("use_suspension_model", (True, False))
def test_matrices_are_the_equations(use_suspension_model):
    # The matrices are extracted from vehicle_equations; at a random point they must
    # reproduce it, which also proves the equations are linear.
    p = PlantParams(use_suspension_model=use_suspension_model)
    lin = vehicle_model(p)
    rng = np.random.default_rng(3)
    x, u = rng.normal(size=N_STATES), rng.normal(size=len(INPUT_NAMES))
    xdot, y = vehicle_equations(x, u[:4], u[4:8], u[8], p)
    np.testing.assert_allclose(lin.A @ x + lin.B @ u, xdot, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(lin.C @ x + lin.D @ u, y, rtol=1e-12, atol=1e-9)


def test_general_model_has_no_road_induced_side_force():
    # use_suspension_model=False removes toe change and scuff: strokes do not reach F_y.
    lin = vehicle_model(PlantParams(use_suspension_model=False))
    stroke_states = [State.z_u1, State.z_cg, State.phi, State.dphi, State.dz_u3]
    assert np.all(lin.A[State.F_y1:, stroke_states] == 0)
    with_model = vehicle_model(PlantParams())
    assert np.any(with_model.A[State.F_y1:, [State.phi, State.dphi]] != 0)


def test_static_gain_of_a_raised_road():
    # Raising all four wheels by the same height moves everything up by that height.
    lin = passive_model(PlantParams()).select(inputs=["z_r1", "z_r2", "z_r3", "z_r4"])
    gain = lin.D - lin.C @ np.linalg.solve(lin.A, lin.B)
    raised = gain @ np.ones(4)
    for name, expected in (("z_cg", 1.0), ("phi", 0.0), ("theta", 0.0), ("z_s1", 0.0),
                           ("a_y", 0.0), ("beta", 0.0), ("gamma", 0.0)):
        assert raised[OUTPUT_INDEX[name]] == pytest.approx(expected, abs=1e-9)


CORNERS = (1, 2, 3, 4)   # wheels 1 FL, 2 FR, 3 RL, 4 RR


@pytest.mark.parametrize("use_suspension_model", (True, False))
def test_body_motion_above_a_wheel_minus_the_wheels_is_the_stroke(use_suspension_model):
    # Eq. 2: z_s = z_b - z_u (> 0 in extension) and v_s = v_b - dz_u, at a random point of
    # the equations to rounding (a few ulps of the terms), and exactly as rows of C.
    p = PlantParams(use_suspension_model=use_suspension_model)
    rng = np.random.default_rng(11)
    x, u = rng.normal(size=N_STATES), rng.normal(size=len(INPUT_NAMES))
    _, y = vehicle_equations(x, u[:4], u[4:8], u[8], p)
    lin = vehicle_model(p)
    for i in CORNERS:
        for body, wheel, stroke in ((f"v_b{i}", f"dz_u{i}", f"v_s{i}"), (f"z_b{i}", f"z_u{i}", f"z_s{i}")):
            b, w = y[OUTPUT_INDEX[body]], x[State[wheel]]
            assert abs((b - w) - y[OUTPUT_INDEX[stroke]]) <= 4 * np.finfo(float).eps * max(abs(b), abs(w))
            unit = np.zeros(N_STATES)
            unit[State[wheel]] = 1.0
            row = lin.C[OUTPUT_INDEX[body]]
            assert np.array_equal(row - unit, lin.C[OUTPUT_INDEX[stroke]]), (body, stroke)
            # Body motion only: no unsprung, lateral or force state, and no direct feedthrough.
            wheels = [State[f"{stem}{j}"] for stem in ("z_u", "dz_u") for j in CORNERS]
            assert np.all(row[wheels] == 0) and np.all(row[State.beta:] == 0)
            assert np.all(lin.D[OUTPUT_INDEX[body]] == 0)


def test_body_velocity_above_a_wheel_is_the_rate_of_its_displacement_in_the_model():
    # d(z_b)/dt = C_zb (A x + B u) must be C_vb x: the kinematic rows of A are exact 0/1.
    lin = vehicle_model(PlantParams())
    for i in CORNERS:
        z_b, v_b = lin.C[OUTPUT_INDEX[f"z_b{i}"]], lin.C[OUTPUT_INDEX[f"v_b{i}"]]
        assert np.array_equal(z_b @ lin.A, v_b) and np.all(z_b @ lin.B == 0)
        assert np.any(v_b != 0)


def test_body_above_each_wheel_follows_the_corner_geometry():
    # Heave moves every corner, roll phi > 0 lifts the left (1, 3) and lowers the right
    # (2, 4) by T/2 per rad, pitch theta > 0 lowers the front (1, 2) by l_f, lifts the rear.
    p = PlantParams()
    v = p.vehicle
    expected = {State.z_cg: [1, 1, 1, 1], State.phi: [v.T_f / 2, -v.T_f / 2, v.T_r / 2, -v.T_r / 2],
                State.theta: [-v.l_f, -v.l_f, v.l_r, v.l_r]}
    for position, corners in expected.items():
        x = np.zeros(N_STATES)
        x[position] = 1.0
        x[position + 7] = 2.0                 # the matching rate: dz_cg, dphi, dtheta
        _, y = vehicle_equations(x, np.zeros(4), np.zeros(4), 0.0, p)
        # rel 1e-15: each corner is one row product of three terms, a few roundings.
        assert [y[OUTPUT_INDEX[f"z_b{i}"]] for i in CORNERS] == pytest.approx(corners, rel=1e-15)
        assert [y[OUTPUT_INDEX[f"v_b{i}"]] for i in CORNERS] == pytest.approx(2 * np.array(corners), rel=1e-15)


def test_raised_road_raises_the_body_above_every_wheel_by_the_raise():
    lin = passive_model(PlantParams()).select(inputs=["z_r1", "z_r2", "z_r3", "z_r4"])
    raised = (lin.D - lin.C @ np.linalg.solve(lin.A, lin.B)) @ np.ones(4)
    # abs 1e-9: the DC gain through a solve with A (condition number 6e10, so a bound of
    # cond * eps = 1e-5; measured 6e-16): between the measured and the bound.
    for i in CORNERS:
        assert raised[OUTPUT_INDEX[f"z_b{i}"]] == pytest.approx(1.0, abs=1e-9)
        assert raised[OUTPUT_INDEX[f"v_b{i}"]] == pytest.approx(0.0, abs=1e-9)
