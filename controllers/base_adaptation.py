"""Online adaptation of the base feedforward W (6x22, 132 parameters) with the filtered-error Kalman update.

V_FF = W psi (3.38), psi = [a_f, H a_f, H^2 a_f, r''', r'', r', r] (the floor
state predicted over the I/O delay, see :class:`controllers.avis_controller.AvisController`).
The error is the measured base acceleration (3.44), brought back to the
feedforward's voltage by the controller's secondary path of (3.24)-(3.26),

    P2_hat^-1(s) = P_a^-1 G^-1 / s^2 = (L s + R) / k_f (M s^2 + D s + K) / s^2,

with M, D, K the base block of the controller's model linearised at rest and
its compliant frame mode kept as a local mode on z (:func:`local_modes`; as a
rigid mass P2_hat misses the 156 Hz mode inside N's band, and the z gains'
adaptation then excited it).  The
noise-shaping band-pass N (5-500 Hz) has six zeros at s = 0, six poles at its
lower and two at its upper corner: two zeros cancel the double integrator, the
other four leave N P2_hat^-1 a fourth-order high-pass at 5 Hz, and it is proper.
The stiffness term K / s^2 dominates P2_hat^-1 below the suspension modes: with
only two zeros it would pass everything below 5 Hz (weak-integrator drift and
floor motion there dominated the error 200-fold), and with a second-order
high-pass the band just above 5 Hz, where the weak integrators still distort the
floor estimates, biased the floor gains by 2 % (the a_i,x PSD at the 3rd
harmonic then ends 2.5x above the exact gains' instead of 1.1x).

The voltage the base needed is what was applied minus what the measured
acceleration says was too much, V_needed = V - P2_hat^-1 a_i, V the whole
command (feedback and feedforward).  Filtered by N it is linear in the gains,
N V_needed = (N psi)^T w_true, and the innovation the law uses is

    e_f = N [ V - P2_hat^-1 a_i ] - (N psi)^T w_hat            (cf. 3.46)

the filtered error (3.46) written with the current gains rather than those of
the samples the measurement reflects (the "modified" filtered-error scheme):
the two agree while the gains move slowly, and the modified one keeps the
Kalman update stable when they move fast, because the loop's delay and N's
memory no longer sit between a gain change and the error it is judged by.
V and psi are delayed by the ADC + DAC samples plus one: half a sample for the
DAC's zero-order hold and half for the accelerometers, which report the mean
acceleration over a sample (the delay of P2_hat, which cannot be inverted
causally, moves to the other side).  The update is the block-diagonal
filtered-error Kalman form (3.53): one shared filtered regressor N psi, six
22x22 covariances, scalar innovations.

Tuning that means something: the initial covariance from the stated relative
uncertainty of each parameter, R the filtered-error variance per axis [V^2],
and Q per parameter group, larger for the columns of W that contain the VCM
resistance (it drifts with temperature, 3.52) than for the purely inductive ones.
Q is the drift of a first-order Gauss-Markov process about the prior at switch-on
whose stationary variance is that prior (``BASE_ADAPTATION.drift_stationary_rel``), not
a random walk: a gain the filtered regressor does not reach (the floor gains of an axis
the floor does not move) keeps its prior variance and mean, where the random walk let
its variance grow without bound and its estimate follow the correlated noise, while an
excited gain, whose variance is far below its prior, drifts as by the random walk.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from avis_mb.model.coordinates import DYNAMIC
from avis_mb.model.delays import IoDelays
from avis_mb.model.errors import ConfigError
from avis_mb.model.layout import BASE_ERROR_BANK, BASE_ERROR_IN, PSI
from avis_mb.model.multibody import AvisModel

from ._kernels import base_error_step, subtract_prediction
from .adaptation import Safeguards, block_law
from .filters import FilterBank, tf_filter
from .stage_adaptation import noise_shaping_tf
from .tuning import BASE_ADAPTATION, FORM_ADAPTATION, LAW, NOISE_SHAPING, BaseAdaptationTuning, NoiseShapingTuning

__all__ = ["RESISTANCE_COLUMNS", "base_secondary_path", "local_modes", "BaseErrorFilter", "BaseAdaptation",
           "FormAdaptation"]

Array = NDArray[np.float64]

RESISTANCE_COLUMNS = np.r_[PSI.offset("v_f"):PSI["q_f"].stop, PSI.offset("r2"), PSI.offset("r0")]
"""Columns of W whose gains contain the VCM resistance R (thesis_W: H a_f, H^2 a_f, r'', r)."""


def base_secondary_path(model: AvisModel) -> tuple[Array, Array, Array]:
    """M, D, K (6x6 each) of G = (M s^2 + D s + K)^-1 (3.25): the base block of the model linearised at rest.

    K includes the gravity stiffness of the stage and compliant masses (from the linearisation).
    With the VCMs P_a (3.26) they make the base's secondary path P2 = s^2 G P_a (3.24).

    Parameters
    ----------
    model : AvisModel
        The controller's model, linearised at q = 0, v = 0 (the base and stage at rest).

    Returns
    -------
    M : ndarray, shape (6, 6)
        Mass matrix of the base block [kg, kg m, kg m^2] (the stage and compliant masses rigidly
        attached).
    D : ndarray, shape (6, 6)
        Damping [N s/m, N s, N m s/rad].
    K : ndarray, shape (6, 6)
        Stiffness [N/m, N, N m/rad].
    """
    q0 = np.zeros(14)
    lin = model.linearize(q0, q0, model.bias_forces(q0, q0)[DYNAMIC])
    m8 = model.mass_matrix(q0)[np.ix_(DYNAMIC, DYNAMIC)]
    k8, d8 = -m8 @ lin.A[8:, :8], -m8 @ lin.A[8:, 8:]
    return m8[:6, :6].copy(), d8[:6, :6].copy(), k8[:6, :6].copy()


def local_modes(model: AvisModel) -> dict[int, tuple[float, float, float]]:
    """The compliant frame mode as a mass on a spring along the base's z: {2: (m, d, k)}.

    Eliminating its coordinate from the linearised model gives the base's dynamic stiffness
    G^-1_zz(s) = (M_zz - m) s^2 + D_zz s + K_zz + m s^2 (d s + k) / (m s^2 + d s + k), where
    M_zz of :func:`base_secondary_path` carries m rigidly; the mode couples to no other axis.

    Parameters
    ----------
    model : AvisModel
        The controller's model; its ``params.compliant`` gives the mode.

    Returns
    -------
    dict of int to (float, float, float)
        ``{2: (m, d, k)}``: axis index z, the compliant mass [kg], damping [N s/m] and stiffness
        [N/m].
    """
    c = model.params.compliant
    return {2: (c.body.mass, c.damping, c.stiffness)}


class BaseAdaptation:
    """Filtered-error Kalman adaptation of the base feedforward gains W.

    Parameters
    ----------
    model : AvisModel
        The controller's model: P2_hat, the VCM constants and the I/O delays come from it.
    W0 : ndarray, shape (6, 22)
        Initial gains [V per unit of each psi entry].
    sigma0 : ndarray, shape (6, 22)
        Initial standard deviation of each gain (P0 = diag(sigma0^2) per row); a zero
        keeps that gain fixed (the structural zeros of W).
    r_noise : float or ndarray, shape (6,), optional
        Variance R of the filtered error per axis [V^2].  Default: 1000 times what the
        accelerometer noise alone leaves in it (:meth:`sensor_noise_variance`); with the exact
        gains the filtered error's variance is some 25 times that (the stage's servo noise and
        the floor below the band, which the feedforward does not model), and the extra factor
        keeps the first gain changes gentle (the stage's own loop, on x, is not in P2_hat).
    q_resistance, q_other : float
        Standard deviation of the drift per sample of a gain, relative to its sigma0, for
        the columns containing R (:data:`RESISTANCE_COLUMNS`) and for the others.
    drift_stationary_rel : float, optional
        From switch-on the drift is a first-order Gauss-Markov process about the gains then, with
        this multiple of each gain's prior variance (after the switch-on limit) as its stationary
        variance (:meth:`controllers.adaptation.FeKFBlock.set_drift_prior`): a gain the regressor
        does not reach keeps its prior instead of random-walking; inf: the random walk of (3.52).
        Default ``BASE_ADAPTATION.drift_stationary_rel``.  Kalman law only.
    f_low_hz, f_high_hz : float
        Pass band of N.
    guards : Safeguards, optional
        Bounds in the units of W.
    p2 : (M, D, K) or (M, D, K, modes), optional
        An identified P2_hat (e.g. :func:`identification.experiment.load_p2_base`) instead of
        the model's linearisation; ``modes`` {axis: (m, d, k)} are local modes added to G^-1
        as m s^2 (d s + k) / (m s^2 + d s + k) (default: the model's compliant mode, see
        :func:`local_modes`).
    law : str
        "fekf" (the Kalman form), or the baselines "ferls" (Q = 0, ``forgetting``) and "felms"
        (normalised step ``mu``), all on the same filtered error and regressor.
    forgetting : float
        RLS forgetting factor lambda in (0, 1] (``law="ferls"`` only).
    mu : float
        Normalised LMS step in (0, 2) (``law="felms"`` only).
    p0_voltage : float, optional
        Switch-on limit [V]: at the first update the prior standard deviation of each gain W_ij
        is reduced, where larger, to ``p0_voltage / rms(psi_j)``, with rms(psi_j) the running RMS
        (time constant ``BASE_ADAPTATION.p0_window_s``) of the regressor column before switch-on;
        so no gain's prior uncertainty moves the command by more than ``p0_voltage``.  Default
        ``BASE_ADAPTATION.p0_voltage_rel`` times the VCM voltage limit; 0: no limit.  Kalman and
        RLS laws only (FeLMS has no covariance).
    step_max : float, optional
        The Kalman law's step cap (:class:`controllers.adaptation.FeKFBlock`): one update removes
        at most this share of a row's innovation from its predicted error (default
        ``BASE_ADAPTATION.step_max``; 1: the plain law).  Kalman law only.
    tuning : controllers.tuning.BaseAdaptationTuning, optional
        The defaults above and the prior's window and R's factor (default
        :data:`controllers.tuning.BASE_ADAPTATION`).
    noise_shaping : controllers.tuning.NoiseShapingTuning, optional
        N's orders (default :data:`controllers.tuning.NOISE_SHAPING`).
    lms_eps : float, optional
        The normalised LMS step's guard against division by zero ("felms" only).

    Raises
    ------
    ConfigError
        An unknown ``law``, a bad ``forgetting`` or ``mu``, or an invalid ``r_noise`` (see
        :meth:`BaseErrorFilter.r_noise`).

    Notes
    -----
    The law's ``W`` and ``P`` are in scaled units (``theta = W / scale``).

    Why the switch-on limit: the filtered regressor N psi the update learns from is far smaller
    than the regressor psi the gains act on wherever psi's power lies below N's band, most of all
    for the floor-position columns (160-330x on the x axis); a first update sized by the filtered
    error then moves the command by volts (seed 11 of the adaptive scenario left the 10 V range
    3 ms after switch-on, and the clipping closed a runaway loop).

    Why the step cap: right after switch-on P is its prior, phi^T P phi is many times R, and the
    plain Kalman step is nearly dead-beat; then an error of P2_hat, or on the experiment plant the
    compliant floor and the parasitic modes, feeds each step's voltage change back into the next
    innovations faster than the averaged analysis of :mod:`controllers.adaptation_stability`
    covers (P2_hat errors of 10-20 % ran away on some seeds of the ideal plant; on the experiment
    plant x and theta_y went into a 100 Hz oscillation within 20 ms).  Capping the share of the
    innovation one sample removes keeps every step in the slow regime, where the +-90 deg
    condition decides; once P has shrunk, phi^T P phi < step_max R / (1 - step_max) and the cap is idle.
    """

    def __init__(self, model: AvisModel, W0: Array, sigma0: Array, r_noise: float | Array | None = None,
                 q_resistance: float = BASE_ADAPTATION.q_resistance, q_other: float = BASE_ADAPTATION.q_other,
                 f_low_hz: float = NOISE_SHAPING.f_low_hz, f_high_hz: float = NOISE_SHAPING.f_high_hz,
                 guards: Safeguards | None = None, p2: tuple[Array, Array, Array] | None = None,
                 law: str = "fekf", forgetting: float = LAW.rls_forgetting, mu: float = LAW.lms_step,
                 p0_voltage: float | None = None, drift_stationary_rel: float | None = None,
                 step_max: float | None = None, tuning: BaseAdaptationTuning | None = None,
                 noise_shaping: NoiseShapingTuning | None = None, lms_eps: float = LAW.lms_eps) -> None:
        ta = BASE_ADAPTATION if tuning is None else tuning
        self.filter = BaseErrorFilter(model, 22, f_low_hz, f_high_hz, p2, noise_shaping)
        step_max = ta.step_max if step_max is None else float(step_max)
        if not 0.0 < step_max <= 1.0:
            raise ConfigError(f"step_max must lie in (0, 1], got {step_max}")
        self.drift_stationary_rel = (ta.drift_stationary_rel if drift_stationary_rel is None
                                     else float(drift_stationary_rel))
        if not self.drift_stationary_rel > 0:
            raise ConfigError(f"drift_stationary_rel must be > 0 (inf: a random walk), got {drift_stationary_rel}")
        p = model.params
        self.p0_voltage = (ta.p0_voltage_rel * p.vcm.voltage_limit if p0_voltage is None
                           else float(p0_voltage))
        if not (math.isfinite(self.p0_voltage) and self.p0_voltage >= 0):
            raise ConfigError(f"p0_voltage must be a finite voltage >= 0 [V], got {p0_voltage}")
        self.filter.mean_square_alpha = 1.0 / (ta.p0_window_s * p.io.fs_hz)  # psi's, until switch-on
        self._switched_on = False
        self._p_switch_on: Array | None = None  # diag(P) at switch-on, for sigma_ratio
        self._over = 0
        guards = guards or Safeguards()
        self._n_over = max(int(round(guards.tuning.over_limit_s * p.io.fs_hz)), 1)
        self._fs = p.io.fs_hz
        self.events: list[dict] = []
        """The guard's events: {"t_s": time since the start [s], "cause", "action"} in order."""
        self.p0_limited = 0
        """Gains whose prior variance the switch-on limit reduced (set at the first update)."""
        self.drift_anchored = 0
        """Gains whose drift is anchored to their prior (a Gauss-Markov drift, set at the first update)."""
        self.delay = self.filter.delay
        # the law runs on gains scaled per column (theta = W / scale, phi' = scale * phi): the columns of W
        # span some 20 orders of magnitude, too many for the covariance update in double precision
        sigma0 = np.array(np.broadcast_to(np.asarray(sigma0, dtype=float), (6, 22)))
        W0 = np.array(W0, dtype=float)
        scale = np.max(np.abs(sigma0), axis=0)
        scale[scale == 0] = 1.0
        self.scale = scale
        rel = sigma0 / scale
        q_rel = np.full(22, q_other)
        q_rel[RESISTANCE_COLUMNS] = q_resistance
        P0 = np.stack([np.diag(rel[i] ** 2) for i in range(6)])
        Q = np.stack([np.diag((q_rel * rel[i]) ** 2) for i in range(6)])
        every = guards.checkpoint_updates or max(int(round(guards.tuning.checkpoint_s * p.io.fs_hz)), 1)
        guards = dataclasses.replace(guards, lower=None if guards.lower is None else guards.lower / scale,
                                     upper=None if guards.upper is None else guards.upper / scale,
                                     checkpoint_updates=every)
        self.law = block_law(law, W0 / scale, P0, R=self.filter.r_noise(r_noise, ta.r_noise_factor),
                             Q=Q if np.any(Q) else None, guards=guards, forgetting=forgetting, mu=mu,
                             step_max=step_max, eps=lms_eps)
        self._W = W0.copy()
        self._phi_scaled = np.zeros(22)

    @property
    def last_error(self) -> Array:
        """The filtered error (innovation) of the last sample [V] (6)."""
        return self.filter.last_error

    def block_view(self) -> tuple:
        """What a compiled loop needs to run :meth:`step` itself (then :meth:`block_done`).

        Returns
        -------
        tuple
            (the error filter's :meth:`BaseErrorFilter.block_view`, W, the column scales, the scaled
            regressor (22), whether the law switched on, the samples over the voltage limit so far, the
            samples over it that trip the law).
        """
        return (self.filter.block_view(), self._W, self.scale, self._phi_scaled, self._switched_on, self._over,
                self._n_over)

    def block_done(self, n: int, code: int, over: int) -> None:
        """Take back a compiled loop's ``n`` samples: the last one's filter code and the over-limit count.

        Parameters
        ----------
        n : int
            Samples.
        code : int
            The last sample's :func:`controllers._kernels.base_error_step` result.
        over : int
            Samples in a row over the voltage limit.
        """
        self.filter.block_done(n, code)
        self._over = int(over)

    def _switch_on(self) -> None:
        """At the first update: limit each gain's prior so it moves the command by at most p0_voltage, and
        anchor the drift to that prior."""
        self._switched_on = True
        self.filter.mean_square_alpha = 0.0
        P = getattr(self.law, "P", None)
        if P is None:  # FeLMS: no covariance to limit or to report
            return
        if self.p0_voltage > 0:
            rms = np.sqrt(self.filter.mean_square)
            with np.errstate(divide="ignore"):
                sigma_max = np.where(rms > 0, self.p0_voltage / rms, np.inf)  # [V per unit of psi_j]
            self.p0_limited = self.law.limit_variance((sigma_max / self.scale) ** 2)
        self._p_switch_on = np.einsum("ijj->ij", P).copy()
        if math.isfinite(self.drift_stationary_rel) and hasattr(self.law, "set_drift_prior"):
            self.drift_anchored = self.law.set_drift_prior(self.drift_stationary_rel * self._p_switch_on)
        self.law.checkpoint()  # the limited prior is what a recovery restores

    def set_voltage_map(self, axes_to_amplifiers: Array) -> None:
        """Check the voltage limit where the amplifiers clip: on ``axes_to_amplifiers @ V`` instead of V.

        A controller in the base's axes that drives its plant per leg (:class:`controllers.leg_frames.LegFrames`)
        commands leg voltages J^-T V; an axis voltage beyond the limit says nothing about them (a
        rotation's voltage of 12 V may need 4 V per leg).

        Parameters
        ----------
        axes_to_amplifiers : ndarray, shape (6, 6)
            Axis voltages -> amplifier voltages [V/V].

        Raises
        ------
        ConfigError
            Unless a finite 6 x 6 matrix.
        """
        a = np.asarray(axes_to_amplifiers, dtype=float)
        if a.shape != (6, 6) or not np.all(np.isfinite(a)):
            raise ConfigError(f"the voltage map must be a finite 6 x 6 matrix, got shape {a.shape}")
        self.filter.voltage_map[...] = a

    def sensor_noise_variance(self) -> Array:
        """Variance per axis [V^2] the accelerometers' noise leaves in the filtered error.

        Returns
        -------
        ndarray, shape (6,)
            See :meth:`BaseErrorFilter.sensor_noise_variance`.
        """
        return self.filter.sensor_noise_variance()

    def sigma_ratio(self) -> Array | None:
        """How far the excitation has reached each gain: its standard deviation now over that at switch-on.

        About 1 for a gain the regressor has not excited (nothing learnt about it), well below 1
        for one it has; NaN for the structural zeros of W (no uncertainty).

        Returns
        -------
        ndarray, shape (6, 22) or None
            sqrt(P_jj / P_jj(switch-on)) per gain (None for FeLMS, which has no covariance, or
            before switch-on).
        """
        P = getattr(self.law, "P", None)
        if P is None or self._p_switch_on is None:
            return None
        p0 = self._p_switch_on
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(p0 > 0, np.sqrt(np.einsum("ijj->ij", P) / np.where(p0 > 0, p0, 1.0)), np.nan)

    @property
    def W(self) -> Array:
        """Current gains (6, 22) [V per unit of each psi entry]; updated in place every adapted sample."""
        return self._W

    def step(self, base_acc: Array, v_base: Array, psi: Array, adapt: bool = True) -> Array:
        """One sample.

        Parameters
        ----------
        base_acc : ndarray, shape (6,)
            Measured base acceleration of this sample [m/s^2, rad/s^2].
        v_base : ndarray, shape (6,)
            Base voltages the controller outputs this sample, feedback and feedforward [V] (as
            commanded: a sample the amplifiers clip biases the error; the run reports them).
        psi : ndarray, shape (22,)
            The regressor the feedforward used this sample.
        adapt : bool
            Update the gains (the filters always run).

        Returns
        -------
        ndarray, shape (6, 22)
            The current gains W [V per unit of each psi entry] (:attr:`W`, updated in place):
            with ``adapt``, a finite filtered error and an unfrozen law, after one block-diagonal
            Kalman update (3.47)-(3.53) on the innovation e_f = N [V - P2_hat^-1 a_i] - (N psi)^T W.
        """
        ef, phi = self.filter.step(base_acc, v_base, psi)
        subtract_prediction(self._W, phi, ef)
        if not self._switched_on:
            if not adapt:
                return self._W
            self._switch_on()
        if adapt and self.filter.finite and not self.law.frozen:
            np.multiply(phi, self.scale, out=self._phi_scaled)
            self.law.update(self._phi_scaled, ef)
            if self.filter.over_limit:
                self._over += 1
                if self._over >= self._n_over:  # the amplifier clips: the filtered error is wrong from here
                    self._over = 0
                    self.law.trip(f"base voltage command beyond the {self.filter.v_limit:g} V limit for "
                                  f"{self._n_over} samples")
            else:
                self._over = 0
            np.multiply(self.law.w, self.scale, out=self._W)
            if len(self.law.events) > len(self.events):
                t = self.filter.samples / self._fs
                self.events += [{"t_s": t, "cause": c, "action": a} for _, c, a in self.law.events[len(self.events):]]
        return self._W


class BaseErrorFilter:
    """The filtered error of the base adaptation and its filtered regressor, one sample at a time.

    N P2_hat^-1 on the measured base acceleration, N on the base voltages and on the regressor,
    both delayed by the base secondary path's samples (:class:`avis_mb.model.delays.IoDelays`),
    in one compiled filter bank; P2_hat^-1 = (L s + R) / k_f (M s^2 + D s + K) / s^2 (3.24)-(3.26)
    with local modes.  Shared by :class:`BaseAdaptation` (one regressor row for all axes) and
    :class:`FormAdaptation` (a full 6x22 regressor).

    Parameters
    ----------
    model : AvisModel
        The controller's model: the VCM constants, delays, noise density and (without ``p2``) P2_hat.
    n_regressor : int
        Entries of the regressor filtered alongside (22 or 132).
    f_low_hz, f_high_hz : float
        Pass band of the noise-shaping filter N [Hz].
    p2 : (M, D, K) or (M, D, K, modes), optional
        An identified P2_hat instead of the model's linearisation (see :class:`BaseAdaptation`).
    noise_shaping : controllers.tuning.NoiseShapingTuning, optional
        N's orders (default :data:`controllers.tuning.NOISE_SHAPING`).
    """

    def __init__(self, model: AvisModel, n_regressor: int, f_low_hz: float = NOISE_SHAPING.f_low_hz,
                 f_high_hz: float = NOISE_SHAPING.f_high_hz, p2: tuple | None = None,
                 noise_shaping: NoiseShapingTuning | None = None) -> None:
        p = model.params
        fs, vcm = p.io.fs_hz, p.vcm
        self._noise_density = p.io.accelerometer_noise_density
        self._noise_sigma = self._noise_density * math.sqrt(fs / 2)
        self.delay = IoDelays.from_params(p).base_adaptation_samples
        if p2 is None:  # the model's base block, its compliant mode as a local mode (not a rigid mass)
            self.M, self.D, self.K = base_secondary_path(model)
            self.modes = local_modes(model)
            for j, (m, _, _) in self.modes.items():
                self.M[j, j] -= m
        else:
            self.M, self.D, self.K = (np.array(m, dtype=float) for m in p2[:3])
            self.modes = dict(p2[3]) if len(p2) > 3 else {}
        ns = NOISE_SHAPING if noise_shaping is None else noise_shaping
        num_n, den_n = noise_shaping_tf(f_low_hz, f_high_hz, high_order=ns.high_order, low_order=ns.base_low_order)
        # N P2_hat^-1 per input axis j as three outputs: N (Ls+R)/k_f s^k / s^2 for k = 0, 1, 2
        num_pa = np.array([vcm.inductance, vcm.resistance]) / vcm.force_constant
        base = np.polymul(num_n, num_pa)  # N (Ls + R) / k_f; N carries s^2 in its numerator
        nums = np.zeros((3, len(den_n)))
        for k in range(3):  # divide by s^(2 - k): drop that many trailing zeros of N's numerator
            coef = base[:len(base) - (2 - k)] if k < 2 else base
            nums[k, len(den_n) - len(coef):] = coef
        self.error_filter = tf_filter(nums, den_n, fs, 6)
        self.fb_filter = tf_filter(num_n, den_n, fs, 6)
        self.regressor_filter = tf_filter(num_n, den_n, fs, n_regressor)
        # each local mode: N (Ls+R)/k_f m (d s + k) / (m s^2 + d s + k) on its axis's acceleration
        self.mode_filters = {j: tf_filter(np.polymul(base, m * np.array([d, k])), np.polymul(den_n, [m, d, k]), fs, 1)
                             for j, (m, d, k) in self.modes.items()}
        u_at = BASE_ERROR_IN.offset
        self._bank = FilterBank([(self.error_filter, u_at("base_acc")), (self.fb_filter, u_at("voltage")),
                                 (self.regressor_filter, BASE_ERROR_IN.size)]
                                + [(f, u_at("base_acc") + j) for j, f in self.mode_filters.items()],
                                BASE_ERROR_IN.size + n_regressor)
        y = self._bank.y
        if y.size != BASE_ERROR_BANK.size + n_regressor + len(self.modes):
            raise RuntimeError(f"base error filter bank: {y.size} outputs, the layout expects "
                               f"{BASE_ERROR_BANK.size + n_regressor + len(self.modes)}")
        # N P2^-1 a = [K D M] [y0; y1; y2], the pieces N (Ls+R)/k_f s^k / s^2 a for k = 0, 1, 2
        self._kdm = np.hstack([self.K, self.D, self.M])
        self.filtered_voltage = y[BASE_ERROR_BANK["filtered_voltage"].slice]
        """N V of the delayed base voltages, this sample [V] (6): the error's first term."""
        self._phi = y[BASE_ERROR_BANK.size:BASE_ERROR_BANK.size + n_regressor]
        self._ring = np.zeros((self.delay + 1, 6 + n_regressor))  # [V, regressor] of the last delay + 1 samples
        self._mode_axes = np.array(list(self.modes), dtype=np.int64)
        self._k = 0
        self._ef = np.zeros(6)
        self.last_error = self._ef
        """The filtered error (innovation) of the last sample [V] (6)."""
        self.finite = True
        """Whether the last sample's filtered error was finite."""
        self.v_limit = p.vcm.voltage_limit
        self.voltage_map = np.eye(6)
        """Axis voltages -> the amplifiers' voltages, which :attr:`v_limit` bounds (the identity; the leg
        voltages J^-T on a plant driven per leg, set by :meth:`BaseAdaptation.set_voltage_map`)."""
        self.mean_square = np.zeros(n_regressor)
        """Running mean square of the regressor while :attr:`mean_square_alpha` > 0 (the caller sets it)."""
        self.mean_square_alpha = 0.0
        self.over_limit = False
        """Whether an amplifier's voltage of the last sample (:attr:`voltage_map` of the base voltages) lay
        beyond the VCM limit +-``v_limit`` [V]."""

    def sensor_noise_variance(self) -> Array:
        """Variance per axis [V^2] the accelerometers' white noise leaves in the filtered error.

        From the discrete N P2_hat^-1 (its controllability Gramian) and the noise density of
        the controller's parameter set, sigma^2 = density^2 fs / 2 per axis.

        Returns
        -------
        ndarray, shape (6,)
            Variance of the filtered error per axis [V^2] due to the accelerometer noise alone.
        """
        out = np.zeros(6)
        for j in range(6):  # the outputs one input axis drives: the K, D, M pieces and its local mode
            filters = [self.error_filter] + ([self.mode_filters[j]] if j in self.mode_filters else [])
            A = sla.block_diag(*[f.A for f in filters])
            B = np.vstack([f.B for f in filters])
            C = sla.block_diag(*[f.C for f in filters])
            D = np.vstack([f.D for f in filters])
            gram = sla.solve_discrete_lyapunov(A, B @ B.T)
            cov = C @ gram @ C.T + D @ D.T
            for i in range(6):
                x = np.r_[self.K[i, j], self.D[i, j], self.M[i, j], [1.0] * (len(filters) - 1)]
                if i != j:
                    x[3:] = 0.0
                out[i] += x @ cov @ x
        return out * self._noise_sigma**2

    def r_noise(self, r_noise: float | Array | None = None, factor: float | None = None) -> Array:
        """R per axis [V^2]: the value given, checked, or by default a multiple of :meth:`sensor_noise_variance`.

        Parameters
        ----------
        r_noise : float or ndarray, shape (6,), optional
            Variance of the filtered error per axis [V^2]; default ``factor`` times the accelerometer
            noise's share.
        factor : float, optional
            That multiple (default ``BASE_ADAPTATION.r_noise_factor``, :mod:`controllers.tuning`).

        Returns
        -------
        ndarray, shape (6,)
            R [V^2].

        Raises
        ------
        ConfigError
            A non-positive or non-finite value, or the default without a sensor-noise density.
        """
        if r_noise is None and not self._noise_sigma > 0:
            raise ConfigError("the default r_noise follows io.accelerometer_noise_density, which is "
                             f"{self._noise_density:g} in the controller's parameters: give r_noise [V^2] explicitly")
        factor = BASE_ADAPTATION.r_noise_factor if factor is None else float(factor)
        r = (factor * self.sensor_noise_variance() if r_noise is None
             else np.asarray(r_noise, dtype=float))
        r = np.array(np.broadcast_to(r, (6,)), dtype=float)
        if not np.all(np.isfinite(r) & (r > 0)):
            raise ConfigError(f"r_noise must be positive and finite [V^2] (one value or six), got {r_noise}")
        return r

    def step(self, base_acc: Array, v_base: Array, regressor: Array) -> tuple[Array, Array]:
        """One sample: N [V - P2_hat^-1 a_i] and the filtered, delayed regressor (buffers reused).

        Parameters
        ----------
        base_acc : ndarray, shape (6,)
            Measured base acceleration [m/s^2, rad/s^2].
        v_base : ndarray, shape (6,)
            Base voltages commanded this sample [V].
        regressor : ndarray, shape (n_regressor,)
            The regressor of this sample (delayed with the voltages before filtering).

        Returns
        -------
        error : ndarray, shape (6,)
            N [V - P2_hat^-1 a_i] of the delayed voltages [V] (:attr:`last_error`, which the caller
            turns into the innovation by subtracting its prediction in place).
        regressor : ndarray, shape (n_regressor,)
            N applied to the delayed regressor.
        """
        # the commands of adc + dac + 1 samples ago: the measurement reflects them through the DAC's
        # zero-order hold and the accelerometers' mean over a sample, half a sample each
        bank = self._bank
        code = base_error_step(bank.P, bank.T, bank.X, bank.wk, bank.u, bank.y, self._ring, self._k, base_acc, v_base,
                               regressor, self._kdm, self._mode_axes, self.v_limit, self.voltage_map, self.mean_square,
                               self.mean_square_alpha, self._ef)
        self.finite, self.over_limit = code > 0, code == 2
        self._k += 1
        return self._ef, self._phi

    @property
    def samples(self) -> int:
        """Samples stepped so far."""
        return self._k

    def block_view(self) -> tuple:
        """The buffers of :meth:`step`, for a compiled loop that runs it on them (then :meth:`block_done`).

        Returns
        -------
        tuple
            (the bank's P, T, X, wk, u, y, the ring, [K D M], local-mode axes, voltage map, mean square,
            filtered error (6)).
        """
        b = self._bank
        return (b.P, b.T, b.X, b.wk, b.u, b.y, self._ring, self._kdm, self._mode_axes, self.voltage_map,
                self.mean_square, self._ef)

    def block_done(self, n: int, code: int) -> None:
        """Count ``n`` samples a compiled loop stepped; ``code`` is the last one's of the compiled step.

        Parameters
        ----------
        n : int
            Samples.
        code : int
            The last sample's result (0: not finite, 1: finite, 2: finite with a voltage over the limit).
        """
        self._k += int(n)
        self.finite, self.over_limit = code > 0, code == 2


class FormAdaptation:
    """Filtered-error Kalman adaptation of the extended or nonlinear base feedforward through its regressor.

    Both forms are linear in theta = [pi_stage (10), k_s (6), d_s (6)] (the stage's inertial
    parameters and the suspension): ``V = Phi_V theta`` with the voltage regressor
    ``Phi_V = (R Phi + L dPhi/dt) / k_f`` (6x22).  For the extended form Phi = Phi(d) and
    dPhi/dt = Phi(dd) exactly (:meth:`controllers.feedforward.ExtendedFeedforward.regressor`);
    for the nonlinear form Phi is Pinocchio's joint-torque regressor at the base estimate
    (:meth:`controllers.feedforward.NonlinearFeedforward.regressor`) and dPhi/dt its backward
    difference over one sample.  The filtered error is the
    base's (see :class:`BaseAdaptation`); the regressor, a full 6x22 matrix (not one row shared
    by all axes), is delayed and filtered by N entry by entry and drives the full-covariance
    filtered-error Kalman update (3.47)-(3.52) over the 22 parameters, scaled by ``sigma0``.
    The feedforward takes the new theta at each of its re-linearisations.

    Parameters
    ----------
    model : AvisModel
        The controller's model.
    form : ExtendedFeedforward or NonlinearFeedforward
        The feedforward to adapt (the controller's); it receives theta through :meth:`push`.
    theta0, sigma0 : ndarray, shape (22,)
        Initial parameters and their standard deviations.
    r_noise : float or ndarray, shape (6,), optional
        Variance R of each filtered error [V^2] (default as for :class:`BaseAdaptation`).
    q_rel : float
        Drift per sample relative to sigma0 (Q); 0: none.
    f_low_hz, f_high_hz : float
        Pass band of N [Hz].
    guards : Safeguards, optional
        Bounds and divergence guard, in the scaled units theta / sigma0.
    p2 : (M, D, K) or (M, D, K, modes), optional
        An identified P2_hat instead of the model's linearisation (see :class:`BaseAdaptation`).
    noise_shaping : controllers.tuning.NoiseShapingTuning, optional
        N's orders (default :data:`controllers.tuning.NOISE_SHAPING`).
    r_noise_factor : float, optional
        The multiple of the sensor noise's share that R defaults to (see :meth:`BaseErrorFilter.r_noise`).

    Raises
    ------
    ValueError
        When ``form`` has no ``set_theta`` (neither the extended nor the nonlinear feedforward).
    ConfigError
        An invalid ``r_noise`` (see :meth:`BaseErrorFilter.r_noise`).
    """

    def __init__(self, model: AvisModel, form, theta0: Array, sigma0: Array, r_noise: float | Array | None = None,
                 q_rel: float = FORM_ADAPTATION.q_rel, f_low_hz: float = NOISE_SHAPING.f_low_hz,
                 f_high_hz: float = NOISE_SHAPING.f_high_hz,
                 guards: Safeguards | None = None, p2: tuple[Array, Array, Array] | None = None,
                 noise_shaping: NoiseShapingTuning | None = None, r_noise_factor: float | None = None) -> None:
        from .adaptation import FeKF

        self.nonlinear = not hasattr(form, "force_regressor")
        if not hasattr(form, "set_theta"):
            raise ValueError("FormAdaptation adapts the extended or the nonlinear feedforward")
        self.filter = BaseErrorFilter(model, 132, f_low_hz, f_high_hz, p2, noise_shaping)
        self._pred = np.zeros(6)
        self.form = form
        self._fs = model.params.io.fs_hz
        self._phi_prev = None
        vcm = model.params.vcm
        self._r, self._l = vcm.resistance / vcm.force_constant, vcm.inductance / vcm.force_constant
        scale = np.abs(np.asarray(sigma0, dtype=float))
        scale[scale == 0] = 1.0
        self.scale = scale
        self.sigma0 = np.where(np.abs(np.asarray(sigma0, dtype=float)) > 0, np.abs(np.asarray(sigma0, dtype=float)), 1.0)
        rel = np.asarray(sigma0, dtype=float) / scale
        q = np.diag((q_rel * rel) ** 2) if q_rel else None
        self.law = FeKF(np.asarray(theta0, dtype=float) / scale, np.diag(rel**2), R=np.diag(self.filter.r_noise(r_noise, r_noise_factor)), Q=q,
                        guards=guards)
        self._theta = np.array(theta0, dtype=float)
        self._phi_v = np.zeros((6, 22))
        self.push()

    @property
    def theta(self) -> Array:
        """Current parameters [pi_stage, k_s, d_s] (22)."""
        return self._theta

    @property
    def theta_std(self) -> Array:
        """Standard deviation of each parameter now, sqrt of the diagonal of P in the parameters' units (22)."""
        return np.sqrt(np.diag(self.law.P)) * self.scale

    @property
    def sigma_ratio(self) -> Array:
        """Each parameter's standard deviation now over its prior's (22; 1: nothing learnt from the excitation)."""
        return self.theta_std / self.sigma0

    @property
    def last_error(self) -> Array:
        """The filtered error (innovation) of the last sample [V] (6)."""
        return self.filter.last_error

    def voltage_regressor(self, d: Array, dd: Array, q_b: Array | None = None, v_b: Array | None = None) -> Array:
        """Phi_V (6x22) of this sample, V = Phi_V theta (an internal buffer).

        Phi_V = (R Phi + L dPhi/dt) / k_f: extended form Phi(d) and dPhi/dt = Phi(dd); nonlinear
        form Phi at the base estimate and dPhi/dt its backward difference times fs (zero on the
        first call).

        Parameters
        ----------
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2], as the feedforward used it.
        dd : ndarray, shape (21,)
            Its time derivative (extended form only; unused by the nonlinear form).
        q_b : ndarray, shape (6,), optional
            Estimated base pose [m, rad] (nonlinear form only).
        v_b : ndarray, shape (6,), optional
            Estimated base velocity [m/s, rad/s] (nonlinear form only).

        Returns
        -------
        ndarray, shape (6, 22)
            Phi_V [V per unit of each theta entry] (an internal buffer the next call overwrites).
        """
        if self.nonlinear:
            phi = self.form.regressor(d, q_b, v_b)
            prev = phi if self._phi_prev is None else self._phi_prev
            np.multiply(phi, self._r, out=self._phi_v)
            self._phi_v += (self._l * self._fs) * (phi - prev)
            self._phi_prev = phi.copy()
            return self._phi_v
        phi = self.form.regressor(d, dd)  # [Phi(d), Phi(dd)]
        np.multiply(phi[:, :22], self._r, out=self._phi_v)
        self._phi_v += self._l * phi[:, 22:]
        return self._phi_v

    def step(self, base_acc: Array, v_base: Array, d: Array, dd: Array, adapt: bool = True,
             q_b: Array | None = None, v_b: Array | None = None) -> Array:
        """One sample (see :meth:`BaseAdaptation.step`); d, dd (and the base estimate) as the feedforward used them.

        Innovation e_f = N [V - P2_hat^-1 a_i] - (N Phi_V) theta (cf. 3.46), then one
        full-covariance Kalman update (3.47)-(3.52) over the 22 scaled parameters.  The new theta
        reaches the feedforward only through :meth:`push`.

        Parameters
        ----------
        base_acc : ndarray, shape (6,)
            Measured base acceleration of this sample [m/s^2, rad/s^2].
        v_base : ndarray, shape (6,)
            Base voltages the controller outputs this sample, feedback and feedforward [V].
        d : ndarray, shape (21,)
            Disturbance ``[q_f, v_f, a_f, r, r', r'']`` [m, rad; m/s, rad/s; m/s^2, rad/s^2; m, m/s,
            m/s^2], as the feedforward used it.
        dd : ndarray, shape (21,)
            Its time derivative (extended form only).
        adapt : bool
            Update the parameters (the filters always run).
        q_b : ndarray, shape (6,), optional
            Estimated base pose [m, rad] (nonlinear form only).
        v_b : ndarray, shape (6,), optional
            Estimated base velocity [m/s, rad/s] (nonlinear form only).

        Returns
        -------
        ndarray, shape (22,)
            The current theta = [pi_stage (10), k_s (6), d_s (6)] [kg, kg m, kg m^2; N/m, N m/rad;
            N s/m, N m s/rad] (:attr:`theta`, updated in place).
        """
        ef, phi = self.filter.step(base_acc, v_base, self.voltage_regressor(d, dd, q_b, v_b).ravel())
        ef -= np.dot(phi.reshape(6, 22), self._theta, out=self._pred)
        if adapt and self.filter.finite and not self.law.frozen:
            w = self.law.update(phi.reshape(6, 22) * self.scale, ef)
            np.multiply(w, self.scale, out=self._theta)
        return self._theta

    def push(self) -> None:
        """Hand the current theta to the feedforward."""
        self.form.set_theta(self._theta)
