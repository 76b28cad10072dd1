"""What FMI 2.0 prescribes for a host, as data: the causality/variability/initial tables
of section 2.2.7 and the defaults of attributes a model description may leave out.

The engine reads a model description by these rules (`effective_initial`, the default of
a missing ``dependencies`` in `harness.engine.fmu.Slave.feedthrough`); the compliance
checker (harness/check/) checks model descriptions against the same tables.
"""
from __future__ import annotations

#: Allowed causalities for each variability (first table of FMI 2.0 section 2.2.7); every
#: other combination is one of the table's cases (a) to (e), not allowed.
ALLOWED_CAUSALITIES = {
    "constant": {"output", "local"},
    "fixed": {"parameter", "calculatedParameter", "local"},
    "tunable": {"parameter", "calculatedParameter", "local"},
    "discrete": {"input", "output", "local"},
    "continuous": {"input", "output", "local", "independent"},
}
#: The allowed combinations' cases A-F (same table).
INITIAL_CASE = {
    ("constant", "output"): "A", ("constant", "local"): "A",
    ("fixed", "parameter"): "B", ("tunable", "parameter"): "B",
    ("fixed", "calculatedParameter"): "C", ("tunable", "calculatedParameter"): "C",
    ("fixed", "local"): "C", ("tunable", "local"): "C",
    ("discrete", "input"): "D", ("continuous", "input"): "D",
    ("discrete", "output"): "E", ("continuous", "output"): "E",
    ("discrete", "local"): "E", ("continuous", "local"): "E",
    ("continuous", "independent"): "F",
}
#: Case -> (default initial, allowed values of initial) (second table of section 2.2.7);
#: in cases D and F the attribute initial must not be given.
INITIAL_VALUES = {
    "A": ("exact", {"exact"}),
    "B": ("exact", {"exact"}),
    "C": ("calculated", {"approx", "calculated"}),
    "D": (None, set()),
    "E": ("calculated", {"exact", "approx", "calculated"}),
    "F": (None, set()),
}
#: What a host may set before initialization (FMI 2.0 section 4.2.4, state
#: "Instantiated": fmi2SetXXX on variables with variability != constant and initial exact
#: or approx, and on inputs), for error messages.
SETTABLE = "inputs, and variables with initial exact or approx that are not constant (parameters are)"


def effective_initial(variability: str | None, causality: str | None, initial: str | None) -> str | None:
    """A variable's ``initial``: as given, else the default of its case (None for inputs
    and the independent variable, which have none). Missing ``variability`` and
    ``causality`` are "continuous" and "local", as the standard defines them."""
    if initial is not None:
        return initial
    case = INITIAL_CASE.get((variability or "continuous", causality or "local"))
    return INITIAL_VALUES[case][0] if case else None


def settable_before_initialization(variability: str | None, causality: str | None, initial: str | None) -> bool:
    """Whether a host may give the variable a start value (`SETTABLE`)."""
    if (variability or "continuous") == "constant":
        return False
    return causality == "input" or effective_initial(variability, causality, initial) in ("exact", "approx")
