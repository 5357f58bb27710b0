"""Compiled (numba) kernels of the simulated plant: a whole sample of sensors, actuators and RK4 in one call.

The state buffer S carries a plant through a sample (layout below); the
parameter buffer P and the equations of motion are the model's
(:mod:`avis_mb.model.kernel`).
"""

from __future__ import annotations

import numpy as np

from avis_mb.model.jit import kernel
from avis_mb.model.kernel import dynamics_into, floor_forces_into, parameter_views, rk4_sample_into
from avis_mb.model.layout import PARAMETERS, PLANT_STATE, TRUTH

__all__ = ["plant_sample", "acceleration", "sense_sample", "actuate_sample", "dac_queue", "S_SIZE"]

# State S: x (22), floor (3, 6), wrench (6), held voltages (6), held forces (8), floor forces (3, 8),
# then work: RK4 (5, 22), acc (8), M (8, 8), h (8), w (64), tau (8); then the base velocities at the start
# of the last sample (6) and a flag (1: they are valid, 0: no sample since the state was set): the layout
# :data:`avis_mb.model.layout.PLANT_STATE`, whose offsets are compile-time constants here.
S_X, S_FLOOR, S_WRENCH, S_VCMD, S_GEN, S_F, S_WORK, S_ACC, S_M, S_H, S_W, S_TAU, S_VPREV, S_HAVE_PREV = (
    field.offset for field in PLANT_STATE)
S_SIZE = PLANT_STATE.size
(_E_X, _E_FLOOR, _E_WRENCH, _E_VCMD, _E_GEN, _E_F, _E_WORK, _E_ACC, _E_M, _E_H, _E_W, _E_TAU, _E_VPREV,
 _E_HAVE_PREV) = (field.stop for field in PLANT_STATE)  # one past each field
_SH_FLOOR, _SH_F, _SH_WORK, _SH_M = (PLANT_STATE[n].shape for n in ("floor", "floor_forces", "rk4_work", "M"))
# constants in P, and the true signals
_P_KF, _P_R, _P_L, _P_KFM, _P_VLIM, _P_ILIM, _P_DT, _P_SUB, _P_TS = (
    PARAMETERS.offset(n) for n in ("k_f", "resistance", "inductance", "k_f_stage", "voltage_limit", "current_limit",
                                   "dt", "substeps", "sample_time"))
_T_AI, _T_AF, _T_QI, _T_XM = (TRUTH.offset(n) for n in ("a_i", "a_f", "q_i", "dx_m"))


@kernel(inline="always")  # inlined into actuate_sample (compiled on its own where Plant.step calls it)
def plant_sample(S, P, volts, current):  # pragma: no cover - compiled
    """One controller sample of the plant in S: command hold with limits, floor forces, RK4, floor advance.

    The held (clipped) voltages and generalised forces (wrench, stage force, 0) stay in S.

    Parameters
    ----------
    S : ndarray, shape (S_SIZE,)
        The plant's state buffer (layout :data:`avis_mb.model.layout.PLANT_STATE`), advanced in place.
    P : ndarray, shape (P_SIZE,)
        The parameter buffer (:func:`avis_mb.model.kernel.pack_parameters`).
    volts : ndarray, shape (6,)
        Base VCM voltages [V].
    current : float
        Stage current [A].

    Returns
    -------
    bool
        True when a command was clipped to its limit.
    """
    masses, inertias, offsets, K, D, Kdf, Ddf, _ = parameter_views(P)
    x, floor, wrench = S[S_X:_E_X], S[S_FLOOR:_E_FLOOR].reshape(_SH_FLOOR), S[S_WRENCH:_E_WRENCH]
    v_cmd, gen, f = S[S_VCMD:_E_VCMD], S[S_GEN:_E_GEN], S[S_F:_E_F].reshape(_SH_F)
    lim = P[_P_VLIM]
    clipped = False
    for i in range(6):
        u = volts[i]
        if u > lim:
            u, clipped = lim, True
        elif u < -lim:
            u, clipped = -lim, True
        v_cmd[i] = u
    i_cmd = current
    if i_cmd > P[_P_ILIM]:
        i_cmd, clipped = P[_P_ILIM], True
    elif i_cmd < -P[_P_ILIM]:
        i_cmd, clipped = -P[_P_ILIM], True
    for i in range(6):
        gen[i] = wrench[i]
    gen[6], gen[7] = P[_P_KFM] * i_cmd, 0.0
    floor_forces_into(floor, Kdf, Ddf, f)
    for j in range(6):
        S[S_VPREV + j] = x[8 + j]
    S[S_HAVE_PREV] = 1.0
    rk4_sample_into(x, gen, f[0], f[1], f[2], v_cmd, P[_P_KF], P[_P_R], P[_P_L], P[_P_DT], int(P[_P_SUB]), masses,
                    inertias, offsets, K, D, S[S_WORK:_E_WORK].reshape(_SH_WORK), S[S_ACC:_E_ACC],
                    S[S_M:_E_M].reshape(_SH_M), S[S_H:_E_H], S[S_W:_E_W], S[S_TAU:_E_TAU])
    ts = P[_P_TS]
    for j in range(6):
        floor[0, j] += floor[1, j] * ts + 0.5 * floor[2, j] * ts * ts
        floor[1, j] += floor[2, j] * ts
    return clipped


@kernel
def acceleration(S, P):  # pragma: no cover - compiled
    """Accelerations of the 8 dynamic coordinates at the state, floor and held forces in S, into S[S_ACC:].

    Parameters
    ----------
    S : ndarray, shape (S_SIZE,)
        The plant's state buffer.
    P : ndarray, shape (P_SIZE,)
        The parameter buffer.

    Returns
    -------
    ndarray, shape (8,)
        The accelerations: a view of S.
    """
    masses, inertias, offsets, K, D, Kdf, Ddf, _ = parameter_views(P)
    x, floor, wrench = S[S_X:_E_X], S[S_FLOOR:_E_FLOOR].reshape(_SH_FLOOR), S[S_WRENCH:_E_WRENCH]
    f, tau, out = S[S_F:_E_F].reshape(_SH_F), S[S_TAU:_E_TAU], S[S_ACC:_E_ACC]
    floor_forces_into(floor, Kdf, Ddf, f)
    kf = P[_P_KF]
    for i in range(6):
        tau[i] = kf * x[16 + i] + wrench[i] + f[0, i]
    tau[6], tau[7] = S[S_GEN + 6] + f[0, 6], f[0, 7]
    dynamics_into(x[:8], x[8:16], tau, masses, inertias, offsets, K, D, out, S[S_M:_E_M].reshape(_SH_M),
                  S[S_H:_E_H], S[S_W:_E_W])
    return out


@kernel
def sense_sample(S, P, floor_rows, k, adc, noise, resolution, truth, out):  # pragma: no cover - compiled
    """Sample k of the sensors: load the floor, sense, queue in the ADC ring, read the delayed row.

    ``floor_rows`` (N, 3, 6) is the prescribed floor (empty: leave S's floor as it is; after its
    last row the floor rests at its last pose).  The ring ``adc`` (n, 13) gets row k % n =
    [floor acc + noise, base acc + noise, quantised dx_m] and ``out`` (13) the row of sample
    k - n + 1 (``noise`` (12) added as given, ``resolution`` 0: no quantisation); ``truth`` (19)
    = [a_i, a_f, q_i, dx_m] of this sample.

    The base accelerometers report the mean acceleration over the sample just ended,
    (v_k - v_k-1) / T (an integrate-and-dump anti-aliasing filter).  A point sample would alias
    the sawtooth at the sample rate that the held stage current and the smoothly varying base
    currents leave in the base acceleration: about (T / 2) (m_m / m_i) r''' of spurious base
    acceleration, 3e-5 m/s^2 at the fundamental of the thesis's profile, while the base does not
    move.  Before the first sample after the state was set, the instantaneous acceleration.

    Parameters
    ----------
    S : ndarray, shape (S_SIZE,)
        The plant's state buffer (its floor is loaded in place).
    P : ndarray, shape (P_SIZE,)
        The parameter buffer.
    floor_rows : ndarray, shape (N, 3, 6)
        The prescribed floor, or empty.
    k : int
        The sample.
    adc : ndarray, shape (n, 13)
        The ADC ring.
    noise : ndarray, shape (12,)
        Sensor noise of this sample (floor, base).
    resolution : float
        Encoder resolution [m]; 0: no quantisation.
    truth : ndarray, shape (19,)
        Out: the true signals (layout :data:`avis_mb.model.layout.TRUTH`).
    out : ndarray, shape (13,)
        Out: the delayed ADC row.
    """
    n_floor = floor_rows.shape[0]
    if n_floor > 0:
        for j in range(6):
            if k < n_floor:
                for r in range(3):
                    S[S_FLOOR + 6 * r + j] = floor_rows[k, r, j]
            else:
                S[S_FLOOR + j] = floor_rows[n_floor - 1, 0, j]
                S[S_FLOOR + 6 + j] = 0.0
                S[S_FLOOR + 12 + j] = 0.0
    if S[S_HAVE_PREV] != 0.0:  # only the base's six are sensed: no dynamics needed
        acc = S[S_ACC:_E_ACC]
        ts = P[_P_TS]  # the sample time 1/fs
        for i in range(6):
            acc[i] = (S[S_X + 8 + i] - S[S_VPREV + i]) / ts
    else:
        acc = acceleration(S, P)
    n = adc.shape[0]
    slot = adc[k % n]
    for i in range(6):
        af = S[S_FLOOR + 12 + i]
        truth[_T_AI + i], truth[_T_AF + i], truth[_T_QI + i] = acc[i], af, S[S_X + i]
        slot[i], slot[6 + i] = af + noise[i], acc[i] + noise[6 + i]
    xm = S[S_X + 6]
    truth[_T_XM] = xm
    slot[12] = np.round(xm / resolution) * resolution if resolution > 0.0 else xm
    old = adc[(k + 1) % n]
    for i in range(13):
        out[i] = old[i]


@kernel(inline="always")
def dac_queue(dac, k, volts, current):  # pragma: no cover - compiled
    """Queue the command of sample k in the DAC ring and return the row applied now.

    Parameters
    ----------
    dac : ndarray, shape (n, 7)
        The ring, n = DAC delay + 1: rows [voltages (6), current].
    k : int
        The sample.
    volts : ndarray, shape (6,)
        VCM voltages of sample k [V].
    current : float
        Stage current of sample k [A].

    Returns
    -------
    ndarray, shape (7,)
        The row of sample k - n + 1 (a view of the ring).
    """
    n = dac.shape[0]
    slot = dac[k % n]
    for i in range(6):
        slot[i] = volts[i]
    slot[6] = current
    return dac[(k + 1) % n]


@kernel
def actuate_sample(S, P, dac, k, volts, current):  # pragma: no cover - compiled
    """Queue the command of sample k in the DAC ring and advance the plant one sample with that of k - n + 1.

    Parameters
    ----------
    S : ndarray, shape (S_SIZE,)
        The plant's state buffer, advanced in place (:func:`plant_sample`).
    P : ndarray, shape (P_SIZE,)
        The parameter buffer.
    dac : ndarray, shape (n, 7)
        The DAC ring: rows [voltages (6), current].
    k : int
        The sample.
    volts : ndarray, shape (6,)
        Base VCM voltages of sample k [V].
    current : float
        Stage current of sample k [A].

    Returns
    -------
    bool
        True when the applied command was clipped.
    """
    applied = dac_queue(dac, k, volts, current)
    return plant_sample(S, P, applied[:6], applied[6])
