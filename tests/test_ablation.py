"""The ablation study (docs/results.md, "What the central claim depends on"): variants as data."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from harness.studies import dask_client, execute, run_study, synthesis_spec
from harness.studies.ablation import DESIGNS, VARIANTS, Ablation
from harness.studies.store import run_key

pytest.importorskip("slycot")
from semiactive import equivalence, synthesis  # noqa: E402
from semiactive.controller import DiscreteController  # noqa: E402

DESIGNS_DIR = Path(__file__).resolve().parents[1] / "fmu_src" / "designs"


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


@pytest.mark.slow          # two syntheses
def test_the_default_arguments_give_the_shipped_controller_and_a_variant_another():
    # The same design, in whatever state basis this machine's LAPACK gives (semiactive.equivalence).
    shipped = DiscreteController.load(DESIGNS_DIR / "hinf_nosusp.npz")
    default = synthesis.synthesize("hinf_nosusp", shapes=synthesis.SHAPES, force_lag=True, plant={})
    assert equivalence.same_design(default, shipped), equivalence.differences(default, shipped)
    no_lag = synthesis.synthesize("hinf_nosusp", force_lag=False)
    assert not equivalence.same_design(no_lag, shipped)
    assert no_lag.order == shipped.order - 4          # the four lag states are gone


def test_each_variant_argument_enters_the_design_key_and_the_defaults_do_not():
    key = synthesis.design_key(synthesis.design_inputs("hinf_susp"))
    assert synthesis.design_key(synthesis.design_inputs("hinf_susp", shapes=synthesis.SHAPES, force_lag=True,
                                                        plant={})) == key
    variants = [dict(force_lag=False), dict(plant={"h_rf": 0.62}),
                dict(shapes=synthesis.WeightShapes(antiphase=1.0))]
    keys = {synthesis.design_key(synthesis.design_inputs("hinf_susp", **v)) for v in variants}
    assert len(keys) == 3 and key not in keys


def test_without_the_force_lag_the_measurement_feeds_through_from_the_force():
    # With the lag the body acceleration cannot jump with the command (D22 = 0); without
    # it F/M appears in a_z at once: the ablation removes exactly that block.
    p = synthesis.design_params("hinf_susp")
    for lag, through in ((True, False), (False, True)):
        P = synthesis.generalized_plant(p, 4000.0, force_lag=lag)
        D22 = P.sys.D[P.n_z:, P.n_w:]
        assert bool(np.abs(D22).max() > 1e-3) is through


def test_a_model_reading_changes_design_model_and_plant_a_runtime_one_only_the_scenario():
    study = Ablation()
    base = study.spec("baseline", "hinf_susp", 4000.0, 1)
    h_rf = study.spec("h_rf_0.62", "hinf_susp", 4000.0, 1)
    assert h_rf["scenario"]["plant"]["h_rf"] == h_rf["synthesis"]["plant"]["h_rf"] == 0.62
    assert base["scenario"]["plant"]["h_rf"] == base["synthesis"]["plant"]["h_rf"] == 0.062
    v_eps = study.spec("v_eps_0.2", "hinf_susp", 4000.0, 1)
    assert v_eps["synthesis"] == base["synthesis"] == synthesis_spec("hinf_susp", 4000.0)
    assert v_eps["scenario"]["controller"] == {"v_eps": 0.2} and "controller" not in base["scenario"]
    assert base["scenario"]["road"]["amplitudes"] == "random"


def test_ablation_quick_pairs_the_designs_per_realisation(tmp_path, fmu_dir, client):
    study = Ablation().quick()
    doc = run_study(study, tmp_path, client, fmu_dir, quick=True, progress=False)
    # 2 variants x 2 designs x 3 seeds on each road, 3 passive runs (one plant), 4 syntheses
    assert doc["complete"] and doc["runs"] == {**doc["runs"], "total": 31, "ok": 31, "failed": 0}
    runs = execute(study.runs(), tmp_path, client, fmu_dir, progress=False)
    assert runs.reused == 31 and runs.executed == 0          # resumable: nothing is redone
    for v in study.variants:
        r = doc["results"]["variants"][v]
        ay = {d: np.array([runs.value(study.spec(v, d, k, s), "ay_wd_rms") for s in study.seeds]) for d, k in DESIGNS}
        ratio = ay["hinf_susp"] / ay["hinf_nosusp"]
        assert r["ratios"] == pytest.approx(ratio, rel=1e-12)
        c = r["ratio"]
        assert c["n"] == 3 and c["low"] < c["mean"] < c["high"]
        assert c["mean"] == pytest.approx(ratio.mean(), rel=1e-12)
        assert c["fraction"] == pytest.approx(np.mean(ratio < 1.0))
        assert len(set(ratio)) == 3              # three different road realisations
        passive = study.values(runs, v, "passive", None, "coordinate", "az_wk_rms")
        for d, k in DESIGNS:
            assert r["vertical"][d]["mean"] == pytest.approx(
                np.mean(study.values(runs, v, d, k, "coordinate", "az_wk_rms") / passive), rel=1e-12)
    synth = doc["results"]["variants"]
    # The worker's synthesis is the shipped design's, gamma to the rounding of another BLAS
    # (equivalence.GAMMA_RTOL; the variant's gamma differs by far more).
    assert synth["baseline"]["synthesis"]["hinf_susp"]["gamma"] == pytest.approx(
        DiscreteController.load(DESIGNS_DIR / "hinf_susp.npz").gamma, rel=equivalence.GAMMA_RTOL, abs=0)
    assert synth["w5_single_sym"]["synthesis"]["hinf_nosusp"]["gamma"] != pytest.approx(
        synth["baseline"]["synthesis"]["hinf_nosusp"]["gamma"], rel=equivalence.GAMMA_RTOL)
    assert synth["w5_single_sym"]["change"]["n"] == 3
    assert (tmp_path / "ablation.png").stat().st_size > 0
    assert set(study.variants) <= set(VARIANTS)


def test_a_variant_without_a_controller_is_reported_failed_and_the_others_graded(tmp_path):
    # Failure isolation in the report: records made by hand, a synthesis failed with its error.
    from harness.studies.execute import Execution, record
    from harness.studies.store import FAILED, OK

    study = replace(Ablation().quick(), variants=("baseline", "no_force_lag"), coordinate=False)
    runs = Execution()
    rng = np.random.default_rng(0)
    for v in study.variants:
        for d, k in DESIGNS:
            failed = v == "no_force_lag" and d == "hinf_susp"
            syn = study.synthesis(v, d, k)
            runs.records[run_key(syn)] = record(syn, status=FAILED,
                                                error={"type": "SynthesisError", "message": "none"}) \
                if failed else record(syn, status=OK, result={"gamma": 1.0, "order": 1, "loop_radius": 0.5,
                                                              "unstable_poles": 0, "fastest_pole_hz": 1.0})
            for s in study.seeds:
                spec = study.spec(v, d, k, s)
                ay = (0.9 if d == "hinf_susp" else 1.0) * (1 + 0.01 * rng.standard_normal())
                runs.records[run_key(spec)] = record(spec, status=FAILED, error={"type": "UpstreamError",
                                                                               "message": "x"}) \
                    if failed else record(spec, status=OK, result={"ay_wd_rms": ay})
    results, summary = study.report(runs, tmp_path)
    base, bad = results["variants"]["baseline"], results["variants"]["no_force_lag"]
    assert base["ratio"]["holds"] is True and base["ratio"]["high"] < 1.0
    assert bad["ratio"]["n"] == 0 and bad["ratio"]["holds"] is None and bad["failed_cosims"] == 3
    assert bad["synthesis"]["hinf_susp"] == {**bad["synthesis"]["hinf_susp"], "ok": False, "error": "none"}
    assert "| no_force_lag |" in summary and "failed / 1.0" in summary and "not gradable" in summary


def test_the_ratio_is_graded_with_the_margin_and_the_sizes_say_whose_they_are(tmp_path):
    # Issue 20: a ratio above 1 by less than the 1 % margin is "not shown", not "reversed"
    # (the grading had margin 0). Records made by hand: ratio per realisation given.
    from harness.studies.execute import Execution, record
    from harness.studies.store import OK

    study = replace(Ablation().quick(), variants=("baseline", "no_force_lag"), coordinate=False)
    ratios = {"baseline": (1.004, 1.005, 1.006), "no_force_lag": (1.020, 1.021, 1.022)}
    runs = Execution()
    for v in study.variants:
        for d, k in DESIGNS:
            syn = study.synthesis(v, d, k)
            runs.records[run_key(syn)] = record(syn, status=OK, result={"gamma": 1.0, "order": 1, "loop_radius": 0.5,
                                                                        "unstable_poles": 0, "fastest_pole_hz": 1.0})
            for s, r in zip(study.seeds, ratios[v]):
                spec = study.spec(v, d, k, s)
                runs.records[run_key(spec)] = record(spec, status=OK,
                                                     result={"ay_wd_rms": r if d == "hinf_susp" else 1.0})
    results, summary = study.report(runs, tmp_path)
    inside, beyond = results["variants"]["baseline"], results["variants"]["no_force_lag"]
    assert 1.0 < inside["ratio"]["low"] < 1.01 and inside["ratio"]["contradicted"] is False   # inside the 1 %
    assert inside["ratio"]["word"] == "not shown"
    assert beyond["ratio"]["low"] > 1.01 and beyond["ratio"]["word"] == "reversed"
    assert "| baseline |" in summary and "| not shown | not shown |" in summary
    assert "≥ 5 %, this project's size" in summary and "claim (CI < 0.99)" in summary
