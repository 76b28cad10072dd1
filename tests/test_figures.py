"""The figures study (paper Figs. 4, 5, 7, 13, 15) and Fig. 10 of frequency-response: the
physics each figure shows, checked on the numbers of figures.json / study.json."""
import json

import numpy as np
import pytest

from semiactive.domain import STEP
from semiactive.parameters import PlantParams
from semiactive.road import N0, ROAD_CLASSES, RoadInput, RoadProfile, class_psd_level

from harness.studies import FrequencyResponse, run_study
from harness.studies.cli import main
from harness.studies.figures import GENERATED_BAND, class_boundaries, lag_response, minus_3db_hz, profile_psd, rear_lag

FIGURES = ("fig04_road_psd.png", "fig05_road_profiles.png", "fig07_weights_sensitivity.png", "fig13_weights.png",
           "fig15_damper.png")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The quick figures study through the command line, with an FMU directory that holds
    no FMU (the study runs none): figures.json and study.json."""
    out = tmp_path_factory.mktemp("figures")
    assert main(["figures", "--quick", "--out", str(out), "--fmus", str(out / "no-fmus"), "--no-progress"]) == 0
    return out, json.loads((out / "figures.json").read_text()), json.loads((out / "study.json").read_text())


def test_the_study_writes_every_figure_and_keeps_curves_out_of_study_json(study):
    out, data, doc = study
    assert set(FIGURES) <= {p.name for p in out.iterdir()}
    assert doc["complete"] and doc["runs"]["total"] == 0
    assert isinstance(data["fig04_road_psd"]["psd_mean_m3"], list)
    assert "psd_mean_m3" not in doc["results"]["fig04_road_psd"]
    assert doc["results"]["fig04_road_psd"]["at_n0"] == data["fig04_road_psd"]["at_n0"]


def test_fig4_the_generated_road_has_its_class_psd(study):
    psd = study[1]["fig04_road_psd"]
    lo, hi = psd["class_band_at_n0_m3"]
    # ISO 8608: class C lies between 128e-6 and 512e-6 m³ at n0, its neighbours' limits.
    assert (lo, hi) == pytest.approx((128e-6, 512e-6))
    assert class_boundaries()["B/C"] == pytest.approx(lo) and class_boundaries()["C/D"] == pytest.approx(hi)
    at_n0, fit = psd["at_n0"], psd["fit"]
    assert lo < at_n0["mean_m3"] - at_n0["ci95_m3"] and at_n0["mean_m3"] + at_n0["ci95_m3"] < hi
    # Closer: the fitted level is the class's geometric mean within the fit's 95 % interval
    # and 1 % (the Hann window's leakage on the -2 slope biases the fit low by 0.6 %,
    # docs/results.md), the slope ISO's -2 within its interval.
    level = class_psd_level("C")
    assert abs(fit["level_at_n0_m3"] - level) <= fit["level_ci95_m3"] + 0.01 * level
    assert abs(fit["slope"] + 2.0) <= fit["slope_ci95"]
    n = np.array(psd["n_cycle_per_m"])
    assert n.min() >= GENERATED_BAND[0] and n.max() <= GENERATED_BAND[1]


def test_fig4_another_class_is_another_band():
    # A class D profile lands in D's band, four times C's level: the estimate follows the class.
    n, g = profile_psd(RoadProfile.iso8608("D", seed=3), 327.68)
    band = (n > 0.05) & (n < 0.2)
    level = np.exp(np.polyfit(np.log(n[band] / N0), np.log(g[band]), 1)[1])
    assert class_boundaries()["C/D"] < level < class_boundaries()["D/E"]
    assert len(class_boundaries()) == len(ROAD_CLASSES) - 1


def test_fig5_the_rear_lags_the_front_by_wheelbase_over_speed(study):
    prof = study[1]["fig05_road_profiles"]
    delay = prof["wheelbase_m"] / prof["V_m_per_s"]
    assert prof["delay_s"] == pytest.approx(delay)
    for phase, tracks in prof["rear_lag_s"].items():
        for track, lag in tracks.items():
            # Cross-correlation with a parabolic peak: within a tenth of the 1 ms sample.
            assert np.abs(np.array(lag["values"]) - delay).max() < 0.1 * STEP, (phase, track)
    assert prof["left_right_correlation"]["coordinate"]["mean"] == pytest.approx(1.0, abs=1e-12)
    assert prof["left_right_correlation"]["antiphase"]["mean"] == pytest.approx(-1.0, abs=1e-12)
    z = prof["z_r_m"]["antiphase"]
    np.testing.assert_array_equal(z["z_r2"], -np.array(z["z_r1"]))


def test_the_lag_estimate_follows_the_speed():
    # At 33.3 m/s the delay halves; the estimator finds it without being told.
    road = RoadInput(RoadProfile.iso8608("C", seed=2), 33.3, 2.8, "coordinate")
    z = road.heights_array(STEP * np.arange(1000, 9000))
    lag, r = rear_lag(z[:, 0], z[:, 2], STEP, 0.5)
    assert lag == pytest.approx(2.8 / 33.3, abs=0.1 * STEP) and r > 0.999


def test_fig7_w1_and_w2_follow_the_iso_sensitivity_curves(study):
    sens = study[1]["fig07_weights_sensitivity"]
    f = np.array(sens["f_hz"])
    peak = sens["peak"]
    step = f[1] / f[0]
    # W1 peaks where Wk does, in the head-resonance band 4-8 Hz (Sec. 3.3); W2 is Wd's low-pass.
    assert 4.0 < peak["Wk"]["f_hz"] < 8.0
    assert peak["W1/K_w1"]["f_hz"] == pytest.approx(peak["Wk"]["f_hz"], rel=step - 1)
    g = sens["gain"]
    band = (f > 1.0) & (f < 20.0)
    for w, iso in (("W1/K_w1", "Wk"), ("W2/K_w2", "Wd")):
        assert np.abs(20 * np.log10(np.array(g[w])[band] / np.array(g[iso])[band])).max() < 0.5


@pytest.mark.slow          # the frequency-response study
def test_fig10_pade_phase_error_is_small_below_the_designs_trust_band(tmp_path):
    doc = run_study(FrequencyResponse().quick(), tmp_path, None, None, quick=True)
    delay = doc["results"]["delay"]
    design = delay["V=16.7"]
    # The design trusts the Padé preview below the We corner (docs/controller.md §3.7).
    assert design["we_corner_hz"] == 2.0
    assert design["phase_error_max_deg_below_we_corner"] < 1.0
    assert design["error_exceeds_we_at_hz"] > design["we_corner_hz"]
    curve = design["curve"]
    np.testing.assert_allclose(curve["pade_magnitude"], 1.0, rtol=1e-9)          # an all-pass
    # The error depends on omega*tau only: its frequencies scale with the speed.
    fast = delay["V=33.3"]
    assert fast["phase_error_exceeds_at_hz"] / design["phase_error_exceeds_at_hz"] == pytest.approx(
        33.3 / 16.7, rel=0.01)
    assert (tmp_path / "fig10_delay_pade.png").is_file()


def test_fig15_the_damper_force_stays_between_c_min_and_c_max_times_velocity(study):
    dmp = study[1]["fig15_damper"]
    c_min, c_max = dmp["c_min"], dmp["c_max"]
    for key, run in dmp["force_velocity"].items():
        assert c_min * (1 - 1e-9) <= run["F_over_v_min"] <= run["F_over_v_max"] <= c_max * (1 + 1e-9), key
        assert run["power_min_W"] >= 0.0, key                  # only dissipates
        if key != "toggling":                                  # the coefficient settles to the clamped command
            assert run["c_end"] == pytest.approx(np.clip(float(key), c_min, c_max), rel=1e-6), key
    # The toggling command spans the whole range through the lag.
    tog = dmp["force_velocity"]["toggling"]
    assert tog["F_over_v_min"] < 0.1 * c_max and tog["F_over_v_max"] > 0.9 * c_max


def test_fig15_the_lag_is_first_order_with_its_corner_at_10_hz(study):
    dmp = study[1]["fig15_damper"]
    assert dmp["f_cut_hz"] == 10.0                             # paper Sec. 4.1
    assert dmp["lag"]["f_minus_3db_hz"] == pytest.approx(dmp["f_cut_hz"], rel=0.005)
    assert dmp["step"]["t_63_s"] == pytest.approx(dmp["lag_time_constant_s"], rel=0.01)
    # -45 deg at the corner, less the half-step delay of the command held over each step.
    assert dmp["lag"]["phase_at_minus_3db_deg"] == pytest.approx(-45.0 - 180 * STEP * dmp["f_cut_hz"], abs=0.2)
    gain = np.array(dmp["lag"]["gain"])
    assert np.all(np.diff(gain) < 0) and gain[0] > 0.99       # low-pass, unit gain at low frequency


def test_the_lag_corner_is_measured_not_assumed():
    p = PlantParams().with_values(f_cut=4.0)
    f = np.geomspace(0.5, 50.0, 9)
    gain, phase = lag_response(p, f)
    assert minus_3db_hz(p, f, gain) == pytest.approx(4.0, rel=0.005)
    # First order: -45 deg at the corner, less the half-step delay of the held command.
    g, ph = lag_response(p, [4.0])
    assert ph[0] == pytest.approx(-45.0 - 360 * 4.0 * STEP / 2, abs=0.2)
