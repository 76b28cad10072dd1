"""The simple semi-active laws practitioners compare with: skyhook and SH-ADD (numpy only).

Shipped in HinfController.fmu as further ``design`` values (``domain.LAW_DESIGNS``),
with the same measurements as the H-infinity designs -- body vertical acceleration a_z
above each corner and stroke velocity v_s -- the same damping range [c_min, c_max] and
the plant's 10 Hz damper lag (docs/controller.md, "Simple semi-active laws").

Sign conventions (vehicle.py): v_b > 0 is the body moving up, v_s = v_b - dz_u > 0 the
suspension extending, and a damper of coefficient c pushes the body with ``-c * v_s``.
So the damper force opposes the body's velocity when v_b * v_s > 0 and its acceleration
when a_b * v_s > 0: only then can a semi-active damper give the force an ideal skyhook
(``-c_sky * v_b``) or acceleration-driven damper asks for.

The body velocity above each corner is not measured: `BodyVelocityEstimator` integrates
a_z with a leak (an ECU's accelerometer integration), 1 / (s + 2 pi f_est).
"""
from __future__ import annotations

import math

import numpy as np

from . import designs
from .parameters import PlantParams

#: Hz, corner of the body-velocity estimator's leak 1 / (s + 2 pi f): below it the
#: integral is high-passed (an accelerometer's drift and offset do not integrate up).
#: 0.2 Hz: at the body resonance (1.2 Hz) the estimate is 1.4 % low and leads 9.5 deg;
#: at 1-2 Hz within 2 % and 11.5 deg (docs/controller.md, "Simple semi-active laws").
ESTIMATOR_HZ = 0.2
#: The skyhook tuning parameter: c_sky per corner as this multiple of the corner's
#: critical body damping (`skyhook_damping`). 0.8: the optimum of the `baselines` study
#: (harness/studies/baselines.py; 10 roads, flat between 0.8 and 1.0, docs/results.md,
#: "Simple semi-active laws").
ZETA_SKY = 0.8
ZETA_SKY_RANGE = (0.0, 20.0)
#: Hz, the SH-ADD crossover frequency: skyhook below it, ADD above (`ShAdd`). 1.0 Hz: the
#: study's optimum (flat from 1.0 to 1.4 Hz, about the body frequency 1.2 Hz); the a-priori
#: rule `crossover_hz`, 3.9 Hz, is 6.6 % worse on the study's criterion.
F_CROSS = 1.0
F_CROSS_RANGE = (0.01, 500.0)
#: The vehicle the laws are calibrated on: the nominal one, on which the H-infinity
#: designs are synthesised too.
NOMINAL = PlantParams()


def _corner_springs(p: PlantParams) -> np.ndarray:
    v = p.vehicle
    return np.array([v.K_f, v.K_f, v.K_r, v.K_r])


def skyhook_damping(zeta_sky: float, p: PlantParams = NOMINAL) -> list[float]:
    """N s/m, the skyhook coefficient of each corner: zeta_sky x 2 sqrt(K_i m_i), the
    critical damping of the corner's body mass m_i on its spring K_i (quarter car), of
    the `NOMINAL` vehicle by default."""
    return [float(zeta_sky * 2.0 * math.sqrt(k * m)) for k, m in zip(_corner_springs(p), p.vehicle.corner_body_masses)]


def corner_frequencies(p: PlantParams = NOMINAL) -> tuple[np.ndarray, np.ndarray]:
    """Hz, (body, wheel hop) undamped frequencies of each corner's quarter car: the body
    mass on the spring in series with the tire, the wheel between spring and tire."""
    K, K_t, M_t = _corner_springs(p), p.vehicle.K_t, p.vehicle.M_t
    body = np.sqrt(K * K_t / (K + K_t) / np.array(p.vehicle.corner_body_masses)) / (2 * np.pi)
    wheel = np.sqrt((K + K_t) / M_t) / (2 * np.pi)
    return body, wheel


def crossover_hz(p: PlantParams = NOMINAL) -> float:
    """Hz, the SH-ADD tuning rule: the geometric mean of the body and wheel-hop
    frequencies (`corner_frequencies`, averaged over the corners), the middle of the
    band between the two resonances on a log scale."""
    body, wheel = corner_frequencies(p)
    return float(np.mean(np.sqrt(body * wheel)))


class BodyVelocityEstimator:
    """Body vertical velocity above each corner from its acceleration: v = a / (s + w),
    w = 2 pi f_hp, discretised by Tustin (trapezoidal integration with a leak).

    v_k = p v_k-1 + g (a_k + a_k-1), p = (1 - w dt/2) / (1 + w dt/2), g = dt/2 / (1 + w dt/2);
    at rest v = 0 and a = 0 (the car starts at its static equilibrium).
    """

    def __init__(self, f_hp: float, dt: float):
        w = 2.0 * math.pi * f_hp
        k = 1.0 + w * dt / 2.0
        self._p, self._g = (1.0 - w * dt / 2.0) / k, dt / 2.0 / k
        self.v, self.a = [0.0] * 4, [0.0] * 4

    def step(self, a_z) -> list:
        """The estimate after the acceleration a_z (4 floats) of the current instant."""
        p, g = self._p, self._g
        a_z = [float(a) for a in a_z]
        self.v = [p * v + g * (a + a0) for v, a, a0 in zip(self.v, a_z, self.a)]
        self.a = a_z
        return self.v


class LawRuntime:
    """A semi-active law stepped at ``dt``, with the interface of `HinfRuntime`.

    ``step(a_z, v_s)`` at instant k: the estimator takes a_z,k; the law gives c_k in
    [c_min, c_max] from (v_b,k, a_z,k, v_s,k); F_cmd,k = c_k v_s,k, the damper force the
    law asks for (> 0 resisting extension, as the plant's F_d before the lag). Before
    the first step the command is the passive damping (the plant's rest value).
    """

    def __init__(self, c_passive, c_min: float, c_max: float, dt: float, f_est: float = ESTIMATOR_HZ):
        self._c_passive = [float(c) for c in c_passive]
        self._c_min, self._c_max = float(c_min), float(c_max)
        self.estimator = BodyVelocityEstimator(f_est, dt)
        self.reset()

    def reset(self) -> None:
        """Back to rest: zero estimate, passive damping, zero force."""
        self.estimator.v, self.estimator.a = [0.0] * 4, [0.0] * 4
        self._c, self._F = list(self._c_passive), [0.0] * 4

    def output(self) -> tuple[list, list]:
        """(c_cmd [N s/m], F_cmd [N]) of the last step (the rest values before the first)."""
        return self._c, self._F

    def state(self) -> dict[str, np.ndarray]:
        """Everything the next step depends on, as copies."""
        e = self.estimator
        return {"v": np.array(e.v, dtype=float), "a": np.array(e.a, dtype=float),
                "c": np.array(self._c, dtype=float), "F": np.array(self._F, dtype=float)}

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Back to a `state()` of a runtime of the same law and parameters, bit for bit."""
        self.estimator.v, self.estimator.a = state["v"].tolist(), state["a"].tolist()
        self._c, self._F = state["c"].tolist(), state["F"].tolist()

    def step(self, a_z, v_s) -> tuple[list, list]:
        """Take the measurement (a_z [m/s^2], v_s [m/s], 4 floats each) of the current
        instant and return its command (c_cmd [N s/m], F_cmd [N])."""
        v_b = self.estimator.step(a_z)
        v_s = [float(v) for v in v_s]
        self._c = self.law(v_b, self.estimator.a, v_s)
        self._F = [c * v for c, v in zip(self._c, v_s)]
        return self._c, self._F

    def law(self, v_b: list, a_b: list, v_s: list) -> list:
        """c_cmd [N s/m] from body velocity v_b [m/s], body acceleration a_b [m/s^2] and
        stroke velocity v_s [m/s] (sequences of floats, one per corner)."""
        raise NotImplementedError


class Skyhook(LawRuntime):
    """Semi-active skyhook, clipped-continuous form: the damper force of an ideal damper
    to the sky, -c_sky v_b, where the damper can give it, the least force where not:

        c = clip(c_sky v_b / v_s, c_min, c_max)   if v_b v_s > 0,   else c_min.
    """

    def __init__(self, c_passive, c_min: float, c_max: float, dt: float, c_sky, **kw):
        super().__init__(c_passive, c_min, c_max, dt, **kw)
        self.c_sky = [float(c) for c in c_sky]

    def law(self, v_b, a_b, v_s):
        lo, hi, out = self._c_min, self._c_max, []
        for c_sky, vb, vs in zip(self.c_sky, v_b, v_s):
            if vb * vs > 0.0:          # then vs != 0
                c = c_sky * vb / vs
                out.append(lo if c < lo else hi if c > hi else c)
            else:
                out.append(lo)
        return out


class ShAdd(LawRuntime):
    """Mixed skyhook - acceleration-driven damper (Savaresi & Spelta 2007), on/off:

        c = c_max  if a_b^2 <= alpha^2 v_b^2 and v_b v_s > 0   (skyhook, below f_cross)
                   or a_b^2 >  alpha^2 v_b^2 and a_b v_s > 0   (ADD, above f_cross),
            c_min  otherwise,

    alpha = 2 pi f_cross [rad/s]: for a sinusoid of frequency f, |a_b| = 2 pi f |v_b|, so
    the skyhook branch acts below f_cross and the ADD branch above.
    """

    def __init__(self, c_passive, c_min: float, c_max: float, dt: float, f_cross: float, **kw):
        super().__init__(c_passive, c_min, c_max, dt, **kw)
        self.alpha2 = (2.0 * math.pi * float(f_cross)) ** 2

    def law(self, v_b, a_b, v_s):
        lo, hi, alpha2, out = self._c_min, self._c_max, self.alpha2, []
        for vb, ab, vs in zip(v_b, a_b, v_s):
            on = vb * vs > 0.0 if ab * ab <= alpha2 * vb * vb else ab * vs > 0.0
            out.append(hi if on else lo)
        return out


#: The law parameters of HinfController: name -> (default, (min, max), unit, description).
PARAMETERS = {
    "zeta_sky": (ZETA_SKY, ZETA_SKY_RANGE, "",
                 "skyhook: c_sky per corner as a multiple of its critical body damping 2 sqrt(K m), "
                 "a dimensionless factor"),
    "f_cross": (F_CROSS, F_CROSS_RANGE, "Hz", "sh_add: crossover frequency, skyhook below, ADD above"),
}


def skyhook(c_passive, c_min: float, c_max: float, dt: float, zeta_sky: float = ZETA_SKY) -> Skyhook:
    """The skyhook law's runtime, c_sky per corner ``zeta_sky`` times its critical damping."""
    return Skyhook(c_passive, c_min, c_max, dt, skyhook_damping(zeta_sky))


def sh_add(c_passive, c_min: float, c_max: float, dt: float, f_cross: float = F_CROSS) -> ShAdd:
    """The SH-ADD law's runtime, crossover at ``f_cross`` Hz."""
    return ShAdd(c_passive, c_min, c_max, dt, f_cross)


def law_runtime(design: str, c_passive, c_min: float, c_max: float, dt: float, **parameters) -> LawRuntime:
    """The runtime of a law design (``domain.LAW_DESIGNS``), built by the function of this
    module its catalogue entry names (`semiactive.designs.Design.law`) with its own tuning
    parameters among ``parameters`` (`PARAMETERS`; those not given at their defaults)."""
    entry = designs.BY_NAME.get(design)
    if entry is None or entry.kind != "law":
        raise ValueError(f"design {design!r} is not a law: {' or '.join(designs.names('law'))}")
    unknown = set(parameters) - set(PARAMETERS)
    if unknown:
        raise TypeError(f"law_runtime: no law parameter {', '.join(sorted(unknown))}; allowed: {', '.join(PARAMETERS)}")
    build = globals()[entry.law]
    return build(c_passive, c_min, c_max, dt, **{k: parameters[k] for k in entry.parameters if k in parameters})
