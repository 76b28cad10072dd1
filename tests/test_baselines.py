"""The simple semi-active laws (semiactive.simple_laws): their sign conventions and branches,
the body-velocity estimator against the plant's own body velocity, the physics (a
skyhook damps the body), the FMU against the monolithic loop, and the baselines study."""
import json
import math

import numpy as np
import pytest
from distributed import Client
from scipy.signal import bilinear, butter, lfilter, sosfiltfilt

from semiactive import simple_laws
from semiactive.closed_loop import simulate_monolithic
from semiactive.controller import PassiveController
from semiactive.domain import DESIGNS, LAW_DESIGNS, STEP
from semiactive.parameters import PlantParams
from semiactive.plant import DiscretePlant
from semiactive.road import RoadInput, RoadProfile

from harness import runner
from harness.definition.scenario import Scenario
from harness.engine.fmu import Slave
from harness.studies import dask_client, run_study
from harness.studies.baselines import TUNING, Baselines, mean_ci
from harness.studies.store import run_key

P = PlantParams()
C_MIN, C_MAX = P.damper.c_min, P.damper.c_max


def law(design, **kw):
    return simple_laws.law_runtime(design, P.damper.passive, C_MIN, C_MAX, STEP, **kw)


def test_the_laws_are_designs_with_their_parameters_in_the_fmu():
    assert set(LAW_DESIGNS) == {"skyhook", "sh_add"} and set(LAW_DESIGNS) <= set(DESIGNS)
    assert set(TUNING.values()) == set(simple_laws.PARAMETERS)
    for default, (lo, hi), _, _ in simple_laws.PARAMETERS.values():
        assert lo < default < hi


def test_corner_masses_carry_the_body_by_the_lever_rule():
    m = np.array(P.vehicle.corner_body_masses)
    v = P.vehicle
    assert m.sum() == pytest.approx(v.M_b, rel=1e-12)
    assert 2 * m[0] * v.l_f == pytest.approx(2 * m[2] * v.l_r, rel=1e-12)      # moments about the CoG
    # c_sky = zeta x critical damping 2 sqrt(K m) of each corner's body mass.
    c = simple_laws.skyhook_damping(0.5)
    assert c[0] == c[1] and c[2] == c[3]
    assert c[0] == pytest.approx(0.5 * 2 * math.sqrt(v.K_f * m[0]), rel=1e-12)
    body, wheel = simple_laws.corner_frequencies(P)
    # The quarter car's body mode (1.2 Hz) and wheel hop (12 Hz) of docs/controller.md §2.
    assert np.all((1.1 < body) & (body < 1.4)) and np.all((11.0 < wheel) & (wheel < 13.0))
    assert simple_laws.crossover_hz(P) == pytest.approx(np.mean(np.sqrt(body * wheel)))


def test_skyhook_asks_for_the_sky_force_where_a_damper_can_give_it():
    sky = law("skyhook", zeta_sky=0.5)
    c_sky = sky.c_sky[0]
    # Body up, stroke extending: the damper pulls the body down, -c v_s = -c_sky v_b.
    v_b, v_s = 0.1, 0.5
    c = sky.law([v_b] * 4, [0.0] * 4, [v_s] * 4)[0]
    assert c == pytest.approx(c_sky * v_b / v_s) and -c * v_s == pytest.approx(-c_sky * v_b)
    # Same sign, the stroke slower: the coefficient the sky force needs is above c_max.
    assert sky.law([v_b] * 4, [0.0] * 4, [0.01] * 4)[0] == C_MAX
    # and faster: below c_min.
    assert sky.law([1e-4] * 4, [0.0] * 4, [v_s] * 4)[0] == C_MIN
    # Body up, stroke compressing: any damper force pushes the body up -> least damping.
    assert sky.law([v_b] * 4, [0.0] * 4, [-v_s] * 4)[0] == C_MIN
    assert sky.law([v_b] * 4, [0.0] * 4, [0.0] * 4)[0] == C_MIN
    # Above c_min the law's force on the body never pushes it along its velocity.
    rng = np.random.default_rng(0)
    for _ in range(200):
        vb, vs = rng.normal(0, 0.1, 4).tolist(), rng.normal(0, 0.2, 4).tolist()
        for c, b, s in zip(sky.law(vb, [0.0] * 4, vs), vb, vs):
            assert C_MIN <= c <= C_MAX and ((c - C_MIN) * -s * b <= 0.0)


def test_sh_add_is_skyhook_below_its_crossover_and_add_above():
    """On a body sinusoid v_b = V cos(phi), a_b = -2 pi f V sin(phi), the law's measure
    a_b^2 <= alpha^2 v_b^2 reads |tan(phi)| <= f_cross / f: below the crossover (f = f_cross / 4)
    the 2-state skyhook acts except within atan(4) of v_b's zeros (84 % of the time),
    above it (f = 4 f_cross) the ADD law acts except near a_b's zeros (84 %)."""
    f_cross = 2.0
    sh = law("sh_add", f_cross=f_cross)
    rng = np.random.default_rng(1)
    for f, branch in ((f_cross / 4, "skyhook"), (4 * f_cross, "add")):
        hits = 0
        for phi in rng.uniform(0, 2 * np.pi, 2000):
            v_b, a_b = 0.1 * math.cos(phi), -0.1 * 2 * np.pi * f * math.sin(phi)
            v_s = rng.normal(0, 0.2)
            c = sh.law([v_b], [a_b], [v_s])[0]
            assert c in (C_MIN, C_MAX)
            ratio = abs(math.tan(phi))
            if branch == "skyhook" and ratio < 0.99 * f_cross / f:
                assert c == (C_MAX if v_b * v_s > 0 else C_MIN)
                hits += 1
            elif branch == "add" and ratio > 1.01 * f_cross / f:
                assert c == (C_MAX if a_b * v_s > 0 else C_MIN)
                hits += 1
        assert hits > 0.8 * 2000, (branch, hits)
    # Velocity-dominated: skyhook's sign; acceleration-dominated: ADD's.
    assert sh.law([0.1], [0.1], [0.2]) == [C_MAX] and sh.law([0.1], [0.1], [-0.2]) == [C_MIN]
    assert sh.law([-0.01], [5.0], [0.2]) == [C_MAX] and sh.law([0.01], [-5.0], [0.2]) == [C_MIN]


def test_the_estimator_is_the_plants_body_velocity_in_the_body_band():
    """The leaky integral of the plant's a_z is its v_b high-passed at ESTIMATOR_HZ,
    s / (s + w_h): the same Tustin filter applied to the plant's own v_b gives the estimate
    to 1e-3 of its RMS (trapezoidal integration of a_z at 1 ms; a wrong sign or scale of
    a_z fails it). In 1-2 Hz that filter keeps >= 98 % of v_b and leads by <= 11.5 deg, so
    the band-passed estimate is v_b's within max |1 - H| = 0.2 (measured 0.15; the filter check
    1.2e-4)."""
    plant = DiscretePlant(P, STEP)
    road = RoadInput(RoadProfile.iso8608("C", seed=3), P.V, P.vehicle.wheelbase, "coordinate")
    out = simulate_monolithic(plant, road, PassiveController(P.damper.passive), 20000)
    estimator = simple_laws.BodyVelocityEstimator(simple_laws.ESTIMATOR_HZ, STEP)
    a_z = np.column_stack([out[f"a_z{i}"] for i in (1, 2, 3, 4)])
    v_hat = np.array([list(estimator.step(a)) for a in a_z])
    w_h = 2 * np.pi * simple_laws.ESTIMATOR_HZ
    b, a = bilinear([1.0, 0.0], [1.0, w_h], fs=1 / STEP)
    f = np.linspace(1.0, 2.0, 11)
    H = 2j * np.pi * f / (2j * np.pi * f + w_h)
    assert np.all(np.abs(H) >= 0.98) and np.all(np.angle(H, deg=True) <= 11.5)
    sos = butter(4, (1.0, 2.0), btype="bandpass", fs=1 / STEP, output="sos")
    skip = 2000
    for i in range(4):
        v_b = out[f"v_b{i + 1}"]
        hp = lfilter(b, a, v_b)
        assert np.sqrt(np.mean((v_hat[:, i] - hp) ** 2)) < 1e-3 * np.sqrt(np.mean(v_b ** 2))
        band_hat, band_b = (sosfiltfilt(sos, x)[skip:] for x in (v_hat[:, i], v_b))
        error = np.sqrt(np.mean((band_hat - band_b) ** 2) / np.mean(band_b ** 2))
        assert error <= np.abs(1 - H).max(), (i, error)


class _Bump:
    """A 5 cm (1 - cos) bump of 0.2 s under all four wheels at t = 0.2 s, then a flat road."""

    def heights(self, t):
        z = 0.025 * (1 - math.cos(2 * math.pi * (t - 0.2) / 0.2)) if 0.2 <= t <= 0.4 else 0.0
        return (z, z, z, z)


class _AntiSkyhook(simple_laws.Skyhook):
    """Skyhook with the body velocity's sign wrong: the force pushes the body along v_b."""

    def law(self, v_b, a_b, v_s):
        return super().law([-v for v in v_b], a_b, v_s)


def _body_velocity_rms_after_bump(controller) -> float:
    out = simulate_monolithic(DiscretePlant(P, STEP), _Bump(), controller, 4000)
    return float(np.sqrt(np.mean(out["dz_cg"][1000:] ** 2)))      # the free decay, 1-4 s


def test_skyhook_damps_the_body_more_than_passive_and_the_least_damping():
    """After a bump the body oscillates at its 1.2 Hz heave mode; skyhook takes energy
    out of it (the force opposes v_b) and decays fastest. Measured body heave velocity RMS
    over 1-4 s: skyhook 0.0050, passive 0.0313, constant c_min 0.174 m/s; the anti-skyhook
    law (v_b's sign wrong) 0.158, five times passive."""
    c_min = _body_velocity_rms_after_bump(PassiveController([C_MIN] * 4))
    passive = _body_velocity_rms_after_bump(PassiveController(P.damper.passive))
    sky = _body_velocity_rms_after_bump(law("skyhook"))
    anti_rms = _body_velocity_rms_after_bump(_AntiSkyhook(P.damper.passive, C_MIN, C_MAX, STEP,
                                                          simple_laws.skyhook_damping(simple_laws.ZETA_SKY)))
    assert sky < 0.6 * passive < passive < c_min, (sky, passive, c_min)
    assert anti_rms > 3 * passive, (anti_rms, passive)


@pytest.mark.parametrize("design", LAW_DESIGNS)
def test_runtime_state_restores_bit_for_bit(design):
    rng = np.random.default_rng(2)
    u = rng.normal(0, 1, (60, 8)).tolist()
    r = law(design)
    for row in u[:30]:
        r.step(row[:4], row[4:])
    state = r.state()
    first = [r.step(row[:4], row[4:]) for row in u[30:]]
    r.restore(state)
    again = [r.step(row[:4], row[4:]) for row in u[30:]]
    assert first == again
    fresh = law(design)
    fresh.restore(state)
    assert [fresh.step(row[:4], row[4:]) for row in u[30:]] == first
    # F_cmd is the damper force c_cmd v_s the law asks for (> 0 resisting extension).
    c, F = first[-1]
    assert F == [ci * vs for ci, vs in zip(c, u[-1][4:])]


@pytest.mark.parametrize("design", LAW_DESIGNS)
def test_the_fmu_state_of_a_law_repeats_its_steps(fmu_dir, design):
    """fmi2GetFMUstate after 30 steps, 30 more, fmi2SetFMUstate: the same 30 commands again,
    and in a fresh instance from the serialized state (the estimator's memory travels)."""
    path = fmu_dir / "HinfController.fmu"
    rng = np.random.default_rng(3)
    u = rng.normal(0, 1, (60, 8)).tolist()
    with Slave(path, "a") as a, Slave(path, "b") as b:
        for slave in (a, b):
            slave.instantiate(0.0, 1.0)
            slave.set_start_values({"design": design})
            slave.enter_initialization()
            slave.exit_initialization()
        inputs = a.vr(*(f"a_z{i}" for i in (1, 2, 3, 4)), *(f"v_s{i}" for i in (1, 2, 3, 4)))
        outputs = a.vr(*(f"c_cmd{i}" for i in (1, 2, 3, 4)), *(f"F_cmd{i}" for i in (1, 2, 3, 4)))

        def steps(slave, rows, k0):
            out = []
            for k, row in enumerate(rows, k0):
                slave.fmu.setReal(inputs, row)
                slave.do_step(k * STEP, STEP)
                out.append(slave.fmu.getReal(outputs))
            return out

        steps(a, u[:30], 0)
        state = a.fmu.getFMUstate()
        data = a.fmu.serializeFMUstate(state)
        first = steps(a, u[30:], 30)
        a.fmu.setFMUstate(state)
        a.fmu.freeFMUstate(state)
        assert steps(a, u[30:], 30) == first
        copy = b.fmu.deSerializeFMUstate(data)
        b.fmu.setFMUstate(copy)
        b.fmu.freeFMUstate(copy)
        assert steps(b, u[30:], 30) == first
        assert len({tuple(row[:4]) for row in first}) > 1          # the law acts


@pytest.mark.parametrize("design, value", (("skyhook", 0.5), ("sh_add", 2.0)))
def test_cosimulation_with_a_tuned_law_equals_the_monolithic_loop(fmu_dir, design, value):
    """The FMU and the reference loop run the law with the scenario's parameter, bit for
    bit (as tests/test_harness.py for the defaults), and the parameter changes the run."""
    key = f"controller.{TUNING[design]}"
    runs = {}
    for v in (None, value):
        data = {"design": design, "duration": 2.0, "road": {"phase": "coordinate"}}
        s = Scenario.from_data(data, "test")
        s = s if v is None else s.with_overrides({key: v})
        cosim, ref = runner.run(s, fmu_dir), runner.reference(s, fmu_dir)
        for name in ("plant.a_z", *(f"controller.{n}{i}" for n in ("c_cmd", "F_cmd") for i in (1, 2, 3, 4))):
            assert np.array_equal(cosim[name], ref[name]), name
        runs[v] = cosim["plant.a_z"]
    assert not np.array_equal(runs[None], runs[value])


@pytest.fixture(scope="module")
def client():
    with dask_client(workers=2) as c:
        yield c


def test_baselines_quick_sweeps_each_law_and_compares_on_the_same_roads(tmp_path, fmu_dir, client: Client):
    study = Baselines().quick()
    doc = run_study(study, tmp_path, client, fmu_dir, quick=True)
    assert doc["complete"] and doc["runs"]["failed"] == 0
    records = {r["key"]: r for r in (json.loads(p.read_text()) for p in (tmp_path / "runs").glob("*.json"))}
    r = doc["results"]
    for law_name, s in r["sweep"].items():
        values = list(study.grid[law_name])
        means = [row["criterion"][0] for row in s["rows"]]
        assert [row["value"] for row in s["rows"]] == values
        assert s["optimum"] == values[int(np.argmin(means))]
    # The criterion and the paired ratios, recomputed from the stored records.
    def metric(design, phase, seed, key):
        return records[run_key(study.spec(design, phase, seed))]["result"][key]

    crit = {d: [metric(d, "coordinate", s, "az_wk_rms") + metric(d, "antiphase", s, "ay_wd_rms") for s in study.seeds]
            for d in study.designs}
    for d in study.designs:
        assert r["designs"][d]["criterion"] == pytest.approx(list(mean_ci(crit[d])), rel=1e-12)
    ratio = [a / b for a, b in zip(crit["hinf_susp"], crit["skyhook"])]
    assert r["ratios"]["hinf_susp/skyhook"]["criterion"] == pytest.approx(list(mean_ci(ratio)), rel=1e-12)
    assert (tmp_path / "baselines_sweep.png").stat().st_size > 0
    assert "skyhook" in (tmp_path / "summary.md").read_text()
