"""The simulated plant: integration accuracy, semi-active damper, dissipation, symmetry, equilibrium."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from semiactive.parameters import DamperParams, PlantParams
from semiactive.plant import (
    C_CMD_HELD,
    C_STATE,
    DELTA_HELD,
    N_HELD,
    N_PLANT_STATES,
    N_WORK,
    PLANT_OUTPUT_INDEX,
    PLANT_OUTPUT_NAMES,
    PLANT_STATE,
    R_V_S,
    VEHICLE_STATE,
    W_DF_D,
    W_F_D,
    W_HELD,
    W_PREDICTOR,
    W_Z_R,
    Y_C,
    Y_F_D,
    Y_VEHICLE,
    Z_R_HELD,
    DiscretePlant,
    damper_rate,
    plant_rhs,
)
from semiactive.road import RoadInput, RoadProfile
from semiactive.vehicle import (
    INPUT_NAMES,
    OUTPUT_NAMES,
    V_S_OUT,
    State,
    static_wheel_loads,
    vehicle_equations,
    vehicle_model,
)

DT = 1e-3   # s, the co-simulation exchange step


def out(Y, name):
    return Y[:, PLANT_OUTPUT_INDEX[name]]


def run(plant, z_r, c_cmd):
    """Plant outputs after each step, for per-step inputs (n, 4)."""
    Y = np.empty((len(z_r), len(plant.y)))
    for k in range(len(z_r)):
        plant.step(z_r[k], c_cmd[k])
        Y[k] = plant.y
    return Y


def switching_commands(n, seed=0, hold=50):
    """Commands jumping between c_min and c_max every ``hold`` steps: the hardest case for
    the damper-force hold, far rougher than any controller's."""
    rng = np.random.default_rng(seed)
    return rng.choice([100.0, 10000.0], size=(n // hold + 1, 4)).repeat(hold, axis=0)[:n]


@pytest.mark.parametrize("phase, name", (("coordinate", "a_z"), ("antiphase", "a_y")))
def test_step_agrees_with_a_tight_solve_ivp_solution(phase, name):
    p = PlantParams()
    n = 10_000                                          # 10 s at 1 ms
    road = RoadInput(RoadProfile.iso8608("C", seed=2), p.V, p.vehicle.wheelbase, phase)
    z_r = road.heights_array((np.arange(n) + 1) * DT)   # held over each step, as in the loop
    c_cmd = switching_commands(n)
    Y = run(DiscretePlant(p, DT), z_r, c_cmd)

    lin = vehicle_model(p)
    x = np.zeros(N_PLANT_STATES)
    x[C_STATE] = p.damper.passive
    ref = np.empty(n)
    for k in range(n):   # the inputs are constant within a step, so integrate step by step
        x = solve_ivp(plant_rhs, (0.0, DT), x, method="DOP853", rtol=1e-10, atol=1e-13,
                      args=(z_r[k], c_cmd[k], 0.0, lin, p)).y[:, -1]
        F = -x[C_STATE] * (lin.C[V_S_OUT] @ x[VEHICLE_STATE])
        ref[k] = vehicle_equations(x[:20], z_r[k], F, 0.0, p)[1][lin.outputs.index(name)]
    # The bound; measured 0.3 % (docs/model.md §6).
    error = np.sqrt(np.mean((out(Y, name) - ref) ** 2) / np.mean(ref ** 2))
    assert error <= 0.01, f"{name}: relative RMS error {error:.2%}"


def test_the_work_vector_and_the_outputs_are_where_their_names_say():
    # w = [x, held inputs, F_d, dF_d], one block after the other and nothing else; the
    # predictor's part is w without dF_d.
    blocks = (PLANT_STATE, W_HELD, W_F_D, W_DF_D)
    assert [b.start for b in blocks] == [0] + [b.stop for b in blocks[:-1]] and blocks[-1].stop == N_WORK
    assert W_PREDICTOR == slice(0, W_DF_D.start) and PLANT_STATE.stop == N_PLANT_STATES
    # The held inputs are the vehicle's inputs with the commands in the place of the forces.
    held = list(INPUT_NAMES)
    held[C_CMD_HELD] = [f"c_cmd{i}" for i in (1, 2, 3, 4)]
    assert len(held) == N_HELD and held[Z_R_HELD] == ["z_r1", "z_r2", "z_r3", "z_r4"]
    assert held[DELTA_HELD] == "delta_f"
    assert PLANT_OUTPUT_NAMES[Y_VEHICLE] == OUTPUT_NAMES
    assert PLANT_OUTPUT_NAMES[Y_F_D] + PLANT_OUTPUT_NAMES[Y_C] == PLANT_OUTPUT_NAMES[len(OUTPUT_NAMES):]
    # A step writes what the names say: the held inputs (commands clamped), F_d = c * v_s,
    # the F_d and c outputs.
    p = PlantParams()
    plant = DiscretePlant(p, DT)
    assert plant._w.shape == (N_WORK,)
    u = [0.01, -0.02, 0.005, 0.0, 1e5, 0.0, 1500.0, 1200.0, 0.001]
    plant.step_held(list(u))
    c_held = np.clip(u[4:8], p.damper.c_min, p.damper.c_max)
    assert list(plant._w[W_HELD]) == [*u[:4], *c_held, u[8]] and list(plant._w[W_Z_R]) == u[:4]
    # The step's result r = [x+, v_s+]; its v_s+ rows are those of the v_s outputs.
    assert np.array_equal(plant._r[PLANT_STATE], plant.x)
    assert np.array_equal(plant._w[W_F_D], plant.x[C_STATE] * plant._r[R_V_S])
    v_s = [plant.y[PLANT_OUTPUT_INDEX[f"v_s{i}"]] for i in (1, 2, 3, 4)]
    # (v_s Phi) w against v_s (Phi w): one product, associated otherwise, so a few ulps apart.
    np.testing.assert_allclose(plant._r[R_V_S], v_s, rtol=1e-12)
    assert np.array_equal(plant.y[Y_F_D], plant._w[W_F_D]) and np.array_equal(plant.y[Y_C], plant.x[C_STATE])


def test_damper_command_is_clamped_and_lagged():
    p = PlantParams(damper=DamperParams(c_min=300.0, c_max=5000.0))
    plant = DiscretePlant(p, DT)
    n = 200
    Y = run(plant, np.zeros((n, 4)), np.tile([1e6, -50.0, 2000.0, 300.0], (n, 1)))
    # The lag from the passive (C_f, C_f, C_r, C_r) start to the clamped target, exact
    # because the lag is discretised exactly: 1e-9 relative is round-off.
    t = (np.arange(n) + 1) * DT
    target = np.array([5000.0, 300.0, 2000.0, 300.0])
    start = np.array(p.damper.passive)
    expected = target + (start - target) * np.exp(-damper_rate(p) * t)[:, None]
    got = np.stack([out(Y, f"c_{i}") for i in range(1, 5)], axis=1)
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    assert got.min() >= 300.0 and got.max() <= 5000.0


def test_damper_only_dissipates():
    p = PlantParams()
    n = 3000
    road = RoadInput(RoadProfile.iso8608("E", seed=4), p.V, p.vehicle.wheelbase, "antiphase")
    Y = run(DiscretePlant(p, DT), road.heights_array((np.arange(n) + 1) * DT), switching_commands(n, 1))
    for i in range(1, 5):
        power = out(Y, f"F_d{i}") * out(Y, f"v_s{i}")     # taken from the vehicle
        assert power.min() >= 0.0
        assert np.all((out(Y, f"c_{i}") >= p.damper.c_min) & (out(Y, f"c_{i}") <= p.damper.c_max))


def vertical_energy(p, x):
    """J, kinetic + spring + tire energy of the vertical motion, with the destabilising
    gravity terms of roll and pitch (Eq. 1) as negative potential energy."""
    v = p.vehicle
    lin = vehicle_model(p)
    z_s = x[:, :20] @ lin.C[lin.rows("z_s1", "z_s2", "z_s3", "z_s4")].T
    K = np.array([v.K_f, v.K_f, v.K_r, v.K_r])
    S = State
    kinetic = 0.5 * (v.M_b * x[:, S.dz_cg] ** 2 + v.I_r * x[:, S.dphi] ** 2 + v.I_p * x[:, S.dtheta] ** 2
                     + v.M_t * (x[:, S.dz_u1:S.dz_u4 + 1] ** 2).sum(axis=1))
    potential = 0.5 * ((K * z_s ** 2).sum(axis=1) + v.K_t * (x[:, S.z_u1:S.z_u4 + 1] ** 2).sum(axis=1)
                       - v.M_b * v.g * (v.H_r * x[:, S.phi] ** 2 + v.H_p * x[:, S.theta] ** 2))
    return kinetic + potential


def test_free_vertical_motion_loses_energy():
    # Without the suspension model the vertical motion does not drive the side forces,
    # and the coordinate-phase start excites no roll: a conservative system with dampers.
    p = PlantParams(use_suspension_model=False)
    plant = DiscretePlant(p, DT)
    plant.x[State.z_cg] = 0.05
    plant.x[State.theta] = 0.01
    n = 3000
    commands = switching_commands(n, 2)
    X = np.empty((n, N_PLANT_STATES))
    for k in range(n):
        plant.step(np.zeros(4), commands[k])
        X[k] = plant.x
    E = vertical_energy(p, X)
    assert E[-1] < 1e-3 * E[0]
    # Non-increasing up to the integration error of one step (1e-6 of the start energy).
    assert np.diff(E).max() <= 1e-6 * E[0]


@pytest.mark.parametrize("use_suspension_model", (True, False))
def test_road_symmetry(use_suspension_model):
    p = PlantParams(use_suspension_model=use_suspension_model)
    n = 3000
    t = (np.arange(n) + 1) * DT
    scale = {}
    for phase in ("coordinate", "antiphase"):
        road = RoadInput(RoadProfile.iso8608("C", seed=3), p.V, p.vehicle.wheelbase, phase)
        commands = np.tile(p.damper.passive, (n, 1))
        scale[phase] = run(DiscretePlant(p, DT), road.heights_array(t), commands)
    coordinate, antiphase = scale["coordinate"], scale["antiphase"]
    # Exact symmetry of the equations; 1e-9 of the excited motion's amplitude is round-off.
    for name in ("phi", "a_phi", "a_y", "beta", "gamma"):
        assert np.abs(out(coordinate, name)).max() <= 1e-9 * np.abs(out(antiphase, name)).max()
    # Toe change steers the left and right wheels oppositely: each axle's sum vanishes.
    for left, right in (("F_y1", "F_y2"), ("F_y3", "F_y4")):
        axle = out(coordinate, left) + out(coordinate, right)
        assert np.abs(axle).max() <= 1e-9 * np.abs(out(antiphase, left)).max()
    for name in ("z_cg", "a_z", "theta"):
        assert np.abs(out(antiphase, name)).max() <= 1e-9 * np.abs(out(coordinate, name)).max()


def test_raised_road_settles_the_body_at_the_raise():
    p = PlantParams()
    n = 15_000
    raise_ = 0.05
    Y = run(DiscretePlant(p, DT), np.full((n, 4), raise_), np.tile(p.damper.passive, (n, 1)))
    # After 15 s (over 20 time constants of the slowest mode) the residue is < 1e-6 m.
    assert out(Y, "z_cg")[-1] == pytest.approx(raise_, abs=1e-6)
    for name in ("phi", "theta", "z_s1", "z_s4", "beta", "gamma"):
        assert abs(out(Y, name)[-1]) < 1e-6


BODY_ABOVE_WHEELS = tuple(f"{stem}{i}" for stem in ("v_b", "z_b") for i in (1, 2, 3, 4))


def test_body_velocity_above_each_wheel_is_the_rate_of_its_displacement():
    """Finite differences of z_b_i over each 1 ms step against the step's trapezoid mean of
    v_b_i, on a rough road with switching dampers.

    Within a step the discretisation is the exact solution of the continuous model for
    its inputs, in which dz_b/dt = v_b, so the only difference is the trapezoid rule's
    error h^2/12 |dv_b^2/dt^2| = h^2/12 |da_b/dt| at some point of the step. The body's
    jerk is estimated from the a_z_i outputs (their per-step slope); the factor 2 covers
    its peak inside a step, above the per-step mean (the damper-force slope and the held
    road change at each step). Measured: 1.02-1.03 of h^2/12 max|da_z/dt|, 1e-4 to 6e-4
    of the peak body velocity."""
    p = PlantParams()
    n = 5000
    road = RoadInput(RoadProfile.iso8608("C", seed=2), p.V, p.vehicle.wheelbase, "antiphase")
    plant = DiscretePlant(p, DT)
    y0 = plant.y.copy()
    Y = np.vstack([y0, run(plant, road.heights_array((np.arange(n) + 1) * DT), switching_commands(n, 3))])
    for i in (1, 2, 3, 4):
        z, v, a = out(Y, f"z_b{i}"), out(Y, f"v_b{i}"), out(Y, f"a_z{i}")
        error = np.abs(np.diff(z) / DT - (v[1:] + v[:-1]) / 2)
        bound = 2 * DT ** 2 / 12 * np.abs(np.diff(a) / DT).max()
        assert error.max() <= bound, (i, error.max(), bound)
        # Not a vacuous bound: the body moves, and one step's lag would be far outside it.
        assert bound < 1e-2 * np.abs(v).max()
        assert np.abs(np.diff(z) / DT - v[:-1]).max() > 10 * bound


def test_body_above_the_left_and_right_wheels_moves_alike_on_the_coordinate_road():
    # Both tracks see the same heights: v_b1 = v_b2, v_b3 = v_b4 (and z_b) to round-off,
    # 1e-9 of the motion as in test_road_symmetry (measured 1.3e-15 m/s of 0.22 m/s: the
    # roll is round-off, not exactly 0, so not bit for bit).
    for use_suspension_model in (True, False):
        p = PlantParams(use_suspension_model=use_suspension_model)
        n = 3000
        road = RoadInput(RoadProfile.iso8608("C", seed=3), p.V, p.vehicle.wheelbase, "coordinate")
        Y = run(DiscretePlant(p, DT), road.heights_array((np.arange(n) + 1) * DT), np.tile(p.damper.passive, (n, 1)))
        for stem in ("v_b", "z_b"):
            for left, right in ((1, 2), (3, 4)):
                scale = np.abs(out(Y, f"{stem}{left}")).max()
                assert scale > 0
                assert np.abs(out(Y, f"{stem}{left}") - out(Y, f"{stem}{right}")).max() <= 1e-9 * scale


def test_body_above_each_wheel_is_at_rest_at_the_static_equilibrium():
    # Positions are deviations from the static equilibrium: at the start, and on a flat
    # road, the body is still, exactly.
    p = PlantParams()
    plant = DiscretePlant(p, DT)
    rows = [PLANT_OUTPUT_INDEX[name] for name in BODY_ABOVE_WHEELS]
    assert np.all(plant.y[rows] == 0.0)
    Y = run(plant, np.zeros((200, 4)), switching_commands(200, 4))
    assert np.all(Y[:, rows] == 0.0)
    plant.reset(damping=(5000.0, 100.0, 3000.0, 800.0))
    assert np.all(plant.y[rows] == 0.0)


# -- Tires that leave the road (docs/model.md §13) -------------------------------------------

def bump(x, height=0.1, length=1.0, start=5.0):
    """m, a cosine bump of ``height`` over ``length`` from ``start`` (x in m)."""
    s = (x - start) / length
    return np.where((s > 0) & (s < 1), height * 0.5 * (1 - np.cos(2 * np.pi * s)), 0.0)


def bump_road(p, n, left_only=False):
    """(n, 4) road heights at the end of each step: the bump under the front, then the
    rear wheels (both tracks, or the left one only)."""
    x = p.V * (np.arange(n) + 1) * DT
    front, rear = bump(x), bump(x - p.vehicle.wheelbase)
    right = 0.0 if left_only else 1.0
    return np.stack([front, right * front, rear, right * rear], axis=1)


def tire_loads_from_the_wheels(p, Y):
    """N, (n - 1, 4) total tire load per step from each wheel's momentum balance, read off
    the outputs (not the plant's tire law): M_t dv_u/dt = F_tire - F_static - K z_s - F_d
    over a step, the suspension forces averaged by the trapezoidal rule."""
    v = p.vehicle
    rows = {s: [PLANT_OUTPUT_INDEX[f"{s}{i}"] for i in (1, 2, 3, 4)] for s in ("v_b", "v_s", "z_s", "F_d")}
    dz_u = Y[:, rows["v_b"]] - Y[:, rows["v_s"]]
    susp = np.array([v.K_f, v.K_f, v.K_r, v.K_r]) * Y[:, rows["z_s"]] + Y[:, rows["F_d"]]
    return static_wheel_loads(p) + v.M_t * np.diff(dz_u, axis=0) / DT - 0.5 * (susp[1:] + susp[:-1])


def geometric_loads(p, Y):
    """N, F_static + K_t z_t: the linear tire's load, < 0 in tension, <= 0 off the road."""
    z_t = Y[:, [PLANT_OUTPUT_INDEX[f"z_t{i}"] for i in (1, 2, 3, 4)]]
    return static_wheel_loads(p) + p.vehicle.K_t * z_t


def test_liftoff_changes_nothing_while_every_tire_is_loaded():
    p = PlantParams()
    n = 3000
    road = RoadInput(RoadProfile.iso8608("C", seed=2), p.V, p.vehicle.wheelbase, "antiphase")
    # Commands between 500 and 5000 N s/m (c_max switching pulls tires into tension here).
    z_r, c_cmd = road.heights_array((np.arange(n) + 1) * DT), 500.0 + 0.45 * switching_commands(n)
    Y = run(DiscretePlant(p, DT), z_r, c_cmd)
    assert geometric_loads(p, Y).min() > 0.1 * static_wheel_loads(p).min()     # never lifts (measured 0.25)
    assert np.array_equal(run(DiscretePlant(p.with_values(tire_liftoff=True), DT), z_r, c_cmd), Y)    # bit for bit


def test_a_high_bump_lifts_the_wheels_and_their_tires_never_pull():
    p = PlantParams()
    n = 1500
    z_r, c_cmd = bump_road(p, n), np.tile(p.damper.passive, (n, 1))
    linear = run(DiscretePlant(p, DT), z_r, c_cmd)
    liftoff = run(DiscretePlant(p.with_values(tire_liftoff=True), DT), z_r, c_cmd)
    F_static = static_wheel_loads(p)
    # The linear tire pulls the thrown-up wheel back with over -2 F_static (measured -21.5 kN).
    assert tire_loads_from_the_wheels(p, linear).min() < -2 * F_static.max()
    loads = tire_loads_from_the_wheels(p, liftoff)
    off = geometric_loads(p, liftoff) <= 0
    airborne = off[1:] & off[:-1]                       # steps spent in the air
    assert airborne[:, 0].sum() > 20 and airborne[:, 2].sum() > 20        # tens of ms in the air
    # Never pulling, and none in the air: 1 % of the static load covers the trapezoidal
    # average of the suspension force over a step (measured: 7 N, 0.13 %).
    assert loads.min() > -0.01 * F_static.min()
    assert np.abs(loads[airborne]).max() < 0.01 * F_static.min()


def test_a_lifted_tire_has_no_side_force():
    p = PlantParams()
    n = 1500
    z_r, c_cmd = bump_road(p, n, left_only=True), np.tile(p.damper.passive, (n, 1))
    F_y = [PLANT_OUTPUT_INDEX[f"F_y{i}"] for i in (1, 2, 3, 4)]
    linear = run(DiscretePlant(p, DT), z_r, c_cmd)
    liftoff = run(DiscretePlant(p.with_values(tire_liftoff=True), DT), z_r, c_cmd)
    airborne = geometric_loads(p, liftoff) <= 0
    assert airborne[:, 0].any() and not airborne[:, 1].any()             # the left wheels only
    assert np.all(liftoff[:, F_y][airborne] == 0.0)
    assert np.abs(linear[:, F_y][airborne]).min() > 0.0 and np.abs(liftoff[:, F_y[1]]).max() > 10.0


def test_liftoff_agrees_with_a_tight_solve_ivp_solution():
    # On both tracks the bump excites no lateral motion (F_y cancels in every sum), so the
    # vertical motion is the plant's continuous equations with the tire law max(0, load),
    # written here on its own.
    p = PlantParams()
    n = 1000
    z_r, c_cmd = bump_road(p, n), np.tile(p.damper.passive, (n, 1))
    Y = run(DiscretePlant(p.with_values(tire_liftoff=True), DT), z_r, c_cmd)
    lin, lift = vehicle_model(p), static_wheel_loads(p) / p.vehicle.K_t

    def rhs(t, x, z_r_k):       # the road pushes only: below the wheel by more than lift, no load
        felt = np.where(z_r_k - x[:4] < -lift, x[:4] - lift, z_r_k)
        return plant_rhs(t, x, felt, c_cmd[0], 0.0, lin, p)
    x = np.zeros(N_PLANT_STATES)
    x[C_STATE] = p.damper.passive
    z_u = np.empty((n, 4))
    for k in range(n):
        x = solve_ivp(rhs, (0.0, DT), x, method="DOP853", rtol=1e-10, atol=1e-13, args=(z_r[k],)).y[:, -1]
        z_u[k] = x[:4]
    rows = [PLANT_OUTPUT_INDEX[f"{s}{i}"] for s in ("z_b", "z_s") for i in (1, 2, 3, 4)]
    plant_z_u = Y[:, rows[:4]] - Y[:, rows[4:]]
    # The bound of the plant's own accuracy test (1 %), on the wheel travel over the bump.
    error = np.sqrt(np.mean((plant_z_u - z_u) ** 2) / np.mean(z_u ** 2))
    assert error <= 0.01, f"relative RMS error of z_u {error:.2%}"
