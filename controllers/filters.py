"""Discrete-time filter blocks at the controller rate, per-sample and whole-array.

Continuous designs are discretised once (bilinear by default) into a state
space; :meth:`ChannelFilter.step` advances one sample, :meth:`ChannelFilter.run`
runs a whole array through the same recursion, so the two agree to the bit.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla
import scipy.signal as sig
from numpy.typing import NDArray

from avis_mb.model.errors import ConfigError

from avis_mb.model.parameters import nominal_fs_hz

from ._kernels import filter_bank_step, state_space_step
from .tuning import FEEDFORWARD

__all__ = ["ChannelFilter", "FilterBank", "tf_filter", "weak_integrator_tf", "weak_integrator"]

Array = NDArray[np.float64]


class ChannelFilter:
    """A single-input, multi-output discrete state space run on ``channels`` channels.

    ``x[k+1] = A x[k] + B u[k]``, ``y[k] = C x[k] + D u[k]``, the same SISO/SIMO
    system on every channel (states stored as an (n, channels) array).

    Parameters
    ----------
    A, B, C, D : array_like
        Discrete state space, shapes (n, n), (n,), (p, n), (p,).
    channels : int
        Number of parallel channels.
    dt : float
        Sample time [s] (kept for reference).
    """

    def __init__(self, A: Array, B: Array, C: Array, D: Array, channels: int, dt: float) -> None:
        self.A = np.ascontiguousarray(A, dtype=float)
        self.B = np.ascontiguousarray(np.reshape(B, (-1, 1)), dtype=float)
        self.C = np.ascontiguousarray(np.atleast_2d(C), dtype=float)
        self.D = np.ascontiguousarray(np.reshape(D, (-1, 1)), dtype=float)
        self.channels, self.dt = channels, dt
        n, p = self.A.shape[0], self.C.shape[0]
        self.x = np.zeros((n, channels))
        self._y = np.zeros((p, channels))
        self._ax = np.zeros((n, channels))
        self._u = np.zeros(channels)
        self._b, self._d = np.ascontiguousarray(self.B[:, 0]), np.ascontiguousarray(self.D[:, 0])
        self.bad_samples = 0
        """Samples with a non-finite input, which were replaced by the last finite input."""

    def reset(self) -> None:
        """Zero the state."""
        self.x[:] = 0.0

    def step(self, u: Array) -> Array:
        """Advance one sample.

        Parameters
        ----------
        u : ndarray, shape (channels,)
            Input of every channel this sample, in the filter's input units.

        Returns
        -------
        ndarray, shape (p, channels)
            Outputs at this sample (a view that the next call overwrites).

        Notes
        -----
        A sample with a NaN or Inf entry is replaced by the last finite input
        (sample-and-hold) and counted in ``bad_samples``, so the state never
        becomes non-finite.
        """
        if math.isfinite(u.sum()):
            self._u[:] = u
        else:
            self.bad_samples += 1
        state_space_step(self.A, self._b, self.C, self._d, self.x, self._u, self._y, self._ax)
        return self._y

    def run(self, u: Array) -> Array:
        """Run an array of samples from the current state (which it advances).

        Parameters
        ----------
        u : ndarray, shape (N, channels)
            N samples of the channels' inputs.

        Returns
        -------
        ndarray, shape (N, p, channels)
            Identical to ``N`` calls of :meth:`step`.
        """
        u = np.asarray(u, dtype=float)
        out = np.empty((u.shape[0],) + self._y.shape)
        for k in range(u.shape[0]):
            out[k] = self.step(u[k])
        return out


class FilterBank:
    """Several :class:`ChannelFilter` blocks stepped in one compiled call on a shared input vector.

    The blocks' matrices are packed once; their states become views into the
    bank's state vector, so a block's ``x`` and the bank's stay one and the
    same.  Block b reads its ``channels`` inputs from ``u[offset:offset +
    channels]`` and writes its (p, channels) outputs, row-major, one block
    after the other into ``y``.

    Parameters
    ----------
    blocks : list of (ChannelFilter, int)
        The blocks and the offset of their input in ``u``.
    n_inputs : int
        Length of ``u``.
    """

    def __init__(self, blocks: list[tuple[ChannelFilter, int]], n_inputs: int) -> None:
        params, table, ox, iy = [], [], 0, 0
        op = 0
        for f, iu in blocks:
            n, q, c = f.A.shape[0], f.C.shape[0], f.channels
            if iu < 0 or iu + c > n_inputs:
                raise ValueError(f"filter bank: a block's inputs {iu}..{iu + c - 1} lie outside u (length {n_inputs})")
            parts = [f.A.ravel(), f.B.ravel(), f.C.ravel(), f.D.ravel()]
            offs = []
            for part in parts:
                offs.append(op)
                params.append(part)
                op += part.size
            table.append([n, q, c, *offs, ox, iu, iy])
            ox += n * c
            iy += q * c
        self.P = np.concatenate(params) if params else np.zeros(0)
        self.T = np.array(table, dtype=np.int64).reshape(-1, 10)
        self.X = np.zeros(ox)
        for (f, _), row in zip(blocks, self.T):
            n, c, o = int(row[0]), int(row[2]), int(row[7])
            self.X[o:o + n * c] = f.x.ravel()
            f.x = self.X[o:o + n * c].reshape(n, c)  # the block's state is now a view into the bank's
        self.wk = np.zeros(max([int(r[0]) * int(r[2]) for r in self.T], default=1))  # states x channels
        self.u = np.zeros(n_inputs)
        self.y = np.zeros(iy)
        self.blocks = [f for f, _ in blocks]

    def step(self, u: Array) -> Array:
        """Advance every block one sample on ``u``; returns the outputs ``y`` (a buffer reused every call).

        Unlike :meth:`ChannelFilter.step`, the input is not checked for finiteness.

        Parameters
        ----------
        u : ndarray, shape (n_inputs,)
            The shared input vector (each block reads its own slice), in the blocks' input units.

        Returns
        -------
        ndarray, shape (sum of p * channels over the blocks,)
            The outputs of every block, row-major, one block after the other (:attr:`y`).
        """
        self.u[:] = u
        filter_bank_step(self.P, self.T, self.X, self.wk, self.u, self.y)
        return self.y


def tf_filter(num: Array, den: Array, fs_hz: float, channels: int = 1, method: str = "bilinear") -> ChannelFilter:
    """A continuous transfer function (numerator rows share ``den``) discretised into a :class:`ChannelFilter`.

    Several numerator rows give a SIMO block (one output per row); leading zeros of the
    lower-order rows are intended, so scipy's warning about them is silenced.  The companion
    form is balanced (a diagonal similarity) before the discretisation.

    Parameters
    ----------
    num : array_like, shape (m + 1,) or (p, m + 1)
        Numerator coefficients in s, highest power first; each row is one output.
    den : array_like, shape (m + 1,)
        Denominator coefficients in s, highest power first (proper: no row of ``num`` longer).
    fs_hz : float
        Sample rate [Hz]; the sample time is 1 / fs_hz [s].
    channels : int
        Parallel channels the same filter runs on.
    method : str
        ``scipy.signal.cont2discrete`` method ("bilinear", "zoh", ...).

    Returns
    -------
    ChannelFilter
        The discretised filter, state zero.
    """
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sig.BadCoefficients)
        a, b, c, d = sig.tf2ss(num, den)
    # balance the companion form first (a diagonal similarity): with poles decades apart its
    # entries span many orders of magnitude and the discretisation would be ill-conditioned
    a, t = sla.matrix_balance(a, permute=False)
    scale = np.diag(t)
    b, c = b / scale[:, None], c * scale[None, :]
    ad, bd, cd, dd, _ = sig.cont2discrete((a, b, c, d), 1.0 / fs_hz, method=method)
    return ChannelFilter(ad, bd.ravel(), cd, np.ravel(dd), channels=channels, dt=1.0 / fs_hz)


def weak_integrator_tf(order: int, cutoff_rad_s: float) -> tuple[Array, Array]:
    """H_{a,n}(s) = (1 - L_{a,n}(s)) / s with L_{a,n} = (alpha / (alpha + s))^n, (3.15)-(3.16).

    Returns numerator and denominator polynomials (highest power first):
    ``H = ((s + alpha)^n - alpha^n) / (s (s + alpha)^n)``, the factor s cancelled.
    H approximates 1/s above alpha and has finite DC gain n/alpha.

    Parameters
    ----------
    order : int
        n of (3.16), >= 1.
    cutoff_rad_s : float
        alpha, the cut-off of the low-pass L_{a,n} [rad/s], > 0.

    Returns
    -------
    num : ndarray, shape (order,)
        Numerator ((s + alpha)^n - alpha^n) / s of H in s, highest power first.
    den : ndarray, shape (order + 1,)
        Denominator (s + alpha)^n in s, highest power first; H = num / den.

    Raises
    ------
    ConfigError
        If ``order < 1`` or ``cutoff_rad_s`` is not positive.
    """
    if order < 1:
        raise ConfigError(f"weak integrator order must be >= 1, got {order}")
    if not cutoff_rad_s > 0:
        raise ConfigError(f"weak integrator cut-off must be > 0 rad/s, got {cutoff_rad_s}")
    den = np.poly(-cutoff_rad_s * np.ones(order))  # (s + alpha)^n
    num = den.copy()
    num[-1] -= cutoff_rad_s**order
    num = num[:-1]  # divide by s (constant term is now zero)
    return num, den


def weak_integrator(order: int = FEEDFORWARD.weak_integrator_order, cutoff_hz: float = FEEDFORWARD.weak_integrator_hz,
                    fs_hz: float | None = None, channels: int = 6,
                    method: str = "bilinear") -> ChannelFilter:
    """Velocity and position estimates from accelerations: outputs [H a, H^2 a] per channel.

    Two weak integrators H_{a,n} (3.15) in cascade, discretised once.

    Parameters
    ----------
    order : int
        n of (3.16) (default :data:`controllers.tuning.FEEDFORWARD`: 3, thesis).
    cutoff_hz : float
        alpha / (2 pi) [Hz] (default 1 Hz, thesis, for the feedforward; skyhook uses 1 rad/s).
    fs_hz : float, optional
        Sample rate [Hz] (default the nominal parameter set's ``io.fs_hz``).
    channels : int
        Parallel channels (6 floor or base axes).
    method : str
        ``scipy.signal.cont2discrete`` method ("bilinear", "zoh", ...).

    Returns
    -------
    ChannelFilter
        ``step(a)`` returns a (2, channels) array: row 0 velocity [m/s, rad/s],
        row 1 position [m, rad].
    """
    fs_hz = nominal_fs_hz() if fs_hz is None else fs_hz
    num, den = weak_integrator_tf(order, 2 * np.pi * cutoff_hz)
    a1, b1, c1, d1 = sig.tf2ss(num, den)
    n = a1.shape[0]
    # cascade: u -> H -> y1 -> H -> y2
    A = np.block([[a1, np.zeros((n, n))], [b1 @ c1, a1]])
    B = np.vstack([b1, b1 @ d1])
    C = np.block([[c1, np.zeros((1, n))], [d1 @ c1, c1]])
    D = np.vstack([d1, d1 @ d1])
    ad, bd, cd, dd, _ = sig.cont2discrete((A, B, C, D), 1.0 / fs_hz, method=method)
    return ChannelFilter(ad, bd.ravel(), cd, dd.ravel(), channels, 1.0 / fs_hz)
