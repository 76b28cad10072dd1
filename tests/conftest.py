"""Shared fixtures: the FMUs are built once per test session by the project's own builder.

Tests marked ``slow`` (pyproject.toml) are left out of ``make test-fast`` and run by
``make test`` (docs/testing.md). Besides the tests marked in their files, every test that
uses one of `SLOW_FIXTURES` is marked here, so that a new test using one is marked too.
"""
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import build_fmu  # noqa: E402

#: (test module, fixture) -> why a test that uses the fixture is slow.
SLOW_FIXTURES = {
    ("test_controller", "controllers"): "synthesises both H-infinity designs (SB10AD)",
    ("test_ablation", "client"): "a study on a local Dask cluster",
    ("test_baselines", "client"): "a study on a local Dask cluster",
    ("test_robustness", "client"): "a study on a local Dask cluster",
    ("test_studies", "client"): "a study on a local Dask cluster",
    ("test_instances", "cycles"): "200 load-free cycles of each FMU in child processes",
    ("test_interop", "jacobi"): "the closed loop in another tool, in a child process",
    ("test_interop", "jacobi_of"): "the closed loop in another tool or from an archive",
    ("test_figures", "study"): "the quick figures study",
}


def pytest_collection_modifyitems(items):
    for item in items:
        module = item.module.__name__.rpartition(".")[2] if item.module else ""
        if any((module, name) in SLOW_FIXTURES for name in getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """A directory with every FMU of the project, freshly built."""
    out = tmp_path_factory.mktemp("fmus")
    build_fmu.build(out)
    return out
