"""ISO 2631-1 frequency weightings Wk (vertical) and Wd (lateral).

Each weighting is the cascade H = Hh Hl Ht Hs of second-order sections in s
(ISO 2631-1:1997 Annex A, parameters as in ISO 8041):

- band-limiting high-pass  Hh = s^2 / (s^2 + w1 s/Q1 + w1^2)
- band-limiting low-pass   Hl = w2^2 / (s^2 + w2 s/Q2 + w2^2),   Q1 = Q2 = 1/sqrt(2)
- a-v transition           Ht = (1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)
- upward step (Wk only)    Hs = (s^2 + w5 s/Q5 + w5^2) / (s^2 + w6 s/Q6 + w6^2)

with w = 2 pi f.  Hs equals (w5/w6)^2 (1 + s/(Q5 w5) + s^2/w5^2)/(1 + s/(Q6 w6) + s^2/w6^2):
it rises from (f5/f6)^2 ~ 0.5 at DC to 1 at high frequency.  This reproduces the
ISO 2631-1 Table 3 factors (Wk = 0.482 at 1 Hz); a variant with an extra factor
(w6/w5)^2 would double Wk everywhere above ~1 Hz.

scipy is used for filtering; this module serves the analysis harness, not the FMUs.
"""

from __future__ import annotations

from functools import reduce
from typing import NamedTuple

import numpy as np

Q_BAND = 1.0 / np.sqrt(2.0)  # Butterworth Q of the band-limiting filters


class _Params(NamedTuple):
    """ISO 2631-1 weighting parameters: corner frequencies [Hz] and quality factors [-]."""

    f1: float  # band-limiting high-pass corner
    f2: float  # band-limiting low-pass corner
    f3: float  # a-v transition zero
    f4: float  # a-v transition pole pair
    q4: float
    step: tuple[float, float, float, float] | None = None  # upward step (f5, Q5, f6, Q6)


WEIGHTINGS = {
    "Wk": _Params(0.4, 100.0, 12.5, 12.5, 0.63, (2.37, 0.91, 3.35, 0.91)),
    "Wd": _Params(0.4, 100.0, 2.0, 2.0, 0.63),
}


def _quadratic(f_hz: float, q: float) -> np.ndarray:
    """Coefficients of s^2 + w s/q + w^2 with w = 2 pi f [rad/s], descending powers."""
    w = 2.0 * np.pi * f_hz
    return np.array([1.0, w / q, w * w])


def _sections(name: str, band_limited: bool) -> list[tuple[np.ndarray, np.ndarray]]:
    """Second-order (num, den) sections in s, descending powers, whose product is the weighting."""
    if name not in WEIGHTINGS:
        raise ValueError(f"name={name!r} is not a supported weighting; allowed: {', '.join(WEIGHTINGS)}")
    p = WEIGHTINGS[name]
    w3, w4 = 2.0 * np.pi * p.f3, 2.0 * np.pi * p.f4
    # Ht multiplied through by w4^2 to make its denominator monic like the others.
    sections = [(np.array([w4 * w4 / w3, w4 * w4]), _quadratic(p.f4, p.q4))]
    if p.step is not None:
        f5, q5, f6, q6 = p.step
        sections.append((_quadratic(f5, q5), _quadratic(f6, q6)))
    if band_limited:
        w2 = 2.0 * np.pi * p.f2
        sections += [
            (np.array([1.0, 0.0, 0.0]), _quadratic(p.f1, Q_BAND)),
            (np.array([w2 * w2]), _quadratic(p.f2, Q_BAND)),
        ]
    return sections


def weighting(name: str, band_limited: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time transfer function of an ISO 2631-1 weighting.

    Parameters
    ----------
    name : str
        "Wk" (vertical, z axis) or "Wd" (horizontal, x/y axes).
    band_limited : bool, default True
        If False, drop the band-limiting Hh Hl and return only Ht Hs: no zeros
        at s = 0 and a finite DC gain (Wk: (f5/f6)^2, Wd: 1), which suits an
        H-infinity performance weight.  Still strictly proper (Ht rolls off as 1/f).

    Returns
    -------
    num, den : ndarray
        Polynomial coefficients in s [s = rad/s], descending powers, of the
        dimensionless weighting (weighted acceleration [m/s^2] per acceleration [m/s^2]).

    Raises
    ------
    ValueError
        If `name` is not "Wk" or "Wd".
    """
    sections = _sections(name, band_limited)
    return reduce(np.polymul, (n for n, _ in sections)), reduce(np.polymul, (d for _, d in sections))


def weighting_gain(name: str, f_hz, band_limited: bool = True) -> np.ndarray:
    """Magnitude |H(j 2 pi f)| of an ISO 2631-1 weighting.

    Parameters
    ----------
    name : str
        "Wk" or "Wd".
    f_hz : float or array_like
        Frequencies [Hz].
    band_limited : bool, default True
        Include the band-limiting filters (see :func:`weighting`).

    Returns
    -------
    ndarray
        Gain [-], same shape as `f_hz`.
    """
    num, den = weighting(name, band_limited)
    s = 2j * np.pi * np.asarray(f_hz, dtype=float)
    return np.abs(np.polyval(num, s) / np.polyval(den, s))


def weighted_rms(sig, dt: float, name: str, t_skip: float = 1.0) -> float:
    """RMS of a uniformly sampled acceleration after ISO 2631-1 weighting.

    The analogue weighting (band-limited) is discretised section by section with
    the bilinear transform without prewarping and run as cascaded biquads
    (``sosfilt``).  Second-order sections avoid the ill-conditioning of one
    8th-order polynomial whose poles span 0.4-100 Hz (in that form the gain is
    already 1e-4 off at 0.5 Hz for dt = 1 ms).  Bilinear warping maps analogue f
    to digital arctan(pi f dt)/(pi dt); at dt = 1 ms the gain error is below
    0.1 % up to 10 Hz, 1 % at 50 Hz and 3.4 % at 80 Hz, i.e. negligible in the
    0.5-20 Hz band where vehicle body response lives.

    Parameters
    ----------
    sig : array_like
        Acceleration samples [m/s^2], 1-D, spacing `dt`.
    dt : float
        Sample interval [s], > 0.
    name : str
        "Wk" or "Wd".
    t_skip : float, default 1.0
        Initial time [s] dropped before the RMS so that the filter start-up
        transient is excluded.  The 0.4 Hz band-limiting high-pass needs about
        2.6 s to settle to 1 %, so use longer values for narrow-band signals.

    Returns
    -------
    float
        Frequency-weighted RMS acceleration a_w [m/s^2].

    Raises
    ------
    ValueError
        If `dt` is not > 0, `t_skip` < 0, nothing is left after `t_skip`, or
        `name` is unknown.
    """
    x = np.asarray(sig, dtype=float)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt={dt!r} is invalid; allowed: finite sample interval > 0 s")
    skip = int(round(t_skip / dt)) if t_skip >= 0 else -1
    if not 0 <= skip < x.size:
        raise ValueError(f"t_skip={t_skip!r} is invalid; allowed: 0 <= t_skip < duration {x.size * dt} s")
    y = np.array(sosfilt([bilinear(n, d, 1.0 / dt) for n, d in _sections(name, True)], x.tolist()))[skip:]
    return float(np.sqrt(np.mean(y * y)))


# The two scipy.signal functions the metrics need, written out so that computing a
# metric does not import scipy.signal (0.8 s, most of a `harness run` command's start,
# docs/performance.md). Both repeat scipy 1.17's arithmetic operation for operation, so
# the results are the same doubles (tests/test_iso2631.py compares them).

def bilinear(b, a, fs: float) -> list[float]:
    """One second-order section [b0, b1, b2, 1, a1, a2] of the analogue (b, a) (descending
    powers of s, degree <= 2) by the bilinear transform at ``fs`` [Hz], no prewarping:
    ``scipy.signal.bilinear`` followed by its normalisation."""
    b, a = np.trim_zeros(np.atleast_1d(b), "f"), np.trim_zeros(np.atleast_1d(a), "f")
    fac = np.sqrt(fs * 2)
    zp1 = np.polynomial.Polynomial((+1, 1)) / fac      # (z + 1) / fac
    zm1 = np.polynomial.Polynomial((-1, 1)) * fac      # (z - 1) * fac
    n = max(len(a), len(b)) - 1
    num = sum(b_ * zp1**(n - q) * zm1**q for q, b_ in enumerate(b[::-1])).coef[::-1]
    den = np.trim_zeros(sum(a_ * zp1**(n - p) * zm1**p for p, a_ in enumerate(a[::-1])).coef[::-1], "f")
    num, den = num / den[0], den / den[0]
    if n != 2 or abs(num[0]) <= 1e-14:
        raise ValueError(f"bilinear: ({b}, {a}) is not a second-order section with a nonzero leading numerator")
    return [*num.tolist(), *den.tolist()]


def sosfilt(sections, x: list) -> list[float]:
    """``scipy.signal.sosfilt`` of the samples ``x`` (zero initial state) through the
    cascade of second-order ``sections`` [b0, b1, b2, 1, a1, a2], transposed direct form
    II, section after section over the whole signal (the same operations per sample as
    scipy's sample-after-sample loop)."""
    for b0, b1, b2, _, a1, a2 in sections:
        z0 = z1 = 0.0
        y = []
        append = y.append
        for xn in x:
            yn = b0 * xn + z0
            z0 = b1 * xn - a1 * yn + z1
            z1 = b2 * xn - a2 * yn
            append(yn)
        x = y
    return x
