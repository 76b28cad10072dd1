"""The studies layer, a tool of the harness: the paper's studies as data and code, run on
Dask and stored run by run -- the run specs and their tasks (`runs`), their execution on
Dask (`execute`) into the run store (`store`), what a cluster fault is (`faults`: no run's
failure), a study end to end (`study`), one module
per study (`frequency_response`, `damping`, `kw2`, `comparison`, `robustness`, ...), the
verdict rule of the claims (`verdicts`), the throughput of study runs (`throughput`) and
the command line (`cli`: ``python -m harness study``, ``python -m harness.studies``). It
may import the runner (`harness.runner`), the layers below it (structure, definition,
engine, the model package `semiactive`), `harness.paths`, the comparison tool it runs
(`harness.design_report`) and the builder (`harness.build`: the controller FMUs); never
the command line. A co-simulation task imports neither control nor slycot:
`semiactive.synthesis` is imported only where a synthesis is made or specified.
"""
from harness.studies.cli import STUDIES, add_arguments, main, run
from harness.studies.comparison import Comparison
from harness.studies.damping import Damping
from harness.studies.execute import Execution, attempt, dask_client, error_info, execute, record
from harness.studies.faults import ClusterFault
from harness.studies.frequency_response import (
    RESPONSE_OUTPUTS,
    FrequencyResponse,
    antiphase_response,
    pade_phase_limit_hz,
    road_rms,
    wheel_hop_hz,
)
from harness.studies.kw2 import Kw2
from harness.studies.robustness import Robustness
from harness.studies.runs import (
    ROLL_SIGNALS,
    TASKS,
    UpstreamError,
    compare_run,
    controller_fmu,
    cosim_run,
    cosim_spec,
    run_one,
    study_scenario,
    synthesis_spec,
    synthesize_run,
)
from harness.studies.study import run_study
from harness.studies.throughput import throughput, throughput_markdown, update_section
from harness.studies.verdicts import combine, grade

__all__ = ["ROLL_SIGNALS", "TASKS", "UpstreamError", "compare_run", "controller_fmu", "cosim_run", "cosim_spec",
           "run_one", "study_scenario", "synthesis_spec", "synthesize_run", "ClusterFault", "Execution", "attempt",
           "dask_client",
           "error_info", "execute", "record", "run_study", "RESPONSE_OUTPUTS", "FrequencyResponse",
           "antiphase_response", "pade_phase_limit_hz", "road_rms", "wheel_hop_hz", "Damping", "Kw2",
           "Comparison", "Robustness", "combine", "grade", "throughput", "throughput_markdown", "update_section",
           "STUDIES", "add_arguments", "main", "run"]
