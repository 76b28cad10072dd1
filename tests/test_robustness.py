"""The robustness study and the verdict rule: the rule on known effects (its interval, each
verdict, "within" claims, failed runs left out), the study's claims on synthetic runs with one
failing run (isolated: the others finish, its realisation drops out of its cells only), and
the --quick study through the FMUs: it runs, its roads have random amplitudes, and a second
run reuses every stored record."""
import math

import numpy as np
import pytest

from harness import studies
from harness.studies import Robustness, dask_client, run_study
from harness.studies.robustness import MAIN
from harness.studies.store import OK, RunStore
from harness.studies.verdicts import NOT_CHECKABLE, NOT_REPRODUCED, PARTLY, REPRODUCED, cell, combine, grade, mean_ci


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


# -- The rule -------------------------------------------------------------------------------

def test_the_interval_is_students_t_over_the_realisations():
    mean, low, high, n = mean_ci([1.0, 2.0, 3.0, 4.0, 5.0, math.nan])     # NaN: a failed run, left out
    # t(0.975, 4 dof) = 2.7764451 (tables, to those 8 digits: rel=1e-6); s = sqrt(2.5)
    assert (mean, n) == (3.0, 5)
    assert high - mean == pytest.approx(2.7764451 * math.sqrt(2.5) / math.sqrt(5), rel=1e-6)
    assert mean - low == pytest.approx(high - mean)
    assert all(math.isnan(b) for b in mean_ci([2.0])[1:3])     # one value has no interval


def test_a_claim_holds_in_a_cell_only_when_its_interval_excludes_no_effect():
    rng = np.random.default_rng(3)
    clear = -5.0 + rng.normal(0.0, 1.0, 20)               # a real reduction
    none = rng.normal(0.0, 1.0, 20)                       # no effect: noise around zero
    opposite = 5.0 + rng.normal(0.0, 1.0, 20)
    assert grade({"a": clear, "b": clear - 1}, "below", 0.0)["verdict"] == REPRODUCED
    partly = grade({"10 m/s": clear, "33.3 m/s": none}, "below", 0.0)
    assert partly["verdict"] == PARTLY and partly["holds_in"] == ["10 m/s"]
    assert not partly["cells"]["33.3 m/s"]["contradicted"]
    against = grade({"x": opposite}, "below", 0.0)
    assert against["verdict"] == NOT_REPRODUCED and against["cells"]["x"]["contradicted"]
    assert against["cells"]["x"]["fraction"] == 0.0
    assert grade({"x": clear}, "below", 0.0)["cells"]["x"]["fraction"] == 1.0
    assert grade({"x": opposite}, "above", 0.0)["verdict"] == REPRODUCED
    # Most realisations on the claimed side is not enough: the mean's interval decides.
    mostly = np.array([-1.0] * 14 + [3.0] * 6)
    assert cell(mostly, "below", 0.0)["fraction"] == 0.7 and not cell(mostly, "below", 0.0)["holds"]


def test_an_effect_inside_the_margin_does_not_count_either_way():
    rng = np.random.default_rng(5)
    small = -0.3 + rng.normal(0.0, 0.05, 20)          # real, but smaller than the 1 % that counts
    assert cell(small, "below", 0.0)["holds"] and not cell(small, "below", 1.0)["holds"]
    assert cell(small, "below", 1.0)["contradicted"] is False and cell(small, "below", 1.0)["fraction"] == 0.0
    assert cell(-small, "above", 1.0)["holds"] is False and cell(small - 2.0, "above", 1.0)["contradicted"]
    assert cell(small, "within", 1.0)["holds"]        # "equal" and "better" cannot both hold
    with pytest.raises(ValueError, match="margin"):
        cell(small, "below", -1.0)


def test_a_claim_of_no_difference_needs_its_interval_inside_the_band():
    rng = np.random.default_rng(4)
    tight = rng.normal(0.1, 0.2, 20)
    wide = rng.normal(0.1, 3.0, 20)           # compatible with "no difference", but not shown to be within ±1
    assert cell(tight, "within", 1.0)["holds"] and not cell(wide, "within", 1.0)["holds"]
    assert cell(wide, "within", 1.0)["contradicted"] is False
    assert cell(rng.normal(3.0, 0.2, 20), "within", 1.0)["contradicted"]
    with pytest.raises(ValueError, match="tolerance"):
        cell(tight, "within", 0.0)
    with pytest.raises(ValueError, match="sense"):
        cell(tight, "smaller", 1.0)


def test_cells_without_two_realisations_are_not_graded_and_parts_combine():
    g = grade({"ok": [-3.0, -2.0, -2.5], "one run left": [math.nan, -1.0, math.nan]}, "below", 0.0)
    assert g["verdict"] == REPRODUCED and g["not_gradable"] == ["one run left"]
    assert grade({"none": [math.nan] * 3}, "below", 0.0)["verdict"] == NOT_CHECKABLE
    assert combine([REPRODUCED, REPRODUCED]) == REPRODUCED
    assert combine([REPRODUCED, NOT_REPRODUCED]) == PARTLY
    assert combine([NOT_REPRODUCED, NOT_REPRODUCED, NOT_CHECKABLE]) == NOT_REPRODUCED
    assert combine([NOT_CHECKABLE]) == NOT_CHECKABLE


# -- The study on synthetic runs ------------------------------------------------------------

#: Synthetic effects (fractions of passive): equal vertically, the design with the suspension
#: model 5 points lower laterally; every design made for the driven speed 3 points better.
FACTOR = {("coordinate", "hinf_susp"): 0.86, ("coordinate", "hinf_nosusp"): 0.86,
          ("antiphase", "hinf_susp"): 0.75, ("antiphase", "hinf_nosusp"): 0.80}


def fake_synthesis(spec, fmu_dir, out_dir, upstream=None):
    return {"fmu": "none", "gamma": 1.0, "V": spec["V"], "K_w2": spec["K_w2"]}


def fake_cosim(spec, fmu_dir, out_dir, upstream=None):
    """Metrics from the spec: the road's seed sets a level shared by every design (paired), the
    design scales it; seed 2 of the design without the suspension model at 33.3 m/s fails."""
    s = spec["scenario"]
    design, phase, seed, speed = s["design"], s["road"]["phase"], s["road"]["seed"], s["speed"]
    if (design, seed, speed, phase) == ("hinf_nosusp", 2, 33.3, "antiphase") and spec["synthesis"] is None:
        raise RuntimeError("this run fails")
    level = (0.6 if phase == "coordinate" else 0.4) * (1 + 0.1 * math.sin(seed)) * math.sqrt(speed / 16.7)
    factor = FACTOR.get((phase, design), 1.0) - (0.03 if spec["synthesis"] and upstream["result"]["V"] == speed
                                                 and design != "passive" else 0.0)
    if s["plant"]["C_f"] != 2000.0:              # Fig. 8: the paper's damping point the lowest
        factor += 0.02
    x = level * factor * (1 + 0.001 * seed)      # a little noise, the same for every design
    return {MAIN[phase]: x, "az_rms": x, "ay_rms": x}


def test_the_claims_on_synthetic_runs_and_a_failed_run_isolated(tmp_path, client, monkeypatch):
    monkeypatch.setitem(studies.TASKS, "cosim", fake_cosim)
    monkeypatch.setitem(studies.TASKS, "synthesis", fake_synthesis)
    study = Robustness().quick()
    doc = run_study(study, tmp_path, client, "unused", quick=True, progress=False)
    assert doc["complete"] and doc["runs"]["failed"] == 1 and doc["runs"]["ok"] == doc["runs"]["total"] - 1
    assert doc["failures"][0]["error"]["message"] == "this run fails"
    claims = doc["results"]["claims"]
    c4 = claims["C4"]["parts"]
    failed_cell = c4["antiphase: hinf_nosusp / passive − 1 (Wd a_y, %)"]["cells"]["33.3 m/s"]
    # Not the failed run: at 33.3 m/s the claims use the design made for 33.3 m/s, which ran.
    assert failed_cell["n"] == 3
    fig10 = claims["Fig10b"]["parts"]["antiphase: hinf_nosusp made for V − made for 16.7 (ay_wd_rms, % of passive)"]
    assert fig10["cells"]["33.3 m/s"]["n"] == 2 and fig10["verdict"] == REPRODUCED
    assert claims["C1"]["verdict"] == REPRODUCED                     # equal vertically
    assert claims["C4"]["verdict"] == REPRODUCED                     # both lower, with < without
    assert claims["C5"]["verdict"] == PARTLY                         # lateral yes, vertical equal
    assert claims["Fig10b"]["verdict"] == REPRODUCED and claims["Fig8"]["verdict"] == REPRODUCED
    # The shipped designs driven at 33.3 m/s: the failed run is that realisation's, left out there only.
    shipped = claims["C4_shipped"]["parts"]["antiphase: (hinf_susp − hinf_nosusp) / passive (Wd a_y, %)"]["cells"]
    assert (shipped["16.7 m/s"]["n"], shipped["33.3 m/s"]["n"]) == (3, 2)
    fig14 = claims["Fig14b"]["parts"]
    chosen = next(iter(fig14.values()))["cells"]
    assert chosen["chosen (4000 vs 6000)"]["mean"] == pytest.approx(-100 * 0.05 / 1.0, rel=1e-9)
    # The failed run's realisation drops out of the table cell of that design only.
    rows = doc["results"]["tables"]["antiphase"]["33.3"]
    assert rows["hinf_nosusp"]["ay_wd_rms"]["n"] == 2 and rows["hinf_susp"]["ay_wd_rms"]["n"] == 3
    assert set(rows) == set(study.designs) | {"hinf_susp@33.3", "hinf_nosusp@33.3"}
    assert "this run fails" in (tmp_path / "summary.md").read_text()


# -- The quick study through the FMUs ---------------------------------------------------------

def test_robustness_quick_runs_through_the_fmus_and_resumes(tmp_path, fmu_dir, client):
    study = Robustness().quick()
    doc = run_study(study, tmp_path, client, fmu_dir, quick=True, progress=False)
    assert doc["complete"] and doc["runs"]["failed"] == 0 and doc["runs"]["executed"] == doc["runs"]["total"]
    store = RunStore(tmp_path)
    assert all(store.get(s)["status"] == OK for s in study.runs())
    # The road option reaches the Road FMU: the same seed with random amplitudes is another road.
    one = dict(phase="coordinate", seed=1, speed=16.7)
    random, fixed = store.get(study.spec("passive", **one)), store.get(study.spec("passive", **one, amplitudes="fixed"))
    assert random["spec"]["scenario"]["road"]["amplitudes"] == "random"
    assert random["result"]["az_wk_rms"] != pytest.approx(fixed["result"]["az_wk_rms"], rel=1e-3)
    # Physics: the road's temporal PSD grows with V, so passive comfort is worse at 33.3 m/s in
    # every realisation; the H-infinity designs lower Wk a_z below passive in every one.
    tables = doc["results"]["tables"]["coordinate"]
    assert tables["33.3"]["passive"]["az_wk_rms"]["mean"] > 1.2 * tables["16.7"]["passive"]["az_wk_rms"]["mean"]
    for d in ("hinf_susp", "hinf_nosusp"):
        assert tables["16.7"][d]["az_wk_rms"]["vs_passive"]["fraction"] == 1.0
    assert (tmp_path / "robustness_speeds.png").stat().st_size > 0
    assert set(doc["results"]["claims"]) == {"C1", "C4", "C5", "C4_shipped", "C5_shipped", "Fig14b", "Fig10b", "Fig8"}

    again = run_study(study, tmp_path, client, fmu_dir, quick=True, progress=False)
    assert (again["runs"]["reused"], again["runs"]["executed"]) == (doc["runs"]["total"], 0)
    assert again["results"] == doc["results"]
