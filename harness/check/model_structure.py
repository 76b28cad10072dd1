"""The ``model-structure`` rule (FMI 2.0 section 2.2.8): Outputs, Derivatives and
InitialUnknowns list the right variables, in ModelVariables order, with valid indices and
dependencies."""
from __future__ import annotations

#: How a pythonfmu 0.7 slave meets the InitialUnknowns rule: pythonfmu writes
#: ModelStructure/Outputs only, and an output's initial is 'calculated' by default.
PYTHONFMU_INITIAL_UNKNOWNS = (
    "pythonfmu 0.7 writes no InitialUnknowns: declare each output initial=Fmi2Initial.exact "
    "(Real(name, causality=Fmi2Causality.output, initial=Fmi2Initial.exact); pythonfmu then writes "
    "the attribute's value as its start), or add InitialUnknowns by overriding the slave's to_xml "
    "(as fmu_src/semiactive/fmi/description.py does)")


def _indices(unknown, attribute, n, where, problems) -> list[int] | None:
    """The indices in `unknown`'s `attribute` that lie in 1..n (None if it is absent); the
    others, and text that is no list of indices, are appended to `problems`."""
    text = unknown.get(attribute)
    if text is None:
        return None
    try:
        values = [int(t) for t in text.split()]
    except ValueError:
        problems.append(f"model-structure: {where} (line {unknown.sourceline}) has {attribute}="
                        f"'{text}', not a list of indices")
        return []
    for value in values:
        if not 1 <= value <= n:
            problems.append(f"model-structure: {where} (line {unknown.sourceline}) {attribute} "
                            f"refers to index {value}, outside 1..{n}")
    return [value for value in values if 1 <= value <= n]


def model_structure(root, variables) -> list[str]:
    """The problems of ModelStructure; `variables` from `read_variables`."""
    structure = root.find("ModelStructure")
    if structure is None:
        return ["model-structure: there is no ModelStructure"]

    def unknowns(section):
        node = structure.find(section)
        return node.findall("Unknown") if node is not None else []

    problems: list[str] = []
    _outputs(unknowns, variables, problems)
    _derivatives(unknowns, variables, problems)
    _initial_unknowns(unknowns, variables, problems)
    return problems


def _outputs(unknowns, variables, problems) -> None:
    """Outputs: exactly the outputs, in ModelVariables order, depending on inputs or states."""
    n = len(variables)
    by_index = {v.index: v for v in variables}
    outputs = [v.index for v in variables if v.causality == "output"]
    listed = []
    states = {int(d.get("index")) for d in unknowns("Derivatives") if d.get("index", "").isdigit()}
    for u in unknowns("Outputs"):
        index = _indices(u, "index", n, "Outputs/Unknown", problems)
        if not index:
            continue
        listed.append(index[0])
        v = by_index[index[0]]
        if v.causality != "output":
            problems.append(f"model-structure: Outputs lists index {index[0]}, {v.label()}, "
                            f"whose causality is '{v.causality}', not output")
        deps = _indices(u, "dependencies", n, f"Outputs/Unknown {index[0]}", problems)
        kinds = u.get("dependenciesKind")
        if kinds is not None and (deps is None or len(kinds.split()) != len(deps)):
            problems.append(f"model-structure: Outputs/Unknown {index[0]} (line {u.sourceline}) "
                            f"has dependenciesKind without matching dependencies")
        for d in deps or ():
            known = by_index[d]
            if known.causality != "input" and d not in states:
                problems.append(f"model-structure: output {v.label()} depends on index {d}, "
                                f"{known.label()}, which is neither an input nor a state")
    missing = [by_index[i].name for i in outputs if i not in listed]
    if missing:
        problems.append(f"model-structure: outputs missing from ModelStructure/Outputs: "
                        f"{', '.join(missing)}")
    duplicates = sorted({i for i in listed if listed.count(i) > 1})
    if duplicates:
        problems.append(f"model-structure: Outputs lists indices {duplicates} more than once")
    present = [i for i in listed if i in outputs]
    if present != sorted(present):
        problems.append("model-structure: Outputs are not in the order of ModelVariables "
                        f"(indices {present})")


def _derivatives(unknowns, variables, problems) -> None:
    """Derivatives (none in co-simulation FMUs, checked if present): each has a derivative."""
    by_index = {v.index: v for v in variables}
    for u in unknowns("Derivatives"):
        index = _indices(u, "index", len(variables), "Derivatives/Unknown", problems)
        if index and by_index[index[0]].derivative is None:
            problems.append(f"model-structure: Derivatives lists {by_index[index[0]].label()}, "
                            f"which has no 'derivative' attribute")


def _initial_unknowns(unknowns, variables, problems) -> None:
    """InitialUnknowns: outputs with initial approx/calculated, calculatedParameters, and the
    states and derivatives with initial approx/calculated, in ModelVariables order."""
    n = len(variables)
    by_index = {v.index: v for v in variables}
    expected = {v.index for v in variables
                if (v.causality == "output" and v.effective_initial in ("approx", "calculated"))
                or v.causality == "calculatedParameter"}
    for u in unknowns("Derivatives"):
        if u.get("index", "").isdigit() and 1 <= int(u.get("index")) <= n:
            derivative = by_index[int(u.get("index"))]
            for v in (derivative, by_index.get(int(derivative.derivative or 0))):
                if v is not None and v.effective_initial in ("approx", "calculated"):
                    expected.add(v.index)
    initial = []
    for u in unknowns("InitialUnknowns"):
        index = _indices(u, "index", n, "InitialUnknowns/Unknown", problems)
        if not index:
            continue
        initial.append(index[0])
        for d in _indices(u, "dependencies", n, f"InitialUnknowns/Unknown {index[0]}", problems) or ():
            known = by_index[d]
            if known.causality != "input" and known.effective_initial != "exact":
                problems.append(f"model-structure: initial unknown {by_index[index[0]].label()} "
                                f"depends on {known.label()}, which is not known at "
                                f"initialization (an input or initial='exact')")
    if set(initial) != expected:
        absent = sorted(by_index[i].name for i in expected - set(initial))
        extra = sorted(by_index[i].name for i in set(initial) - expected)
        problems.append("model-structure: InitialUnknowns must list the outputs with initial "
                        "approx/calculated and the calculatedParameters"
                        + (f"; missing: {', '.join(absent)}" if absent else "")
                        + (f"; not initial unknowns: {', '.join(extra)}" if extra else "")
                        + (f"; {PYTHONFMU_INITIAL_UNKNOWNS}" if absent else ""))
    if initial != sorted(set(initial)):
        problems.append("model-structure: InitialUnknowns are not in ModelVariables order or "
                        "repeat an index")
