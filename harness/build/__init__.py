"""Building the project's FMUs with pythonfmu: ``semiactive build [--out DIR]``
(`harness.build.cli`; build_fmu.py in a checkout).

Each FMU carries in its resources the modules of the model package ``semiactive`` that its
slave imports (`harness.build.fmu.local_modules`; not the build-time ``synthesis``), so it
runs in any host whose Python has numpy and scipy (docs/fmus.md). All its Python code --
the slave script, that package and the pythonfmu package pythonfmu embeds -- lives under
names of its own (`harness.build.isolate`), so that FMUs sharing one interpreter never run
each other's code nor the installed package's (docs/fmus.md, "Self-contained").
HinfController.fmu also carries its H-infinity designs as data
(``resources/controllers/*.npz``): the shipped ones, or synthesised at build time and
cached by their inputs (``--synthesize``, ``--cache``; `harness.build.design_files`), so the
FMU needs neither slycot nor control. With all three FMUs in the output directory, the
closed loop of the paper's main scenario is written next to them as
``SemiActiveSuspension.ssp`` and ``OspSystemStructure.xml``, and that of the
coordinate-road scenario as ``SemiActiveSuspension_paper_coordinate.ssp``: one SSP per
scenario, its one parameter set named after it (harness/structure/,
docs/interoperability.md).

On Linux every FMU's binary is then replaced by the project's loader
(`harness.build.loader.install_loader`, fmu_src/native/pythonfmu_loader.c compiled with
gcc): the FMU loads and exits cleanly in any FMI host, with no LD_PRELOAD or PYTHONHOME,
bound to the Python environment that built it (docs/interoperability.md, "Running from
C/C++ hosts"). `harness.build.fmu.build_fmu` does both for one slave script; the studies'
controller FMUs and the benchmark's FmiFloor.fmu are built with it too.

The modules, by job: `fmu` (the builder), `isolate` (the FMU's code renamed), `loader`
(the loader compiled and installed), `zips` (an FMU's archive rewritten), `design_files` (the
controller's designs and their update), `cli` (the command line).
"""
