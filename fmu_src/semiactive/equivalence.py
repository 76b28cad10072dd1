"""Whether two controllers are the same design, whatever their state basis (build time and tests).

A synthesised controller's state basis is not unique: SB10AD's Riccati solutions and the
bilinear transform run through LAPACK, and another BLAS kernel, thread count or processor
may return the same controller with some states' signs flipped (seen: 1425 of the 6561
entries of ``hinf_susp``'s A) and its last digits rounded otherwise. What a design *is*
does not depend on the basis: its level gamma and its transfer function. So a fresh
synthesis is compared with a shipped one here by those, never entry by entry
(`DiscreteController.same_as` is the bit-for-bit test, for one process's own copies).
"""
from __future__ import annotations

import numpy as np

from .controller import DiscreteController

#: Hz, where the transfer functions are compared: 0.01 Hz (below the road model's leaky
#: integrator, 0.05 Hz) to the Nyquist frequency of the 1 ms step, 300 points per design.
FREQUENCIES_HZ = np.geomspace(0.01, 500.0, 300)
#: Largest relative difference of gamma and gamma_opt for "the same design". Rounding alone
#: gave at most 5.4e-13 against the shipped designs across OpenBLAS kernels and thread
#: counts (docs/testing.md); one bisection step taken the other way moves gamma by at least about
#: GAMMA_TOL / 2 = 5e-4.
GAMMA_RTOL = 1e-9
#: Largest difference of the transfer functions, relative to their peak, for "the same
#: design". Rounding alone gave at most 6.5e-10 for a fresh synthesis (the reduced
#: hinf_nosusp; 5.3e-11 for the full designs) and up to 2.9e-9 for the shipped design in a
#: random orthogonal basis: its peak is at 0.11 Hz, next to nearly repeated poles at
#: 0.05 Hz (the road model's leaky integrators), where rounding of A is amplified. One gain
#: of B 1e-6 larger moves the response by 6e-7 of its peak.
RESPONSE_RTOL = 1e-7
#: Fields that are data, not results of floating-point work: equal exactly.
_EXACT = ("dt", "design", "K_w2", "V", "discretisation", "order")


def frequency_response(c: DiscreteController, f_hz=FREQUENCIES_HZ, continuous: bool = False) -> np.ndarray:
    """The controller's response at ``f_hz`` [Hz], shape (len(f_hz), 4, 4), in N per m/s^2.

    Parameters
    ----------
    c : DiscreteController
    f_hz : array_like
        Frequencies [Hz].
    continuous : bool
        False: (A, B, C, D) on the unit circle, z = exp(2 pi j f dt); True: the continuous
        controller (A_c, B_c, C_c, D_c) at s = 2 pi j f.
    """
    f_hz = np.asarray(f_hz, dtype=float)
    A, B, C, D = (c.A_c, c.B_c, c.C_c, c.D_c) if continuous else (c.A, c.B, c.C, c.D)
    x = 2j * np.pi * f_hz if continuous else np.exp(2j * np.pi * f_hz * c.dt)
    X = np.linalg.solve(x[:, None, None] * np.eye(A.shape[0]) - A, np.broadcast_to(B, (x.size, *B.shape)))
    return C @ X + D


def _peak_relative(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b| over the grid relative to max |b|: the H-infinity norm of the difference
    against the design's own (a response near zero at some frequency is judged against the
    peak, not against itself)."""
    return float(np.abs(a - b).max() / np.abs(b).max())


def differences(a: DiscreteController, b: DiscreteController) -> dict[str, float]:
    """Basis-independent relative differences of ``a`` from ``b``: ``gamma``, ``gamma_opt``,
    ``discrete`` and ``continuous`` (peak-relative transfer functions on `FREQUENCIES_HZ`).
    Both must have the same order."""
    return {"gamma": abs(a.gamma - b.gamma) / abs(b.gamma),
            "gamma_opt": abs(a.gamma_opt - b.gamma_opt) / abs(b.gamma_opt),
            "discrete": _peak_relative(frequency_response(a), frequency_response(b)),
            "continuous": _peak_relative(frequency_response(a, continuous=True),
                                         frequency_response(b, continuous=True))}


def same_design(a: DiscreteController, b: DiscreteController) -> bool:
    """Whether ``a`` and ``b`` are the same design in any state basis: the same step, design,
    K_w2, speed, discretisation and order, gamma and gamma_opt within `GAMMA_RTOL` and both
    transfer functions within `RESPONSE_RTOL` of their peak (`differences`)."""
    if any(getattr(a, name) != getattr(b, name) for name in _EXACT):
        return False
    d = differences(a, b)
    return max(d["gamma"], d["gamma_opt"]) <= GAMMA_RTOL and max(d["discrete"], d["continuous"]) <= RESPONSE_RTOL
