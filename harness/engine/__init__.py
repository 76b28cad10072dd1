"""The co-simulation engine: FMU instances (`fmu`), the master that steps them
(`master`), the system as data and its rules (`system`), results and the check that
they are finite (`results`), files written atomically (`files`).

It knows nothing of scenarios, studies, the paper's metrics (`harness.definition.metrics`)
or file formats: it imports only fmpy, numpy and the standard library, not even the
model package.
"""
