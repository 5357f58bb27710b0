"""Compiled (numba) kernels of the extended and nonlinear base feedforward.

They evaluate the base rows of the base subtree's inverse dynamics,
``tau_b = M_bs r'' + h_b(q, v)`` with the base's own acceleration zero and
the compliant mode at rest, from the closed-form equations of motion of
:mod:`avis_mb.model.kernel` (the same ones the plant integrates, checked
against Pinocchio there).  Time derivatives along the motion and the
Jacobian columns come from complex-step differentiation: with
``q + i eps q'``, ``v + i eps v'``, ``a + i eps a'`` one evaluation gives
tau in its real part and d tau / dt = Im / eps exactly (no subtraction, so
no step-size trade-off; eps = 1e-20).  The Pinocchio forms in
:mod:`controllers.feedforward` (RNEA and its analytic derivatives) are the
reference they are tested against.
"""

from __future__ import annotations

import numpy as np

from avis_mb.model.jit import kernel
from avis_mb.model.kernel import mass_bias_into
from avis_mb.model.layout import FF_WORK, PARAMETERS

__all__ = ["CW_SIZE", "subtree_tau_rate", "nonlinear_voltage", "stage_jacobian"]

EPS = 1e-20
CW_SIZE = FF_WORK.size  # complex work: q, v, a (8 each), M (64), h (8), w (64)
(_Q0, _Q1), (_V0, _V1), (_A0, _A1), (_MM0, _MM1), (_H0, _H1), (_W0, _W1) = (
    (field.offset, field.stop) for field in FF_WORK)
_SH_M = FF_WORK["M"].shape
(_M0, _M1), (_I0, _I1), (_O0, _O1) = (
    (PARAMETERS[n].offset, PARAMETERS[n].stop) for n in ("masses", "inertias", "offsets"))
_SH_I = PARAMETERS["inertias"].shape


@kernel
def _evaluate(P, cw):  # pragma: no cover - compiled
    """h and row 6 of M (the base-stage coupling) at the coordinates in cw."""
    masses, inertias, offsets = P[_M0:_M1], P[_I0:_I1].reshape(_SH_I), P[_O0:_O1]
    M, h = cw[_MM0:_MM1].reshape(_SH_M), cw[_H0:_H1]
    mass_bias_into(cw[_Q0:_Q1], cw[_V0:_V1], masses, inertias, offsets, M, h, cw[_W0:_W1], 6)
    return M, h


@kernel
def subtree_tau_rate(P, q_b, v_b, a_b, r0, r1, r2, r3, tau, rate, cw):  # pragma: no cover - compiled
    """Base rows of tau(q, v, a) and of d tau / dt along the motion, into ``tau`` and ``rate`` (6 each).

    q = [q_b, r0, 0], v = [v_b, r1, 0], a = [0, r2, 0] (base acceleration zero: the feedforward
    condition); the motion's rates are q' = v, v' = [a_b, r2, 0], a' = [0, r3, 0].  P is the
    parameter buffer of :func:`avis_mb.model.kernel.pack_parameters`, cw complex work (CW_SIZE).
    """
    q, v, a = cw[_Q0:_Q1], cw[_V0:_V1], cw[_A0:_A1]
    for i in range(6):
        q[i] = q_b[i] + 1j * EPS * v_b[i]
        v[i] = v_b[i] + 1j * EPS * a_b[i]
        a[i] = 0.0
    q[6], v[6], a[6] = r0 + 1j * EPS * r1, r1 + 1j * EPS * r2, r2 + 1j * EPS * r3
    q[7], v[7], a[7] = 0.0, 0.0, 0.0
    M, h = _evaluate(P, cw)
    a6 = a[6]
    for i in range(6):
        t = h[i] + M[6, i] * a6  # lower triangle: M[6, i] = M[i, 6]
        tau[i] = t.real
        rate[i] = t.imag / EPS


@kernel
def nonlinear_voltage(P, g, q_f, v_f, a_f, r, q_b, v_b, a_b, cw, rw, out):  # pragma: no cover - compiled
    """V = (R / k_f) (F - F_0) + (L / k_f) d(F - F_0)/dt of the nonlinear feedforward, into ``out`` (6).

    F - F_0 = tau_b(stage on r) - tau_b(stage at 0) - K_s q_f - D_s v_f at the base estimate
    (q_b, v_b) with the measured base acceleration a_b for the rate; ``g`` = [R/k_f, L/k_f, k_s (6),
    d_s (6)], ``r`` = [r, r', r'', r'''], ``rw`` real work (24).  Returns False (``out`` untouched)
    when the result is not finite.
    """
    t1, rate1, t0, rate0 = rw[0:6], rw[6:12], rw[12:18], rw[18:24]
    subtree_tau_rate(P, q_b, v_b, a_b, r[0], r[1], r[2], r[3], t1, rate1, cw)
    subtree_tau_rate(P, q_b, v_b, a_b, 0.0, 0.0, 0.0, 0.0, t0, rate0, cw)
    r_kf, l_kf = g[0], g[1]
    s = 0.0
    for i in range(6):
        k, c = g[2 + i], g[8 + i]
        force = t1[i] - t0[i] - k * q_f[i] - c * v_f[i]
        force_rate = rate1[i] - rate0[i] - k * v_f[i] - c * a_f[i]
        rw[i] = r_kf * force + l_kf * force_rate
        s += rw[i]
    if not np.isfinite(s):
        return False
    for i in range(6):
        out[i] = rw[i]
    return True


@kernel
def stage_jacobian(P, q_b, v_b, J, cw):  # pragma: no cover - compiled
    """d tau_b / d(r, r', r'') at the base state (q_b, v_b) and the stage at rest, into J (6, 3).

    Columns: d tau_b / d q_s and d tau_b / d v_s by complex steps, and M_bs.
    """
    q, v, a = cw[_Q0:_Q1], cw[_V0:_V1], cw[_A0:_A1]
    for col in range(2):
        for i in range(6):
            q[i], v[i], a[i] = q_b[i], v_b[i], 0.0
        q[6], v[6], a[6], q[7], v[7], a[7] = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        if col == 0:
            q[6] = 1j * EPS
        else:
            v[6] = 1j * EPS
        M, h = _evaluate(P, cw)
        for i in range(6):
            J[i, col] = h[i].imag / EPS
            if col == 0:
                J[i, 2] = M[6, i].real
