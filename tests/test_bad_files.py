"""Bad files are errors that name the file, the element and the reason, in one line from
the command line (exit 1), never a traceback: FMUs that are no FMU the harness can run,
named by a system file or inside an SSP archive; scenario files that are not UTF-8 or nest
deeper than the TOML parser can go; an OSP step size that is no number."""
import re
import zipfile
from pathlib import Path

import pytest

from harness.__main__ import main
from harness.definition.systems import load_system
from harness.paths import SYSTEMS_DIR

GUID = "{8c4e810f-3df3-4a00-8276-176fa3c9f000}"
#: Model descriptions valid against fmpy's FMI 1.0 and FMI 3.0 schemas.
FMI1 = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="1.0" modelName="Old" modelIdentifier="Old" guid="{GUID}"
    numberOfContinuousStates="0" numberOfEventIndicators="0">
  <ModelVariables>
    <ScalarVariable name="y" valueReference="0" causality="output"><Real/></ScalarVariable>
  </ModelVariables>
  <Implementation><CoSimulation_StandAlone><Capabilities/></CoSimulation_StandAlone></Implementation>
</fmiModelDescription>
"""
FMI3 = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="New" instantiationToken="{GUID}">
  <CoSimulation modelIdentifier="New"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="y" valueReference="1" causality="output" variability="continuous"/>
  </ModelVariables>
  <ModelStructure><Output valueReference="1"/></ModelStructure>
</fmiModelDescription>
"""


def _laughs(levels: int) -> bytes:
    """A DOCTYPE whose entity ``lol<levels>`` expands to 10**levels "lol"s."""
    entities = "".join(f'<!ENTITY lol{i} "{("&lol%d;" % (i - 1) if i > 1 else "lol") * 10}">'
                       for i in range(1, levels + 1))
    return f'<?xml version="1.0"?>\n<!DOCTYPE fmiModelDescription [{entities}]>\n'.encode()


def _edited(road: Path, path: Path, description=None, drop=(), replace=None) -> Path:
    """A copy of the Road FMU with its model description edited (``description(bytes)``),
    the members ``drop`` left out and those of ``replace`` replaced."""
    with zipfile.ZipFile(road) as z, zipfile.ZipFile(path, "w") as out:
        for info in z.infolist():
            if info.filename in drop:
                continue
            data = z.read(info)
            if info.filename == "modelDescription.xml" and description:
                data = description(data)
            out.writestr(info, (replace or {}).get(info.filename, data))
    return path


def _only(path: Path, members: dict) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return path


def _body(data: bytes) -> bytes:
    return re.sub(rb"^<\?xml[^>]*\?>\s*", b"", data)


#: (name, how the FMU is made from the Road FMU, the element named, the reason given).
CASES = {
    "not an FMU": (lambda road, p: p.write_bytes(b"not a zip archive\n") and p,
                   "(file)", "not a zip archive"),
    "an empty zip": (lambda road, p: _only(p, {}), "modelDescription.xml", "missing from the archive"),
    "FMI 1.0": (lambda road, p: _only(p, {"modelDescription.xml": FMI1}),
                "modelDescription.xml: fmiModelDescription/@fmiVersion", "FMI version '1.0' is not supported"),
    "FMI 3.0": (lambda road, p: _only(p, {"modelDescription.xml": FMI3}),
                "modelDescription.xml: fmiModelDescription/@fmiVersion", "FMI version '3.0' is not supported"),
    "billion laughs": (lambda road, p: _edited(road, p, lambda d: _laughs(9) + _body(d).replace(
                           b'description="', b'description="&lol9;', 1)),
                       "modelDescription.xml", "not well-formed XML (Maximum entity amplification"),
    "a DOCTYPE": (lambda road, p: _edited(road, p, lambda d: _laughs(2) + _body(d).replace(
                      b'description="', b'description="&lol2;', 1)),
                  "modelDescription.xml", "a DOCTYPE is not allowed"),
    "Model Exchange only": (lambda road, p: _edited(road, p, lambda d: re.sub(
                                rb"<CoSimulation[^>]*?/>|<CoSimulation.*?</CoSimulation>",
                                b'<ModelExchange modelIdentifier="Road"/>', d, flags=re.S)),
                            "modelDescription.xml: CoSimulation", "missing (a Model Exchange FMU)"),
    "no binary": (lambda road, p: _edited(road, p, drop={"binaries/linux64/Road.so"}),
                  "binaries/linux64/Road.so", "missing from the archive"),
    "a binary that does not load": (lambda road, p: _edited(road, p, replace={"binaries/linux64/Road.so": b"ELF?"}),
                                    "binaries/linux64/Road.so", "cannot be loaded ("),
}


def _one_error_line(caplog) -> str:
    [record] = [r for r in caplog.records if r.levelname == "ERROR"]
    assert "\n" not in record.getMessage() and not record.exc_info
    return record.getMessage()


@pytest.mark.parametrize("case", CASES)
def test_a_bad_fmu_named_by_a_system_file_is_named_with_the_element_and_the_reason(fmu_dir, tmp_path, caplog,
                                                                                   case):
    make, element, reason = CASES[case]
    fmu = make(fmu_dir / "Road.fmu", tmp_path / "Road.fmu")
    cwd = Path.cwd()
    system = tmp_path / "mine.toml"
    system.write_text((SYSTEMS_DIR / "road_plant.toml").read_text())      # Road.fmu beside it: the bad one
    # A recording of two signals: the FMUs are first opened by the master, not by the
    # count of the columns that "all" needs (the default recording; the SSP test below).
    argv = ["run", "--system", str(system), "--duration", "2", "--fmus", str(fmu_dir), "--out", str(tmp_path / "run"),
            "--set", 'record.variables=["plant.a_z", "plant.a_y"]']
    assert main(argv) == 1
    message = _one_error_line(caplog)
    assert message.startswith(f"{fmu} (component road): {element}: {reason}"), message
    assert "; allowed: " in message and not (tmp_path / "run").exists()
    assert Path.cwd() == cwd                # fmpy changes it to load the binary


@pytest.mark.parametrize("case", ["not an FMU", "an empty zip", "FMI 1.0", "FMI 3.0", "billion laughs",
                                  "no binary"])
def test_a_bad_fmu_in_an_ssp_is_named_as_the_archive_member(fmu_dir, tmp_path, caplog, case):
    make, element, reason = CASES[case]
    fmu = make(fmu_dir / "Road.fmu", tmp_path / "Road.fmu")
    archive = _edited(fmu_dir / "SemiActiveSuspension.ssp", tmp_path / "bad.ssp",
                      replace={"resources/Road.fmu": fmu.read_bytes()})
    assert main(["run", "--system", str(archive), "--duration", "2", "--out", str(tmp_path / "run")]) == 1
    message = _one_error_line(caplog)
    assert message.startswith(f"{archive}: resources/Road.fmu (component road): {element}: {reason}"), message


def test_a_scenario_that_is_not_utf8_names_the_file_and_the_byte(tmp_path, caplog):
    path = tmp_path / "latin1.toml"
    path.write_bytes('description = "Straße"\n'.encode("latin-1"))
    assert main(["run", str(path), "--out", str(tmp_path / "run")]) == 1
    assert _one_error_line(caplog) == (f"{path}: (file): not UTF-8 text (byte 0xdf at offset 19); allowed: "
                                       "TOML 1.0, which is UTF-8")


@pytest.mark.parametrize("what", ["scenario", "system", "--set"])
def test_arrays_nested_deeper_than_the_parser_can_go_are_named(tmp_path, caplog, what):
    deep = "[" * 5000 + "]" * 5000
    path = tmp_path / f"{what.strip('-')}.toml"
    path.write_text(f"x = {deep}\n")
    if what == "system":
        from harness.definition.config import ConfigError
        with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: \(file\): arrays or inline tables nested "
                                              r"too deeply to be read \(a RecursionError\); allowed: TOML 1\.0$"):
            load_system(path)
        return
    argv = ["run", str(path)] if what == "scenario" else ["run", "--set", f"plant.K_f={deep}"]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 1
    source, key = (str(path), "(file)") if what == "scenario" else ("command line", "plant.K_f")
    assert _one_error_line(caplog).startswith(f"{source}: {key}: ") and "nested too deeply" in caplog.text


def test_an_osp_step_size_that_is_no_number_is_named(fmu_dir, tmp_path, caplog):
    path = tmp_path / "OspSystemStructure.xml"
    path.write_text((fmu_dir / "OspSystemStructure.xml").read_text()
                    .replace('name="road" source="Road.fmu"', 'name="road" source="Road.fmu" stepSize="abc"'))
    assert 'stepSize="abc"' in path.read_text()
    assert main(["run", "--system", str(path), "--out", str(tmp_path / "run")]) == 1
    assert _one_error_line(caplog) == (f"{path}: Simulators/Simulator[@name='road']/@stepSize: 'abc' is not a "
                                       "number; allowed: an xs:double")
