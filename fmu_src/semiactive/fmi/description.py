"""What pythonfmu 0.7 does not write into modelDescription.xml: units, min/max, a complete
ModelStructure."""
from __future__ import annotations

from xml.etree.ElementTree import Element, SubElement

from .table import Variable

#: SI base-unit exponents of every unit the FMUs use (FMI 2.0 UnitDefinitions).
BASE_UNITS = {
    "m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2}, "N/m": {"kg": 1, "s": -2}, "N.s/m": {"kg": 1, "s": -1},
    "N/rad": {"kg": 1, "m": 1, "s": -2, "rad": -1}, "rad/m": {"rad": 1, "m": -1},
    "rad/N": {"rad": 1, "kg": -1, "m": -1, "s": 2}, "m/N": {"kg": -1, "s": 2},
    "kg": {"kg": 1}, "kg.m2": {"kg": 1, "m": 2}, "Hz": {"s": -1}, "s": {"s": 1},
}




def complete_model_description(root: Element, variables: tuple[Variable, ...]) -> Element:
    """Add units and a complete ModelStructure to the XML pythonfmu generated."""
    units = sorted({v.unit for v in variables if v.unit})
    unknown = set(units) - set(BASE_UNITS)
    assert not unknown, f"units without a definition: {unknown}"
    # FMI 2.0 element order: CoSimulation, UnitDefinitions, ..., ModelVariables, ModelStructure.
    unit_defs = Element("UnitDefinitions")
    for name in units:
        unit = SubElement(unit_defs, "Unit", name=name)
        SubElement(unit, "BaseUnit", {k: str(e) for k, e in BASE_UNITS[name].items()})
    position = list(root).index(root.find("CoSimulation")) + 1
    root.insert(position, unit_defs)

    by_name = {v.name: v for v in variables}
    for scalar in root.find("ModelVariables"):
        var = by_name[scalar.get("name")]
        real = scalar.find("Real")
        if real is not None and var.unit:
            real.set("unit", var.unit)
        typed = real if real is not None else scalar.find("Integer")
        for bound in ("min", "max"):
            if typed is not None and getattr(var, bound) is not None:
                typed.set(bound, repr(getattr(var, bound)))

    index = {v.name: i + 1 for i, v in enumerate(variables)}    # 1-based, in XML order
    root.remove(root.find("ModelStructure"))
    structure = SubElement(root, "ModelStructure")
    outputs = [v for v in variables if v.causality == "output"]
    if outputs:
        out_node = SubElement(structure, "Outputs")
        init_node = SubElement(structure, "InitialUnknowns")
        for v in outputs:
            deps = " ".join(str(index[n]) for n in v.depends_on)
            SubElement(out_node, "Unknown", index=str(index[v.name]), dependencies=deps)
            # Initial values are computed from the parameters and the start values of the inputs.
            SubElement(init_node, "Unknown", index=str(index[v.name]))
    return root
