"""What FMI 2.0 itself prescribes, as data: the causality/variability/initial tables of
section 2.2.7 (the engine's, `harness.engine.fmi2`: the host reads model descriptions by
them), the variable types, the C functions of the co-simulation API, and the schema of
modelDescription.xml (the one fmpy ships)."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from harness.engine.fmi2 import ALLOWED_CAUSALITIES, INITIAL_CASE, INITIAL_VALUES

__all__ = ["ALLOWED_CAUSALITIES", "INITIAL_CASE", "INITIAL_VALUES", "CAUSALITY_VARIABILITIES", "TYPES",
           "FMI2_COMMON", "FMI2_CS", "fmi2_schema"]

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
