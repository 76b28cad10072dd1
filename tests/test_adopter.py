"""What an adopter checks first (issue 19 item 9): ``--version`` prints pyproject.toml's
version; CITATION.cff is Citation File Format 1.2.0 with the keys it requires and the paper
as its reference, no author invented; LICENSE is the BSD-3-Clause text; CHANGELOG.md names
the version; the README has its "Platforms" and "Licence" sections, and what the licence
note says of the FMUs holds: none ships code that imports slycot or python-control."""
import importlib.metadata
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
import yaml  # PyYAML: a dependency of dask, so of every install (not of the project itself)

from harness import __main__ as cli

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
#: The top-level keys of a CFF 1.2.0 file (its schema.json's properties; the schema allows
#: no others) and those it requires; a reference's required keys.
CFF_KEYS = {"abstract", "authors", "cff-version", "commit", "contact", "date-released", "doi", "identifiers",
            "keywords", "license", "license-url", "message", "preferred-citation", "references", "repository",
            "repository-artifact", "repository-code", "title", "type", "url", "version"}
CFF_REQUIRED = {"authors", "cff-version", "message", "title"}
REFERENCE_REQUIRED = {"authors", "title", "type"}


def section(text: str, heading: str) -> str:
    """The body of the markdown section ``## heading``."""
    match = re.search(rf"^## {re.escape(heading)}\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert match, f"no section '## {heading}'"
    return match.group(1)


def paper_title() -> str:
    """The paper's title as the README's first paragraph quotes it."""
    readme = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    return re.search(r'the paper "([^"]+)"', readme).group(1)


def test_version_prints_the_version_of_pyproject_toml():
    assert cli.DISTRIBUTION == PYPROJECT["name"]
    commands = [[sys.executable, "-m", "harness", "--version"]]
    script = Path(sys.executable).with_name("semiactive")         # the console script, where installed
    if script.is_file():
        commands.append([str(script), "--version"])
    for command in commands:
        done = subprocess.run(command, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        assert done.stdout == f"{PYPROJECT['name']} {PYPROJECT['version']}\n"


def test_version_without_an_install_is_read_from_pyproject_toml(monkeypatch):
    def not_installed(name):
        raise importlib.metadata.PackageNotFoundError(name)
    monkeypatch.setattr(importlib.metadata, "version", not_installed)
    assert cli.version() == PYPROJECT["version"]


def test_citation_cff_has_the_keys_cff_1_2_0_requires_and_the_paper_as_reference():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))
    assert CFF_REQUIRED <= set(cff) <= CFF_KEYS
    assert cff["cff-version"] == "1.2.0" and cff["message"].strip() and cff["title"].strip()
    assert cff["version"] == PYPROJECT["version"] and cff["license"] == "BSD-3-Clause"
    references = cff["references"]
    for work in [cff, *references]:
        assert work["authors"], "CFF requires at least one author"
        for author in work["authors"]:
            assert author.get("name", "").strip() or author.get("family-names", "").strip()
    paper, = (r for r in references if r["title"] == paper_title())
    assert REFERENCE_REQUIRED <= set(paper) and paper.get("collection-type") == "book"    # a chapter
    # The text names no authors: they are referred to by the work's title, none invented.
    names = [a.get("name", "") for a in paper["authors"]]
    assert not any("family-names" in a for a in paper["authors"])
    assert all(paper_title() in " ".join(name.split()) for name in names)


def test_license_is_the_bsd_3_clause_text():
    text = " ".join((ROOT / "LICENSE").read_text(encoding="utf-8").split())
    assert text.startswith("BSD 3-Clause License Copyright (c) ")
    for clause in ("1. Redistributions of source code must retain the above copyright notice",
                   "2. Redistributions in binary form must reproduce the above copyright notice",
                   "3. Neither the name of the copyright holder nor the names of its contributors may be used "
                   "to endorse or promote products derived from this software without specific prior written "
                   "permission.",
                   'THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS"'):
        assert clause in text


def test_changelog_is_in_keep_a_changelog_form_and_names_the_version():
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert text.startswith("# Changelog\n") and "keepachangelog.com" in text
    unreleased = section(text, "[Unreleased]")
    assert f"Version {PYPROJECT['version']}." in unreleased
    assert re.search(r"^### Added$", unreleased, re.M)


def test_readme_says_what_is_tested_and_what_the_synthesis_extra_s_licence_means():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    platforms = " ".join(section(readme, "Platforms").replace("**", "").split())
    for word in ("Linux x86_64", "CPython 3.11", "fmpy", "libcosim", "Ecos", "C host",
                 "Windows", "macOS", "aarch64"):
        assert word in platforms
    # The tool versions it names are the tested ones (constraints.txt).
    pins = dict(line.lower().split("==") for line in (ROOT / "constraints.txt").read_text().split() if "==" in line)
    for package in ("fmpy", "libcosimpy", "ecospy"):
        assert f"{package} {pins[package]}" in platforms
    licence = " ".join(section(readme, "Licence").replace("**", "").split())
    assert "BSD-3-Clause" in licence and "slycot, licensed GPL-2.0" in licence and "[synthesis]" in licence
    assert 'README, "Platforms"' in (ROOT / "docs" / "interoperability.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("name", ["Road.fmu", "VehiclePlant.fmu", "HinfController.fmu"])
def test_no_fmu_ships_code_that_imports_slycot_or_python_control(fmu_dir, name):
    # The README's licence note: the FMUs can go out under BSD-3-Clause (and pythonfmu's MIT).
    imports = re.compile(r"^\s*(import|from)\s+(slycot|control)\b", re.M)
    with zipfile.ZipFile(fmu_dir / name) as z:
        sources = [n for n in z.namelist() if n.endswith(".py")]
        assert sources
        assert [n for n in sources if imports.search(z.read(n).decode("utf-8"))] == []
