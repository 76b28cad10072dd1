"""The frequency-response study (paper Figs. 3, 10 and 11): a linear-model computation.

The antiphase road input to lateral acceleration, roll angle and yaw rate of the passive
design model, with the exact front-to-rear delay and with its 3rd-order Pade
approximation, and the delay itself against the approximation (Fig. 10); no
co-simulation, so no runs. `control` (for `control.pade`) and `semiactive.synthesis`
(the Pade-error weight of Fig. 10) are imported where they are used, not with the module.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from semiactive.iso2631 import weighting_gain
from semiactive.parameters import PlantParams
from semiactive.road import displacement_psd
from semiactive.vehicle import passive_model

from harness.studies.about import About
from harness.studies.execute import Execution
from harness.studies.study import figure

RESPONSE_OUTPUTS = {"a_y": ("lateral acceleration", "(m/s²)/m"), "phi": ("roll angle", "rad/m"),
                    "gamma": ("yaw rate", "(rad/s)/m")}


def antiphase_response(p: PlantParams, f_hz, delay: str = "exact", pade_order: int = 3) -> dict:
    """Frequency response of the passive vehicle to the antiphase road (paper Eq. 7).

    The input is z_r1 = -z_r2 = w, z_r3 = -z_r4 = D(s) w with D = e^{-sL/V} ("exact") or
    its Pade approximation of ``pade_order`` ("pade", `control.pade`).

    Parameters
    ----------
    p : PlantParams
    f_hz : array_like
        Frequencies [Hz].
    delay : str
        "exact" or "pade".
    pade_order : int

    Returns
    -------
    dict of ndarray
        Complex responses per unit road height w [m] of ``a_y`` [m/s^2], ``phi`` [rad]
        and ``gamma`` [rad/s].
    """
    lin = passive_model(p).select(inputs=[f"z_r{i}" for i in (1, 2, 3, 4)], outputs=list(RESPONSE_OUTPUTS))
    s = 2j * np.pi * np.asarray(f_hz, dtype=float)
    tau = p.vehicle.wheelbase / p.V
    if delay == "exact":
        d = np.exp(-s * tau)
    elif delay == "pade":
        import control  # here: a co-simulation worker, which imports this module, needs no control

        num, den = control.pade(tau, pade_order)
        d = np.polyval(num, s) / np.polyval(den, s)
    else:
        raise ValueError(f"delay={delay!r} is not allowed; allowed: exact, pade")
    u = np.stack([np.ones_like(d), -np.ones_like(d), d, -d], axis=-1)       # (n_f, 4)
    n = lin.A.shape[0]
    x = np.linalg.solve(s[:, None, None] * np.eye(n) - lin.A, (lin.B @ u.T).T[..., None])[..., 0]
    y = x @ lin.C.T + u @ lin.D.T
    return {name: y[:, i] for i, name in enumerate(lin.outputs)}


def _zero(h) -> bool:
    """True for a response that is zero up to rounding (|h| < 1e-9 per metre of road)."""
    return bool(np.abs(h).max() < 1e-9)


def road_rms(h, f_hz, V: float, road_class: str = "C", weight: str | None = None) -> float:
    """RMS of a response to an ISO 8608 road, from its frequency response per metre of road.

    The road height w has the one-sided displacement PSD G(f) = Gd(f/V)/V [m²/Hz]
    (notes §4); the RMS is sqrt(∫ |W(f) h(f)|² G(f) df) over the frequencies ``f_hz``
    (trapezoidal rule), the value a long simulation on that road approaches.

    Parameters
    ----------
    h : array_like
        Complex response per metre of road height at ``f_hz``.
    f_hz : array_like
        Increasing frequencies [Hz].
    V : float
        m/s.
    road_class : str
        ISO 8608 class.
    weight : str, optional
        ISO 2631-1 weighting ("Wd", "Wk", band-limited, as in the co-simulations'
        metrics) applied to the response.
    """
    f = np.asarray(f_hz, dtype=float)
    gain = np.abs(h) * (weighting_gain(weight, f) if weight else 1.0)
    return float(np.sqrt(np.trapezoid(gain ** 2 * displacement_psd(f / V, road_class) / V, f)))


def pade_phase_limit_hz(tau: float, order: int) -> float:
    """Hz at which the exact delay e^{-s tau} lags order·π, the most phase lag an
    order-``order`` Padé approximation (an all-pass with ``order`` poles) can give."""
    return order / (2 * tau)


def wheel_hop_hz(p: PlantParams) -> float:
    """Hz, the lower uncoupled wheel-hop frequency sqrt((K_t + K)/M_t) / 2 pi of the axles."""
    v = p.vehicle
    return min(math.sqrt((v.K_t + K) / v.M_t) for K in (v.K_f, v.K_r)) / (2 * math.pi)


@dataclass(frozen=True)
class FrequencyResponse:
    """Paper Figs. 3 and 11: antiphase road -> a_y, phi, gamma, exact delay and Pade.

    A linear-model computation (no co-simulation): the passive design model at each
    speed, with and without the suspension model, with both delay models. Besides the
    magnitude comparison: the phase lag of the delay itself (exact vs Pade, the bottom
    panel of Fig. 11; with the error's magnitude against the design's weight We at both
    speeds, Fig. 10) and the RMS of each response on the ISO 8608 road (`road_rms`),
    exact vs Pade.
    """

    name: ClassVar[str] = "frequency-response"
    #: What ``study frequency-response --help`` says of it (`harness.studies.about`).
    about: ClassVar[About] = About(
        title="paper Figs. 3, 10 and 11: the linear model's response to the antiphase road, exact delay and Padé",
        varies="speed, suspension model (with, without) and delay model (exact, Padé) of the linear passive "
               "design model: its response a_y, phi, gamma to the antiphase road over frequency, and the RMS "
               "of each on the ISO 8608 road",
        outputs=("fig3_antiphase_response.png", "fig10_delay_pade.png", "fig11_antiphase_response.png"),
        quick_s=7.8, full="3.8 s in its process (study.json total_s; docs/results.md, 2026-12-15)")
    speeds: tuple[float, ...] = (33.3, 16.7)   # m/s: Fig. 3 at 120 km/h, Fig. 11 at 60 km/h
    f_min: float = 0.1                         # Hz
    f_max: float = 30.0                        # Hz
    points: int = 600                          # log-spaced frequencies
    pade_order: int = 3                        # Sec. 3.1
    agree_db: float = 1.0                      # dB: "almost the same" (Fig. 11) when within this
    road_class: str = "C"                      # ISO 8608 road of the RMS comparison (Sec. 2.3)
    phase_deg: float = 10.0                    # deg: Padé phase error listed when it first exceeds this

    def quick(self) -> "FrequencyResponse":
        return replace(self, points=120)

    def runs(self) -> list[dict]:
        return []

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        f = np.geomspace(self.f_min, self.f_max, self.points)
        curves = {}
        results = {"f_hz": f.tolist(), "curves": {}, "pade_vs_exact": {}}
        for V in self.speeds:
            for susp in (True, False):
                p = PlantParams(V=V, use_suspension_model=susp)
                for delay in ("exact", "pade"):
                    r = antiphase_response(p, f, delay, self.pade_order)
                    curves[V, susp, delay] = r
                    results["curves"][f"V={V:g} susp={susp} delay={delay}"] = {
                        name: {"magnitude": np.abs(h).tolist(), "peak": float(np.abs(h).max()),
                               "peak_hz": None if _zero(h) else float(f[np.argmax(np.abs(h))])}
                        for name, h in r.items()}
        f_hop = wheel_hop_hz(PlantParams())
        results["wheel_hop_hz"] = f_hop
        rows = self._pade_vs_exact(f, curves, f_hop, results)
        rms_rows = self._road_rms(f, curves, results)
        phase = self._delay(f_hop, results)
        self._figures(f, curves, phase, f_hop, out)
        self._fig10(f, phase, results, out)
        return results, self._summary(results, rows, rms_rows, f_hop)

    def _pade_vs_exact(self, f, curves, f_hop, results) -> list[str]:
        """``results["pade_vs_exact"]``: the magnitude's difference, Pade vs exact; table rows."""
        rows = []
        for V in self.speeds:
            for susp in (True, False):
                for name in RESPONSE_OUTPUTS:
                    exact, pade = np.abs(curves[V, susp, "exact"][name]), np.abs(curves[V, susp, "pade"][name])
                    if _zero(exact):   # gamma without the suspension model: no road -> yaw path
                        entry = {"identically_zero": True}
                    else:
                        db = np.abs(20 * np.log10(pade / exact))
                        below = f < f_hop
                        off = np.flatnonzero(db > self.agree_db)
                        entry = {"max_db_below_wheel_hop": float(db[below].max()),
                                 "max_db": float(db.max()),
                                 "agree_up_to_hz": float(f[off[0]]) if off.size else self.f_max}
                        rows.append(f"| {V:g} | {'with' if susp else 'without'} | {name} | "
                                    f"{entry['max_db_below_wheel_hop']:.2f} | {entry['agree_up_to_hz']:.2f} |")
                    results["pade_vs_exact"][f"V={V:g} susp={susp} {name}"] = entry
        return rows

    def _road_rms(self, f, curves, results) -> list[str]:
        """``results["road_rms"]``: what a simulation on the ISO road gives, the RMS of each
        response, exact delay vs Padé; table rows."""
        rms_outputs = {"a_y": ("a_y", None), "a_y Wd": ("a_y", "Wd"), "phi": ("phi", None),
                       "gamma": ("gamma", None)}
        results["road_rms"], rms_rows = {}, []
        for V in self.speeds:
            for susp in (True, False):
                cells = []
                for label, (name, weight) in rms_outputs.items():
                    exact, pade = (road_rms(curves[V, susp, delay][name], f, V, self.road_class, weight)
                                   for delay in ("exact", "pade"))
                    none = _zero(curves[V, susp, "exact"][name])
                    entry = {"exact": exact, "pade": pade,
                             "difference_percent": None if none else 100 * (pade / exact - 1)}
                    results["road_rms"][f"V={V:g} susp={susp} {label}"] = entry
                    cells.append("0 (none)" if none else
                                 f"{exact:.4g} / {pade:.4g} ({entry['difference_percent']:+.2f} %)")
                rms_rows.append(f"| {V:g} | {'with' if susp else 'without'} | " + " | ".join(cells) + " |")
        return rms_rows

    def _delay(self, f_hop, results) -> dict:
        """``results["delay"]``: the delay itself; the Padé approximation is an exact all-pass,
        its phase lag is bounded. Returns speed -> (tau, Padé numerator, denominator)."""
        import control  # here: a co-simulation worker, which imports this module, needs no control

        phase, fd = {}, np.geomspace(self.f_min, self.f_max, 20 * self.points)
        for V in self.speeds:
            tau = PlantParams(V=V).vehicle.wheelbase / V
            num, den = control.pade(tau, self.pade_order)
            d = np.polyval(num, 2j * np.pi * fd) / np.polyval(den, 2j * np.pi * fd)
            lag_pade = -np.unwrap(np.angle(d))
            err = np.degrees(2 * np.pi * fd * tau - lag_pade)
            off = np.flatnonzero(np.abs(err) > self.phase_deg)
            phase[V] = (tau, num, den)
            results.setdefault("delay", {})[f"V={V:g}"] = {
                "tau_s": tau, "phase_error_exceeds_deg": self.phase_deg,
                "phase_error_exceeds_at_hz": float(fd[off[0]]) if off.size else None,
                "pade_max_lag_deg": 180.0 * self.pade_order,
                "exact_lag_reaches_pade_max_at_hz": pade_phase_limit_hz(tau, self.pade_order),
                "exact_lag_at_wheel_hop_deg": float(360 * f_hop * tau),
                "pade_lag_at_wheel_hop_deg": float(np.degrees(np.interp(f_hop, fd, lag_pade)))}
        return phase

    def _figures(self, f, curves, phase, f_hop, out: Path) -> None:
        """``fig3_antiphase_response.png`` and ``fig11_antiphase_response.png`` in ``out``."""
        for V, title, pairs in ((self.speeds[0], "fig3", [((True, "exact"), "with suspension model"),
                                                          ((False, "exact"), "without suspension model")]),
                                (self.speeds[-1], "fig11", [((True, "exact"), "exact delay"),
                                                            ((True, "pade"), f"Padé order {self.pade_order}")])):
            fig, axes = figure(4 if title == "fig11" else 3, 1, (6.5, 10.5 if title == "fig11" else 8),
                               sharex=True)
            for ax, (name, (label, unit)) in zip(axes, RESPONSE_OUTPUTS.items()):
                for (susp, delay), legend in pairs:
                    h = curves[V, susp, delay][name]
                    if _zero(h):
                        ax.plot([], [], label=f"{legend}: 0")
                    else:
                        ax.loglog(f, np.abs(h), label=legend)
                ax.axvline(f_hop, color="0.6", lw=0.8, ls=":")
                ax.set_ylabel(f"|{name}/w| [{unit}]")
                ax.set_title(f"{label}, V = {V:g} m/s", fontsize=9)
                ax.grid(True, which="both", lw=0.3)
                ax.legend(fontsize=8)
            if title == "fig11":     # the delay's phase lag, which the Padé approximation must follow
                ax = axes[-1]
                tau, num, den = phase[V]
                s = 2j * np.pi * f
                ax.semilogx(f, np.degrees(2 * np.pi * f * tau), label="exact delay")
                ax.semilogx(f, np.degrees(-np.unwrap(np.angle(np.polyval(num, s) / np.polyval(den, s)))),
                            label=f"Padé order {self.pade_order}")
                ax.axhline(180 * self.pade_order, color="0.4", lw=0.8, ls="--",
                           label=f"{180 * self.pade_order}°: Padé's largest lag")
                ax.axvline(f_hop, color="0.6", lw=0.8, ls=":")
                ax.set_ylim(0, 2 * 180 * self.pade_order)
                ax.set_ylabel("phase lag [deg]")
                ax.set_title(f"front-to-rear delay L/V = {tau:.3f} s", fontsize=9)
                ax.grid(True, which="both", lw=0.3)
                ax.legend(fontsize=8)
            axes[-1].set_xlabel("frequency [Hz] (dotted: wheel hop)")
            fig.savefig(out / f"{title}_antiphase_response.png", dpi=110)

    def _fig10(self, f, phase, results, out: Path) -> None:
        """Paper Fig. 10, the delay and its Padé approximation at each speed, against the
        design's model of the Padé error (the weight We on the rear road, docs/controller.md
        §3.7): ``results["delay"]`` gets the curves and ``fig10_delay_pade.png``."""
        from semiactive.synthesis import SHAPES, weights  # the [synthesis] extra, as control

        s = 2j * np.pi * f
        we = np.abs(weights(1.0)["We"](s))                     # K_w2 does not enter We
        fig, axes = figure(2, 1, (6.5, 7.5), sharex=True)
        for i, V in enumerate(self.speeds):
            tau, num, den = phase[V]
            exact, pade = np.exp(-s * tau), np.polyval(num, s) / np.polyval(den, s)
            lag_exact, lag_pade = np.degrees(2 * np.pi * f * tau), np.degrees(-np.unwrap(np.angle(pade)))
            error = np.abs(exact - pade)
            below = f <= SHAPES.pade_error_hz
            over = np.flatnonzero(error > we)
            results["delay"][f"V={V:g}"].update({
                "curve": {"pade_magnitude": np.abs(pade).tolist(), "exact_lag_deg": lag_exact.tolist(),
                          "pade_lag_deg": lag_pade.tolist(), "error_magnitude": error.tolist()},
                "we_corner_hz": SHAPES.pade_error_hz,
                "phase_error_max_deg_below_we_corner": float(np.abs(lag_exact - lag_pade)[below].max()),
                "error_magnitude_max_below_we_corner": float(error[below].max()),
                "error_exceeds_we_at_hz": float(f[over[0]]) if over.size else None})
            axes[0].loglog(f, error, color=f"C{i}", label=f"|e^(-sτ) − Padé|, V = {V:g} m/s (τ = {tau:.3f} s)")
            axes[0].loglog(f, np.abs(pade), color=f"C{i}", ls=":", lw=0.8, label=f"|Padé| = |e^(-sτ)|, V = {V:g}")
            axes[1].semilogx(f, lag_exact, color=f"C{i}", label=f"exact delay, V = {V:g} m/s")
            axes[1].semilogx(f, lag_pade, color=f"C{i}", ls="--", label=f"Padé order {self.pade_order}, V = {V:g}")
        axes[0].loglog(f, we, "k--", lw=0.9, label="|We|: the design's Padé-error weight")
        axes[0].set_ylim(1e-6, 4)
        axes[0].set_ylabel("magnitude [-]")
        axes[0].set_title("Fig. 10: front-to-rear delay e^(-sL/V) and its Padé approximation", fontsize=9)
        axes[1].axhline(180 * self.pade_order, color="0.4", lw=0.8, ls="--", label="Padé's largest lag")
        axes[1].set_ylim(0, 2 * 180 * self.pade_order)
        axes[1].set_ylabel("phase lag [deg]")
        axes[1].set_xlabel(f"frequency [Hz] (dotted: We corner {SHAPES.pade_error_hz:g} Hz)")
        for ax in axes:
            ax.axvline(SHAPES.pade_error_hz, color="0.6", lw=0.8, ls=":")
            ax.grid(True, which="both", lw=0.3)
            ax.legend(fontsize=7)
        fig.savefig(out / "fig10_delay_pade.png", dpi=110)

    def _summary(self, results, rows, rms_rows, f_hop) -> str:
        """The study's ``summary.md`` text."""
        def peak(V, susp, name):
            c = results["curves"][f"V={V:g} susp={susp} delay=exact"][name]
            return "0 (none)" if c["peak_hz"] is None else f"{c['peak']:.3g} at {c['peak_hz']:.2f}"

        peaks = [f"| {V:g} | {'with' if susp else 'without'} | "
                 + " | ".join(peak(V, susp, n) for n in RESPONSE_OUTPUTS) + " |"
                 for V in self.speeds for susp in (True, False)]
        return "\n".join([
            "Antiphase road z_r1 = -z_r2 = w, z_r3 = -z_r4 = e^{-sL/V} w; passive design model "
            f"(C_f = {PlantParams().damper.C_f:g}, C_r = {PlantParams().damper.C_r:g} N s/m). "
            "Figures: `fig3_antiphase_response.png` (exact delay, with/without suspension model), "
            "`fig11_antiphase_response.png` (exact delay vs Padé).", "",
            "Largest response (exact delay) per metre of road, at frequency [Hz]:", "",
            "| V [m/s] | suspension model | " + " | ".join(RESPONSE_OUTPUTS) + " |",
            "|---|---|" + "---|" * len(RESPONSE_OUTPUTS), *peaks, "",
            f"Padé order {self.pade_order} vs exact delay (wheel hop at {f_hop:.1f} Hz): largest "
            f"|difference| of the magnitude below the wheel hop, and the frequency up to which it stays "
            f"within {self.agree_db:g} dB:", "",
            "| V [m/s] | suspension model | output | max dB below wheel hop | within "
            f"{self.agree_db:g} dB up to [Hz] |", "|---|---|---|---|---|", *rows, "",
            f"The delay (`fig11_antiphase_response.png`, bottom): the Padé approximation has |D| = 1 "
            f"and at most {180 * self.pade_order}° of lag; its phase is off by more than "
            f"{self.phase_deg:g}° from "
            + ", ".join(f"{d['phase_error_exceeds_at_hz']:.2f} Hz at {V}" for V, d in
                        ((k.split('=')[1] + " m/s", d) for k, d in results["delay"].items()))
            + f"; the exact delay's lag reaches {180 * self.pade_order}° at "
            + ", ".join(f"{d['exact_lag_reaches_pade_max_at_hz']:.2f} Hz at {k.split('=')[1]} m/s"
                        for k, d in results["delay"].items()) + ".", "",
            "Fig. 10 (`fig10_delay_pade.png`): below the corner of the design's Padé-error weight We "
            f"({next(iter(results['delay'].values()))['we_corner_hz']:g} Hz) the Padé phase is off by at most "
            + ", ".join(f"{d['phase_error_max_deg_below_we_corner']:.3g}° (|e^(-sτ) − Padé| ≤ "
                        f"{d['error_magnitude_max_below_we_corner']:.2g}) at {k.split('=')[1]} m/s"
                        for k, d in results["delay"].items())
            + "; |e^(-sτ) − Padé| exceeds |We| from "
            + ", ".join("never" if d["error_exceeds_we_at_hz"] is None else
                        f"{d['error_exceeds_we_at_hz']:.2f} Hz at {k.split('=')[1]} m/s"
                        for k, d in results["delay"].items()) + ".", "",
            f"RMS on the ISO 8608 class {self.road_class} antiphase road ({self.f_min:g}–{self.f_max:g} Hz, "
            "from |response|² × road PSD; a_y Wd: ISO 2631-1 Wd-weighted), exact delay / Padé "
            "(difference):", "",
            "| V [m/s] | suspension model | " + " | ".join(f"{k} [{u}]" for k, u in (
                ("a_y", "m/s²"), ("a_y Wd", "m/s²"), ("phi", "rad"), ("gamma", "rad/s"))) + " |",
            "|---|---|---|---|---|---|", *rms_rows, "",
            "Without the suspension model the road does not reach the tire slip, so the yaw rate is "
            "identically zero and a_y is the roll term -H_r d²phi/dt² of Eq. 8 alone."])
