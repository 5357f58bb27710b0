"""Excitation signals for identifying the secondary paths: random-phase multisines and band-limited noise.

A multisine of period N samples puts energy exactly on the FFT bins it names,
so with whole periods the FRF at those bins needs no window (no leakage) and
the spread over periods measures the noise.  Phases are random (a seed) and
then improved for a low crest factor by the classic clipping iteration
(Van der Ouderaa, Schoukens and Renneboog, 1988): clip the time signal, keep
the new phases, restore the amplitude spectrum.  For MIMO paths the channels
are excited one after the other (one experiment per input), which gives each
column of the FRF matrix from its own experiment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal as sig
from numpy.typing import NDArray

from avis_mb.io.interface import Command, Measurement
from avis_mb.model.parameters import nominal_fs_hz

from .frf import IdentificationError

__all__ = ["Multisine", "multisine", "crest_factor", "band_noise", "ExcitationController"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Multisine:
    """One period of a multisine and its design.

    Attributes
    ----------
    signal : ndarray, shape (N,)
        One period [unit of the actuator: V or A].
    bins : ndarray of int
        Excited FFT bins of the period (frequency = bin * fs / N).
    fs_hz : float
        Sample rate [Hz].
    """

    signal: Array
    bins: NDArray[np.int64]
    fs_hz: float

    @property
    def period(self) -> int:
        """Samples per period, N (the period lasts N / fs_hz seconds)."""
        return self.signal.size

    @property
    def frequencies(self) -> Array:
        """Excited frequencies [Hz]."""
        return self.bins * self.fs_hz / self.period

    def repeat(self, periods: int) -> Array:
        """``periods`` whole periods back to back.

        Parameters
        ----------
        periods : int
            Number of periods.

        Returns
        -------
        ndarray, shape (periods * N,)
            The signal repeated [V or A].
        """
        return np.tile(self.signal, periods)


def crest_factor(x: Array) -> float:
    """max |x| / RMS(x).

    Parameters
    ----------
    x : array_like, shape (N,)
        Signal, any unit (not all zero).

    Returns
    -------
    float
        Crest factor, dimensionless (sqrt(2) for a sine).
    """
    x = np.asarray(x, dtype=float)
    return float(np.max(np.abs(x)) / np.sqrt(np.mean(x**2)))


def multisine(f_min_hz: float, f_max_hz: float, amplitude: float, fs_hz: float | None = None, period: int | None = None,
              log_spaced: int | None = None, seed: int = 0, crest_iterations: int = 50) -> Multisine:
    """A random-phase multisine with a flat amplitude spectrum between f_min and f_max.

    Parameters
    ----------
    f_min_hz, f_max_hz : float
        Band [Hz]; bins are whole multiples of fs / period.
    amplitude : float
        Peak value of the signal (the actuator limit it must respect) [V or A].
    fs_hz : float, optional
        Sample rate [Hz] (default the nominal parameter set's ``io.fs_hz``, :func:`avis_mb.model.parameters.nominal_fs_hz`).
    period : int, optional
        Samples per period (fs / period is the frequency resolution; default one second).
    log_spaced : int, optional
        Excite about this many bins, log-spaced over the band, instead of every bin
        (more power per line; the unexcited bins show the noise and the nonlinearity).
    seed : int
        Seed of the random phases.
    crest_iterations : int
        Clipping iterations that lower the crest factor (0: random phases only).

    Returns
    -------
    Multisine
        One period, scaled to a peak of ``amplitude``, with its bins and sample rate.

    Raises
    ------
    IdentificationError
        If not 0 < f_min < f_max < fs/2, ``amplitude`` is not > 0, or no bin of the resolution
        fs / period lies in the band.
    """
    fs_hz = nominal_fs_hz() if fs_hz is None else fs_hz
    period = int(round(fs_hz)) if period is None else period
    df = fs_hz / period
    if not 0 < f_min_hz < f_max_hz < fs_hz / 2:
        raise IdentificationError(f"multisine band must satisfy 0 < f_min < f_max < fs/2, got {f_min_hz} to {f_max_hz} Hz")
    if not amplitude > 0:
        raise IdentificationError(f"multisine amplitude must be > 0, got {amplitude}")
    k_lo, k_hi = int(np.ceil(f_min_hz / df)), int(np.floor(f_max_hz / df))
    if k_hi < k_lo:
        raise IdentificationError(f"no FFT bin of resolution {df:g} Hz between {f_min_hz} and {f_max_hz} Hz; lengthen the period")
    bins = np.arange(k_lo, k_hi + 1)
    if log_spaced is not None:
        bins = np.unique(np.round(np.geomspace(k_lo, k_hi, log_spaced)).astype(int))
    rng = np.random.default_rng(seed)
    spec = np.zeros(period // 2 + 1, dtype=complex)
    mag = np.ones(bins.size)
    spec[bins] = mag * np.exp(2j * np.pi * rng.random(bins.size))
    x = np.fft.irfft(spec, n=period)
    for _ in range(crest_iterations):
        lim = 0.8 * np.max(np.abs(x))  # clip the peaks, keep the phases, restore the flat spectrum
        xs = np.fft.rfft(np.clip(x, -lim, lim))
        spec[bins] = mag * np.exp(1j * np.angle(xs[bins]))
        x = np.fft.irfft(spec, n=period)
    x *= amplitude / np.max(np.abs(x))
    return Multisine(signal=x, bins=bins, fs_hz=fs_hz)


def band_noise(n: int, f_min_hz: float, f_max_hz: float, amplitude: float, fs_hz: float | None = None,
               seed: int = 0) -> Array:
    """Gaussian noise band-limited (4th-order Butterworth) to [f_min, f_max], scaled to a peak of ``amplitude``.

    Parameters
    ----------
    n : int
        Samples.
    f_min_hz, f_max_hz : float
        Band [Hz].
    amplitude : float
        Peak value [V or A].
    fs_hz : float, optional
        Sample rate [Hz] (default the nominal parameter set's ``io.fs_hz``, :func:`avis_mb.model.parameters.nominal_fs_hz`).
    seed : int
        Seed of the noise.

    Returns
    -------
    ndarray, shape (n,)
        The signal.

    Raises
    ------
    IdentificationError
        If not 0 < f_min < f_max < fs/2.
    """
    fs_hz = nominal_fs_hz() if fs_hz is None else fs_hz
    if not 0 < f_min_hz < f_max_hz < fs_hz / 2:
        raise IdentificationError(f"noise band must satisfy 0 < f_min < f_max < fs/2, got {f_min_hz} to {f_max_hz} Hz")
    sos = sig.butter(4, [f_min_hz, f_max_hz], btype="band", fs=fs_hz, output="sos")
    x = sig.sosfilt(sos, np.random.default_rng(seed).standard_normal(n))
    return x * (amplitude / np.max(np.abs(x)))


class ExcitationController:
    """A 'controller' that plays excitation signals on the actuators (for the loop runner).

    Parameters
    ----------
    base : ndarray, shape (N, 6), optional
        Base VCM voltages per sample [V].
    stage : ndarray, shape (N,), optional
        Stage current per sample [A].

    After the signals end the outputs are zero.
    """

    bad_samples = 0
    last_bad = False

    def __init__(self, base: Array | None = None, stage: Array | None = None) -> None:
        self.base, self.stage = base, stage
        self.command = Command()
        self._k = 0

    def step(self, meas: Measurement, r: Array) -> Command:
        """One sample: the next row of the excitation signals, zero once they are used up.

        Parameters
        ----------
        meas : Measurement
            Sensor data of the sample (not used: the excitation is open loop).
        r : ndarray, shape (4,)
            Stage reference and its derivatives [m, m/s, m/s^2, m/s^3] (not used).

        Returns
        -------
        Command
            An internal object, updated in place every sample: base voltages [V], stage current [A].
        """
        k, cmd = self._k, self.command
        cmd.base_voltage[:] = self.base[k] if self.base is not None and k < len(self.base) else 0.0
        cmd.stage_current = float(self.stage[k]) if self.stage is not None and k < len(self.stage) else 0.0
        self._k += 1
        return cmd
