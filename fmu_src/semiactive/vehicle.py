"""The full-vehicle model of the paper: Eqs. 1-5 and 8, one copy, linear in state and input.

``vehicle_equations`` states the equations as printed (with the corrections of
``docs/model.md``); every matrix used elsewhere -- the simulated plant, the linear
design model, the controller synthesis -- is extracted from it by linearity, so there is
no second copy of the physics to drift.

Wheels are numbered 1 front-left, 2 front-right, 3 rear-left, 4 rear-right. Axes
follow ISO 8855: x forward, y left, z up; roll phi > 0 lifts the left side, pitch
theta > 0 lowers the nose. Positions are deviations from the static equilibrium.

``F`` is the vertical force of the suspension element at each corner *on the body*
besides the spring (upward positive, the reaction acts on the wheel): the paper's
actuator force F_i in the design model, ``-c_i * v_s_i`` for a damper.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from .domain import WHEELS as WHEEL_NAMES
from .parameters import PlantParams

WHEELS = (1, 2, 3, 4)


def _numbered(*stems: str) -> tuple[str, ...]:
    return tuple(f"{s}{i}" for s in stems for i in WHEELS)


class State(IntEnum):
    """The 20 states of paper Eq. 6, in its order."""

    z_u1 = 0
    z_u2 = 1
    z_u3 = 2
    z_u4 = 3
    z_cg = 4
    phi = 5
    theta = 6
    dz_u1 = 7
    dz_u2 = 8
    dz_u3 = 9
    dz_u4 = 10
    dz_cg = 11
    dphi = 12
    dtheta = 13
    beta = 14
    gamma = 15
    F_y1 = 16
    F_y2 = 17
    F_y3 = 18
    F_y4 = 19


N_STATES = len(State)
STATE_NAMES = tuple(s.name for s in State)
Z_U = slice(State.z_u1, State.z_u4 + 1)
DZ_U = slice(State.dz_u1, State.dz_u4 + 1)
F_Y = slice(State.F_y1, State.F_y4 + 1)

#: Inputs of the vehicle: road heights, corner forces on the body, front-wheel steer angle.
INPUT_NAMES = _numbered("z_r") + _numbered("F_") + ("delta_f",)
Z_R_IN = slice(0, 4)
F_IN = slice(4, 8)
DELTA_IN = 8

#: Outputs: everything the FMUs, the controller and the metrics use.
OUTPUT_NAMES = (
    _numbered("a_z")        # m/s^2, body vertical acceleration above each wheel
    + _numbered("v_b")      # m/s, body vertical velocity above each wheel (Eq. 2's body term)
    + _numbered("z_b")      # m, body vertical displacement above each wheel
    + _numbered("v_s")      # m/s, suspension stroke velocity (Eq. 2, differentiated)
    + _numbered("z_s")      # m, suspension stroke (Eq. 2), > 0 in extension
    + _numbered("z_t")      # m, tire deflection z_r - z_u (Eq. 2), > 0 in compression
    + ("a_z", "a_y", "a_phi", "a_theta",  # CoG vertical, Eq. 8 lateral, roll and pitch accelerations
       "z_cg", "dz_cg", "phi", "dphi", "theta", "dtheta", "beta", "gamma")
    + _numbered("F_y")      # N, tire side forces (states, Eq. 3 and 5)
)
OUTPUT_INDEX = {name: i for i, name in enumerate(OUTPUT_NAMES)}
#: Unit and description of each output.
OUTPUT_INFO = {
    **{f"a_z{i}": ("m/s2", f"body vertical acceleration above the {w} wheel") for i, w in enumerate(WHEEL_NAMES, 1)},
    **{f"v_b{i}": ("m/s", f"body vertical velocity above the {w} wheel, > 0 up; v_b - dz_u = v_s")
       for i, w in enumerate(WHEEL_NAMES, 1)},
    **{f"z_b{i}": ("m", f"body vertical displacement above the {w} wheel, > 0 up; z_b - z_u = z_s")
       for i, w in enumerate(WHEEL_NAMES, 1)},
    **{f"v_s{i}": ("m/s", f"{w} suspension stroke velocity, > 0 extending") for i, w in enumerate(WHEEL_NAMES, 1)},
    **{f"z_s{i}": ("m", f"{w} suspension stroke (Eq. 2), > 0 extended") for i, w in enumerate(WHEEL_NAMES, 1)},
    **{f"z_t{i}": ("m", f"{w} tire deflection z_r - z_u (Eq. 2), > 0 compressed")
       for i, w in enumerate(WHEEL_NAMES, 1)},
    "a_z": ("m/s2", "body vertical acceleration at the CoG"),
    "a_y": ("m/s2", "body lateral acceleration at the CoG, Eq. 8 (y to the left)"),
    "a_phi": ("rad/s2", "body roll acceleration"),
    "a_theta": ("rad/s2", "body pitch acceleration"),
    "z_cg": ("m", "body vertical displacement at the CoG from static equilibrium"),
    "dz_cg": ("m/s", "body vertical velocity at the CoG"),
    "phi": ("rad", "body roll angle, > 0 lifts the left side"),
    "dphi": ("rad/s", "body roll rate"),
    "theta": ("rad", "body pitch angle, > 0 nose down"),
    "dtheta": ("rad/s", "body pitch rate"),
    "beta": ("rad", "vehicle side-slip angle at the CoG"),
    "gamma": ("rad/s", "yaw rate"),
    **{f"F_y{i}": ("N", f"{w} tire side force (Eqs. 3-5), > 0 to the left") for i, w in enumerate(WHEEL_NAMES, 1)},
}
assert tuple(OUTPUT_INFO) == OUTPUT_NAMES
V_S_OUT = slice(OUTPUT_INDEX["v_s1"], OUTPUT_INDEX["v_s4"] + 1)


def corner_geometry(p: PlantParams) -> np.ndarray:
    """(4, 3) map from body (z_cg, phi, theta) to vertical motion at each corner, paper Eq. 2."""
    v = p.vehicle
    return np.array([[1.0, v.T_f / 2, -v.l_f],
                     [1.0, -v.T_f / 2, -v.l_f],
                     [1.0, v.T_r / 2, v.l_r],
                     [1.0, -v.T_r / 2, v.l_r]])


def static_wheel_loads(p: PlantParams) -> np.ndarray:
    """N, (4,) vertical tire loads F_static at the static equilibrium on a flat road
    (model.md §11): each corner's body weight (``corner_body_masses``) and its wheel's."""
    return (np.array(p.vehicle.corner_body_masses) + p.vehicle.M_t) * p.vehicle.g


def contact_road(z_r, z_u, lift):
    """m, the road height a tire that can leave the road acts against (model.md §13): z_r
    while it is loaded, else z_u - lift, where its load F_static + K_t (road - z_u) is zero
    (lift = F_static / K_t, its static deflection): lifted off, it carries no load instead
    of pulling the wheel down."""
    return np.maximum(z_r, np.asarray(z_u) - lift)


def vehicle_equations(x, z_r, F, delta_f, p: PlantParams):
    """Time derivative of the 20 states and the outputs, paper Eqs. 1-5 and 8.

    Parameters
    ----------
    x : array_like, shape (20,)
        States in the order of `State`.
    z_r : array_like, shape (4,)
        Road heights under the wheels [m].
    F : array_like, shape (4,)
        Corner forces on the body besides the springs [N] (see module docstring).
    delta_f : float
        Front-wheel steer angle [rad]; zero in the paper, used to check the stability factor.
    p : PlantParams

    Returns
    -------
    xdot : ndarray, shape (20,)
    y : ndarray, shape (len(OUTPUT_NAMES),)
    """
    v, s, V = p.vehicle, p.suspension, p.V
    x = np.asarray(x, dtype=float)
    z_r = np.asarray(z_r, dtype=float)
    F = np.asarray(F, dtype=float)
    S = State
    geom = corner_geometry(p)
    body = x[[S.z_cg, S.phi, S.theta]]
    dbody = x[[S.dz_cg, S.dphi, S.dtheta]]
    z_u, dz_u, F_y = x[Z_U], x[DZ_U], x[F_Y]
    beta, gamma = x[S.beta], x[S.gamma]

    # Eq. 2: body motion above each wheel, strokes (> 0 in extension) and tire deflections.
    z_b, v_b = geom @ body, geom @ dbody
    z_s, v_s, z_t = z_b - z_u, v_b - dz_u, z_r - z_u

    # Eq. 1, vertical: total suspension force on the body at each corner, and the
    # unsprung masses with the signs corrected (model.md §4): the spring pulls the
    # wheel up when the stroke extends, F reacts on the wheel.
    K = np.array([v.K_f, v.K_f, v.K_r, v.K_r])
    F_susp = -K * z_s + F
    ddz_u = (v.K_t * z_t - F_susp) / v.M_t
    half_track = np.array([v.T_f, -v.T_f, v.T_r, -v.T_r]) / 2
    lever = np.array([-v.l_f, -v.l_f, v.l_r, v.l_r])
    F_y_front, F_y_rear = F_y[0] + F_y[1], F_y[2] + F_y[3]
    ddz_cg = F_susp.sum() / v.M_b
    ddphi = (half_track @ F_susp
             + v.G_m * F_y_front * (v.h_cg - v.h_rf) + v.G_m * F_y_rear * (v.h_cg - v.h_rr)
             + v.M_b * v.g * v.H_r * x[S.phi]) / v.I_r
    ddtheta = (lever @ F_susp + v.M_b * v.g * v.H_p * x[S.theta]) / v.I_p

    # Eq. 1, lateral and yaw.
    a_y_rc = (F_y_front + F_y_rear) / v.total_mass      # = V (dbeta/dt + gamma)
    dbeta = a_y_rc / V - gamma
    dgamma = (F_y_front * v.l_f - F_y_rear * v.l_r) / v.I_y

    # Eq. 3: slip angle of each tire. Toe change (Table 2 A) and scuff (B) have the
    # opposite sign on the right-hand wheels; they are the "suspension model".
    slip = -beta + np.array([-v.l_f, -v.l_f, v.l_r, v.l_r]) * gamma / V
    slip[:2] += delta_f
    if p.use_suspension_model:
        side = np.array([1.0, -1.0, 1.0, -1.0])
        K_s = np.array([s.K_sf, s.K_sf, s.K_sr, s.K_sr])
        scuff = 2 * np.array([v.h_rf / v.T_f, v.h_rf / v.T_f, v.h_rr / v.T_r, v.h_rr / v.T_r]) / V
        slip += side * (-K_s * z_s + scuff * v_s)
    # Eqs. 4-5: equivalent cornering stiffness (compliance steer, C) and the side-force lag (D).
    K_Cf, K_Cr = s.equivalent_cornering_stiffness()
    T_f, T_r = s.side_force_time_constants(V)
    K_C = np.array([K_Cf, K_Cf, K_Cr, K_Cr])
    T = np.array([T_f, T_f, T_r, T_r])
    dF_y = (K_C * slip - F_y) / T

    xdot = np.concatenate([dz_u, [x[S.dz_cg], x[S.dphi], x[S.dtheta]], ddz_u,
                           [ddz_cg, ddphi, ddtheta, dbeta, dgamma], dF_y])
    a_z = geom @ np.array([ddz_cg, ddphi, ddtheta])
    a_y = a_y_rc - v.H_r * ddphi   # Eq. 8
    y = np.concatenate([a_z, v_b, z_b, v_s, z_s, z_t,
                        [ddz_cg, a_y, ddphi, ddtheta, body[0], dbody[0], body[1], dbody[1],
                         body[2], dbody[2], beta, gamma], F_y])
    return xdot, y


@dataclass(frozen=True)
class LinearModel:
    """A continuous-time state-space model with named states, inputs and outputs."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]

    def rows(self, *names: str) -> list[int]:
        """Output indices by name."""
        return [self.outputs.index(n) for n in names]

    def cols(self, *names: str) -> list[int]:
        """Input indices by name."""
        return [self.inputs.index(n) for n in names]

    def select(self, inputs=None, outputs=None) -> "LinearModel":
        """The sub-model from the named inputs to the named outputs (all if None)."""
        i = self.cols(*inputs) if inputs is not None else list(range(len(self.inputs)))
        o = self.rows(*outputs) if outputs is not None else list(range(len(self.outputs)))
        return LinearModel(self.A, self.B[:, i], self.C[o], self.D[np.ix_(o, i)], self.states,
                           tuple(self.inputs[k] for k in i), tuple(self.outputs[k] for k in o))

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)


def vehicle_model(p: PlantParams) -> LinearModel:
    """The vehicle of `vehicle_equations` as matrices (no damping: it is in the input F).

    The equations are linear, so column j of [A B; C D] is their value at the j-th unit
    vector of (x, u): exact, not a numerical Jacobian.
    """
    n, m = N_STATES, len(INPUT_NAMES)
    cols = []
    for j in range(n + m):
        e = np.zeros(n + m)
        e[j] = 1.0
        xdot, y = vehicle_equations(e[:n], e[n:][Z_R_IN], e[n:][F_IN], e[n + DELTA_IN], p)
        cols.append(np.concatenate([xdot, y]))
    M = np.array(cols).T
    return LinearModel(M[:n, :n], M[:n, n:], M[n:, :n], M[n:, n:],
                       STATE_NAMES, INPUT_NAMES, OUTPUT_NAMES)


def passive_model(p: PlantParams, damping=None) -> LinearModel:
    """The linear design model: dampers of constant coefficient plus actuator forces.

    F = -diag(damping) v_s + F_act, so the inputs are (z_r1..4, F_1..4 as actuator forces,
    delta_f) and the damping sits in A. ``damping`` defaults to the passive design
    (C_f, C_f, C_r, C_r) of ``p.damper``.
    """
    lin = vehicle_model(p)
    c = np.asarray(p.damper.passive if damping is None else damping, dtype=float)
    vs = lin.rows(*_numbered("v_s"))
    # v_s depends on the state only (D = 0 there), so closing the loop is a static update.
    K = -np.diag(c) @ lin.C[vs]
    B_F = lin.B[:, F_IN]
    D_F = lin.D[:, F_IN]
    return LinearModel(lin.A + B_F @ K, lin.B, lin.C + D_F @ K, lin.D,
                       lin.states, lin.inputs, lin.outputs)


def stability_factor(p: PlantParams) -> float:
    """s^2/m^2, stability factor A from the model's steady-state yaw-rate response to steer.

    gamma / delta_f = V / (L (1 + A V^2)), the bicycle-model definition [18] of the paper;
    here taken from the full linear model, so roll steer counts when the suspension
    model is on.
    """
    lin = passive_model(p).select(inputs=["delta_f"], outputs=["gamma"])
    gain = float((lin.D - lin.C @ np.linalg.solve(lin.A, lin.B))[0, 0])
    return (p.V / (p.vehicle.wheelbase * gain) - 1.0) / p.V ** 2
