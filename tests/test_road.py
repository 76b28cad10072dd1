"""Tests of the ISO 8608 road profile and four-wheel road input."""

import numpy as np
import pytest
from scipy import signal, stats

from semiactive.road import (
    PHASES,
    ROAD_CLASSES,
    RoadInput,
    RoadProfile,
    class_psd_level,
    displacement_psd,
)

SPEED = 20.0  # [m/s]
WHEELBASE = 2.8  # [m]


@pytest.fixture(scope="module")
def profile_c():
    return RoadProfile.iso8608("C", seed=1)


def test_class_levels():
    # exact up to float rounding of 16e-6 * 4**k
    assert class_psd_level("C") == pytest.approx(256e-6, rel=1e-15)
    levels = [class_psd_level(c) for c in ROAD_CLASSES]
    assert levels[0] == pytest.approx(16e-6, rel=1e-15)
    np.testing.assert_allclose(np.divide(levels[1:], levels[:-1]), 4.0, rtol=1e-15)


def test_displacement_psd_slope():
    # waviness 2: a decade in n is two decades in Gd; rtol = float rounding
    assert displacement_psd(0.1, "C") == pytest.approx(256e-6, rel=1e-15)
    assert displacement_psd(1.0, "C") == pytest.approx(2.56e-6, rel=1e-14)


def test_grid_and_zero_mean(profile_c):
    assert profile_c.z.size == 2**18  # 2048 m / 0.01 m rounded up to a power of two
    assert profile_c.length == pytest.approx(2621.44, rel=1e-15)
    # DC line is excluded, so the mean is zero up to FFT rounding (heights ~1e-2 m)
    assert abs(profile_c.z.mean()) < 1e-15


def test_exact_line_amplitudes(profile_c):
    # With deterministic amplitudes the full-record periodogram equals Gd on every
    # generated line; rtol 1e-9 covers FFT rounding only.
    z = profile_c.z
    dn = 1.0 / profile_c.length
    n_k = np.arange(z.size // 2 + 1) * dn
    gd_est = (2.0 * np.abs(np.fft.rfft(z)) / z.size) ** 2 / (2.0 * dn)
    inside = (n_k >= 0.01) & (n_k <= 10.0)
    np.testing.assert_allclose(gd_est[inside], displacement_psd(n_k[inside], "C"), rtol=1e-9)
    # outside the band only rounding noise, ~1e-20 of the in-band level
    assert gd_est[~inside].max() < 1e-20 * gd_est[inside].max()


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_welch_psd_matches_class_c(seed):
    z = RoadProfile.iso8608("C", seed=seed).z
    # Segments of 2**14 samples (163.84 m, bin 0.0061 cycle/m, 31 segments with
    # 50 % overlap) resolve 0.05 cycle/m and keep enough averages.
    n, psd = signal.welch(z, fs=1 / 0.01, nperseg=2**14)
    edges = np.geomspace(0.05, 2.0, 7)  # six ~0.9-octave bands
    for lo, hi in zip(edges[:-1], edges[1:]):
        band = (n >= lo) & (n < hi)
        ratio = psd[band].mean() / displacement_psd(n[band], "C").mean()
        # 10 %: random phases make each segment's periodogram scatter around Gd
        # (few independent segments at the lowest band); band averaging reduces it.
        # Worst band over seeds 1..40 was 6.8 %.
        assert ratio == pytest.approx(1.0, rel=0.10), (lo, hi)


def test_seed_reproducibility():
    a = RoadProfile.iso8608("C", seed=7)
    b = RoadProfile.iso8608("C", seed=7)
    c = RoadProfile.iso8608("C", seed=8)
    assert np.array_equal(a.z, b.z)  # bit-identical
    x = np.linspace(-10.0, 3000.0, 1001)
    assert np.array_equal(a.height(x), b.height(x))
    assert not np.allclose(a.z, c.z)


def test_height_interpolation_and_wrap(profile_c):
    p = profile_c
    # on grid points the interpolation returns the sample exactly
    assert p.height(0.0) == p.z[0]
    assert p.height(5 * p.dx) == p.z[5]
    # midway: the mean of the neighbours; 1e-15 m allows x/dx rounding
    assert p.height(2.5 * p.dx) == pytest.approx(0.5 * (p.z[2] + p.z[3]), abs=1e-15)
    # periodic; 1e-12 m allows the rounding of x + length (slope < ~1 m/m)
    for x in (-3.21, 0.0, 17.005, 2620.0):
        assert p.height(x + p.length) == pytest.approx(p.height(x), abs=1e-12)
    # tiny negative x must wrap to the last interval, not index past the end
    assert p.height(-1e-300) == pytest.approx(p.z[0], abs=1e-15)


def test_scalar_and_array_paths_agree(profile_c):
    x = np.linspace(-50.0, 5000.0, 2001)
    expected = np.array([profile_c.height(float(xi)) for xi in x])
    assert np.array_equal(profile_c.height(x), expected)  # same arithmetic: bit-identical


@pytest.mark.parametrize("phase", PHASES)
def test_wheel_relations(profile_c, phase):
    road = RoadInput(profile_c, SPEED, WHEELBASE, phase)
    t = np.arange(0.0, 5.0, 1e-3)  # includes t < L/V, where the rear sees x < 0
    z = road.heights_array(t)
    sign = 1.0 if phase == "coordinate" else -1.0
    assert np.array_equal(z[:, 1], sign * z[:, 0])
    assert np.array_equal(z[:, 3], sign * z[:, 2])
    # rear = front delayed by L/V; 1e-12 m covers V*(t - L/V) vs V*t - L rounding
    front_delayed = road.heights_array(t - WHEELBASE / SPEED)[:, 0]
    np.testing.assert_allclose(z[:, 2], front_delayed, rtol=0, atol=1e-12)
    # scalar hot path identical to the vectorised one
    assert np.array_equal(np.array([road.heights(float(ti)) for ti in t[::97]]), z[::97])


@pytest.mark.parametrize(
    "kwargs, message",
    [  # message: parameter name, its value, what is allowed
        ({"speed": 0.0}, r"speed=0\.0 .*> 0 m/s"),
        ({"speed": -5.0}, r"speed=-5\.0 .*> 0 m/s"),
        ({"speed": float("nan")}, r"speed=nan .*finite"),
        ({"speed": float("inf")}, r"speed=inf .*finite"),
        ({"wheelbase": 0.0}, r"wheelbase=0\.0 .*> 0 m"),
        ({"phase": "inphase"}, r"phase='inphase' .*coordinate, antiphase"),
    ],
)
def test_road_input_rejects_bad_values(profile_c, kwargs, message):
    args = {"speed": SPEED, "wheelbase": WHEELBASE, "phase": "coordinate"} | kwargs
    with pytest.raises(ValueError, match=message):
        RoadInput(profile_c, **args)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"road_class": "Z"}, "road_class"),
        ({"road_class": "c"}, "road_class"),
        ({"dx": 0.0}, "dx"),
        ({"length": -1.0}, "length"),
        ({"n_min": 0.0}, "n_min"),
        ({"n_max": 100.0}, "n_max"),  # above the 50 cycle/m Nyquist of dx = 0.01 m
    ],
)
def test_profile_rejects_bad_values(kwargs, name):
    with pytest.raises(ValueError, match=rf"{name}="):
        RoadProfile.iso8608(**kwargs)


def test_unknown_class_message_lists_allowed():
    with pytest.raises(ValueError, match=r"road_class='Z'.*A, B, C, D, E, F, G, H"):
        class_psd_level("Z")


def test_fade_in_starts_flat_and_reaches_the_profile(profile_c):
    road = RoadInput(profile_c, SPEED, WHEELBASE, "coordinate", fade_in=10.0)
    full = RoadInput(profile_c, SPEED, WHEELBASE, "coordinate", fade_in=0.0)
    t = np.arange(0.0, 3.0, 1e-3)
    z, z_full = road.heights_array(t), full.heights_array(t)
    assert np.all(z[0] == 0.0)                       # the vehicle starts on a flat road
    assert np.all(z[t < WHEELBASE / SPEED, 2:] == 0.0)   # rear wheels still before x = 0
    reached = t >= (10.0 + WHEELBASE) / SPEED
    assert np.array_equal(z[reached], z_full[reached])
    ramp = z[1:, 0] / np.where(z_full[1:, 0] == 0, 1, z_full[1:, 0])
    assert np.all((ramp >= 0.0) & (ramp <= 1.0))


# -- Random amplitudes (ISO 8608 allows random amplitudes as well as random phases) -------

SEEDS = range(1, 41)
#: Six bands, a factor 10**0.5 each, over the generated 0.01-10 cycle/m.
BANDS = np.geomspace(0.01, 10.0, 7)


def line_psd(profile: RoadProfile):
    """The profile's own lines n_k inside 0.01-10 cycle/m and its periodogram there [m^3]
    (one whole period: each line's estimate is exactly its amplitude^2 / (2 dn))."""
    z, dn = profile.z, 1.0 / profile.length
    n_k = np.arange(z.size // 2 + 1) * dn
    inside = (n_k >= 0.01) & (n_k <= 10.0)
    return n_k[inside], ((2.0 * np.abs(np.fft.rfft(z)) / z.size) ** 2 / (2.0 * dn))[inside]


def test_fixed_amplitudes_are_the_default_and_random_ones_are_refused_unless_named():
    assert np.array_equal(RoadProfile.iso8608("C", seed=4).z, RoadProfile.iso8608("C", seed=4, amplitudes="fixed").z)
    with pytest.raises(ValueError, match=r"amplitudes='rayleigh' .*fixed, random"):
        RoadProfile.iso8608("C", seed=4, amplitudes="rayleigh")


def test_random_amplitudes_keep_the_seed_s_phases_and_reproduce():
    fixed, random = (RoadProfile.iso8608("C", seed=9, amplitudes=a) for a in ("fixed", "random"))
    assert np.array_equal(random.z, RoadProfile.iso8608("C", seed=9, amplitudes="random").z)
    X, Y = np.fft.rfft(fixed.z), np.fft.rfft(random.z)
    lines = np.abs(X) > 1e-9 * np.abs(X).max()
    # the same phase on every line (1e-9 rad: FFT rounding), another amplitude
    np.testing.assert_allclose(np.angle(Y[lines] / X[lines]), 0.0, atol=1e-9)
    assert not np.allclose(np.abs(Y[lines]), np.abs(X[lines]), rtol=0.01)


def test_random_amplitudes_give_the_iso_psd_on_average_with_exponential_scatter():
    ratios = []
    for seed in SEEDS:
        n_k, gd = line_psd(RoadProfile.iso8608("C", seed=seed, amplitudes="random"))
        ratios.append(gd / displacement_psd(n_k, "C"))
    ratios = np.array(ratios)                      # (seeds, lines): R_k^2, Exp(1) under ISO 8608
    for lo, hi in zip(BANDS[:-1], BANDS[1:]):
        band = ratios[:, (n_k >= lo) & (n_k < hi)].mean(axis=1)      # per realisation
        mean, half = band.mean(), stats.t.ppf(0.999, band.size - 1) * band.std(ddof=1) / np.sqrt(band.size)
        # 99.8 % CI of the mean over the realisations (0.2 % per band, six bands) holds 1
        assert abs(mean - 1.0) < half, (lo, hi, mean, half)
    # Each line's scatter is exponential (Rayleigh amplitude): std 1, P(R^2 < 1) = 1 - 1/e;
    # 0.01: > 6 standard errors of these 40 x 26 188 draws.
    assert ratios.std() == pytest.approx(1.0, abs=0.01)
    assert np.mean(ratios < 1.0) == pytest.approx(1.0 - np.exp(-1.0), abs=0.01)


def test_random_amplitudes_make_each_realisation_s_mean_square_vary_as_predicted():
    def mean_squares(amplitudes):
        return np.array([np.mean(RoadProfile.iso8608("C", seed=s, amplitudes=amplitudes).z ** 2) for s in SEEDS])
    fixed, random = mean_squares("fixed"), mean_squares("random")
    # Fixed: every seed has the same lines, so the same mean square (Parseval; FFT rounding).
    assert fixed.std() < 1e-12 * fixed.mean()
    # Random: ms = sum_k w_k R_k^2 with w_k = Gd(n_k) dn, so E = sum w_k (the fixed value) and
    # relative std sqrt(sum w_k^2) / sum w_k (Var R^2 = 1): 0.11 here.
    profile = RoadProfile.iso8608("C", seed=1)
    n_k, _ = line_psd(profile)
    w = displacement_psd(n_k, "C") / profile.length
    predicted = np.sqrt(np.sum(w ** 2)) / np.sum(w)
    assert predicted > 0.05
    rel = random.std(ddof=1) / fixed.mean()
    dof = len(SEEDS) - 1          # 99.8 % chi-square interval of a sample std (near-normal: ~80 effective lines)
    lo, hi = np.sqrt(stats.chi2.ppf([0.001, 0.999], dof) / dof)
    assert lo * predicted < rel < hi * predicted, (rel, predicted)
    mean_half = stats.t.ppf(0.999, dof) * random.std(ddof=1) / np.sqrt(len(SEEDS))
    assert abs(random.mean() - fixed.mean()) < mean_half
