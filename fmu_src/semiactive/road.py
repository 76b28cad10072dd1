"""ISO 8608 random road profiles and the four-wheel road input they produce.

The module depends on numpy only because it is bundled inside the road FMU.

A profile is generated once on a uniform spatial grid by inverse real FFT: every
spectral line k/length inside [n_min, n_max] gets the exact ISO 8608 amplitude
sqrt(2 Gd(n_k) dn) and a uniform random phase.  Fixing the amplitudes (the default,
``amplitudes="fixed"``) leaves the phases as the only randomness, so any seed
reproduces the class PSD exactly on the profile's own frequency lines.  With
``amplitudes="random"`` each line's amplitude is drawn as well, Rayleigh-distributed
with the same mean square, which makes the coefficients complex Gaussian and the
profile a Gaussian random process (both are ISO 8608 generation methods; docs/model.md
§7).  The FFT makes the profile periodic over its length, which lets it be evaluated
at any distance x, including the negative x the rear axle sees at start-up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .domain import FADE_IN, PHASES

ROAD_CLASSES = ("A", "B", "C", "D", "E", "F", "G", "H")
N0 = 0.1  # reference spatial frequency n0 [cycle/m]
GD_A = 16e-6  # geometric-mean Gd(n0) of class A [m^3]
CLASS_STEP = 4.0  # ratio of Gd(n0) between consecutive classes (a 6 dB step)
WAVINESS = 2.0  # ISO 8608 exponent w in Gd(n) = Gd(n0) (n/n0)^-w
#: Seeds the Road FMU takes: its seed is an fmi2Integer (32-bit), and numpy's generator
#: needs seeds >= 0; a larger seed would wrap on its way into the FMU.
SEED_RANGE = (0, 2**31 - 1)
#: m, fade-in distances the Road FMU takes (0: no fade-in).
FADE_IN_RANGE = (0.0, 1e4)
_PHASE_SIGN = {"coordinate": 1.0, "antiphase": -1.0}  # z_right = sign * z_left
#: How the line amplitudes are chosen: exact ISO 8608 values, or random with that mean square.
AMPLITUDES = ("fixed", "random")


def _require(ok: bool, name: str, value: object, allowed: str) -> None:
    """Raise ValueError naming the parameter, its value and what is allowed."""
    if not ok:
        raise ValueError(f"{name}={value!r} is invalid; allowed: {allowed}")


def class_psd_level(road_class: str) -> float:
    """Geometric-mean displacement PSD of an ISO 8608 class at n0.

    Parameters
    ----------
    road_class : str
        ISO 8608 class, one of ``ROAD_CLASSES`` ("A" .. "H").

    Returns
    -------
    float
        Gd(n0) [m^3] (i.e. m^2 per cycle/m): 16e-6 for A, times 4 per class,
        so 256e-6 for C.

    Raises
    ------
    ValueError
        If `road_class` is not in ``ROAD_CLASSES``.
    """
    _require(road_class in ROAD_CLASSES, "road_class", road_class, ", ".join(ROAD_CLASSES))
    return GD_A * CLASS_STEP ** ROAD_CLASSES.index(road_class)


def displacement_psd(n, road_class: str):
    """One-sided ISO 8608 displacement PSD Gd(n) = Gd(n0) (n/n0)^-2.

    Parameters
    ----------
    n : float or array_like
        Spatial frequency [cycle/m], > 0.
    road_class : str
        ISO 8608 class, one of ``ROAD_CLASSES``.

    Returns
    -------
    float or ndarray
        Gd(n) [m^3], same shape as `n`.
    """
    return class_psd_level(road_class) * (np.asarray(n, dtype=float) / N0) ** -WAVINESS


@dataclass(frozen=True, slots=True, eq=False)
class RoadProfile:
    """One spatially periodic road profile z(x) sampled on a uniform grid.

    Build it with :meth:`iso8608`; the constructor takes a ready sample array.

    Parameters
    ----------
    z : ndarray
        Heights [m] at x = i * dx, i = 0 .. len(z) - 1; the profile repeats with
        period ``len(z) * dx``.  Stored read-only.
    dx : float
        Grid spacing [m], > 0.
    """

    z: np.ndarray
    dx: float
    # z with its first two samples appended, so that index i + 1 never needs a
    # modulo, even when (x/dx) % n rounds up to exactly n for tiny negative x.
    _z_wrapped: np.ndarray = field(init=False, repr=False)
    _z_list: list = field(init=False, repr=False)  # the same as Python floats, for the scalar path

    def __post_init__(self) -> None:
        _require(np.isfinite(self.dx) and self.dx > 0, "dx", self.dx, "finite spacing > 0 m")
        z = np.array(self.z, dtype=float)  # private copy: the profile is immutable
        _require(z.ndim == 1 and z.size >= 2, "z", z.shape, "1-D array of >= 2 heights")
        z.flags.writeable = False
        wrapped = np.concatenate((z, z[:2]))
        wrapped.flags.writeable = False
        object.__setattr__(self, "z", z)
        object.__setattr__(self, "_z_wrapped", wrapped)
        object.__setattr__(self, "_z_list", wrapped.tolist())

    @classmethod
    def iso8608(
        cls,
        road_class: str = "C",
        seed: int | None = 1,
        length: float = 2048.0,
        dx: float = 0.01,
        n_min: float = 0.01,
        n_max: float = 10.0,
        amplitudes: str = "fixed",
    ) -> RoadProfile:
        """Generate a random profile with an ISO 8608 class spectrum.

        Parameters
        ----------
        road_class : str, default "C"
            ISO 8608 class, one of ``ROAD_CLASSES``.
        seed : int or None, default 1
            Seed for ``numpy.random.default_rng``; equal seeds give bit-identical
            profiles.
        length : float, default 2048.0
            Minimum profile length [m]; the number of points is rounded up to a
            power of two, so the period is ``2**m * dx`` (2621.44 m by default).
        dx : float, default 0.01
            Grid spacing [m].
        n_min, n_max : float, default 0.01, 10.0
            Band of spatial frequencies given energy [cycle/m];
            0 < n_min < n_max <= 1/(2 dx).
        amplitudes : str, default "fixed"
            One of ``AMPLITUDES``. "fixed": every line has the amplitude
            sqrt(2 Gd(n_k) dn), only the phases are random. "random": that amplitude
            times a Rayleigh factor of unit mean square, drawn after the phases from
            the same generator (so a seed keeps its phases): the mean PSD is the same,
            each realisation's scatters.

        Returns
        -------
        RoadProfile
            Zero-mean profile with heights [m].

        Raises
        ------
        ValueError
            On an unknown class or amplitude option or a non-positive / inconsistent
            length, dx or band.
        """
        gd_n0 = class_psd_level(road_class)
        _require(amplitudes in AMPLITUDES, "amplitudes", amplitudes, ", ".join(AMPLITUDES))
        _require(np.isfinite(dx) and dx > 0, "dx", dx, "finite spacing > 0 m")
        _require(np.isfinite(length) and length >= 2 * dx, "length", length, f"finite length >= 2*dx = {2 * dx} m")
        nyquist = 0.5 / dx
        _require(0 < n_min < n_max, "n_min", n_min, f"0 < n_min < n_max = {n_max} cycle/m")
        _require(n_max <= nyquist, "n_max", n_max, f"n_max <= 1/(2 dx) = {nyquist} cycle/m")

        # round() absorbs the representation error of length/dx (2048/0.01 is not exact)
        n_points = 1 << (int(np.ceil(round(length / dx, 6))) - 1).bit_length()
        dn = 1.0 / (n_points * dx)  # line spacing [cycle/m]
        n_k = np.arange(n_points // 2 + 1) * dn
        lines = np.flatnonzero((n_k >= n_min) & (n_k <= n_max))  # excludes DC: zero mean
        amplitude = np.sqrt(2.0 * gd_n0 * (n_k[lines] / N0) ** -WAVINESS * dn)
        rng = np.random.default_rng(seed)
        phase = rng.uniform(0.0, 2.0 * np.pi, lines.size)
        if amplitudes == "random":
            # Rayleigh of scale 1/sqrt(2): E[R^2] = 1, so each line keeps its mean square;
            # with the uniform phase, R e^{i phi} is a unit complex Gaussian.
            amplitude = amplitude * rng.rayleigh(np.sqrt(0.5), lines.size)
        spectrum = np.zeros(n_k.size, dtype=complex)
        # irfft(X)[j] = (2/N) sum_k Re(X_k e^{2 pi i k j/N}) away from DC and Nyquist,
        # so X_k = (N/2) A_k e^{i phi_k} yields sum_k A_k cos(2 pi n_k x_j + phi_k).
        spectrum[lines] = 0.5 * n_points * amplitude * np.exp(1j * phase)
        return cls(np.fft.irfft(spectrum, n_points), dx)

    @property
    def length(self) -> float:
        """Period of the profile [m]."""
        return self.z.size * self.dx

    def height(self, x):
        """Profile height at distance x, linearly interpolated and periodic.

        Parameters
        ----------
        x : float or array_like
            Distance along the road [m]; any real value (the profile wraps).

        Returns
        -------
        float or ndarray
            Height z(x) [m]; a float for a scalar (int/float) input, else an
            array of the shape of `x`.  Both paths use the same arithmetic and
            agree bit for bit.
        """
        n = self.z.size
        if isinstance(x, (float, int)):
            # Hot path (called every 1 ms step): plain float arithmetic on a list.
            u = (x / self.dx) % n
            i = int(u)
            z = self._z_list
            z_i = z[i]
            return z_i + (u - i) * (z[i + 1] - z_i)
        u = np.asarray(x, dtype=float) / self.dx % n
        i = u.astype(np.intp)
        z = self._z_wrapped
        z_i = z[i]
        return z_i + (u - i) * (z[i + 1] - z_i)


class RoadInput:
    """Road heights under the four wheels of a vehicle driving at constant speed.

    The front axle is at x = V t; the rear axle follows at x = V t - L, so the
    rear signals are the front ones delayed by L/V.  Left and right tracks are
    equal ("coordinate") or opposite ("antiphase").  Wheels: 1 front-left,
    2 front-right, 3 rear-left, 4 rear-right.

    Parameters
    ----------
    profile : RoadProfile
        Left-track profile z(x) [m].
    speed : float
        Forward speed V [m/s], finite and > 0.
    wheelbase : float
        Wheelbase L [m], finite and > 0: the vehicle's l_f + l_r
        (`semiactive.parameters.VehicleParams.wheelbase`), which the road does not know.
    phase : str, default "coordinate"
        Right-track relation, one of ``PHASES``.
    fade_in : float, default 10.0
        Distance [m] over which the road rises from flat (x <= 0) to the full
        profile with a smoothstep ramp s^2 (3 - 2 s), s = x / fade_in, so the vehicle, which starts in its static
        equilibrium on a flat road, is not hit by a step of the road height
        (model.md §7). 0 switches the ramp off. Applied as a function of distance,
        so the rear wheels still see exactly the front signal delayed by L/V.

    Raises
    ------
    ValueError
        If speed, wheelbase or phase is out of range.
    """

    __slots__ = ("profile", "speed", "wheelbase", "phase", "fade_in", "_sign")

    def __init__(self, profile: RoadProfile, speed: float, wheelbase: float,
                 phase: str = "coordinate", fade_in: float = FADE_IN):
        _require(np.isfinite(speed) and speed > 0, "speed", speed, "finite speed > 0 m/s")
        _require(np.isfinite(wheelbase) and wheelbase > 0, "wheelbase", wheelbase, "finite wheelbase > 0 m")
        _require(phase in PHASES, "phase", phase, ", ".join(PHASES))
        _require(np.isfinite(fade_in) and fade_in >= 0, "fade_in", fade_in, "finite distance >= 0 m")
        self.profile = profile
        self.speed = float(speed)
        self.wheelbase = float(wheelbase)
        self.phase = phase
        self.fade_in = float(fade_in)
        self._sign = _PHASE_SIGN[phase]

    def _track(self, x: float) -> float:
        """Left-track height at distance x [m], with the fade-in ramp."""
        if x >= self.fade_in:
            return self.profile.height(x)
        if x <= 0.0:
            return 0.0
        s = x / self.fade_in
        return s * s * (3.0 - 2.0 * s) * self.profile.height(x)

    def _track_array(self, x: np.ndarray) -> np.ndarray:
        # Same arithmetic as _track, so both paths agree bit for bit.
        if self.fade_in == 0.0:
            return self.profile.height(x)
        s = np.clip(x / self.fade_in, 0.0, 1.0)
        return np.where(x >= self.fade_in, 1.0, s * s * (3.0 - 2.0 * s)) * self.profile.height(x)

    def heights(self, t: float) -> tuple[float, float, float, float]:
        """Road heights under the four wheels at time t.

        Parameters
        ----------
        t : float
            Time [s]; negative or t < L/V is fine (the profile is periodic).

        Returns
        -------
        tuple of float
            (z_r1, z_r2, z_r3, z_r4) [m] for front-left, front-right,
            rear-left, rear-right.
        """
        x = self.speed * t
        z_front = self._track(x)
        z_rear = self._track(x - self.wheelbase)
        return z_front, self._sign * z_front, z_rear, self._sign * z_rear

    def heights_array(self, t) -> np.ndarray:
        """Vectorised :meth:`heights`, bit-identical to it element by element.

        Parameters
        ----------
        t : array_like
            Times [s], any shape.

        Returns
        -------
        ndarray
            Heights [m] of shape ``t.shape + (4,)``, columns z_r1 .. z_r4.
        """
        x = self.speed * np.asarray(t, dtype=float)
        z_front = self._track_array(x)
        z_rear = self._track_array(x - self.wheelbase)
        return np.stack((z_front, self._sign * z_front, z_rear, self._sign * z_rear), axis=-1)
