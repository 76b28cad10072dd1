"""Memory per load: what ``fmpy.simulate_fmu`` keeps of each run (docs/interoperability.md,
"Instances and memory").

``simulate_fmu`` extracts the FMU to a fresh folder on every call, loads its binary from
there, frees it and removes the folder. Before the loader unloaded pythonfmu's binary
with itself (fmu_src/native/pythonfmu_loader.c, step 4) and kept pythonfmu from executing
the slave's file again on every instantiation, each call kept that folder's two binaries
mapped and a new copy of the slave's classes, and one more sys.path entry: about 354 kB
per call (VehiclePlant), where a plain pythonfmu FMU keeps about 7-13 kB (the classes it
re-creates). Here each FMU runs 100 short ``simulate_fmu`` calls in a child process, and
its resident memory (/proc/self/statm; not ru_maxrss, a high-water mark inherited across
fork and exec) must grow per call by at most twice what a plain pythonfmu FMU's does,
measured the same way in the same test (the issue's target), and sys.path not at all.

Measured from call 20 to call 100 (the first calls import and warm caches), with
transparent huge pages off for the child (prctl), ``PYTHONMALLOC=malloc`` and glibc's mmap
threshold fixed at its default 128 kiB (``MALLOC_MMAP_THRESHOLD_``): otherwise a 2 MiB huge
page or a 1 MiB Python arena appears in one step now and then, and glibc, once a large
block is freed, raises the threshold to its size, so that the road's 15 MB profile of the
next run comes from the heap and leaves it fragmented (Road: 24.9 kB per call in one
fresh-clone run, 4.5-4.7 kB in four others; 1.4-1.5 kB in four with the threshold fixed):
steps of a few MB over 80 calls that the allocator would reuse later, as large as the
growth being measured.
"""
import json
import subprocess
import sys
import textwrap

import pytest

FMUS = ("VehiclePlant", "Road", "HinfController")
CALLS, WARM = 100, 20

CHILD = r"""
import ctypes, gc, json, os, sys
import fmpy
if ctypes.CDLL(None).prctl(41, 1, 0, 0, 0) != 0:       # PR_SET_THP_DISABLE
    raise SystemExit("prctl(PR_SET_THP_DISABLE) failed")
path, calls, warm = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
start = json.loads(sys.argv[4])
def resident():
    gc.collect()
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
for call in range(calls):
    if call == warm:
        before, entries = resident(), len(sys.path)
    fmpy.simulate_fmu(path, stop_time=0.01, output_interval=1e-3, start_values=start)
print(json.dumps([(resident() - before) / (calls - warm), len(sys.path) - entries]))
"""

TRIVIAL = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class Trivial(Fmi2Slave):
    """A plain pythonfmu FMU: one output, the time."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.t = 0.0
        self.register_variable(Real("t", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.t = current_time + step_size
        return True
'''


def growth_per_call(path, start=None) -> tuple[float, int]:
    """Bytes of resident memory one ``simulate_fmu`` call of ``path`` keeps, in a child, and
    the growth of sys.path over the measured calls."""
    done = subprocess.run([sys.executable, "-c", CHILD, str(path), str(CALLS), str(WARM), json.dumps(start or {})],
                          env={"PATH": "/usr/bin:/bin", "PYTHONMALLOC": "malloc",
                               "MALLOC_MMAP_THRESHOLD_": "131072"}, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    grown, entries = json.loads(done.stdout.splitlines()[-1])
    return grown, entries


@pytest.fixture(scope="module")
def plain(tmp_path_factory) -> float:
    """A plain pythonfmu FMU's growth per call (pythonfmu's own binary, no loader)."""
    folder = tmp_path_factory.mktemp("plain")
    (folder / "Trivial.py").write_text(textwrap.dedent(TRIVIAL))
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", "Trivial.py", "-d", "."], cwd=folder,
                   check=True, capture_output=True)
    return growth_per_call(folder / "Trivial.fmu")[0]


@pytest.mark.slow
@pytest.mark.parametrize("name", FMUS)
def test_a_load_from_a_fresh_folder_costs_at_most_twice_a_plain_pythonfmu_fmu(fmu_dir, plain, name):
    start = {"design": "hinf_susp"} if name == "HinfController" else {}
    grown, entries = growth_per_call(fmu_dir / f"{name}.fmu", start)
    assert plain > 0            # pythonfmu keeps a copy of the slave's classes per instantiation
    assert grown <= 2 * plain, f"{name}: {grown / 1024:.1f} kB per call, plain pythonfmu {plain / 1024:.1f} kB"
    # pythonfmu adds the (deleted) extraction folder to sys.path at every instantiation;
    # the loader takes its folders out again when it is unloaded.
    assert entries == 0, f"sys.path grew by {entries} in {CALLS - WARM} calls"
