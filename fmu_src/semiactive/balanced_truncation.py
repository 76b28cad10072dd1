"""Balanced truncation of the H-infinity controllers, build time only (slycot).

The synthesised controllers have 81 (``hinf_susp``) and 75 (``hinf_nosusp``) states; their
Hankel singular values fall by six decades within the first 50 (docs/controller.md,
"Reduced designs").
A reduced design is the square-root balanced truncation (SLICOT ``AB09MD``) of the
*continuous* controller (A_c, B_c, C_c, D_c) to order r, then discretised at the full
design's step by the same bilinear (Tustin) transform as the synthesis, so it keeps the
continuous matrices and its continuous-time stability proof like any DiscreteController.
Unstable modes, if a controller had any, are kept exactly: AB09MD splits off the part with
Re s >= `ALPHA` and reduces the stable part only (the synthesised controllers have none).

The orders shipped (`REDUCED`) are data, chosen by the study ``reduction``
(harness/studies/reduction.py): the smallest order from which the closed-loop comfort
metrics on 20 road realisations per phase and sample are within 1 % of the full design's,
95 % CI included.
"""
from __future__ import annotations

import hashlib
import inspect
import json
import sys
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.signal import cont2discrete
from slycot import ab09md

from .controller import DiscreteController
from .domain import STEP

#: Stability boundary of the split into kept (Re s >= ALPHA) and reduced modes [1/s].
ALPHA = 0.0


@dataclass(frozen=True)
class Reduced:
    """A shipped reduced design: balanced truncation of ``full`` to ``order`` states."""

    full: str      # name of the full design (semiactive.synthesis.DESIGNS)
    order: int     # states kept


#: The reduced designs HinfController ships (domain.MATRIX_DESIGNS), by name. Each order is
#: the smallest from which every order tried has a stable loop and keeps the 95 % CIs of
#: the mean per-realisation ratio reduced / full, of Wk a_z on the coordinate road and of
#: Wd a_y on the antiphase road, seeds 1..20 with random and with fixed line amplitudes,
#: within 1 +- 1 % (study ``reduction``; docs/controller.md, "Reduced designs").
REDUCED = {
    "hinf_susp_reduced": Reduced("hinf_susp", 14),
    "hinf_nosusp_reduced": Reduced("hinf_nosusp", 13),
}


class ReductionError(ValueError):
    """A reduction that is not allowed or whose result fails its checks."""


def _split(c: DiscreteController, order: int):
    """AB09MD on the continuous controller: (A_r, B_r, C_r, kept unstable modes, HSV)."""
    n = c.order
    with warnings.catch_warnings():
        # AB09MD warns when r exceeds the minimal order of the stable part and lowers r:
        # reported to the caller by the returned shape, not a problem.
        warnings.simplefilter("ignore")
        nr, A, B, C, ns, hsv = ab09md("C", "B", "N", n, 4, 4, c.A_c, c.B_c, c.C_c,
                                      alpha=ALPHA, nr=order, tol=0.0)
    return A[:nr, :nr], B[:nr], C[:, :nr], n - ns, np.array(hsv[:ns])


def hankel_singular_values(c: DiscreteController) -> np.ndarray:
    """Hankel singular values of the stable part of the continuous controller, descending
    (in the controller's units, N per m/s^2); Tustin keeps them, so they are the discrete
    controller's too."""
    return _split(c, c.order)[4]


def reduce(c: DiscreteController, order: int, name: str | None = None) -> DiscreteController:
    """Balanced truncation of ``c`` to ``order`` states, discretised like ``c`` (Tustin).

    Parameters
    ----------
    c : DiscreteController
        The full design (``discretisation == "tustin"``).
    order : int
        States to keep, at least the number of unstable modes of ``c`` (kept as they are).
    name : str, optional
        ``design`` of the result (default ``c.design``); its other fields are ``c``'s.

    Returns
    -------
    DiscreteController
        Exactly ``order`` states; D_c is ``c``'s (truncation keeps the feedthrough).

    Raises
    ------
    ReductionError
        If ``order`` is outside 1 .. c.order, below the unstable modes, above the
        minimal order of ``c`` (AB09MD would return fewer states), or ``c`` is not Tustin.
    """
    if c.discretisation != "tustin":
        raise ReductionError(f"discretisation = {c.discretisation!r}: only 'tustin' controllers are reduced")
    if not 1 <= order <= c.order:
        raise ReductionError(f"order = {order} is not allowed: 1 .. {c.order} (the full order)")
    A, B, C, unstable, _ = _split(c, order)
    if order < unstable:
        raise ReductionError(f"order = {order} is below the {unstable} unstable modes, which are kept")
    if A.shape[0] != order:
        raise ReductionError(f"order = {order} exceeds the minimal order {A.shape[0]} of {c.design}")
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, c.D_c), c.dt, method="bilinear")
    return DiscreteController(A=Ad, B=Bd, C=Cd, D=Dd, A_c=A, B_c=B, C_c=C, D_c=c.D_c, dt=c.dt,
                              design=name or c.design, gamma=c.gamma, gamma_opt=c.gamma_opt,
                              K_w2=c.K_w2, V=c.V, discretisation="tustin")


def check(reduced: DiscreteController, full: DiscreteController) -> dict:
    """The checks of a reduced design against its full one, and its poles.

    Returns
    -------
    dict
        ``order``, ``dt``, ``max_abs_z`` (largest |z| of the discrete poles),
        ``max_re_s`` (largest Re s of the continuous ones), ``fastest_pole_hz``,
        ``unstable`` (continuous poles with Re s >= ALPHA), ``poles_z`` and ``poles_s``
        (as [real, imag] pairs, sorted by modulus).

    Raises
    ------
    ReductionError
        If the reduced design is not discrete at ``STEP``, or its unstable poles are not
        exactly as many as the full design's (none for the synthesised ones), or a
        discrete pole is outside the unit circle.
    """
    if reduced.dt != STEP or full.dt != STEP:
        raise ReductionError(f"dt = {reduced.dt:g} s (full {full.dt:g} s): the designs run at {STEP:g} s")
    s, z = np.linalg.eigvals(reduced.A_c), np.linalg.eigvals(reduced.A)
    unstable = int((s.real >= ALPHA).sum())
    unstable_full = int((np.linalg.eigvals(full.A_c).real >= ALPHA).sum())
    if unstable != unstable_full:
        raise ReductionError(f"{reduced.design}: {unstable} unstable poles, the full design has {unstable_full}")
    if unstable == 0 and np.abs(z).max() >= 1.0:
        raise ReductionError(f"{reduced.design}: a discrete pole at |z| = {np.abs(z).max():.9f} >= 1")
    s, z = s[np.argsort(np.abs(s))], z[np.argsort(np.abs(z))]
    return {"order": reduced.order, "dt": reduced.dt, "max_abs_z": float(np.abs(z).max()),
            "max_re_s": float(s.real.max()), "fastest_pole_hz": float(np.abs(s).max() / (2 * np.pi)),
            "unstable": unstable, "poles_z": np.column_stack([z.real, z.imag]).tolist(),
            "poles_s": np.column_stack([s.real, s.imag]).tolist()}


def reduced_design(name: str, full: DiscreteController) -> DiscreteController:
    """The shipped reduced design ``name`` (`REDUCED`) of its full design ``full``, checked.

    Raises
    ------
    ReductionError
        If ``name`` is not in `REDUCED`, ``full`` is not its full design, or `check` fails.
    """
    if name not in REDUCED:
        raise ReductionError(f"design = {name!r} is not a reduced design; allowed: {', '.join(REDUCED)}")
    spec = REDUCED[name]
    if full.design != spec.full:
        raise ReductionError(f"{name} reduces {spec.full}, not {full.design}")
    reduced = reduce(full, spec.order, name)
    check(reduced, full)
    return reduced


def reduced_key(name: str, full_key: str) -> str:
    """SHA-256 (hex) identifying a reduced design: its full design's synthesis key
    (`semiactive.synthesis.design_key`), the reduction code (this module's source) and
    the order, so a change of any of them marks the shipped design stale."""
    if name not in REDUCED:
        raise ReductionError(f"design = {name!r} is not a reduced design; allowed: {', '.join(REDUCED)}")
    spec = REDUCED[name]
    source = hashlib.sha256(inspect.getsource(sys.modules[__name__]).encode()).hexdigest()
    data = {"full": spec.full, "full_key": full_key, "order": spec.order, "source": source}
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def matrix_design(name: str, cache_dir) -> DiscreteController:
    """A design of ``domain.MATRIX_DESIGNS`` made with this code: a full one synthesised
    through the cache ``cache_dir`` (`semiactive.synthesis.cached_design`), a reduced one
    (`REDUCED`) the `reduced_design` of its full one so made."""
    from . import synthesis  # build time, as this module

    if name in REDUCED:
        return reduced_design(name, synthesis.cached_design(REDUCED[name].full, cache_dir))
    return synthesis.cached_design(name, cache_dir)


def matrix_design_key(name: str) -> str:
    """The key of a design of ``domain.MATRIX_DESIGNS`` (fmu_src/designs/designs.json): the
    synthesis key of a full design, `reduced_key` of a reduced one."""
    from . import synthesis

    full = REDUCED[name].full if name in REDUCED else name
    key = synthesis.design_key(synthesis.design_inputs(full))
    return reduced_key(name, key) if name in REDUCED else key
