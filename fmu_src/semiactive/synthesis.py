"""H-infinity synthesis of the semi-active suspension controller (paper Sec. 3), build time only.

The generalized plant of paper Fig. 12 is assembled from named blocks by
``control.interconnect`` (signals of equal name are connected)::

    w_c, w_a --[mix]--> w_L, w_R                  coordinate / antiphase road components
    w_s --[sigma_v Q_w / (s + e)]--> z_r(front)   road velocity -> (leaky) height, per track
    z_r(front) --[Pade_3(L/V)]--+--> z_r(rear)    front-to-rear delay (Sec. 3.1) ...
    w_e --[sigma_v Q_w We/(s+e)]-+                ... plus its approximation error
    u (kN) --[10 Hz lag]--> f --+
    z_r ------------------------+--> vehicle (passive_model) --> a_z, a_y, dz_cg, z_t, a_z1..4
    z = [W1 a_z, W2 a_y, W3 dz_cg, W4 z_t1..4, W5s/W5a on the force patterns FORCE_MODES u]
    y = a_z1..4 + Wn n1..4

The controller is the central sub-optimal H-infinity controller of SLICOT ``SB10AD``
called directly (model-notes §5), discretised with the bilinear (Tustin) transform and
returned in SI units (measurement m/s^2 -> actuator force N). docs/controller.md gives
the reasons for every number below.
"""
from __future__ import annotations

import hashlib
import inspect
import json
import logging
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import control as ct
import numpy as np
from scipy.linalg import expm, matrix_balance
from scipy.signal import cont2discrete
from slycot import sb10ad
from slycot.exceptions import SlycotError

from . import closed_loop, controller, domain, iso2631, parameters, plant, road, vehicle
from .controller import DiscreteController
from .domain import DEFAULT_SPEED, STEP
from .parameters import PlantParams
from .plant import damper_rate
from .road import N0, class_psd_level
from .vehicle import passive_model

log = logging.getLogger(__name__)

#: Weight gains of paper Sec. 3.4 (K_w2 is the design parameter, see ``DESIGNS``).
K_W1, K_W3, K_W4, K_W5 = 500.0, 500.0, 2000.0, 20.0
#: N per kN: the generalized plant's control inputs are actuator forces in kN (notes §5).
FORCE_UNIT = 1e3
PADE_ORDER = 3            # front-to-rear delay approximation, Sec. 3.1
ROAD_FILTER_HZ = 50.0     # road shaping filter Q_w, omega_d = 2 pi 50 (Sec. 3.2)
ROAD_FILTER_ZETA = 0.706  # its damping xi_d (Sec. 3.2)
ROAD_CLASS = "C"          # ISO 8608 class of the design disturbance (Sec. 2.3)

WHEELS = (1, 2, 3, 4)
#: Road track of each wheel: 1 FL, 3 RL on the left, 2 FR, 4 RR on the right.
TRACKS = {"L": (1, 3), "R": (2, 4)}
MEASURED = tuple(f"a_z{i}" for i in WHEELS)
#: Orthonormal force patterns (rows): heave, pitch (symmetric), roll, warp (antisymmetric).
FORCE_MODES = 0.5 * np.array([[1, 1, 1, 1], [1, 1, -1, -1], [1, -1, 1, -1], [1, -1, -1, 1]])
SYMMETRIC = (True, True, False, False)


@dataclass(frozen=True)
class Design:
    """A named controller design of the paper (Sec. 4.1)."""

    use_suspension_model: bool   # design model with toe/scuff side forces (Table 2 A, B)
    K_w2: float                  # gain of the lateral-acceleration weight W2


DESIGNS = {
    "hinf_susp": Design(use_suspension_model=True, K_w2=4000.0),
    "hinf_nosusp": Design(use_suspension_model=False, K_w2=6000.0),
}


@dataclass(frozen=True)
class WeightShapes:
    """Shapes of the weights (paper Fig. 13, not printed there): corners [Hz] and levels.

    Reasons and the measurements behind each value: docs/controller.md §3.
    """

    w3_hz: float = 1.0            # W3 low-pass corner, just below the heave resonance 1.2 Hz
    w4_hz: float = 12.0           # W4 band-pass centre, wheel hop 11.6-11.9 Hz
    w4_zeta: float = 1.0          # W4 damping: a broad band-pass (-3 dB at 5 and 29 Hz)
    w5_sym_hz: tuple[float, float] = (3.0, 30.0)   # W5 zero, pole on heave/pitch forces
    w5_anti_hz: tuple[float, float] = (0.2, 2.0)   # W5 zero, pole on roll/warp forces
    noise: float = 0.15           # Wn in the body band [m/s^2 per unit noise]
    drift_hz: tuple[float, float] = (0.1, 1.0)     # Wn x10 towards DC: pole, zero
    noise_hf_hz: tuple[float, float] = (40.0, 400.0)  # Wn x10 above the body band: zero, pole
    pade_error_hz: float = 2.0    # corner of the Pade-error weight We (4th-order high-pass)
    pade_error: float = float(np.sqrt(2.0))        # its level: RMS of |e^{-j a} - e^{-j b}|
    antiphase: float = 0.6        # weight of the antiphase road component w_a (w_c: 1)
    zero_hz: float = 0.05         # zeros at s = 0 of W1, W2, W4 moved to -2 pi zero_hz
    road_leak_hz: float = 0.05    # pole of the road integrator moved to -2 pi road_leak_hz


SHAPES = WeightShapes()
#: Synthesis level gamma = GAMMA_MARGIN * gamma_opt (docs/controller.md §4).
GAMMA_MARGIN = 1.2
#: Smallest accepted reciprocal condition number of SB10AD's X and Y Riccati solutions:
#: below it the controller is numerically unreliable (seen near gamma_opt: 1e-12 .. 1e-13,
#: with closed-loop norms several times gamma; accepted ones are 7e-9 .. 1e-2).
RCOND_MIN = 1e-10
#: Relative excess of the final closed loop's H-infinity norm over gamma that is accepted:
#: the a-posteriori check that the controller really achieves its level.
NORM_TOL = 1e-2
#: Relative tolerance of the gamma bisection.
GAMMA_TOL = 1e-3
#: Doublings of gamma tried above the open-loop level before giving up.
MAX_DOUBLINGS = 10
#: Realisable at the step dt: every controller pole stable with |s| dt <= MAX_POLE_DT, so
#: the bilinear map stays within 1 % of exp(s dt) in modulus (|s| <= 80 Hz at 1 kHz).
MAX_POLE_DT = 0.5


def _w(hz: float) -> float:
    return 2.0 * np.pi * hz


def _band_pass(hz: float, zeta: float, zero_hz: float) -> ct.TransferFunction:
    """Unit-peak second-order band-pass 2 zeta w (s + e) / (s^2 + 2 zeta w s + w^2)."""
    w = _w(hz)
    return ct.tf([2 * zeta * w, 2 * zeta * w * _w(zero_hz)], [1.0, 2 * zeta * w, w * w])


def _high_pass(hz: float, zero_hz: float) -> ct.TransferFunction:
    """Butterworth high-pass (s + e)^2 / (s^2 + sqrt(2) w s + w^2), double zero at -e."""
    w, e = _w(hz), _w(zero_hz)
    return ct.tf([1.0, 2 * e, e * e], [1.0, np.sqrt(2.0) * w, w * w])


def _lead(zero_hz: float, pole_hz: float) -> ct.TransferFunction:
    """(1 + s/wz) / (1 + s/wp): unit DC gain, rising (wz < wp) or falling by wp/wz."""
    return ct.tf([1.0 / _w(zero_hz), 1.0], [1.0 / _w(pole_hz), 1.0])


def _iso(name: str, zero_hz: float) -> ct.TransferFunction:
    """ISO 2631-1 weighting with its band-limiting high-pass zeros moved from 0 to -e."""
    return (ct.tf(*iso2631.weighting(name, band_limited=False))
            * _high_pass(iso2631.WEIGHTINGS[name].f1, zero_hz))


def _reachable(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Indices of the states structurally reachable from the inputs (graph of A, B).

    The states left out span an uncontrollable subspace along coordinate axes; with zero
    initial state they stay zero, so dropping them leaves the input-output map exact.
    """
    reached = np.any(B != 0.0, axis=1)
    while True:
        grown = reached | np.any(A[:, reached] != 0.0, axis=1)
        if np.array_equal(grown, reached):
            return np.flatnonzero(reached)
        reached = grown


def road_velocity_level(V: float) -> float:
    """m/s per sqrt(Hz): square root of the one-sided road-velocity PSD of the design road.

    Gd(n) = Gd(n0) (n/n0)^-2 (ISO 8608) gives the flat PSD (2 pi n0)^2 Gd(n0) V in time.
    """
    return 2.0 * np.pi * N0 * np.sqrt(class_psd_level(ROAD_CLASS) * V)


def weights(K_w2: float, shapes: WeightShapes = SHAPES) -> dict[str, ct.TransferFunction]:
    """The frequency weights of the generalized plant (paper Eq. 10, Fig. 13).

    Parameters
    ----------
    K_w2 : float
        Gain of the lateral-acceleration weight W2.
    shapes : WeightShapes

    Returns
    -------
    dict of control.TransferFunction
        ``W1`` on a_z [m/s^2], ``W2`` on a_y [m/s^2], ``W3`` on dz_cg [m/s], ``W4`` on each
        tire deflection [m], ``W5s`` / ``W5a`` on the symmetric / antisymmetric force
        patterns [kN], ``Wn`` sensor noise [m/s^2 per unit], ``We`` Pade error [-],
        ``Qw`` road shaping filter [-].
    """
    wd = _w(ROAD_FILTER_HZ)
    (drift_pole, drift_zero), (hf_zero, hf_pole) = shapes.drift_hz, shapes.noise_hf_hz
    return {
        "W1": K_W1 * _iso("Wk", shapes.zero_hz),
        "W2": K_w2 * _iso("Wd", shapes.zero_hz),
        "W3": K_W3 * ct.tf([_w(shapes.w3_hz)], [1.0, _w(shapes.w3_hz)]),
        "W4": K_W4 * _band_pass(shapes.w4_hz, shapes.w4_zeta, shapes.zero_hz),
        "W5s": K_W5 * _lead(*shapes.w5_sym_hz),
        "W5a": K_W5 * _lead(*shapes.w5_anti_hz),
        "Wn": shapes.noise * _lead(hf_zero, hf_pole) * (drift_zero / drift_pole)
              * _lead(drift_zero, drift_pole),
        "We": shapes.pade_error * _high_pass(shapes.pade_error_hz, 0.0) ** 2,
        "Qw": ct.tf([wd * wd], [1.0, 2 * ROAD_FILTER_ZETA * wd, wd * wd]),
    }


@dataclass(frozen=True)
class GeneralizedPlant:
    """State-space generalized plant: inputs [w; u], outputs [z; y]."""

    sys: ct.StateSpace
    n_w: int   # disturbances (road components, Pade errors, sensor noise)
    n_u: int   # control inputs (actuator forces, kN)
    n_z: int   # controlled outputs
    n_y: int   # measurements (body vertical accelerations, m/s^2)


def generalized_plant(p: PlantParams, K_w2: float, shapes: WeightShapes = SHAPES,
                      force_lag: bool = True) -> GeneralizedPlant:
    """The generalized plant of paper Fig. 12 for the design model of ``p``.

    Parameters
    ----------
    p : PlantParams
        Design-model parameters; ``p.use_suspension_model`` selects the variant.
    K_w2 : float
        Gain of W2.
    shapes : WeightShapes
    force_lag : bool
        The damper's lag u -> f in the plant; False (an ablation, D22 != 0): f = u.

    Returns
    -------
    GeneralizedPlant
        Inputs (w_c, w_a, w_eL, w_eR, n1..4, u1..4), outputs (11 weighted, y1..4).
    """
    W = weights(K_w2, shapes)
    z_r = [f"z_r{i}" for i in WHEELS]
    u = [f"u{i}" for i in WHEELS]
    f = [f"f{i}" for i in WHEELS]
    z_t = [f"z_t{i}" for i in WHEELS]
    lin = passive_model(p).select(inputs=z_r + [f"F_{i}" for i in WHEELS],
                                  outputs=["a_z", "a_y", "dz_cg"] + z_t + list(MEASURED))
    force_unit = np.r_[np.ones(4), np.full(4, FORCE_UNIT)]
    # Without the suspension model the lateral states (beta, gamma, F_y) are never
    # excited; left in, they make SB10AD's X Riccati solution badly conditioned
    # (reciprocal condition 7e-9 at every gamma), so only reachable states are kept.
    keep = _reachable(lin.A, lin.B)
    blocks = [ct.ss(lin.A[np.ix_(keep, keep)], lin.B[keep] * force_unit, lin.C[:, keep],
                    lin.D * force_unit, inputs=z_r + f, outputs=list(lin.outputs),
                    name="vehicle")]
    # The damper's 10 Hz lag (Sec. 4.1) as a force lag u -> f: the controller knows the
    # actuator cannot follow fast commands, and a_z has no feedthrough from u (D22 = 0).
    lag = ct.tf([damper_rate(p)], [1.0, damper_rate(p)]) if force_lag else ct.tf([1.0], [1.0])
    blocks += [ct.ss(lag, inputs=ui, outputs=fi, name=f"lag_{fi}") for ui, fi in zip(u, f)]

    track = road_velocity_level(p.V) * W["Qw"] * ct.tf([1.0], [1.0, _w(shapes.road_leak_hz)])
    pade = ct.tf(*ct.pade(p.vehicle.wheelbase / p.V, PADE_ORDER))
    c, a = 1.0 / np.sqrt(2.0), shapes.antiphase / np.sqrt(2.0)
    blocks.append(ct.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), [[c, a], [c, -a]],
                        inputs=["w_c", "w_a"], outputs=["w_L", "w_R"], name="road_phase"))
    for side, (front, rear) in TRACKS.items():
        blocks += [
            ct.ss(track, inputs=f"w_{side}", outputs=f"z_r{front}", name=f"road_{side}"),
            ct.ss(pade, inputs=f"z_r{front}", outputs=f"p_r{rear}", name=f"delay_{side}"),
            ct.ss(track * W["We"], inputs=f"w_e{side}", outputs=f"d_r{rear}",
                  name=f"pade_error_{side}"),
            ct.summing_junction([f"p_r{rear}", f"d_r{rear}"], f"z_r{rear}", name=f"rear_{side}")]

    modes = [f"m{k}" for k in range(4)]
    blocks += [ct.ss(W["W1"], inputs="a_z", outputs="e_az", name="W1"),
               ct.ss(W["W2"], inputs="a_y", outputs="e_ay", name="W2"),
               ct.ss(W["W3"], inputs="dz_cg", outputs="e_vz", name="W3"),
               ct.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), FORCE_MODES,
                     inputs=u, outputs=modes, name="force_modes")]
    blocks += [ct.ss(W["W5s"] if sym else W["W5a"], inputs=m, outputs=f"e_{m}", name=f"W5_{m}")
               for m, sym in zip(modes, SYMMETRIC)]
    for i in WHEELS:
        blocks += [ct.ss(W["W4"], inputs=f"z_t{i}", outputs=f"e_zt{i}", name=f"W4_{i}"),
                   ct.ss(W["Wn"], inputs=f"n{i}", outputs=f"noise{i}", name=f"Wn_{i}"),
                   ct.summing_junction([f"a_z{i}", f"noise{i}"], f"y{i}", name=f"sensor_{i}")]

    w = ["w_c", "w_a", "w_eL", "w_eR"] + [f"n{i}" for i in WHEELS]
    z = ["e_az", "e_ay", "e_vz"] + [f"e_zt{i}" for i in WHEELS] + [f"e_{m}" for m in modes]
    y = [f"y{i}" for i in WHEELS]
    sys = ct.interconnect(blocks, inplist=w + u, outlist=z + y, check_unused=False)
    # Diagonal similarity (powers of 2, exact) equalising row and column norms of A: the
    # side-force rows are ~1e6 in N; the controller's input-output map is unchanged.
    _, (scale, _) = matrix_balance(sys.A, permute=False, separate=True)
    A = sys.A * scale[None, :] / scale[:, None]
    return GeneralizedPlant(ct.ss(A, sys.B / scale[:, None], sys.C * scale[None, :], sys.D),
                            len(w), len(u), len(z), len(y))


class SynthesisError(RuntimeError):
    """SB10AD found no admissible controller."""


def _sb10ad(P: GeneralizedPlant, gamma: float):
    """SB10AD with ``job=4`` (sub-optimal controller at level gamma); None if none exists.

    A controller counts only if SB10AD succeeds, the reciprocal condition numbers of
    both Riccati solutions exceed ``RCOND_MIN`` and its closed loop is stable.
    """
    s = P.sys
    try:
        out = sb10ad(s.nstates, s.ninputs, s.noutputs, P.n_u, P.n_y, gamma,
                     s.A, s.B, s.C, s.D, job=4)
    except SlycotError:   # a Riccati equation without stabilising solution at this gamma
        return None
    if min(out[9][2:]) < RCOND_MIN or np.linalg.eigvals(out[5]).real.max() >= 0.0:
        return None
    return out


def hinf_controller(P: GeneralizedPlant, gamma_margin: float = GAMMA_MARGIN
                    ) -> tuple[ct.StateSpace, float, float]:
    """Central H-infinity controller of a generalized plant by SLICOT SB10AD.

    gamma_opt is found by bisection on log(gamma) with ``job=4`` calls (SB10AD's own
    ``job=1`` bisection was seen to stop at levels where ``job=4`` then fails). It starts
    from the open-loop level ||P_zw||_inf -- an upper bound of gamma_opt, the plant being
    stable and K = 0 admissible -- doubled while the Riccati solutions are too badly
    conditioned, and stops at a relative width ``GAMMA_TOL``. The controller is the
    central one at ``gamma_margin * gamma_opt``.

    Parameters
    ----------
    P : GeneralizedPlant
    gamma_margin : float
        Ratio of the synthesis level to the estimated optimum, > 1.

    Returns
    -------
    K : control.StateSpace
        Continuous controller y -> u in the plant's units (m/s^2 -> kN).
    gamma : float
        Level of K.
    gamma_opt : float
        Smallest level found admissible.

    Raises
    ------
    SynthesisError
        If no controller is found.
    """
    s = P.sys
    P_zw = ct.ss(s.A, s.B[:, :P.n_w], s.C[:P.n_z], s.D[:P.n_z, :P.n_w])
    lo = 0.0
    hi = 1.01 * float(ct.system_norm(P_zw, "inf", print_warning=False))
    for _ in range(MAX_DOUBLINGS):
        if _sb10ad(P, hi) is not None:
            break
        lo, hi = hi, 2.0 * hi
    else:
        raise SynthesisError(f"SB10AD finds no controller up to gamma = {hi:.6g}")
    while lo == 0.0 or hi / lo > 1.0 + GAMMA_TOL:
        mid = 0.5 * hi if lo == 0.0 else np.sqrt(lo * hi)
        if _sb10ad(P, mid) is None:
            lo = mid
        else:
            hi = mid
    gamma = gamma_margin * hi
    out = _sb10ad(P, gamma)
    if out is None:
        raise SynthesisError(f"SB10AD finds no controller at gamma = {gamma:.6g} "
                             f"= {gamma_margin} * gamma_opt ({hi:.6g})")
    achieved = float(ct.system_norm(ct.ss(*out[5:9]), "inf", print_warning=False))
    if achieved > (1.0 + NORM_TOL) * gamma:
        raise SynthesisError(f"the controller at gamma = {gamma:.6g} gives a closed-loop "
                             f"norm of {achieved:.6g}: Riccati solutions inaccurate")
    return ct.ss(*out[1:5]), gamma, hi


def _design(design: str) -> Design:
    if design not in DESIGNS:
        raise ValueError(f"design={design!r} is unknown; allowed: {', '.join(DESIGNS)}")
    return DESIGNS[design]


def design_params(design: str, V: float = DEFAULT_SPEED, **plant) -> PlantParams:
    """The design model's parameters of a named design at speed V [m/s], ``plant`` (flat names) changed."""
    return PlantParams(V=V, use_suspension_model=_design(design).use_suspension_model).with_values(**plant)


def synthesize(design: str, K_w2: float | None = None, V: float = DEFAULT_SPEED, dt: float = STEP, *,
               shapes: WeightShapes = SHAPES, force_lag: bool = True, plant: dict | None = None
               ) -> DiscreteController:
    """Synthesise a named design and discretise it (bilinear transform) at ``dt``.

    Parameters
    ----------
    design : str
        One of ``DESIGNS``: "hinf_susp" (design model with the suspension model) or
        "hinf_nosusp" (without it).
    K_w2 : float, optional
        Gain of the lateral-acceleration weight; default the design's (4000 / 6000).
    V : float
        Forward speed of the design model [m/s].
    dt : float
        Controller step [s].
    shapes, force_lag, plant
        The design choices as data (defaults: this project's, docs/controller.md §3.9): weight
        shapes, the damper lag in the design plant, design-model parameters by flat name.

    Returns
    -------
    DiscreteController
        In SI units: a_z1..4 [m/s^2] -> F_cmd1..4 [N].

    Raises
    ------
    ValueError
        If ``design`` is unknown.
    SynthesisError
        If SB10AD finds no controller.

    Examples
    --------
    >>> k = synthesize("hinf_susp")                        # doctest: +SKIP
    >>> k.gamma, k.order                                   # doctest: +SKIP
    """
    spec = _design(design)
    K_w2 = spec.K_w2 if K_w2 is None else float(K_w2)
    start = time.perf_counter()
    P = generalized_plant(design_params(design, V, **(plant or {})), K_w2, shapes, force_lag)
    K, gamma, gamma_opt = hinf_controller(P, GAMMA_MARGIN)
    C_c, D_c = FORCE_UNIT * K.C, FORCE_UNIT * K.D
    A, B, C, D, _ = cont2discrete((K.A, K.B, C_c, D_c), dt, method="bilinear")
    s = np.linalg.eigvals(K.A)
    if s.real.max() >= 0.0 or np.abs(s).max() * dt > MAX_POLE_DT:
        log.warning("%s (K_w2 = %g): controller poles not realisable at dt = %g s: "
                    "max Re s = %.3g, max |s| dt = %.3g", design, K_w2, dt, s.real.max(),
                    np.abs(s).max() * dt)
    log.info("%s: K_w2 = %g, gamma = %.4g (gamma_opt = %.4g), order %d, %.2f s", design, K_w2,
             gamma, gamma_opt, K.nstates, time.perf_counter() - start)
    return DiscreteController(A=A, B=B, C=C, D=D, A_c=K.A, B_c=K.B, C_c=C_c, D_c=D_c, dt=dt,
                              design=design, gamma=gamma, gamma_opt=gamma_opt, K_w2=K_w2, V=V,
                              discretisation="tustin")


def lagged_plant(p: PlantParams) -> ct.StateSpace:
    """Continuous linear plant F_cmd [N] -> a_z1..4 [m/s^2] with the damper lag.

    The design model ``passive_model(p)`` whose actuator force follows the command
    through the first-order lag of cut-off ``p.damper.f_cut`` (the semi-active damper's
    coefficient lag, paper Sec. 4.1, taken as a force lag).
    """
    lin = passive_model(p).select(inputs=[f"F_{i}" for i in WHEELS], outputs=list(MEASURED))
    n, w = lin.A.shape[0], damper_rate(p)
    A = np.block([[lin.A, lin.B], [np.zeros((4, n)), -w * np.eye(4)]])
    B = np.vstack([np.zeros((n, 4)), w * np.eye(4)])
    C = np.hstack([lin.C, lin.D])
    return ct.ss(A, B, C, np.zeros((4, 4)))


def closed_loop_poles(controller: DiscreteController, p: PlantParams,
                      continuous: bool = False) -> np.ndarray:
    """Eigenvalues of the controller in feedback with the linear plant and damper lag.

    Parameters
    ----------
    controller : DiscreteController
    p : PlantParams
        Plant variant (``use_suspension_model``) and speed.
    continuous : bool
        False: the discrete loop, plant ZOH-discretised at ``controller.dt`` with the
        command held over the step and the measurement sampled at its end, the coupling
        of ``closed_loop.simulate_monolithic``; z-plane eigenvalues. True: the continuous
        controller with the continuous plant; s-plane eigenvalues.

    Returns
    -------
    ndarray
        Closed-loop eigenvalues (stable: all |z| < 1, or all Re s < 0).
    """
    G = lagged_plant(p)
    if continuous:
        Ak, Bk, Ck, Dk = controller.A_c, controller.B_c, controller.C_c, controller.D_c
        Ap, Bp = G.A, G.B
    else:
        Ak, Bk, Ck, Dk = controller.A, controller.B, controller.C, controller.D
        n = G.nstates
        M = expm(np.block([[G.A, G.B], [np.zeros((4, n + 4))]]) * controller.dt)
        Ap, Bp = M[:n, :n], M[:n, n:]
    Cp = G.C
    return np.linalg.eigvals(np.block([[Ap + Bp @ Dk @ Cp, Bp @ Ck], [Bk @ Cp, Ak]]))


#: The model modules a design depends on besides this one (the design model, the road
#: PSD, the ISO weights, the controller it returns, the loop `closed_loop_poles` mirrors):
#: their source enters `design_inputs`, so a change of the equations redoes the design.
_KEYED_MODULES = (closed_loop, controller, domain, iso2631, parameters, plant, road, vehicle)


def design_inputs(design: str, K_w2: float | None = None, V: float = DEFAULT_SPEED, dt: float = STEP, *,
                  shapes: WeightShapes = SHAPES, force_lag: bool = True, plant: dict | None = None) -> dict:
    """Everything a synthesised design depends on, as JSON data: the one synthesis cache key.

    `cached_design` (build_fmu.py's cache) names its files by the hash of it, and a
    synthesis run of the K_w2 study (``harness.studies.runs.synthesis_spec``) is it, so
    both redo a design exactly when one of these changes: the arguments, the design
    model's parameters, the weight shapes, or ``source``, the SHA-256 of the source text
    of this module and of `_KEYED_MODULES` (the synthesis's constants and the design
    model are code).

    Parameters
    ----------
    design, K_w2, V, dt, shapes, force_lag, plant
        As for :func:`synthesize`.

    Returns
    -------
    dict
        ``design``, ``K_w2`` (the design's own if None), ``V``, ``dt``, ``plant`` (the
        design model's flat parameters), ``shapes``, ``force_lag`` and ``source``.

    Raises
    ------
    ValueError
        If ``design`` is unknown.
    """
    K_w2 = _design(design).K_w2 if K_w2 is None else float(K_w2)
    sources = {m.__name__: inspect.getsource(m) for m in (*_KEYED_MODULES, sys.modules[__name__])}
    source = hashlib.sha256(json.dumps(sources, sort_keys=True).encode()).hexdigest()
    return {"design": design, "K_w2": K_w2, "V": float(V), "dt": float(dt),
            "plant": design_params(design, V, **(plant or {})).flat(), "shapes": asdict(shapes),
            "force_lag": bool(force_lag), "source": source}


def design_key(inputs: dict) -> str:
    """SHA-256 (hex) of `design_inputs` as canonical JSON (sorted keys, no spaces)."""
    return hashlib.sha256(json.dumps(inputs, sort_keys=True, separators=(",", ":"),
                                     allow_nan=False).encode()).hexdigest()


def cached_design(design: str, cache_dir, K_w2: float | None = None, V: float = DEFAULT_SPEED,
                  dt: float = STEP) -> DiscreteController:
    """``synthesize`` through a cache of ``.npz`` files in ``cache_dir``.

    A file is named by the design and the `design_key` of its `design_inputs`.

    Parameters
    ----------
    design, K_w2, V, dt
        As for :func:`synthesize`.
    cache_dir : path-like
        Directory of the cache (created if missing).

    Returns
    -------
    DiscreteController
    """
    inputs = design_inputs(design, K_w2, V, dt)
    K_w2 = inputs["K_w2"]
    cache_dir = Path(cache_dir)
    path = cache_dir / f"{design}-{design_key(inputs)[:20]}.npz"
    if path.exists():
        return DiscreteController.load(path)
    result = synthesize(design, K_w2, V, dt)
    cache_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    result.save(tmp)
    tmp.replace(path)   # atomic: a concurrent reader never sees a partial file
    return result


def plot_weights(path, K_w2: float = DESIGNS["hinf_susp"].K_w2) -> None:
    """Write a PNG of the Bode magnitudes of the weights (docs/figures/fig13_weights.png, the figures study).

    Parameters
    ----------
    path : path-like
        Output file.
    K_w2 : float
        Gain of W2 in the figure.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.geomspace(0.05, 200.0, 600)
    W = weights(K_w2)
    units = {"W1": "a_z [m/s²]", "W2": "a_y [m/s²]", "W3": "dz_cg [m/s]", "W4": "z_t [m]",
             "W5s": "heave/pitch force [kN]", "W5a": "roll/warp force [kN]",
             "Wn": "sensor noise", "We": "Padé error", "Qw": "road filter"}
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    for name, ax in (("W1", ax1), ("W2", ax1), ("W3", ax1), ("W4", ax1), ("W5s", ax1),
                     ("W5a", ax1), ("Wn", ax2), ("We", ax2), ("Qw", ax2)):
        mag = np.abs(W[name](2j * np.pi * f))
        ax.loglog(f, mag, label=f"{name}: {units[name]}")
    ax1.set_title(f"Performance weights (K_w2 = {K_w2:g})")
    ax2.set_title("Disturbance and noise weights")
    for ax in (ax1, ax2):
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("|W(j 2π f)|")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
