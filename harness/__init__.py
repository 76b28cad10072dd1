"""The harness: co-simulation of the project's FMUs, in layers.

Each layer imports only the layers below it (tests/test_architecture.py checks this and
that no import cycle exists, counting imports inside functions):

1. ``harness.__main__`` -- the command line; each subcommand imports what it uses only.
2. Tools: ``harness.check`` (FMI compliance), ``harness.studies`` (the paper's studies on
   Dask), ``harness.design_report`` (the comparison of the designs), ``harness.bench`` (the
   co-simulation against the monolithic loop), ``harness.build`` (the FMUs' builder),
   ``harness.api`` (the Python API) and ``harness.plot`` (``harness plot``'s figure).
3. ``harness.runner`` -- runs a scenario: the co-simulation, its monolithic reference,
   the output files.
4. ``harness.structure`` -- system structure files (SSP 1.0, OSP) written and read back.
5. ``harness.definition`` -- what a run is, as data: scenarios, system files, their keys.
6. ``harness.engine`` -- the co-simulation engine: FMU instances, the master, results.
7. ``semiactive`` (fmu_src/semiactive) -- the model package, shipped in every FMU.

``harness.paths`` (the project's paths) may be imported by every layer. What a layer
needs of one above it is passed down by the caller, never registered into it: a scenario
naming a system structure file is given the structure layer's reader
(``harness.structure.scenario_file``) as an argument.
"""
