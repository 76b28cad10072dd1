"""``harness plot``'s figure: one run's signals, each as a time history and a PSD.

The PSD is the comparison's (`harness.design_report.psd`, Fig. 18's two-resolution
estimate) of the signal after the first `T_SKIP` seconds, as the metrics see it. The
signals are chosen and read by `harness.api.plot`; this module only draws them.
"""
from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure  # no pyplot: PNGs through Agg, no display needed

from harness.definition.metrics import T_SKIP
from harness.design_report import psd
from harness.engine.files import atomic_file

#: Samples after `T_SKIP` a PSD needs (Welch with fewer has no frequency above zero).
MIN_PSD_SAMPLES = 8


def draw(time: np.ndarray, signals: dict, path, title: str = "") -> Path:
    """Draw ``signals`` (name -> array over ``time``) to the PNG ``path``, atomically: a row
    per signal, its time history over the whole record on the left, its PSD after
    `T_SKIP` on the right (log-log; linear where the PSD has no positive value, as a
    signal that is zero by symmetry).

    Raises
    ------
    ValueError
        If the record holds fewer than `MIN_PSD_SAMPLES` samples after `T_SKIP`.
    """
    time = np.asarray(time, dtype=float)
    keep = time >= T_SKIP
    if keep.sum() < MIN_PSD_SAMPLES or time.size < 2:
        raise ValueError(f"{title or 'the run'}: {int(keep.sum())} samples after t = {T_SKIP:g} s, "
                         f"a PSD needs at least {MIN_PSD_SAMPLES}")
    dt = float(time[1] - time[0])
    fig = Figure(figsize=(11, 2.6 * len(signals) + 0.6), layout="tight")
    axes = fig.subplots(len(signals), 2, squeeze=False)
    for (name, x), (history, spectrum) in zip(signals.items(), axes):
        x = np.asarray(x, dtype=float)
        history.plot(time, x, lw=0.7)
        history.set(xlabel="time [s]", ylabel=name, title=f"{name}: time history")
        f, p = psd(x[keep], dt)
        positive = (f > 0) & (p > 0)
        if positive.any():
            spectrum.loglog(f[positive], p[positive], lw=0.8)
        else:
            spectrum.plot(f, p, lw=0.8)
        spectrum.set(xlabel="frequency [Hz]", ylabel=f"PSD of {name} [unit²/Hz]",
                     title=f"{name}: PSD after {T_SKIP:g} s")
        for ax in (history, spectrum):
            ax.grid(True, which="both", alpha=0.3)
    if title:
        fig.suptitle(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    path = Path(path)
    with atomic_file(path, "wb") as out:
        out.write(buf.getvalue())
    return path
