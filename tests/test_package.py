"""The project installs like a package (issue 18, item 5).

A wheel of the checkout holds the FMUs' sources (slave scripts, shipped designs, the
loader's C source), the scenarios and the system files as package data; installed into a
fresh virtual environment outside the checkout, its ``semiactive`` command builds the
FMUs and runs, checks and compares them from another folder. setuptools builds the
wheel without a warning, and the harness edits no ``sys.path``.
"""
import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: What a wheel must ship besides the Python modules: the FMUs' sources and the data.
PACKAGE_DATA = {
    "harness/fmu_src": ROOT / "fmu_src",
    "harness/fmu_src/designs": ROOT / "fmu_src" / "designs",
    "harness/fmu_src/native": ROOT / "fmu_src" / "native",
    "harness/scenarios": ROOT / "scenarios",
    "harness/definition/systems": ROOT / "harness" / "definition" / "systems",
}


def _not_source(folder, names) -> set[str]:
    """Left out of the copy the wheel is built from: what is not the project's source (the
    top folder's build/ and results/, not harness/build/)."""
    top = Path(folder).resolve() == ROOT
    return {name for name in names if name in (".git", "__pycache__", ".pytest_cache") or name.startswith(".venv")
            or name.endswith(".egg-info") or (top and name in ("build", "results"))}


def _env() -> dict:
    """This process's environment without PYTHONPATH: nothing of the checkout on the path."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> tuple[Path, str]:
    """A wheel of the checkout's sources (built from a copy, so that no stale build/ of
    the checkout can slip into it), and pip's output."""
    tmp = tmp_path_factory.mktemp("wheel")
    shutil.copytree(ROOT, tmp / "src", ignore=_not_source)
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", str(tmp / "src"), "-w", str(tmp / "dist"),
                           "--no-deps", "-c", str(ROOT / "constraints.txt")],
                          capture_output=True, text=True, timeout=600, env=_env())
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    return next((tmp / "dist").glob("*.whl")), done.stdout + done.stderr


@pytest.mark.slow
def test_the_wheel_holds_the_fmu_sources_the_scenarios_and_the_systems(wheel):
    names = set(zipfile.ZipFile(wheel[0]).namelist())
    expected = {f"{prefix}/{path.name}" for prefix, folder in PACKAGE_DATA.items() for path in folder.iterdir()
                if path.is_file() and path.suffix in (".py", ".npz", ".json", ".c", ".toml")}
    assert {"harness/fmu_src/Road.py", "harness/fmu_src/designs/hinf_susp.npz",
            "harness/fmu_src/native/pythonfmu_loader.c", "harness/scenarios/paper_antiphase.toml",
            "harness/definition/systems/closed_loop.toml"} <= expected
    assert sorted(expected - names) == []
    # The model package once, as a package: not again inside the FMUs' sources.
    assert "semiactive/plant.py" in names and not any(n.startswith("harness/fmu_src/semiactive/") for n in names)


@pytest.mark.slow
def test_setuptools_builds_the_wheel_without_a_warning(wheel):
    # pip's own notes start its lines ("WARNING: ..."; e.g. about an index it cannot
    # read); the build backend's output comes indented after them.
    warnings = [line for line in wheel[1].splitlines()
                if re.search("warn", line, re.IGNORECASE) and not line.startswith("WARNING: ")]
    assert warnings == [], "\n".join(warnings)


def _semiactive(venv: Path, *argv, cwd: Path) -> str:
    """The installed command ``semiactive argv`` run in ``cwd``; its output. Fails on an
    exit status other than 0."""
    done = subprocess.run([str(venv / "bin" / "semiactive"), *argv], cwd=cwd, env=_env(), capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, f"semiactive {' '.join(argv)}: exit {done.returncode}\n{done.stderr[-4000:]}"
    return done.stdout


@pytest.mark.slow
def test_the_installed_wheel_builds_runs_checks_and_compares_from_another_folder(wheel, tmp_path):
    """About 1 min (venv and install from pip's cache ~35 s, compare ~15 s)."""
    venv, work = tmp_path / "venv", tmp_path / "work"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, capture_output=True, timeout=300)
    done = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet",
                           "-c", str(ROOT / "constraints.txt"), str(wheel[0])],
                          capture_output=True, text=True, timeout=1200, env=_env())
    assert done.returncode == 0, done.stderr[-3000:]
    work.mkdir()
    where = subprocess.run([str(venv / "bin" / "python"), "-c", "import harness, semiactive; "
                            "print(harness.__file__); print(semiactive.__file__)"],
                           cwd=work, env=_env(), capture_output=True, text=True, check=True).stdout.split()
    assert all(Path(path).is_relative_to(venv) for path in where), where      # not the checkout's

    built = _semiactive(venv, "build", "--out", "fmus", cwd=work)
    names = ("VehiclePlant.fmu", "Road.fmu", "HinfController.fmu", "SemiActiveSuspension.ssp",
             "SemiActiveSuspension_paper_coordinate.ssp", "OspSystemStructure.xml")
    assert all((work / "fmus" / name).is_file() for name in names), built
    _semiactive(venv, "run", "--duration", "2", "--fmus", "fmus", "--out", "run", cwd=work)
    assert all((work / "run" / name).is_file() for name in ("scenario.toml", "timeseries.csv", "metrics.json"))
    report = _semiactive(venv, "check", "--fmus", "fmus", cwd=work)
    assert all(f"{name}: compliant" in report for name in names[:3]), report
    _semiactive(venv, "compare", "--duration", "2", "--fmus", "fmus", "--out", "compare", cwd=work)
    assert (work / "compare" / "metrics.json").is_file() and (work / "compare" / "fig18_psd.png").is_file()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the loader is compiled on Linux only")
def test_a_failed_build_says_why_in_one_line_and_leaves_no_folder(tmp_path, monkeypatch, caplog):
    from harness.__main__ import main

    monkeypatch.setenv("CC", "no-such-compiler")
    out = tmp_path / "new" / "fmus"
    assert main(["build", "--out", str(out), "Road"]) == 1
    errors = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert errors == ["install_loader: no C compiler (no-such-compiler); the FMUs' Linux loader is compiled at "
                      "build time with gcc (docs/interoperability.md)"], caplog.text
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("flags", [[], ["-S"]], ids=["another-checkout-installed", "nothing-installed"])
def test_a_source_tree_on_pythonpath_finds_its_own_package_data(tmp_path, flags):
    """A checkout put on PYTHONPATH (a Dask worker's, README) finds the files of its own
    tree: where another checkout is installed (this one, editable), and with nothing
    installed (``-S``: no site-packages)."""
    other = tmp_path / "other"
    for name in ("harness", "fmu_src", "scenarios"):
        shutil.copytree(ROOT / name, other / name, ignore=shutil.ignore_patterns("__pycache__"))
    names = ("FMU_SOURCES", "DESIGNS_DIR", "LOADER_SOURCE", "SYSTEMS_DIR", "SCENARIOS_DIR", "MAIN_SCENARIO")
    probe = f"import json; from harness import paths; print(json.dumps([str(getattr(paths, n)) for n in {names!r}]))"
    done = subprocess.run([sys.executable, *flags, "-c", probe], cwd=tmp_path, capture_output=True, text=True,
                          env={**_env(), "PYTHONPATH": str(other)}, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    found = dict(zip(names, map(Path, json.loads(done.stdout)), strict=True))
    assert all(path.is_relative_to(other) and path.exists() for path in found.values()), found


def test_the_harness_and_the_build_script_edit_no_sys_path():
    """The installed package finds its own files; nothing puts the checkout on the path."""
    sources = [*sorted((ROOT / "harness").rglob("*.py")), ROOT / "build_fmu.py"]
    edit = re.compile(r"sys\.path(\.(insert|append|extend|remove)\(|\s*\+?=|\[)")     # code, or code in a string
    edits = [f"{path.relative_to(ROOT)}:{number}" for path in sources
             for number, line in enumerate(path.read_text().splitlines(), 1) if edit.search(line)]
    assert edits == []
