"""Benchmarks: the co-simulation against the monolithic reference, in the same process
(`bench`), and the lean start of the command line (`start`).

20 s of the antiphase road at 1 ms with design hinf_susp (passive while the controller
FMU is not built). Each repeat runs the co-simulation and then the monolithic loop
`semiactive.closed_loop.simulate_monolithic` on the same scenario; medians over the repeats. Wall
time is what a user waits; process CPU time is nearly independent of other load on the
machine, so both are reported. docs/performance.md records the figures.

The FMI floor: the FMI calls of one co-simulated step, as the run made them (for this
scenario three fmi2DoStep, fmi2GetReal of 4, 31 and 4 values, fmi2SetReal of 8 values
twice), made the master's way (`Slave.bound_call`) on an FMU that does nothing
(``fmu_src/FmiFloor.py``, built for the run as the project's FMUs are, by
build_fmu.build_fmu), one instance per component of the run: what a co-simulated step
costs before any model code runs. The limit, (mono + floor) / co-sim per step, is the
share of it the co-simulation reaches.
"""
from __future__ import annotations

import ctypes
import json
import statistics
import subprocess
import sys
import tempfile
import time as clock
from contextlib import ExitStack
from pathlib import Path

from harness import runner
from harness.definition.scenario import Scenario
from harness.design_report import available_designs
from harness.engine.fmu import Slave
from harness.paths import FMU_SOURCES, SCENARIOS_DIR

FLOOR_SOURCE = FMU_SOURCES / "FmiFloor.py"


def fmi_floor(calls, repeat: int = 5, steps: int = 20000) -> tuple[float, float]:
    """s per step, wall and CPU, of ``calls`` ((name, number of values, component), a run's
    ``info["fmi_calls"]``) on the do-nothing FMU, one instance per component as in the run
    (each instance sees the calls of its component); medians of ``repeat``."""
    with tempfile.TemporaryDirectory(prefix="fmi_floor_") as tmp, ExitStack() as stack:
        # Built as every FMU of the project, its loader included (harness.build.fmu.build_fmu):
        # the floor then includes the loader's forwarding, as the co-simulation's FMUs do.
        from harness.build.fmu import build_fmu
        build_fmu(FLOOR_SOURCE, Path(tmp) / "FmiFloor.fmu")
        slaves = {}
        for _, _, component in calls:
            if component not in slaves:
                slave = stack.enter_context(Slave(Path(tmp) / "FmiFloor.fmu", component))
                slave.instantiate()
                slave.enter_initialization()
                slave.exit_initialization()
                slaves[component] = slave
        bound, keep = [], []
        for call, n, component in calls:
            slave = slaves[component]
            if call == "fmi2DoStep":
                bound.append(slave.bound_call(call, ctypes.c_double(0.0), ctypes.c_double(1e-3), 1))
                continue
            inputs = slave.vr(*(v.name for v in slave.md.modelVariables if v.causality == "input"))
            outputs = slave.vr(*(v.name for v in slave.md.modelVariables if v.causality == "output"))
            refs = outputs if call == "fmi2GetReal" else inputs
            if call not in ("fmi2GetReal", "fmi2SetReal") or n > len(refs):
                raise ValueError(f"the FMI floor cannot time {call} of {n} values: FmiFloor.fmu "
                                 f"has {len(inputs)} inputs and {len(outputs)} outputs")
            keep.append((ctypes.c_double * n)())
            bound.append(slave.bound_call(call, (ctypes.c_uint * n)(*refs[:n]), n, keep[-1]))
        walls, cpus = [], []
        for _ in range(repeat):
            t0, c0 = clock.perf_counter(), clock.process_time()
            for _ in range(steps):
                for call in bound:
                    call()
            walls.append((clock.perf_counter() - t0) / steps)
            cpus.append((clock.process_time() - c0) / steps)
    return statistics.median(walls), statistics.median(cpus)


def bench(fmu_dir, repeat: int = 5) -> dict:
    """Time ``repeat`` co-simulations and monolithic runs; medians.

    Returns
    -------
    dict
        ``design``, ``steps``, ``duration_s``, ``repeat``; medians of the co-simulation's
        stepping loop ``cosim_step_s`` (wall) and ``cosim_cpu_s`` (CPU), of its whole run
        ``cosim_wall_s`` (loading to freeing), of the monolithic loop ``mono_step_s`` and
        ``mono_cpu_s``; ``real_time_factor`` (simulated over stepping wall time),
        ``us_per_step``, and the co-simulation over monolithic ratios ``ratio`` (wall) and
        ``cpu_ratio``, each the median of the per-repeat ratios; ``fmi_calls``, the number
        of FMI calls per step, ``fmi_floor_us`` and ``fmi_floor_cpu_us``, their `fmi_floor`
        per step in us (wall, CPU); ``limit`` and ``cpu_limit``, the share of the pythonfmu
        limit the co-simulation reaches, (mono + floor) / co-sim per step (wall, CPU).
    """
    design = "hinf_susp" if "hinf_susp" in available_designs(fmu_dir) else "passive"
    scenario = Scenario.load(SCENARIOS_DIR / "paper_antiphase.toml").with_overrides(
        {"design": design, "duration": 20.0, "step": 1e-3})
    runs = []
    for _ in range(repeat):
        runs.append((runner.run(scenario, fmu_dir).info, runner.reference(scenario, fmu_dir).info))
    calls = runs[0][0]["fmi_calls"]
    floor, floor_cpu = fmi_floor(calls, repeat)

    def median(f):
        return statistics.median(f(c, m) for c, m in runs)

    step_s, steps = median(lambda c, m: c["step_time_s"]), runs[0][0]["steps"]
    cpu_s, mono_s, mono_cpu_s = (median(lambda c, m: c["step_cpu_s"]), median(lambda c, m: m["step_time_s"]),
                                 median(lambda c, m: m["step_cpu_s"]))
    return {"design": design, "steps": steps, "duration_s": scenario.duration, "repeat": repeat,
            "cosim_step_s": step_s, "cosim_cpu_s": cpu_s,
            "cosim_wall_s": median(lambda c, m: c["wall_time_s"]),
            "mono_step_s": mono_s, "mono_cpu_s": mono_cpu_s,
            "real_time_factor": scenario.duration / step_s, "us_per_step": 1e6 * step_s / steps,
            "ratio": median(lambda c, m: c["step_time_s"] / m["step_time_s"]),
            "cpu_ratio": median(lambda c, m: c["step_cpu_s"] / m["step_cpu_s"]),
            "fmi_calls": len(calls), "fmi_floor_us": 1e6 * floor, "fmi_floor_cpu_us": 1e6 * floor_cpu,
            "limit": (mono_s / steps + floor) / (step_s / steps),
            "cpu_limit": (mono_cpu_s / steps + floor_cpu) / (cpu_s / steps)}


def report(b: dict) -> str:
    """The benchmark as text lines."""
    rt = b["duration_s"]
    return "\n".join([
        f"antiphase road, design {b['design']}, {rt:g} s at 1 ms ({b['steps']} steps), "
        f"median of {b['repeat']}",
        f"co-simulation stepping   {b['cosim_step_s']:.3f} s wall  ({b['real_time_factor']:.1f} x real time, "
        f"{b['us_per_step']:.1f} us/step), {b['cosim_cpu_s']:.3f} s CPU ({rt / b['cosim_cpu_s']:.1f} x)",
        f"co-simulation whole run  {b['cosim_wall_s']:.3f} s wall  (load, instantiate, initialise, step, free)",
        f"monolithic reference     {b['mono_step_s']:.3f} s wall  ({rt / b['mono_step_s']:.1f} x real time), "
        f"{b['mono_cpu_s']:.3f} s CPU ({rt / b['mono_cpu_s']:.1f} x)",
        f"ratio co-sim / mono      {b['ratio']:.2f} wall, {b['cpu_ratio']:.2f} CPU",
        f"FMI floor                {b['fmi_floor_us']:.1f} us/step wall, {b['fmi_floor_cpu_us']:.1f} CPU (the same "
        f"{b['fmi_calls']} FMI calls on an FMU that does nothing); co-sim - mono "
        f"{b['us_per_step'] - 1e6 * b['mono_step_s'] / b['steps']:.1f} us/step",
        f"pythonfmu limit          (mono + floor) / co-sim {100 * b['limit']:.0f} % wall, "
        f"{100 * b['cpu_limit']:.0f} % CPU",
    ])


#: The run of the lean-start benchmark (`start`): ``python -c`` of the command line's
#: ``main``, with the CSV written while the run goes on, or (``after``) once it has ended.
_RUN = ("import sys\nfrom harness import runner\nfrom harness.__main__ import main\n"
        "if {after}:\n    runner.csv_stream_available = lambda: False\n"
        "sys.exit(main({argv!r}))\n")


def _wall(command, cwd) -> float:
    """s, the wall time of a command in a fresh interpreter run in the folder ``cwd`` (its
    output discarded)."""
    t0 = clock.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, cwd=cwd)
    return clock.perf_counter() - t0


def start(fmu_dir, repeat: int = 5) -> dict:
    """The lean start (docs/performance.md): the wall time of ``python -m harness --help``,
    and of ``harness run`` of the 20 s paper scenario (``scenarios/paper_antiphase.toml``)
    against its own simulation wall time, with the CSV written while the run goes on
    (``stream``, `harness.engine.csv_stream`) and after it (``after``); ``repeat``
    alternating rounds, each in fresh interpreters; medians.

    Returns
    -------
    dict
        ``help_s``; per mode ``{mode}_s`` (the command), ``{mode}_sim_s`` (its run's
        ``wall_time_s``) and ``{mode}_ratio`` (the median of the per-round ratios);
        ``repeat``; ``same_csv`` (the two modes wrote the same file).
    """
    times: dict[str, list] = {"help": [], "stream": [], "after": [], "stream_sim": [], "after_sim": []}
    with tempfile.TemporaryDirectory(prefix="lean_start_") as tmp:
        for _ in range(repeat):
            times["help"].append(_wall([sys.executable, "-m", "harness", "--help"], tmp))
            for mode in ("stream", "after"):
                argv = ["run", str(SCENARIOS_DIR / "paper_antiphase.toml"), "--fmus", str(Path(fmu_dir).resolve()),
                        "--out", str(Path(tmp) / mode)]
                times[mode].append(_wall([sys.executable, "-c", _RUN.format(after=mode == "after", argv=argv)], tmp))
                metrics = json.loads((Path(tmp) / mode / "metrics.json").read_text())
                times[f"{mode}_sim"].append(metrics["wall_time_s"])
        same = (Path(tmp) / "stream" / "timeseries.csv").read_bytes() == \
            (Path(tmp) / "after" / "timeseries.csv").read_bytes()
    out = {"repeat": repeat, "help_s": statistics.median(times["help"]), "same_csv": same}
    for mode in ("stream", "after"):
        out[f"{mode}_s"], out[f"{mode}_sim_s"] = statistics.median(times[mode]), statistics.median(times[f"{mode}_sim"])
        out[f"{mode}_ratio"] = statistics.median(t / s for t, s in zip(times[mode], times[f"{mode}_sim"]))
    return out


def start_report(b: dict) -> str:
    """`start` as text lines."""
    return "\n".join([
        f"lean start, median of {b['repeat']} alternating rounds",
        f"python -m harness --help       {b['help_s']:.3f} s (target < 0.4 s)",
        *(f"harness run paper_antiphase   {b[f'{m}_s']:.3f} s for a {b[f'{m}_sim_s']:.3f} s simulation "
          f"({b[f'{m}_ratio']:.2f} x; target < 1.5 x), CSV {label}"
          for m, label in (("stream", "written while the run goes on"), ("after", "written after the run"))),
        f"the two CSVs are {'identical' if b['same_csv'] else 'DIFFERENT'}",
    ])
