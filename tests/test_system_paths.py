"""A user's own system file names its FMUs as its user likes -- by an absolute path, a path
with ``..``, a name with spaces -- resolved against the system file's folder, then
``--fmus``; the system structure files (SSP, OSP), input from anyone, keep the rule that
an FMU stays inside the archive or the file's folder, also when they are written."""
import shutil

import numpy as np
import pytest

from harness import runner, structure
from harness.__main__ import main
from harness.definition.config import ConfigError
from harness.definition.scenario import Scenario
from harness.definition.systems import load_system
from harness.paths import SYSTEMS_DIR


def _own_system(tmp_path, fmu_dir, road: str, plant: str):
    """The shipped road_plant system in a folder of the user's, its FMUs named ``road``
    and ``plant``; the FMUs copied where those names point (relative to that folder)."""
    folder = tmp_path / "my systems"
    folder.mkdir()
    for source, name in (("Road.fmu", road), ("VehiclePlant.fmu", plant)):
        target = folder / name                      # an absolute name replaces the folder
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(fmu_dir / source, target)
    path = folder / "mine.toml"
    path.write_text((SYSTEMS_DIR / "road_plant.toml").read_text()
                    .replace('fmu = "Road.fmu"', f'fmu = "{road}"')
                    .replace('fmu = "VehiclePlant.fmu"', f'fmu = "{plant}"'))
    return path


def test_a_system_file_names_its_fmus_by_absolute_path_dotdot_and_spaces(fmu_dir, tmp_path):
    road = tmp_path / "elsewhere" / "my road.fmu"
    path = _own_system(tmp_path, fmu_dir, str(road), "../shared fmus/Vehicle Plant.fmu")
    system = load_system(path)
    found = {c.name: c.path(tmp_path / "no --fmus") for c in system.components}
    assert found == {"road": road, "plant": path.parent.resolve() / "../shared fmus/Vehicle Plant.fmu"}
    assert all(p.is_file() for p in found.values())
    mine = runner.run(Scenario.from_data({"system": str(path), "duration": 1.5}, "mine"), tmp_path / "no --fmus")
    shipped = runner.run(Scenario.from_data({"system": "road_plant", "duration": 1.5}, "shipped"), fmu_dir)
    assert np.array_equal(mine.values, shipped.values)          # the same FMUs, the same run


def test_a_relative_fmu_not_beside_the_system_file_is_looked_for_in_the_fmu_directory(fmu_dir, tmp_path, caplog):
    path = tmp_path / "mine.toml"
    path.write_text((SYSTEMS_DIR / "road_plant.toml").read_text()
                    .replace('fmu = "Road.fmu"', 'fmu = "../Road.fmu"'))
    assert not (tmp_path.parent / "Road.fmu").exists()          # not beside the system file
    sub = tmp_path / "fmus" / "sub"
    sub.mkdir(parents=True)
    shutil.copyfile(fmu_dir / "Road.fmu", tmp_path / "fmus" / "Road.fmu")
    shutil.copyfile(fmu_dir / "VehiclePlant.fmu", sub / "VehiclePlant.fmu")
    assert {c.name: c.path(sub) for c in load_system(path).components} == {
        "road": sub / "../Road.fmu", "plant": sub / "VehiclePlant.fmu"}
    # "../Road.fmu" relative to the system file's folder is not there: relative to --fmus it is.
    out = tmp_path / "run"
    assert main(["run", "--system", str(path), "--duration", "1.5", "--fmus", str(sub), "--out", str(out)]) == 0
    assert (out / "metrics.json").is_file()


@pytest.mark.parametrize("fmu", ["Road.zip", "", "Road\0.fmu"])
def test_a_system_file_fmu_that_is_no_fmu_path_is_refused_naming_the_key(tmp_path, fmu):
    path = tmp_path / "bad.toml"
    path.write_text((SYSTEMS_DIR / "road_plant.toml").read_text()
                    .replace('fmu = "Road.fmu"', 'fmu = "' + fmu.replace("\0", "\\u0000") + '"'))
    with pytest.raises(ConfigError) as error:
        load_system(path)
    assert str(error.value).startswith(f"{path}: components[0].fmu: {fmu!r} is not allowed; allowed: the path of "
                                       "an FMU file ending in .fmu: absolute, or relative to the system file's folder")


@pytest.mark.parametrize("kind", ["ssp", "osp"])
def test_a_structure_file_is_not_written_with_an_fmu_outside_it(fmu_dir, tmp_path, kind):
    # The archive rule holds for the files the harness writes too: a member
    # resources//abs/path or a source ../x.fmu would be refused by its own reader.
    path = _own_system(tmp_path, fmu_dir, str(tmp_path / "abs" / "Road.fmu"), "VehiclePlant.fmu")
    system = load_system(path)
    parameters = Scenario.from_data({"system": str(path)}, "mine").parameters(system)
    write = structure.write_ssp if kind == "ssp" else structure.write_osp
    with pytest.raises(ValueError, match=rf"^component road of system mine: fmu '{tmp_path}/abs/Road\.fmu' is "
                                         r"absolute or a URI, so it cannot be the (member resources/<fmu> of an SSP "
                                         r"archive|source of a simulator next to the OSP file); allowed: a relative "):
        write(tmp_path / ("x.ssp" if kind == "ssp" else "OspSystemStructure.xml"), system, parameters, fmu_dir,
              stop=2.0)
    assert not list(tmp_path.glob("x.ssp*")) and not (tmp_path / "OspSystemStructure.xml").exists()
