"""The linearised plant and the I/O delays as python-control systems with named signals.

:func:`plant_lti` is :meth:`avis_mb.AvisModel.linearize` at rest (the 8 coupled dynamic
coordinates of (3.5)) with the six base VCMs' electrical dynamics F = k_f (L s + R)^-1 V and the
stage's current-driven VCM F = k_f,m i, as one continuous ``control.StateSpace``:

========================  ==========  =========================================================
signal                    unit        what
========================  ==========  =========================================================
input ``u_v[<axis>]``     V           base VCM voltage of that axis (x, y, z, theta_x, theta_y,
                                      theta_z: :data:`avis_mb.model.coordinates.AXES`)
input ``i_m``             A           stage current
input ``a_f[<axis>]``     m/s^2,      floor acceleration (``floor="acceleration"``); with
                          rad/s^2     ``floor="state"`` the 12 inputs ``q_f[<axis>]``,
                                      ``v_f[<axis>]`` of the linearisation's E instead
output ``a_i[<axis>]``    m/s^2,      base acceleration (the instantaneous one)
                          rad/s^2
output ``x_m``            m           stage encoder, dx_m
========================  ==========  =========================================================

The floor is prescribed (rheonomic): ``E`` of the linearisation takes the floor *pose and
velocity*, columns ``[q_f (6), qd_f (6)]``.  For floor accelerations the plant carries the floor
as twelve states, ``dq_f/dt = v_f``, ``dv_f/dt = a_f`` (the factors 1/s^2 and 1/s on a_f that
:func:`controllers.loop_analysis.base_responses` applies on its frequency grid): twelve poles at
s = 0 that no controller moves, the floor's own motion.

:func:`sampled_plant_lti` is its exact discretisation at the controller's rate as the sampled
loop sees it: the commands held over a sample (the DAC's zero-order hold), the base accelerometers
reporting the mean acceleration over the sample just ended, the encoder a point sample
(:mod:`avis_mb.model.delays`).  :func:`transport_lti` and :func:`boxcar_lti` are the delays of
a path, exact (z^-n) or as Pade approximants; :func:`stage_plant_lti` is the thesis's P_nom
(3.20).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from math import factorial

import control as ct
import numpy as np
import scipy.linalg as sla
import scipy.signal as sig
from numpy.typing import NDArray

from .coordinates import AXES, DYNAMIC, Q_NAMES
from .multibody import AvisModel
from .parameters import AvisParameters

__all__ = ["FLOOR_FORMS", "axis_signals", "ss_from_tf", "frequency_response", "response_function", "plant_lti",
           "sampled_plant_lti", "stage_plant_lti", "transport_lti", "boxcar_lti", "pade_coefficients"]

Array = NDArray[np.float64]

FLOOR_FORMS = ("acceleration", "state", "none")
"""The floor inputs :func:`plant_lti` offers: a_f (6, with the floor as 12 states), E's [q_f, v_f] (12), none."""


def axis_signals(prefix: str, axes: Sequence[str] = AXES) -> list[str]:
    """Signal names ``prefix[axis]`` for each axis, e.g. ``['a_i[x]', ..., 'a_i[theta_z]']``.

    Parameters
    ----------
    prefix : str
        The signal's name.
    axes : sequence of str
        Axis names (default all six, :data:`avis_mb.model.coordinates.AXES`).

    Returns
    -------
    list of str
    """
    return [f"{prefix}[{a}]" for a in axes]


def ss_from_tf(num: Array, den: Array, inputs: str | list[str] = "u", outputs: str | list[str] = "y",
               name: str | None = None) -> ct.StateSpace:
    """A continuous SISO/SIMO transfer function as a balanced state space with named signals.

    The controllable companion form of ``scipy.signal.tf2ss`` balanced by a diagonal similarity,
    the realisation :func:`controllers.filters.tf_filter` discretises.

    Parameters
    ----------
    num : array_like, shape (m + 1,) or (p, m + 1)
        Numerator(s) in s, highest power first (one row per output).
    den : array_like, shape (m + 1,)
        Denominator in s, highest power first.
    inputs, outputs : str or list of str
        Signal names (one input; as many outputs as numerator rows).
    name : str, optional
        The system's name.

    Returns
    -------
    control.StateSpace
        Continuous (dt = 0).
    """
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sig.BadCoefficients)
        a, b, c, d = sig.tf2ss(num, den)
    if a.shape[0]:
        a, t = sla.matrix_balance(a, permute=False)
        scale = np.diag(t)
        b, c = b / scale[:, None], c * scale[None, :]
    return ct.ss(a, b, c, d, inputs=inputs, outputs=outputs, name=name)


def response_function(sys: ct.StateSpace, chunk: int = 256) -> Callable[[Array], NDArray[np.complex128]]:
    """A function f_hz -> G on that grid (as :func:`frequency_response`), the reduction done once.

    Parameters
    ----------
    sys : control.StateSpace
        The system.
    chunk : int
        Frequencies per batch (memory chunk * n^2 complex numbers).

    Returns
    -------
    callable
        ``g(f_hz)`` -> ndarray, shape (F, outputs, inputs).
    """
    A, B, C, D = (np.asarray(x, dtype=float) for x in (sys.A, sys.B, sys.C, sys.D))
    dt = sys.dt if sys.isdtime(strict=True) else None
    n, m = A.shape[0], B.shape[1]
    if n:
        A, t = sla.matrix_balance(A, permute=False)  # a diagonal similarity first: the states' scales differ widely
        scale = np.diag(t)
        H, Q = sla.hessenberg(A, calc_q=True)
        bh, ch = Q.T @ (B / scale[:, None]), (C * scale[None, :]) @ Q
    eye = np.eye(n)

    def g(f_hz: Array) -> NDArray[np.complex128]:
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        w = 2j * np.pi * f
        pts = np.exp(w * dt) if dt is not None else w
        out = np.empty((len(f), C.shape[0], m), dtype=complex)
        if n == 0:
            out[:] = D
            return out
        for lo in range(0, len(f), chunk):
            p = pts[lo:lo + chunk]
            M = p[:, None, None] * eye - H
            R = np.broadcast_to(bh.astype(complex), (len(p), n, m)).copy()
            with np.errstate(divide="ignore", invalid="ignore"):
                for k in range(n - 1):  # eliminate the subdiagonal entry (k+1, k), pivoting between rows k, k+1
                    swap = np.abs(M[:, k + 1, k]) > np.abs(M[:, k, k])
                    if swap.any():
                        rows = [k + 1, k]
                        M[np.ix_(swap, [k, k + 1], np.arange(k, n))] = M[np.ix_(swap, rows, np.arange(k, n))]
                        R[np.ix_(swap, [k, k + 1], np.arange(m))] = R[np.ix_(swap, rows, np.arange(m))]
                    lk = M[:, k + 1, k] / M[:, k, k]
                    M[:, k + 1, k:] -= lk[:, None] * M[:, k, k:]
                    R[:, k + 1] -= lk[:, None] * R[:, k]
                X = np.zeros_like(R)
                for i in range(n - 1, -1, -1):
                    acc = R[:, i] - np.einsum("fj,fjm->fm", M[:, i, i + 1:], X[:, i + 1:])
                    X[:, i] = acc / M[:, i, i][:, None]
            out[lo:lo + chunk] = np.einsum("pn,fnm->fpm", ch, X) + D[None]
        return out

    return g


def frequency_response(sys: ct.StateSpace, f_hz: Array, chunk: int = 256) -> NDArray[np.complex128]:
    """G = C (pI - A)^-1 B + D at p = j 2 pi f (continuous) or p = exp(j 2 pi f dt) (discrete), on a grid.

    A is balanced (a diagonal similarity) and brought to upper Hessenberg form A = Q H Q^T once;
    each frequency is then Gaussian elimination with partial pivoting on the Hessenberg matrix
    pI - H (the method of SLICOT's TB05AD, backward stable), done for ``chunk`` frequencies at a
    time with array operations rather than a LAPACK call per point: fast for systems of a hundred
    states on thousands of frequencies, for a scan.  The orthogonal reduction mixes the states, so
    it is less accurate than a solve per frequency (``sys(s)`` of python-control), which keeps their
    structure: on :func:`plant_lti` 3e-13 against 1e-15 at 0.05 Hz (relative to each column's
    largest entry); on the closed base loop with Pade delays (115 states) 1e-7 at 0.5 Hz and 4e-9 at
    5 Hz against 3e-12; on a skyhook loop gain of the exact loop (:func:`avis_mb.app.loops.base_loop_gain`)
    up to 2e-8 against 1e-15.  :func:`controllers.loop_analysis.base_responses` solves per frequency;
    :func:`avis_mb.app.loops.loop_margins` scans with this and refines with a solve per point.

    Parameters
    ----------
    sys : control.StateSpace
        The system (any number of inputs and outputs).
    f_hz : array_like, shape (F,)
        Frequencies [Hz].
    chunk : int
        Frequencies per batch.

    Returns
    -------
    ndarray, shape (F, outputs, inputs)
        The response, complex (inf or nan where p is a pole).
    """
    return response_function(sys, chunk)(f_hz)


def _linearization(model: AvisModel):
    q0 = np.zeros(14)
    return model.linearize(q0, q0, model.bias_forces(q0, q0)[DYNAMIC])


def _plant_matrices(model: AvisModel, floor: str) -> tuple[Array, Array, list[str], list[str]]:
    """A, B and the state and input names of :func:`plant_lti`."""
    if floor not in FLOOR_FORMS:
        raise ValueError(f"floor must be one of {FLOOR_FORMS}, got {floor!r}")
    p = model.params
    lin = _linearization(model)
    kf, R, L = p.vcm.force_constant, p.vcm.resistance, p.vcm.inductance
    kfm = p.stage.force_constant
    nm = lin.A.shape[0]  # 16 mechanical states [q_d, v_d]
    dyn = [Q_NAMES[i] for i in DYNAMIC]
    states = dyn + [f"v_{q}" for q in dyn]
    ncur = 6  # the base VCMs' currents
    states += axis_signals("i_v", AXES)
    nfl = 12 if floor == "acceleration" else 0
    states += ([Q_NAMES[i] for i in range(6)] + [f"v_{Q_NAMES[i]}" for i in range(6)]) if nfl else []
    n = nm + ncur + nfl
    nin = 7 + {"acceleration": 6, "state": 12, "none": 0}[floor]
    A, B = np.zeros((n, n)), np.zeros((n, nin))
    A[:nm, :nm] = lin.A
    # L di/dt = V - R i (no back-EMF, as the simulated plant); base force kf i
    A[:nm, nm:nm + 6] = lin.B[:, :6] * kf
    A[nm:nm + 6, nm:nm + 6] = -R / L * np.eye(6)
    B[nm:nm + 6, :6] = np.eye(6) / L
    B[:nm, 6] = lin.B[:, 6] * kfm
    inputs = axis_signals("u_v") + ["i_m"]
    if floor == "acceleration":  # floor states [q_f, v_f]: dq_f/dt = v_f, dv_f/dt = a_f
        o = nm + ncur
        A[:nm, o:o + 12] = lin.E
        A[o:o + 6, o + 6:o + 12] = np.eye(6)
        B[o + 6:o + 12, 7:13] = np.eye(6)
        inputs += axis_signals("a_f")
    elif floor == "state":
        B[:nm, 7:19] = lin.E
        inputs += axis_signals("q_f") + axis_signals("v_f")
    return A, B, states, inputs


def plant_lti(model: AvisModel, floor: str = "acceleration", base_output: str = "acceleration") -> ct.StateSpace:
    """The linearised plant at rest (q = v = 0, gravity held) as a continuous named state space.

    ``dx/dt = A x + B u`` with ``x = [q_d (8), qd_d (8), i_v (6), q_f (6), v_f (6)]``: the dynamic
    coordinates of (3.5) and their velocities (:meth:`avis_mb.AvisModel.linearize`, whose ``E``
    takes the floor pose and velocity, columns [q_f, qd_f]), the base VCM currents
    (``L di/dt = V - R i``, force ``k_f i`` on each base axis; no back-EMF, as in the simulated plant,
    :func:`avis_mb.model.kernel.rk4_sample_into`) and, with ``floor="acceleration"``, the floor's
    pose and velocity driven by a_f (``q_f = a_f / s^2``, ``v_f = a_f / s``).  The stage force is
    ``k_f,m i_m`` on dx_m.

    Parameters
    ----------
    model : AvisModel
        The plant (its parameter set gives the VCMs: k_f [N/A], R [Ohm], L [H]; stage k_f,m [N/A]).
    floor : {"acceleration", "state", "none"}
        The floor inputs: ``a_f[<axis>]`` [m/s^2, rad/s^2] (default), E's own ``q_f[<axis>]``
        [m, rad] and ``v_f[<axis>]`` [m/s, rad/s], or none (the floor at rest).
    base_output : {"acceleration", "velocity"}
        The base's outputs: ``a_i[<axis>]`` (default) or its velocity ``v_i[<axis>]`` [m/s, rad/s]
        (a_i = s v_i).  A frequency response of a_i at low frequency is more accurate as s times
        that of v_i: the acceleration is a row of dx/dt, where the suspension's forces on
        ``q_i - q_f`` nearly cancel (relative error ~ eps (f_n / f)^2, 1e-10 at 0.05 Hz).

    Returns
    -------
    control.StateSpace
        Inputs ``u_v[<axis>]`` [V] (6), ``i_m`` [A], then the floor's; outputs ``a_i[<axis>]``
        (the base's instantaneous acceleration, rows 9-14 of dx/dt) [m/s^2, rad/s^2] or
        ``v_i[<axis>]``, and ``x_m`` (dx_m) [m]; name ``plant``.
    """
    if base_output not in ("acceleration", "velocity"):
        raise ValueError(f"base_output must be 'acceleration' or 'velocity', got {base_output!r}")
    A, B, states, inputs = _plant_matrices(model, floor)
    n = A.shape[0]
    if base_output == "acceleration":
        C = np.vstack([A[8:14], np.eye(n)[6]])
        D = np.vstack([B[8:14], np.zeros(B.shape[1])])
    else:
        C, D = np.eye(n)[[8, 9, 10, 11, 12, 13, 6]], np.zeros((7, B.shape[1]))
    outputs = axis_signals("a_i" if base_output == "acceleration" else "v_i") + ["x_m"]
    return ct.ss(A, B, C, D, inputs=inputs, outputs=outputs, states=states, name="plant")


def sampled_plant_lti(model: AvisModel, fs_hz: float | None = None, floor: str = "acceleration") -> ct.StateSpace:
    """:func:`plant_lti` sampled as the loop sees it: held inputs, mean base acceleration, point encoder.

    The continuous plant is discretised exactly for inputs held over a sample (zero-order hold:
    the DAC's hold of the commands; the floor acceleration is held too, as the simulated floor is
    advanced, ``q += v T + a T^2 / 2``).  The base accelerometers report the mean acceleration over
    the sample just ended, ``(v_b[k] - v_b[k-1]) / T`` (:func:`avis_mb.sim.kernel.sense_sample`),
    which takes six more states (the base velocity of the last sample); the encoder is a point
    sample of dx_m.  The I/O delays (ADC, DAC) are not in it: :func:`transport_lti`.

    Parameters
    ----------
    model : AvisModel
        The plant.
    fs_hz : float, optional
        Sample rate [Hz] (default ``io.fs_hz`` of the model's parameters); T = 1 / fs_hz.
    floor : {"acceleration", "state", "none"}
        As for :func:`plant_lti`.

    Returns
    -------
    control.StateSpace
        Discrete, dt = T; the signals of :func:`plant_lti`, ``a_i[<axis>]`` being the mean over
        the sample just ended; name ``plant``.
    """
    A, B, states, inputs = _plant_matrices(model, floor)
    fs = float(model.params.io.fs_hz if fs_hz is None else fs_hz)
    T = 1.0 / fs
    n = A.shape[0]
    ad, bd, *_ = sig.cont2discrete((A, B, np.zeros((1, n)), np.zeros((1, B.shape[1]))), T, method="zoh")
    cv = np.eye(n)[8:14]  # base velocity
    Ad = np.block([[ad, np.zeros((n, 6))], [cv, np.zeros((6, 6))]])
    Bd = np.vstack([bd, np.zeros((6, B.shape[1]))])
    C = np.vstack([np.hstack([cv / T, -np.eye(6) / T]), np.r_[np.eye(n)[6], np.zeros(6)]])
    D = np.zeros((7, B.shape[1]))
    return ct.ss(Ad, Bd, C, D, T, inputs=inputs, outputs=axis_signals("a_i") + ["x_m"],
                 states=states + axis_signals("v_prev"), name="plant")


def stage_plant_lti(params: AvisParameters) -> ct.StateSpace:
    """The thesis's stage model P_nom (3.20): x_m / i_m = (1 / m_eq) / (s^2 + (d/m) s + k/m), m_eq = m / k_f.

    Parameters
    ----------
    params : AvisParameters
        The stage's mass m [kg], damping d [N s/m], stiffness k [N/m] and force constant k_f [N/A].

    Returns
    -------
    control.StateSpace
        Continuous, input ``i_m`` [A], output ``x_m`` [m]; name ``stage_plant``.
    """
    st = params.stage
    m_eq = st.body.mass / st.force_constant
    return ss_from_tf([1.0 / m_eq], [1.0, st.damping / st.body.mass, st.stiffness / st.body.mass],
                      inputs="i_m", outputs="x_m", name="stage_plant")


def pade_coefficients(order: int) -> tuple[Array, Array]:
    """Numerator and denominator of the [order/order] Pade approximant of e^{-x} in x (highest power first).

    c_k = (2n - k)! n! / ((2n)! k! (n - k)!); numerator sum (-1)^k c_k x^k, denominator sum c_k x^k.

    Parameters
    ----------
    order : int
        n >= 1.

    Returns
    -------
    num, den : ndarray, shape (order + 1,)
    """
    if order < 1:
        raise ValueError(f"the Pade order must be >= 1, got {order}")
    n = order
    c = np.array([factorial(2 * n - k) * factorial(n) / (factorial(2 * n) * factorial(k) * factorial(n - k))
                  for k in range(n + 1)])
    return (c * (-1.0) ** np.arange(n + 1))[::-1], c[::-1]


def _time_scaled(sys: ct.StateSpace, T: float) -> tuple[Array, Array, Array, Array]:
    """Matrices of G(s T) from those of G(x): A / T, B / T, C, D."""
    return sys.A / T, sys.B / T, sys.C, sys.D


def _siso_chain(pieces: list[tuple[Array, Array, Array, Array]]) -> tuple[Array, Array, Array, Array]:
    """The series connection of SISO (A, B, C, D) pieces, first piece first."""
    A, B, C, D = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))
    for a2, b2, c2, d2 in pieces:
        n1, n2 = A.shape[0], a2.shape[0]
        A = np.block([[A, np.zeros((n1, n2))], [b2 @ C, a2]])
        B = np.vstack([B, b2 @ D])
        C = np.hstack([d2 @ C, c2])
        D = d2 @ D
    return A, B, C, D


def _channels(piece: tuple[Array, Array, Array, Array], m: int) -> tuple[Array, Array, Array, Array]:
    """The same SISO (A, B, C, D) on m parallel channels (block diagonal)."""
    eye = np.eye(m)
    return tuple(np.kron(eye, x) for x in piece)


def transport_lti(samples: int, dt: float, inputs: list[str], outputs: list[str], pade_order: int | None = None,
                  name: str | None = None) -> ct.StateSpace:
    """A delay of whole samples on each channel: exact z^-n (discrete) or Pade (continuous).

    Parameters
    ----------
    samples : int
        n, whole samples of delay (ADC, DAC: :class:`avis_mb.model.delays.IoDelays`), >= 0.
    dt : float
        The sample time T [s].
    inputs, outputs : list of str
        One name per channel.
    pade_order : int, optional
        None: discrete, dt = T, ``y[k] = u[k - n]`` (n states per channel).  An order: continuous,
        each sample's e^{-sT} by its [order/order] Pade approximant (n * order states per channel).
    name : str, optional
        The system's name.

    Returns
    -------
    control.StateSpace
    """
    if samples < 0 or int(samples) != samples:
        raise ValueError(f"a transport delay is a whole number of samples >= 0, got {samples}")
    samples, m = int(samples), len(inputs)
    if pade_order is None:
        a = np.eye(samples, k=-1)
        b = np.eye(samples, 1) if samples else np.zeros((0, 1))
        c = np.eye(1, samples, samples - 1) if samples else np.zeros((1, 0))
        d = np.ones((1, 1)) if samples == 0 else np.zeros((1, 1))
        A, B, C, D = _channels((a, b, c, d), m)
        return ct.ss(A, B, C, D, dt, inputs=inputs, outputs=outputs, name=name)
    num, den = pade_coefficients(pade_order)
    one = _time_scaled(ss_from_tf(num, den), dt)
    A, B, C, D = _channels(_siso_chain([one] * samples), m)
    return ct.ss(A, B, C, D, inputs=inputs, outputs=outputs, name=name)


def boxcar_lti(dt: float, inputs: list[str], outputs: list[str], pade_order: int, holds: int = 1,
               name: str | None = None) -> ct.StateSpace:
    """``holds`` one-sample boxcars ZOH(s) = (1 - e^{-sT}) / (sT) per channel, continuous, by Pade.

    The DAC's hold and the base accelerometers' mean over a sample (:func:`avis_mb.model.delays.zoh`);
    with e^{-sT} ~ N(sT) / D(sT) (Pade), ZOH ~ (D - N)(x) / (x D(x)) at x = sT: the constant terms of
    D and N are equal, so the division by x is exact; strictly proper, unit DC gain.

    Parameters
    ----------
    dt : float
        T [s].
    inputs, outputs : list of str
        One name per channel.
    pade_order : int
        Order of the Pade approximant of e^{-sT}.
    holds : int
        Boxcars in series per channel.
    name : str, optional
        The system's name.

    Returns
    -------
    control.StateSpace
        Continuous.
    """
    num, den = pade_coefficients(pade_order)
    diff = den - num  # constant term exactly zero
    one = _time_scaled(ss_from_tf(diff[:-1], den), dt)
    A, B, C, D = _channels(_siso_chain([one] * holds), len(inputs))
    return ct.ss(A, B, C, D, inputs=inputs, outputs=outputs, name=name)
