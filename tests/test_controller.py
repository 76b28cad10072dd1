"""The H-infinity controller: synthesis, stability, runtime, converter and the paper's claims."""
import numpy as np
import pytest

from semiactive import balanced_truncation, equivalence, synthesis
from semiactive import controller as controller_module
from semiactive.closed_loop import simulate_monolithic
from semiactive.controller import DiscreteController, HinfRuntime, PassiveController, linear_bilinear
from semiactive.domain import MATRIX_DESIGNS
from semiactive.iso2631 import weighted_rms
from semiactive.parameters import PlantParams
from semiactive.plant import DiscretePlant
from semiactive.road import RoadInput, RoadProfile

DT = 1e-3                     # s, the exchange step of the paper (Sec. 3.4) and the FMUs
DESIGNS = tuple(synthesis.DESIGNS)
PLANTS = (True, False)        # plant variant: with / without the suspension model
DAMPER = PlantParams().damper
V_EPS = controller_module.V_EPS
LEAK_RATE = 2 * np.pi * synthesis.SHAPES.road_leak_hz   # 1/s, the road model's leaky integrator


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("controllers")


@pytest.fixture(scope="session")
def controllers(cache_dir):
    """Both designs, synthesised once per session through the cache."""
    return {d: synthesis.cached_design(d, cache_dir) for d in DESIGNS}


def _runtime(c: DiscreteController) -> HinfRuntime:
    return HinfRuntime(c, DAMPER.passive, DAMPER.c_min, DAMPER.c_max, V_EPS)


# --- synthesis -------------------------------------------------------------------------

@pytest.mark.parametrize("design", DESIGNS)
def test_gamma_is_finite_and_reported(controllers, design):
    c = controllers[design]
    assert np.isfinite(c.gamma) and c.gamma > 0
    # The controller is synthesised at GAMMA_MARGIN * gamma_opt; the bisection stops
    # within GAMMA_TOL, so the ratio is exact up to floating point.
    assert c.gamma == pytest.approx(synthesis.GAMMA_MARGIN * c.gamma_opt, rel=1e-12)
    assert c.K_w2 == synthesis.DESIGNS[design].K_w2
    assert c.dt == DT and c.design == design


def test_cache_hits_and_misses(controllers, cache_dir, monkeypatch):
    def no_synthesis(*args, **kwargs):
        raise AssertionError("synthesize called")
    monkeypatch.setattr(synthesis, "synthesize", no_synthesis)
    hit = synthesis.cached_design("hinf_susp", cache_dir)
    np.testing.assert_array_equal(hit.A, controllers["hinf_susp"].A)
    with pytest.raises(AssertionError, match="synthesize called"):   # another K_w2: a miss
        synthesis.cached_design("hinf_susp", cache_dir, K_w2=1234.0)


def test_unknown_design_is_refused():
    with pytest.raises(ValueError, match="hinf_susp"):
        synthesis.synthesize("lqr")


@pytest.mark.parametrize("design", DESIGNS)
@pytest.mark.parametrize("use_suspension_model", PLANTS)
def test_closed_loop_is_stable_discrete(controllers, design, use_suspension_model):
    z = synthesis.closed_loop_poles(controllers[design],
                                    PlantParams(use_suspension_model=use_suspension_model))
    # The slowest closed-loop mode is the controller's copy of the leaky road integrator,
    # s = -2 pi road_leak_hz = -0.314 1/s, i.e. |z| = exp(-0.314 dt); demanding half that
    # decay rate leaves room for rounding while still proving stability with a margin.
    assert np.abs(z).max() < np.exp(-0.5 * LEAK_RATE * DT)


@pytest.mark.parametrize("design", DESIGNS)
@pytest.mark.parametrize("use_suspension_model", PLANTS)
def test_closed_loop_is_stable_continuous(controllers, design, use_suspension_model):
    s = synthesis.closed_loop_poles(controllers[design],
                                    PlantParams(use_suspension_model=use_suspension_model),
                                    continuous=True)
    # Half the decay rate of the slowest mode, as in the discrete test.
    assert s.real.max() < -0.5 * LEAK_RATE


@pytest.mark.parametrize("design", DESIGNS)
def test_controller_poles_are_realisable_at_1khz(controllers, design):
    c = controllers[design]
    s = np.linalg.eigvals(c.A_c)
    # Criterion (docs/controller.md): the controller is stable by itself -- the
    # converter clips its force, so an unstable controller would drift open loop -- and
    # every pole is slow against the step, |s| dt <= MAX_POLE_DT, so the bilinear map
    # z = (1 + s dt/2)/(1 - s dt/2) stays close to exp(s dt).
    assert s.real.max() < 0.0
    assert np.abs(s).max() * c.dt <= synthesis.MAX_POLE_DT
    assert np.abs(np.linalg.eigvals(c.A)).max() < 1.0


# --- runtime ---------------------------------------------------------------------------

def test_save_load_round_trip_is_exact(controllers, tmp_path):
    c = controllers["hinf_susp"]
    c.save(tmp_path / "k.npz")
    back = DiscreteController.load(tmp_path / "k.npz")
    for name in ("A", "B", "C", "D", "A_c", "B_c", "C_c", "D_c"):
        np.testing.assert_array_equal(getattr(back, name), getattr(c, name))
    for name in ("dt", "design", "gamma", "gamma_opt", "K_w2", "V", "discretisation"):
        assert getattr(back, name) == getattr(c, name)
        assert type(getattr(back, name)) is type(getattr(c, name))


def test_runtime_step_is_the_state_space_formula(controllers):
    c = controllers["hinf_susp"]
    rt = _runtime(c)
    rng = np.random.default_rng(0)
    x = np.zeros(c.order)
    for _ in range(50):
        a_z, v_s = rng.normal(0, 1.0, 4), rng.normal(0, 0.2, 4)
        F = c.C @ x + c.D @ a_z
        x = c.A @ x + c.B @ a_z
        c_cmd, F_cmd = rt.step(a_z, v_s)
        # Same products in a different association order: a few ulp of |F| ~ 1e3 N.
        np.testing.assert_allclose(F_cmd, F, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(rt.x, x, rtol=1e-12, atol=1e-12)
        # The converter sees exactly the runtime's force command.
        np.testing.assert_array_equal(
            c_cmd, linear_bilinear(F_cmd, v_s, DAMPER.passive, DAMPER.c_min, DAMPER.c_max, V_EPS))


def test_passive_controller_commands_passive_damping():
    pc = PassiveController(DAMPER.passive)
    for c_cmd, F_cmd in (pc.output(), pc.step(np.ones(4), np.ones(4))):
        np.testing.assert_array_equal(c_cmd, DAMPER.passive)
        np.testing.assert_array_equal(F_cmd, 0.0)


# --- linear-bilinear converter ---------------------------------------------------------

def _random_commands(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    F = rng.normal(0, 2000, (n, 4)) * rng.choice([1e-3, 1, 10], (n, 4))
    v_s = rng.normal(0, 0.3, (n, 4)) * rng.choice([0, 1e-4, 1e-2, 1], (n, 4))  # incl. v_s = 0
    return F, v_s


def test_converter_stays_in_range_and_never_injects_energy():
    for F, v_s in zip(*_random_commands()):
        c = linear_bilinear(F, v_s, DAMPER.passive, DAMPER.c_min, DAMPER.c_max, V_EPS)
        assert np.all(c >= DAMPER.c_min) and np.all(c <= DAMPER.c_max)
        assert np.all((-c * v_s) * v_s <= 0.0)   # power into the body-wheel pair


def test_converter_realises_feasible_forces_exactly():
    F, v_s = _random_commands(seed=1)
    v_s = np.where(np.abs(v_s) < V_EPS, V_EPS, v_s)
    c_p = np.asarray(DAMPER.passive)
    for Fk, vk in zip(F, v_s):
        c = linear_bilinear(Fk, vk, c_p, DAMPER.c_min, DAMPER.c_max, V_EPS)
        feasible = (c > DAMPER.c_min) & (c < DAMPER.c_max)
        # Within range the force is exact up to rounding of F / v_s (relative 1e-12).
        np.testing.assert_allclose((-c * vk)[feasible], (-c_p * vk + Fk)[feasible],
                                   rtol=1e-12, atol=1e-9)


def test_converter_keeps_passive_damping_at_zero_stroke_velocity():
    c = linear_bilinear(np.array([5e3, -5e3, 0.0, 1e6]), np.zeros(4), DAMPER.passive,
                        DAMPER.c_min, DAMPER.c_max, V_EPS)
    np.testing.assert_array_equal(c, DAMPER.passive)


# --- the paper's claims (Sec. 4.2) -----------------------------------------------------

SEEDS = (1, 2, 3)
T_END = 20.0       # s of simulated road
T_SKIP = 1.0       # s dropped before the RMS: "after the first second"


def _metric(controller, phase, seed):
    p = PlantParams()   # the real vehicle always has the suspension model
    road = RoadInput(RoadProfile.iso8608("C", seed), p.V, p.vehicle.wheelbase, phase)
    out = simulate_monolithic(DiscretePlant(p, DT), road, controller, int(round(T_END / DT)))
    if phase == "coordinate":
        return weighted_rms(out["a_z"], DT, "Wk", T_SKIP)
    return weighted_rms(out["a_y"], DT, "Wd", T_SKIP)


@pytest.fixture(scope="session")
def claim_table(controllers):
    """Weighted RMS [m/s^2] by (controller, phase, seed)."""
    factories = {"passive": lambda: PassiveController(DAMPER.passive)}
    factories.update({d: (lambda c=c: _runtime(c)) for d, c in controllers.items()})
    return {(name, phase, seed): _metric(make(), phase, seed)
            for name, make in factories.items()
            for phase in ("coordinate", "antiphase") for seed in SEEDS}


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("design", DESIGNS)
def test_claim_vertical_comfort_on_coordinate_road(claim_table, design, seed):
    # Paper Sec. 4.2: both H-infinity designs reduce the vertical vibration: >= 10 %.
    ratio = claim_table[(design, "coordinate", seed)] / claim_table[("passive", "coordinate", seed)]
    assert ratio <= 0.90


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_claim_lateral_on_antiphase_road(claim_table, seed):
    # Paper Sec. 4.2: with the suspension model the lateral acceleration falls >= 10 %
    # below passive and >= 5 % below the design without it.
    susp = claim_table[("hinf_susp", "antiphase", seed)]
    assert susp / claim_table[("passive", "antiphase", seed)] <= 0.90
    assert susp / claim_table[("hinf_nosusp", "antiphase", seed)] <= 0.95


@pytest.mark.parametrize("design", DESIGNS)
def test_the_shipped_designs_are_this_codes_synthesis(controllers, design):
    """fmu_src/designs (what a default install's FMUs carry, build_fmu.py) holds the designs
    this code synthesises: made for its synthesis key, and the same controllers. Compared by
    what does not depend on the state basis (`semiactive.equivalence`: gamma and the transfer
    functions, to its tolerances), never entry by entry: another BLAS kernel, thread count or
    processor returns the same controller with states of the opposite sign."""
    import json
    from pathlib import Path

    designs = Path(__file__).resolve().parents[1] / "fmu_src" / "designs"
    keys = json.loads((designs / "designs.json").read_text())
    assert keys[design] == synthesis.design_key(synthesis.design_inputs(design)), \
        "the shipped design is stale: python build_fmu.py --update-designs"
    shipped, fresh = DiscreteController.load(designs / f"{design}.npz"), controllers[design]
    assert equivalence.same_design(shipped, fresh), equivalence.differences(shipped, fresh)


@pytest.mark.parametrize("name", tuple(balanced_truncation.REDUCED))
def test_the_shipped_reduced_designs_are_this_codes_reduction(controllers, name):
    """A reduced design in fmu_src/designs is keyed by its full design's synthesis key, the
    reduction code and its order (`balanced_truncation.reduced_key`), and is the reduction of this
    code's synthesis: the same design in any state basis (a balanced basis is defined up to
    the signs of its states, which another BLAS may flip), as for the full designs."""
    import json
    from pathlib import Path

    designs = Path(__file__).resolve().parents[1] / "fmu_src" / "designs"
    keys = json.loads((designs / "designs.json").read_text())
    assert set(keys) == set(MATRIX_DESIGNS)
    full_key = synthesis.design_key(synthesis.design_inputs(balanced_truncation.REDUCED[name].full))
    assert (keys[name] == balanced_truncation.reduced_key(name, full_key)
            == balanced_truncation.matrix_design_key(name)), \
        "the shipped reduced design is stale: python build_fmu.py --update-designs"
    shipped = DiscreteController.load(designs / f"{name}.npz")
    fresh = balanced_truncation.reduced_design(name, controllers[balanced_truncation.REDUCED[name].full])
    assert shipped.order == fresh.order == balanced_truncation.REDUCED[name].order
    assert equivalence.same_design(shipped, fresh), equivalence.differences(shipped, fresh)


def test_a_reduced_key_changes_with_its_full_design_and_order(monkeypatch):
    name = next(iter(balanced_truncation.REDUCED))
    key = balanced_truncation.reduced_key(name, "a" * 64)
    assert balanced_truncation.reduced_key(name, "b" * 64) != key
    spec = balanced_truncation.REDUCED[name]
    monkeypatch.setitem(balanced_truncation.REDUCED, name, balanced_truncation.Reduced(spec.full, spec.order + 1))
    assert balanced_truncation.reduced_key(name, "a" * 64) != key
