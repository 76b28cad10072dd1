"""The catalogue of the metrics (harness.definition.metrics): every key a metrics.json holds
is in it, and in docs/cosimulation.md's table, which is its rendering; the metrics are
computed from it in its order; the engine knows none of them."""
import ast
import json
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from semiactive.parameters import PlantParams

from harness import runner
from harness.definition import metrics as catalogue
from harness.definition.metrics import CATALOGUE, COMPUTED, METRIC_SIGNALS, Metric, metrics
from harness.definition.scenario import Scenario
from harness.engine.results import NonFiniteError, Result, finite_metrics_of

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / catalogue.DOCS_FILE


def _docs_keys() -> list[str]:
    """The keys of the docs' table of metrics.json, read as a reader would: the first cell
    of each row between the markers."""
    text = DOCS.read_text(encoding="utf-8")
    table = text.split(catalogue.BEGIN)[1].split(catalogue.END)[0] if catalogue.BEGIN in text else text
    return re.findall(r"^\| `(\w+)` \|", table, flags=re.M)


def _crafted(n: int = 3001) -> Result:
    rng = np.random.default_rng(2)
    return Result(np.arange(n) * 1e-3, METRIC_SIGNALS, 1e-3 * rng.normal(size=(n, len(METRIC_SIGNALS))),
                  {"steps": n - 1})


def test_the_docs_table_is_the_catalogue_s_rendering():
    text = DOCS.read_text(encoding="utf-8")
    assert catalogue.docs_with_table(text, str(DOCS)) == text, (
        f"{catalogue.DOCS_FILE}'s table of the metrics.json keys differs from the catalogue "
        f"(harness/definition/metrics.py): regenerate it with `{catalogue.COMMAND}`")


def test_the_docs_table_without_its_markers_is_refused_naming_the_file():
    with pytest.raises(ValueError, match=r"^docs/x\.md: needs the lines '<!-- metrics table: begin"):
        catalogue.docs_with_table("# no table\n", "docs/x.md")


def test_a_run_s_metrics_json_holds_only_documented_keys_in_the_catalogue_s_order(fmu_dir, tmp_path):
    s = Scenario.from_data({"duration": 2.0, "design": "hinf_susp"}, "test")
    values = runner.write_outputs(runner.run(s, fmu_dir), s, tmp_path, fmu_dir)
    keys = list(json.loads((tmp_path / "metrics.json").read_text()))
    assert keys == list(values)
    assert not [k for k in keys if k not in _docs_keys()], "keys of metrics.json missing in the docs' table"
    order = list(catalogue.BY_KEY)
    assert keys == sorted(keys, key=order.index)


def test_the_metrics_are_the_catalogue_s_computed_ones_in_its_order():
    m = metrics(_crafted(), PlantParams())
    assert list(m) == [c.key for c in COMPUTED] + ["steps"]
    assert [c.key for c in CATALOGUE[:len(COMPUTED)]] == [c.key for c in COMPUTED]   # metrics.json's order
    # The signals, in the order the CSV's default columns have always had (Scenario.record).
    assert METRIC_SIGNALS == ("plant.a_z", "plant.a_y", "plant.phi",
                              *(f"plant.{s}{i}" for s in ("z_r", "z_b", "z_s") for i in (1, 2, 3, 4)))


def test_a_new_metric_is_one_entry(monkeypatch):
    peak = Metric("az_peak", "m/s²", "peak |a_z|", signals=("plant.a_z",),
                  value=lambda r: float(np.max(np.abs(r.result["plant.a_z"][r.skip:]))))
    monkeypatch.setattr(catalogue, "COMPUTED", (*COMPUTED, peak))
    r = _crafted()
    assert metrics(r, PlantParams())["az_peak"] == float(np.max(np.abs(r["plant.a_z"][1000:])))


def test_every_entry_says_unit_source_and_window_and_claims_of_docs_results():
    claims = set(re.findall(r"\bC[1-5]\b", (ROOT / "docs" / "results.md").read_text(encoding="utf-8")))
    for m in CATALOGUE:
        assert m.meaning and m.source in catalogue.SOURCES
        assert set(m.claims) <= claims
        assert (m.window == catalogue.AFTER_SKIP) == (m.source == "metric")
        assert m.weighting in (None, "Wk", "Wd")
    assert len(catalogue.BY_KEY) == len(CATALOGUE)
    with pytest.raises(ValueError, match="metric 'x': source = 'engine'; allowed: metric, run fact"):
        replace(CATALOGUE[0], key="x", source="engine")


def test_a_non_finite_metric_of_the_caller_s_function_fails_naming_it():
    with pytest.raises(NonFiniteError, match=r"metric peak = inf"):
        finite_metrics_of(_crafted(), lambda r: {"peak": float("inf"), "steps": 3})


def test_the_engine_imports_nothing_of_the_model_package():
    engine = ROOT / "harness" / "engine"
    found = []
    for path in sorted(engine.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            found += [f"{path.name}: {n}" for n in names if n.split(".")[0] == "semiactive"]
    assert not found, "the engine knows no paper: " + "; ".join(found)


def test_the_studies_columns_are_read_from_the_catalogue_with_their_labels():
    from harness.studies import reduction, robustness
    assert robustness.TABLE_METRICS["antiphase"] == (
        ("ay_wd_rms", "Wd a_y [m/s²]"), ("ay_meas_wd_rms", "Wd (a_y + g φ) [m/s²]"),
        ("tire_load_rms_front", "tire load RMS/static, front"), ("tire_load_rms_rear", "tire load RMS/static, rear"),
        ("tire_tension_fraction_any", "a tire in tension [% of time]"))
    assert robustness.LABEL == {"coordinate": "Wk a_z", "antiphase": "Wd a_y"}
    assert reduction.METRICS == {"coordinate": ("az_wk_rms", "a_z", "Wk"), "antiphase": ("ay_wd_rms", "a_y", "Wd")}
