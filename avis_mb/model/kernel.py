"""Compiled (numba) twin of the model's equations: the 8-coordinate dynamics and an RK4 sample.

The same equations of motion as the Pinocchio model, written for this tree in
closed form: the base (pose r, Cardan angles theta, rotation R = Rx Ry Rz,
body angular velocity omega = S(theta) theta_dot) carries the stage at
p_m = [dx_m, 0, h_m - h_i] and the compliant mode at p_c = [0, 0, h_c - h_i + dz_c]
in its frame.  For each body b, with Jacobians

    J_t,b = [ I_3 | -R [p_b]x S | R dp_b/d(dx_m, dz_c) ],   J_r = [ 0 | S | 0 ],

the mass matrix is sum_b m_b J_t^T J_t + J_r^T I_b J_r and the bias forces are
sum_b J_t^T m_b (R (omega x (omega x p_b) + 2 omega x p_b' + omega_dot_b x p_b) + g e_z)
+ J_r^T (I_b omega_dot_b + omega x I_b omega), with omega_dot_b = S' theta_dot.
Checked against Pinocchio in the tests (1e-12); Pinocchio stays the reference
model (``Plant(backend="pinocchio")``).  Everything is written out in scalar loops so that a
sample allocates nothing.
"""

from __future__ import annotations

import numpy as np

from avis_mb.model.jit import kernel
from avis_mb.model.layout import PARAMETERS

__all__ = ["mass_bias_into", "dynamics_into", "rk4_sample_into", "floor_forces_into", "pack_parameters",
           "parameter_views", "P_SIZE", "P_RESISTANCE"]


# Two contiguous buffers carry a plant through a sample, so that a compiled call takes few arguments
# (numba's dispatch costs about 0.1 us per argument).  Parameters P: masses (3), inertias (3, 3, 3),
# offsets [h_m - h_i, h_c - h_i, g], K_dd (8, 8), D_dd (8, 8), K_df (8, 6), D_df (8, 6), constants
# [k_f, R, L, k_f,m, voltage limit, current limit, dt, substeps, 1/fs]: the layout
# :data:`avis_mb.model.layout.PARAMETERS`, whose offsets are compile-time constants here.
P_SIZE = PARAMETERS.size
P_RESISTANCE = PARAMETERS.offset("resistance")  # where R sits in P
(_M0, _M1), (_I0, _I1), (_O0, _O1), (_KDD0, _KDD1), (_DDD0, _DDD1), (_KDF0, _KDF1), (_DDF0, _DDF1) = (
    (PARAMETERS[n].offset, PARAMETERS[n].stop)
    for n in ("masses", "inertias", "offsets", "K_dd", "D_dd", "K_df", "D_df"))
_I_SHAPE, _KDD_SHAPE, _KDF_SHAPE = PARAMETERS["inertias"].shape, PARAMETERS["K_dd"].shape, PARAMETERS["K_df"].shape
_C0, _C1 = PARAMETERS.offset("k_f"), PARAMETERS["sample_time"].stop  # the constants, contiguous


def pack_parameters(model, fs_hz: float | None = None, substeps: int = 1) -> np.ndarray:
    """The parameter buffer P of an :class:`~avis_mb.model.multibody.AvisModel` (layout above).

    Parameters
    ----------
    model : AvisModel
        The model whose parameters and suspension matrices K, D fill the buffer.
    fs_hz : float, optional
        Sample rate [Hz]; default the model's ``io.fs_hz``.
    substeps : int
        RK4 steps per sample.

    Returns
    -------
    ndarray, shape (P_SIZE,)
        P in the layout :data:`avis_mb.model.layout.PARAMETERS`.
    """
    p = model.params
    fs_hz = p.io.fs_hz if fs_hz is None else fs_hz
    dyn, fl = np.arange(6, 14), np.arange(0, 6)
    values = {
        "masses": [p.base.mass, p.stage.body.mass, p.compliant.body.mass],
        "inertias": np.stack([np.asarray(p.base.inertia), np.asarray(p.stage.body.inertia),
                              np.asarray(p.compliant.body.inertia)]),
        "offsets": [p.stage.body.height - p.base.height, p.compliant.body.height - p.base.height, p.gravity],
        "K_dd": model.K[np.ix_(dyn, dyn)], "D_dd": model.D[np.ix_(dyn, dyn)],
        "K_df": model.K[np.ix_(dyn, fl)], "D_df": model.D[np.ix_(dyn, fl)],
        "k_f": p.vcm.force_constant, "resistance": p.vcm.resistance, "inductance": p.vcm.inductance,
        "k_f_stage": p.stage.force_constant, "voltage_limit": p.vcm.voltage_limit,
        "current_limit": p.stage.current_limit, "dt": 1.0 / (fs_hz * substeps), "substeps": float(substeps),
        "sample_time": 1.0 / fs_hz,
    }
    out = np.empty(P_SIZE)
    for field in PARAMETERS:
        value = np.asarray(values[field.name], dtype=float)
        if value.shape != field.shape:
            raise AssertionError(f"parameter {field.name}: shape {value.shape}, layout {field.shape}")
        out[field.slice] = np.ravel(value)
    return out


@kernel(inline="always")  # inlined into its callers: one compilation less per caller
def parameter_views(P):  # pragma: no cover - compiled
    """(masses, inertias, offsets, K_dd, D_dd, K_df, D_df, constants) as views into P.

    Parameters
    ----------
    P : ndarray, shape (P_SIZE,)
        A parameter buffer of :func:`pack_parameters`.

    Returns
    -------
    tuple of ndarray
        Views of shapes (3,), (3, 3, 3), (3,), (8, 8), (8, 8), (8, 6), (8, 6), (9,).
    """
    return (P[_M0:_M1], P[_I0:_I1].reshape(_I_SHAPE), P[_O0:_O1], P[_KDD0:_KDD1].reshape(_KDD_SHAPE),
            P[_DDD0:_DDD1].reshape(_KDD_SHAPE), P[_KDF0:_KDF1].reshape(_KDF_SHAPE), P[_DDF0:_DDF1].reshape(_KDF_SHAPE),
            P[_C0:_C1])


@kernel(inline="always")  # inlined into the dynamics and the feedforward kernels
def mass_bias_into(q, v, masses, inertias, offsets, M, h, w, mass_row=-1):  # pragma: no cover - compiled
    """Rigid-body mass matrix (lower triangle) and bias forces h (gravity and velocity terms) into M, h.

    No springs or dampers: ``tau = M a + h`` is the inverse dynamics of the base subtree.  Written
    with arithmetic, cos and sin only, so it also runs on complex arrays (complex-step derivatives).

    Parameters
    ----------
    q, v : ndarray, shape (8,)
        Coordinates and velocities of the dynamic coordinates (real or complex).
    masses, inertias, offsets : ndarray
        Views of P (:func:`parameter_views`): (3,), (3, 3, 3), (3,).
    M : ndarray, shape (8, 8)
        Out: the mass matrix, lower triangle (zeroed first).
    h : ndarray, shape (8,)
        Out: the bias forces.
    w : ndarray, shape (64,)
        Work.
    mass_row : int
        6 or 7: form only that row of M (the stage's or the compliant mode's coupling, all the
        feedforward needs); -1: the whole lower triangle.
    """
    a, b, c = q[3], q[4], q[5]
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    R00, R01, R02 = cb * cc, -cb * sc, sb
    R10, R11, R12 = ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb
    R20, R21, R22 = sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb
    S00, S01, S10, S11, S20 = cb * cc, sc, -cb * sc, cc, sb
    bd, cd = v[4], v[5]
    ad = v[3]
    # omega = S thd, wdot = Sdot thd
    o0 = S00 * ad + S01 * bd
    o1 = S10 * ad + S11 * bd
    o2 = S20 * ad + cd
    d00 = -sb * cc * bd - cb * sc * cd
    d01 = cc * cd
    d10 = sb * sc * bd - cb * cc * cd
    d11 = -sc * cd
    d20 = cb * bd
    wd0 = d00 * ad + d01 * bd
    wd1 = d10 * ad + d11 * bd
    wd2 = d20 * ad
    g = offsets[2]
    for i in range(8):
        h[i] = 0.0
        for j in range(8):
            M[i, j] = 0.0
    # rotational part: J_r = [0 | S | 0] for every body (same orientation), so it needs only the summed
    # inertia I: S^T I S into M[3:6, 3:6] and S^T (I wdot + omega x I omega) into h[3:6]
    I00 = inertias[0, 0, 0] + inertias[1, 0, 0] + inertias[2, 0, 0]
    I01 = inertias[0, 0, 1] + inertias[1, 0, 1] + inertias[2, 0, 1]
    I02 = inertias[0, 0, 2] + inertias[1, 0, 2] + inertias[2, 0, 2]
    I11 = inertias[0, 1, 1] + inertias[1, 1, 1] + inertias[2, 1, 1]
    I12 = inertias[0, 1, 2] + inertias[1, 1, 2] + inertias[2, 1, 2]
    I22 = inertias[0, 2, 2] + inertias[1, 2, 2] + inertias[2, 2, 2]
    # I S, columns s0 = (S00, S10, S20), s1 = (S01, S11, 0), s2 = (0, 0, 1)
    a00 = I00 * S00 + I01 * S10 + I02 * S20
    a10 = I01 * S00 + I11 * S10 + I12 * S20
    a20 = I02 * S00 + I12 * S10 + I22 * S20
    a01 = I00 * S01 + I01 * S11
    a11 = I01 * S01 + I11 * S11
    a21 = I02 * S01 + I12 * S11
    if mass_row < 0:
        M[3, 3] = S00 * a00 + S10 * a10 + S20 * a20
        M[4, 3] = S01 * a00 + S11 * a10
        M[4, 4] = S01 * a01 + S11 * a11
        M[5, 3] = a20
        M[5, 4] = a21
        M[5, 5] = I22
    Io0 = I00 * o0 + I01 * o1 + I02 * o2
    Io1 = I01 * o0 + I11 * o1 + I12 * o2
    Io2 = I02 * o0 + I12 * o1 + I22 * o2
    t0 = I00 * wd0 + I01 * wd1 + I02 * wd2 + (o1 * Io2 - o2 * Io1)
    t1 = I01 * wd0 + I11 * wd1 + I12 * wd2 + (o2 * Io0 - o0 * Io2)
    t2 = I02 * wd0 + I12 * wd1 + I22 * wd2 + (o0 * Io1 - o1 * Io0)
    h[3] = S00 * t0 + S10 * t1 + S20 * t2
    h[4] = S01 * t0 + S11 * t1
    h[5] = t2
    # translational part of the base itself (at the base frame origin): J_t = [I_3 | 0 | 0], bias g e_z
    if mass_row < 0:
        M[0, 0] += masses[0]
        M[1, 1] += masses[0]
        M[2, 2] += masses[0]
    h[2] += masses[0] * g
    for bidx in range(1, 3):
        m = masses[bidx]
        # translational part: position p in the base frame, its rate pd, extra column e (base frame axis)
        p0, p1, p2 = 0.0, 0.0, 0.0
        pd0, pd2 = 0.0, 0.0
        extra = -1
        if bidx == 1:
            p0, p2 = q[6], offsets[0]
            pd0 = v[6]
            extra = 6
        elif bidx == 2:
            p2 = offsets[1] + q[7]
            pd2 = v[7]
            extra = 7
        # Jt columns: 0..2 identity; 3..5: -R [p]x S; extra: R e_x or R e_z.  Build Jt (3 x 8) in w.
        for k in range(24):
            w[k] = 0.0
        w[0 * 8 + 0] = 1.0
        w[1 * 8 + 1] = 1.0
        w[2 * 8 + 2] = 1.0
        for col in range(3):
            sc0 = S00 if col == 0 else (S01 if col == 1 else 0.0)
            sc1 = S10 if col == 0 else (S11 if col == 1 else 0.0)
            sc2 = S20 if col == 0 else (0.0 if col == 1 else 1.0)
            # [p]x s = p x s
            x0 = p1 * sc2 - p2 * sc1
            x1 = p2 * sc0 - p0 * sc2
            x2 = p0 * sc1 - p1 * sc0
            w[0 * 8 + 3 + col] = -(R00 * x0 + R01 * x1 + R02 * x2)
            w[1 * 8 + 3 + col] = -(R10 * x0 + R11 * x1 + R12 * x2)
            w[2 * 8 + 3 + col] = -(R20 * x0 + R21 * x1 + R22 * x2)
        if extra == 6:
            w[0 * 8 + 6], w[1 * 8 + 6], w[2 * 8 + 6] = R00, R10, R20
        elif extra == 7:
            w[0 * 8 + 7], w[1 * 8 + 7], w[2 * 8 + 7] = R02, R12, R22
        for i in range(0 if mass_row < 0 else mass_row, 8 if mass_row < 0 else mass_row + 1):
            for j in range(i + 1):  # lower triangle: all the Cholesky solve reads
                M[i, j] += m * (w[i] * w[j] + w[8 + i] * w[8 + j] + w[16 + i] * w[16 + j])
        # bias acceleration in the base frame: omega x (omega x p) + 2 omega x pd + wdot x p
        wp0 = o1 * p2 - o2 * p1
        wp1 = o2 * p0 - o0 * p2
        wp2 = o0 * p1 - o1 * p0
        b0 = (o1 * wp2 - o2 * wp1) + 2.0 * (-o2 * 0.0 + o1 * pd2 - 0.0) + (wd1 * p2 - wd2 * p1)
        b1 = (o2 * wp0 - o0 * wp2) + 2.0 * (o2 * pd0 - o0 * pd2) + (wd2 * p0 - wd0 * p2)
        b2 = (o0 * wp1 - o1 * wp0) + 2.0 * (-o1 * pd0) + (wd0 * p1 - wd1 * p0)
        A0 = R00 * b0 + R01 * b1 + R02 * b2
        A1 = R10 * b0 + R11 * b1 + R12 * b2
        A2 = R20 * b0 + R21 * b1 + R22 * b2 + g
        for i in range(8):
            h[i] += m * (w[i] * A0 + w[8 + i] * A1 + w[16 + i] * A2)


@kernel(inline="always")  # inlined into RK4 and the sensors: 15 % less per sample
def dynamics_into(q, v, tau, masses, inertias, offsets, K, D, out, M, h, w):  # pragma: no cover - compiled
    """Accelerations of the 8 dynamic coordinates, M a = tau - h - K q - D v, into ``out``.

    Only the lower triangle of M is formed (and overwritten by its Cholesky factor L, with
    1 / L_jj on the diagonal); nothing is allocated.

    Parameters
    ----------
    q, v : ndarray, shape (8,)
        Coordinates and velocities.
    tau : ndarray, shape (8,)
        Generalised forces, the floor's terms included.
    masses, inertias, offsets : ndarray
        Views of P (:func:`parameter_views`).
    K, D : ndarray, shape (8, 8)
        Suspension stiffness and damping of the dynamic coordinates.
    out : ndarray, shape (8,)
        Out: the accelerations.
    M, h, w : ndarray, shapes (8, 8), (8,), (64,)
        Work.
    """
    mass_bias_into(q, v, masses, inertias, offsets, M, h, w)
    # right-hand side and Cholesky solve
    for i in range(8):
        s = tau[i] - h[i]
        for j in range(8):
            s -= K[i, j] * q[j] + D[i, j] * v[j]
        out[i] = s
    # the diagonal holds 1 / L_jj: one division per column instead of one per entry and substitution
    for j in range(8):
        s = M[j, j]
        for k in range(j):
            s -= M[j, k] * M[j, k]
        inv = 1.0 / np.sqrt(s)
        M[j, j] = inv
        for i in range(j + 1, 8):
            s = M[i, j]
            for k in range(j):
                s -= M[i, k] * M[j, k]
            M[i, j] = s * inv
    for i in range(8):
        s = out[i]
        for k in range(i):
            s -= M[i, k] * out[k]
        out[i] = s * M[i, i]
    for i in range(7, -1, -1):
        s = out[i]
        for k in range(i + 1, 8):
            s -= M[k, i] * out[k]
        out[i] = s * M[i, i]


@kernel
def rk4_sample_into(x, gen, f0, f1, f2, v_cmd, kf, Rc, Lc, dt, substeps, masses, inertias, offsets, K, D,
                    work, acc, M, h, w, tau):  # pragma: no cover - compiled
    """One sample in place on ``x`` (22): classical RK4 on the mechanics, the VCM currents exactly.

    The currents obey the linear L di/dt + R i = V with V held, so within a step
    i(s) = V/R + (i_0 - V/R) exp(-s R / L) exactly; RK4 evaluates the mechanics with
    these currents at its stage times.

    Parameters
    ----------
    x : ndarray, shape (22,)
        State [q (8), v (8), VCM currents (6)], advanced in place.
    gen : ndarray, shape (8,)
        Held generalised forces (wrench, stage force, 0).
    f0, f1, f2 : ndarray, shape (8,)
        Floor forces over the sample, f(s) = f0 + s (f1 + s f2) (:func:`floor_forces_into`).
    v_cmd : ndarray, shape (6,)
        Held VCM voltages.
    kf, Rc, Lc : float
        VCM force constant, resistance, inductance.
    dt : float
        RK4 step [s].
    substeps : int
        RK4 steps in the sample.
    masses, inertias, offsets : ndarray
        Views of P (:func:`parameter_views`).
    K, D : ndarray, shape (8, 8)
        Suspension stiffness and damping of the dynamic coordinates.
    work, acc, M, h, w, tau : ndarray, shapes (5, 22), (8,), (8, 8), (8,), (64,), (8,)
        Scratch.
    """
    e_half, e_full = np.exp(-0.5 * dt * Rc / Lc), np.exp(-dt * Rc / Lc)
    for sub in range(substeps):
        for stage in range(4):
            xs = work[4]
            decay = 1.0 if stage == 0 else (e_full if stage == 3 else e_half)
            if stage == 0:
                for i in range(16):
                    xs[i] = x[i]
                s = sub * dt
            else:
                fac = dt if stage == 3 else 0.5 * dt
                for i in range(16):
                    xs[i] = x[i] + fac * work[stage - 1, i]
                s = sub * dt + fac
            for i in range(6):
                i_ss = v_cmd[i] / Rc
                xs[16 + i] = i_ss + (x[16 + i] - i_ss) * decay
            for i in range(8):
                tau[i] = gen[i] + f0[i] + s * (f1[i] + s * f2[i])
            for i in range(6):
                tau[i] += kf * xs[16 + i]
            dynamics_into(xs[:8], xs[8:16], tau, masses, inertias, offsets, K, D, acc, M, h, w)
            k = work[stage]
            for i in range(8):
                k[i] = xs[8 + i]
                k[8 + i] = acc[i]
        for i in range(16):
            x[i] += (dt / 6.0) * (work[0, i] + 2.0 * (work[1, i] + work[2, i]) + work[3, i])
        for i in range(6):
            i_ss = v_cmd[i] / Rc
            x[16 + i] = i_ss + (x[16 + i] - i_ss) * e_full


@kernel(inline="always")  # inlined into its callers: one compilation less per caller
def floor_forces_into(floor, Kdf, Ddf, f):  # pragma: no cover - compiled
    """Suspension forces of the floor motion over a sample, f(s) = f[0] + s (f[1] + s f[2]).

    Parameters
    ----------
    floor : ndarray, shape (3, 6)
        Floor pose, velocity and acceleration at the start of the sample (second-order Taylor
        expansion inside it).
    Kdf, Ddf : ndarray, shape (8, 6)
        Suspension stiffness and damping between the dynamic and the floor coordinates.
    f : ndarray, shape (3, 8)
        Out: the coefficients f[0], f[1], f[2].
    """
    for i in range(8):
        s0, s1, s2 = 0.0, 0.0, 0.0
        for j in range(6):
            s0 -= Kdf[i, j] * floor[0, j] + Ddf[i, j] * floor[1, j]
            s1 -= Kdf[i, j] * floor[1, j] + Ddf[i, j] * floor[2, j]
            s2 -= 0.5 * Kdf[i, j] * floor[2, j]
        f[0, i], f[1, i], f[2, i] = s0, s1, s2
