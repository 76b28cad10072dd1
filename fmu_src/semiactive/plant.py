"""The simulated plant: the vehicle with four semi-active dampers, stepped at a fixed step.

The damper (paper Sec. 4.1, Fig. 15): the coefficient command is clamped to
[c_min, c_max] and passes a first-order lag of cut-off ``f_cut``; the force is
``c * v_s``, so the power it takes from the vehicle, c v_s^2, is never negative.

Integration (model.md §6): the plant is linear except for the product c * v_s. Over one
step the road heights, the steer angle and the clamped command are held (they come from
the co-simulation master at communication points); the linear part, lag states
included, is discretised exactly (zero-order hold); the damper force enters as a
first-order hold between its values at both ends of the step, the end value from one
predictor-corrector pass. Matrices are built once, so a step is three small
matrix-vector products (predictor, corrector, outputs) and two products of four
numbers.
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from .domain import WHEELS
from .parameters import PlantParams
from .vehicle import (
    DELTA_IN,
    F_IN,
    F_Y,
    INPUT_NAMES,
    N_STATES,
    OUTPUT_INFO,
    OUTPUT_NAMES,
    V_S_OUT,
    Z_R_IN,
    Z_U,
    LinearModel,
    contact_road,
    static_wheel_loads,
    vehicle_model,
)

N_WHEELS = len(WHEELS)
#: The plant's state: the 20 vehicle states (`vehicle.State`), then the damper lag states.
VEHICLE_STATE = slice(0, N_STATES)
C_STATE = slice(N_STATES, N_STATES + N_WHEELS)
N_PLANT_STATES = C_STATE.stop
PLANT_STATE = slice(0, N_PLANT_STATES)
#: Plant outputs: the vehicle's, then damper forces (c * v_s, > 0 resisting extension)
#: and the damping coefficients after the lag.
PLANT_OUTPUT_INFO = {
    **OUTPUT_INFO,
    **{f"F_d{i}": ("N", f"{w} damper force c * v_s, > 0 resisting extension") for i, w in enumerate(WHEELS, 1)},
    **{f"c_{i}": ("N.s/m", f"{w} damping coefficient after the lag") for i, w in enumerate(WHEELS, 1)},
}
PLANT_OUTPUT_NAMES = tuple(PLANT_OUTPUT_INFO)
PLANT_OUTPUT_INDEX = {name: i for i, name in enumerate(PLANT_OUTPUT_NAMES)}
#: Rows of the plant outputs: the vehicle's (`vehicle.OUTPUT_NAMES`), F_d and c.
Y_VEHICLE = slice(0, len(OUTPUT_NAMES))
Y_F_D = slice(PLANT_OUTPUT_INDEX["F_d1"], PLANT_OUTPUT_INDEX["F_d4"] + 1)
Y_C = slice(PLANT_OUTPUT_INDEX["c_1"], PLANT_OUTPUT_INDEX["c_4"] + 1)

#: The nine inputs a step holds, the plant FMU's list [z_r1..4, c_cmd1..4, delta_f]: the
#: vehicle's inputs (`vehicle.INPUT_NAMES`) with the coefficient commands in the place of
#: the corner forces (the dampers make the forces from them).
N_HELD = len(INPUT_NAMES)
Z_R_HELD, C_CMD_HELD, DELTA_HELD = Z_R_IN, F_IN, DELTA_IN
#: `DiscretePlant`'s work vector w = [x, held inputs, F_d, dF_d], also the order of the rows
#: and columns of the matrix whose exponential gives the step; without dF_d (`W_PREDICTOR`)
#: it is the predictor's. The step's result is r = [x+, v_s+] (`PLANT_STATE`, `R_V_S`).
W_HELD = slice(N_PLANT_STATES, N_PLANT_STATES + N_HELD)
W_Z_R = slice(W_HELD.start + Z_R_HELD.start, W_HELD.start + Z_R_HELD.stop)
W_F_D = slice(W_HELD.stop, W_HELD.stop + N_WHEELS)
W_DF_D = slice(W_F_D.stop, W_F_D.stop + N_WHEELS)
W_PREDICTOR = slice(0, W_DF_D.start)
N_WORK = W_DF_D.stop
R_V_S = slice(N_PLANT_STATES, N_PLANT_STATES + N_WHEELS)
#: The positions of the coefficient commands in the held inputs, for the step path's clamp.
_C_CMD_POSITIONS = tuple(range(C_CMD_HELD.start, C_CMD_HELD.stop))


def damper_rate(p: PlantParams) -> float:
    """1/s, the damper lag's corner frequency 2 pi f_cut."""
    return 2.0 * np.pi * p.damper.f_cut


def plant_rhs(t, x, z_r, c_cmd, delta_f, lin: LinearModel, p: PlantParams):
    """Continuous right-hand side of the plant (vehicle, 24 states with the damper lags).

    The reference for the discretisation (tests integrate it with ``solve_ivp``).
    """
    c = x[C_STATE]
    v_s = lin.C[V_S_OUT] @ x[VEHICLE_STATE]
    F = -c * v_s
    u = np.concatenate([z_r, F, [delta_f]])
    xdot = lin.A @ x[VEHICLE_STATE] + lin.B @ u
    cdot = damper_rate(p) * (np.clip(c_cmd, p.damper.c_min, p.damper.c_max) - c)
    return np.concatenate([xdot, cdot])


class DiscretePlant:
    """The plant advanced by a fixed step ``dt``; the state starts at the static equilibrium.

    Parameters
    ----------
    p : PlantParams
    dt : float
        Step [s], the co-simulation communication step (1 ms).
    outputs : sequence of str, optional
        The outputs `y` holds, in this order (default: all of `PLANT_OUTPUT_NAMES`).

    Attributes
    ----------
    x : ndarray, shape (24,)
        The 20 vehicle states (`State`) and the four damping coefficients [N s/m].
    y : ndarray
        The outputs at the current state.
    """

    def __init__(self, p: PlantParams, dt: float, outputs=PLANT_OUTPUT_NAMES):
        self.p, self.dt, self.outputs = p, float(dt), tuple(outputs)
        # p.tire_liftoff: a tire that would be in tension leaves the road instead, with no
        # load and no side force (`_step_held_liftoff`, docs/model.md §13); else the
        # paper's linear tire, which also pulls (the step path is then the same as ever).
        self.tire_liftoff = p.tire_liftoff
        lin = vehicle_model(p)
        nx = N_PLANT_STATES
        w = damper_rate(p)
        # Continuous augmented system: state (x, c); held inputs (z_r, c_target, delta_f);
        # first-order-hold input F_d = -F, the damper forces c * v_s.
        A = np.zeros((nx, nx))
        A[VEHICLE_STATE, VEHICLE_STATE] = lin.A
        A[C_STATE, C_STATE] = -w * np.eye(N_WHEELS)
        B_hold = np.zeros((nx, N_HELD))
        B_hold[VEHICLE_STATE, Z_R_HELD] = lin.B[:, Z_R_IN]
        B_hold[C_STATE, C_CMD_HELD] = w * np.eye(N_WHEELS)
        B_hold[VEHICLE_STATE, DELTA_HELD] = lin.B[:, DELTA_IN]
        B_Fd = np.zeros((nx, N_WHEELS))
        B_Fd[VEHICLE_STATE] = -lin.B[:, F_IN]
        # expm of [[A, B_hold, B_Fd, 0], [0, 0, 0, 0], [0, 0, 0, I/dt], [0, 0, 0, 0]] * dt
        # (rows and columns in the order of the work vector) gives Phi, the ZOH input
        # matrices and the two FOH matrices (Gamma0, Gamma1).
        M = np.zeros((N_WORK, N_WORK))
        M[PLANT_STATE, PLANT_STATE] = A
        M[PLANT_STATE, W_HELD] = B_hold
        M[PLANT_STATE, W_F_D] = B_Fd
        M[W_F_D, W_DF_D] = np.eye(N_WHEELS) / self.dt
        E = expm(M * self.dt)
        # The work vector w = [x, z_r, c_target, delta_f, F_d, dF_d]: the state, the held
        # inputs, the damper forces at the current state (the start of the next step's
        # first-order hold) and the predicted change of F_d over the step.
        # One matrix maps it to the state at the end of the step and the stroke
        # velocities there: [x+, v_s+] = step @ w; without the dF_d columns it is the
        # predictor.
        v_s = np.zeros((N_WHEELS, nx))
        v_s[:, VEHICLE_STATE] = lin.C[V_S_OUT]
        phi = E[PLANT_STATE]                   # [Phi, ZOH inputs, Gamma0, Gamma1]
        self._step = np.ascontiguousarray(np.vstack([phi, v_s @ phi]))
        self._predictor = np.ascontiguousarray(self._step[:, W_PREDICTOR])   # without dF_d
        self._v_s = v_s
        # The outputs from the work vector at the end of the step: the vehicle's, the
        # damper forces F_d and the coefficients c.
        out = np.zeros((len(PLANT_OUTPUT_NAMES), N_WORK))
        out[Y_VEHICLE, VEHICLE_STATE] = lin.C
        out[Y_VEHICLE, W_Z_R] = lin.D[:, Z_R_IN]        # tire deflections see the road
        out[Y_VEHICLE, W_F_D] = -lin.D[:, F_IN]
        out[Y_F_D, W_F_D] = np.eye(N_WHEELS)
        out[Y_C, C_STATE] = np.eye(N_WHEELS)
        self._out = np.ascontiguousarray(out[[PLANT_OUTPUT_INDEX[name] for name in self.outputs]])
        self._c_min, self._c_max = p.damper.c_min, p.damper.c_max
        self._w = np.zeros(N_WORK)
        self._r = np.zeros(R_V_S.stop)         # [x+, v_s+]
        # Views, made once (the step path writes through them).
        self._held = self._w[W_HELD]
        self._F_d, self._dF_d = self._w[W_F_D], self._w[W_DF_D]
        self._w_predictor = self._w[W_PREDICTOR]
        self._x, self._c, self._v = self._r[PLANT_STATE], self._r[C_STATE], self._r[R_V_S]
        self.y = np.zeros(len(self.outputs))
        if self.tire_liftoff:
            self._init_liftoff(A, B_hold, v_s)
        self.reset()

    def _init_liftoff(self, A, B_hold, v_s) -> None:
        """The matrices of `_step_held_liftoff`: its road heights rise linearly over a
        step (first-order hold, as the damper forces), by the expm of
        [[A, B_r, 0], [0, 0, I/dt], [0, 0, 0]] * dt, whose corner block maps the rise."""
        # Rows and columns: [x, road heights, their rise over the step].
        road = slice(N_PLANT_STATES, N_PLANT_STATES + N_WHEELS)
        rise = slice(road.stop, road.stop + N_WHEELS)
        M = np.zeros((rise.stop, rise.stop))
        M[PLANT_STATE, PLANT_STATE] = A
        M[PLANT_STATE, road] = B_hold[:, Z_R_HELD]
        M[road, rise] = np.eye(N_WHEELS) / self.dt
        gamma1 = expm(M * self.dt)[PLANT_STATE, rise]
        self._step_road = np.ascontiguousarray(np.vstack([gamma1, v_s @ gamma1]))   # [x+, v_s+] per rise
        self._static = static_wheel_loads(self.p)
        self._lift = self._static / self.p.vehicle.K_t      # static tire deflections
        self.step_held = self._step_held_liftoff           # the instance's step path

    def reset(self, damping=None) -> None:
        """Back to the static equilibrium with the given (default: passive) coefficients."""
        self._w[:] = 0.0
        c = np.clip(np.asarray(self.p.damper.passive if damping is None else damping, float),
                    self._c_min, self._c_max)
        self._w[C_STATE] = c
        self._held[C_CMD_HELD] = c
        self._update_outputs()

    def with_step(self, dt: float) -> "DiscretePlant":
        """The same plant, in its current state, discretised for another step ``dt``."""
        other = DiscretePlant(self.p, dt, self.outputs)
        other._w[:] = self._w
        other._update_outputs()
        return other

    def state(self) -> dict[str, np.ndarray]:
        """Everything a step depends on, as copies: the work vector (state, held inputs,
        damper forces), the outputs and the step the matrices are built for."""
        return {"w": self._w.copy(), "y": self.y.copy(), "dt": np.array(self.dt)}

    def restore(self, state: dict[str, np.ndarray]) -> "DiscretePlant":
        """This plant back in `state` (from `state()` of a plant with the same parameters
        and outputs); if it was taken at another step, a new plant discretised for that
        step, in that state. Bit for bit: nothing is recomputed."""
        dt = float(state["dt"])
        if not 0.0 < dt < np.inf:
            raise ValueError(f"its step dt = {dt!r} s is not allowed: finite and > 0")
        plant = self if dt == self.dt else DiscretePlant(self.p, dt, self.outputs)
        plant._w[:] = state["w"]          # in place: the step path holds views of _w and y
        plant.y[:] = state["y"]
        return plant

    @property
    def x(self) -> np.ndarray:
        return self._w[PLANT_STATE]

    def step(self, z_r, c_cmd, delta_f: float = 0.0) -> None:
        """Advance by one step with inputs held: road heights z_r [m] (4), coefficient
        commands c_cmd [N s/m] (4, clamped to [c_min, c_max] here), steer delta_f [rad]."""
        self.step_held([*z_r, *c_cmd, delta_f])

    def step_held(self, u: list) -> None:
        """`step` with the nine inputs in one list [z_r1..4, c_cmd1..4, delta_f], which it
        may change (the plant FMU's form: its inputs arrive as one list)."""
        lo, hi = self._c_min, self._c_max
        for i in _C_CMD_POSITIONS:
            c = u[i]
            u[i] = lo if c < lo else hi if c > hi else c
        self._held[:] = u
        # Predictor (F_d held), the damper forces it gives at the end of the step, and
        # the corrected step with F_d rising linearly to them.
        w, r, dF_d = self._w, self._r, self._dF_d
        np.dot(self._predictor, self._w_predictor, out=r)
        np.multiply(self._c, self._v, out=dF_d)
        dF_d -= self._F_d
        np.dot(self._step, w, out=r)
        w[PLANT_STATE] = self._x
        np.multiply(self._c, self._v, out=self._F_d)
        np.dot(self._out, w, out=self.y)

    def _step_held_liftoff(self, u: list) -> None:
        """`step_held` with tires that leave the road (docs/model.md §13).

        A tire acts against `contact_road`: the road itself while the tire is loaded,
        else the height where it carries no load. That road is evaluated at the start of
        the step and, for the corrector, at the predicted end, and rises linearly in
        between (like the damper forces). A tire without load at the end of the step
        loses its side force (the F_y state is set to zero: no load, no grip); it builds
        up again through the lag of Eq. 5 once the tire is back on the road. The outputs
        keep the geometric z_t = z_r - z_u.
        """
        lo, hi = self._c_min, self._c_max
        for i in _C_CMD_POSITIONS:
            c = u[i]
            u[i] = lo if c < lo else hi if c > hi else c
        self._held[:] = u
        w, r, dF_d = self._w, self._r, self._dF_d
        z_r = np.array(u[Z_R_HELD])
        felt = self._held[Z_R_HELD]                  # the held road heights, as the tires feel them
        felt[:] = contact_road(z_r, w[Z_U], self._lift)
        np.dot(self._predictor, self._w_predictor, out=r)
        np.multiply(self._c, self._v, out=dF_d)
        dF_d -= self._F_d
        rise = contact_road(z_r, r[Z_U], self._lift) - felt
        np.dot(self._step, w, out=r)
        r += self._step_road @ rise
        w[PLANT_STATE] = self._x
        felt[:] = z_r
        w[F_Y][self._static + self.p.vehicle.K_t * (z_r - w[Z_U]) <= 0.0] = 0.0
        np.multiply(self._c, self._v, out=self._F_d)
        np.dot(self._out, w, out=self.y)

    def _update_outputs(self) -> None:
        """F_d and the outputs from the state (after a reset or a change of step)."""
        w = self._w
        self._F_d[:] = w[C_STATE] * (self._v_s @ w[PLANT_STATE])
        np.dot(self._out, w, out=self.y)
