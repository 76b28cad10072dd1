"""The study of the paper's remaining figures: the model's inputs and parts, shown alone.

Fig. 4 (road PSD against the ISO 8608 classes), Fig. 5 (the four wheels' road heights,
coordinate and antiphase), Fig. 7 (the ISO 2631-1 sensitivity filters and the weights
W1, W2 built on them), Fig. 13 (the H-infinity weights, `semiactive.synthesis.plot_weights`)
and Fig. 15 (the damper: force against stroke velocity, the 10 Hz lag), each computed
from the model package (`semiactive.road`, `iso2631`, `synthesis`, `plant`); Fig. 10
(delay against Pade) is an output of the frequency-response study. No co-simulation, so
no runs: the plant is stepped here directly. ``figures.json`` holds the numbers each
figure shows, ``study.json`` a summary of them. `semiactive.synthesis` (control,
slycot: the [synthesis] extra) is imported where Figs. 7 and 13 are made.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar

import numpy as np

from semiactive import assembly
from semiactive.domain import DEFAULT_SPEED, FADE_IN, PHASES, STEP
from semiactive.iso2631 import weighting_gain
from semiactive.parameters import PlantParams
from semiactive.plant import DiscretePlant, damper_rate
from semiactive.road import CLASS_STEP, N0, ROAD_CLASSES, RoadInput, RoadProfile, class_psd_level, displacement_psd

from harness.definition.scenario import Scenario
from harness.definition.systems import load_system
from harness.engine.files import finite_or_none, write_json
from harness.studies.about import About
from harness.studies.execute import Execution
from harness.studies.study import figure
from harness.studies.verdicts import mean_halfwidth

#: Plant outputs of the damper runs (front-left corner, as the paper's Lissajous figure).
DAMPER_OUTPUTS = ("v_s1", "F_d1", "c_1")
#: cycle/m, the band the road generator gives energy (its defaults, as the Road FMU uses them).
GENERATED_BAND = tuple(inspect.signature(RoadProfile.iso8608).parameters[k].default for k in ("n_min", "n_max"))
#: m/s: stroke velocities below this are left out of F/v (the ratio is 0/0 at rest).
V_RATIO_MIN = 1e-3




def class_boundaries() -> dict[str, float]:
    """m³: the ISO 8608 limits of Gd(n0) between neighbouring classes ("A/B": 32e-6 ...),
    the geometric means of `semiactive.road` times sqrt(CLASS_STEP)."""
    return {f"{a}/{b}": class_psd_level(a) * np.sqrt(CLASS_STEP) for a, b in zip(ROAD_CLASSES, ROAD_CLASSES[1:])}


def profile_psd(profile: RoadProfile, segment: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD of a profile (Hann window, half overlap): n [cycle/m], Gd [m³]."""
    from scipy.signal import welch  # here: every study worker imports this module

    return welch(profile.z, fs=1.0 / profile.dx, nperseg=int(round(segment / profile.dx)))


def rear_lag(front, rear, dt: float, max_lag: float) -> tuple[float, float]:
    """The delay of ``rear`` behind ``front`` [s] by normalised cross-correlation.

    Pearson correlation of ``front[:m]`` with ``rear[k:k + m]`` for every lag k up to
    ``max_lag``, its maximum refined by a parabola through the three samples around it.
    Returns (lag [s], correlation at the sample maximum).
    """
    front, rear = np.asarray(front, float), np.asarray(rear, float)
    k_max = int(round(max_lag / dt))
    m = front.size - k_max
    a = front[:m] - front[:m].mean()
    # sum_j a[j] rear[j + k] for k = 0..k_max by FFT (zero-padded: no wrap-around), and
    # the windows' sums and sums of squares by cumulative sums.
    size = 1 << (rear.size + m).bit_length()
    dot = np.fft.irfft(np.fft.rfft(rear, size) * np.conj(np.fft.rfft(a, size)), size)[:k_max + 1]
    s1, s2 = (np.concatenate(([0.0], np.cumsum(x))) for x in (rear, rear * rear))
    w1, w2 = s1[m:m + k_max + 1] - s1[:k_max + 1], s2[m:m + k_max + 1] - s2[:k_max + 1]
    r = dot / (np.linalg.norm(a) * np.sqrt(np.maximum(w2 - w1 * w1 / m, 0.0)))
    k = int(np.argmax(r))
    shift = 0.0
    if 0 < k < k_max:
        lo, mid, hi = r[k - 1], r[k], r[k + 1]
        shift = 0.5 * (lo - hi) / (lo - 2 * mid + hi)
    return (k + shift) * dt, float(r[k])


def damper_run(p: PlantParams, commands, road=None, dt: float = STEP) -> np.ndarray:
    """Step the plant with coefficient commands ``commands[k]`` [N s/m] (all four dampers)
    held over step k on ``road`` (a `RoadInput`; None: flat road). Returns the outputs
    `DAMPER_OUTPUTS` after each step, shape (len(commands), 3)."""
    plant = DiscretePlant(p, dt, outputs=DAMPER_OUTPUTS)
    n = len(commands)
    z = np.zeros((n, 4)) if road is None else road.heights_array(dt * np.arange(n))
    out = np.empty((n, len(DAMPER_OUTPUTS)))
    for k, (zk, c) in enumerate(zip(z.tolist(), np.asarray(commands, float).tolist())):
        plant.step_held([*zk, c, c, c, c, 0.0])
        out[k] = plant.y
    return out


def lag_response(p: PlantParams, f_hz, cycles: int = 5, dt: float = STEP) -> tuple[np.ndarray, np.ndarray]:
    """Gain [-] and phase [deg] from the coefficient command to the plant's coefficient.

    A sine of the command around the middle of [c_min, c_max] (amplitude a quarter of the
    range, so the clamp never acts) at each frequency on a flat road; after 20 lag time
    constants, the least-squares sine at that frequency over ``cycles`` whole periods of
    the coefficient ``c_1`` (sampled at the end of each step, the command held over it).
    """
    d = p.damper
    mid, amp = 0.5 * (d.c_min + d.c_max), 0.25 * (d.c_max - d.c_min)
    settle = 20.0 / damper_rate(p)
    gain, phase = [], []
    for f in np.asarray(f_hz, float):
        n_fit = int(round(cycles / (f * dt)))
        n = int(np.ceil(settle / dt)) + n_fit
        t_hold = dt * np.arange(n)
        c = damper_run(p, mid + amp * np.sin(2 * np.pi * f * t_hold), dt=dt)[-n_fit:, 2]
        t = t_hold[-n_fit:] + dt                       # c_1 is the state at the step's end
        basis = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t)])
        s, co, _ = np.linalg.lstsq(basis, c, rcond=None)[0]
        gain.append(np.hypot(s, co) / amp)
        phase.append(np.degrees(np.arctan2(co, s)))
    return np.array(gain), np.array(phase)


def minus_3db_hz(p: PlantParams, f_hz, gain, rtol: float = 1e-4) -> float | None:
    """Hz, the first frequency at which the measured gain falls to 1/sqrt(2) (-3 dB):
    bracketed by the gains ``gain`` at ``f_hz``, then bisected in log f, every midpoint
    measured on the plant (`lag_response`) to a relative width ``rtol``; None if never."""
    level = 1 / np.sqrt(2)
    below = np.flatnonzero(np.asarray(gain) < level)
    if not below.size or below[0] == 0:
        return None
    lo, hi = f_hz[below[0] - 1], f_hz[below[0]]
    while hi / lo > 1 + rtol:
        mid = np.sqrt(lo * hi)
        lo, hi = (mid, hi) if lag_response(p, [mid])[0][0] >= level else (lo, mid)
    return float(np.sqrt(lo * hi))


@dataclass(frozen=True)
class Figures:
    """Paper Figs. 4, 5, 7, 13 and 15 from the model package (Fig. 10: frequency-response)."""

    name: ClassVar[str] = "figures"
    #: What ``study figures --help`` says of it (`harness.studies.about`).
    about: ClassVar[About] = About(
        title="paper Figs. 4, 5, 7, 13 and 15: road, weights, damper",
        varies="nothing swept: the paper's Figs. 4, 5, 7, 13 and 15 from the model package (road PSD and "
               "profiles over road realisations, the weights, the damper's force and lag)",
        outputs=("fig04_road_psd.png", "fig05_road_profiles.png", "fig07_weights_sensitivity.png",
                 "fig13_weights.png", "fig15_damper.png", "figures.json"),
        quick_s=9.4, full="8.8 s in its process, 11.4 s with the interpreter's start (docs/results.md, 2026-12-15)")
    road_class: str = "C"                 # Sec. 2.3
    realisations: int = 20                # road seeds 1..N (Figs. 4, 5)
    segment: float = 327.68               # m, Welch segment (2**15 samples of 1 cm): dn = 3.05e-3 cycle/m
    fit_band: tuple[float, float] = (0.02, 5.0)   # cycle/m, band of the fitted level and slope
    speed: float = DEFAULT_SPEED          # m/s
    duration: float = 20.0                # s of road per realisation for the front-to-rear lag
    max_lag: float = 0.5                  # s, lags searched
    window: tuple[float, float] = (2.0, 5.0)      # s of Fig. 5 (after the 10 m fade-in)
    commands: tuple[float, ...] = (0.0, 100.0, 500.0, 2000.0, 5000.0, 10000.0, 20000.0)  # N s/m
    switch_s: float = 0.05                # s, period of the command toggling 0 <-> 2 c_max
    damper_duration: float = 10.0         # s per force-velocity run (class C road, coordinate)
    lag_points: int = 25                  # frequencies 0.5-100 Hz of the lag's response
    f_min: float = 0.05                   # Hz, Figs. 7 and 13
    f_max: float = 200.0                  # Hz
    points: int = 400

    def quick(self) -> "Figures":
        return replace(self, realisations=4, duration=8.0, damper_duration=3.0, lag_points=13, points=120)

    def runs(self) -> list[dict]:
        return []

    def report(self, runs: Execution, out: Path) -> tuple[dict, str]:
        p = PlantParams(V=self.speed)
        data = {"fig04_road_psd": self._road_psd(out), "fig05_road_profiles": self._profiles(p, out),
                "fig07_weights_sensitivity": self._sensitivity(out), "fig13_weights": self._weights(out),
                "fig15_damper": self._damper(p, out)}
        write_json(out / "figures.json", finite_or_none(data))     # one realisation: no CI (null)
        return _summary_values(data), _summary(data)

    def _seeds(self) -> list[int]:
        return list(range(1, self.realisations + 1))

    def _road_psd(self, out: Path) -> dict:
        """Fig. 4: Welch PSD of the generated profiles, mean and 95 % CI over the seeds."""
        psd = []
        for seed in self._seeds():
            n, g = profile_psd(RoadProfile.iso8608(self.road_class, seed), self.segment)
            psd.append(g)
        psd = np.array(psd)
        band = (n >= self.fit_band[0]) & (n <= self.fit_band[1])
        fits = np.array([np.polyfit(np.log(n[band] / N0), np.log(g[band]), 1) for g in psd])
        (slope, slope_ci), (level, level_ci) = mean_halfwidth(fits[:, 0]), mean_halfwidth(np.exp(fits[:, 1]))
        shown = (n >= GENERATED_BAND[0]) & (n <= GENERATED_BAND[1])
        mean, ci = mean_halfwidth(psd[:, shown])
        i0 = int(np.argmin(np.abs(n - N0)))
        at_n0, at_n0_ci = mean_halfwidth(psd[:, i0])
        gd0 = class_psd_level(self.road_class)
        lo, hi = gd0 / np.sqrt(CLASS_STEP), gd0 * np.sqrt(CLASS_STEP)
        data = {"road_class": self.road_class, "seeds": self._seeds(), "segment_m": self.segment,
                "window": "hann, half overlap", "n_cycle_per_m": n[shown].tolist(),
                "psd_mean_m3": mean.tolist(), "psd_ci95_m3": ci.tolist(),
                "iso_psd_m3": displacement_psd(n[shown], self.road_class).tolist(),
                "class_geometric_mean_m3": {c: class_psd_level(c) for c in ROAD_CLASSES},
                "class_boundaries_m3": class_boundaries(), "class_band_at_n0_m3": [lo, hi],
                "at_n0": {"n_cycle_per_m": float(n[i0]), "mean_m3": float(at_n0), "ci95_m3": float(at_n0_ci),
                          "iso_m3": float(displacement_psd(n[i0], self.road_class))},
                "fit": {"band_cycle_per_m": list(self.fit_band), "level_at_n0_m3": float(level),
                        "level_ci95_m3": float(level_ci), "slope": float(slope), "slope_ci95": float(slope_ci)}}
        fig, (ax,) = figure(1, 1, (7, 5))
        ax.fill_between(n[shown], mean - ci, mean + ci, color="C0", alpha=0.3, lw=0)
        ax.loglog(n[shown], mean, color="C0", lw=1,
                  label=f"generated, Welch, mean of {len(psd)} seeds (band: 95 % CI)")
        ax.loglog(n[shown], displacement_psd(n[shown], self.road_class), "k--", lw=1,
                  label=f"ISO 8608 class {self.road_class}, Gd(n0) = {gd0:.3g} m³")
        for c in ROAD_CLASSES[:-1]:                    # the limit above class c
            ax.loglog(n[shown], displacement_psd(n[shown], c) * np.sqrt(CLASS_STEP), color="0.6", lw=0.6)
        for c in ROAD_CLASSES:
            ax.text(n[shown][-1] * 0.6, displacement_psd(n[shown][-1] * 0.6, c), c, fontsize=8, color="0.3",
                    va="center")
        ax.axvline(N0, color="0.6", lw=0.8, ls=":")
        ax.set_ylim(1e-10, 1e0)
        ax.set_xlabel("spatial frequency n [cycle/m] (dotted: n0)")
        ax.set_ylabel("displacement PSD Gd(n) [m³]")
        ax.set_title("Fig. 4: road profile PSD against the ISO 8608 classes A..H (grey: class limits)", fontsize=9)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8, loc="lower left")
        fig.savefig(out / "fig04_road_psd.png", dpi=110)
        return data

    def _profiles(self, p: PlantParams, out: Path) -> dict:
        """Fig. 5: z_r1..4 on both phases; the rear's lag behind the front by cross-correlation."""
        L = p.vehicle.wheelbase
        t = STEP * np.arange(int(round(self.duration / STEP)))
        settled = self.speed * t >= FADE_IN + L           # the rear wheels past the fade-in
        lags = {phase: {"left": [], "right": []} for phase in PHASES}
        side = {phase: [] for phase in PHASES}
        shown = {}
        for seed in self._seeds():
            profile = RoadProfile.iso8608(self.road_class, seed)
            for phase in PHASES:
                z = RoadInput(profile, self.speed, L, phase).heights_array(t)
                for track, (front, rear) in (("left", (0, 2)), ("right", (1, 3))):
                    lags[phase][track].append(rear_lag(z[settled, front], z[settled, rear], STEP,
                                                       self.max_lag)[0])
                side[phase].append(float(np.corrcoef(z[settled, 0], z[settled, 1])[0, 1]))
                if seed == 1:
                    shown[phase] = z[(t >= self.window[0]) & (t <= self.window[1])]
        in_window = t[(t >= self.window[0]) & (t <= self.window[1])]
        data = {"V_m_per_s": self.speed, "wheelbase_m": L, "delay_s": L / self.speed, "dt_s": STEP,
                "seeds": self._seeds(), "shown_seed": 1, "t_s": in_window[::5].tolist(),
                "z_r_m": {phase: {f"z_r{i + 1}": shown[phase][::5, i].tolist() for i in range(4)}
                          for phase in PHASES},
                "rear_lag_s": {phase: {track: dict(zip(("mean", "ci95"), map(float, mean_halfwidth(v))), values=v)
                                       for track, v in lags[phase].items()} for phase in PHASES},
                "left_right_correlation": {phase: dict(zip(("mean", "ci95"), map(float, mean_halfwidth(v))))
                                           for phase, v in side.items()}}
        fig, axes = figure(2, 1, (8, 6.5), sharex=True)
        for ax, phase, label in zip(axes, PHASES, ("(a) coordinate phase", "(b) antiphase")):
            for i, (name, style) in enumerate((("z_r1 front-left", "-"), ("z_r2 front-right", "--"),
                                               ("z_r3 rear-left", "-"), ("z_r4 rear-right", "--"))):
                ax.plot(in_window, 1e3 * shown[phase][:, i], style, lw=0.9, color=f"C{i // 2}", label=name,
                        alpha=1.0 if i % 2 == 0 else 0.8)
            ax.set_ylabel("road height [mm]")
            ax.set_title(f"{label}: class {self.road_class}, seed 1, V = {self.speed:g} m/s; rear = front "
                         f"delayed by L/V = {L / self.speed * 1e3:.1f} ms", fontsize=9)
            ax.grid(True, lw=0.3)
            ax.legend(fontsize=7, ncol=4, loc="upper right")
        axes[-1].set_xlabel("time [s]")
        fig.savefig(out / "fig05_road_profiles.png", dpi=110)
        return data

    def _sensitivity(self, out: Path) -> dict:
        """Fig. 7: ISO 2631-1 Wk, Wd (the metrics' band-limited filters and the unlimited
        Ht·Hs) and the H-infinity weights W1, W2 built on them, divided by their gains."""
        from semiactive.synthesis import DESIGNS, K_W1, weights  # the [synthesis] extra

        f = np.geomspace(self.f_min, self.f_max, self.points)
        K_w2 = DESIGNS["hinf_susp"].K_w2
        W = weights(K_w2)
        curves = {"Wk": weighting_gain("Wk", f), "Wd": weighting_gain("Wd", f),
                  "Wk unlimited": weighting_gain("Wk", f, band_limited=False),
                  "Wd unlimited": weighting_gain("Wd", f, band_limited=False),
                  "W1/K_w1": np.abs(W["W1"](2j * np.pi * f)) / K_W1,
                  "W2/K_w2": np.abs(W["W2"](2j * np.pi * f)) / K_w2}
        fig, (ax,) = figure(1, 1, (7, 5))
        for (name, g), style in zip(curves.items(), ("-", "-", "--", "--", ":", ":")):
            ax.loglog(f, g, style, color="C0" if name.startswith(("Wk", "W1")) else "C1", lw=1.2, label=name)
        ax.set_ylim(1e-2, 2)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("gain [-]")
        ax.set_title("Fig. 7: ISO 2631-1 sensitivity filters Wk (vertical), Wd (lateral); W1, W2 per gain",
                     fontsize=9)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8)
        fig.savefig(out / "fig07_weights_sensitivity.png", dpi=110)
        return {"f_hz": f.tolist(), "K_w1": K_W1, "K_w2": K_w2, "gain": {k: g.tolist() for k, g in curves.items()},
                "peak": {k: {"gain": float(g.max()), "f_hz": float(f[np.argmax(g)])} for k, g in curves.items()}}

    def _weights(self, out: Path) -> dict:
        """Fig. 13: the weights of the generalized plant, by `synthesis.plot_weights`."""
        from semiactive.synthesis import DESIGNS, plot_weights, weights  # the [synthesis] extra

        K_w2 = DESIGNS["hinf_susp"].K_w2
        plot_weights(out / "fig13_weights.png", K_w2)
        f = np.geomspace(self.f_min, self.f_max, self.points)
        gains = {name: np.abs(w(2j * np.pi * f)) for name, w in weights(K_w2).items()}
        return {"f_hz": f.tolist(), "K_w2": K_w2, "K_w2_designs": {k: d.K_w2 for k, d in DESIGNS.items()},
                "magnitude": {k: g.tolist() for k, g in gains.items()},
                "peak": {k: {"magnitude": float(g.max()), "f_hz": float(f[np.argmax(g)])} for k, g in gains.items()},
                "at_f_min": {k: float(g[0]) for k, g in gains.items()},
                "at_f_max": {k: float(g[-1]) for k, g in gains.items()}}

    def _damper(self, p: PlantParams, out: Path) -> dict:
        """Fig. 15: force against stroke velocity for constant and toggling commands on the
        class C road; the lag's step response and its gain and phase against frequency."""
        d = p.damper
        n = int(round(self.damper_duration / STEP))
        # The road of a run of the default scenario at this speed and class (the Road FMU's assembly).
        scenario = Scenario.from_data({"speed": self.speed, "road": {"class": self.road_class}}, "figures study")
        road = assembly.road(scenario.parameters(load_system("road_plant"))["road"])
        toggling = np.where((STEP * np.arange(n) // self.switch_s) % 2 == 0, 0.0, 2 * d.c_max)
        runs = {f"{c:g}": damper_run(p, np.full(n, c), road) for c in self.commands}
        runs["toggling"] = damper_run(p, toggling, road)
        fv = {}
        for key, y in runs.items():
            v, F, c = y.T
            moving = np.abs(v) > V_RATIO_MIN
            fv[key] = {"F_over_v_min": float((F[moving] / v[moving]).min()),
                       "F_over_v_max": float((F[moving] / v[moving]).max()),
                       "c_end": float(c[-1]), "v_abs_max": float(np.abs(v).max()), "F_abs_max": float(np.abs(F).max()),
                       "power_min_W": float((F * v).min()),
                       "v_s": v[::10].tolist(), "F_d": F[::10].tolist()}
        # The step after 20 lag time constants at c_min (the plant starts at the passive C_f).
        pre, post = int(np.ceil(20 / damper_rate(p) / STEP)), int(round(0.1 / STEP))
        c_step = damper_run(p, np.r_[np.full(pre, d.c_min), np.full(post, d.c_max)])[pre - 20:, 2]
        t_step = STEP * (np.arange(-20, post) + 1)      # s after the command step (c: at each step's end)
        rise = (c_step - d.c_min) / (d.c_max - d.c_min)
        f_lag = np.geomspace(0.5, 100.0, self.lag_points)
        gain, phase = lag_response(p, f_lag)
        f_3db = minus_3db_hz(p, f_lag, gain)
        data = {"c_min": d.c_min, "c_max": d.c_max, "f_cut_hz": d.f_cut, "lag_time_constant_s": 1 / damper_rate(p),
                "commands": list(self.commands),
                "toggle": [0.0, 2 * d.c_max], "switch_s": self.switch_s, "force_velocity": fv,
                "step": {"t_s": t_step.tolist(), "c": c_step.tolist(),
                         "t_63_s": _rise_time(t_step, rise, 1 - np.exp(-1.0))},
                "lag": {"f_hz": f_lag.tolist(), "gain": gain.tolist(), "phase_deg": phase.tolist(),
                        "f_minus_3db_hz": f_3db,
                        "phase_at_minus_3db_deg": None if f_3db is None else float(lag_response(p, [f_3db])[1][0])}}
        self._damper_figure(d, fv, data, out)
        return data

    def _damper_figure(self, d, fv, data, out: Path) -> None:
        fig, axes = figure(1, 3, (15, 4.6))
        ax = axes[0]
        for i, key in enumerate(fv):
            label = "toggling 0 <-> 2 c_max" if key == "toggling" else f"c_cmd = {key}"
            ax.plot(fv[key]["v_s"], fv[key]["F_d"], ".", ms=1.2, color=f"C{i}", label=label)
        v = np.linspace(-1.0, 1.0, 3) * max(e["v_abs_max"] for e in fv.values())
        ax.fill_between(v, d.c_min * v, d.c_max * v, color="0.85", lw=0, label="c_min v .. c_max v")
        for c, style in ((d.c_min, "k:"), (d.c_max, "k--")):
            ax.plot(v, c * v, style, lw=0.8, label=f"{c:g} N s/m")
        ax.set_ylim(-1.1 * max(e["F_abs_max"] for e in fv.values()), 1.1 * max(e["F_abs_max"] for e in fv.values()))
        ax.set_xlim(v[0], v[-1])
        ax.set_xlabel("stroke velocity v_s1 [m/s]")
        ax.set_ylabel("damper force F_d1 [N]")
        ax.set_title(f"(a) force vs stroke velocity, c in [{d.c_min:g}, {d.c_max:g}] N s/m", fontsize=9)
        ax.legend(fontsize=7, markerscale=6)
        step = data["step"]
        axes[1].plot(step["t_s"], step["c"])
        axes[1].axvline(step["t_63_s"] or 0.0, color="0.5", ls=":", label=f"63 %: {1e3 * step['t_63_s']:.1f} ms")
        axes[1].set_xlabel("time after the command step c_min -> c_max [s]")
        axes[1].set_ylabel("damping coefficient c_1 [N s/m]")
        axes[1].set_title("(b) the lag's step response", fontsize=9)
        axes[1].legend(fontsize=8)
        lag = data["lag"]
        axes[2].semilogx(lag["f_hz"], 20 * np.log10(lag["gain"]), "o-", ms=3, label="gain")
        axes[2].axhline(-20 * np.log10(np.sqrt(2)), color="0.5", lw=0.8, ls="--", label="-3 dB")
        axes[2].axvline(d.f_cut, color="0.5", lw=0.8, ls=":", label=f"f_cut = {d.f_cut:g} Hz")
        axes[2].set_ylabel("gain [dB]")
        twin = axes[2].twinx()
        twin.semilogx(lag["f_hz"], lag["phase_deg"], "s-", ms=3, color="C1", label="phase")
        twin.set_ylabel("phase [deg]", color="C1")
        axes[2].set_xlabel("frequency of the command [Hz]")
        axes[2].set_title(f"(c) command -> c_1 on the plant: -3 dB at {lag['f_minus_3db_hz']:.2f} Hz", fontsize=9)
        axes[2].legend(fontsize=8, loc="lower left")
        for ax in axes:
            ax.grid(True, which="both", lw=0.3)
        fig.savefig(out / "fig15_damper.png", dpi=110)


def _rise_time(t, rise, level: float) -> float | None:
    """First time at which ``rise`` reaches ``level`` (linear interpolation); None if never."""
    i = np.flatnonzero((rise >= level) & (t > 0))
    if not i.size:
        return None
    k = i[0]
    return float(t[k - 1] + (level - rise[k - 1]) / (rise[k] - rise[k - 1]) * (t[k] - t[k - 1]))


def _summary_values(data: dict) -> dict:
    """``study.json``'s results: the scalars of ``figures.json`` (its curves left out)."""
    def scalars(x):
        if isinstance(x, dict):
            kept = {k: scalars(v) for k, v in x.items()}
            return {k: v for k, v in kept.items() if v is not None}
        return x if isinstance(x, (int, float, str)) or x is None else None
    return scalars(data)


def _summary(data: dict) -> str:
    """The study's ``summary.md`` text."""
    psd, prof, sens, dmp = (data[k] for k in ("fig04_road_psd", "fig05_road_profiles",
                                              "fig07_weights_sensitivity", "fig15_damper"))
    fit, n0 = psd["fit"], psd["at_n0"]
    lag = prof["rear_lag_s"]
    fv = dmp["force_velocity"]
    lines = [
        "Figures: `fig04_road_psd.png`, `fig05_road_profiles.png`, `fig07_weights_sensitivity.png`, "
        "`fig13_weights.png`, `fig15_damper.png`; their numbers in `figures.json` (Fig. 10: the "
        "frequency-response study's `fig10_delay_pade.png`).", "",
        f"Fig. 4, class {psd['road_class']}, {len(psd['seeds'])} seeds (mean ± 95 % CI): Gd at "
        f"n = {n0['n_cycle_per_m']:.4f} cycle/m {n0['mean_m3']:.4g} ± {n0['ci95_m3']:.2g} m³ "
        f"(ISO {n0['iso_m3']:.4g}; class band "
        f"{psd['class_band_at_n0_m3'][0]:.3g}–{psd['class_band_at_n0_m3'][1]:.3g}); "
        f"fit over {fit['band_cycle_per_m'][0]:g}–{fit['band_cycle_per_m'][1]:g} cycle/m: Gd(n0) "
        f"{fit['level_at_n0_m3']:.4g} ± {fit['level_ci95_m3']:.2g} m³, slope {fit['slope']:.4f} ± "
        f"{fit['slope_ci95']:.2g} (ISO: -2).", "",
        f"Fig. 5: rear behind front, L/V = {1e3 * prof['delay_s']:.2f} ms; by cross-correlation "
        + "; ".join(f"{ph} {tr} {1e3 * v['mean']:.2f} ± {1e3 * v['ci95']:.2g} ms"
                    for ph, tracks in lag.items() for tr, v in tracks.items())
        + "; left-right correlation " + ", ".join(f"{ph} {v['mean']:+.4f}"
                                                  for ph, v in prof["left_right_correlation"].items()) + ".", "",
        "Fig. 7: peaks " + ", ".join(f"{k} {v['gain']:.3f} at {v['f_hz']:.2f} Hz" for k, v in sens["peak"].items())
        + ".", "",
        f"Fig. 15: F/v over |v| > {V_RATIO_MIN:g} m/s per command [N s/m] "
        f"(range {dmp['c_min']:g}–{dmp['c_max']:g}):", "",
        "| command | F/v min | F/v max | c at the end | min power F·v [W] |", "|---|---|---|---|---|",
        *(f"| {k} | {v['F_over_v_min']:.1f} | {v['F_over_v_max']:.1f} | {v['c_end']:.1f} | {v['power_min_W']:.3g} |"
          for k, v in fv.items()), "",
        f"Lag (f_cut {dmp['f_cut_hz']:g} Hz): 63 % of a step after {1e3 * dmp['step']['t_63_s']:.2f} ms "
        f"(the lag's time constant {1e3 * dmp['lag_time_constant_s']:.2f} ms); -3 dB at "
        f"{dmp['lag']['f_minus_3db_hz']:.3f} Hz, phase there {dmp['lag']['phase_at_minus_3db_deg']:.2f}° "
        f"(a first-order lag: -45°, less half a step of the held command: {-180 * STEP * dmp['f_cut_hz']:.2f}°)."]
    return "\n".join(lines)
