"""Frequency-response estimates from logged runs: H1 with Welch averaging, and the exact-bin periodic estimate.

Any run log (:mod:`avis_mb.io.runlog`, simulated or recorded on hardware) is
input: name the input and output channels.  For a MIMO path excited one input
at a time, pass one log per experiment: the H1 estimate stacks the spectra of
all experiments, ``H = S_yu S_uu^-1`` per frequency, and the coherence of entry
(i, j) comes from the experiment that excites input j.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import scipy.signal as sig
from numpy.typing import NDArray

from avis_mb.io.runlog import CHANNELS, log_fs_hz
from avis_mb.model.errors import AvisError

__all__ = ["FRF", "IdentificationError", "h1", "periodic", "signals_from_log"]

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


class IdentificationError(AvisError, ValueError):
    """Data that cannot give the asked estimate; the message names the channel or experiment."""


@dataclass
class FRF:
    """A frequency response matrix H (F, n_out, n_in) with its coherence and, if known, noise variance.

    Attributes
    ----------
    f_hz : ndarray, shape (F,)
        Frequencies [Hz].
    H : ndarray of complex, shape (F, n_out, n_in)
        Response from input j to output i at each frequency [unit of output / unit of input,
        e.g. m/A or (m/s^2)/V]; NaN where it is undetermined.
    coherence : ndarray, shape (F, n_out, n_in)
        Coherence of each entry, in [0, 1].
    variance : ndarray, shape (F, n_out, n_in), optional
        Variance of each entry of H from the spread over periods [(unit of H)^2]; None for H1.
    inputs, outputs : tuple of str
        Names of the inputs and outputs (channels or axes), may be empty.
    """

    f_hz: Array
    H: CArray
    coherence: Array
    variance: Array | None = None
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()

    def entry(self, i: int, j: int) -> CArray:
        """The response from input ``j`` to output ``i`` over frequency.

        Parameters
        ----------
        i : int
            Output index.
        j : int
            Input index.

        Returns
        -------
        ndarray of complex, shape (F,)
            ``H[:, i, j]`` (a view) [unit of output / unit of input].
        """
        return self.H[:, i, j]


def signals_from_log(log: dict[str, Any], channel: str, columns: Sequence[int] | None = None,
                     start_s: float = 0.0) -> Array:
    """The samples of ``channel`` (N, k) from ``start_s`` on, optionally only ``columns``.

    Parameters
    ----------
    log : dict
        A run log as :func:`avis_mb.io.runlog.read_log` returns it.
    channel : str
        Channel name of :data:`avis_mb.io.runlog.CHANNELS`, e.g. ``"u_stage"`` or ``"a_i_meas"``.
    columns : sequence of int, optional
        Columns to keep (default all).
    start_s : float, optional
        Time to skip at the start [s], converted to samples at the log's rate
        (:func:`avis_mb.io.runlog.log_fs_hz`).

    Returns
    -------
    ndarray, shape (N, k)
        The samples as float, a 1-D channel as one column, in the channel's unit (SI).

    Raises
    ------
    IdentificationError
        If the channel is not in the log or a kept sample is NaN or infinite.
    """
    if channel not in log:
        known = ", ".join(CHANNELS)
        raise IdentificationError(f"channel '{channel}' is not in the log (channels: {known})")
    x = np.asarray(log[channel], dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    if columns is not None:
        x = x[:, list(columns)]
    fs = log_fs_hz(log)
    x = x[int(round(start_s * fs)):]
    bad = ~np.isfinite(x)
    if bad.any():
        col = int(np.nonzero(bad.any(axis=0))[0][0])
        raise IdentificationError(f"channel '{channel}' column {col} has {int(bad[:, col].sum())} non-finite samples")
    return x


def _check(u: Array, y: Array, what: str) -> tuple[Array, Array]:
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    u = u[:, None] if u.ndim == 1 else u
    y = y[:, None] if y.ndim == 1 else y
    if u.shape[0] != y.shape[0]:
        raise IdentificationError(f"{what}: input has {u.shape[0]} samples, output {y.shape[0]}: lengths must match")
    return u, y


def h1(experiments: Sequence[tuple[Array, Array]], fs_hz: float, resolution_hz: float = 1.0,
       inputs: tuple[str, ...] = (), outputs: tuple[str, ...] = (), window: str = "hann") -> FRF:
    """H1 estimate (Welch) from one or more experiments.

    ``window`` "hann" (50 % overlap, for random excitation) or "boxcar" (no overlap: with
    segments of whole periods of a periodic excitation the estimate has no leakage).

    Parameters
    ----------
    experiments : list of (u (N, n_in), y (N, n_out))
        One experiment per excited input (or one for a SISO/SIMO path).
    fs_hz : float
        Sample rate [Hz].
    resolution_hz : float
        Frequency resolution (segment length fs / resolution) [Hz].
    inputs, outputs : tuple of str, optional
        Names stored in the result (``inputs`` also names an unexcited input in the error).
    window : str, optional
        "hann" (default) or "boxcar".

    Returns
    -------
    FRF
        ``f_hz`` (nseg // 2 + 1,) from 0 to fs/2, ``H`` (F, n_out, n_in) = S_yu S_uu^-1 (NaN where
        S_uu is singular or an input has no power), ``coherence`` per entry from the experiment
        that drives its input most; no variance.

    Raises
    ------
    IdentificationError
        On mismatched lengths, an experiment shorter than one segment, no experiments, an unknown
        ``window``, or when an input is not excited in any experiment.
    """
    nseg = int(round(fs_hz / resolution_hz))
    if window not in ("hann", "boxcar"):
        raise IdentificationError(f"window must be 'hann' or 'boxcar', got '{window}'")
    kw = dict(nperseg=nseg, window=window, noverlap=nseg // 2 if window == "hann" else 0, detrend=False)
    per_exp = []
    for e, (u, y) in enumerate(experiments):
        u, y = _check(u, y, f"experiment {e}")
        if u.shape[0] < nseg:
            raise IdentificationError(f"experiment {e}: {u.shape[0]} samples, fewer than one segment ({nseg})")
        ni, no = u.shape[1], y.shape[1]
        f, _ = sig.welch(u[:, 0], fs_hz, **kw)
        su = np.zeros((f.size, ni, ni), dtype=complex)
        sy = np.zeros((f.size, no, ni), dtype=complex)
        for a in range(ni):
            for b in range(ni):
                su[:, a, b] = sig.csd(u[:, b], u[:, a], fs_hz, **kw)[1]  # E[u_a conj(u_b)]
            for i in range(no):
                sy[:, i, a] = sig.csd(u[:, a], y[:, i], fs_hz, **kw)[1]  # E[y_i conj(u_a)]
        yy = np.stack([sig.welch(y[:, i], fs_hz, **kw)[1] for i in range(no)], axis=1)
        per_exp.append((su, sy, yy))
    if not per_exp:
        raise IdentificationError("no experiments given")
    suu = sum(p[0] for p in per_exp)
    syu = sum(p[1] for p in per_exp)
    coh = np.zeros(syu.shape)
    for a in range(suu.shape[1]):  # coherence of input a from the experiment that drives it most
        su, sy, yy = max(per_exp, key=lambda p: float(np.sum(p[0][:, a, a].real)))
        coh[:, :, a] = np.abs(sy[:, :, a]) ** 2 / np.maximum(su[:, a, a].real[:, None] * yy, 1e-300)
    power = np.array([np.max(suu[:, a, a].real) for a in range(suu.shape[1])])
    quiet = np.nonzero(power <= 1e-12 * max(power.max(), 1e-300))[0]
    if quiet.size:
        name = inputs[quiet[0]] if inputs else f"input {quiet[0]}"
        raise IdentificationError(f"{name} is not excited in any experiment: its column of H is undetermined")
    # S_yu S_uu^-1 where S_uu is invertible; NaN at frequencies without input power (between multisine lines)
    H = np.full(syu.shape, np.nan, dtype=complex)
    diag = np.stack([suu[:, a, a].real for a in range(suu.shape[1])], axis=1)
    ok = np.all(diag > 1e-12 * power[None, :], axis=1)
    ok &= np.linalg.cond(suu) < 1e12
    H[ok] = np.linalg.solve(suu[ok].transpose(0, 2, 1), syu[ok].transpose(0, 2, 1)).transpose(0, 2, 1)
    return FRF(f_hz=f, H=H, coherence=np.clip(coh, 0.0, 1.0), inputs=inputs, outputs=outputs)


def periodic(u: Array, y: Array, period: int, bins: Sequence[int], fs_hz: float, skip_periods: int = 1,
             inputs: tuple[str, ...] = (), outputs: tuple[str, ...] = ()) -> FRF:
    """Exact-bin FRF of a periodic (multisine) experiment: Y / U at the excited bins, averaged over periods.

    ``u`` (N, 1) and ``y`` (N, n_out) hold whole periods after ``skip_periods`` transient
    periods.  The variance of H per bin follows from the spread over periods (sample variance
    of the mean); the coherence is 1 - var(Y) / |mean Y|^2 per period, clipped to [0, 1].

    Parameters
    ----------
    u : ndarray, shape (N,) or (N, 1)
        The excited input [V or A].
    y : ndarray, shape (N,) or (N, n_out)
        Outputs [their units, e.g. m or m/s^2].
    period : int
        Samples per period of the excitation.
    bins : sequence of int
        Excited FFT bins of one period (:attr:`Multisine.bins <identification.excitation.Multisine.bins>`).
    fs_hz : float
        Sample rate [Hz].
    skip_periods : int, optional
        Leading periods left out (transient).
    inputs, outputs : tuple of str, optional
        Names stored in the result.

    Returns
    -------
    FRF
        At ``f_hz = bins * fs_hz / period`` [Hz]: ``H``, ``coherence`` and ``variance``, each
        (len(bins), n_out, 1).

    Raises
    ------
    IdentificationError
        On mismatched lengths, more than one input column, or fewer than 2 whole periods after the
        skipped ones.
    """
    u, y = _check(u, y, "periodic experiment")
    if u.shape[1] != 1:
        raise IdentificationError("periodic estimate: one excited input per experiment (pass its column)")
    n_per = u.shape[0] // period - skip_periods
    if n_per < 2:
        raise IdentificationError(f"periodic estimate needs at least 2 periods after {skip_periods} skipped, "
                                  f"got {u.shape[0] / period:.1f} periods of {period} samples")
    seg = slice(skip_periods * period, (skip_periods + n_per) * period)
    U = np.fft.rfft(u[seg, 0].reshape(n_per, period), axis=1)[:, bins]
    Y = np.fft.rfft(y[seg].T.reshape(y.shape[1], n_per, period), axis=2)[:, :, bins]
    hp = Y / U[None, :, :]  # (n_out, periods, bins)
    Hm = hp.mean(axis=1)
    var = hp.var(axis=1, ddof=1) / n_per
    ym = Y.mean(axis=1)
    yv = Y.var(axis=1, ddof=1)
    coh = np.clip(1.0 - yv / np.maximum(np.abs(ym) ** 2, 1e-300), 0.0, 1.0)
    f = np.asarray(bins) * fs_hz / period
    return FRF(f_hz=f, H=Hm.T[:, :, None], coherence=coh.T[:, :, None], variance=var.T[:, :, None],
               inputs=inputs, outputs=outputs)
