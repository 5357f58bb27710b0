"""Base and stage feedforward from the equations of motion (thesis 3.3-3.5, 6.4).

Let F(q_b, v_b; d) be the base actuator wrench that gives the base zero
acceleration (Pinocchio inverse dynamics), with the disturbance side

    d = [q_f (6), v_f (6), a_f (6), r, r', r'']                       (21)

(floor state and stage motion; in tracking, the reference; dz_c enters at
zero) and its time derivative ``dd = [v_f, a_f, 0, r', r'', r''']`` (the floor
jerk slot is zero: the floor has no inertial coupling to the base).  Only the
disturbance part is feedforward:

- :class:`LinearFeedforward` - F(0, 0; d) - F(0, 0; 0), the thesis's form, as
  W (6x22) times psi = [a_f, H a_f, H^2 a_f, r''', r'', r', r] (3.17);
- :class:`ExtendedFeedforward` - (dF/dd)(q_b_hat, v_b_hat; 0) d, re-linearised
  at the estimated base state every few samples;
- :class:`NonlinearFeedforward` - F(q_b_hat, v_b_hat; d) - F(q_b_hat, v_b_hat; 0).

Forces become VCM voltages through V = k_f^-1 (L s + R) F, i.e.
``V = (R F + L dF/dt) / k_f``, with dF/dt exact (linear and extended: the
Jacobian times dd; nonlinear: Pinocchio's RNEA derivatives along the motion).

Every form exposes a regressor: signals times a parameter vector.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from avis_mb.model.coordinates import AXES
from avis_mb.model.errors import ConfigError
from avis_mb.model.jit import kernel
from avis_mb.model.kernel import pack_parameters
from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import AvisParameters

from . import _ff_kernel as _ffk

__all__ = [
    "D_NAMES",
    "disturbance",
    "thesis_W",
    "psi",
    "LinearFeedforward",
    "ExtendedFeedforward",
    "NonlinearFeedforward",
    "StageFeedforward",
    "INERTIAL_NAMES",
]

Array = NDArray[np.float64]

_AX = AXES
D_NAMES: tuple[str, ...] = (
    *(f"q_f,{a}" for a in _AX), *(f"v_f,{a}" for a in _AX), *(f"a_f,{a}" for a in _AX), "r", "r'", "r''")
"""The 21 disturbance signals, in the order of ``d``."""

INERTIAL_NAMES: tuple[str, ...] = ("m", "m c_x", "m c_y", "m c_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
"""Pinocchio's dynamic parameters of a body (about its joint frame)."""

_QF, _VF, _AF = slice(0, 6), slice(6, 12), slice(12, 18)
_R, _RD, _RDD = 18, 19, 20


def disturbance(q_f: Array, v_f: Array, a_f: Array, r: Array) -> tuple[Array, Array]:
    """The disturbance vector d (21) and its derivative dd (21).

    Parameters
    ----------
    q_f, v_f, a_f : ndarray, shape (6,)
        Floor pose, velocity, acceleration (measured a_f, integrated estimates or truth).
    r : ndarray, shape (4,)
        Stage reference [r, r', r'', r'''] [m, m/s, m/s^2, m/s^3].

    Returns
    -------
    d : ndarray, shape (21,)
        ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s, m/s^2].
    dd : ndarray, shape (21,)
        Its time derivative ``[v_f, a_f, 0, r', r'', r''']``; the floor-jerk slot is zero.
    """
    d = np.concatenate([q_f, v_f, a_f, r[:3]])
    dd = np.concatenate([v_f, a_f, np.zeros(6), r[1:4]])
    return d, dd


def thesis_W(params: AvisParameters) -> Array:
    """W of (3.17): 6x22 voltage feedforward gains, V = W psi, from a parameter set.

    Derived from F = -K_f q_f - D_f v_f + A2 r'' + A0 r (3.11, signs as the
    equations give them: A2 = m_m [1, 0, 0, 0, h_m - h_i, 0],
    A0 = -m_m g e_theta_y) and V = k_f^-1 (L s + R) F::

        W = k_f^-1 [ -D_f L, -(K_f L + D_f R), -K_f R, L A2, R A2, L A0, R A0 ]

    acting on psi = [a_f, H a_f, H^2 a_f, r''', r'', r', r] (3.17).

    Parameters
    ----------
    params : AvisParameters
        Parameter set: suspension stiffness K_f [N/m, N m/rad] and damping D_f [N s/m, N m s/rad]
        per axis, VCM inductance L [H], resistance R [Ohm] and force constant k_f [N/A], stage mass
        m_m [kg], heights h_m, h_i [m] and gravity g [m/s^2].

    Returns
    -------
    ndarray, shape (6, 22)
        W, rows the six base axes, columns the entries of psi: 0:6 act on a_f [V s^2/m], 6:12 on
        H a_f [V s/m], 12:18 on H^2 a_f [V/m], 18-21 on r''', r'', r', r [V s^3/m ... V/m]
        (rad in place of m for the rotational axes).
    """
    k = np.diag(params.suspension.stiffness)
    c = np.diag(params.suspension.damping)
    L, R, kf = params.vcm.inductance, params.vcm.resistance, params.vcm.force_constant
    mm, g = params.stage.body.mass, params.gravity
    hm = params.stage.body.height - params.base.height
    a2 = mm * np.array([1.0, 0.0, 0.0, 0.0, hm, 0.0])
    a0 = -mm * g * np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    w = np.hstack([-c * L, -(k * L + c * R), -k * R, (L * a2)[:, None], (R * a2)[:, None],
                   (L * a0)[:, None], (R * a0)[:, None]])
    return w / kf


def psi(d: Array, dd: Array) -> Array:
    """psi of (3.17) from d and dd: [a_f, v_f, q_f, r''', r'', r', r] (22).

    With weak-integrator estimates in d, v_f = H a_f and q_f = H^2 a_f as in the thesis.

    Parameters
    ----------
    d : ndarray, shape (21,)
        Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
        m/s^2] (see :func:`disturbance`).
    dd : ndarray, shape (21,)
        Its time derivative; only the jerk r''' [m/s^3] (index 20) is used.

    Returns
    -------
    ndarray, shape (22,)
        psi = [a_f (6), v_f (6), q_f (6), r''', r'', r', r], a new array.
    """
    return np.concatenate([d[_AF], d[_VF], d[_QF], [dd[_RDD], d[_RDD], d[_RD], d[_R]]])


_ROWS = np.arange(6)


def _check_backend(backend: str) -> None:
    if backend not in ("compiled", "pinocchio"):
        raise ConfigError(f"unknown feedforward backend '{backend}'; choose 'compiled' or 'pinocchio'")


def _suspension_columns(phi: Array, q_f: Array, v_f: Array) -> None:
    """Write -diag(q_f), -diag(v_f) into columns 10:22 of a (6, 22) regressor.

    Only the diagonals are written: the buffers are created zero and their
    off-diagonal entries in these columns are never touched.
    """
    phi[_ROWS, _ROWS + 10] = -q_f
    phi[_ROWS, _ROWS + 16] = -v_f


class _Guard:
    """Hold the last output on non-finite input and count the events."""

    def __init__(self) -> None:
        self.bad_samples = 0
        self._held = np.zeros(6)

    def _finite(self, *arrays: Array) -> bool:
        total = 0.0
        for a in arrays:
            total += a.sum()
        if math.isfinite(total):
            return True
        self.bad_samples += 1
        return False


class LinearFeedforward(_Guard):
    """The thesis's linear feedforward (3.17): V = W psi.

    Parameters
    ----------
    params : AvisParameters
        The controller's parameter set (may differ from the plant's).
    W : ndarray, shape (6, 22), optional
        Gains to use instead of :func:`thesis_W` (e.g. adapted ones).

    Notes
    -----
    Regressor: ``V = Phi theta`` with ``theta = W.ravel()`` (132 parameters,
    row-major) and ``Phi = kron(I_6, psi^T)``: one shared 22-element regressor
    per row, the structure behind the thesis's block-diagonal adaptation (3.53).
    A non-finite input holds the previous voltage and counts ``bad_samples``.
    """

    def __init__(self, params: AvisParameters, W: Array | None = None) -> None:
        super().__init__()
        self.params = params
        self.W = thesis_W(params) if W is None else np.array(W, dtype=float)
        self._psi = np.zeros(22)
        self._J = _linear_jacobian(params)

    def force(self, d: Array) -> Array:
        """F(0, 0; d) - F(0, 0; 0) [N, N m] from the parameters (no actuator dynamics).

        The force part of (3.11)-(3.12): -K_f q_f - D_f v_f plus the stage reaction m_m r''
        (x), m_m (h_m - h_i) r'' - m_m g r (theta_y).

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].

        Returns
        -------
        ndarray, shape (6,)
            Base actuator wrench [N, N, N, N m, N m, N m].
        """
        return self._J @ d

    def voltage(self, d: Array, dd: Array) -> Array:
        """Feedforward VCM voltages V = W psi(d, dd) [V], (3.17).

        Returns an internal buffer that the next call overwrites.  psi is assembled into
        :attr:`last_psi`; a non-finite psi holds the previous voltage (see :meth:`voltage_psi`).

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].
        dd : ndarray, shape (21,)
            Its time derivative; only the jerk r''' [m/s^3] is used.

        Returns
        -------
        ndarray, shape (6,)
            Base VCM voltages [V] (an internal buffer).
        """
        p = self._psi
        p[0:6] = d[_AF]
        p[6:12] = d[_VF]
        p[12:18] = d[_QF]
        p[18], p[19], p[20], p[21] = dd[_RDD], d[_RDD], d[_RD], d[_R]
        return self.voltage_psi(p)

    def voltage_psi(self, psi_k: Array) -> Array:
        """V = W psi for an assembled psi (22) [V]; the per-sample fast path (an internal buffer).

        A non-finite psi holds the previous voltage and counts ``bad_samples``.

        Parameters
        ----------
        psi_k : ndarray, shape (22,)
            Regressor [a_f, H a_f, H^2 a_f, r''', r'', r', r] of (3.17) [m/s^2 ... m, rad for
            rotations].

        Returns
        -------
        ndarray, shape (6,)
            Base VCM voltages [V] (an internal buffer the next call overwrites).
        """
        if not math.isfinite(psi_k.sum()):
            self.bad_samples += 1
            return self._held
        np.dot(self.W, psi_k, out=self._held)
        return self._held

    @property
    def theta(self) -> Array:
        """Parameter vector, W row-major (132)."""
        return self.W.ravel()

    def regressor(self, d: Array, dd: Array) -> Array:
        """The shared row regressor psi (22): V_i = W[i] @ psi for every axis i (3.53).

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].
        dd : ndarray, shape (21,)
            Its time derivative; only the jerk r''' [m/s^3] is used.

        Returns
        -------
        ndarray, shape (22,)
            psi of (3.17), a new array (:func:`psi`).
        """
        return psi(d, dd)

    @property
    def last_psi(self) -> Array:
        """psi of the last :meth:`voltage` call (no extra cost in the per-sample path)."""
        return self._psi

    def regressor_matrix(self, d: Array, dd: Array) -> Array:
        """Phi (6x132) with V = Phi theta = kron(I_6, psi^T) theta.

        The block-diagonal regressor Psi(k) of (3.40), with theta = W row-major (w(k)).

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].
        dd : ndarray, shape (21,)
            Its time derivative; only the jerk r''' [m/s^3] is used.

        Returns
        -------
        ndarray, shape (6, 132)
            Phi, a new array; row i holds psi^T in columns 22 i : 22 (i + 1).
        """
        return np.kron(np.eye(6), psi(d, dd)[None, :])


def _linear_jacobian(params: AvisParameters) -> Array:
    """dF/dd at base state zero from the parameters (6x21), the force part of (3.11)."""
    j = np.zeros((6, 21))
    j[:, _QF] = -np.diag(params.suspension.stiffness)
    j[:, _VF] = -np.diag(params.suspension.damping)
    mm, g = params.stage.body.mass, params.gravity
    hm = params.stage.body.height - params.base.height
    j[0, _RDD] = mm
    j[4, _RDD] = mm * hm
    j[4, _R] = -mm * g
    return j


class _BaseSubtree:
    """The base's subtree (base chain, stage, compliant mode) of the controller's model.

    The floor couples to the base only through the (linear) suspension, so
    F(q_b, v_b; d) = tau_b(q_b, v_b; r, r', r'') + K_s (q_b - q_f) + D_s (v_b - v_f)
    with tau_b from Pinocchio on the 8-coordinate subtree (floor joints locked).
    Coordinate vectors are preallocated; stage entries carry the reference.
    """

    def __init__(self, model: pin.Model, names: tuple[str, ...]) -> None:
        floor = [model.getJointId(n) for n in ("x_f", "y_f", "z_f", "theta_fx", "theta_fy", "theta_fz")]
        self.model = pin.buildReducedModel(model, floor, np.zeros(model.nq))
        self.data = self.model.createData()
        idx = [self.model.joints[self.model.getJointId(n)].idx_q for n in names[6:]]
        base = np.array(idx[0:6])
        self.base = slice(base[0], base[0] + 6) if np.all(np.diff(base) == 1) else base
        self.stage = int(idx[6])
        self.base_before_stage = bool(np.all(base < self.stage))
        if not (self.base_before_stage or np.all(base > self.stage)):
            raise ValueError("base joints must all precede or all follow the stage joint")
        self.q, self.v, self.a = np.zeros(8), np.zeros(8), np.zeros(8)
        self.vdot = np.zeros(8)
        self._rate = np.zeros(6)
        self._tmp = np.zeros(6)

    def load(self, q_b: Array, v_b: Array, r0: float, r1: float, r2: float) -> None:
        q, v, a, s = self.q, self.v, self.a, self.stage
        q[self.base], v[self.base] = q_b, v_b
        q[s], v[s], a[s] = r0, r1, r2

    def tau_and_rate(self, q_b: Array, v_b: Array, a_b: Array, r: Array | None) -> tuple[Array, Array]:
        """Base rows of tau(q, v, a) and of its time derivative along the motion.

        ``a_b`` is the actual base acceleration (rate of v_b); the base's own
        acceleration argument of tau is zero (the feedforward condition), and
        the compliant mode is held at zero (not measured).
        """
        s = self.stage
        if r is None:
            self.load(q_b, v_b, 0.0, 0.0, 0.0)
            jerk = 0.0
        else:
            self.load(q_b, v_b, r[0], r[1], r[2])
            jerk = r[3]
        vdot = self.vdot
        vdot[self.base] = a_b
        vdot[s] = self.a[s]
        pin.computeRNEADerivatives(self.model, self.data, self.q, self.v, self.a)
        d, b = self.data, self.base
        # M is stored upper-triangular; only the stage column is needed (adot = jerk e_stage)
        m_bs = d.M[b, s] if self.base_before_stage else d.M[s, b]
        rate, tmp = self._rate, self._tmp
        np.dot(d.dtau_dq[b], self.v, out=rate)
        np.dot(d.dtau_dv[b], vdot, out=tmp)
        rate += tmp
        np.multiply(m_bs, jerk, out=tmp)
        rate += tmp
        return d.tau[b], rate


class NonlinearFeedforward(_Guard):
    """F(q_b_hat, v_b_hat; d) - F(q_b_hat, v_b_hat; 0): every term kept, no small angles.

    Parameters
    ----------
    model : AvisModel
        The controller's model (its parameter set may differ from the plant's).

    Notes
    -----
    The suspension part is -K_s q_f - D_s v_f exactly (linear springs); the
    stage part (reaction, gravity in the tilted base frame, velocity terms) is
    Pinocchio inverse dynamics of the base subtree, and its rate for the VCM
    conversion comes exactly from Pinocchio's RNEA derivatives (one call per
    trajectory gives both tau and the derivatives).

    Regressor (force level): rigid-body dynamics are linear in the inertial
    parameters, so with Pinocchio's joint-torque regressor Y,
    ``F = [Y_b(d) - Y_b(0)] pi + [-diag(q_f), -diag(v_f)] [k_s; d_s]``.  The
    base's and compliant mode's own terms cancel in the difference (they do
    not depend on d), leaving the stage's 10 inertial parameters and the
    suspension's 12: theta = [pi_stage (10), k_s (6), d_s (6)].
    """

    def __init__(self, model: AvisModel, backend: str = "compiled") -> None:
        super().__init__()
        _check_backend(backend)
        self.backend = backend
        self.model = model
        self.params = p = model.params
        self._sub = _BaseSubtree(model.model, model.q_names)  # disturbed trajectory
        self._sub0 = _BaseSubtree(model.model, model.q_names)  # undisturbed trajectory
        stage_joint = self._sub.model.getJointId("dx_m")
        self._stage_cols = slice(10 * (stage_joint - 1), 10 * stage_joint)
        self.theta = np.concatenate([self._sub.model.inertias[stage_joint].toDynamicParameters(),
                                     p.suspension.stiffness, p.suspension.damping])
        self._k, self._c = p.suspension.stiffness.copy(), p.suspension.damping.copy()
        vcm = p.vcm
        self._r_kf, self._l_kf = vcm.resistance / vcm.force_constant, vcm.inductance / vcm.force_constant
        self._r4 = np.zeros(4)
        self._phi = np.zeros((6, 22))
        # V = r_kf (t1 - t0) + l_kf (rate1 - rate0) - g_q q_f - g_v v_f - g_a a_f
        self._g_q = self._r_kf * self._k
        self._g_v = self._r_kf * self._c + self._l_kf * self._k
        self._g_a = self._l_kf * self._c
        self._tmp, self._out = np.zeros(6), np.zeros(6)
        self._P = pack_parameters(model, p.io.fs_hz)
        self._gains = np.concatenate([[self._r_kf, self._l_kf], self._k, self._c])
        self._cw, self._rw = np.zeros(_ffk.CW_SIZE, dtype=complex), np.zeros(24)

    def _parts(self, d: Array, dd: Array | None, q_b: Array, v_b: Array, a_b: Array) -> tuple[Array, Array]:
        r4 = self._r4
        r4[:3] = d[_R:_RDD + 1]
        r4[3] = 0.0 if dd is None else dd[_RDD]
        t1, rate1 = self._sub.tau_and_rate(q_b, v_b, a_b, r4)
        t0, rate0 = self._sub0.tau_and_rate(q_b, v_b, a_b, None)
        force = t1 - t0 - self._k * d[_QF] - self._c * d[_VF]
        rate = rate1 - rate0 - self._k * d[_VF] - self._c * d[_AF]
        return force, rate

    def force(self, d: Array, q_b: Array, v_b: Array) -> Array:
        """Feedforward wrench [N, N m] at the estimated base state.

        F(q_b, v_b; d) - F(q_b, v_b; 0), always from Pinocchio (whatever the backend).

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].
        q_b : ndarray, shape (6,)
            Estimated base pose [m, rad] (axes x, y, z, theta_x, theta_y, theta_z).
        v_b : ndarray, shape (6,)
            Estimated base velocity [m/s, rad/s].

        Returns
        -------
        ndarray, shape (6,)
            Base actuator wrench [N, N, N, N m, N m, N m].
        """
        return self._parts(d, None, q_b, v_b, np.zeros(6))[0]

    def force_rate(self, d: Array, dd: Array, q_b: Array, v_b: Array, a_b: Array) -> Array:
        """Exact dF/dt along the motion [N/s, N m/s]; ``a_b`` is the measured base acceleration.

        From Pinocchio's RNEA derivatives: dtau/dq v + dtau/dv vdot + M_bs r''' for the stage part,
        -K_s v_f - D_s a_f for the suspension.

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].
        dd : ndarray, shape (21,)
            Time derivative of d; only the jerk r''' [m/s^3] (index 20) is used.
        q_b : ndarray, shape (6,)
            Estimated base pose [m, rad] (axes x, y, z, theta_x, theta_y, theta_z).
        v_b : ndarray, shape (6,)
            Estimated base velocity [m/s, rad/s].
        a_b : ndarray, shape (6,)
            Measured base acceleration [m/s^2, rad/s^2], the rate of v_b.

        Returns
        -------
        ndarray, shape (6,)
            Rate of the feedforward wrench [N/s, N m/s].
        """
        return self._parts(d, dd, q_b, v_b, a_b)[1]

    def voltage(self, d: Array, dd: Array, q_b: Array, v_b: Array, a_b: Array) -> Array:
        """VCM voltages (R F + L dF/dt) / k_f [V] (an internal buffer the next call overwrites).

        A non-finite result (from a NaN or Inf input) holds the previous
        voltage and counts ``bad_samples``.  V = k_f^-1 (L s + R) F as in (3.13), F from
        :meth:`force` and dF/dt from :meth:`force_rate` (compiled backend: :meth:`voltage_from`).

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].
        dd : ndarray, shape (21,)
            Time derivative of d; only the jerk r''' [m/s^3] (index 20) is used.
        q_b : ndarray, shape (6,)
            Estimated base pose [m, rad] (axes x, y, z, theta_x, theta_y, theta_z).
        v_b : ndarray, shape (6,)
            Estimated base velocity [m/s, rad/s].
        a_b : ndarray, shape (6,)
            Measured base acceleration [m/s^2, rad/s^2], the rate of v_b.

        Returns
        -------
        ndarray, shape (6,)
            Base VCM voltages [V] (an internal buffer).
        """
        r4 = self._r4
        r4[:3] = d[_R:_RDD + 1]
        r4[3] = dd[_RDD]
        if self.backend == "compiled":
            return self.voltage_from(d[_QF], d[_VF], d[_AF], r4, q_b, v_b, a_b)
        t1, rate1 = self._sub.tau_and_rate(q_b, v_b, a_b, r4)
        t0, rate0 = self._sub0.tau_and_rate(q_b, v_b, a_b, None)
        out, tmp = self._out, self._tmp
        np.subtract(t1, t0, out=out)
        out *= self._r_kf
        np.subtract(rate1, rate0, out=tmp)
        tmp *= self._l_kf
        out += tmp
        np.multiply(self._g_q, d[_QF], out=tmp)
        out -= tmp
        np.multiply(self._g_v, d[_VF], out=tmp)
        out -= tmp
        np.multiply(self._g_a, d[_AF], out=tmp)
        out -= tmp
        if not math.isfinite(out.sum()):
            self.bad_samples += 1
            return self._held
        self._held[:] = out
        return self._held

    def set_theta(self, theta: Array) -> None:
        """Use the parameters theta = [pi_stage (10), k_s (6), d_s (6)] (e.g. adapted ones).

        The suspension's enter both backends; stage inertial parameters other than the model's
        are evaluated by Pinocchio (the subtree's stage inertia is replaced, and the form runs
        on the "pinocchio" backend from then on, since the compiled one assumes the stage's
        centre of mass on its joint axis).

        Parameters
        ----------
        theta : ndarray, shape (22,)
            Stage inertial parameters (Pinocchio's order) [kg, kg m, kg m^2], suspension
            stiffness [N/m, N m/rad] and damping [N s/m, N m s/rad] per axis.
        """
        theta = np.asarray(theta, dtype=float)
        pi = theta[:10]
        if not np.array_equal(pi, self.theta[:10]):
            joint = self._sub.model.getJointId("dx_m")
            for sub in (self._sub, self._sub0):
                sub.model.inertias[joint] = pin.Inertia.FromDynamicParameters(pi)
                sub.data = sub.model.createData()
            self.backend = "pinocchio"
        self.theta[:] = theta
        self._k[:], self._c[:] = theta[10:16], theta[16:22]
        self._g_q[:] = self._r_kf * self._k
        self._g_v[:] = self._r_kf * self._c + self._l_kf * self._k
        self._g_a[:] = self._l_kf * self._c
        self._gains[2:8], self._gains[8:14] = self._k, self._c

    @property
    def kernel_args(self) -> tuple[Array, Array, Array, Array]:
        """(P, gains, complex work, real work) of :func:`controllers._ff_kernel.nonlinear_voltage`."""
        return self._P, self._gains, self._cw, self._rw

    def voltage_from(self, q_f: Array, v_f: Array, a_f: Array, r: Array, q_b: Array, v_b: Array,
                     a_b: Array) -> Array:
        """:meth:`voltage` from the signals (r: the reference and its first three derivatives), compiled.

        Calls :func:`controllers._ff_kernel.nonlinear_voltage`; a non-finite result holds the previous
        voltage and counts ``bad_samples``.

        Parameters
        ----------
        q_f, v_f, a_f : ndarray, shape (6,)
            Floor pose [m, rad], velocity [m/s, rad/s] and acceleration [m/s^2, rad/s^2].
        r : ndarray, shape (4,)
            Stage reference [r, r', r'', r'''] [m, m/s, m/s^2, m/s^3].
        q_b : ndarray, shape (6,)
            Estimated base pose [m, rad] (axes x, y, z, theta_x, theta_y, theta_z).
        v_b : ndarray, shape (6,)
            Estimated base velocity [m/s, rad/s].
        a_b : ndarray, shape (6,)
            Measured base acceleration [m/s^2, rad/s^2], the rate of v_b.

        Returns
        -------
        ndarray, shape (6,)
            Base VCM voltages [V] (an internal buffer the next call overwrites).
        """
        if not _ffk.nonlinear_voltage(self._P, self._gains, q_f, v_f, a_f, r, q_b, v_b, a_b, self._cw, self._rw,
                                      self._held):
            self.bad_samples += 1
        return self._held

    def regressor(self, d: Array, q_b: Array, v_b: Array) -> Array:
        """Phi (6x22) with force = Phi theta, theta = [pi_stage, k_s, d_s].

        Pinocchio's joint-torque regressor of the base rows, disturbed minus undisturbed, in the
        stage's 10 columns, and -diag(q_f), -diag(v_f) for the suspension.

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].
        q_b : ndarray, shape (6,)
            Estimated base pose [m, rad] (axes x, y, z, theta_x, theta_y, theta_z).
        v_b : ndarray, shape (6,)
            Estimated base velocity [m/s, rad/s].

        Returns
        -------
        ndarray, shape (6, 22)
            Phi (an internal buffer the next call overwrites).
        """
        sub, sub0, phi = self._sub, self._sub0, self._phi
        sub.load(q_b, v_b, d[_R], d[_RD], d[_RDD])
        y1 = pin.computeJointTorqueRegressor(sub.model, sub.data, sub.q, sub.v, sub.a)
        sub0.load(q_b, v_b, 0.0, 0.0, 0.0)
        y0 = pin.computeJointTorqueRegressor(sub0.model, sub0.data, sub0.q, sub0.v, sub0.a)
        np.subtract(y1[sub.base, self._stage_cols], y0[sub0.base, self._stage_cols], out=phi[:, :10])
        _suspension_columns(phi, d[_QF], d[_VF])
        return phi


@kernel(fastmath=False)
def extended_gains_into(jr, theta, R, L, kf, J, w):  # pragma: no cover - compiled
    """J and the gains on psi of the extended form at a linearisation: V = (R J d + L J dd) / k_f = W_psi psi.

    Parameters
    ----------
    jr : ndarray, shape (6, 3)
        d tau_b / d(r, r', r'') at the linearisation point.
    theta : ndarray, shape (22,)
        [pi_stage (10), k_s (6), d_s (6)]: the suspension's stiffness and damping enter J's floor columns.
    R, L, kf : float
        VCM resistance [Ohm], inductance [H], force constant [N/A].
    J : ndarray, shape (6, 21)
        Out: the Jacobian on d = [q_f, v_f, a_f, r, r', r''] (:data:`_QF`, :data:`_VF`, :data:`_AF`, :data:`_R` ...).
    w : ndarray, shape (6, 22)
        Out: W_psi, on psi (the floor's a, v, q, then the reference's third to zeroth derivative).
    """
    for i in range(6):
        for j in range(21):
            J[i, j] = 0.0
        for j in range(3):
            J[i, 18 + j] = jr[i, j]
        J[i, i] = -theta[10 + i]
        J[i, 6 + i] = -theta[16 + i]
    for i in range(6):
        for j in range(6):
            w[i, j] = R * J[i, 12 + j] + L * J[i, 6 + j]
            w[i, 6 + j] = R * J[i, 6 + j] + L * J[i, j]
            w[i, 12 + j] = R * J[i, j]
        w[i, 18] = L * J[i, 20]
        w[i, 19] = R * J[i, 20] + L * J[i, 19]
        w[i, 20] = R * J[i, 19] + L * J[i, 18]
        w[i, 21] = R * J[i, 18]
        for j in range(22):
            w[i, j] /= kf


class ExtendedFeedforward(_Guard):
    """(dF/dd)(q_b_hat, v_b_hat; 0) d: linear in d and in the parameters, re-linearised as the estimate moves.

    Parameters
    ----------
    model : AvisModel
        The controller's model.
    relinearize_every : int
        Samples between re-linearisations at the current estimate (default 90,
        i.e. 100 Hz at 9 kHz).

    Notes
    -----
    The floor columns of the Jacobian are the suspension's, -K_s and -D_s
    (zero for a_f); the stage columns (r, r', r'') come from Pinocchio's
    analytic RNEA derivatives (dtau/dq, dtau/dv, M) of the base subtree.  They
    are linear in the stage's inertial parameters, ``J_r = sum_j pi_j G_j``;
    each G_j is the Jacobian of a copy of the subtree whose stage carries the
    nominal parameters plus a unit step in parameter j, minus the nominal one
    (exact by linearity).  So ``J d = Phi(d) theta`` with
    theta = [pi_stage (10), k_s (6), d_s (6)], and the voltage regressor is
    ``V = [Phi(d), Phi(dd)] [R theta; L theta] / k_f`` (44 parameters, like the
    thesis's products K_f R_i, K_f L_i).
    """

    def __init__(self, model: AvisModel, relinearize_every: int = 90, backend: str = "compiled") -> None:
        super().__init__()
        _check_backend(backend)
        self.backend = backend
        self.model = model
        self.params = p = model.params
        self.relinearize_every = relinearize_every
        self._subs = []
        for j in range(11):
            sub = _BaseSubtree(model.model, model.q_names)
            stage_joint = sub.model.getJointId("dx_m")
            pi = sub.model.inertias[stage_joint].toDynamicParameters()
            if j == 10:
                pi0 = pi.copy()
            else:
                pi[j] += 1.0
            sub.model.inertias[stage_joint] = pin.Inertia.FromDynamicParameters(pi)
            sub.data = sub.model.createData()
            self._subs.append(sub)
        self.theta = np.concatenate([pi0, p.suspension.stiffness, p.suspension.damping])
        self._pi0 = pi0.copy()
        vcm = p.vcm
        self._r_kf, self._l_kf = vcm.resistance / vcm.force_constant, vcm.inductance / vcm.force_constant
        self._R, self._L, self._kf = vcm.resistance, vcm.inductance, vcm.force_constant
        self.G = np.zeros((10, 6, 3))
        self._Gt = np.zeros((6, 3, 10))
        self._g_fresh = False
        self._phi = np.zeros((6, 44))
        self.J = np.zeros((6, 21))
        self.W_psi = np.zeros((6, 22))
        """The same feedforward as gains on psi (3.17), V = W_psi psi, updated at every linearisation."""
        self._jd, self._jdd = np.zeros(6), np.zeros(6)
        self._v = np.zeros(6)
        self._P = pack_parameters(model, p.io.fs_hz)
        self._cw = np.zeros(_ffk.CW_SIZE, dtype=complex)
        self._jr = np.zeros((6, 3))
        self._at = (np.zeros(6), np.zeros(6))
        self._count = 0
        self.relinearizations = 0
        self.linearize(np.zeros(6), np.zeros(6))

    @staticmethod
    def _stage_jacobian(sub: _BaseSubtree, q_b: Array, v_b: Array) -> Array:
        sub.load(q_b, v_b, 0.0, 0.0, 0.0)
        pin.computeRNEADerivatives(sub.model, sub.data, sub.q, sub.v, sub.a)
        d, b, s = sub.data, sub.base, sub.stage
        m_bs = d.M[b, s] if sub.base_before_stage else d.M[s, b]  # M is stored upper-triangular
        return np.column_stack([d.dtau_dq[b, s], d.dtau_dv[b, s], m_bs])

    def linearize(self, q_b: Array, v_b: Array) -> None:
        """Recompute J (and W_psi) at the base estimate (q_b, v_b); the G_j follow when needed.

        The stage columns come from :func:`controllers._ff_kernel.stage_jacobian` (compiled) or
        Pinocchio's RNEA derivatives; counts ``relinearizations``.

        Parameters
        ----------
        q_b : ndarray, shape (6,)
            Estimated base pose [m, rad] (axes x, y, z, theta_x, theta_y, theta_z).
        v_b : ndarray, shape (6,)
            Estimated base velocity [m/s, rad/s].
        """
        self._at[0][:], self._at[1][:] = q_b, v_b
        if self.backend == "compiled":
            _ffk.stage_jacobian(self._P, self._at[0], self._at[1], self._jr, self._cw)
        else:
            self._jr[:] = self._stage_jacobian(self._subs[10], q_b, v_b)
        self._g_fresh = False
        self._update_J()
        self.relinearizations += 1

    def block_view(self) -> tuple | None:
        """What a compiled loop needs to re-linearise in place, as :meth:`maybe_relinearize` does, or None.

        None when a re-linearisation needs Python: the Pinocchio backend, or stage parameters other
        than the model's (their G_j come from Pinocchio).

        Returns
        -------
        tuple or None
            (parameter buffer, linearisation point q_b, v_b (6 each), stage Jacobian (6, 3), complex work,
            theta (22), R [Ohm], L [H], k_f [N/A], J (6, 21), W_psi (6, 22), samples between
            re-linearisations, calls counted so far): :func:`controllers._ff_kernel.stage_jacobian` then
            :func:`extended_gains_into` at every ``relinearize_every``-th call.
        """
        if self.backend != "compiled" or not np.array_equal(self.theta[:10], self._pi0):
            return None
        return (self._P, self._at[0], self._at[1], self._jr, self._cw, self.theta, self._R, self._L, self._kf, self.J,
                self.W_psi, self.relinearize_every, self._count)

    def block_done(self, n: int, relinearizations: int) -> None:
        """Count ``n`` calls of :meth:`maybe_relinearize` a compiled loop made, ``relinearizations`` of which re-linearised.

        Parameters
        ----------
        n, relinearizations : int
            Samples and re-linearisations.
        """
        self._count += int(n)
        self.relinearizations += int(relinearizations)

    def maybe_relinearize(self, q_b: Array, v_b: Array) -> None:
        """Count one sample; re-linearise at (q_b, v_b) every ``relinearize_every`` samples.

        The first call (sample 0) re-linearises.

        Parameters
        ----------
        q_b : ndarray, shape (6,)
            Estimated base pose [m, rad] (axes x, y, z, theta_x, theta_y, theta_z).
        v_b : ndarray, shape (6,)
            Estimated base velocity [m/s, rad/s].
        """
        if self._count % self.relinearize_every == 0:
            self.linearize(q_b, v_b)
        self._count += 1

    def set_theta(self, theta: Array) -> None:
        """Use the parameters theta = [pi_stage (10), k_s (6), d_s (6)] (e.g. adapted ones) from now on.

        Parameters
        ----------
        theta : ndarray, shape (22,)
            Stage inertial parameters (Pinocchio's order) [kg, kg m, kg m^2], suspension
            stiffness [N/m, N m/rad] and damping [N s/m, N m s/rad] per axis.
        """
        self.theta[:] = theta
        self._update_J()

    def _ensure_G(self) -> None:
        """The G_j at the last linearisation point (Pinocchio, 11 RNEA derivatives; for the regressor)."""
        if self._g_fresh:
            return
        q_b, v_b = self._at
        nominal = self._stage_jacobian(self._subs[10], q_b, v_b)
        for j in range(10):
            self.G[j] = self._stage_jacobian(self._subs[j], q_b, v_b) - nominal
        self._Gt[:] = self.G.transpose(1, 2, 0)
        self._g_fresh = True

    def _update_J(self) -> None:
        th = self.theta
        if np.array_equal(th[:10], self._pi0):  # J_r = sum_j pi_j G_j is the nominal Jacobian itself
            jr = self._jr
        else:
            self._ensure_G()
            jr = np.einsum("j,jkl->kl", th[:10], self.G)
        extended_gains_into(jr, th, self._R, self._L, self._kf, self.J, self.W_psi)

    def force(self, d: Array) -> Array:
        """J d [N, N m] at the last linearisation.

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].

        Returns
        -------
        ndarray, shape (6,)
            Base actuator wrench [N, N, N, N m, N m, N m], a new array.
        """
        return self.J @ d

    def voltage(self, d: Array, dd: Array, q_b: Array, v_b: Array) -> Array:
        """(R J d + L J dd) / k_f [V]; re-linearises every ``relinearize_every`` calls.

        V = k_f^-1 (L s + R) F as in (3.13) with F = J d.  A non-finite input holds the previous
        voltage and counts ``bad_samples`` (that sample does not count towards re-linearisation).

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].
        dd : ndarray, shape (21,)
            Time derivative of d [m/s, rad/s; m/s^2, rad/s^2; 0; m/s, m/s^2, m/s^3].
        q_b : ndarray, shape (6,)
            Estimated base pose [m, rad] (axes x, y, z, theta_x, theta_y, theta_z).
        v_b : ndarray, shape (6,)
            Estimated base velocity [m/s, rad/s].

        Returns
        -------
        ndarray, shape (6,)
            Base VCM voltages [V] (an internal buffer the next call overwrites).
        """
        if not self._finite(d, dd, q_b, v_b):
            return self._held
        self.maybe_relinearize(q_b, v_b)
        np.dot(self.J, d, out=self._jd)
        np.dot(self.J, dd, out=self._jdd)
        np.multiply(self._jd, self._r_kf, out=self._held)
        self._held += self._l_kf * self._jdd
        return self._held

    def _fill(self, phi: Array, d: Array) -> Array:
        self._ensure_G()
        phi[:, :10] = np.dot(d[_R:_RDD + 1], self._Gt)
        _suspension_columns(phi, d[_QF], d[_VF])
        return phi

    def force_regressor(self, d: Array) -> Array:
        """Phi(d) (6x22) with J d = Phi(d) theta (an internal buffer).

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].

        Returns
        -------
        ndarray, shape (6, 22)
            Phi(d): columns 0:10 the G_j times (r, r', r''), 10:22 -diag(q_f), -diag(v_f); a view
            of the buffer :meth:`regressor` also fills.
        """
        return self._fill(self._phi[:, :22], d)

    def regressor(self, d: Array, dd: Array) -> Array:
        """[Phi(d), Phi(dd)] (6x44), V = regressor @ voltage_theta (an internal buffer).

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2].
        dd : ndarray, shape (21,)
            Time derivative of d [m/s, rad/s; m/s^2, rad/s^2; 0; m/s, m/s^2, m/s^3].

        Returns
        -------
        ndarray, shape (6, 44)
            [Phi(d), Phi(dd)] (an internal buffer the next call overwrites).
        """
        self._fill(self._phi[:, :22], d)
        self._fill(self._phi[:, 22:], dd)
        return self._phi

    @property
    def voltage_theta(self) -> Array:
        """[R theta; L theta] / k_f (44)."""
        return np.concatenate([self._r_kf * self.theta, self._l_kf * self.theta])


class StageFeedforward:
    """Stage inversion feedforward (3.21): I_FF = m_eq [1, d/m, k/m] [r'', r', r].

    With the current-driven VCM, (3.20) has 1/m_eq = k_f,m / m, so
    theta = [m_eq, m_eq d/m, m_eq k/m] = [m, d, k] / k_f,m [A s^2/m, A s/m, A/m].

    Parameters
    ----------
    params : AvisParameters
        The controller's parameter set.
    """

    def __init__(self, params: AvisParameters) -> None:
        st = params.stage
        self.theta = np.array([st.body.mass, st.damping, st.stiffness]) / st.force_constant

    @staticmethod
    def regressor(r: Array) -> Array:
        """[r'', r', r] from the reference [r, r', r'', r'''].

        The regressor psi of (3.21) / (3.39).

        Parameters
        ----------
        r : ndarray, shape (4,)
            Stage reference [r, r', r'', r'''] [m, m/s, m/s^2, m/s^3].

        Returns
        -------
        ndarray, shape (3,)
            [r'', r', r] [m/s^2, m/s, m], a new array.
        """
        return np.array([r[2], r[1], r[0]])

    def current(self, r: Array) -> float:
        """Feedforward current theta . [r'', r', r] [A].

        Implements (3.21).

        Parameters
        ----------
        r : ndarray, shape (4,)
            Stage reference [r, r', r'', r'''] [m, m/s, m/s^2, m/s^3].

        Returns
        -------
        float
            Stage VCM current I_FF,m [A].
        """
        th = self.theta
        return float(th[0] * r[2] + th[1] * r[1] + th[2] * r[0])
