"""docs/results.md says what its own rule allows: every verdict word printed next to an
interval is the word `harness.studies.verdicts` gives that interval, with the 1 % margin
(or a size of this project's, stated as such), and no threshold is called the paper's.

The full study outputs are not in the repository, so the words are checked against the
intervals the document prints with them (at their printed precision: an end that equals
the margin does not clear it). Checked: the ablation's two tables, the robustness study's
claim tables (✓ holds, ✗ reversed, no mark: not shown), the baselines' ratio table, and
in the prose every interval "x [lo, hi]" or "x ± h" followed within the clause by a
verdict word (a ratio: the claim "< 1", margin 0.01; an effect in %: "< 0", margin 1 %).
Every "reversed" of the document must be one of those checked words.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from harness.studies.ablation import LATERAL_SIZE, VERTICAL_SIZE
from harness.studies.verdicts import MARGIN_PERCENT, WORDS, word_of

DOC = Path(__file__).resolve().parents[1] / "docs" / "results.md"
NUM = r"[+−-]?\d+(?:\.\d+)?"
BRACKET = re.compile(rf"({NUM}) \[({NUM}), ({NUM})\]")
PLUSMINUS = re.compile(rf"({NUM}) ± ({NUM})")
WORD = "|".join(sorted(WORDS, key=len, reverse=True))


def _f(text: str) -> float:
    return float(text.replace("−", "-"))


def _section(text: str, heading: str) -> str:
    start = text.index(heading)
    end = text.find("\n## ", start + len(heading))
    return text[start:end if end > 0 else len(text)]


def _tables(text: str):
    """Each markdown table of ``text`` as (header cells, [row cells])."""
    tables, rows = [], []
    for line in text.splitlines() + [""]:
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows:
            if len(rows) > 2:
                tables.append((rows[0], rows[2:]))
            rows = []
    return tables


def _bare(word: str) -> str:
    return word.replace("*", "").strip()


def _word(low: float, high: float, sense: str, margin: float) -> str:
    """`word_of` at the printed precision (0.990 − 1 is the margin 0.01, not beyond it)."""
    return word_of(round(low, 9), round(high, 9), sense, margin)


def _ratio_word(low: float, high: float, margin: float) -> str:
    """The rule's word for the claim "ratio < 1" with ``margin`` (a fraction)."""
    return _word(low - 1, high - 1, "below", margin)


@pytest.fixture(scope="module")
def doc() -> str:
    return DOC.read_text(encoding="utf-8")


def test_the_ablation_tables_carry_the_rule_s_words(doc):
    tables = _tables(_section(doc, "## What the central claim depends on (ablation)"))
    lateral = next(t for t in tables if any(h.startswith("ratio with/without") for h in t[0]))
    head = lateral[0]
    ratio, claim = head.index(next(h for h in head if h.startswith("ratio"))), head.index("claim")
    size = head.index(next(h for h in head if h.startswith(f"≥ {100 * LATERAL_SIZE:g} %")))
    wrong = [] if "this project's" in head[size] else [f"the size's source is not stated: {head[size]!r}"]
    for row in lateral[1]:
        m = BRACKET.search(row[ratio])
        lo, hi = _f(m[2]), _f(m[3])
        for col, margin in ((claim, MARGIN_PERCENT / 100), (size, LATERAL_SIZE)):
            if _bare(row[col]) != _ratio_word(lo, hi, margin):
                wrong.append(f"{row[0]}: {row[ratio]} says {row[col]!r}, the rule {_ratio_word(lo, hi, margin)!r}")
    vertical = next(t for t in tables if t[0][-1].startswith(f"≥ {100 * VERTICAL_SIZE:g} %"))
    if "this project's" not in vertical[0][-1]:
        wrong.append(f"the size's source is not stated: {vertical[0][-1]!r}")
    for row in vertical[1]:
        words = [_bare(w) for w in row[-1].split("/")]
        for cell, word in zip(row[1:3], words):
            m = BRACKET.search(cell)
            rule = _ratio_word(_f(m[2]), _f(m[3]), VERTICAL_SIZE)
            if word != rule:
                wrong.append(f"{row[0]} (vertical): {cell} says {word!r}, the rule {rule!r}")
    assert not wrong, "\n".join(wrong)


def test_the_robustness_marks_are_the_rule_s(doc):
    section = _section(doc, "## Robustness")
    cell = re.compile(rf"([^:;]+): ({NUM}) \[({NUM}), ({NUM})\]( ✓| ✗)?")
    checked, wrong = 0, []
    for head, rows in _tables(section):
        if not head[0] == "claim":
            continue
        for row in rows:
            part = row[1]
            sense = "within" if "within ±" in part else "below" if "< −" in part else "above"
            margin = _f(re.search(rf"(?:within ±|< −|> \+)({NUM})", part)[1])
            assert margin == MARGIN_PERCENT, part
            for m in cell.finditer(row[2]):
                rule = _word(_f(m[3]), _f(m[4]), sense, margin)
                said = {" ✓": "holds", " ✗": "reversed", None: "not shown"}[m[5]]
                checked += 1
                if said != rule:
                    wrong.append(f"{part} {m[0].strip()}: marked {said!r}, the rule {rule!r}")
    assert checked > 50 and not wrong, "\n".join(wrong)


def test_the_baselines_ratios_carry_the_rule_s_words(doc):
    section = _section(doc, "## Simple semi-active laws")
    head, rows = next(t for t in _tables(section) if t[0][0] == "ratio")
    wrong = []
    for row in rows:
        for text in row[1:]:
            m = re.fullmatch(rf"({NUM}) ± ({NUM}), ({WORD})", _bare(text))
            if m is None:
                wrong.append(f"{row[0]}: {text!r} is not 'ratio ± half, word'")
                continue
            rule = _ratio_word(_f(m[1]) - _f(m[2]), _f(m[1]) + _f(m[2]), MARGIN_PERCENT / 100)
            if m[3] != rule:
                wrong.append(f"{row[0]}: {text} says {m[3]!r}, the rule {rule!r}")
    assert not wrong, "\n".join(wrong)


def _prose_pairs(doc: str):
    """(interval text, low, high, kind, word) of every interval in the prose followed in its
    clause by a verdict word; kind "ratio" or "percent"."""
    prose = " ".join(line.strip() for line in doc.splitlines() if not line.startswith("|"))
    pattern = re.compile(rf"(?:{BRACKET.pattern}|{PLUSMINUS.pattern})( %)?([^.;:\n]{{0,12}}?[,(]\s?)\**({WORD})\b")
    for m in pattern.finditer(prose):
        if m[1] is not None:
            low, high = _f(m[2]), _f(m[3])
        else:
            low, high = _f(m[4]) - _f(m[5]), _f(m[4]) + _f(m[5])
        kind = "percent" if m[6] or m[1 if m[1] else 4][0] in "+−-" else "ratio"
        yield m[0], low, high, kind, m[8]


def test_every_verdict_word_next_to_an_interval_in_the_prose_is_the_rule_s(doc):
    wrong = []
    for text, low, high, kind, word in _prose_pairs(doc):
        rule = (_ratio_word(low, high, MARGIN_PERCENT / 100) if kind == "ratio" else
                _word(low, high, "below", MARGIN_PERCENT))
        if word != rule:
            wrong.append(f"{text!r}: says {word!r}, the rule {rule!r}")
    assert not wrong, "\n".join(wrong)


def test_every_reversed_rests_on_an_interval_beyond_the_margin(doc):
    """"reversed" only as a checked word: in the ablation's and the baselines' tables, or in
    the prose next to its interval (besides "not reversed" and the rule's **reversed**)."""
    checked = [t for heading in ("## What the central claim depends on (ablation)", "## Simple semi-active laws")
               for t in _tables(_section(doc, heading))]
    in_checked = sum("reversed" in c for _, rows in checked for row in rows for c in row)
    in_tables = sum("reversed" in c for _, rows in _tables(doc) for row in rows for c in row)
    prose = " ".join(line.strip() for line in doc.splitlines() if not line.startswith("|"))
    said = len(re.findall(r"(?<!not )(?<!\*\*)\breversed\b", prose))
    in_pairs = sum(word == "reversed" for *_, word in _prose_pairs(doc))
    assert in_tables == in_checked, "a 'reversed' in a table whose words are not checked"
    assert said == in_pairs, f"{said} 'reversed' in the prose, {in_pairs} of them next to the interval they grade"


def test_no_threshold_is_called_the_paper_s(doc):
    """The paper states no size for its claims (/work/shared/seeds: "can reduce", "few
    difference"): a threshold is this project's choice and says so."""
    found = re.findall(r"paper's\W{0,3}(?:vertical claim\W{0,3})?(?:≥|>=|at least)\s?\d+ ?%", doc)
    assert not found, found
