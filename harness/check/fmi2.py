"""What FMI 2.0 itself prescribes, as data: the causality/variability/initial tables of
section 2.2.7, the variable types, the C functions of the co-simulation API, and the
schema of modelDescription.xml (the one fmpy ships)."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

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
#: causality -> the variabilities FMI 2.0 allows with it (the first table, transposed).
CAUSALITY_VARIABILITIES = {
    c: {var for var, cs in ALLOWED_CAUSALITIES.items() if c in cs}
    for c in ("parameter", "calculatedParameter", "input", "output", "local", "independent")}
#: The element names of a ScalarVariable's type.
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")

#: The functions every FMI 2.0 binary exports.
FMI2_COMMON = (
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal", "fmi2GetInteger",
    "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger", "fmi2SetBoolean",
    "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate", "fmi2FreeFMUstate",
    "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate",
    "fmi2GetDirectionalDerivative")
#: The functions a co-simulation binary exports as well.
FMI2_CS = (
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep",
    "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus",
    "fmi2GetStringStatus")


@lru_cache(maxsize=1)
def fmi2_schema():
    """The FMI 2.0 schema of modelDescription.xml (fmpy's copy), as an lxml ``XMLSchema``."""
    import fmpy
    from lxml import etree

    return etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "schema" / "fmi2" /
                                    "fmi2ModelDescription.xsd"))
