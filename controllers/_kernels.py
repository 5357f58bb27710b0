"""Compiled per-sample kernels (numba) for the blocks whose numpy form is dominated by call overhead.

Each kernel does exactly the arithmetic of the numpy expression it replaces,
with no allocation; :func:`avis_mb.model.jit.kernel` caches the compiled code,
keyed on the sources it depends on.  The nonlinear base feedforward is compiled
only where it runs: :func:`controller_core_step` (skyhook, linear and extended
feedforward) does not call it, :func:`controller_core_nl_step` does, and both
share the linear part (:func:`controller_linear_part`).
"""

from __future__ import annotations

import numpy as np

from avis_mb.model.jit import kernel
from avis_mb.model.layout import (BASE_ERROR_BANK, BASE_ERROR_IN, CONTROLLER_BANK, CONTROLLER_IN, CONTROLLER_OUT, PSI,
                                  fekf_block, fekf_block_terms)

from ._ff_kernel import nonlinear_voltage

__all__ = ["fekf_block_layout", "fekf_block_update", "fekf_block_run", "base_error_step", "state_space_step",
           "subtract_prediction",
           "filter_bank_step", "controller_linear_part", "controller_core_step", "controller_core_nl_step"]

# offsets of the block law's arrays as multiples of (m p^2, m p, m): compile-time constants of the kernel
(_FK_W, _FK_WB, _FK_LO, _FK_HI, _FK_Q, _FK_DECAY, _FK_WP, _FK_PPHI, _FK_R, _FK_S, _FK_SIZE) = (
    fekf_block_terms(n) for n in ("W", "W_before", "lo", "hi", "Q", "decay", "W_prior", "pphi", "R", "s", "size"))
assert fekf_block_terms("P") == (0, 0, 0)  # P first: the kernel takes S[0:m p^2]

# the controller core's buffers (avis_mb.model.layout): compile-time constants of the kernels below
_U_ERR, _U_BASE, _U_FLOOR = (CONTROLLER_IN.offset(n) for n in ("error", "base_acc", "floor_acc"))
_Y_PID, _Y_VEL, _Y_FV, _Y_FQ, _Y_BV, _Y_BQ = (
    CONTROLLER_BANK.offset(n) for n in ("pid", "velocity", "floor_v", "floor_q", "base_v", "base_q"))
_O_V, _O_I, _O_PID, _O_PSI, _O_NL = (
    CONTROLLER_OUT.offset(n) for n in ("volts", "stage_current", "pid_current", "psi", "nonlinear_ff"))
_E_PSI, _E_NL = CONTROLLER_OUT["psi"].stop, CONTROLLER_OUT["nonlinear_ff"].stop
_P_A, _P_V, _P_Q, _P_R3, _P_R2, _P_R1, _P_R0 = (PSI.offset(n) for n in ("a_f", "v_f", "q_f", "r3", "r2", "r1", "r0"))
_N_PSI = PSI.size
# the base adaptation's bank: input [a_i, V, regressor], outputs [K D M pieces, N V, regressor, local modes]
_BU_ACC, _BU_V, _BU_REG = BASE_ERROR_IN.offset("base_acc"), BASE_ERROR_IN.offset("voltage"), BASE_ERROR_IN.size
_BY_KDM, _BY_NV, _BY_REG = BASE_ERROR_BANK.offset("kdm"), BASE_ERROR_BANK.offset("filtered_voltage"), BASE_ERROR_BANK.size
_N_KDM = BASE_ERROR_BANK["kdm"].size


def fekf_block_layout(m: int, p: int) -> dict[str, tuple[int, tuple[int, ...]]]:
    """Where each array of the block law sits in its state buffer: name -> (offset, shape).

    One buffer, so that the per-sample call passes five arguments (numba's dispatch costs
    about 0.1 us per argument, a third of the update's arithmetic here).  The layout is
    :func:`avis_mb.model.layout.fekf_block`.

    Parameters
    ----------
    m : int
        Rows (outputs) of the law.
    p : int
        Parameters per row.

    Returns
    -------
    dict
        name -> (offset, shape) for each array, and ``"size"`` -> (buffer size, ()).
    """
    layout = fekf_block(m, p)
    out = {f.name: (f.offset, f.shape) for f in layout}
    out["size"] = (layout.size, ())
    return out


@kernel(fastmath=False, error_model="numpy")
def fekf_block_update(S, phi, e, forgetting, Pd, step_max):  # pragma: no cover - compiled
    """Block-diagonal filtered-error Kalman update (3.47)-(3.53), in place on the state buffer S.

    S holds (layout :func:`fekf_block_layout`, m = e.size rows, p = phi.size parameters):
    P (m, p, p), W (m, p), W_before (m, p), the bounds lo, hi (m, p), the diagonal of Q (m, p),
    the drift's decay a (m, p) and its mean W_prior (m, p), work pphi (m, p), R (m,) and work s (m,).
    The time update after the measurement update is that of a first-order Gauss-Markov drift about
    W_prior: W <- W_prior + a (W - W_prior), P <- A P A / forgetting + diag(Q), A = diag(a) per row
    (a = 1: the random walk of (3.52), W untouched).  Pd (m, p, p) or empty: the Stenlund-Gustafsson
    anti-windup target, whose information in the excited direction is added back,
    P += P_d phi phi^T P_d / (phi^T P_d phi + R), instead of Q (pass forgetting 1 and a = 1 with it).
    W is copied to W_before first and clipped to [lo, hi] after the update.  step_max in (0, 1]
    caps the share of its innovation one update removes from a row's predicted error,
    phi^T K_i = phi^T P_i phi / s_i <= step_max, by raising that sample's s_i to phi^T P_i phi / step_max
    (an R of phi^T P_i phi (1 - step_max) / step_max, used in the covariance update too); 1: none.

    A parameter whose variance P_i,aa is exactly zero is known exactly: P being positive
    semi-definite, its row and column are zero, and the update skips them (the structural zeros of
    a W adapted on its model's gains only cost nothing).

    Returns (max_i e_i^2 / s_i, number of parameters clipped); (NaN, 0) with nothing touched
    when phi or e is not finite, (ratio, -1) when W became non-finite, and (NaN, -2) with
    nothing touched when the sizes of phi and e do not fit the buffer.  Compiled without
    value-changing optimisations: every sum runs in the order written, so the law gives the same
    bits on every machine and in the exported C (:mod:`avis_mb.app.export_c`).  Reassociated
    (vectorised) sums were 0.2 us faster per update on the ideal plant's 24 adapted gains and 0.8 us
    on the experiment plant's 132, but their rounding, amplified by the covariance update right after
    switch-on, moved the gains by 5e-7 relative within 0.3 s.
    """
    m, p = e.size, phi.size
    mp, o = m * p, m * p * p
    if S.size != _FK_SIZE[0] * o + _FK_SIZE[1] * mp + _FK_SIZE[2] * m:
        return np.nan, -2
    o_w, o_wb, o_lo, o_hi, o_q, o_dec, o_wp, o_pphi, o_r, o_s = (  # offsets a m p^2 + b m p + c m
        _FK_W[0] * o + _FK_W[1] * mp + _FK_W[2] * m, _FK_WB[0] * o + _FK_WB[1] * mp + _FK_WB[2] * m,
        _FK_LO[0] * o + _FK_LO[1] * mp + _FK_LO[2] * m, _FK_HI[0] * o + _FK_HI[1] * mp + _FK_HI[2] * m,
        _FK_Q[0] * o + _FK_Q[1] * mp + _FK_Q[2] * m, _FK_DECAY[0] * o + _FK_DECAY[1] * mp + _FK_DECAY[2] * m,
        _FK_WP[0] * o + _FK_WP[1] * mp + _FK_WP[2] * m, _FK_PPHI[0] * o + _FK_PPHI[1] * mp + _FK_PPHI[2] * m,
        _FK_R[0] * o + _FK_R[1] * mp + _FK_R[2] * m, _FK_S[0] * o + _FK_S[1] * mp + _FK_S[2] * m)
    P = S[0:o].reshape((m, p, p))  # the first array
    W = S[o_w:o_w + mp].reshape((m, p))
    W_before = S[o_wb:o_wb + mp].reshape((m, p))
    lo = S[o_lo:o_lo + mp].reshape((m, p))
    hi = S[o_hi:o_hi + mp].reshape((m, p))
    Q = S[o_q:o_q + mp].reshape((m, p))
    decay = S[o_dec:o_dec + mp].reshape((m, p))
    W_prior = S[o_wp:o_wp + mp].reshape((m, p))
    pphi = S[o_pphi:o_pphi + mp].reshape((m, p))
    R = S[o_r:o_r + m]
    s = S[o_s:o_s + m]
    total = 0.0
    for a in range(p):
        total += phi[a]
    for i in range(m):
        total += e[i]
    if not np.isfinite(total):
        return np.nan, 0
    for i in range(m):
        for a in range(p):
            W_before[i, a] = W[i, a]
    worst = 0.0
    anti_windup = Pd.shape[0] > 0
    for i in range(m):
        acc = 0.0
        for a in range(p):
            if P[i, a, a] == 0.0:  # a parameter known exactly: its row (and column) of P is zero
                pphi[i, a] = 0.0
                continue
            t = 0.0
            for b in range(p):
                t += P[i, a, b] * phi[b]
            pphi[i, a] = t
            acc += t * phi[a]
        s[i] = acc + R[i]
        if acc > step_max * s[i]:  # the step cap: R raised so this update removes at most step_max of e_i
            s[i] = acc / step_max
        inv = 1.0 / s[i]
        for a in range(p):
            W[i, a] += pphi[i, a] * inv * e[i]
        drift = False  # a Gauss-Markov drift on this row (some a < 1); else the random walk, as written
        for a in range(p):
            if decay[i, a] != 1.0:
                drift = True
        inv_f = 1.0 / forgetting
        if drift:
            for a in range(p):  # its pull towards the mean and P <- A P A
                W[i, a] = W_prior[i, a] + decay[i, a] * (W[i, a] - W_prior[i, a])
            for a in range(p):
                if P[i, a, a] == 0.0:  # a zero row stays zero
                    continue
                ka = pphi[i, a] * inv
                fa = inv_f * decay[i, a]
                row = P[i, a]
                for b in range(p):
                    row[b] = (row[b] - ka * pphi[i, b]) * (fa * decay[i, b])
        else:
            for a in range(p):
                if P[i, a, a] == 0.0:
                    continue
                ka = pphi[i, a] * inv
                row = P[i, a]
                for b in range(p):
                    row[b] = (row[b] - ka * pphi[i, b]) * inv_f
        if anti_windup:  # P_d phi into pphi (no longer needed), then the rank-one term
            sd = R[i]
            for a in range(p):
                t = 0.0
                for b in range(p):
                    t += Pd[i, a, b] * phi[b]
                pphi[i, a] = t
                sd += t * phi[a]
            for a in range(p):
                ka = pphi[i, a] / sd
                for b in range(p):
                    P[i, a, b] += ka * pphi[i, b]
        else:
            for a in range(p):
                P[i, a, a] += Q[i, a]
        r = e[i] * e[i] * inv
        if r > worst:
            worst = r
    clipped = 0
    total = 0.0
    for i in range(m):
        for a in range(p):
            wa = W[i, a]
            if wa < lo[i, a]:
                W[i, a] = lo[i, a]
                clipped += 1
            elif wa > hi[i, a]:
                W[i, a] = hi[i, a]
                clipped += 1
            total += W[i, a]
    if not np.isfinite(total):
        return worst, -1
    return worst, clipped


@kernel(fastmath=False)
def subtract_prediction(W, phi, e):  # pragma: no cover - compiled
    """The innovation in place: e <- e - W phi, each row summed in order (W (m, p), phi (p,), e (m,)).

    A loop, not BLAS, so that the interpreted and the compiled closed loop give the same bits.
    """
    for i in range(W.shape[0]):
        t = 0.0
        for k in range(W.shape[1]):
            t += W[i, k] * phi[k]
        e[i] -= t


@kernel(fastmath=False)
def state_space_step(A, B, C, D, x, u, y, ax):  # pragma: no cover - compiled
    """One sample of a SISO/SIMO state space on many channels, in place.

    A (n, n), B (n,), C (q, n), D (q,), x (n, c), u (c,), y (q, c), ax (n, c) work.
    """
    n, c = x.shape
    q = C.shape[0]
    for j in range(c):
        for r in range(q):
            t = D[r] * u[j]
            for k in range(n):
                t += C[r, k] * x[k, j]
            y[r, j] = t
        for r in range(n):
            t = B[r] * u[j]
            for k in range(n):
                t += A[r, k] * x[k, j]
            ax[r, j] = t
    for r in range(n):
        for j in range(c):
            x[r, j] = ax[r, j]


@kernel(fastmath=False)
def filter_bank_step(P, T, X, wk, u, y):  # pragma: no cover - compiled
    """One sample of a bank of SISO/SIMO state spaces on a shared input and output vector, in place.

    Block b (row of T: n, q, channels, offsets of A, B, C, D in P, of its states in X, of its input in u
    and its outputs in y): the same arithmetic as :func:`state_space_step`, states (n, c) and outputs
    (q, c) row-major; ``wk`` is scratch of the largest n c.  Each output and state is summed in the
    order d u + c_0 x_0 + c_1 x_1 + ..., the loops running over the channels innermost (contiguous
    in X, y and wk, so that the compiler vectorises them).
    """
    for b in range(T.shape[0]):
        n, q, c = T[b, 0], T[b, 1], T[b, 2]
        oa, ob, oc, od, ox, iu, iy = T[b, 3], T[b, 4], T[b, 5], T[b, 6], T[b, 7], T[b, 8], T[b, 9]
        for r in range(q):
            out = y[iy + r * c:iy + (r + 1) * c]
            d = P[od + r]
            for j in range(c):
                out[j] = d * u[iu + j]
            for k in range(n):
                ck = P[oc + r * n + k]
                xk = X[ox + k * c:ox + (k + 1) * c]
                for j in range(c):
                    out[j] += ck * xk[j]
        for r in range(n):
            w = wk[r * c:(r + 1) * c]
            br = P[ob + r]
            for j in range(c):
                w[j] = br * u[iu + j]
            for k in range(n):
                a = P[oa + r * n + k]
                xk = X[ox + k * c:ox + (k + 1) * c]
                for j in range(c):
                    w[j] += a * xk[j]
        for i in range(n * c):
            X[ox + i] = wk[i]


@kernel(fastmath=False, inline="always")  # inlined into the two cores: no compilation of its own
def controller_linear_part(P, T, X, wk, u, y, floor_acc, base_acc, encoder, rr, W, gain_v, mode, lead,
                           out):  # pragma: no cover - compiled
    """The filter bank, skyhook, predicted floor state psi and linear base feedforward of one controller sample.

    The part :func:`controller_core_step` and :func:`controller_core_nl_step` share (arguments as
    there): writes the bank's input u and outputs y, and into ``out`` (:data:`avis_mb.model.layout.CONTROLLER_OUT`)
    the voltages = skyhook (mode bit 1) + W psi (mode bit 2), the PID+ current and psi.  Returns False, with
    nothing touched, when a measurement or the reference is not finite.
    """
    s = encoder
    for i in range(6):
        s += floor_acc[i] + base_acc[i]
    for i in range(4):
        s += rr[0, i] + rr[1, i]
    if not np.isfinite(s):
        return False
    u[_U_ERR] = rr[1, 0] - encoder
    for i in range(6):
        u[_U_BASE + i] = base_acc[i]
        u[_U_FLOOR + i] = floor_acc[i]
    filter_bank_step(P, T, X, wk, u, y)
    out[_O_PID] = y[_Y_PID]
    for i in range(6):
        out[_O_V + i] = gain_v[i] * y[_Y_VEL + i] if mode & 1 else 0.0
    psi = out[_O_PSI:_E_PSI]  # every sample: the adapted extended and nonlinear forms read the predicted floor here
    half = 0.5 * lead * lead
    for i in range(6):
        a, v = floor_acc[i], y[_Y_FV + i]
        psi[_P_A + i] = a
        psi[_P_V + i] = v + lead * a
        psi[_P_Q + i] = y[_Y_FQ + i] + lead * v + half * a
    psi[_P_R3], psi[_P_R2], psi[_P_R1], psi[_P_R0] = rr[0, 3], rr[0, 2], rr[0, 1], rr[0, 0]
    if mode & 2:
        for i in range(6):
            t = 0.0
            for k in range(_N_PSI):
                t += W[i, k] * psi[k]
            out[_O_V + i] += t
    return True


@kernel(fastmath=False)
def controller_core_step(P, T, X, wk, u, y, floor_acc, base_acc, encoder, rr, W, gain_v, theta, mode, lead,
                         out):  # pragma: no cover - compiled
    """The linear per-sample part of the AVIS controller in one call; False (nothing touched) on a bad sample.

    u = [r_err - encoder, base_acc (6), floor_acc (6)] drives the filter bank (PID+, skyhook velocity,
    floor and base weak integrators); ``rr`` (2, 4) holds the reference [r, r', r'', r'''] for the
    feedforward (row 0) and for the error (row 1).  ``mode`` bits: 1 skyhook, 2 linear base
    feedforward V = W psi, 4 stage feedforward theta . [r'', r', r] (bit 8, the nonlinear base
    feedforward, is :func:`controller_core_nl_step`'s: this kernel neither runs nor compiles it).
    ``out``: voltages (6), stage current, PID+ current, psi (22), nonlinear feedforward voltages (6,
    not touched here).  Both base feedforwards act on the floor state predicted ``lead`` seconds
    ahead (the I/O delay), v_f + lead a_f and q_f + lead v_f + lead^2 a_f / 2, which psi holds.  The
    bank's outputs are, in order: PID+ (1), skyhook velocity (6), floor [H a_f, H^2 a_f] (12), base
    [H a_b, H^2 a_b] (12, if present).
    """
    if not controller_linear_part(P, T, X, wk, u, y, floor_acc, base_acc, encoder, rr, W, gain_v, mode, lead, out):
        return False
    out[_O_I] = out[_O_PID]
    if mode & 4:
        out[_O_I] += theta[0] * rr[0, 2] + theta[1] * rr[0, 1] + theta[2] * rr[0, 0]
    return True


@kernel(fastmath=False)
def controller_core_nl_step(P, T, X, wk, u, y, floor_acc, base_acc, encoder, rr, W, gain_v, theta, mode, lead,
                            out, P_ff, g_ff, cw, rw):  # pragma: no cover - compiled
    """:func:`controller_core_step` with the nonlinear base feedforward (mode bit 8) added to the voltages.

    :func:`controllers._ff_kernel.nonlinear_voltage` with P_ff, g_ff, cw, rw, at the predicted
    floor state in psi and the base estimate of the bank (``base_v``, ``base_q`` of
    :data:`avis_mb.model.layout.CONTROLLER_BANK`), into ``out``'s ``nonlinear_ff``; a non-finite result is
    left out (``nonlinear_ff`` untouched).
    """
    if not controller_linear_part(P, T, X, wk, u, y, floor_acc, base_acc, encoder, rr, W, gain_v, mode, lead, out):
        return False
    if mode & 8:
        psi, ff = out[_O_PSI:_E_PSI], out[_O_NL:_E_NL]
        if nonlinear_voltage(P_ff, g_ff, psi[_P_Q:_P_Q + 6], psi[_P_V:_P_V + 6], floor_acc, rr[0],
                             y[_Y_BQ:_Y_BQ + 6], y[_Y_BV:_Y_BV + 6], base_acc, cw, rw, ff):
            for i in range(6):
                out[_O_V + i] += ff[i]
    out[_O_I] = out[_O_PID]
    if mode & 4:
        out[_O_I] += theta[0] * rr[0, 2] + theta[1] * rr[0, 1] + theta[2] * rr[0, 0]
    return True


@kernel(fastmath=False)
def base_error_step(P, T, X, wk, u, y, ring, k, base_acc, v_base, regressor, kdm, mode_axes, v_limit, v_map, ms,
                    alpha, ef):  # pragma: no cover
    """The base adaptation's filters for one sample (:class:`controllers.base_adaptation.BaseAdaptation`).

    Queues [v_base, regressor] in row k of ``ring`` (delay + 1 rows), feeds the bank u = [base_acc,
    the row of k - delay], steps it, and writes ef = N V - [K D M] (pieces) - (local modes) into ``ef``:
    the bank's outputs are :data:`avis_mb.model.layout.BASE_ERROR_BANK` (the K, D, M pieces, N V), then
    the regressor (n) and one output per local mode, on the axes ``mode_axes``.  Returns 0 (after
    stepping) if ef is not finite, 2 if it is and an amplifier's voltage, ``v_map @ v_base`` (the axis
    voltages mapped to the actuators: the identity, or the leg voltages J^-T V), lies beyond
    +-``v_limit``, else 1.
    With ``alpha`` > 0 the running mean square ``ms`` of the regressor (its size) moves by alpha towards
    this sample's square, where that is finite.
    """
    if alpha > 0.0:
        for i in range(ms.size):
            r2 = regressor[i] * regressor[i]
            if r2 == r2 and r2 != np.inf:
                ms[i] += alpha * (r2 - ms[i])
    n = ring.shape[0]
    row = ring[k % n]
    over = False
    for i in range(6):
        row[i] = v_base[i]
        amp = 0.0
        for j in range(6):
            amp += v_map[i, j] * v_base[j]
        if amp > v_limit or amp < -v_limit:
            over = True
    nr = regressor.size
    for i in range(nr):
        row[6 + i] = regressor[i]
    old = ring[(k + 1) % n]
    for i in range(6):
        u[_BU_ACC + i] = base_acc[i]
    for i in range(6 + nr):  # the delayed [V, regressor]
        u[_BU_V + i] = old[i]
    filter_bank_step(P, T, X, wk, u, y)
    total = 0.0
    for i in range(6):
        t = y[_BY_NV + i]
        for j in range(_N_KDM):
            t -= kdm[i, j] * y[_BY_KDM + j]
        ef[i] = t
    for m in range(mode_axes.size):
        ef[mode_axes[m]] -= y[_BY_REG + nr + m]
    for i in range(6):
        total += ef[i]
    if not np.isfinite(total):
        return 0
    return 2 if over else 1


@kernel
def fekf_block_run(n, S, phi, e, forgetting, Pd, step_max):  # pragma: no cover - compiled
    """``n`` calls of :func:`fekf_block_update` with the same phi and e (long zero-excitation studies, benchmarks)."""
    worst, clipped = 0.0, 0
    for _ in range(n):
        worst, clipped = fekf_block_update(S, phi, e, forgetting, Pd, step_max)
    return worst, clipped
