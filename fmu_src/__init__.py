"""The FMUs' sources, installed as the data package ``harness.fmu_src`` (pyproject.toml):
the slave scripts, the shipped designs (designs/) and the binaries' loader (native/).
Not imported as code: the builder (harness.build) reads these files and ships them."""
