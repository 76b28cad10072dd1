"""compare and the studies on a user's own system (an on-off skyhook FMU built with pythonfmu,
in a system file of the user's), and outputs that say what ran: a study refuses a system that
lacks what it needs, in one line; compare runs the user's component as a design; off the
paper's scenario no output says "Paper Fig. N" or grades the paper's claims (issue 19
items 1 and 2)."""
import json
import subprocess
import sys
import tomllib

import pytest

from semiactive.domain import DESIGNS

from harness import design_report as cmp
from harness.__main__ import main
from harness.definition.config import ConfigError
from harness.definition.scenario import Scenario
from harness.paths import SCENARIOS_DIR, SYSTEMS_DIR
from harness.studies import STUDIES
from harness.studies.store import run_key
from harness.studies.study import overriding, with_designs

ONOFF = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class OnOff(Fmi2Slave):
    """On-off skyhook: c_max where the damper pulls against the body's motion, else c_min."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.c_min, self.c_max = 300.0, 4000.0
        for name in ("c_min", "c_max"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))
        for i in range(1, 5):
            for name, causality in (("v_b", Fmi2Causality.input), ("v_s", Fmi2Causality.input),
                                    ("c_cmd", Fmi2Causality.output)):
                setattr(self, f"{name}{i}", 0.0)
                self.register_variable(Real(f"{name}{i}", causality=causality))

    def do_step(self, current_time, step_size):
        for i in range(1, 5):
            on = getattr(self, f"v_b{i}") * getattr(self, f"v_s{i}") > 0
            setattr(self, f"c_cmd{i}", self.c_max if on else self.c_min)
        return True
'''
CORNERS = range(1, 5)
#: class D, 25 m/s, the body 20 % heavier (Table 1: M_b = 1900 kg)
HEAVY_D25 = """system = "closed_loop"
design = "hinf_susp"
speed = 25.0
duration = 20.0

[road]
class = "D"

[plant]
use_suspension_model = true
M_b = 2280.0
"""


def _system(commands: bool) -> str:
    """Road, plant and the on-off law fed the plant's velocities; with ``commands`` its
    outputs command the dampers, without it only watches."""
    connections = [*(f'["road.z_r{i}", "plant.z_r{i}"]' for i in CORNERS),
                   *(f'["plant.{v}{i}", "onoff.{v}{i}"]' for v in ("v_b", "v_s") for i in CORNERS),
                   *(f'["onoff.c_cmd{i}", "plant.c_cmd{i}"]' for i in CORNERS if commands)]
    components = "".join(f'\n[[components]]\nname = "{n}"\nfmu = "{f}"\n'
                         for n, f in (("road", "Road.fmu"), ("plant", "VehiclePlant.fmu"), ("onoff", "OnOff.fmu")))
    return 'description = "my on-off skyhook"\nconnections = [\n  ' + ",\n  ".join(connections) + "\n]\n" + components


@pytest.fixture(scope="module")
def mine(tmp_path_factory):
    """A folder of the user's: OnOff.fmu (pythonfmu), my_onoff.toml (it commands the
    dampers), my_observer.toml (it only watches), heavy_D25.toml (a scenario)."""
    folder = tmp_path_factory.mktemp("mine")
    (folder / "OnOff.py").write_text(ONOFF)
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "OnOff.py", "-d", "."], cwd=folder,
                   check=True, capture_output=True)
    (folder / "my_onoff.toml").write_text(_system(commands=True))
    (folder / "my_observer.toml").write_text(_system(commands=False))
    (folder / "heavy_D25.toml").write_text(HEAVY_D25)
    (folder / "my_loop.toml").write_text((SYSTEMS_DIR / "closed_loop.toml").read_text())
    return folder


@pytest.fixture
def titles(monkeypatch):
    """The figures' titles compare draws, by figure."""
    seen = []
    real = cmp._png

    def png(fig):
        seen.append(fig.get_suptitle())
        return real(fig)
    monkeypatch.setattr(cmp, "_png", png)
    return seen


# -- Item 1: a study states what it needs of a system, and refuses one that lacks it ---------

def test_damping_refuses_a_system_whose_own_component_commands_the_dampers(mine, fmu_dir, tmp_path, caplog):
    """The issue's case: 20 runs of the user's controller reported as a passive damping grid."""
    out = tmp_path / "damping"
    code = main(["study", "damping", "--quick", "--set", f"system={mine / 'my_onoff.toml'}", "--fmus", str(fmu_dir),
                 "--out", str(out), "--no-progress"])
    assert code == 1 and not (out / "study.json").exists()
    [line] = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert "\n" not in line
    assert line.startswith(f"{mine / 'my_onoff.toml'}: system: study damping cannot run on it: its component onoff "
                           "commands the dampers")
    assert "allowed: a system with components road and plant whose dampers nothing commands but" in line


@pytest.mark.parametrize("name", ["kw2", "ablation", "robustness", "baselines"])
def test_the_studies_of_the_project_s_designs_refuse_a_system_without_its_controller(mine, name):
    study = STUDIES[name]().quick()
    with pytest.raises(ConfigError, match=rf"system: study {name} cannot run on it: the dampers are commanded by "
                                          r"onoff, not by the project's component 'controller'"):
        overriding(study, study.runs(), {"system": str(mine / "my_onoff.toml")})


@pytest.mark.parametrize("name, why", [("figures", "it runs no co-simulation"),
                                       ("frequency-response", "it runs no co-simulation"),
                                       ("reduction", "it runs no co-simulation"),
                                       ("comparison", "python -m harness compare --system FILE")])
def test_a_study_without_a_system_of_its_own_refuses_one_naming_the_key(mine, name, why):
    study = STUDIES[name]().quick()
    with pytest.raises(ConfigError, match=rf"^command line: system: study {name} has no scenario to set it in "
                                          rf"\(.*{why}"):
        overriding(study, study.runs(), {"system": str(mine / "my_onoff.toml")})


def test_a_system_with_the_project_s_controller_runs_the_project_s_studies_by_its_absolute_path(mine, monkeypatch):
    monkeypatch.chdir(mine)
    study = STUDIES["robustness"]().quick()
    apply = overriding(study, study.runs(), {"system": "my_loop.toml"})
    systems = {apply(spec)["scenario"]["system"] for spec in study.runs() if spec["kind"] == "cosim"}
    assert systems == {str(mine / "my_loop.toml")}


def test_what_a_shipped_system_offers_the_studies():
    loop, plain = (Scenario.from_data({"system": s}, "test") for s in ("closed_loop", "road_plant"))
    assert cmp.system_problem(loop, "passive") is None and cmp.system_problem(loop, "controller") is None
    assert cmp.system_problem(plain, "passive") is None
    assert "commanded by nothing" in cmp.system_problem(plain, "controller")


def test_damping_runs_on_a_user_system_whose_own_component_only_watches(mine, fmu_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(mine)
    out = tmp_path / "damping"
    assert main(["study", "damping", "--quick", "--system", "my_observer.toml", "--fmus", str(fmu_dir),
                 "--out", str(out), "--no-progress"]) == 0
    doc = json.loads((out / "study.json").read_text())
    assert doc["complete"] and doc["runs"]["ok"] == doc["runs"]["total"] == 20
    runs = [json.loads(p.read_text()) for p in (out / "runs").glob("*.json")]
    assert {r["spec"]["scenario"]["system"] for r in runs} == {str(mine / "my_observer.toml")}
    # A passive grid: the sum varies over it (the wrong run: within 1e-4 everywhere).
    total = [v for row in doc["results"]["sum"] for v in row]
    assert max(total) - min(total) > 0.01
    summary = (out / "summary.md").read_text()
    assert "**Not the study's paper scenario**: every co-simulation ran with `system` = my_observer.toml" in summary
    assert tomllib.loads((out / "study.toml").read_text())["overrides"] == {"system": "my_observer.toml"}


# -- compare on the user's system, with --designs ---------------------------------------------

def test_compare_runs_the_user_s_component_as_a_design_beside_the_project_s(mine, fmu_dir, tmp_path, titles):
    out = tmp_path / "compare"
    assert main(["compare", "--system", str(mine / "my_onoff.toml"), "--designs", "passive,onoff",
                 "--duration", "2", "--fmus", str(fmu_dir), "--out", str(out)]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert {road: list(by) for road, by in doc.items()} == {"coordinate": ["passive", "onoff"],
                                                            "antiphase": ["passive", "onoff"]}
    assert doc["coordinate"]["onoff"]["az_wk_rms"] != doc["coordinate"]["passive"]["az_wk_rms"]
    assert doc["coordinate"]["onoff"]["vs_passive_percent"]["az_wk_rms"] is not None
    assert all(v.startswith("not graded: not the paper's scenario") for v in
               doc["coordinate"]["passive"]["paper_claims"].values())
    recorded = tomllib.loads((out / "scenarios" / "coordinate_onoff.toml").read_text())
    assert recorded["system"] == str(mine / "my_onoff.toml") and "design" not in recorded
    assert tomllib.loads((out / "scenarios" / "coordinate_passive.toml").read_text())["system"] == "closed_loop"
    md = (out / "metrics.md").read_text()
    assert md.startswith("# Designs on both roads, not the paper's scenario (2 s, seed 1)")
    assert f"system closed_loop (passive); {mine / 'my_onoff.toml'} (onoff)" in md
    assert "Paper Fig." not in md and "Paper Sec." not in md and "| coordinate | onoff |" in md
    assert len(titles) == 4 and all(t.startswith("Not the paper's scenario: system=my_onoff.toml") for t in titles)


def test_compare_refuses_a_design_it_does_not_know_naming_what_it_has(mine, fmu_dir, tmp_path, caplog):
    assert main(["compare", "--system", str(mine / "my_onoff.toml"), "--designs", "passive,on_off",
                 "--fmus", str(fmu_dir), "--out", str(tmp_path / "c")]) == 1
    [line] = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert line == (f"--designs: on_off: no such design; allowed: the project's designs {', '.join(DESIGNS)} or "
                    f"a component of {mine / 'my_onoff.toml'} that commands the dampers: onoff")


# -- Item 2: the outputs say what ran -----------------------------------------------------------

def test_compare_off_the_paper_s_scenario_names_the_keys_and_grades_no_claim(mine, fmu_dir, tmp_path, titles):
    """The issue's case: heavy_D25.toml headed "Paper Sec. 4.2 ... (20 s, seed 1)", "Paper Fig. 16"."""
    out = tmp_path / "heavy"
    assert main(["compare", str(mine / "heavy_D25.toml"), "--duration", "2", "--designs",
                 "passive,hinf_susp,hinf_nosusp", "--fmus", str(fmu_dir), "--out", str(out)]) == 0
    md = (out / "metrics.md").read_text()
    assert md.startswith("# Designs on both roads, not the paper's scenario (2 s, seed 1)\n")
    assert ("Keys that differ from the paper's scenario: `plant.M_b` = 2280 (paper: 1900); `road.class` = D "
            "(paper: C); `speed` = 25 (paper: 16.7).") in md
    assert "ISO 8608 road class D" in md and "speed 25 m/s" in md
    assert "## The paper's claims: not graded" in md and "**reproduced**" not in md
    assert "Paper" not in md.replace("paper's", "").replace("paper:", "")
    assert len(titles) == 4 and all(t.startswith("Not the paper's scenario: plant.M_b=2280, road.class=D, speed=25\n"
                                                 "drawn as paper Fig. 1") for t in titles)
    doc = json.loads((out / "metrics.json").read_text())
    assert set(doc["antiphase"]["passive"]["paper_claims"].values()) == {
        "not graded: not the paper's scenario (plant.M_b=2280, road.class=D, speed=25)"}


def test_the_paper_s_scenario_is_the_paper_s_whatever_its_length_and_seed(fmu_dir):
    assert cmp.what_ran(cmp.scenarios(fmu_dir, 4.0, 3))["paper"]
    assert cmp.what_ran(cmp.scenarios(fmu_dir, designs=["passive", "hinf_susp"]))["differs"] == {}
    stiff = cmp.what_ran(cmp.scenarios(fmu_dir, overrides={"plant.K_f": 30000.0}))
    assert not stiff["paper"] and list(stiff["differs"]) == ["plant.K_f"]
    # A scenario file equal to the paper's is the paper's.
    assert cmp.what_ran(cmp.scenarios(fmu_dir, scenario=SCENARIOS_DIR / "paper_antiphase.toml"))["paper"]


def test_compare_on_the_paper_s_scenario_keeps_the_paper_s_labels(fmu_dir, tmp_path, titles):
    out = tmp_path / "paper"
    cmp.compare(out, fmu_dir, duration=2.0, seed=1)
    md = (out / "metrics.md").read_text()
    assert md.startswith("# Paper Sec. 4.2: designs on both roads (2 s, seed 1)\n\nISO 2631-1")
    assert "## The paper's claims\n" in md and "not the paper's" not in md
    assert [t.split(",")[0] for t in titles] == ["Paper Fig. 16"] * 2 + ["Paper Fig. 17", "Paper Fig. 18"]


def test_a_component_named_as_a_project_design_is_the_user_s_and_keyed_apart(mine, fmu_dir):
    (mine / "named.toml").write_text(_system(commands=True).replace("onoff", "skyhook"))
    runs = cmp.scenarios(fmu_dir, 2.0, system=mine / "named.toml", designs=["passive", "skyhook"])
    assert list(runs["coordinate"]) == ["passive", "skyhook_own"]
    assert runs["coordinate"]["skyhook_own"].system == str(mine / "named.toml")
    assert runs["coordinate"]["passive"].system == "closed_loop"


# -- --designs on the studies -------------------------------------------------------------------

def test_robustness_runs_the_designs_chosen_and_keeps_those_it_grades():
    study = STUDIES["robustness"]().quick()
    chosen = with_designs(study, ["hinf_nosusp", "passive", "hinf_susp"])
    assert chosen.designs == ("passive", "hinf_susp", "hinf_nosusp")
    keys = {run_key(spec) for spec in study.runs()}
    assert len(chosen.runs()) < len(study.runs()) and {run_key(spec) for spec in chosen.runs()} <= keys
    with pytest.raises(ConfigError, match=r"^--designs: passive,hinf_susp: study robustness grades the paper's "
                                          r"claims on hinf_nosusp; allowed: designs that include passive, "):
        with_designs(study, ["passive", "hinf_susp"])
    with pytest.raises(ConfigError, match=r"^--designs: hinf_sup: not a design of study robustness; allowed: "):
        with_designs(study, ["passive", "hinf_sup"])


def test_a_study_about_its_own_designs_refuses_designs_in_one_line(fmu_dir, tmp_path, caplog):
    assert main(["study", "damping", "--quick", "--designs", "passive", "--fmus", str(fmu_dir),
                 "--out", str(tmp_path / "d"), "--no-progress"]) == 1
    [line] = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert line == ("--designs: passive: study damping runs the designs it is about, not a choice; allowed: "
                    "--designs on compare and study robustness")


def test_the_damping_summary_states_the_road_and_speed_that_ran(fmu_dir, tmp_path):
    out = tmp_path / "damping"
    assert main(["study", "damping", "--quick", "--set", "road.class=D", "--set", "speed=25", "--fmus", str(fmu_dir),
                 "--out", str(out), "--no-progress"]) == 0
    summary = (out / "summary.md").read_text()
    assert "4 s at 25 m/s, ISO 8608 class D, seed 1" in summary and "class C" not in summary
    assert "every co-simulation ran with `road.class` = D; `speed` = 25" in summary


def test_the_baselines_summary_states_the_road_and_speed_that_ran(fmu_dir, tmp_path):
    out = tmp_path / "baselines"
    assert main(["study", "baselines", "--quick", "--set", "road.class=B", "--set", "speed=20", "--fmus",
                 str(fmu_dir), "--out", str(out), "--no-progress"]) == 0
    summary = (out / "summary.md").read_text()
    assert "ISO 8608 class B, 4 s at 20 m/s" in summary and "class C" not in summary
