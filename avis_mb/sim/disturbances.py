"""Floor vibration as a prescribed random motion with a standard-criterion spectrum.

The VC vibration criteria give an RMS velocity per one-third octave band
(VC-A 50, VC-B 25, VC-C 12.5, VC-D 6.25, VC-E 3.12 um/s).  A band around f has
width ~0.2316 f, so a flat criterion v_rms corresponds to the velocity PSD
``S_v(f) = v_rms^2 / (0.2316 f)`` and the acceleration PSD ``(2 pi f)^2 S_v(f)``.
The criterion holds between ``f_low`` and ``f_high`` (1-80 Hz in the standard);
above ``f_high`` the acceleration PSD rolls off as (f_high / f)^4, below
``f_low`` as (f / f_low)^4, so the floor's displacement stays finite.

Rotations (theta_x, theta_y, theta_z) get the translational acceleration PSD
divided by ``rotation_length^2``: a rocking of a floor of that span.

:func:`floor_motion` synthesises the acceleration by random-phase Fourier
synthesis with exactly this PSD and integrates it in the frequency domain, so
pose, velocity and acceleration are mutually consistent at every sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from avis_mb.model.coordinates import AXES
from avis_mb.model.errors import ConfigError

__all__ = ["VC_CURVES", "FloorSpectrum", "FloorMotion", "floor_motion", "AXES"]

Array = NDArray[np.float64]

VC_CURVES: dict[str, float] = {"VC-A": 50e-6, "VC-B": 25e-6, "VC-C": 12.5e-6, "VC-D": 6.25e-6, "VC-E": 3.12e-6}
"""RMS velocity per one-third octave band [m/s]."""

BAND_WIDTH = 0.2316  # one-third octave band width / centre frequency


@dataclass(frozen=True)
class FloorSpectrum:
    """Floor acceleration spectrum per axis.

    Attributes
    ----------
    level : str
        VC criterion name, e.g. "VC-D".
    axes : tuple of str
        Excited axes (names from ``AXES``); the experiment's case is ("z", "theta_x", "theta_y").
    f_low, f_high : float
        Band of the flat-velocity criterion [Hz].
    rotation_length : float
        Span that turns translational into rotational acceleration [m].

    Raises
    ------
    ConfigError
        If ``level`` is not a key of :data:`VC_CURVES` or an axis is not in ``AXES``.
    """

    level: str = "VC-D"
    axes: tuple[str, ...] = AXES
    f_low: float = 1.0
    f_high: float = 80.0
    rotation_length: float = 2.0

    def __post_init__(self) -> None:
        if self.level not in VC_CURVES:
            raise ConfigError(f"unknown floor level '{self.level}'; choose one of {', '.join(VC_CURVES)}")
        bad = [a for a in self.axes if a not in AXES]
        if bad:
            raise ConfigError(f"unknown floor axes {bad}; choose from {', '.join(AXES)}")

    def acceleration_psd(self, f: Array) -> Array:
        """One-sided acceleration PSD per axis, shape (len(f), 6) [(m/s^2)^2/Hz, (rad/s^2)^2/Hz].

        ``(2 pi f)^2 v_rms^2 / (0.2316 f)`` with f clipped to [f_low, f_high], times
        (f_high / f)^4 above the band and (f / f_low)^4 below it; rotations divided by
        ``rotation_length^2``; axes not in :attr:`axes` are zero.

        Parameters
        ----------
        f : array_like, shape (n_f,)
            Frequencies, >= 0 [Hz].

        Returns
        -------
        ndarray, shape (n_f, 6)
            PSD per axis in the order of ``AXES`` [(m/s^2)^2/Hz, (rad/s^2)^2/Hz].
        """
        f = np.asarray(f, dtype=float)
        v_rms = VC_CURVES[self.level]
        fc = np.clip(f, self.f_low, self.f_high)
        s = (2 * np.pi * fc) ** 2 * v_rms**2 / (BAND_WIDTH * fc)
        ratio = np.divide(self.f_high, f, out=np.ones_like(f), where=f > self.f_high)
        s = s * ratio**4
        s = s * np.where(f < self.f_low, (f / self.f_low) ** 4, 1.0)
        out = np.zeros((len(f), 6))
        for i, ax in enumerate(AXES):
            if ax in self.axes:
                out[:, i] = s / (self.rotation_length**2 if i >= 3 else 1.0)
        return out


@dataclass(frozen=True)
class FloorMotion:
    """Sampled floor motion: pose, velocity, acceleration, each (N, 6).

    Columns in the order of ``AXES`` (x y z theta_x theta_y theta_z).

    Attributes
    ----------
    q : ndarray, shape (N, 6)
        Floor pose [m, rad].
    v : ndarray, shape (N, 6)
        Floor velocity [m/s, rad/s].
    a : ndarray, shape (N, 6)
        Floor acceleration [m/s^2, rad/s^2].
    fs_hz : float
        Sample rate [Hz].
    """

    q: Array
    v: Array
    a: Array
    fs_hz: float


def floor_motion(spectrum: FloorSpectrum, n: int, fs_hz: float, seed: int) -> FloorMotion:
    """Random floor motion of ``n`` samples with the spectrum's PSD, repeatable by ``seed``.

    Random-phase synthesis: each FFT bin gets the amplitude that gives the
    one-sided PSD S(f) exactly (periodogram sense) and a uniform random phase;
    velocity and pose divide by (j w) and (j w)^2 (the DC bin set to zero).
    The signals are periodic with period ``n / fs_hz``; for even ``n`` the Nyquist bin is real.

    Parameters
    ----------
    spectrum : FloorSpectrum
        Acceleration PSD per axis.
    n : int
        Number of samples.
    fs_hz : float
        Sample rate [Hz].
    seed : int
        Seed of the random phases (``numpy.random.default_rng``).

    Returns
    -------
    FloorMotion
        Pose [m, rad], velocity [m/s, rad/s] and acceleration [m/s^2, rad/s^2], each (n, 6), zero mean.
    """
    rng = np.random.default_rng(seed)
    f = np.fft.rfftfreq(n, 1.0 / fs_hz)
    psd = spectrum.acceleration_psd(f)
    df = fs_hz / n
    amplitude = np.sqrt(psd * df / 2) * n  # |X_k| with S = 2 |X_k|^2 / (n^2 df)
    phase = np.exp(2j * np.pi * rng.random(psd.shape))
    spec_a = amplitude * phase
    spec_a[0] = 0.0
    if n % 2 == 0:
        spec_a[-1] = spec_a[-1].real
    jw = 2j * np.pi * f
    jw[0] = 1.0
    spec_v = spec_a / jw[:, None]
    spec_q = spec_v / jw[:, None]
    spec_v[0] = 0.0
    spec_q[0] = 0.0
    return FloorMotion(q=np.fft.irfft(spec_q, n, axis=0), v=np.fft.irfft(spec_v, n, axis=0),
                       a=np.fft.irfft(spec_a, n, axis=0), fs_hz=fs_hz)
