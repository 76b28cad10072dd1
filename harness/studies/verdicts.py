"""The verdict rule: a paper claim graded from its per-realisation values, stated once.

A claim is tested on a per-realisation *effect*: a paired difference or ratio − 1 (the
same road realisation for both sides), in % of a reference (passive, or the paper's
damping point), so that 0 is "no effect". It is tested in one or more *cells*, the
sub-ranges where it is checked (speeds, roads, K_w2 pairs, damping points). What the
claim says is its *sense*: ``"below"`` (the first side is lower: effect < 0), ``"above"``
(effect > 0) or ``"within"`` ("few difference": effect ≈ 0). The *margin* m is the
smallest effect that counts: an effect within ±m of the reference is "equal".
`MARGIN_PERCENT`, 1 % of the reference, is this project's choice (the paper states no size
for any of its claims): the tolerance of "equal" in the comparison's rules,
`harness.design_report.SAME_TOL_PERCENT`, so that two controllers cannot be both "equal" and
one "better" by the same numbers. A claim of a stated size ("at least 5 % lower") is the
same rule with that size as its margin; every such size in this project is its own choice
and is named so where it is used.

The rule (docs/results.md, "Robustness"):

- In a cell the claim **holds** when the 95 % confidence interval of the mean effect over
  the realisations (Student t, realisations independent) lies entirely beyond the margin
  on the claimed side: for "below" its upper end is below −m, for "above" its lower end
  above +m, for "within" the whole interval inside (−m, +m). "No effect" (and, for a
  difference, an effect too small to count) is then excluded at 95 %. The *opposite*
  holds (``contradicted``) when the interval lies beyond the margin on the other side
  (for "within": entirely outside ±m). A cell with fewer than two finite values (failed
  runs left out) is not gradable.
- **reproduced**: the claim holds in every gradable cell; **partly reproduced**: in some
  but not all (it holds only in a sub-range); **not reproduced**: in none; **not
  checkable**: no cell is gradable.
- A claim made of parts (e.g. "both designs lower a_y, the one with the suspension model
  more") is graded part by part and `combine`d: reproduced if every part is, not
  reproduced if no part holds anywhere, else partly reproduced.

No correction for the number of cells is made: each cell is a statement of its own,
graded at 95 %. Besides the verdict, each cell reports the fraction of realisations in
which the claim holds realisation by realisation (the effect beyond the margin on the
claimed side).

The word of a cell (`verdict_word`), the one every study summary and docs/results.md
print: **holds**; **reversed** (the opposite holds: the interval lies beyond the margin on
the other side); **not shown** (neither); **not gradable** (fewer than two values).
"""
from __future__ import annotations

import math
from typing import Iterable, Mapping

import numpy as np
from scipy.stats import t as student_t

from harness.design_report import SAME_TOL_PERCENT

REPRODUCED, PARTLY, NOT_REPRODUCED, NOT_CHECKABLE = ("reproduced", "partly reproduced", "not reproduced",
                                                     "not checkable")
SENSES = ("below", "above", "within")
LEVEL = 0.95
#: The margin m of every verdict, in % of the claim's reference: this project's choice (the
#: paper gives no size for its claims), the comparison's tolerance of "equal" (`SAME_TOL_PERCENT`).
MARGIN_PERCENT = SAME_TOL_PERCENT
#: The words of a cell (`verdict_word`).
HOLDS, REVERSED, NOT_SHOWN, NOT_GRADABLE = "holds", "reversed", "not shown", "not gradable"
WORDS = (HOLDS, REVERSED, NOT_SHOWN, NOT_GRADABLE)
#: The rule in one paragraph (for reports; the module docstring has it in full).
RULE = ("Each claim is a paired effect per realisation (the same road for both sides) in % of a reference, "
        "tested in cells (speeds, K_w2 pairs, damping points). In a cell it holds when the 95 % confidence "
        "interval of the mean effect (Student t over the realisations) lies entirely beyond the margin m on "
        "the claimed side (below −m, above +m; for a claim of few difference: inside ±m); m = 1 % of the "
        "reference, the tolerance of \"equal\" (this project's choice: the paper gives no size). The opposite "
        "beyond the margin: reversed; neither: not shown. Reproduced: it holds in every gradable cell; partly "
        "reproduced: in some but not all (a sub-range); not reproduced: in none; not checkable: no cell has "
        "two realisations. A claim of several parts: reproduced if every part is, not reproduced if no part "
        "holds anywhere, else partly reproduced.")


def mean_halfwidth(values, axis: int = 0, level: float = LEVEL):
    """The mean over realisations (along ``axis``) and the half-width of its Student-t
    confidence interval (NaN for fewer than two realisations): the one interval of every
    study (realisations independent)."""
    x = np.asarray(values, dtype=float)
    n, mean = x.shape[axis], x.mean(axis=axis)
    if n < 2:
        return mean, np.nan * mean
    return mean, student_t.ppf(0.5 + level / 2, n - 1) * x.std(axis=axis, ddof=1) / np.sqrt(n)


def mean_ci(values, level: float = LEVEL) -> tuple[float, float, float, int]:
    """(mean, low, high, n) of the finite ``values``: the mean and its Student-t interval
    (NaN bounds for fewer than two values)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan, 0
    mean, half = (float(v) for v in mean_halfwidth(x, level=level))
    return mean, mean - half, mean + half, int(x.size)


def _beyond(x, sense: str, margin: float):
    """Whether ``x`` (array or scalar) is beyond the margin on the claimed side."""
    if sense == "below":
        return x < -margin
    if sense == "above":
        return x > margin
    return np.abs(x) < margin


def _judge(low: float, high: float, sense: str, margin: float) -> tuple[bool, bool]:
    """(holds, contradicted) of the interval [low, high] of an effect by the rule."""
    if sense == "below":
        holds, contra = high < -margin, low > margin
    elif sense == "above":
        holds, contra = low > margin, high < -margin
    else:
        holds, contra = -margin < low and high < margin, low >= margin or high <= -margin
    return bool(holds), bool(contra)


def cell(values, sense: str, margin: float, level: float = LEVEL) -> dict:
    """The claim in one cell: ``mean``, ``low``, ``high`` (the interval), ``n``,
    ``fraction`` (of the realisations in which the effect is beyond the margin on the
    claimed side), ``holds`` (the rule; None if not gradable) and ``contradicted`` (the
    opposite holds)."""
    if sense not in SENSES:
        raise ValueError(f"sense {sense!r} is not one of {', '.join(SENSES)}")
    if margin < 0 or sense == "within" and not margin > 0:
        raise ValueError(f"margin {margin!r}: needs >= 0, and > 0 (a tolerance) for 'within'")
    mean, low, high, n = mean_ci(values, level)
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    out = {"mean": mean, "low": low, "high": high, "n": n,
           "fraction": float(np.mean(_beyond(x, sense, margin))) if n else math.nan}
    if n < 2:
        return {**out, "holds": None, "contradicted": None}
    holds, contra = _judge(low, high, sense, margin)
    return {**out, "holds": holds, "contradicted": contra}


def verdict_word(c: Mapping) -> str:
    """The word of a `cell` by the rule: "holds", "reversed" (the opposite holds), "not shown"
    or "not gradable" (fewer than two values)."""
    if c["holds"] is None:
        return NOT_GRADABLE
    return HOLDS if c["holds"] else REVERSED if c["contradicted"] else NOT_SHOWN


def word_of(low: float, high: float, sense: str, margin: float) -> str:
    """`verdict_word` of an interval already computed (e.g. printed: "0.909 [0.897, 0.921]"),
    as an effect around 0 (a ratio: pass ratio − 1) in the margin's unit."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return NOT_GRADABLE
    return verdict_word(dict(zip(("holds", "contradicted"), _judge(low, high, sense, margin))))


def shifted_cell(values, reference: float, sense: str = "below", margin: float = MARGIN_PERCENT / 100,
                 level: float = LEVEL) -> dict:
    """`cell` of the effect ``values − reference`` (e.g. a ratio against 1, margin 0.01 = 1 %),
    its ``mean``, ``low``, ``high`` given back in the values' terms, with ``reference``,
    ``margin`` and ``word`` (`verdict_word`)."""
    c = cell(np.asarray(values, dtype=float) - reference, sense, margin, level)
    return {**c, "mean": c["mean"] + reference, "low": c["low"] + reference, "high": c["high"] + reference,
            "reference": reference, "margin": margin, "word": verdict_word(c)}


def grade(cells: Mapping[str, Iterable[float]], sense: str, margin: float, level: float = LEVEL) -> dict:
    """Grade a claim from its per-realisation effects in each cell (sub-range) by the rule
    of this module.

    Parameters
    ----------
    cells : mapping
        Cell label (e.g. "16.7 m/s") -> the effect in each realisation (NaN: a failed run).
    sense : {"below", "above", "within"}
    margin : float
        The smallest effect that counts (the tolerance of "within"), in the effects' unit.

    Returns
    -------
    dict
        ``verdict``, ``sense``, ``margin``; ``cells``: {label: `cell`}; ``holds_in`` and
        ``not_gradable``: the labels where the claim holds and those without enough values.
    """
    stats = {label: cell(values, sense, margin, level) for label, values in cells.items()}
    gradable = [k for k, s in stats.items() if s["holds"] is not None]
    holds = [k for k in gradable if stats[k]["holds"]]
    if not gradable:
        verdict = NOT_CHECKABLE
    elif len(holds) == len(gradable):
        verdict = REPRODUCED
    else:
        verdict = PARTLY if holds else NOT_REPRODUCED
    return {"verdict": verdict, "sense": sense, "margin": margin, "cells": stats, "holds_in": holds,
            "not_gradable": [k for k in stats if k not in gradable]}


def combine(verdicts: Iterable[str]) -> str:
    """The verdict of a claim made of parts, from the parts' verdicts (not checkable parts
    left out)."""
    known = [v for v in verdicts if v != NOT_CHECKABLE]
    if not known:
        return NOT_CHECKABLE
    if all(v == REPRODUCED for v in known):
        return REPRODUCED
    return NOT_REPRODUCED if all(v == NOT_REPRODUCED for v in known) else PARTLY
