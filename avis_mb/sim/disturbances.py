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
pose, velocity and acceleration are mutually consistent at every sample; the
record is periodic and its phases depend on its length.  :class:`FloorStream`
gives the motion of a run of any length in constant memory, block by block, and
the same seed gives the same motion whatever the run's length: white noise
through the spectrum's filters.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.fft
from numpy.typing import NDArray

from avis_mb.model.coordinates import AXES
from avis_mb.model.errors import ConfigError

__all__ = ["VC_CURVES", "FloorSpectrum", "FloorMotion", "floor_motion", "FloorStream", "AXES"]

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


@functools.lru_cache(maxsize=16)
def _stream_filters(spectrum: FloorSpectrum, fs_hz: float, b: int) -> tuple[Array, Array]:
    """The excited axes and their FIR filters' spectra (3, b + 1, n) of a stream: pose, velocity, acceleration.

    A pure function of the spectrum, rate and block, cached: every run of a study designs them once per
    process.  The arrays are read-only.
    """
    f = np.fft.rfftfreq(b, 1.0 / fs_hz)
    w2 = (2 * np.pi * f) ** 2
    h_q = np.sqrt(spectrum.acceleration_psd(f) * fs_hz / 2)  # |H_a|, then / w^2
    h_q[1:] /= w2[1:, None]
    h_q[0] = h_q[1] if len(f) > 1 else 0.0  # the low-frequency plateau (S_a ~ f^4 below f_low)
    taps = np.roll(np.fft.irfft(h_q, b, axis=0), b // 2, axis=0) * np.hanning(b + 1)[:b, None]
    jw = 2j * np.pi * np.fft.rfftfreq(2 * b, 1.0 / fs_hz)
    H_q = np.fft.rfft(taps, 2 * b, axis=0)
    H_v = jw[:, None] * H_q
    H_v[-1] = 0.0  # the Nyquist bin of a real signal cannot carry a derivative's phase
    H = np.stack([H_q, H_v, jw[:, None] * H_v])  # (3, b + 1, 6): pose, velocity, acceleration
    axes = np.flatnonzero(np.any(h_q > 0, axis=0))
    H_axes = np.ascontiguousarray(H[:, :, axes])
    axes.flags.writeable = False
    H_axes.flags.writeable = False
    return axes, H_axes


class FloorStream:
    """Floor motion of unbounded length with the spectrum's PSD, generated block by block.

    Gaussian white noise, a new block of ``block`` samples for each of the six axes from
    ``numpy.random.default_rng([seed, j])`` for block j (an axis's motion does not depend on which
    others are excited), filtered by overlap-add through one FIR
    filter per output: the pose filter h_q has the frequency response sqrt(S_a(f) fs / 2) / (2 pi f)^2
    (its limit at DC), sampled at fs / block, made causal with a delay of block / 2 and tapered
    by a Hann window of ``block`` taps; velocity and acceleration are its exact derivatives
    (j w H_q and -w^2 H_q on the FFT grid of the convolution), so pose, velocity and acceleration
    stay consistent at every sample.  Sample k is the same whatever the run's length and the order
    in which the samples are asked for; memory stays a few blocks.

    Parameters
    ----------
    spectrum : FloorSpectrum
        Acceleration PSD per axis.
    fs_hz : float
        Sample rate [Hz].
    seed : int
        Seed of the noise.
    block : int, optional
        Samples per block, even (default 2^15: 3.6 s at 9 kHz, a 0.27 Hz grid for the filters).

    Notes
    -----
    The PSD is the spectrum's, smoothed by the window over about 2 fs / block (0.55 Hz at the
    default), which only the corners of the criterion at f_low and f_high notice.  Time k / fs_hz
    of the output is the filters' output block / 2 samples after the noise entered them; the
    pose has the spectrum's low-frequency plateau, not a zero mean.
    """

    def __init__(self, spectrum: FloorSpectrum, fs_hz: float, seed: int, block: int = 1 << 15) -> None:
        if block < 2 or block % 2:
            raise ConfigError(f"floor stream: block must be an even number of samples >= 2, got {block}")
        self.spectrum, self.fs_hz, self.seed, self.block = spectrum, float(fs_hz), int(seed), int(block)
        b = self.block
        self._axes, self._H_axes = _stream_filters(spectrum, self.fs_hz, b)
        self._blocks: dict[int, Array] = {}
        self._seg = np.zeros((b, 3, 6))
        self._s = None
        self._ahead: tuple[int, Array] | None = None  # (segment, rows) computed by prefetch()

    def _compute(self, j: int) -> list[Array] | None:
        """Filter output of noise block j on the excited axes, pose, velocity and acceleration, each (2 block, n):
        times (j - 1/2) block ... (j + 3/2) block; None before the first block (the filters at rest) or without
        excited axes.  A pure function of (seed, j)."""
        if j < 0 or not len(self._axes):
            return None
        b = self.block
        noise = np.random.default_rng([self.seed, j]).standard_normal((b, 6))[:, self._axes]
        spec = scipy.fft.rfft(noise, 2 * b, axis=0)
        spec_r = np.empty_like(spec)
        return [scipy.fft.irfft(np.multiply(spec, self._H_axes[r], out=spec_r), 2 * b, axis=0) for r in range(3)]

    def _block(self, j: int) -> list[Array] | None:
        """:meth:`_compute`, kept while its segments are in use."""
        out = self._blocks.get(j)
        if out is None:
            out = self._blocks[j] = self._compute(j)
        return out

    def _fill(self, seg: Array, s: int, block) -> None:
        """Segment s (samples s block ... (s + 1) block - 1) into ``seg`` from blocks s - 1, s and s + 1."""
        b, h = self.block, self.block // 2
        prev, cur, nxt = block(s - 1), block(s), block(s + 1)
        if cur is None:  # nothing excited: the segment stays at rest
            return
        for r in range(3):
            part = cur[r][h:h + b].copy()
            if prev is not None:
                part[:h] += prev[r][h + b:]
            part[h:] += nxt[r][:h]
            seg[:, r, self._axes] = part

    def _load(self, s: int) -> None:
        """Make segment s current: the one :meth:`prefetch` computed, or computed now."""
        ahead = self._ahead
        if ahead is not None and ahead[0] == s:
            self._s, self._seg, self._ahead = s, ahead[1], None
            return
        for j in [j for j in self._blocks if not s - 1 <= j <= s + 1]:
            del self._blocks[j]
        self._s = s
        self._fill(self._seg, s, self._block)

    def prefetch(self) -> None:
        """Compute the segment after the current one now, so that reaching it only swaps it in.

        For a caller that must answer every sample in time (:mod:`avis_mb.io.plant_server`): it calls
        this from a second thread (numpy's generator and scipy.fft release the GIL), and :meth:`row`
        then never spends the three filter blocks' FFTs (17 ms at the default block) on a sample.  The
        rows are the same bits as without it.  Nothing to do before the first :meth:`row` or when the
        next segment is ready.
        """
        s = self._s
        if s is None or not len(self._axes):
            return
        ahead = self._ahead
        if ahead is not None and ahead[0] == s + 1:
            return
        seg = np.zeros_like(self._seg)
        self._fill(seg, s + 1, self._compute)
        self._ahead = (s + 1, seg)

    def row(self, k: int) -> Array:
        """Pose, velocity and acceleration of sample k.

        Parameters
        ----------
        k : int
            Sample, >= 0.

        Returns
        -------
        ndarray, shape (3, 6)
            [q, v, a] per axis of ``AXES`` [m, m/s, m/s^2; rad, rad/s, rad/s^2]; a view, valid
            until a sample of another block is asked for.
        """
        s, i = divmod(k, self.block)
        if s != self._s:
            self._load(s)
        return self._seg[i]

    def segment(self, k: int) -> tuple[Array, int]:
        """The block of samples that holds sample k, for a compiled loop that reads rows itself.

        Parameters
        ----------
        k : int
            Sample, >= 0.

        Returns
        -------
        rows : ndarray, shape (block, 3, 6)
            [q, v, a] per sample of the block (a view, as :meth:`row`'s).
        first : int
            The sample of ``rows[0]``.
        """
        self.row(k)
        return self._seg, (k // self.block) * self.block

    def motion(self, n: int, start: int = 0) -> FloorMotion:
        """Samples ``start`` ... ``start + n - 1`` as a :class:`FloorMotion` (for analysis and tests).

        Parameters
        ----------
        n, start : int
            Number of samples and the first one.

        Returns
        -------
        FloorMotion
            Pose, velocity, acceleration, each (n, 6).
        """
        rows = np.empty((n, 3, 6))
        for k in range(n):  # a segment at a time would be faster; this path is not per-sample
            rows[k] = self.row(start + k)
        return FloorMotion(q=rows[:, 0].copy(), v=rows[:, 1].copy(), a=rows[:, 2].copy(), fs_hz=self.fs_hz)
