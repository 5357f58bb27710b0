"""Frequency-domain analysis of the loops, from the linearised model (thesis 2.2, 3.3-3.4).

- The stage loop: P_nom (3.20), PID+ (3.22) and the I/O delay, as python-control
  systems; margins, sensitivity, Bode and Nichols plots (figures 3.4, 3.5).
- The base: transmissibility (floor acceleration to base acceleration) and the
  reference compliance (stage reference to base acceleration) for passive,
  skyhook feedback, and feedback plus feedforward with weak integrators, with
  exact or mismatched controller parameters (figures 2.2, 2.3, 3.6).

One loop model: the responses come from the python-control systems that
:mod:`avis_mb.app.loops` joins into the closed loops, evaluated on a frequency grid.
The plant is :func:`avis_mb.model.lti.plant_lti` (:meth:`avis_mb.AvisModel.linearize`
at rest, the 8 coupled dynamic coordinates, with the VCM dynamics k_f / (L s + R)),
the controllers are :mod:`controllers.lti`'s (the skyhook of (3.19), the PID+ of (3.22),
the weak integrators (3.15)-(3.16) of the feedforward (3.17)); on the grid the loops are
closed around the plant's transfer matrix with the delay of each path exact,
exp(-s n T) ZOH(s)^holds (:class:`avis_mb.model.delays.IoDelays`: ADC + DAC, the DAC's
hold, the base accelerometers' mean over a sample), where the closed loops of
:mod:`avis_mb.app.loops` take z^-n or a Pade approximant.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import control as ct
import numpy as np
from numpy.typing import NDArray

from avis_mb.model.delays import IoDelays
from avis_mb.model.multibody import AvisModel
from avis_mb.model.lti import plant_lti, stage_plant_lti
from avis_mb.model.parameters import AvisParameters

from .feedforward import thesis_W
from .lti import pid_plus_lti, skyhook_lti, weak_integrator_lti
from .tuning import Tunings

__all__ = ["stage_loop", "StageMargins", "stage_margins", "base_responses", "BaseResponses"]

Array = NDArray[np.complex128]


def stage_loop(params: AvisParameters, delay_samples: float | None = None,
               tunings: Tunings | None = None) -> tuple[ct.TransferFunction, ct.TransferFunction, Array]:
    """P_nom (3.20) and K (3.22) as python-control transfer functions, and the delay factor.

    P is :func:`avis_mb.model.lti.stage_plant_lti` and K :func:`controllers.lti.pid_plus_lti` (the
    continuous design of the controller's block), as transfer functions.

    Parameters
    ----------
    params : AvisParameters
        The stage's m, d, k and force constant.
    delay_samples : float, optional
        I/O delay in samples (default: ADC + DAC of the parameter set,
        :attr:`avis_mb.model.delays.IoDelays.transport_samples`: the thesis's margins are
        those of this loop; the DAC's hold adds half a sample to the sampled loop,
        :attr:`~avis_mb.model.delays.IoDelays.stage_feedback`).
    tunings : controllers.tuning.Tunings, optional
        The controller's tunings (its ``pid_plus``; default the thesis's,
        :data:`controllers.tuning.PID_PLUS`).

    Returns
    -------
    P, K : TransferFunction
        Plant current -> position [m/A] (``i_m`` -> ``x_m``) and controller [A/m] (``e_m`` -> ``i_m``).
    delay_s : float
        The delay [s]; the loop is ``K P exp(-s delay_s)``.
    """
    P = ct.tf(stage_plant_lti(params), name="P_nom")
    K = ct.tf(pid_plus_lti(params, (tunings or Tunings()).pid_plus), name="pid_plus")
    if delay_samples is None:
        delay_samples = IoDelays.from_params(params).transport_samples
    return P, K, delay_samples / params.io.fs_hz


@dataclass(frozen=True)
class StageMargins:
    """Margins of the stage loop with its delay (frequencies in Hz, gains in dB).

    Attributes
    ----------
    phase_margin_deg : float
        Phase margin at the first gain crossover [deg].
    crossover_hz : float
        That gain crossover frequency [Hz].
    gain_margins_db : tuple of float
        Gain margins -20 log10 |K P e^{-s T_d}| at every phase crossover of -180 deg on the grid [dB],
        in the order of frequency.
    gain_margin_hz : tuple of float
        The phase crossover frequencies of ``gain_margins_db`` [Hz].
    """

    phase_margin_deg: float
    crossover_hz: float
    gain_margins_db: tuple[float, ...]
    gain_margin_hz: tuple[float, ...]


def stage_margins(params: AvisParameters, delay_samples: float | None = None,
                  f_hz: NDArray[np.float64] | None = None, tunings: Tunings | None = None) -> StageMargins:
    """Phase margin and all gain margins of K P e^{-s T_d}, on a dense grid (the delay is exact).

    The loop of P_nom (3.20) and the PID+ (3.22) from :func:`stage_loop` (thesis figures 3.4,
    3.5).

    Parameters
    ----------
    params : AvisParameters
        The stage's m [kg], d [N s/m], k [N/m] and force constant [N/A], and the I/O rates.
    delay_samples : float, optional
        I/O delay in samples (default as in :func:`stage_loop`: ADC + DAC).
    f_hz : ndarray, optional
        Frequency grid [Hz] (default 200 000 points log-spaced from 1 Hz to 10^3.6 Hz, about
        4 kHz).
    tunings : controllers.tuning.Tunings, optional
        The PID+'s tuning (default the thesis's).

    Returns
    -------
    StageMargins
        Phase margin at the first gain crossover and the gain margins at every phase crossover.

    Raises
    ------
    ValueError
        If |K P| does not cross 1 on the grid.
    """
    P, K, td = stage_loop(params, delay_samples, tunings)
    f = np.logspace(0, 3.6, 200000) if f_hz is None else f_hz
    w = 2 * np.pi * f
    loop = (K(1j * w) * P(1j * w)) * np.exp(-1j * w * td)
    mag, ph = np.abs(loop), np.angle(loop)
    cross = np.flatnonzero(np.diff(np.sign(mag - 1.0)))
    if len(cross) == 0:
        raise ValueError("the stage loop has no gain crossover in the frequency grid")
    i = cross[0]
    flips = [k for k in np.flatnonzero(np.diff(np.sign(ph))) if abs(ph[k]) > 3.0]
    return StageMargins(phase_margin_deg=float(np.degrees(ph[i]) + 180.0), crossover_hz=float(f[i]),
                        gain_margins_db=tuple(float(-20 * np.log10(mag[k])) for k in flips),
                        gain_margin_hz=tuple(float(f[k]) for k in flips))


@dataclass(frozen=True)
class BaseResponses:
    """Base frequency responses on ``f_hz`` (6 base axes).

    Attributes
    ----------
    f_hz : ndarray, shape (F,)
        Frequencies [Hz].
    transmissibility : ndarray, shape (F, 6, 6)
        Base acceleration per floor acceleration, [out axis, in axis].
    compliance : ndarray, shape (F, 6)
        Base acceleration per stage reference acceleration r'' (closed stage loop) [1, rad/m].
    voltage : ndarray, shape (F, 6, 6)
        Measured base acceleration per base voltage command, [out axis, in axis] [m/s^2/V,
        rad/s^2/V]: the secondary path P2 with every loop that is on closed around it and the
        command-to-measurement delays (adc + dac + the hold and the accelerometers' mean).
    feedback : ndarray, shape (F, 6)
        The skyhook's voltage per measured base acceleration, V = -feedback a [V s^2/m, V s^2/rad]
        (zero without skyhook).
    """

    f_hz: NDArray[np.float64]
    transmissibility: Array
    compliance: Array
    voltage: Array
    feedback: Array


def base_responses(model: AvisModel, f_hz: NDArray[np.float64], skyhook: bool = False, feedforward: bool = False,
                   controller_params: AvisParameters | None = None, weak_integrators: bool = True,
                   delay_samples: float | None = None, skyhook_zeta: float | None = None,
                   stage_control: bool = True, floor_lead_s: float | None = None,
                   tunings: Tunings | None = None) -> BaseResponses:
    """Transmissibility and reference compliance of the linearised base with the chosen controllers.

    Parameters
    ----------
    model : AvisModel
        The plant (true parameters).
    f_hz : ndarray
        Frequencies [Hz].
    skyhook, feedforward : bool
        Base feedback (3.19) and base feedforward (3.17) on.
    controller_params : AvisParameters, optional
        The controller's parameter set (mismatch studies); default: the plant's.
    weak_integrators : bool
        Feedforward integrates a_f with 3rd-order 1 Hz weak integrators (True) or exactly.
    delay_samples : float, optional
        The transport delay of every path [samples] (default ADC + DAC of the plant's parameter
        set); each path's boxcars come on top (:class:`avis_mb.model.delays.IoDelays`): the
        skyhook's base accelerometer -> force path has the DAC's hold and the accelerometers'
        mean over a sample (3 samples in all by default), the floor feedforward's and the stage
        loop's the hold (2.5).
    skyhook_zeta : float, optional
        Relative damping [-] the skyhook gains are tuned for (:func:`controllers.skyhook.skyhook_gains`
        on the controller's parameters; default the tunings', 0.7).
    stage_control : bool
        The stage runs its PID+ (on the controller's m_eq) and inversion feedforward (3.21) (default); off:
        the stage hangs on its flexure (all controllers off).
    floor_lead_s : float, optional
        The floor feedforward's prediction tau, psi_f = [a_f, (H + tau) a_f, (H^2 + tau H + tau^2 / 2) a_f],
        as :class:`controllers.avis_controller.AvisController` (default the controller's floor
        feedforward delay, adc + dac + 1/2 samples; 0: the thesis's psi).
    tunings : controllers.tuning.Tunings, optional
        The controller's tunings (a run's ``AvisController.tunings``): the skyhook's zeta and weak
        integrator, the PID+, the feedforward's weak integrators (default the thesis's,
        :mod:`controllers.tuning`).

    Notes
    -----
    The plant's transfer matrix G from [u_v (6), i_m, a_f (6)] to [a_i (6), x_m]
    (:func:`avis_mb.model.lti.plant_lti`, its base acceleration as s times its velocity, which
    keeps the low frequencies accurate) is closed on every frequency by the skyhook's and the
    PID+'s responses (:func:`controllers.lti.skyhook_lti`, :func:`controllers.lti.pid_plus_lti`,
    both on the controller's parameters), each times its path's delay:
    ``[a_i; x_m] = (I + G_c K)^-1 (G_f + G_c U_ff) a_f``.  The compliance is the base
    acceleration per unit stage reference acceleration with the stage loop closed.  The reference's
    feedforward (the stage's and the base's r terms) is modelled as the controller runs it with its
    reference generator: read ``dac + 1/2`` samples ahead, it arrives on time, shaped by the hold's
    magnitude (:meth:`avis_mb.model.delays.IoDelays.reference_feedforward`); the PID+ sees the error
    over the stage feedback path.  Each path's delay is its exact response exp(-s n T) ZOH^holds
    (:meth:`avis_mb.model.delays.PathDelay.response`).

    Returns
    -------
    BaseResponses
        ``transmissibility`` (F, 6, 6) [-] between like axes (m/rad, rad/m between translations
        and rotations), ``compliance`` (F, 6) [1, rad/m], the closed-loop secondary path
        ``voltage`` (F, 6, 6) and the skyhook's ``feedback`` (F, 6) on ``f_hz``, complex.
    """
    p = model.params
    cmodel = model if controller_params is None else AvisModel(controller_params)
    cp = cmodel.params
    f = np.asarray(f_hz, dtype=float)
    s = 2j * np.pi * f
    nf = len(f)
    delays = IoDelays.from_params(p)
    if delay_samples is not None:
        delays = IoDelays(fs_hz=delays.fs_hz, adc_samples=0, dac_samples=delay_samples)  # the transport only
    ref_ff = IoDelays.from_params(cp).reference_feedforward if delay_samples is None else delays.reference_feedforward
    d_sky, d_ff = delays.skyhook.response(f), delays.floor_feedforward.response(f)
    d_stage, d_ref = delays.stage_feedback.response(f), ref_ff(f)  # d_ref: the previewed reference, on time
    lead = IoDelays.from_params(cp).floor_feedforward.seconds if floor_lead_s is None else float(floor_lead_s)
    t = tunings or Tunings()
    if skyhook_zeta is not None:
        t = dataclasses.replace(t, skyhook=dataclasses.replace(t.skyhook, zeta=float(skyhook_zeta)))
    # the plant (true parameters) and the controller's blocks (its parameters), on the grid
    # [a_i (6), x_m] per [u_v (6), i_m, a_f (6)]; a_i as s v_i, accurate at low frequency
    G = np.moveaxis(plant_lti(model, base_output="velocity")(s), -1, 0).reshape(nf, 7, 13)
    G[:, :6] *= s[:, None, None]
    Gc, Gf = G[:, :, :7], G[:, :, 7:]
    Kv = np.zeros((nf, 6), dtype=complex)
    if skyhook:  # u_v = -Kv a_i: the skyhook's response, a diagonal
        Kv = -np.einsum("iif->fi", skyhook_lti(cmodel, t.skyhook)(s).reshape(6, 6, nf))
    K = pid_plus_lti(cp, t.pid_plus)(s).reshape(nf) if stage_control else np.zeros(nf, dtype=complex)
    # the loops closed around G: [u_v, i_m] = -Kfb [a_i, x_m] + the feedforwards, each over its path
    Kfb = np.zeros((nf, 7, 7), dtype=complex)
    Kfb[:, np.arange(6), np.arange(6)] = Kv * d_sky[:, None]
    Kfb[:, 6, 6] = K * d_stage
    M = np.eye(7)[None] + Gc @ Kfb
    W = thesis_W(cp)
    rhs = Gf.copy()  # floor acceleration -> [a_i, x_m] with the floor feedforward
    if feedforward:
        if weak_integrators:
            wi = weak_integrator_lti("a_f", axes=("x",), order=t.feedforward.weak_integrator_order,
                                     cutoff_rad_s=2 * np.pi * t.feedforward.weak_integrator_hz)(s).reshape(2, nf)
            H, H2 = wi[0], wi[1]  # H a_f, H^2 a_f
        else:
            H = 1.0 / s
            H2 = H * H
        # psi_f = [a_f, v_f + tau a_f, q_f + tau v_f + tau^2 a_f / 2] with v_f = H a_f, q_f = H^2 a_f
        g = np.stack([np.ones(nf), H + lead, H2 + lead * H + lead**2 / 2], axis=1)  # (F, 3)
        w_f = np.einsum("ikj,fk->fij", W[:, :18].reshape(6, 3, 6), g)  # volts per a_f, (F, 6, 6)
        rhs = rhs + Gc[:, :, :6] @ (d_ff[:, None, None] * w_f)
    T = np.linalg.solve(M, rhs)[:, :6]
    Tv = np.linalg.solve(M, Gc[:, :, :6])[:, :6] * d_sky[:, None, None]  # command -> measured a_i: the skyhook path
    # compliance: reference r = r'' / s^2, the PID+ over the stage path, the feedforwards previewed
    r = 1.0 / s**2
    u_r = np.zeros((nf, 7), dtype=complex)
    if stage_control:
        stage_ff = np.array([cp.stage.body.mass, cp.stage.damping, cp.stage.stiffness]) / cp.stage.force_constant
        u_r[:, 6] = (K * d_stage + d_ref * (stage_ff @ np.stack([s * s, s, np.ones(nf)]))) * r
    if feedforward:
        psi_r = np.stack([s**3, s**2, s, np.ones(nf)], axis=1) * r[:, None]
        u_r[:, :6] = d_ref[:, None] * (psi_r @ W[:, 18:22].T)
    C = np.linalg.solve(M, (Gc @ u_r[:, :, None]))[:, :6, 0]
    return BaseResponses(f_hz=f, transmissibility=T, compliance=C, voltage=Tv, feedback=Kv)
