"""Tests of the ISO 2631-1 frequency weightings Wk and Wd."""

import platform

import numpy as np
import pytest

from semiactive import iso2631
from semiactive.iso2631 import weighted_rms, weighting, weighting_gain

# ISO 2631-1:1997 Table 3 factors at nominal one-third-octave frequencies [Hz]
# (public transcriptions; two independent copies agree).  Wd at 10 Hz is left out:
# one copy prints 0.212 where the formula and the 1/f trend of its neighbours give 0.2017.
TABLE = {
    "Wk": {0.5: 0.418, 1: 0.482, 2: 0.531, 4: 0.967, 5: 1.039, 6.3: 1.054,
           8: 1.036, 10: 0.988, 16: 0.768, 31.5: 0.405, 80: 0.132},
    "Wd": {0.5: 0.853, 1: 1.011, 2: 0.890, 4: 0.512, 8: 0.253, 16: 0.125,
           20: 0.100, 31.5: 0.0632, 80: 0.0211},
}
TWO_PI = 2.0 * np.pi


@pytest.mark.parametrize("name", TABLE)
def test_gain_matches_iso_table(name):
    f = np.array(list(TABLE[name]))
    # 0.5 %: the printed 3-digit factors differ from the exact formula by up to
    # 0.33 % (Wd 16 Hz); a wrong parameter (e.g. Q4 = 0.71) shifts gains by several %.
    np.testing.assert_allclose(weighting_gain(name, f), list(TABLE[name].values()), rtol=5e-3)


def _factor_form(name, f_hz):
    """Independent transcription of the notes' factor form, normalised to 1 + s/w ..."""
    s = TWO_PI * 1j * np.asarray(f_hz)
    w1, w2, q = TWO_PI * 0.4, TWO_PI * 100.0, 1 / np.sqrt(2)
    hh = s**2 / (s**2 + w1 * s / q + w1**2)
    hl = w2**2 / (s**2 + w2 * s / q + w2**2)
    f34, step = {"Wk": (12.5, (2.37, 0.91, 3.35, 0.91)), "Wd": (2.0, None)}[name]
    w3 = w4 = TWO_PI * f34
    ht = (1 + s / w3) / (1 + s / (0.63 * w4) + s**2 / w4**2)
    hs = 1.0
    if step:
        w5, q5, w6, q6 = TWO_PI * step[0], step[1], TWO_PI * step[2], step[3]
        hs = (w5 / w6) ** 2 * (1 + s / (q5 * w5) + s**2 / w5**2) / (1 + s / (q6 * w6) + s**2 / w6**2)
    return np.abs(hh * hl * ht * hs), np.abs(ht * hs)


@pytest.mark.parametrize("name", ["Wk", "Wd"])
def test_polynomials_equal_factor_form(name):
    f = np.geomspace(0.01, 1000.0, 301)
    full, core = _factor_form(name, f)
    # rtol 1e-12: same function, different rounding (polynomial product vs factors)
    np.testing.assert_allclose(weighting_gain(name, f), full, rtol=1e-12)
    np.testing.assert_allclose(weighting_gain(name, f, band_limited=False), core, rtol=1e-12)
    num, den = weighting(name)
    assert den[0] == 1.0 and len(den) - len(num) == 3  # monic; relative degree 3 (Hl 2, Ht 1)


def test_shape_facts():
    f = np.geomspace(0.1, 100.0, 20001)
    wk, wd = weighting_gain("Wk", f), weighting_gain("Wd", f)
    assert 4.0 < f[wk.argmax()] < 8.0 and 1.0 < wk.max() < 1.1  # 1.0545 at 6.2 Hz
    assert 0.5 < f[wd.argmax()] < 2.0 and 1.0 < wd.max() < 1.05  # 1.0126 at 1.09 Hz
    # Wd ~ 1/f (velocity weighting) above its 2 Hz transition: f*Wd constant within 3 %
    fd = np.array([8.0, 16.0, 31.5, 40.0])
    fwd = fd * weighting_gain("Wd", fd)
    assert fwd.max() / fwd.min() < 1.03
    # band limiting: negligible at 0.01 Hz and 1 kHz
    for name in ("Wk", "Wd"):
        assert np.all(weighting_gain(name, [0.01, 1000.0]) < 1e-3)
    # without band limiting: finite DC gain (f5/f6)^2 for Wk, 1 for Wd (rtol: s = 1e-6 Hz is not 0)
    assert weighting_gain("Wk", 1e-6, band_limited=False) == pytest.approx((2.37 / 3.35) ** 2, rel=1e-9)
    assert weighting_gain("Wd", 1e-6, band_limited=False) == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("name, f_hz", [("Wk", 2.0), ("Wk", 6.3), ("Wk", 16.0), ("Wd", 1.0), ("Wd", 4.0)])
def test_weighted_rms_of_sine(name, f_hz):
    dt, amplitude = 1e-3, 0.7  # [s], [m/s^2]
    t = np.arange(0.0, 20.0, dt)
    x = amplitude * np.sin(TWO_PI * f_hz * t)
    expected = amplitude / np.sqrt(2.0) * weighting_gain(name, f_hz)
    # 1 %: bilinear warping (< 0.1 % below 16 Hz at 1 kHz) plus the decayed start-up
    # transient; t_skip = 5 s lets the 0.4 Hz high-pass settle (needs ~2.6 s to 1 %).
    assert weighted_rms(x, dt, name, t_skip=5.0) == pytest.approx(expected, rel=0.01)


def test_bad_names_and_arguments():
    for bad in ("Wx", "wk", "Wb"):
        with pytest.raises(ValueError, match=rf"name='{bad}'.*Wk, Wd"):
            weighting(bad)
    x = np.zeros(1000)
    with pytest.raises(ValueError, match=r"dt=0"):
        weighted_rms(x, 0.0, "Wk")
    with pytest.raises(ValueError, match=r"t_skip=2\.0 .*duration 1\.0 s"):
        weighted_rms(x, 1e-3, "Wk", t_skip=2.0)
    with pytest.raises(ValueError, match=r"t_skip=-1"):
        weighted_rms(x, 1e-3, "Wk", t_skip=-1.0)


@pytest.mark.parametrize("name", ("Wk", "Wd"))
@pytest.mark.parametrize("dt", (5e-4, 1e-3, 2e-3))
def test_the_metrics_filter_is_scipys_to_the_last_bit(name, dt):
    """`bilinear` and `sosfilt` repeat scipy.signal's arithmetic operation for operation
    (so that a metric does not import scipy.signal): the same doubles, not merely close
    ones -- compared with the installed scipy (1.17), exactly where its compiled loop rounds
    every operation as Python does."""
    from scipy import signal
    sections = iso2631._sections(name, True)
    ours = [iso2631.bilinear(n, d, 1.0 / dt) for n, d in sections]
    assert ours == [np.concatenate(signal.bilinear(n, d, fs=1.0 / dt)).tolist() for n, d in sections]
    x = np.random.default_rng(7).normal(size=5000)
    y, expected = np.array(iso2631.sosfilt(ours, x.tolist())), signal.sosfilt(np.array(ours), x)
    if platform.machine().lower() in ("x86_64", "amd64"):
        # scipy's compiled loop rounds every operation: x86-64's baseline has no fused multiply-add.
        assert np.array_equal(y, expected)
    else:
        # Where the compiler may fuse scipy's multiply-adds (aarch64), they round once: ulps,
        # which the slowest pole (|z| ~ 1 - 1e-3 at 0.5 ms) carries on about a thousandfold.
        np.testing.assert_allclose(y, expected, rtol=0, atol=1e-11 * np.abs(expected).max())
