"""Runtime of the semi-active suspension controller (paper Figs. 9 and 15), numpy only.

This module ships inside the controller FMU, so it must not need scipy, control or
slycot: the controller is designed by ``synthesis`` at build time and arrives here as
the matrices of a `DiscreteController`.

Signal convention (wheels 1 FL, 2 FR, 3 RL, 4 RR): the linear controller maps the four
body vertical accelerations a_z [m/s^2] to actuator forces F_cmd [N] on the body, meant
on top of the passive damping, so the desired suspension force on the body is
``-c_passive * v_s + F_cmd``. The linear-bilinear converter turns that into damping
coefficients c_cmd [N s/m] for the semi-active dampers, whose force on the body is
``-c * v_s``.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

#: m/s, stroke velocity below which the converter fades the force command out
#: (docs/controller.md §6: 0.1 m/s, 0.43 x the RMS stroke velocity of the passive car on the
#: class-C road at 16.7 m/s; chosen by the measured claims, it smooths the command).
V_EPS = 0.1
#: m/s, the v_eps the controller FMU takes: below 1e-4 m/s the converter divides by a
#: v_eps^2 that is noise (1e-300 underflows to 0); above 10 m/s it never acts.
V_EPS_RANGE = (1e-4, 10.0)
#: Fields of `DiscreteController` stored as arrays, in file order.
_MATRICES = ("A", "B", "C", "D", "A_c", "B_c", "C_c", "D_c")


@dataclass(frozen=True, eq=False)
class DiscreteController:
    """A linear discrete-time controller x+ = A x + B y, u = C x + D y, in SI units.

    Parameters
    ----------
    A, B, C, D : ndarray
        Discrete-time matrices at step `dt`; y = a_z1..4 [m/s^2], u = F_cmd1..4 [N].
    A_c, B_c, C_c, D_c : ndarray
        The continuous-time controller the discrete one was obtained from (same units),
        kept for the continuous-time stability proof.
    dt : float
        Sample step [s].
    design : str
        Design name (``synthesis.DESIGNS``).
    gamma : float
        H-infinity level the controller was synthesised at.
    gamma_opt : float
        Estimated optimal level of the generalized plant.
    K_w2 : float
        Gain of the lateral-acceleration weight.
    V : float
        Forward speed of the design model [m/s].
    discretisation : str
        How (A, B, C, D) were obtained from the continuous controller.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    A_c: np.ndarray
    B_c: np.ndarray
    C_c: np.ndarray
    D_c: np.ndarray
    dt: float
    design: str
    gamma: float
    gamma_opt: float
    K_w2: float
    V: float
    discretisation: str = "tustin"

    def __post_init__(self):
        # Canonical types (float arrays, Python float and str), so that a loaded
        # controller equals the saved one in value and type.
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in _MATRICES:
                value = np.array(value, dtype=float)
            else:
                value = str(value) if f.type == "str" else float(value)
            object.__setattr__(self, f.name, value)

    @property
    def order(self) -> int:
        """Number of controller states."""
        return self.A.shape[0]

    def save(self, path) -> None:
        """Write the controller to ``path`` (numpy ``.npz``, no pickled objects)."""
        data = {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}
        with open(Path(path), "wb") as fh:
            np.savez(fh, **data)

    def same_as(self, other: "DiscreteController") -> bool:
        """Every field equal, the matrices element for element (bit for bit)."""
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name)) if f.name in _MATRICES
                   else getattr(self, f.name) == getattr(other, f.name) for f in fields(self))

    @classmethod
    def load(cls, path) -> "DiscreteController":
        """Read a controller written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as data:
            values = {}
            for f in fields(cls):
                a = data[f.name]
                values[f.name] = a.copy() if f.name in _MATRICES else a.item()
        return cls(**values)


def linear_bilinear(F_cmd, v_s, c_passive, c_min: float, c_max: float, v_eps: float) -> np.ndarray:
    """Damping coefficients that realise passive damping plus a commanded force (Fig. 9).

    The desired force on the body is ``-c_passive * v_s + F_cmd``; a damper of
    coefficient c gives ``-c * v_s``, so ``c = c_passive - F_cmd / v_s``, clamped to
    [c_min, c_max]: the damper can only dissipate, and when the command asks for
    energy the nearest dissipative coefficient is used.

    Near zero stroke velocity the division is regularised:
    ``c = c_passive - F_cmd * v_s / max(v_s**2, v_eps**2)``. For |v_s| >= v_eps this is
    exact; below it the correction fades linearly to zero, so at v_s = 0 the
    coefficient is c_passive and c_cmd is continuous in v_s (no chattering between
    c_min and c_max around zero stroke velocity, where no force can be made anyway).

    Parameters
    ----------
    F_cmd : array_like, shape (4,)
        Commanded actuator force on the body [N].
    v_s : array_like, shape (4,)
        Suspension stroke velocity [m/s], > 0 in extension.
    c_passive : array_like, shape (4,)
        Passive damping the force is added to [N s/m].
    c_min, c_max : float
        Range of the damper [N s/m], 0 <= c_min <= c_max.
    v_eps : float
        Stroke velocity below which the division is regularised [m/s], > 0.

    Returns
    -------
    ndarray, shape (4,)
        Coefficient commands c_cmd [N s/m], within [c_min, c_max].
    """
    return np.array(_converter(list(map(float, F_cmd)), list(map(float, v_s)),
                               list(map(float, c_passive)), float(c_min), float(c_max), float(v_eps)))


def _converter(F_cmd: list, v_s: list, c_passive: list, c_min: float, c_max: float,
               v_eps: float) -> list:
    """`linear_bilinear` on sequences of floats, returning a list: the runtime's step path
    (four numbers are faster in plain Python than through numpy's per-call dispatch).
    Same operations in the same order as the formula, so the same doubles."""
    v_eps2 = v_eps * v_eps
    c_cmd = []
    for F, v, c in zip(F_cmd, v_s, c_passive):
        vv = v * v
        c -= F * v / (vv if vv > v_eps2 else v_eps2)
        c_cmd.append(c_min if c < c_min else c_max if c > c_max else c)
    return c_cmd


class PassiveController:
    """Constant passive damping: the "non control" reference of paper Sec. 4.

    Parameters
    ----------
    c_passive : array_like, shape (4,)
        Damping coefficients [N s/m] (C_f, C_f, C_r, C_r).
    """

    def __init__(self, c_passive):
        self._c = [float(c) for c in c_passive]
        self._F = [0.0] * 4

    def output(self) -> tuple[list, list]:
        """(c_cmd [N s/m], F_cmd [N]) for the current measurement."""
        return self._c, self._F

    def step(self, a_z, v_s) -> tuple[list, list]:
        """The command for the next measurement: always the passive coefficients."""
        return self._c, self._F

    def state(self) -> dict[str, np.ndarray]:
        """The commands (copies); constant, but saved like `HinfRuntime.state`."""
        return {"c": np.array(self._c, dtype=float), "F": np.array(self._F, dtype=float)}

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Back to a `state()` of a controller with the same parameters."""
        self._c, self._F = state["c"].tolist(), state["F"].tolist()


class HinfRuntime:
    """The H-infinity controller with its linear-bilinear converter, stepped at ``dt``.

    ``step(a_z, v_s)`` at instant k: F_k = C x_k + D a_z,k (force command [N]),
    x_k+1 = A x_k + B a_z,k, c_k = linear_bilinear(F_k, v_s,k, ...). Before the first
    step the controller is at rest (x = 0, F = 0, c = c_passive).

    Parameters
    ----------
    controller : DiscreteController
    c_passive : array_like, shape (4,)
        Passive damping of the design model [N s/m].
    c_min, c_max : float
        Damper range [N s/m].
    v_eps : float
        Regularisation velocity of the converter [m/s].
    """

    def __init__(self, controller: DiscreteController, c_passive, c_min: float, c_max: float,
                 v_eps: float):
        self.controller = controller
        n = controller.order
        # One product per step: [x_k+1, F_k] = [[A, B], [C, D]] @ [x_k, a_z,k], into a
        # second vector of the same layout; the two swap roles every step.
        self._M = np.ascontiguousarray(np.block([[controller.A, controller.B],
                                                 [controller.C, controller.D]]))
        self._w = np.zeros(n + 4)             # [x, a_z]
        self._r = np.zeros(n + 4)             # [x_next, F]
        self._n = n
        self._c_passive = [float(c) for c in c_passive]
        self._c_min, self._c_max, self._v_eps = float(c_min), float(c_max), float(v_eps)
        self.reset()

    @property
    def x(self) -> np.ndarray:
        """The controller state (a view)."""
        return self._w[:self._n]

    def reset(self) -> None:
        """Back to rest: zero state, zero force, passive damping."""
        self._w[:] = 0.0
        self._F = [0.0] * 4
        self._c = list(self._c_passive)

    def state(self) -> dict[str, np.ndarray]:
        """Everything the next step depends on, as copies: the work vector [x, a_z] and
        the last command (c_cmd, F_cmd)."""
        return {"w": self._w.copy(), "c": np.array(self._c, dtype=float),
                "F": np.array(self._F, dtype=float)}

    def restore(self, state: dict[str, np.ndarray]) -> None:
        """Back to a `state()` of a runtime of the same design and parameters, bit for bit."""
        self._w[:] = state["w"]
        self._c, self._F = state["c"].tolist(), state["F"].tolist()

    def output(self) -> tuple[list, list]:
        """(c_cmd [N s/m], F_cmd [N]) of the last step (the rest values before the first)."""
        return self._c, self._F

    def step(self, a_z, v_s) -> tuple[list, list]:
        """Take the measurement of the current instant and return its command.

        Parameters
        ----------
        a_z : sequence of 4 float
            Body vertical accelerations above the wheels [m/s^2].
        v_s : sequence of 4 float
            Stroke velocities [m/s].

        Returns
        -------
        c_cmd : list of 4 float
            Damping coefficient commands [N s/m] (`linear_bilinear`).
        F_cmd : list of 4 float
            The linear controller's force command [N].
        """
        n, w, r = self._n, self._w, self._r
        w[n:] = a_z
        np.dot(self._M, w, out=r)
        self._F = r[n:].tolist()
        self._w, self._r = r, w               # r[:n] is the state now; r[n:] gets a_z next
        self._c = _converter(self._F, v_s, self._c_passive, self._c_min, self._c_max,
                             self._v_eps)
        return self._c, self._F
