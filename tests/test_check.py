"""The compliance checker (harness/check/): the shipped FMUs pass, broken copies are caught.

Each broken copy rewrites one thing in a shipped FMU's modelDescription.xml (the binary
and resources are copied unchanged) and must be reported with its rule's specific message.
"""
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from lxml import etree

import build_fmu
from harness.check import check_fmu, inspect_fmu, main

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", tuple(build_fmu.FMUS))
def test_every_shipped_fmu_is_compliant(fmu_dir, name):
    assert check_fmu(fmu_dir / f"{name}.fmu") == []


def broken_copy(source: Path, target: Path, change) -> Path:
    """`source` with `change(root)` applied to its modelDescription.xml, written to `target`."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                root = etree.fromstring(data)
                change(root)
                data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
            zout.writestr(item, data)
    return target


def variable(root, name):
    return root.find(f"ModelVariables/ScalarVariable[@name='{name}']")


def index_of(root, name) -> str:
    names = [sv.get("name") for sv in root.find("ModelVariables")]
    return str(names.index(name) + 1)


def remove_unit(root):
    units = root.find("UnitDefinitions")
    units.remove(units.find("Unit[@name='m']"))


def duplicate_value_reference(root):
    variable(root, "z_r2").set("valueReference", variable(root, "z_r1").get("valueReference"))


def drop_output_from_structure(root):
    outputs = root.find("ModelStructure/Outputs")
    outputs.remove(outputs.find(f"Unknown[@index='{index_of(root, 'z_r4')}']"))


def continuous_parameter(root):
    variable(root, "wheelbase").set("variability", "continuous")


def unused_unit(root):
    unit = etree.SubElement(root.find("UnitDefinitions"), "Unit", name="kg")
    etree.SubElement(unit, "BaseUnit", kg="1")


def wrong_base_unit(root):
    root.find("UnitDefinitions/Unit[@name='m/s']/BaseUnit").set("s", "-2")


def real_without_unit(root):
    del variable(root, "fade_in").find("Real").attrib["unit"]


def parameter_without_start(root):
    del variable(root, "V").find("Real").attrib["start"]


def calculated_output_with_start(root):
    variable(root, "z_r1").find("Real").set("start", "0.0")


def output_missing_from_initial_unknowns(root):
    unknowns = root.find("ModelStructure/InitialUnknowns")
    unknowns.remove(unknowns.find(f"Unknown[@index='{index_of(root, 'z_r3')}']"))


def no_description(root):
    del variable(root, "seed").attrib["description"]


def no_default_experiment(root):
    root.remove(root.find("DefaultExperiment"))


def serialize_without_get_state(root):
    root.find("CoSimulation").set("canSerializeFMUstate", "true")
    root.find("CoSimulation").set("canGetAndSetFMUstate", "false")


def no_execution_tool(root):
    root.find("CoSimulation").set("needsExecutionTool", "false")


def element_out_of_schema(root):
    etree.SubElement(root.find("ModelVariables"), "Variable", name="x")


# (change, a fragment of the expected problem) on a copy of Road.fmu: the checker's own
# messages name the rule, the variable and what is allowed.
BROKEN = [
    (remove_unit, "units: 'wheelbase' (line"),
    (remove_unit, "has unit 'm', which UnitDefinitions does not define"),
    (duplicate_value_reference, "value-references: Real value reference 6 is used by 'z_r1'"),
    (drop_output_from_structure, "model-structure: outputs missing from ModelStructure/Outputs: z_r4"),
    (continuous_parameter, "combination: 'wheelbase' (line"),
    (continuous_parameter, "causality 'parameter' with variability 'continuous' is not allowed by "
                           "FMI 2.0 section 2.2.7; 'parameter' allows variability fixed, tunable"),
    (parameter_without_start, "start: 'V' (line"),
    (parameter_without_start, "is initial='exact' and must have a start value"),
    (calculated_output_with_start, "has initial='calculated' and must not have a start value"),
    (output_missing_from_initial_unknowns, "InitialUnknowns must list the outputs with initial "
                                           "approx/calculated and the calculatedParameters; missing: z_r3"),
    (serialize_without_get_state, "capabilities: canSerializeFMUstate is true but "
                                  "canGetAndSetFMUstate is false"),
    (no_execution_tool, "capabilities: the binary calls the Python C API"),
    (element_out_of_schema, "xsd: line"),
]


@pytest.mark.parametrize("change, message", BROKEN,
                         ids=[f"{c.__name__}-{i}" for i, (c, _) in enumerate(BROKEN)])
def test_a_broken_model_description_is_reported(fmu_dir, tmp_path, change, message):
    broken = broken_copy(fmu_dir / "Road.fmu", tmp_path / "Road.fmu", change)
    problems = check_fmu(broken, runtime=False)   # the file only: the binary is unchanged
    assert any(message in p for p in problems), "\n".join(problems)


# (change, a fragment of the expected warning): the project's conventions, which FMI 2.0
# does not ask for: warned about, the FMU still compliant.
WARNED = [
    (unused_unit, "units: unit 'kg' (line"),
    (unused_unit, "is defined but no variable or type uses it"),
    (wrong_base_unit, "has BaseUnit {m=1, s=-2} but its name means {m=1, s=-1}"),
    (real_without_unit, "units: Real 'fade_in' (line"),
    (no_description, "descriptions: 'seed' (line"),
    (no_default_experiment, "default-experiment: there is no DefaultExperiment (optional in FMI 2.0"),
]


@pytest.mark.parametrize("change, message", WARNED,
                         ids=[f"{c.__name__}-{i}" for i, (c, _) in enumerate(WARNED)])
def test_a_missed_convention_is_a_warning(fmu_dir, tmp_path, change, message):
    broken = broken_copy(fmu_dir / "Road.fmu", tmp_path / "Road.fmu", change)
    report = inspect_fmu(broken, runtime=False)
    assert any(message in w for w in report.warnings), "\n".join(report.warnings)
    assert report.compliant, report.problems


def test_fmpy_and_the_schema_are_run(fmu_dir, tmp_path):
    """A causality that does not exist: fmpy's validation and the XSD both object."""
    broken = broken_copy(fmu_dir / "Road.fmu", tmp_path / "Road.fmu",
                         lambda root: variable(root, "V").set("causality", "bogus"))
    problems = check_fmu(broken, runtime=False)
    assert any(p.startswith("fmpy: ") for p in problems), problems
    assert any(p.startswith("xsd: ") and "causality" in p for p in problems), problems


def test_a_start_value_the_binary_does_not_have_is_reported(fmu_dir, tmp_path):
    """The XML says V starts at 20 m/s, the slave's start is still 16.7: found at runtime."""
    broken = broken_copy(fmu_dir / "Road.fmu", tmp_path / "Road.fmu",
                         lambda root: variable(root, "V").find("Real").set("start", "20.0"))
    problems = check_fmu(broken)
    assert problems == ["start: 'V' declares start '20.0' but after fmi2Instantiate the FMU "
                        "reports 16.7"]


def without_state_hooks(source: Path, target: Path, name: str, hooks) -> Path:
    """`source` with the FMU state hooks `hooks` (given by semiactive.fmi.slave) deleted
    from its slave class ``name`` again, at the end of its script (the module that
    resources/slavemodule.txt names, build_fmu.isolate): the slave then has pythonfmu's
    generic ones, and still claims the flags."""
    line = f"\ndel {', '.join(f'{name}.{hook}' for hook in hooks)}\n"
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
        script = f"resources/{zin.read('resources/slavemodule.txt').decode().strip()}.py"
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == script:
                data += line.encode()
            zout.writestr(item, data)
    return target


def test_a_dishonest_state_flag_is_reported(fmu_dir, tmp_path):
    """The flags claimed, but pythonfmu's generic get/set state: it saves the variables,
    not the plant's state, and takes any de-serialized bytes."""
    broken = without_state_hooks(fmu_dir / "VehiclePlant.fmu", tmp_path / "VehiclePlant.fmu",
                                 "VehiclePlant", ("_get_fmu_state", "_set_fmu_state"))
    problems = check_fmu(broken)
    for message in ("capabilities: after fmi2SetFMUstate the FMU does not repeat the steps taken "
                    "from that state",
                    "capabilities: a de-serialized FMU state in another instance does not repeat "
                    "the steps taken from the original state",
                    "capabilities: 38 bytes that are no FMU state were accepted: "
                    "fmi2DeSerializeFMUstate returned ok, fmi2SetFMUstate ok and no error was logged"):
        assert message in problems, problems


def test_a_fatal_refusal_of_bytes_that_are_no_state_is_reported(fmu_dir, tmp_path):
    """pythonfmu's generic serialization (JSON) turns garbage bytes into fmi2Fatal; the
    checker reports it and does not crash on the dead instance."""
    broken = without_state_hooks(fmu_dir / "VehiclePlant.fmu", tmp_path / "VehiclePlant.fmu",
                                 "VehiclePlant", ("_get_fmu_state", "_set_fmu_state",
                                                  "_fmu_state_to_bytes", "_fmu_state_from_bytes"))
    problems = check_fmu(broken)
    assert ("capabilities: 38 bytes that are no FMU state: fmi2DeSerializeFMUstate returned fatal; "
            "refuse them with fmi2Error or a logged error, so that the instance stays usable") \
        in problems, problems
    assert not any("host process" in p for p in problems), problems


def test_claimed_input_interpolation_is_exercised(fmu_dir, tmp_path):
    """pythonfmu 0.7 implements neither input derivatives nor output derivatives."""
    def claim(root):
        root.find("CoSimulation").set("canInterpolateInputs", "true")
        root.find("CoSimulation").set("maxOutputDerivativeOrder", "1")

    broken = broken_copy(fmu_dir / "VehiclePlant.fmu", tmp_path / "VehiclePlant.fmu", claim)
    problems = check_fmu(broken)
    assert ("capabilities: canInterpolateInputs is claimed but fmi2SetRealInputDerivatives "
            "returned error") in problems, problems
    assert ("capabilities: maxOutputDerivativeOrder is claimed but fmi2GetRealOutputDerivatives "
            "returned error") in problems, problems


def test_the_command_line_fails_on_a_broken_fmu(fmu_dir, tmp_path):
    broken = broken_copy(fmu_dir / "Road.fmu", tmp_path / "Road.fmu", duplicate_value_reference)
    done = subprocess.run([sys.executable, "-m", "harness.check", "--static-only", str(broken)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "value-references: Real value reference 6 is used by 'z_r1'" in done.stdout


def test_the_command_line_passes_compliant_fmus(fmu_dir, capsys):
    assert main(["--static-only", str(fmu_dir)]) == 0
    out = capsys.readouterr().out
    assert all(f"{name}.fmu: compliant" in out for name in build_fmu.FMUS), out


def test_the_system_structure_files_are_checked(fmu_dir, tmp_path, capsys):
    # The build writes them next to the FMUs: the directory check includes them.
    assert main(["--static-only", str(fmu_dir)]) == 0
    out = capsys.readouterr().out
    assert "SemiActiveSuspension.ssp: valid" in out and "OspSystemStructure.xml: valid" in out, out
    # A connection to a variable the plant does not have is reported, naming the element.
    for fmu in build_fmu.FMUS:
        (tmp_path / f"{fmu}.fmu").symlink_to(fmu_dir / f"{fmu}.fmu")
    broken = tmp_path / "OspSystemStructure.xml"
    text = (fmu_dir / "OspSystemStructure.xml").read_text()
    broken.write_text(text.replace('<Variable simulator="plant" name="z_r1"/>',
                                   '<Variable simulator="plant" name="z_r9"/>', 1))
    assert main([str(broken)]) == 1
    out = capsys.readouterr().out
    assert f"{broken}: 1 problem(s)" in out and "z_r9" in out, out


def test_a_system_structure_file_reaching_outside_is_reported(fmu_dir, tmp_path, capsys):
    """An SSP whose road source climbs out of the archive to a real Road.fmu (a member of
    that name makes it "a member"): reported with the element and the reason, not
    checked as valid against the outside FMU."""
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "Road.fmu").write_bytes((fmu_dir / "Road.fmu").read_bytes())
    source = f"resources/{'../' * len(outside.parts)}{outside.relative_to('/')}/Road.fmu"
    path = tmp_path / "escape.ssp"
    with zipfile.ZipFile(fmu_dir / "SemiActiveSuspension.ssp") as src, zipfile.ZipFile(path, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "SystemStructure.ssd":
                data = data.replace(b'source="resources/Road.fmu"', f'source="{source}"'.encode())
            dst.writestr(info.filename, data)
        dst.writestr(source, (fmu_dir / "Road.fmu").read_bytes())
    assert main([str(path)]) == 1
    out = capsys.readouterr().out
    assert f"{path}: 1 problem(s)" in out, out
    assert (f"ssd:Component[@name='road']/@source: {source!r} has a '.' or '..' segment, which can leave "
            "its directory; allowed: resources/<name>.fmu, a member of the archive") in out, out
