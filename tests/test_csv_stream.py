"""The CSV written while the run goes on (`harness.engine.csv_stream`): the file
`write_csv` writes, byte for byte; nothing left after a failed run; a child that fails is
an error naming the file."""
import hashlib
import json

import pytest

from harness import runner
from harness.__main__ import main
from harness.definition.scenario import Scenario
from harness.engine import csv_stream
from harness.engine.csv_stream import CsvStream
from harness.engine.results import write_csv

pytestmark = pytest.mark.skipif(not csv_stream.available(), reason="needs fork and a second CPU")


@pytest.mark.parametrize("record", [{}, {"every": 3}, {"variables": "all", "every": 7},
                                    {"variables": ["plant.a_y", "road.z_r3", "plant.a_z"]}])
def test_the_streamed_csv_is_the_one_write_csv_writes_byte_for_byte(fmu_dir, tmp_path, record):
    scenario = Scenario.from_data({"design": "hinf_susp", "duration": 2.5, "record": record}, "s")
    with runner.csv_stream(scenario, tmp_path / "streamed") as stream:
        result = runner.run(scenario, fmu_dir, on_rows=stream)
        assert list((tmp_path / "streamed").glob(".timeseries.csv.*.tmp"))      # written during the run
        sha = stream.finish()
    names = runner.file_columns(scenario, result.names)
    expected = write_csv(tmp_path / "after.csv", result.select(names), scenario.every)
    streamed = (tmp_path / "streamed" / "timeseries.csv").read_bytes()
    assert streamed == (tmp_path / "after.csv").read_bytes()
    assert sha == expected == hashlib.sha256(streamed).hexdigest()
    assert list((tmp_path / "streamed").iterdir()) == [tmp_path / "streamed" / "timeseries.csv"]


def test_a_stream_left_without_finish_leaves_no_file_and_no_child(fmu_dir, tmp_path):
    scenario = Scenario.from_data({"duration": 2.0}, "s")
    with pytest.raises(RuntimeError, match="the run failed"):
        with runner.csv_stream(scenario, tmp_path) as stream:
            runner.run(scenario, fmu_dir, on_rows=stream)
            raise RuntimeError("the run failed")
    assert not stream._child.is_alive()
    assert list(tmp_path.iterdir()) == []


def test_a_child_that_ends_early_is_an_error_naming_the_file(tmp_path):
    import numpy as np

    with CsvStream(tmp_path / "t.csv", lambda names: names) as stream:
        stream(("a",), np.zeros(3), np.zeros((3, 1)))
        stream._child.kill()
        stream._child.join()
        with pytest.raises(OSError, match=r"t\.csv: the process writing its rows ended with exit code -9"):
            stream.finish()
    assert list(tmp_path.iterdir()) == []


def test_the_cli_run_writes_the_same_files_with_and_without_the_stream(fmu_dir, tmp_path, monkeypatch):
    args = ["run", "--design", "hinf_susp", "--duration", "2", "--set", "record.every=2", "--fmus", str(fmu_dir)]
    assert main([*args, "--out", str(tmp_path / "streamed")]) == 0
    monkeypatch.setattr(runner, "csv_stream_available", lambda: False)
    assert main([*args, "--out", str(tmp_path / "after")]) == 0
    for name in ("timeseries.csv", "scenario.toml"):
        assert (tmp_path / "streamed" / name).read_bytes() == (tmp_path / "after" / name).read_bytes()
    timing = ("wall_time_s", "step_time_s", "step_cpu_s")
    a, b = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("streamed", "after"))
    assert {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}
