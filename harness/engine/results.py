"""Simulation results: recorded time series, the CSV layout fmpy writes, the check that a
run's results are finite (the metrics themselves: `harness.definition.metrics`)."""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from harness.engine.files import atomic_file

#: Rows converted to text at a time by `write_csv` (bounds its memory to a block).
CSV_BLOCK = 4096


class NonFiniteError(ValueError):
    """A run's results hold NaN or infinity: the run failed (and JSON has no NaN).

    Attributes
    ----------
    problems : list of str
        ``"plant.a_z = nan from t = 0.012 s"`` per signal, ``"metric az_rms = inf"`` per
        metric.
    """

    def __init__(self, problems: list[str]):
        shown = "; ".join(problems[:6]) + (f"; and {len(problems) - 6} more" if len(problems) > 6 else "")
        super().__init__(f"non-finite results, the run failed: {shown}")
        self.problems = problems


@dataclass(frozen=True, eq=False)
class Result:
    """Time series of named variables on the communication grid.

    Attributes
    ----------
    time : ndarray, shape (n,)
        s, ``start + k * step``.
    names : tuple of str
        Qualified names "component.variable" of the columns.
    values : ndarray, shape (n, len(names))
    info : dict
        Run facts: ``steps``, ``wall_time_s`` (whole run), ``step_time_s`` (stepping loop),
        ``step_cpu_s`` (its process CPU time).
    """

    time: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray
    info: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"{name!r} was not recorded; recorded: {', '.join(self.names)}") from None

    def select(self, names) -> "Result":
        """The result with only the columns ``names``, in that order."""
        names = tuple(names)
        return Result(self.time, names, np.column_stack([self[n] for n in names]), self.info)

    @property
    def step(self) -> float:
        return float(self.time[1] - self.time[0])


def write_csv(path, result: Result, every: int = 1, before_replace=None) -> str:
    """Write every ``every``-th row in fmpy's layout (``fmpy.util.write_csv``), atomically.

    A header of quoted names, ``"time"`` first, then one row per time, values
    comma-separated in the shortest form that reads back to the same double (what
    fmpy's ``str(numpy.float64)`` gives). The file appears under ``path`` only when
    complete (`harness.engine.files.atomic_file`): ``fmpy.util.read_csv`` reads a cut-off CSV
    without complaint, so a killed write must not leave one under the final name.
    ``before_replace`` is called once the file is complete, right before it replaces
    ``path`` (`harness.engine.files.atomic_file`).

    Returns
    -------
    str
        SHA-256 (hex) of the file written.
    """
    digest = hashlib.sha256()
    rows = range(0, len(result.time), every)
    with atomic_file(path, before_replace=before_replace) as f:
        def write(text: str) -> None:
            f.write(text)
            digest.update(text.encode())
        write(csv_header(result.names))
        for start in range(0, len(rows), CSV_BLOCK):      # a block at a time: no text copy of the run
            index = rows[start:start + CSV_BLOCK]
            write(csv_rows(np.column_stack([result.time[index.start:index.stop:every],
                                            result.values[index.start:index.stop:every]])))
    return digest.hexdigest()


def csv_header(names) -> str:
    """The header line of `write_csv`: the quoted names, ``"time"`` first."""
    return ",".join(f'"{n}"' for n in ("time", *names)) + "\n"


def csv_rows(block: np.ndarray) -> str:
    """The lines of `write_csv` for the rows of ``block`` (time first): each value in the
    shortest form that reads back to the same double (``repr``)."""
    return "".join(",".join(map(repr, row)) + "\n" for row in block.tolist())


def non_finite_signals(result: Result) -> list[str]:
    """``"name = value from t = ... s"`` of every column holding NaN or infinity, by the
    time it first does (the first is where the run went wrong)."""
    bad = ~np.isfinite(result.values)
    columns = np.flatnonzero(bad.any(axis=0))
    first = bad[:, columns].argmax(axis=0)
    return [f"{result.names[c]} = {float(result.values[k, c])!r} from t = {result.time[k]:g} s"
            for k, c in sorted(zip(first.tolist(), columns.tolist()))]


def finite_metrics_of(result: Result, compute: Callable[[Result], dict]) -> dict:
    """``compute(result)``, the metrics of a run whose recorded signals and metrics (its
    float values) are all finite; ``compute`` is the study's (`harness.definition.metrics`):
    the engine knows no metric.

    Raises
    ------
    NonFiniteError
        Naming each non-finite signal (with the time it first is) or, for finite signals
        whose metric overflows, the metric.
    """
    problems = non_finite_signals(result)
    if problems:
        raise NonFiniteError(problems)
    values = compute(result)
    problems = [f"metric {k} = {v!r}" for k, v in values.items() if isinstance(v, float) and not math.isfinite(v)]
    if problems:
        raise NonFiniteError(problems)
    return values
