"""Compiled (numba) plant kernel: the 8-coordinate dynamics and a whole RK4 sample in one call.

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

import numba as nb
import numpy as np

__all__ = ["dynamics_into", "rk4_sample_into", "plant_sample_into", "acceleration_into", "pack_parameters"]


def pack_parameters(model) -> tuple[np.ndarray, ...]:
    """Arrays the kernel needs from an :class:`~avis_mb.model.AvisModel`."""
    p = model.params
    masses = np.array([p.base.mass, p.stage.body.mass, p.compliant.body.mass])
    inertias = np.stack([np.asarray(p.base.inertia), np.asarray(p.stage.body.inertia),
                         np.asarray(p.compliant.body.inertia)])
    offsets = np.array([p.stage.body.height - p.base.height, p.compliant.body.height - p.base.height, p.gravity])
    dyn = np.arange(6, 14)
    return (masses, inertias, offsets, np.ascontiguousarray(model.K[np.ix_(dyn, dyn)]),
            np.ascontiguousarray(model.D[np.ix_(dyn, dyn)]))


@nb.njit(cache=True)
def dynamics_into(q, v, tau, masses, inertias, offsets, K, D, out, M, h, w):  # pragma: no cover - compiled
    """Accelerations of the 8 dynamic coordinates, M a = tau - h - K q - D v, into ``out``.

    Floor terms enter through ``tau``; M (8, 8), h (8,), w (64,) are work arrays (no allocation).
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
    # rotational part, identical for the three bodies (same orientation): J_r = [0 | S | 0]
    for bidx in range(3):
        m = masses[bidx]
        I = inertias[bidx]
        # S^T I S into M[3:6, 3:6]; S columns: s0 = (S00, S10, S20), s1 = (S01, S11, 0), s2 = (0, 0, 1)
        for r in range(3):
            sr0 = S00 if r == 0 else (S01 if r == 1 else 0.0)
            sr1 = S10 if r == 0 else (S11 if r == 1 else 0.0)
            sr2 = S20 if r == 0 else (0.0 if r == 1 else 1.0)
            for col in range(3):
                sc0 = S00 if col == 0 else (S01 if col == 1 else 0.0)
                sc1 = S10 if col == 0 else (S11 if col == 1 else 0.0)
                sc2 = S20 if col == 0 else (0.0 if col == 1 else 1.0)
                t0 = I[0, 0] * sc0 + I[0, 1] * sc1 + I[0, 2] * sc2
                t1 = I[1, 0] * sc0 + I[1, 1] * sc1 + I[1, 2] * sc2
                t2 = I[2, 0] * sc0 + I[2, 1] * sc1 + I[2, 2] * sc2
                M[3 + r, 3 + col] += sr0 * t0 + sr1 * t1 + sr2 * t2
            # bias: S^T (I wdot + omega x I omega)
            Io0 = I[0, 0] * o0 + I[0, 1] * o1 + I[0, 2] * o2
            Io1 = I[1, 0] * o0 + I[1, 1] * o1 + I[1, 2] * o2
            Io2 = I[2, 0] * o0 + I[2, 1] * o1 + I[2, 2] * o2
            t0 = I[0, 0] * wd0 + I[0, 1] * wd1 + I[0, 2] * wd2 + (o1 * Io2 - o2 * Io1)
            t1 = I[1, 0] * wd0 + I[1, 1] * wd1 + I[1, 2] * wd2 + (o2 * Io0 - o0 * Io2)
            t2 = I[2, 0] * wd0 + I[2, 1] * wd1 + I[2, 2] * wd2 + (o0 * Io1 - o1 * Io0)
            h[3 + r] += sr0 * t0 + sr1 * t1 + sr2 * t2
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
        for i in range(8):
            for j in range(8):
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
    # right-hand side and Cholesky solve
    for i in range(8):
        s = tau[i] - h[i]
        for j in range(8):
            s -= K[i, j] * q[j] + D[i, j] * v[j]
        out[i] = s
    for j in range(8):
        s = M[j, j]
        for k in range(j):
            s -= M[j, k] * M[j, k]
        M[j, j] = np.sqrt(s)
        for i in range(j + 1, 8):
            s = M[i, j]
            for k in range(j):
                s -= M[i, k] * M[j, k]
            M[i, j] = s / M[j, j]
    for i in range(8):
        s = out[i]
        for k in range(i):
            s -= M[i, k] * out[k]
        out[i] = s / M[i, i]
    for i in range(7, -1, -1):
        s = out[i]
        for k in range(i + 1, 8):
            s -= M[k, i] * out[k]
        out[i] = s / M[i, i]


@nb.njit(cache=True)
def rk4_sample_into(x, gen, f0, f1, f2, v_cmd, kf, Rc, Lc, dt, substeps, masses, inertias, offsets, K, D,
                    work):  # pragma: no cover - compiled
    """Allocation-free RK4 over one sample, in place on ``x`` (22); ``work`` is a (5, 22) scratch array."""
    M = np.empty((8, 8))
    h = np.empty(8)
    w = np.empty(64)
    acc = np.empty(8)
    tau = np.empty(8)
    for sub in range(substeps):
        for stage in range(4):
            xs = work[4]
            if stage == 0:
                for i in range(22):
                    xs[i] = x[i]
                s = sub * dt
            else:
                fac = dt if stage == 3 else 0.5 * dt
                for i in range(22):
                    xs[i] = x[i] + fac * work[stage - 1, i]
                s = sub * dt + fac
            for i in range(8):
                tau[i] = gen[i] + f0[i] + s * (f1[i] + s * f2[i])
            for i in range(6):
                tau[i] += kf * xs[16 + i]
            dynamics_into(xs[:8], xs[8:16], tau, masses, inertias, offsets, K, D, acc, M, h, w)
            k = work[stage]
            for i in range(8):
                k[i] = xs[8 + i]
                k[8 + i] = acc[i]
            for i in range(6):
                k[16 + i] = (v_cmd[i] - Rc * xs[16 + i]) / Lc
        for i in range(22):
            x[i] += (dt / 6.0) * (work[0, i] + 2.0 * (work[1, i] + work[2, i]) + work[3, i])


@nb.njit(cache=True)
def floor_forces_into(floor, Kdf, Ddf, f):  # pragma: no cover - compiled
    """Suspension forces of the floor motion over a sample, f(s) = f[0] + s (f[1] + s f[2]).

    ``floor`` (3, 6) holds the floor pose, velocity and acceleration at the
    start of the sample (second-order Taylor expansion inside it).
    """
    for i in range(8):
        s0, s1, s2 = 0.0, 0.0, 0.0
        for j in range(6):
            s0 -= Kdf[i, j] * floor[0, j] + Ddf[i, j] * floor[1, j]
            s1 -= Kdf[i, j] * floor[1, j] + Ddf[i, j] * floor[2, j]
            s2 -= 0.5 * Kdf[i, j] * floor[2, j]
        f[0, i], f[1, i], f[2, i] = s0, s1, s2


@nb.njit(cache=True)
def plant_sample_into(x, floor, wrench, volts, current, c, masses, inertias, offsets, K, D, Kdf, Ddf, f, v_cmd,
                      gen, work):  # pragma: no cover - compiled
    """One controller sample of the plant: command hold with limits, floor forces, RK4, floor advance.

    ``c`` = [k_f, R, L, k_f,m, voltage limit, current limit, dt, substeps, 1/fs].
    The held (clipped) voltages go to ``v_cmd``, the held generalised forces
    (wrench, stage force, 0) to ``gen``; returns True when a command was clipped.
    """
    lim = c[4]
    clipped = False
    for i in range(6):
        u = volts[i]
        if u > lim:
            u, clipped = lim, True
        elif u < -lim:
            u, clipped = -lim, True
        v_cmd[i] = u
    i_cmd = current
    if i_cmd > c[5]:
        i_cmd, clipped = c[5], True
    elif i_cmd < -c[5]:
        i_cmd, clipped = -c[5], True
    for i in range(6):
        gen[i] = wrench[i]
    gen[6], gen[7] = c[3] * i_cmd, 0.0
    floor_forces_into(floor, Kdf, Ddf, f)
    rk4_sample_into(x, gen, f[0], f[1], f[2], v_cmd, c[0], c[1], c[2], c[6], int(c[7]), masses, inertias, offsets,
                    K, D, work)
    ts = c[8]
    for j in range(6):
        floor[0, j] += floor[1, j] * ts + 0.5 * floor[2, j] * ts * ts
        floor[1, j] += floor[2, j] * ts
    return clipped


@nb.njit(cache=True)
def acceleration_into(x, floor, wrench, stage_force, kf, masses, inertias, offsets, K, D, Kdf, Ddf, f, out, M, h,
                      w, tau):  # pragma: no cover - compiled
    """Accelerations of the 8 dynamic coordinates at state ``x``, the floor state and the held forces."""
    floor_forces_into(floor, Kdf, Ddf, f)
    for i in range(6):
        tau[i] = kf * x[16 + i] + wrench[i] + f[0, i]
    tau[6], tau[7] = stage_force + f[0, 6], f[0, 7]
    dynamics_into(x[:8], x[8:16], tau, masses, inertias, offsets, K, D, out, M, h, w)
