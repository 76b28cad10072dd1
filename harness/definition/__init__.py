"""The run definition, as data: the typed reading of data files (`config`), system files
(`systems`, ``systems/*.toml``) and scenarios (`scenario`) with the mapping of their keys
to the FMUs' start values, and the catalogue of the metrics a run is judged by (`metrics`).

It imports the engine (the `System` it builds, the master's `Event`), the model package
(parameters, domain constants) and `harness.paths`; never system structure files,
the runner or the tools.
"""
