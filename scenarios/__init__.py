"""The shipped scenarios, installed as the data package ``harness.scenarios``
(pyproject.toml; `harness.paths.SCENARIOS_DIR`)."""
