"""Online adaptation of the stage feedforward (3.21) with the filtered-error Kalman update.

Parameters theta = [m_eq, m_eq d/m, m_eq k/m] of I_FF = theta . [r'', r', r] (3.39).
The filtered error (3.46) is ``e_f = N(q) P2_hat^-1(q) e`` with the noise-shaping
band-pass N (5-500 Hz by default, two high-frequency poles so N P2_hat^-1 is
proper) and P2_hat = k_f / (m s^2 + d s + k) of the controller's model.  In
closed loop the feedback current supplies what the feedforward misses, so the
error model uses the feedforward error it implies,

    e_f = N [ P2_hat^-1 e + I_fb ] = N psi^T (theta_true - theta_hat),

with e the encoder error at the time the encoder was read, I_fb the feedback
current that drove the stage then (the controller's output ``adc + dac``
samples earlier) and psi = [r'', r', r] at that same time; with the feedback
off this is (3.46) itself.  The regressor is filtered by the same N (3.47).

The law is judged by the "modified" filtered error (as the base adaptation's, see
:mod:`controllers.base_adaptation`): with I_ff = psi^T theta_used the feedforward current of
that same time,

    e_f = N [ P2_hat^-1 e + I_fb + I_ff ] - (N psi)^T theta_hat,

the error of the current parameters rather than of those the delayed, filtered measurement
reflects.  The two agree while theta moves slowly (the fixed points are the same), but the
plain form (``error="plain"``) carries N's memory (its 5 Hz high-pass, a 32 ms time constant)
and the loop's delay between a parameter change and the error it is judged by.  At switch-on
from 10 % of nominal the first updates move theta within milliseconds, along (N psi) P0, where
the m column opposes the k column (N r'' = -w^2 N r at the fundamental); the plain error still
shows the old parameters' error for some 80 samples, so the law keeps pushing: m_eq went to its
bound 0 and m_eq k/m to 1.6x its true value, and the stage error doubled (seed 11: from 3.4 to
6.3 um, 5.6 um without the base adaptation).  The modified error sees each update at the next
sample: m_eq k/m approaches the truth from below (0.7-0.85x in the first 0.25 s) and the stage
error falls from switch-on on.  m_eq still drops to its bound for some 20 ms: the first samples,
at one phase of the fundamental, tell the law only the combination k - w^2 m (per unit of m_eq),
and the diagonal P0 splits the correction between the columns by their filtered regressors,
whose m and k entries have opposite signs; the stage error decreases while m_eq is there, and
m_eq rises once the reference's phase has moved on (``scripts/stage_switch_on.py`` draws both
forms).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from avis_mb.model.delays import IoDelays
from avis_mb.model.errors import ConfigError
from avis_mb.model.parameters import AvisParameters

from .adaptation import Safeguards, block_law
from ._kernels import filter_bank_step
from .filters import FilterBank, tf_filter
from .tuning import LAW, NOISE_SHAPING, STAGE_ADAPTATION, NoiseShapingTuning

__all__ = ["noise_shaping_tf", "StageAdaptation"]

Array = NDArray[np.float64]


def noise_shaping_tf(f_low_hz: float = NOISE_SHAPING.f_low_hz, f_high_hz: float = NOISE_SHAPING.f_high_hz,
                     high_order: int = NOISE_SHAPING.high_order,
                     low_order: int = NOISE_SHAPING.stage_low_order) -> tuple[Array, Array]:
    """N(s) = (s / (s + w_l))^l (w_h / (s + w_h))^n: the band-pass of (3.46), unit gain in band.

    ``low_order`` zeros at s = 0 (6 for the base, whose P2^-1 has 1/s^2: two cancel it and
    four leave a fourth-order high-pass), ``high_order`` poles at the upper corner (enough to
    make N P2^-1 proper).

    Parameters
    ----------
    f_low_hz : float
        Lower corner w_l / (2 pi) [Hz], > 0.
    f_high_hz : float
        Upper corner w_h / (2 pi) [Hz], > f_low_hz.
    high_order : int
        n, the poles at the upper corner.
    low_order : int
        l, the zeros at s = 0 and poles at the lower corner (the stage's default 1, the base's 6).

    Returns
    -------
    num : ndarray, shape (low_order + 1,)
        Numerator w_h^n s^l in s, highest power first.
    den : ndarray, shape (low_order + high_order + 1,)
        Denominator (s + w_l)^l (s + w_h)^n in s, highest power first.

    Raises
    ------
    ConfigError
        Unless 0 < f_low_hz < f_high_hz.
    """
    if not 0 < f_low_hz < f_high_hz:
        raise ConfigError(f"noise-shaping band must satisfy 0 < f_low < f_high, got {f_low_hz} and {f_high_hz} Hz")
    wl, wh = 2 * np.pi * f_low_hz, 2 * np.pi * f_high_hz
    num = np.r_[wh**high_order, np.zeros(low_order)]
    den = np.polymul(np.poly(-wl * np.ones(low_order)), np.poly(-wh * np.ones(high_order)))
    return num, den


class StageAdaptation:
    """Filtered-error Kalman adaptation of the stage feedforward.

    Parameters
    ----------
    params : AvisParameters
        The controller's model: P2_hat and the I/O delays come from it.
    theta0 : ndarray, shape (3,)
        Initial feedforward parameters [A s^2/m, A s/m, A/m].
    sigma0 : ndarray, shape (3,)
        Initial standard deviation of the parameters (P0 = diag(sigma0^2)).
    r_noise : float
        Variance R of the filtered error [A^2] (default :data:`controllers.tuning.STAGE_ADAPTATION`).
    q_drift : ndarray, shape (3,), optional
        Standard deviation of the parameter drift per sample (Q = diag(q^2)).
    f_low_hz, f_high_hz : float
        Pass band of N (default :data:`controllers.tuning.NOISE_SHAPING`).
    guards : Safeguards, optional
    law : str
        "fekf" (the Kalman form), or the baselines "ferls" (Q = 0, ``forgetting``) and "felms"
        (normalised step ``mu``), all on the same filtered error and regressor.
    forgetting : float
        RLS forgetting factor lambda in (0, 1] (``law="ferls"`` only).
    mu : float
        Normalised LMS step in (0, 2) (``law="felms"`` only).
    error : str
        "modified" (default): the innovation N [P2_hat^-1 e + I_fb + I_ff] - (N psi)^T theta_hat
        of the current parameters; "plain": the filtered error (3.46) N [P2_hat^-1 e + I_fb]
        of the parameters in use when the encoder was read (the thesis's form, kept to compare).
    noise_shaping : controllers.tuning.NoiseShapingTuning, optional
        N's orders (default :data:`controllers.tuning.NOISE_SHAPING`).
    lms_eps : float, optional
        The normalised LMS step's guard against division by zero ("felms" only).

    Raises
    ------
    ConfigError
        An invalid pass band, an unknown ``law`` or ``error``, or a bad ``forgetting`` or ``mu``.
    """

    def __init__(self, params: AvisParameters, theta0: Array, sigma0: Array, r_noise: float = STAGE_ADAPTATION.r_noise,
                 q_drift: Array | None = None, f_low_hz: float = NOISE_SHAPING.f_low_hz,
                 f_high_hz: float = NOISE_SHAPING.f_high_hz, guards: Safeguards | None = None, law: str = "fekf",
                 forgetting: float = LAW.rls_forgetting, mu: float = LAW.lms_step, error: str = "modified",
                 noise_shaping: NoiseShapingTuning | None = None, lms_eps: float = LAW.lms_eps) -> None:
        if error not in ("modified", "plain"):
            raise ConfigError(f"error must be 'modified' or 'plain', got '{error}'")
        st, io = params.stage, params.io
        fs = io.fs_hz
        self.delay = IoDelays.from_params(params).transport_samples  # the feedback current's, ADC + DAC
        ns = NOISE_SHAPING if noise_shaping is None else noise_shaping
        num_n, den_n = noise_shaping_tf(f_low_hz, f_high_hz, high_order=ns.high_order, low_order=ns.stage_low_order)
        inv_p2 = np.array([st.body.mass, st.damping, st.stiffness]) / st.force_constant
        self.error_filter = tf_filter(np.polymul(num_n, inv_p2), den_n, fs, 1)  # N P2_hat^-1
        self.fb_filter = tf_filter(num_n, den_n, fs, 1)  # N on I_fb
        self.regressor_filter = tf_filter(num_n, den_n, fs, 3)  # N on psi
        q = None if q_drift is None else np.diag(np.asarray(q_drift, dtype=float) ** 2)
        guards = guards or Safeguards()
        guards = dataclasses.replace(guards, checkpoint_updates=guards.checkpoint_updates
                                     or max(int(round(guards.tuning.checkpoint_s * fs)), 1))
        self._fs = fs
        self.events: list[dict] = []
        """The guard's events: {"t_s": time since the start [s], "cause", "action"} in order."""
        self.sigma0 = np.array(sigma0, dtype=float)
        self.law = block_law(law, np.asarray(theta0, dtype=float)[None, :], np.diag(np.asarray(sigma0) ** 2),
                             R=r_noise, Q=q, guards=guards, forgetting=forgetting, mu=mu, eps=lms_eps)
        self._fb = np.zeros(self.delay + 1)
        self.modified = error == "modified"
        # theta as returned (and used by the feedforward) at the last delay + 1 samples, same ring as _fb
        self._theta_used = np.tile(np.asarray(theta0, dtype=float), (self.delay + 1, 1))
        self._w = self.law.W[0]  # a view of the law's parameters (updated in place)
        self._k = 0
        # the three filters in one bank on u = [e, I_fb (+ I_ff with the modified error) delayed, r'', r', r]
        self._bank = FilterBank([(self.error_filter, 0), (self.fb_filter, 1), (self.regressor_filter, 2)], 5)
        self._phi = self._bank.y[2:5]
        self._ef = np.zeros(1)

    def block_view(self) -> tuple[Array, ...]:
        """The buffers of :meth:`step`, for a compiled loop that runs it on them (then :meth:`block_done`).

        Returns
        -------
        tuple
            (feedback ring, theta ring (delay + 1, 3), the filter bank's P, T, X, wk, u, y, the filtered
            error (1)).
        """
        b = self._bank
        return self._fb, self._theta_used, b.P, b.T, b.X, b.wk, b.u, b.y, self._ef

    @property
    def samples(self) -> int:
        """Samples stepped so far."""
        return self._k

    def block_done(self, n: int) -> None:
        """Count ``n`` samples a compiled loop stepped on :meth:`block_view`'s buffers.

        Parameters
        ----------
        n : int
            Samples.
        """
        self._k += int(n)

    @property
    def theta(self) -> Array:
        """Current parameters [m_eq, m_eq d/m, m_eq k/m]."""
        return self.law.W[0]

    @property
    def theta_std(self) -> Array | None:
        """Standard deviation of each parameter now, sqrt of the diagonal of P [A s^2/m, A s/m, A/m].

        None for FeLMS, which keeps no covariance.
        """
        P = getattr(self.law, "P", None)
        return None if P is None else np.sqrt(np.diag(P[0]))

    @property
    def sigma_ratio(self) -> Array | None:
        """Each parameter's standard deviation now over its prior's (1: nothing learnt), or None (FeLMS)."""
        std = self.theta_std
        return None if std is None else std / self.sigma0

    def step(self, error: float, feedback_current: float, r_meas: Array, adapt: bool = True) -> Array:
        """One sample.

        Parameters
        ----------
        error : float
            r - encoder at the time the encoder was read [m].
        feedback_current : float
            The PID+ output of this sample [A] (delayed here by adc + dac samples).
        r_meas : ndarray, shape (4,)
            Reference at the time the encoder was read [r, r', r'', r'''].
        adapt : bool
            Update the parameters (the filters always run).

        Returns
        -------
        ndarray, shape (3,)
            The current theta = [m_eq, m_eq d/m, m_eq k/m] [A s^2/m, A s/m, A/m] (a view of the
            law's parameters): after one update (3.47)-(3.52) on the filtered error (modified:
            N [P2_hat^-1 e + I_fb + I_ff] - (N psi)^T theta; plain: N [P2_hat^-1 e + I_fb]) and
            the filtered regressor N psi = N [r'', r', r] when ``adapt`` and e_f is finite,
            unchanged otherwise.
        """
        n = len(self._fb)
        i_now = self._k % n
        self._fb[i_now] = feedback_current
        self._k += 1
        bank = self._bank
        u = bank.u
        i_then = self._k % n  # the slot written delay samples ago
        u[0], u[1] = error, self._fb[i_then]
        u[2], u[3], u[4] = r_meas[2], r_meas[1], r_meas[0]
        w, th = self._w, self._theta_used
        if self.modified:  # the whole current then: feedback + feedforward on the theta in use then
            u[1] += th[i_then, 0] * u[2] + th[i_then, 1] * u[3] + th[i_then, 2] * u[4]
        filter_bank_step(bank.P, bank.T, bank.X, bank.wk, u, bank.y)
        ef = bank.y[0] + bank.y[1]
        if self.modified:
            phi = self._phi
            ef -= phi[0] * w[0] + phi[1] * w[1] + phi[2] * w[2]
        if adapt and math.isfinite(ef):
            self._ef[0] = ef
            self.law.update(self._phi, self._ef)
            if len(self.law.events) > len(self.events):
                self.events += [{"t_s": self._k / self._fs, "cause": c, "action": a}
                                for _, c, a in self.law.events[len(self.events):]]
        th[i_now, 0], th[i_now, 1], th[i_now, 2] = w[0], w[1], w[2]
        return w
