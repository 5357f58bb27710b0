"""The thesis's equations of motion in augmented form, derived without Pinocchio.

Section 3.2: 26 absolute coordinates (3.1)

    q = [x_f | x_i | x_m | x_c | dx_m | dz_c],   x_* = [r_*, theta_*] (position of the
                                                 centre of mass in O, Cardan XYZ angles)

per-body mass matrices, the 12 constraint equations (3.3) with their analytic
Jacobian Phi_q and convective term gamma, the augmented system (3.4) and the
reduction (3.8)-(3.10) to the 14 independent coordinates (3.5).

Cardan angles make a body's rotational mass matrix depend on its angles,
``M_theta = S^T J S`` with body-frame angular velocity ``omega = S(theta) theta_dot``;
its velocity terms ``S^T (J Sdot theta_dot + omega x J omega)`` are kept (the thesis's
constant M is the small-angle case).  Nothing here calls Pinocchio: it is the
independent derivation the Pinocchio model is tested against.

Sign convention: all forces are generalised forces on the coordinates; the
equations of motion read ``M_hat qdd = Q_hat - D_hat qd - K_hat q`` (3.9), with
``Q_hat`` holding gravity, velocity terms and actuator forces.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from avis_mb.model.coordinates import BASE, DYNAMIC, FLOOR
from avis_mb.model.multibody import stiffness_damping_matrices
from avis_mb.model.parameters import AvisParameters, Body

__all__ = [
    "cardan_rotation",
    "cardan_rate_matrix",
    "constraints",
    "constraint_jacobian",
    "constraint_gamma",
    "absolute_coordinates",
    "augmented_mass_matrix",
    "augmented_applied_forces",
    "reduced_mass_matrix",
    "reduced_forces",
    "reduced_stiffness_damping",
    "kkt_forward_dynamics",
    "reduced_forward_dynamics",
    "reduced_inverse_dynamics",
    "feedforward_forces",
]

Array = NDArray[np.float64]

# Slices of the 26 augmented coordinates (3.1).
XF, XI, XM, XC = slice(0, 6), slice(6, 12), slice(12, 18), slice(18, 24)
DXM, DZC = 24, 25
DEPENDENT = np.arange(12, 24)
"""q^d = [x_m, theta_m, x_c, theta_c] (3.5)."""
INDEPENDENT = np.r_[0:12, 24, 25]
"""q^i = [x_f, theta_f, x_i, theta_i, dx_m, dz_c] (3.5), the order of ``Q_NAMES``."""

_EX = np.array([1.0, 0.0, 0.0])
_EZ = np.array([0.0, 0.0, 1.0])


def _skew(w: Array) -> Array:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _rot_factors(theta: Array) -> tuple[Array, Array, Array, Array, Array, Array]:
    a, b, c = theta
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
    ry = np.array([[cb, 0, sb], [0, 1, 0], [-sb, 0, cb]])
    rz = np.array([[cc, -sc, 0], [sc, cc, 0], [0, 0, 1]])
    drx = np.array([[0, 0, 0], [0, -sa, -ca], [0, ca, -sa]])
    dry = np.array([[-sb, 0, cb], [0, 0, 0], [-cb, 0, -sb]])
    drz = np.array([[-sc, -cc, 0], [cc, -sc, 0], [0, 0, 0]])
    return rx, ry, rz, drx, dry, drz


def cardan_rotation(theta: Array) -> Array:
    """R = Rx(theta_x) Ry(theta_y) Rz(theta_z): body frame to O.

    Parameters
    ----------
    theta : ndarray, shape (3,)
        Cardan XYZ angles [theta_x, theta_y, theta_z] [rad].

    Returns
    -------
    ndarray, shape (3, 3)
        Rotation matrix from the body frame to the inertial frame O [-].
    """
    rx, ry, rz, *_ = _rot_factors(theta)
    return rx @ ry @ rz


def cardan_rotation_derivatives(theta: Array) -> tuple[Array, Array, Array]:
    """dR/dtheta_x, dR/dtheta_y, dR/dtheta_z (analytic).

    Parameters
    ----------
    theta : ndarray, shape (3,)
        Cardan XYZ angles [theta_x, theta_y, theta_z] [rad].

    Returns
    -------
    tuple of three ndarray, shape (3, 3)
        Partial derivatives of :func:`cardan_rotation` with respect to theta_x,
        theta_y and theta_z [1/rad].
    """
    rx, ry, rz, drx, dry, drz = _rot_factors(theta)
    return drx @ ry @ rz, rx @ dry @ rz, rx @ ry @ drz


def cardan_rate_matrix(theta: Array) -> Array:
    """S(theta) with body-frame angular velocity omega = S theta_dot [rad/s].

    Parameters
    ----------
    theta : ndarray, shape (3,)
        Cardan XYZ angles [rad]; only theta_y and theta_z enter.

    Returns
    -------
    ndarray, shape (3, 3)
        Rate matrix S [-], mapping angle rates [rad/s] to the body-frame angular velocity [rad/s].
    """
    _, b, c = theta
    cb, sb, cc, sc = np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    return np.array([[cb * cc, sc, 0.0], [-cb * sc, cc, 0.0], [sb, 0.0, 1.0]])


def cardan_rate_matrix_dot(theta: Array, theta_dot: Array) -> Array:
    """dS/dt for the given angle rates.

    Parameters
    ----------
    theta : ndarray, shape (3,)
        Cardan XYZ angles [rad].
    theta_dot : ndarray, shape (3,)
        Their rates [rad/s].

    Returns
    -------
    ndarray, shape (3, 3)
        Time derivative of :func:`cardan_rate_matrix` [1/s].
    """
    _, b, c = theta
    _, bd, cd = theta_dot
    cb, sb, cc, sc = np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    return np.array([
        [-sb * cc * bd - cb * sc * cd, cc * cd, 0.0],
        [sb * sc * bd - cb * cc * cd, -sc * cd, 0.0],
        [cb * bd, 0.0, 0.0],
    ])


def body_mass_matrix(body: Body, theta: Array) -> Array:
    """6x6 mass matrix of one body in [r, theta] coordinates: diag(m I, S^T J S).

    One diagonal block of M in (3.4).

    Parameters
    ----------
    body : Body
        Mass [kg] and body-frame inertia tensor [kg m^2] of the body.
    theta : ndarray, shape (3,)
        Cardan XYZ angles of the body [rad].

    Returns
    -------
    ndarray, shape (6, 6)
        Mass matrix [kg, kg m^2], translational block first.
    """
    s = cardan_rate_matrix(theta)
    m = np.zeros((6, 6))
    m[:3, :3] = body.mass * np.eye(3)
    m[3:, 3:] = s.T @ body.inertia @ s
    return m


def body_velocity_forces(body: Body, theta: Array, theta_dot: Array) -> Array:
    """Velocity terms of one body, h = [0, S^T (J Sdot theta_dot + omega x J omega)].

    Parameters
    ----------
    body : Body
        Body whose inertia tensor J [kg m^2] is used.
    theta : ndarray, shape (3,)
        Cardan XYZ angles of the body [rad].
    theta_dot : ndarray, shape (3,)
        Their rates [rad/s].

    Returns
    -------
    ndarray, shape (6,)
        Generalised velocity forces [N, N m]; the translational part is zero.
    """
    s = cardan_rate_matrix(theta)
    omega = s @ theta_dot
    j = body.inertia
    h = np.zeros(6)
    h[3:] = s.T @ (j @ (cardan_rate_matrix_dot(theta, theta_dot) @ theta_dot) + np.cross(omega, j @ omega))
    return h


def _bodies(params: AvisParameters) -> tuple[Body, Body, Body, Body]:
    return params.floor, params.base, params.stage.body, params.compliant.body


def _offsets(params: AvisParameters) -> tuple[float, float]:
    """h_m - h_i and h_c - h_i [m]."""
    return params.stage.body.height - params.base.height, params.compliant.body.height - params.base.height


def constraints(params: AvisParameters, qa: Array) -> Array:
    """C(q) of (3.3), 12 equations (stage: position 3, angles 3; compliant mode: 3, 3).

    ``R_i^T (r_m - r_i) - [dx_m, 0, h_m - h_i]``, ``theta_m - theta_i``,
    ``R_i^T (r_c - r_i) - [0, 0, dz_c + h_c - h_i]``, ``theta_c - theta_i``.

    Parameters
    ----------
    params : AvisParameters
        System parameters; the body heights h_i, h_m, h_c [m] enter.
    qa : ndarray, shape (26,)
        Augmented coordinates (3.1) [m, rad].

    Returns
    -------
    ndarray, shape (12,)
        Constraint residuals [m, rad]; zero on the constraint manifold.
    """
    hm, hc = _offsets(params)
    r_i, th_i = qa[6:9], qa[9:12]
    rt = cardan_rotation(th_i).T
    return np.concatenate([
        rt @ (qa[12:15] - r_i) - np.array([qa[DXM], 0.0, hm]),
        qa[15:18] - th_i,
        rt @ (qa[18:21] - r_i) - np.array([0.0, 0.0, qa[DZC] + hc]),
        qa[21:24] - th_i,
    ])


def constraint_jacobian(params: AvisParameters, qa: Array) -> Array:
    """Phi_q = dC/dq, 12x26, analytic.

    The Jacobian of the constraints (3.3) used in (3.4).

    Parameters
    ----------
    params : AvisParameters
        System parameters (not used: the Jacobian does not depend on the heights).
    qa : ndarray, shape (26,)
        Augmented coordinates (3.1) [m, rad].

    Returns
    -------
    ndarray, shape (12, 26)
        Constraint Jacobian [-, m/rad in the columns of the base angles].
    """
    r_i, th_i = qa[6:9], qa[9:12]
    rt = cardan_rotation(th_i).T
    dr = cardan_rotation_derivatives(th_i)
    phi = np.zeros((12, 26))
    eye = np.eye(3)
    for row, col, aug, e in ((0, 12, DXM, _EX), (6, 18, DZC, _EZ)):
        u = qa[col:col + 3] - r_i
        phi[row:row + 3, col:col + 3] = rt
        phi[row:row + 3, 6:9] = -rt
        phi[row:row + 3, 9:12] = np.column_stack([d.T @ u for d in dr])
        phi[row:row + 3, aug] = -e
        phi[row + 3:row + 6, col + 3:col + 6] = eye
        phi[row + 3:row + 6, 9:12] = -eye
    return phi


def constraint_gamma(params: AvisParameters, qa: Array, va: Array) -> Array:
    """gamma = -(Phi_q qd)_q qd of (3.4), analytic (no explicit time dependence).

    With R_dot = R [omega]x and R_ddot|_{theta_dd=0} = R([omega]x^2 + [omega_dot]x),
    ``gamma = -(R_ddot^T u + 2 R_dot^T u_dot)`` for each position constraint,
    and zero for the angle constraints.

    Parameters
    ----------
    params : AvisParameters
        System parameters (not used).
    qa : ndarray, shape (26,)
        Augmented coordinates (3.1) [m, rad].
    va : ndarray, shape (26,)
        Augmented velocities [m/s, rad/s].

    Returns
    -------
    ndarray, shape (12,)
        Convective term gamma [m/s^2, rad/s^2].
    """
    r_i, th_i = qa[6:9], qa[9:12]
    rd_i, thd_i = va[6:9], va[9:12]
    rt = cardan_rotation(th_i).T
    omega = cardan_rate_matrix(th_i) @ thd_i
    omega_dot = cardan_rate_matrix_dot(th_i, thd_i) @ thd_i
    w = _skew(omega)
    rdot_t = -w @ rt
    rddot_t = (w @ w - _skew(omega_dot)) @ rt
    gamma = np.zeros(12)
    for row, col in ((0, 12), (6, 18)):
        u = qa[col:col + 3] - r_i
        ud = va[col:col + 3] - rd_i
        gamma[row:row + 3] = -(rddot_t @ u + 2.0 * rdot_t @ ud)
    return gamma


def absolute_coordinates(params: AvisParameters, q: Array, v: Array | None = None) -> tuple[Array, Array]:
    """The 26 augmented coordinates and velocities from the 14 independent ones.

    Solves C(q) = 0 for q^d (stage and compliant-mode poses) and
    ``Phi_qd qd^d = -Phi_qi qd^i`` for their velocities.

    Parameters
    ----------
    params : AvisParameters
        System parameters; the rest heights h_f, h_i, h_m, h_c [m] are added.
    q : ndarray, shape (14,)
        Independent coordinates (3.5), z_f and z_i measured from rest [m, rad].
    v : ndarray, shape (14,), optional
        Independent velocities [m/s, rad/s]; if omitted the velocities returned are zero.

    Returns
    -------
    qa : ndarray, shape (26,)
        Augmented coordinates (3.1), heights absolute in O [m, rad].
    va : ndarray, shape (26,)
        Augmented velocities [m/s, rad/s].
    """
    hm, hc = _offsets(params)
    qa = np.zeros(26)
    qa[INDEPENDENT] = q
    qa[8] += params.base.height
    qa[2] += params.floor.height
    r_i, th_i = qa[6:9], qa[9:12]
    rot = cardan_rotation(th_i)
    qa[12:15] = r_i + rot @ np.array([q[12], 0.0, hm])
    qa[15:18] = th_i
    qa[18:21] = r_i + rot @ np.array([0.0, 0.0, q[13] + hc])
    qa[21:24] = th_i
    va = np.zeros(26)
    if v is not None:
        va[INDEPENDENT] = v
        phi = constraint_jacobian(params, qa)
        va[DEPENDENT] = -np.linalg.solve(phi[:, DEPENDENT], phi[:, INDEPENDENT] @ v)
    return qa, va


def augmented_mass_matrix(params: AvisParameters, qa: Array) -> Array:
    """Block-diagonal 26x26 mass matrix M of (3.4); dx_m and dz_c carry no mass.

    Parameters
    ----------
    params : AvisParameters
        System parameters (masses [kg], inertia tensors [kg m^2]).
    qa : ndarray, shape (26,)
        Augmented coordinates (3.1) [m, rad]; the body angles enter.

    Returns
    -------
    ndarray, shape (26, 26)
        Mass matrix [kg, kg m^2].
    """
    m = np.zeros((26, 26))
    for k, body in enumerate(_bodies(params)):
        sl = slice(6 * k, 6 * k + 6)
        m[sl, sl] = body_mass_matrix(body, qa[6 * k + 3:6 * k + 6])
    return m


def augmented_applied_forces(params: AvisParameters, qa: Array, va: Array) -> Array:
    """Q_A of (3.4) without actuators: gravity minus the Cardan velocity terms (26).

    Parameters
    ----------
    params : AvisParameters
        System parameters (masses [kg], inertia tensors [kg m^2], gravity [m/s^2]).
    qa : ndarray, shape (26,)
        Augmented coordinates (3.1) [m, rad].
    va : ndarray, shape (26,)
        Augmented velocities [m/s, rad/s].

    Returns
    -------
    ndarray, shape (26,)
        Applied generalised forces [N, N m].
    """
    qf = np.zeros(26)
    for k, body in enumerate(_bodies(params)):
        sl = slice(6 * k, 6 * k + 6)
        qf[sl] -= body_velocity_forces(body, qa[6 * k + 3:6 * k + 6], va[6 * k + 3:6 * k + 6])
        qf[6 * k + 2] -= body.mass * params.gravity
    return qf


def _reduction(params: AvisParameters, q: Array, v: Array) -> tuple[Array, Array, Array, Array, Array]:
    qa, va = absolute_coordinates(params, q, v)
    m = augmented_mass_matrix(params, qa)
    phi = constraint_jacobian(params, qa)
    gamma = constraint_gamma(params, qa, va)
    qf = augmented_applied_forces(params, qa, va)
    return m, phi, gamma, qf, qa


def reduced_mass_matrix(params: AvisParameters, q: Array) -> Array:
    """M_hat of (3.10), 14x14, in the independent coordinates (3.5).

    ``M_hat = M^ii - M^id Phi_d^-1 Phi_i - Phi_i^T Phi_d^-T [M^di - M^dd Phi_d^-1 Phi_i]``.

    Parameters
    ----------
    params : AvisParameters
        System parameters.
    q : ndarray, shape (14,)
        Independent coordinates (3.5) [m, rad].

    Returns
    -------
    ndarray, shape (14, 14)
        Reduced mass matrix [kg, kg m, kg m^2].
    """
    qa, _ = absolute_coordinates(params, q)
    m = augmented_mass_matrix(params, qa)
    phi = constraint_jacobian(params, qa)
    d, i = DEPENDENT, INDEPENDENT
    phi_d, phi_i = phi[:, d], phi[:, i]
    x = np.linalg.solve(phi_d, phi_i)  # Phi_d^-1 Phi_i
    m_ii, m_id, m_di, m_dd = m[np.ix_(i, i)], m[np.ix_(i, d)], m[np.ix_(d, i)], m[np.ix_(d, d)]
    return m_ii - m_id @ x - x.T @ (m_di - m_dd @ x)


def reduced_forces(params: AvisParameters, q: Array, v: Array, tau: Array | None = None) -> Array:
    """Q_hat of (3.10): gravity, velocity terms and (optional) actuator forces, 14.

    ``Q_hat = Q^i - M^id Phi_d^-1 gamma - Phi_i^T Phi_d^-T [Q^d - M^dd Phi_d^-1 gamma]``.

    Parameters
    ----------
    params : AvisParameters
        System parameters.
    q : ndarray, shape (14,)
        Independent coordinates (3.5) [m, rad].
    v : ndarray, shape (14,)
        Independent velocities [m/s, rad/s].
    tau : ndarray, shape (14,), optional
        Generalised actuator forces on the independent coordinates [N, N m].

    Returns
    -------
    ndarray, shape (14,)
        Reduced generalised forces Q_hat [N, N m] (plus ``tau`` if given).
    """
    m, phi, gamma, qf, _ = _reduction(params, q, v)
    d, i = DEPENDENT, INDEPENDENT
    phi_d, phi_i = phi[:, d], phi[:, i]
    y = np.linalg.solve(phi_d, gamma)  # Phi_d^-1 gamma
    q_hat = qf[i] - m[np.ix_(i, d)] @ y - phi_i.T @ np.linalg.solve(phi_d.T, qf[d] - m[np.ix_(d, d)] @ y)
    return q_hat if tau is None else q_hat + tau


def reduced_stiffness_damping(params: AvisParameters) -> tuple[Array, Array]:
    """K_hat = K^ii and D_hat = D^ii of (3.10), 14x14.

    Parameters
    ----------
    params : AvisParameters
        System parameters (suspension, stage and compliant-mode springs and dampers).

    Returns
    -------
    K_hat : ndarray, shape (14, 14)
        Stiffness [N/m, N m/rad].
    D_hat : ndarray, shape (14, 14)
        Damping [N s/m, N m s/rad].
    """
    return stiffness_damping_matrices(params)


def reduced_forward_dynamics(params: AvisParameters, q: Array, v: Array, tau: Array,
                             floor_acc: Array) -> Array:
    """Accelerations of the 8 dynamic coordinates from the reduced form (3.9).

    The floor rows are dropped and the prescribed floor acceleration moved to
    the right-hand side: ``M_hat_dd a_d = [Q_hat - D_hat qd - K_hat q]_d - M_hat_df a_f``.

    Parameters
    ----------
    params : AvisParameters
        System parameters.
    q : ndarray, shape (14,)
        Independent coordinates (3.5) [m, rad].
    v : ndarray, shape (14,)
        Independent velocities [m/s, rad/s].
    tau : ndarray, shape (8,)
        Generalised actuator forces on the dynamic coordinates (base 6, dx_m, dz_c) [N, N m].
    floor_acc : ndarray, shape (6,)
        Prescribed floor acceleration [m/s^2, rad/s^2].

    Returns
    -------
    ndarray, shape (8,)
        Accelerations of the dynamic coordinates [m/s^2, rad/s^2].
    """
    m_hat = reduced_mass_matrix(params, q)
    k_hat, d_hat = reduced_stiffness_damping(params)
    tau14 = np.zeros(14)
    tau14[DYNAMIC] = tau
    rhs = reduced_forces(params, q, v, tau14) - d_hat @ v - k_hat @ q
    d = DYNAMIC
    return np.linalg.solve(m_hat[np.ix_(d, d)], rhs[d] - m_hat[np.ix_(d, FLOOR)] @ floor_acc)


def reduced_inverse_dynamics(params: AvisParameters, q: Array, v: Array, a: Array) -> Array:
    """Generalised forces for given accelerations from (3.9): M_hat a - Q_hat + D_hat qd + K_hat q.

    Parameters
    ----------
    params : AvisParameters
        System parameters.
    q : ndarray, shape (14,)
        Independent coordinates (3.5) [m, rad].
    v : ndarray, shape (14,)
        Independent velocities [m/s, rad/s].
    a : ndarray, shape (14,)
        Independent accelerations [m/s^2, rad/s^2].

    Returns
    -------
    ndarray, shape (14,)
        Generalised forces on the independent coordinates [N, N m], gravity included.
    """
    k_hat, d_hat = reduced_stiffness_damping(params)
    return reduced_mass_matrix(params, q) @ a - reduced_forces(params, q, v) + d_hat @ v + k_hat @ q


def kkt_forward_dynamics(params: AvisParameters, q: Array, v: Array, tau: Array, floor_acc: Array) -> Array:
    """Accelerations of the 8 dynamic coordinates from the full augmented system (3.4).

    Solves for all 26 accelerations and the 12 Lagrange multipliers at once,
    with the floor rows replaced by the prescription ``qdd_f = a_f`` (rheonomic
    floor)::

        [ M     Phi_q^T ] [ qdd    ]   [ Q_A - D qd - K q ]
        [ Phi_q    0    ] [ lambda ] = [ gamma            ]

    Parameters
    ----------
    params : AvisParameters
        System parameters.
    q : ndarray, shape (14,)
        Independent coordinates (3.5) [m, rad].
    v : ndarray, shape (14,)
        Independent velocities [m/s, rad/s].
    tau : ndarray, shape (8,)
        Generalised actuator forces on the dynamic coordinates (base 6, dx_m, dz_c) [N, N m].
    floor_acc : ndarray, shape (6,)
        Prescribed floor acceleration [m/s^2, rad/s^2].

    Returns
    -------
    ndarray, shape (8,)
        Accelerations of the dynamic coordinates [m/s^2, rad/s^2].
    """
    m, phi, gamma, qf, _ = _reduction(params, q, v)
    k_hat, d_hat = reduced_stiffness_damping(params)
    rhs_q = qf.copy()
    rhs_q[INDEPENDENT] += -k_hat @ q - d_hat @ v
    rhs_q[INDEPENDENT[DYNAMIC]] += tau
    kkt = np.zeros((38, 38))
    kkt[:26, :26] = m
    kkt[:26, 26:] = phi.T
    kkt[26:, :26] = phi
    kkt[0:6, :] = 0.0
    kkt[0:6, 0:6] = np.eye(6)
    rhs = np.concatenate([rhs_q, gamma])
    rhs[0:6] = floor_acc
    sol = np.linalg.solve(kkt, rhs)
    return sol[INDEPENDENT[DYNAMIC]]


def feedforward_forces(params: AvisParameters, q_f: Array, v_f: Array, a_f: Array,
                       stage: tuple[float, float, float], compliant: tuple[float, float, float] = (0.0, 0.0, 0.0)
                       ) -> Array:
    """Base actuator forces (3.11): the base held at zero while floor and stage move.

    Solves the reduced equations (3.9) for the generalised forces on the base
    coordinates with q_i = qd_i = qdd_i = 0 (the thesis's "reverse approach").

    Parameters
    ----------
    q_f, v_f, a_f : ndarray, shape (6,)
        Floor pose, velocity, acceleration [m, rad, /s, /s^2].
    stage : (dx_m, dxd_m, dxdd_m)
        Stage displacement and its derivatives [m, m/s, m/s^2].
    compliant : (dz_c, dzd_c, dzdd_c), optional
        Compliant-mode displacement and derivatives [m, m/s, m/s^2].

    Returns
    -------
    ndarray, shape (6,)
        [F_x, F_y, F_z, T_x, T_y, T_z] [N, N m], gravity included.
    """
    q = np.zeros(14)
    v = np.zeros(14)
    a = np.zeros(14)
    q[FLOOR], v[FLOOR], a[FLOOR] = q_f, v_f, a_f
    (q[12], v[12], a[12]), (q[13], v[13], a[13]) = stage, compliant
    return reduced_inverse_dynamics(params, q, v, a)[BASE]


FEEDFORWARD_SIGNALS: tuple[str, ...] = (
    *(f"{n}{d}" for d in ("", "'", "''") for n in ("x_f", "y_f", "z_f", "theta_fx", "theta_fy", "theta_fz")),
    "dx_m", "dx_m'", "dx_m''", "dz_c", "dz_c'", "dz_c''",
)
"""Names of the 24 signals of :func:`feedforward_linear_map` (' = d/dt)."""


def feedforward_linear_map(params: AvisParameters) -> tuple[Array, Array]:
    """(3.11) as a linear map: F = A s + F0 with s the 24 signals of ``FEEDFORWARD_SIGNALS``.

    With the base state at zero, :func:`feedforward_forces` is affine in the
    floor state, the stage motion and the compliant-mode motion (no products of
    them survive); the columns of ``A`` are its responses to unit signals and
    ``F0`` the constant (gravity) part.  The affinity is checked by the tests.

    Parameters
    ----------
    params : AvisParameters
        System parameters.

    Returns
    -------
    A : ndarray, shape (6, 24)
        Force per unit signal [N, N m per m, rad, m/s, rad/s, m/s^2, rad/s^2].
    F0 : ndarray, shape (6,)
        Constant part [N, N m] (gravity).
    """
    def ff(s: Array) -> Array:
        return feedforward_forces(params, s[0:6], s[6:12], s[12:18], tuple(s[18:21]), tuple(s[21:24]))

    f0 = ff(np.zeros(24))
    a = np.column_stack([ff(e) - f0 for e in np.eye(24)])
    return a, f0
