"""FMU state: fmi2GetFMUstate/SetFMUstate and Serialize/DeSerialize restore everything, bit for bit.

The closed loop road -> plant -> controller (hinf_susp, antiphase road, Gauss-Seidel at
1 ms, as harness/engine/master.py couples it) is stepped to t = 1 s, the state of all three FMUs
is taken, and the loop runs on to 2 s. Setting the states back, de-serializing them into
the same instances, and de-serializing them into fresh instances must each repeat that
second of outputs exactly (np.array_equal: the same code on the same doubles).

Refused states -- bytes of another FMU, garbage, pickles, another parameter set, the
wrong mode -- are tried in a child process (a crash cannot take pytest down): each gives
a logged error naming the reason, no fmi2Fatal, refuses the next step (fmi2Discard), and
a valid state set afterwards repeats the reference steps. States in the right format with
impossible contents (a step of 0, NaN, wrong shapes, another version) are tried on the
slave class directly, in Python. Also: a state taken before exitInitializationMode
carries the parameters into a fresh instance, and the core classes' state()/restore().
"""
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from semiactive.controller import DiscreteController, HinfRuntime
from semiactive.fmi import MAX_STATE_BYTES, STATE_FORMAT, STATE_VERSION
from semiactive.parameters import PlantParams
from semiactive.plant import DiscretePlant

from harness.engine.fmu import Slave

ROOT = Path(__file__).resolve().parents[1]
H = 1e-3
N = 1000                         # steps per second
FILES = {"road": "Road", "plant": "VehiclePlant", "controller": "HinfController"}
PARAMETERS = {"road": {"phase": "antiphase", "road_class": "C"}, "plant": {},
              "controller": {"design": "hinf_susp"}}
WHEELS = range(1, 5)


class Loop:
    """The three FMUs coupled as the harness's Gauss-Seidel master does."""

    def __init__(self, fmu_dir, suffix=""):
        self.slaves = {}
        for name, model in FILES.items():
            slave = Slave(fmu_dir / f"{model}.fmu", name + suffix)
            self.slaves[name] = slave
            slave.instantiate(0.0, 3.0)
            slave.set_start_values(PARAMETERS[name])
            slave.enter_initialization()
            slave.exit_initialization()
        road, plant, controller = (self.slaves[n] for n in FILES)
        self.z_r = road.vr(*[f"z_r{i}" for i in WHEELS])
        self.plant_in = plant.vr(*[f"z_r{i}" for i in WHEELS], *[f"c_cmd{i}" for i in WHEELS])
        self.plant_out = [v.valueReference for v in plant.md.modelVariables if v.causality == "output"]
        measured = plant.vr(*[f"a_z{i}" for i in WHEELS], *[f"v_s{i}" for i in WHEELS])
        self.measured = [self.plant_out.index(vr) for vr in measured]
        self.controller_in = controller.vr(*[f"a_z{i}" for i in WHEELS], *[f"v_s{i}" for i in WHEELS])
        self.controller_out = controller.vr(*[f"c_cmd{i}" for i in WHEELS], *[f"F_cmd{i}" for i in WHEELS])

    def run(self, k0: int, n: int) -> np.ndarray:
        """Steps k0 .. k0 + n - 1; per step the road, plant and controller outputs."""
        road, plant, controller = (self.slaves[name].fmu for name in FILES)
        command = controller.getReal(self.controller_out)
        rows = []
        for k in range(k0, k0 + n):
            t = k * H
            road.doStep(t, H)
            z_r = road.getReal(self.z_r)
            plant.setReal(self.plant_in, z_r + command[:4])
            plant.doStep(t, H)
            y = plant.getReal(self.plant_out)
            controller.setReal(self.controller_in, [y[i] for i in self.measured])
            controller.doStep(t, H)
            command = controller.getReal(self.controller_out)
            rows.append(z_r + y + command)
        return np.array(rows)

    def get_states(self) -> dict:
        return {name: slave.fmu.getFMUstate() for name, slave in self.slaves.items()}

    def set_states(self, states) -> None:
        for name, slave in self.slaves.items():
            slave.fmu.setFMUstate(states[name])

    def errors(self) -> list[str]:
        return [m for slave in self.slaves.values() for m in slave.messages
                if m.startswith(("[error]", "[fatal]"))]

    def close(self, states=()) -> None:
        for group in states:                    # before the instances: fmi2FreeFMUstate needs one
            for name, state in group.items():
                self.slaves[name].fmu.freeFMUstate(state)
        for slave in self.slaves.values():
            slave.close()


@pytest.fixture(scope="module")
def reference(fmu_dir):
    """Loop A at t = 1 s: its states (objects and bytes) and the outputs from 1 s to 2 s."""
    loop = Loop(fmu_dir)
    loop.run(0, N)
    states = loop.get_states()
    data = {name: loop.slaves[name].fmu.serializeFMUstate(s) for name, s in states.items()}
    ahead = loop.run(N, N)
    extra = []                                  # states the tests make, freed at the end
    yield {"loop": loop, "states": states, "data": data, "ahead": ahead, "extra": extra}
    loop.close([states, *extra])


def test_the_continuation_is_not_trivial(reference):
    """The second compared moves every part: road, plant, H-infinity force and damping."""
    ahead, loop = reference["ahead"], reference["loop"]
    assert np.all(np.ptp(ahead, axis=0)[:4] > 0)                                # z_r1..4
    assert np.ptp(ahead[:, 4:8]) > 0.1                                          # a_z1..4 of the plant
    assert np.all(np.ptp(ahead[:, -8:], axis=0) > 0)                            # c_cmd, F_cmd
    assert loop.errors() == []


def test_set_state_repeats_the_continuation_bit_for_bit(reference):
    loop = reference["loop"]
    loop.set_states(reference["states"])
    assert np.array_equal(loop.run(N, N), reference["ahead"])
    loop.set_states(reference["states"])              # a state can be set again
    assert np.array_equal(loop.run(N, 100), reference["ahead"][:100])
    assert loop.errors() == []


def test_deserialized_state_repeats_the_continuation_bit_for_bit(reference):
    loop = reference["loop"]
    copies = {name: loop.slaves[name].fmu.deSerializeFMUstate(d) for name, d in reference["data"].items()}
    reference["extra"].append(copies)
    loop.set_states(copies)
    assert np.array_equal(loop.run(N, N), reference["ahead"])
    assert loop.errors() == []


def test_deserialized_state_in_fresh_instances_repeats_the_continuation(reference, fmu_dir):
    fresh = Loop(fmu_dir, suffix="_fresh")        # initialized with the same parameters, at t = 0
    copies = {name: fresh.slaves[name].fmu.deSerializeFMUstate(d) for name, d in reference["data"].items()}
    try:
        fresh.set_states(copies)
        assert np.array_equal(fresh.run(N, N), reference["ahead"])
        assert fresh.errors() == []
    finally:
        fresh.close([copies])


def test_the_serialized_state_is_a_versioned_npz_without_pickles(reference):
    data, plant = reference["data"]["plant"], reference["loop"].slaves["plant"]
    assert len(data) < MAX_STATE_BYTES
    with np.load(io.BytesIO(data), allow_pickle=False) as archive:
        arrays = {key: archive[key] for key in archive.files}
    assert str(arrays["format"]) == STATE_FORMAT and int(arrays["version"]) == STATE_VERSION
    assert str(arrays["model"]) == "VehiclePlant" and str(arrays["guid"]) == plant.md.guid
    assert bool(arrays["initialized"]) and str(arrays["refusal"]) == ""
    assert {"runtime.w", "runtime.y", "runtime.dt"} <= set(arrays)
    assert float(arrays["runtime.dt"]) == H
    assert all(a.dtype != object for a in arrays.values())


STARTS = {   # non-default parameters set before initialization, and a constant input
    "Road": ({"V": 22.0, "seed": 7, "road_class": "D", "phase": "antiphase"}, {}),
    "VehiclePlant": ({"V": 25.0, "C_f": 2600.0, "K_f": 35000.0}, {"z_r1": 0.01, "c_cmd2": 4000.0}),
    "HinfController": ({"design": "hinf_nosusp", "C_f": 2400.0}, {"a_z1": 0.5, "v_s3": 0.2}),
}


@pytest.mark.parametrize("model", tuple(STARTS))
def test_a_state_before_initialization_carries_the_parameters(fmu_dir, model):
    """Taken in initialization mode and set into a fresh instance (with the defaults)
    before its exitInitializationMode: both then run alike."""
    parameters, inputs = STARTS[model]
    path = fmu_dir / f"{model}.fmu"
    with Slave(path, "source") as source, Slave(path, "target") as target:
        source.instantiate(0.0, 1.0)
        source.set_start_values({**parameters, **inputs})
        source.enter_initialization()
        data = source.fmu.serializeFMUstate(state := source.fmu.getFMUstate())
        source.fmu.freeFMUstate(state)
        target.instantiate(0.0, 1.0)
        target.enter_initialization()
        copy = target.fmu.deSerializeFMUstate(data)
        target.fmu.setFMUstate(copy)
        target.fmu.freeFMUstate(copy)
        outputs = [v.valueReference for v in source.md.modelVariables if v.causality == "output"]
        runs = []
        for slave in (source, target):
            slave.exit_initialization()
            rows = [slave.fmu.getReal(outputs)]
            for k in range(50):
                slave.do_step(k * H, H)
                rows.append(slave.fmu.getReal(outputs))
            runs.append(rows)
        assert runs[0] == runs[1]
        names = [n for n in parameters if source.variables[n].type == "Real"]
        assert target.fmu.getReal(target.vr(*names)) == [parameters[n] for n in names]
        assert not [m for m in source.messages + target.messages if m.startswith("[error]")]


def test_plant_restore_rebuilds_the_discretisation_for_the_state_step():
    p = PlantParams()
    plant = DiscretePlant(p, H)
    rng = np.random.default_rng(3)
    inputs = [(rng.normal(scale=0.01, size=4), rng.uniform(500.0, 8000.0, size=4)) for _ in range(60)]
    for z_r, c in inputs[:30]:
        plant.step(z_r, c)
    state = plant.state()
    ahead = [plant.step(z_r, c) or plant.y.copy() for z_r, c in inputs[30:]]
    other = DiscretePlant(p, 2 * H)
    restored = other.restore(state)
    assert restored is not other and restored.dt == H
    assert np.array_equal([restored.step(z_r, c) or restored.y.copy() for z_r, c in inputs[30:]], ahead)
    assert plant.restore(state) is plant


def test_hinf_runtime_state_round_trips(fmu_dir, tmp_path):
    import zipfile
    with zipfile.ZipFile(fmu_dir / "HinfController.fmu") as z:
        (tmp_path / "d.npz").write_bytes(z.read("resources/controllers/hinf_susp.npz"))
    design = DiscreteController.load(tmp_path / "d.npz")
    runtime = HinfRuntime(design, (2000.0, 2000.0, 1300.0, 1300.0), 100.0, 10000.0, 0.1)
    rng = np.random.default_rng(5)
    measurements = [(rng.normal(size=4), rng.normal(scale=0.3, size=4)) for _ in range(40)]
    for a_z, v_s in measurements[:20]:
        runtime.step(a_z, v_s)
    state = runtime.state()
    ahead = [tuple(map(list, runtime.step(a_z, v_s))) for a_z, v_s in measurements[20:]]
    runtime.reset()
    runtime.restore(state)
    assert [tuple(map(list, runtime.step(a_z, v_s))) for a_z, v_s in measurements[20:]] == ahead


def _slave_class(model: str):
    """The slave class from fmu_src under another module name: importing it as
    ``VehiclePlant`` would make the FMUs loaded in this process use it (pythonfmu imports
    the slave module by name)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(f"_state_test_{model}", ROOT / "fmu_src" / f"{model}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, model)


CRAFTED = {   # id: (changes to a valid plant state, a fragment of the logged reason)
    "dt": (lambda v: {"runtime.dt": np.array(0.0)}, "its step dt = 0.0 s is not allowed: finite and > 0"),
    "nan": (lambda v: {"runtime.w": np.full_like(v["runtime.w"], np.nan)},
            "its internal state 'w' is not finite"),
    "shape": (lambda v: {"runtime.w": np.zeros(3)},
              "its internal state 'w' is float64[3]; this instance's is float64["),
    "extra": (lambda v: {"runtime.extra": np.zeros(2)},
              "its internal state 'extra' is float64[2]; this instance's is none"),
    "version": (lambda v: {"version": np.array(99)},
                f"its format version is '99'; this FMU reads version {STATE_VERSION}"),
    "format": (lambda v: {"format": np.array("something else")},
               "it is not an FMU state in this project's format"),
    "interface": (lambda v: {"interface": np.array("0123456789abcdef")},
                  "it was taken from a VehiclePlant with other variables"),
    "values": (lambda v: {"real": np.zeros(3)}, "its real values are float64[3]; this FMU has"),
    "flag": (lambda v: {"initialized": np.zeros(2, dtype=bool)},
             "its flag 'initialized' is missing or not a scalar"),
}


@pytest.mark.parametrize("case", tuple(CRAFTED))
def test_a_crafted_state_is_refused_and_a_valid_one_still_restores(case):
    """States in the right format with impossible contents, on the slave class directly
    (pure Python: a mistake here raises instead of crashing a host)."""
    changes, reason = CRAFTED[case]
    cls = _slave_class("VehiclePlant")
    slave = cls(instance_name="crafted", resources=None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    inputs = list(range(slave.table.input_slice.start, slave.table.input_slice.stop))   # z_r, c_cmd, delta_f
    for k in range(10):
        slave.set_real(inputs, [0.001 * k] * 4 + [3000.0] * 4 + [0.0])
        slave.do_step(k * H, H)
    valid = cls._fmu_state_from_bytes(cls._fmu_state_to_bytes(slave._get_fmu_state()))
    slave.do_step(10 * H, H)
    ahead = slave.get_real(slave.table.kinds["real"])
    slave.log_queue.clear()
    slave._set_fmu_state({**valid, **changes(valid)})
    messages = [m.msg for m in slave.log_queue]
    assert len(messages) == 1 and reason in messages[0], messages
    assert messages[0].startswith("fmi2SetFMUstate: state refused: ")
    assert slave.do_step(10 * H, H) is False                   # refused until a valid state
    slave._set_fmu_state(valid)
    assert slave.do_step(10 * H, H) is True
    assert slave.get_real(slave.table.kinds["real"]) == ahead


# The child process of the refusal test: prints one JSON line.
REFUSAL_SCRIPT = r"""
import io, json, pickle, sys
import numpy as np
from fmpy.fmi1 import FMICallException
from harness.engine.fmu import Slave

fmus, marker = sys.argv[1], sys.argv[2]
H = 1e-3

def status(call, *args):
    try:
        return 0, call(*args)
    except FMICallException as error:
        return error.status, None

def started(model, name, parameters=(), initialize=True):
    slave = Slave(f"{fmus}/{model}.fmu", name)
    slave.instantiate(0.0, 1.0)
    slave.set_start_values(dict(parameters))
    if initialize:
        slave.enter_initialization()
        slave.exit_initialization()
    return slave

class Marker:                       # unpickling it would create the marker file
    def __reduce__(self):
        return (open, (marker, "w"))

plant = started("VehiclePlant", "plant")
outputs = [v.valueReference for v in plant.md.modelVariables if v.causality == "output"]
c_cmd = plant.vr("c_cmd1", "c_cmd2", "c_cmd3", "c_cmd4")

def steps(slave, k0, n=3):
    rows = []
    for k in range(k0, k0 + n):
        slave.fmu.setReal(c_cmd, [3000.0 + 100 * k] * 4)
        code, _ = status(slave.fmu.doStep, k * H, H)
        if code:
            return code
        rows.append(slave.fmu.getReal(outputs))
    return rows

steps(plant, 0, 20)
valid = plant.fmu.getFMUstate()
reference = steps(plant, 20)
road = started("Road", "road")
road_state = road.fmu.getFMUstate()
other_v = started("VehiclePlant", "plant_v20", {"V": 20.0})
before = started("VehiclePlant", "plant_pre", initialize=False)
before.fmu.enterInitializationMode()
npz = io.BytesIO()
np.savez(npz, format=np.array("semiactive-fmu-state"), evil=np.array([Marker()], dtype=object))
plant_bytes = plant.fmu.serializeFMUstate(valid)
cases = {
    "another FMU's bytes": road.fmu.serializeFMUstate(road_state),
    "another FMU's state object": road_state,
    "garbage": b"this is not a serialized FMU state \x00\xff\x7f",
    "no bytes": b"",
    "truncated": plant_bytes[: len(plant_bytes) // 2],
    "a pickle": pickle.dumps(Marker()),
    "an npz with a pickled object": npz.getvalue(),
    "other parameters": other_v.fmu.serializeFMUstate(other_v.fmu.getFMUstate()),
    "before initialization": before.fmu.serializeFMUstate(before.fmu.getFMUstate()),
}
report = {}
for case, given in cases.items():
    n = len(plant.messages)
    code = 0
    if isinstance(given, bytes):
        code, given = status(plant.fmu.deSerializeFMUstate, given)
    set_code = status(plant.fmu.setFMUstate, given)[0] if code == 0 else None
    after = steps(plant, 20, 1)                          # refused: fmi2Discard
    refused = plant.messages[n:]
    set_valid = status(plant.fmu.setFMUstate, valid)[0]
    report[case] = {"deserialize": code, "set": set_code, "messages": refused,
                    "step_after": after if isinstance(after, int) else 0,
                    "recovered": set_valid == 0 and steps(plant, 20) == reference}

# An initialized state into an instance that is not initialized yet.
fresh = started("VehiclePlant", "plant_new", initialize=False)
fresh.fmu.enterInitializationMode()
n = len(fresh.messages)
copy = fresh.fmu.deSerializeFMUstate(plant_bytes)
report["initialized state, instance not initialized"] = {
    "deserialize": 0, "set": status(fresh.fmu.setFMUstate, copy)[0],
    "messages": fresh.messages[n:], "step_after": None, "recovered": None}
print(json.dumps(report))
"""

#: case -> a fragment of the logged reason.
REASONS = {
    "another FMU's bytes": "it is a state of 'Road', not of 'VehiclePlant'",
    "another FMU's state object": "it is a state of 'Road', not of 'VehiclePlant'",
    "garbage": "the 38 bytes given to fmi2DeSerializeFMUstate are not a serialized FMU state of "
               "this project (BadZipFile",
    "no bytes": "the 0 bytes given to fmi2DeSerializeFMUstate are not a serialized FMU state",
    "truncated": "are not a serialized FMU state of this project (BadZipFile",
    "a pickle": "are not a serialized FMU state of this project (BadZipFile",
    "an npz with a pickled object": "allow_pickle=False",
    "other parameters": "it was taken with V = 20.0 and this instance has V = 16.7: initialize it "
                        "with the same parameters",
    "before initialization": "it was taken before exitInitializationMode and this instance is "
                             "initialized",
    "initialized state, instance not initialized": "it was taken after exitInitializationMode and "
                                                   "this instance is not initialized yet",
}


@pytest.fixture(scope="module")
def refusals(fmu_dir, tmp_path_factory):
    marker = tmp_path_factory.mktemp("state") / "unpickled"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", REFUSAL_SCRIPT, str(fmu_dir), str(marker)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"exit status {done.returncode}\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return json.loads(done.stdout.strip().splitlines()[-1]), marker


@pytest.mark.parametrize("case", tuple(REASONS))
def test_a_refused_state_is_a_logged_error_not_a_crash(refusals, case):
    report, marker = refusals
    r = report[case]
    assert r["deserialize"] == 0 and r["set"] == 0       # pythonfmu cannot return fmi2Error
    errors = [m for m in r["messages"] if m.startswith("[error] fmi2SetFMUstate: state refused: ")]
    assert len(errors) == 1 and REASONS[case] in errors[0], r["messages"]
    assert errors[0].endswith("every step is refused until a valid state is set")
    assert not any(m.startswith("[fatal]") for m in r["messages"])
    if r["step_after"] is not None:
        assert r["step_after"] == 2                      # fmi2Discard: the refusal holds
        assert any("FMU state refused: " in m and "step refused" in m for m in r["messages"])
        assert r["recovered"], "a valid state set after the refusal does not repeat the steps"
    assert not marker.exists(), "a pickle from the host was loaded"
