"""Same design in any state basis (semiactive.equivalence), and build_fmu.update_designs's
"no churn" decision made by it: a fresh synthesis on another BLAS or processor is the shipped
controller with states of the opposite sign, not other entries to ship."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from semiactive import equivalence
from semiactive.controller import DiscreteController
from semiactive.domain import MATRIX_DESIGNS

import build_fmu

DESIGNS_DIR = Path(__file__).resolve().parents[1] / "fmu_src" / "designs"


def _shipped(name: str) -> DiscreteController:
    return DiscreteController.load(DESIGNS_DIR / f"{name}.npz")


def _in_basis(c: DiscreteController, T: np.ndarray) -> DiscreteController:
    """``c`` in the state basis x' = T^-1 x (T orthogonal): A' = T' A T, B' = T' B, C' = C T."""
    return replace(c, A=T.T @ c.A @ T, B=T.T @ c.B, C=c.C @ T, A_c=T.T @ c.A_c @ T, B_c=T.T @ c.B_c, C_c=c.C_c @ T)


def _sign_flips(n: int, seed: int) -> np.ndarray:
    """A diagonal of +-1 with about half the states flipped: what another LAPACK was seen to give."""
    return np.diag(np.where(np.random.default_rng(seed).random(n) < 0.5, -1.0, 1.0))


@pytest.mark.parametrize("name", MATRIX_DESIGNS)
def test_a_design_in_another_state_basis_is_the_same_design(name):
    c = _shipped(name)
    rotation, _ = np.linalg.qr(np.random.default_rng(1).normal(size=(c.order, c.order)))
    for T in (_sign_flips(c.order, 0), rotation):
        other = _in_basis(c, T)
        assert not np.allclose(other.A, c.A, rtol=1e-9)       # entry by entry: another controller
        assert not other.same_as(c)
        d = equivalence.differences(other, c)
        assert equivalence.same_design(other, c), d
        assert d["gamma"] == d["gamma_opt"] == 0.0             # data, carried over as they are


def test_another_design_is_not_the_same_design():
    c = _shipped("hinf_susp")
    assert equivalence.same_design(c, c) and c.same_as(c)
    # gamma off by 10 x GAMMA_RTOL (a bisection step taken the other way gives 5e-4)
    assert not equivalence.same_design(replace(c, gamma=c.gamma * (1 + 10 * equivalence.GAMMA_RTOL)), c)
    assert not equivalence.same_design(replace(c, gamma_opt=c.gamma_opt * (1 + 10 * equivalence.GAMMA_RTOL)), c)
    # One gain 1e-6 larger: the transfer function moves by more than RESPONSE_RTOL of its peak.
    B = c.B.copy()
    i, j = np.unravel_index(np.argmax(np.abs(B)), B.shape)
    B[i, j] *= 1 + 1e-6
    assert not equivalence.same_design(replace(c, B=B), c)
    B_c = c.B_c.copy()
    B_c[i, j] *= 1 + 1e-6
    assert not equivalence.same_design(replace(c, B_c=B_c), c)       # the continuous controller too
    for name in ("K_w2", "V", "dt"):                                  # the data: exactly
        value = getattr(c, name)
        assert not equivalence.same_design(replace(c, **{name: np.nextafter(value, np.inf)}), c), name
    assert not equivalence.same_design(_shipped("hinf_nosusp"), c)
    assert not equivalence.same_design(_shipped("hinf_susp_reduced"), c)           # another order


def test_the_response_is_the_controllers_at_its_frequencies():
    # A first-order controller x+ = a x + b y, u = c x + d y: H(z) = d + c b / (z - a).
    one = np.ones((1, 1))
    k = DiscreteController(A=0.5 * one, B=2.0 * one, C=3.0 * one, D=4.0 * one, A_c=-one, B_c=one, C_c=one, D_c=0 * one,
                           dt=1e-3, design="toy", gamma=1.0, gamma_opt=1.0, K_w2=0.0, V=16.7)
    f = np.array([0.0, 100.0, 500.0])
    z = np.exp(2j * np.pi * f * 1e-3)
    np.testing.assert_allclose(equivalence.frequency_response(k, f)[:, 0, 0], 4.0 + 6.0 / (z - 0.5), rtol=1e-14)
    s = 2j * np.pi * f
    np.testing.assert_allclose(equivalence.frequency_response(k, f, continuous=True)[:, 0, 0], 1.0 / (s + 1.0),
                               rtol=1e-14)


@pytest.fixture()
def designs_copy(tmp_path, monkeypatch):
    """build_fmu.DESIGNS_DIR as a copy of the shipped designs."""
    pytest.importorskip("slycot")          # update_designs imports semiactive.balanced_truncation
    folder = tmp_path / "designs"
    folder.mkdir()
    for path in DESIGNS_DIR.iterdir():
        (folder / path.name).write_bytes(path.read_bytes())
    monkeypatch.setattr(build_fmu, "DESIGNS_DIR", folder)
    return folder


def test_update_designs_keeps_a_shipped_design_it_synthesises_in_another_basis(designs_copy, monkeypatch):
    from semiactive import balanced_truncation

    before = {p.name: p.read_bytes() for p in designs_copy.glob("*.npz")}
    changed = "hinf_nosusp"

    def matrix_design(name, cache):       # the synthesis of another machine: signs flipped
        c = _shipped(name)
        c = _in_basis(c, _sign_flips(c.order, 2))
        return replace(c, gamma=c.gamma * 1.001) if name == changed else c
    monkeypatch.setattr(balanced_truncation, "matrix_design", matrix_design)
    keys = build_fmu.update_designs(cache=designs_copy / "unused")
    assert set(keys) == set(MATRIX_DESIGNS)
    after = {p.name: p.read_bytes() for p in designs_copy.glob("*.npz")}
    assert {n for n in after if after[n] != before[n]} == {f"{changed}.npz"}      # only the real change
    written = DiscreteController.load(designs_copy / f"{changed}.npz")
    assert written.same_as(matrix_design(changed, None))
