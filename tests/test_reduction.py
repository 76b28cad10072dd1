"""Balanced truncation of the H-infinity controllers (semiactive.balanced_truncation) and the shipped
reduced designs: order, stability, balanced-truncation theory, closed-loop comfort."""
from pathlib import Path

import numpy as np
import pytest

from semiactive import balanced_truncation, equivalence, synthesis
from semiactive.closed_loop import simulate_monolithic
from semiactive.controller import V_EPS, DiscreteController, HinfRuntime
from semiactive.domain import FADE_IN, MATRIX_DESIGNS, STEP
from semiactive.iso2631 import weighted_rms
from semiactive.parameters import PlantParams
from semiactive.plant import DiscretePlant
from semiactive.road import RoadInput, RoadProfile

DESIGNS_DIR = Path(__file__).resolve().parents[1] / "fmu_src" / "designs"
REDUCED = tuple(balanced_truncation.REDUCED)
#: Hz, frequencies of the transfer-function checks: 0.01 Hz (below every controller pole,
#: 0.05 Hz the slowest) to 500 Hz (Nyquist at 1 ms), log-spaced.
F_HZ = np.geomspace(0.01, 500.0, 400)


def _shipped(name: str) -> DiscreteController:
    """A design of fmu_src/designs, full or reduced."""
    return DiscreteController.load(DESIGNS_DIR / f"{name}.npz")


def _response(A, B, C, D, s) -> np.ndarray:
    """Frequency response (len(s), 4, 4) of a state-space model at the points s."""
    n = A.shape[0]
    X = np.linalg.solve(s[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (s.size, *B.shape)))
    return C @ X + D


def _continuous(c: DiscreteController) -> np.ndarray:
    return _response(c.A_c, c.B_c, c.C_c, c.D_c, 2j * np.pi * F_HZ)


def _discrete(c: DiscreteController) -> np.ndarray:
    return _response(c.A, c.B, c.C, c.D, np.exp(2j * np.pi * F_HZ * c.dt))


def _sigma_max(G) -> np.ndarray:
    return np.linalg.svd(G, compute_uv=False)[:, 0]


def _toy(poles_s, seed: int = 0) -> DiscreteController:
    """A 4-input, 4-output Tustin controller with the given real continuous poles (1/s)."""
    rng = np.random.default_rng(seed)
    n = len(poles_s)
    T = rng.normal(size=(n, n))
    A = T @ np.diag(poles_s) @ np.linalg.inv(T)
    B, C, D = rng.normal(size=(n, 4)), 100.0 * rng.normal(size=(4, n)), rng.normal(size=(4, 4))
    from scipy.signal import cont2discrete
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), STEP, method="bilinear")
    return DiscreteController(A=Ad, B=Bd, C=Cd, D=Dd, A_c=A, B_c=B, C_c=C, D_c=D, dt=STEP, design="toy",
                              gamma=1.0, gamma_opt=1.0, K_w2=0.0, V=16.7)


# --- the reduction -----------------------------------------------------------------------

@pytest.mark.parametrize("design", tuple(synthesis.DESIGNS))
@pytest.mark.parametrize("order", (4, 12, 24))
def test_truncation_keeps_the_leading_hankel_singular_values(design, order):
    # Balanced truncation: the reduced model is balanced with the first r Hankel singular
    # values of the full one (Moore 1981). Relative 1e-9: the gramians of the r-state model
    # are solved anew (seen: 4e-13).
    full = _shipped(design)
    hsv = balanced_truncation.hankel_singular_values(full)
    reduced = balanced_truncation.reduce(full, order)
    assert reduced.order == order and reduced.dt == STEP and reduced.discretisation == "tustin"
    np.testing.assert_allclose(balanced_truncation.hankel_singular_values(reduced), hsv[:order], rtol=1e-9)


@pytest.mark.parametrize("design", tuple(synthesis.DESIGNS))
@pytest.mark.parametrize("order", (4, 12, 24))
def test_truncation_error_is_within_twice_the_discarded_tail(design, order):
    # ||K - K_r||_inf <= 2 sum of the discarded Hankel singular values (Glover 1984, Enns
    # 1984), continuous; the bilinear transform maps the jw axis onto the unit circle, so
    # the same bound holds for the discrete designs. On a grid the maximum can only be
    # smaller than the supremum; 1e-9 relative for rounding.
    full = _shipped(design)
    reduced = balanced_truncation.reduce(full, order)
    bound = 2.0 * balanced_truncation.hankel_singular_values(full)[order:].sum()
    for response in (_continuous, _discrete):
        err = _sigma_max(response(full) - response(reduced)).max()
        assert err <= bound * (1 + 1e-9), response.__name__
    # The bound is not empty: the reduction changes the response by more than rounding.
    assert _sigma_max(_continuous(full) - _continuous(reduced)).max() > 1e-6 * _sigma_max(_continuous(full)).max()


@pytest.mark.parametrize("design", tuple(synthesis.DESIGNS))
def test_discrete_matrices_are_the_tustin_map_of_the_continuous_ones(design):
    # Tustin: H_d(e^{jw dt}) = H_c(2/dt tan(w dt / 2) j); 1e-8 relative of the peak gain
    # (two solves of 20-state systems).
    reduced = balanced_truncation.reduce(_shipped(design), 20)
    w = 2 * np.pi * F_HZ[F_HZ < 400.0]
    Hd = _response(reduced.A, reduced.B, reduced.C, reduced.D, np.exp(1j * w * STEP))
    Hc = _response(reduced.A_c, reduced.B_c, reduced.C_c, reduced.D_c, 2j / STEP * np.tan(w * STEP / 2))
    np.testing.assert_allclose(Hd, Hc, rtol=0, atol=1e-8 * np.abs(Hc).max())


def test_unstable_modes_are_kept_exactly():
    # AB09MD splits off the modes with Re s >= 0 and reduces the stable part only.
    toy = _toy([3.0, -1.0, -2.0, -5.0, -20.0, -50.0, -100.0, -300.0])
    reduced = balanced_truncation.reduce(toy, 4)
    s = np.linalg.eigvals(reduced.A_c)
    assert reduced.order == 4 and (s.real >= 0).sum() == 1
    assert np.min(np.abs(s - 3.0)) < 1e-9 * 3.0        # rounding of the Schur split
    assert balanced_truncation.check(reduced, toy)["unstable"] == 1
    with pytest.raises(balanced_truncation.ReductionError, match="unstable"):   # fewer states than unstable modes
        balanced_truncation.reduce(_toy([3.0, 2.0, -1.0, -2.0]), 1)
    with pytest.raises(balanced_truncation.ReductionError, match="1 unstable poles, the full design has 0"):
        balanced_truncation.check(reduced, _toy([-3.0, -1.0, -2.0, -5.0]))


@pytest.mark.parametrize("order, match", ((0, "not allowed"), (82, "not allowed"), (75, "minimal order")))
def test_orders_out_of_range_are_refused(order, match):
    with pytest.raises(balanced_truncation.ReductionError, match=match):
        balanced_truncation.reduce(_shipped("hinf_susp"), order)


def test_a_reduced_design_needs_its_own_full_design():
    with pytest.raises(balanced_truncation.ReductionError, match="reduces hinf_susp, not hinf_nosusp"):
        balanced_truncation.reduced_design("hinf_susp_reduced", _shipped("hinf_nosusp"))
    with pytest.raises(balanced_truncation.ReductionError, match="not a reduced design"):
        balanced_truncation.reduced_design("hinf_susp", _shipped("hinf_susp"))


# --- the shipped reduced designs --------------------------------------------------------

@pytest.mark.parametrize("name", REDUCED)
def test_shipped_reduced_designs_are_matrix_designs_of_their_order(name):
    spec = balanced_truncation.REDUCED[name]
    c = _shipped(name)
    assert name in MATRIX_DESIGNS and spec.full in MATRIX_DESIGNS
    assert c.design == name and c.order == spec.order < _shipped(spec.full).order
    assert c.dt == STEP and c.discretisation == "tustin"
    # The reduction of the shipped full design: the same design in any state basis (another
    # BLAS rounds the balancing differently and may flip the signs of balanced states).
    fresh = balanced_truncation.reduced_design(name, _shipped(spec.full))
    assert equivalence.same_design(c, fresh), equivalence.differences(c, fresh)


@pytest.mark.parametrize("name", REDUCED)
@pytest.mark.parametrize("use_suspension_model", (True, False))
def test_shipped_reduced_designs_are_stable_and_realisable(name, use_suspension_model):
    c = _shipped(name)
    s = np.linalg.eigvals(c.A_c)
    # As for the full designs (docs/controller.md §5): stable by itself, every pole slow
    # against the step, and the loop with the linear plant stable, discrete and continuous.
    assert s.real.max() < 0.0 and np.abs(np.linalg.eigvals(c.A)).max() < 1.0
    assert np.abs(s).max() * c.dt <= synthesis.MAX_POLE_DT
    p = PlantParams(use_suspension_model=use_suspension_model)
    assert np.abs(synthesis.closed_loop_poles(c, p)).max() < 1.0
    assert synthesis.closed_loop_poles(c, p, continuous=True).real.max() < 0.0


def _comfort(c: DiscreteController, phase: str, seed: int, duration: float = 20.0) -> float:
    p = PlantParams()
    road = RoadInput(RoadProfile.iso8608("C", seed), p.V, p.vehicle.wheelbase, phase, FADE_IN)
    runtime = HinfRuntime(c, p.damper.passive, p.damper.c_min, p.damper.c_max, V_EPS)
    out = simulate_monolithic(DiscretePlant(p, STEP), road, runtime, int(round(duration / STEP)))
    if phase == "coordinate":
        return weighted_rms(out["a_z"], STEP, "Wk", 1.0)
    return weighted_rms(out["a_y"], STEP, "Wd", 1.0)


@pytest.mark.slow
@pytest.mark.parametrize("name", REDUCED)
@pytest.mark.parametrize("phase", ("coordinate", "antiphase"))
def test_shipped_reduced_designs_keep_the_comfort_within_one_percent(name, phase):
    # The study `reduction` chose the order by 20 seeds per phase; here seeds 1..5: the
    # mean ratio reduced / full of the phase's metric (Wk a_z, Wd a_y) within 1 %.
    full, reduced = _shipped(balanced_truncation.REDUCED[name].full), _shipped(name)
    ratios = [_comfort(reduced, phase, seed) / _comfort(full, phase, seed) for seed in range(1, 6)]
    assert abs(np.mean(ratios) - 1) <= 0.01, ratios


@pytest.mark.slow          # a study: closed-loop runs of every order
def test_the_quick_study_tabulates_every_order_and_chooses_the_first_of_the_rest(tmp_path):
    from harness.studies.reduction import Reduction
    from harness.studies.study import run_study

    study = Reduction().quick()
    doc = run_study(study, tmp_path, None, tmp_path, quick=True)
    assert doc["complete"] and (tmp_path / "reduction_orders.png").read_bytes()[:4] == b"\x89PNG"
    summary = (tmp_path / "summary.md").read_text()
    tol = study.tolerance / 100
    for design, res in doc["results"].items():
        rows = {r["order"]: r for r in res["orders"]}
        assert list(rows) == list(study.orders) and f"## {design}" in summary
        for r in rows.values():
            # A row is stable exactly when the loop with the linear plant is.
            assert r["stable"] == (r.get("loop_max_abs_z", 2.0) < 1.0)
            if r["stable"]:
                cells = [r[a][k] for a in study.samples for k in ("az_wk_rms", "ay_wd_rms")]
                assert r["within"] == all(1 - tol <= c["ci95"][0] <= c["mean"] <= c["ci95"][1] <= 1 + tol
                                          for c in cells)
        # At 40 states the discarded Hankel singular values are < 1e-4 of sigma_1: the loop
        # is the full one's to 0.1 %, on every realisation of both samples.
        assert all(abs(rows[40][a][k]["worst"] - 1) < 1e-3 for a in study.samples for k in ("az_wk_rms", "ay_wd_rms"))
        # Chosen: the smallest order from which all larger ones are within.
        ok = [rows[o].get("within", False) for o in study.orders]
        first = next((o for i, o in enumerate(study.orders) if all(ok[i:])), None)
        assert res["chosen"] == first
        assert res["step_s"]["reduced"] > 0 and res["reduced"]["unstable"] == 0
