"""Motion-stage references: third-order set-points with r, r', r'', r''' analytic at every sample.

:class:`JerkSquareWave` is the thesis's reference (section 4.1, figure 4.2): the
jerk is a square wave, so acceleration is a triangle, velocity piecewise
quadratic and position piecewise cubic, all periodic with only odd harmonics
of the fundamental (6.25 Hz by default).  :class:`PointToPoint` is a
jerk-limited third-order move between two positions.

Both give ``evaluate(t)`` for arrays of times and a per-sample ``step()`` at
``fs_hz``; the two use the same formulas and agree to the bit.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from numpy.typing import NDArray

from avis_mb.model.errors import AvisError
from avis_mb.model.jit import kernel
from avis_mb.model.parameters import nominal_fs_hz

__all__ = ["JerkSquareWave", "jerk_square_wave_at", "PointToPoint", "Sinusoid", "ReferenceError", "check_stage_reference"]

Array = NDArray[np.float64]


class ReferenceError(AvisError, ValueError):
    """A reference the stage cannot follow (stroke, current); the message names the limit."""


class _Sampled:
    """Per-sample stepping over ``evaluate`` at t = k / fs."""

    fs_hz: float
    _k: int
    _buf: Array

    def at(self, t: float) -> tuple[float, float, float, float]:  # pragma: no cover - abstract
        raise NotImplementedError

    def evaluate(self, t: Array | float) -> Array:
        """[r, r', r'', r'''] at times ``t`` [s], shape (4, len(t)): the per-sample kernel at each time."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((4, t.size))
        for i, ti in enumerate(t.tolist()):
            out[:, i] = self.at(ti)
        return out

    def step(self) -> Array:
        """[r, r', r'', r'''] at the next sample (t = k / fs) [m, m/s, m/s^2, m/s^3], in a reused buffer."""
        out = self._buf
        out[:] = self.at(self._k / self.fs_hz)
        self._k += 1
        return out

    def samples(self, n: int) -> Array:
        """The next ``n`` samples at once, shape (4, n); advances like ``n`` calls of :meth:`step`."""
        t = np.arange(self._k, self._k + n) / self.fs_hz
        self._k += n
        return self.evaluate(t)

    def reset(self) -> None:
        """Back to sample 0."""
        self._k = 0

    @property
    def sample(self) -> int:
        """The sample :meth:`step` gives next."""
        return self._k

    @property
    def last(self) -> Array:
        """The buffer :meth:`step` fills: the reference and its first three derivatives of the last sample."""
        return self._buf

    def advance(self, n: int) -> None:
        """Count ``n`` samples that a compiled loop stepped itself (into :attr:`last`).

        Parameters
        ----------
        n : int
            Samples.
        """
        self._k += int(n)


class JerkSquareWave(_Sampled):
    """Periodic third-order profile with a square-wave jerk (thesis figure 4.2).

    Parameters
    ----------
    stroke : float
        Peak-to-peak position amplitude [m]; r moves between +-stroke/2.
    frequency_hz : float
        Fundamental [Hz] (thesis: 6.25 Hz).
    fs_hz : float, optional
        Sample rate of :meth:`step` [Hz] (default the nominal parameter set's ``io.fs_hz``,
        :func:`avis_mb.model.parameters.nominal_fs_hz`).
    t_start : float
        Before this time the stage rests at +stroke/2 (or at 0 with a ramp) [s].
    ramp_s : float
        If > 0, the amplitude fades in over this time with the septic
        smoothstep w(s) = 35 s^4 - 84 s^5 + 70 s^6 - 20 s^7, so the profile
        starts from rest at r = 0 with zero derivatives up to the jerk; all
        derivatives stay analytic (r = w p, r' = w' p + w p', and so on).

    Notes
    -----
    With jerk +-J over half periods and T = 1/f, the zero-mean antiderivatives are
    r(t) = r_max - J T t^2 / 8 + J t^3 / 6 on [0, T/2) and r(t + T/2) = -r(t),
    with r_max = J T^3 / 192 (so J = 192 f^3 r_max).  The series
    r(t) = (4 J / (pi w^3)) sum_k odd cos(k w t) / k^4 has only odd harmonics.
    """

    def __init__(self, stroke: float, frequency_hz: float = 6.25, fs_hz: float | None = None, t_start: float = 0.0,
                 ramp_s: float = 0.0) -> None:
        fs_hz = nominal_fs_hz() if fs_hz is None else fs_hz
        if not stroke > 0 or not math.isfinite(stroke):
            raise ReferenceError(f"reference stroke must be a positive number [m], got {stroke}")
        if not frequency_hz > 0 or not math.isfinite(frequency_hz):
            raise ReferenceError(f"reference frequency must be positive [Hz], got {frequency_hz}")
        if not ramp_s >= 0:
            raise ReferenceError(f"reference ramp must be >= 0 s, got {ramp_s}")
        self.stroke, self.frequency_hz, self.fs_hz, self.t_start = stroke, frequency_hz, fs_hz, t_start
        self.ramp_s = ramp_s
        self.period = 1.0 / frequency_hz
        self.r_max = stroke / 2
        self.jerk = 192.0 * frequency_hz**3 * self.r_max
        self._k = 0
        self._buf = np.zeros(4)

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(r, r', r'', r''') at one time ``t`` [s]: the per-sample kernel (pure Python floats).

        Before ``t_start`` the stage rests at +stroke/2 (at 0 with a ramp); during the ramp the
        profile is multiplied by the smoothstep w(t / ramp_s) with its derivatives by Leibniz's rule.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        tuple of float
            (r, r', r'', r''') [m, m/s, m/s^2, m/s^3].
        """
        return jerk_square_wave_at(t, self.t_start, self.period, self.jerk, self.r_max, self.ramp_s)

    def evaluate(self, t: Array | float) -> Array:
        """The reference and its first three derivatives at times ``t``, in one compiled call.

        Parameters
        ----------
        t : ndarray or float
            Times [s].

        Returns
        -------
        ndarray, shape (4, len(t))
            The position and its first three derivatives [m, m/s, m/s^2, m/s^3] per time, the same
            bits as :meth:`at`.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((4, t.size))
        _jerk_square_wave_many(t, self.t_start, self.period, self.jerk, self.r_max, self.ramp_s, out)
        return out

    @property
    def kernel_params(self) -> Array:
        """[t_start, period, jerk, r_max, ramp_s] of :func:`jerk_square_wave_at` [s, s, m/s^3, m, s]."""
        return np.array([self.t_start, self.period, self.jerk, self.r_max, self.ramp_s])


@kernel
def _jerk_square_wave_many(t, t_start, period, jerk, r_max, ramp_s, out):  # pragma: no cover - compiled
    """:func:`jerk_square_wave_at` at every time of ``t`` into the columns of ``out`` (4, len(t))."""
    for i in range(t.shape[0]):
        out[0, i], out[1, i], out[2, i], out[3, i] = jerk_square_wave_at(t[i], t_start, period, jerk, r_max, ramp_s)


@kernel
def jerk_square_wave_at(t, t_start, period, jerk, r_max, ramp_s):  # pragma: no cover - compiled
    """(r, r', r'', r''') of :class:`JerkSquareWave` at time ``t`` [s]: its per-sample kernel.

    One compiled function for :meth:`JerkSquareWave.at` and the compiled closed loop
    (:mod:`avis_mb.app.block_loop`), so that both give the same bits.

    Parameters
    ----------
    t, t_start, period : float
        Time, start of the profile and its period [s].
    jerk, r_max : float
        Jerk amplitude [m/s^3] and half the stroke [m].
    ramp_s : float
        Fade-in time [s]; 0: none.

    Returns
    -------
    tuple of float
        (r, r', r'', r''') [m, m/s, m/s^2, m/s^3].
    """
    t = t - t_start
    if t < 0.0:
        return (0.0 if ramp_s > 0 else r_max), 0.0, 0.0, 0.0
    T, J = period, jerk
    tau = t % T
    sign = 1.0
    if tau >= 0.5 * T:
        tau -= 0.5 * T
        sign = -1.0
    tau2 = tau * tau
    r = sign * (r_max - J * T * tau2 / 8.0 + J * tau2 * tau / 6.0)
    v = sign * (-J * T * tau / 4.0 + J * tau2 / 2.0)
    a = sign * (-J * T / 4.0 + J * tau)
    j = sign * J
    Tr = ramp_s
    if Tr <= 0.0 or t >= Tr:
        return r, v, a, j
    s_ = t / Tr
    s2 = s_ * s_
    s3 = s2 * s_
    s4 = s3 * s_
    w = s4 * (35.0 + s_ * (-84.0 + s_ * (70.0 - 20.0 * s_)))
    w1 = s3 * (140.0 + s_ * (-420.0 + s_ * (420.0 - 140.0 * s_))) / Tr
    w2 = s2 * (420.0 + s_ * (-1680.0 + s_ * (2100.0 - 840.0 * s_))) / (Tr * Tr)
    w3 = s_ * (840.0 + s_ * (-5040.0 + s_ * (8400.0 - 4200.0 * s_))) / (Tr * Tr * Tr)
    return (w * r, w1 * r + w * v, w2 * r + 2.0 * w1 * v + w * a,
            w3 * r + 3.0 * w2 * v + 3.0 * w1 * a + w * j)


class PointToPoint(_Sampled):
    """Jerk-limited third-order move from ``start`` to ``end``, at rest at both ends.

    Seven phases (jerk +j, 0, -j, cruise, -j, 0, +j) with the segment times
    chosen as in Lambrechts et al. (2005): the jerk time is limited by the
    acceleration, velocity and distance, then the constant-acceleration time,
    then the cruise time.

    Parameters
    ----------
    start, end : float
        Positions [m].
    v_max, a_max, j_max : float
        Limits [m/s, m/s^2, m/s^3].
    fs_hz : float, optional
        Sample rate of :meth:`step` [Hz] (default the nominal parameter set's ``io.fs_hz``,
        :func:`avis_mb.model.parameters.nominal_fs_hz`).
    t_start : float
        Start of the move [s].
    """

    def __init__(self, start: float, end: float, v_max: float, a_max: float, j_max: float,
                 fs_hz: float | None = None, t_start: float = 0.0) -> None:
        fs_hz = nominal_fs_hz() if fs_hz is None else fs_hz
        for name, val in (("v_max", v_max), ("a_max", a_max), ("j_max", j_max)):
            if not val > 0 or not math.isfinite(val):
                raise ReferenceError(f"point-to-point {name} must be positive, got {val}")
        self.start, self.end, self.fs_hz, self.t_start = start, end, fs_hz, t_start
        h = abs(end - start)
        self._dir = 1.0 if end >= start else -1.0
        j = j_max
        if h == 0.0:
            tj = ta = tv = 0.0
        else:
            tj = min(a_max / j, (h / (2 * j)) ** (1 / 3), math.sqrt(v_max / j))
            ta_v = v_max / (j * tj) - tj
            ta_h = (-3 * tj + math.sqrt(tj**2 + 4 * h / (j * tj))) / 2
            ta = max(0.0, min(ta_v, ta_h))
            v_peak = j * tj * (tj + ta)
            tv = max(0.0, h / v_peak - (2 * tj + ta))
        self.tj, self.ta, self.tv = tj, ta, tv
        durations = np.array([tj, ta, tj, tv, tj, ta, tj])
        jerks = np.array([j, 0.0, -j, 0.0, -j, 0.0, j]) * self._dir
        self._t0 = np.concatenate([[0.0], np.cumsum(durations)])
        self.duration = float(self._t0[-1])
        # state (r, v, a) at each segment start, integrated exactly
        states = np.zeros((8, 3))
        states[0] = (start, 0.0, 0.0)
        for s in range(7):
            r0, v0, a0 = states[s]
            dt, js = durations[s], jerks[s]
            states[s + 1] = (r0 + v0 * dt + a0 * dt**2 / 2 + js * dt**3 / 6, v0 + a0 * dt + js * dt**2 / 2, a0 + js * dt)
        self._t0_list = self._t0.tolist()
        self._states_list = [tuple(row) for row in states.tolist()]
        self._jerks_list = jerks.tolist()
        self._k = 0
        self._buf = np.zeros(4)

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(r, r', r'', r''') at one time ``t`` [s].

        At rest at ``start`` before ``t_start`` and at ``end`` after the move; in between the
        exact cubic of the current jerk segment.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        tuple of float
            (r, r', r'', r''') [m, m/s, m/s^2, m/s^3].
        """
        t = t - self.t_start
        if t < 0.0:
            return self.start, 0.0, 0.0, 0.0
        if t >= self.duration:
            return self.end, 0.0, 0.0, 0.0
        seg = min(max(bisect.bisect_right(self._t0_list, t) - 1, 0), 6)
        tau = t - self._t0_list[seg]
        r0, v0, a0 = self._states_list[seg]
        js = self._jerks_list[seg]
        return (r0 + v0 * tau + a0 * tau * tau / 2.0 + js * tau * tau * tau / 6.0,
                v0 + a0 * tau + js * tau * tau / 2.0, a0 + js * tau, js)


class Sinusoid(_Sampled):
    """r = A sin(2 pi f t) with its derivatives, for loop measurements.

    Parameters
    ----------
    amplitude : float
        [m].
    frequency_hz : float
        [Hz].
    fs_hz : float, optional
        Sample rate of :meth:`step` [Hz] (default the nominal parameter set's ``io.fs_hz``,
        :func:`avis_mb.model.parameters.nominal_fs_hz`).
    """

    def __init__(self, amplitude: float, frequency_hz: float, fs_hz: float | None = None) -> None:
        fs_hz = nominal_fs_hz() if fs_hz is None else fs_hz
        self.amplitude, self.frequency_hz, self.fs_hz = amplitude, frequency_hz, fs_hz
        self.t_start = 0.0
        self._w = 2 * math.pi * frequency_hz
        self._k = 0
        self._buf = np.zeros(4)

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(r, r', r'', r''') at one time ``t`` [s].

        A sin(w t), A w cos(w t), -A w^2 sin(w t), -A w^3 cos(w t) with w = 2 pi f.

        Parameters
        ----------
        t : float
            Time [s].

        Returns
        -------
        tuple of float
            (r, r', r'', r''') [m, m/s, m/s^2, m/s^3].
        """
        a, w = self.amplitude, self._w
        s, c = math.sin(w * t), math.cos(w * t)
        return a * s, a * w * c, -a * w * w * s, -a * w * w * w * c


def check_stage_reference(reference: JerkSquareWave | PointToPoint, params, duration: float | None = None) -> float:
    """Refuse a reference the stage cannot follow; return the peak current it needs [A].

    Checks the position against the stage joint limit (``stage.stroke``) and the
    current of the inversion feedforward (3.21), (m r'' + d r' + k r) / k_f,
    against ``stage.current_limit``, sampled at the reference's rate over one
    period (or the whole move).

    Parameters
    ----------
    reference : JerkSquareWave or PointToPoint
        The reference; its ``fs_hz`` and ``t_start`` set the sampling.
    params : AvisParameters
        Parameter set whose ``stage`` gives the stroke [m], mass [kg], damping [N s/m],
        stiffness [N/m], force constant [N/A] and current limit [A].
    duration : float, optional
        Time span to check from ``t_start`` [s]; default one period (:class:`JerkSquareWave`)
        or the whole move (``reference.duration``); required for other references (e.g.
        :class:`Sinusoid`).

    Returns
    -------
    float
        Peak feedforward current |I_FF,m| over the span [A].

    Raises
    ------
    ReferenceError
        Naming the limit and the value that exceeds it.
    """
    if duration is None:
        duration = reference.period if isinstance(reference, JerkSquareWave) else reference.duration
    t = reference.t_start + np.arange(int(np.ceil(duration * reference.fs_hz)) + 1) / reference.fs_hz
    r, rd, rdd, _ = reference.evaluate(t)
    st = params.stage
    peak = float(np.max(np.abs(r)))
    if peak > st.stroke:
        raise ReferenceError(f"reference reaches |r| = {peak:.6g} m, beyond the stage joint limit "
                             f"'stage.stroke' = {st.stroke} m")
    current = (st.body.mass * rdd + st.damping * rd + st.stiffness * r) / st.force_constant
    i_peak = float(np.max(np.abs(current)))
    if i_peak > st.current_limit:
        raise ReferenceError(f"reference needs {i_peak:.4g} A peak stage current, above 'stage.current_limit' = "
                             f"{st.current_limit} A: the stage cannot follow it (lower the stroke or frequency)")
    return i_peak
