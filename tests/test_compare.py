"""compare's outputs read without the code: labelled metrics.md with the change against
passive, "0 (by symmetry)" by the stated rule, the paper's claims, figures named by the
paper's figure numbers, and PSDs resolved to 0.05 Hz below 2 Hz."""
import json
import math

import numpy as np
import pytest

from semiactive.domain import DESIGNS, LAW_DESIGNS

from harness import design_report as cmp
from harness.definition.metrics import T_SKIP

DURATION = 6.0
PNG = b"\x89PNG\r\n\x1a\n"
VERDICT_WORDS = ("reproduced", "partly reproduced", "not reproduced", "not checkable")
pytestmark = pytest.mark.slow      # compare runs every design on both roads (docs/testing.md)


@pytest.fixture(scope="module")
def out(fmu_dir, tmp_path_factory):
    d = tmp_path_factory.mktemp("compare")
    returned = cmp.compare(d, fmu_dir, duration=DURATION, seed=1)
    return d, returned


def rows(md: str) -> tuple[list[str], list[list[str]]]:
    """The metrics table's header and its road rows, split into cells."""
    lines = md.splitlines()
    head = next(line for line in lines if line.startswith("| road | design |"))

    def split(line):
        return [c.strip() for c in line.strip().strip("|").split("|")]
    body = [split(line) for line in lines if line.startswith(("| coordinate |", "| antiphase |"))]
    return split(head), body


def number(cell: str) -> float:
    return float(cell.replace("−", "-").replace("%", "").strip())


def test_the_table_has_labelled_columns_and_the_change_against_passive(out):
    d, _ = out
    head, body = rows((d / "metrics.md").read_text())
    doc = json.loads((d / "metrics.json").read_text())
    for _, label, _ in cmp.METRICS:
        assert label in head and "[m/s²]" in label
    assert "Wk-weighted RMS of a_z [m/s²]" in head and "Wd-weighted RMS of a_y [m/s²]" in head
    assert not any(key in head for key in ("az_wk_rms", "ay_wd_rms", "az_rms", "ay_rms"))
    assert len(body) == 2 * len(DESIGNS)
    checked = 0
    for cells in body:
        road, design = cells[:2]
        m, p = doc[road][design], doc[road]["passive"]
        for key, label, _ in cmp.METRICS:
            i = head.index(label)
            value, change = cells[i], cells[i + 1]
            assert head[i + 1] == "vs passive"
            if value == cmp.ZERO_CELL or design == "passive":
                assert change == ""
                continue
            assert value == f"{m[key]:.4g}"                       # the computed value, as before
            assert abs(number(change) - 100 * (m[key] / p[key] - 1)) <= 0.05 + 1e-9
            assert m["vs_passive_percent"][key] == pytest.approx(100 * (m[key] / p[key] - 1))
            checked += 1
    assert checked >= 4          # both H-infinity designs, the metric each road excites


def test_zero_by_symmetry_exactly_where_the_rule_says(out):
    d, _ = out
    head, body = rows((d / "metrics.md").read_text())
    doc = json.loads((d / "metrics.json").read_text())
    zeros = set()
    for cells in body:
        road, design = cells[:2]
        other = "coordinate" if road == "antiphase" else "antiphase"
        for key, label, direction in cmp.METRICS:
            rule = ((road, direction) in {("antiphase", "vertical"), ("coordinate", "lateral")}
                    and abs(doc[road][design][key]) < 1e-9 * doc[other][design][key])
            assert (cells[head.index(label)] == "0 (by symmetry)") == rule, (road, design, key)
            assert (key in doc[road][design]["zero_by_symmetry"]) == rule
            if rule:
                zeros.add((road, key))
    # The physics: the antiphase road cancels the CoG heave, the coordinate road the lateral a_y.
    assert zeros == {("antiphase", "az_wk_rms"), ("antiphase", "az_rms"),
                     ("coordinate", "ay_wd_rms"), ("coordinate", "ay_rms")}


def test_a_real_non_zero_is_never_hidden():
    table = {"coordinate": {"passive": {"az_wk_rms": 0.6, "ay_wd_rms": 1e-15}},
             "antiphase": {"passive": {"az_wk_rms": 1e-3, "ay_wd_rms": 0.4}}}
    assert cmp.zero_by_symmetry(table, "coordinate", "passive", "ay_wd_rms")
    assert not cmp.zero_by_symmetry(table, "antiphase", "passive", "az_wk_rms")     # 1e-3 is real
    assert not cmp.zero_by_symmetry(table, "coordinate", "passive", "az_wk_rms")    # excited direction
    assert not cmp.zero_by_symmetry(table, "antiphase", "passive", "ay_wd_rms")


def test_metrics_json_keeps_its_keys_and_values(out):
    d, returned = out
    doc = json.loads((d / "metrics.json").read_text())
    assert list(doc) == ["coordinate", "antiphase"]
    for road, by_design in returned.items():
        assert list(doc[road]) == list(by_design)
        for design, m in by_design.items():
            assert {k: doc[road][design][k] for k in m} == json.loads(json.dumps(m))


def test_each_claim_has_a_verdict_in_the_paper_s_words(out):
    d, _ = out
    md = (d / "metrics.md").read_text()
    doc = json.loads((d / "metrics.json").read_text())
    verdicts = doc["antiphase"]["passive"]["paper_claims"]
    assert list(verdicts) == list(cmp.CLAIMS)
    for cid, verdict in verdicts.items():
        assert verdict.startswith(VERDICT_WORDS)
        assert f"| {cid} | {cmp.CLAIMS[cid]} |" in md and f"**{verdict}**" in md
    _, body = rows(md)
    assert all(cells[-1] == cmp.LAW_ANSWER if cells[1] in LAW_DESIGNS else cells[-1].endswith(cmp.ANSWERS[cells[0]])
               for cells in body)
    assert {cells[1] for cells in body} >= set(LAW_DESIGNS)


def test_the_figures_carry_the_paper_s_figure_numbers(out):
    d, _ = out
    for number in (16, 17, 18):
        name = cmp.FIGURES[number]
        assert name.startswith(f"fig{number}_")
        assert (d / name).read_bytes()[:8] == PNG
    assert (d / "fig16_time_histories_full.png").read_bytes()[:8] == PNG
    assert set(cmp.FIGURES.values()) == {"fig16_time_histories.png", "fig17_lissajous.png", "fig18_psd.png"}
    md = (d / "metrics.md").read_text()
    assert all(name in md for name in cmp.FIGURES.values())


def test_the_psd_resolves_0_05_hz_below_2_hz(out):
    d, _ = out
    doc = json.loads((d / "metrics.json").read_text())
    n = round((DURATION - T_SKIP) / 1e-3) + 1
    for road in doc:
        for m in doc[road].values():
            assert m["psd"] == cmp.psd_parameters(n, 1e-3)
            assert m["psd"]["low_bin_hz"] <= 0.05 and m["psd"]["split_hz"] >= 2.0
    # On a record long enough, the segment itself is 20 s: 0.05 Hz resolution, not only a grid.
    long = cmp.psd_parameters(30_000, 1e-3)
    assert long["low_nperseg"] == 20_000 and long["low_segment_s"] == pytest.approx(20.0)
    f, p = cmp.psd(np.random.default_rng(0).normal(size=n), 1e-3)
    low = f[f < 2.0]
    assert np.diff(low).max() <= 0.05 + 1e-12 and low.size >= 2.0 / 0.05 - 1
    assert np.all(np.diff(f) > 0) and np.isfinite(p).all()
    # White noise of unit variance at 1 kHz: PSD 2e-3 (one-sided), in both estimates.
    assert math.isclose(float(np.mean(p[(f > 2.0) & (f < 400.0)])), 2e-3, rel_tol=0.1)


def test_metrics_json_holds_only_the_catalogue_s_keys_in_its_order(out):
    from harness.definition.metrics import BY_KEY
    doc = json.loads((out[0] / "metrics.json").read_text())
    order = list(BY_KEY)
    for road, by_design in doc.items():
        for design, m in by_design.items():
            assert not [k for k in m if k not in BY_KEY], (road, design)
            assert list(m) == sorted(m, key=order.index), (road, design)
