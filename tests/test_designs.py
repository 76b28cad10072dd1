"""The catalogue of the designs (semiactive.designs): the one list the FMUs, the harness and
the studies read the designs from, true to how each is built."""
import ast
import inspect
from pathlib import Path

import pytest

from semiactive import designs, domain, simple_laws
from semiactive.designs import CATALOGUE, Design
from semiactive.parameters import PlantParams

ROOT = Path(__file__).resolve().parents[1]


def test_the_domain_tuples_are_read_from_the_catalogue_unchanged():
    # The FMUs' ``design`` values and their order (HinfController's enumeration, the runs of compare).
    assert domain.DESIGNS == ("passive", "hinf_susp", "hinf_nosusp", "hinf_susp_reduced", "hinf_nosusp_reduced",
                              "skyhook", "sh_add")
    assert domain.MATRIX_DESIGNS == ("hinf_susp", "hinf_nosusp", "hinf_susp_reduced", "hinf_nosusp_reduced")
    assert domain.LAW_DESIGNS == ("skyhook", "sh_add")
    assert domain.DESIGNS == tuple(d.name for d in CATALOGUE)


def test_the_catalogue_needs_only_the_standard_library():
    """It ships in the controller FMU: no matplotlib, no harness, no numpy."""
    tree = ast.parse((ROOT / "fmu_src" / "semiactive" / "designs.py").read_text())
    imported = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level == 0}
    assert imported <= {"__future__", "dataclasses"}


def test_the_matrix_designs_are_what_the_synthesis_and_the_reduction_build():
    pytest.importorskip("control")
    from semiactive import balanced_truncation, synthesis
    for d in CATALOGUE:
        if d.kind != "matrix":
            continue
        full = d.reduced_from or d.name
        assert synthesis.DESIGNS[full].use_suspension_model is d.suspension_model, d.name
        assert (d.name in balanced_truncation.REDUCED) == (d.reduced_from is not None), d.name
        if d.reduced_from is not None:
            assert balanced_truncation.REDUCED[d.name].full == d.reduced_from
    assert set(synthesis.DESIGNS) == {d.name for d in CATALOGUE if d.kind == "matrix" and d.reduced_from is None}


def test_each_law_names_its_function_and_its_parameters():
    laws = [d for d in CATALOGUE if d.kind == "law"]
    assert sorted(p for d in laws for p in d.parameters) == sorted(simple_laws.PARAMETERS)
    for d in laws:
        build = getattr(simple_laws, d.law)
        assert list(inspect.signature(build).parameters)[4:] == list(d.parameters), d.name


def test_law_runtime_builds_each_law_from_its_entry():
    p = PlantParams().damper
    sky = simple_laws.law_runtime("skyhook", p.passive, 300.0, 4000.0, 1e-3, zeta_sky=0.5, f_cross=9.0)
    assert isinstance(sky, simple_laws.Skyhook) and sky.c_sky == simple_laws.skyhook_damping(0.5)
    add = simple_laws.law_runtime("sh_add", p.passive, 300.0, 4000.0, 1e-3, zeta_sky=0.5, f_cross=2.0)
    assert isinstance(add, simple_laws.ShAdd) and add.alpha2 == (2.0 * 3.141592653589793 * 2.0) ** 2
    assert simple_laws.law_runtime("skyhook", p.passive, 300.0, 4000.0, 1e-3).c_sky == simple_laws.skyhook_damping(
        simple_laws.ZETA_SKY)
    with pytest.raises(ValueError, match=r"^design 'hinf_susp' is not a law: skyhook or sh_add$"):
        simple_laws.law_runtime("hinf_susp", p.passive, 300.0, 4000.0, 1e-3)
    with pytest.raises(TypeError, match=r"no law parameter zeta; allowed: zeta_sky, f_cross"):
        simple_laws.law_runtime("skyhook", p.passive, 300.0, 4000.0, 1e-3, zeta=1.0)


def test_a_wrong_entry_is_refused_naming_the_design():
    with pytest.raises(ValueError, match=r"design 'x': kind = 'lqr'; allowed: passive, matrix, law"):
        Design("x", "x", "lqr")
    with pytest.raises(ValueError, match=r"design 'x': law is given for law designs only"):
        Design("x", "x", "law")


def test_compare_and_the_studies_draw_the_catalogue_s_styles():
    from harness import design_report
    from harness.studies import robustness
    assert design_report.STYLES is designs.STYLES and robustness.STYLES is designs.STYLES
    assert design_report.LABELS is designs.LABELS
    assert design_report.PLOTTED == ("passive", "hinf_susp", "hinf_nosusp", "skyhook", "sh_add")
    assert designs.STYLES["sh_add"] == {"color": "tab:orange", "linestyle": (0, (5, 2, 1, 2, 1, 2)), "lw": 0.9}
