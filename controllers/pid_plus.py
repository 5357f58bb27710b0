"""PID+ stage feedback (3.22): PID with phase lead at the crossover and a second-order roll-off."""

from __future__ import annotations

import numpy as np

from .filters import ChannelFilter, tf_filter
from .tuning import PID_PLUS

__all__ = ["pid_plus_tf", "pid_plus"]


def pid_plus_tf(m_eq: float, crossover_hz: float = PID_PLUS.crossover_hz, alpha: float = PID_PLUS.alpha,
                zeta_n: float = PID_PLUS.zeta_n, zeta_d: float = PID_PLUS.zeta_d) -> tuple[np.ndarray, np.ndarray]:
    """K(s) of (3.22), numerator and denominator (highest power first).

    ``tau_i = sqrt(1/alpha) / w_c``, ``tau_p = 1 / (sqrt(1/alpha) w_c)``,
    ``k_p = m_eq w_c^2 / sqrt(1/alpha)`` and
    ``K = k_p (s^2 tau_i^2 + 2 zeta_n tau_i s + 1) / (s tau_i (s^2 tau_p^2 + 2 zeta_d tau_p s + 1))``.

    Parameters
    ----------
    m_eq : float
        Equivalent mass of (3.20), m / k_f [A s^2/m]; K is then in [A/m].
    crossover_hz : float
        Target crossover w_c / (2 pi) [Hz] (default :data:`controllers.tuning.PID_PLUS`: 100 Hz, thesis).
    alpha : float
        Lead ratio (default 0.1, thesis).
    zeta_n, zeta_d : float
        Damping of the complex zeros and of the roll-off poles (default 1/sqrt(2), thesis).

    Returns
    -------
    num, den : ndarray
        K(s) [A/m], highest power first.
    """
    wc = 2 * np.pi * crossover_hz
    g = np.sqrt(1 / alpha)
    tau_i, tau_p, k_p = g / wc, 1 / (g * wc), m_eq * wc**2 / g
    num = k_p * np.array([tau_i**2, 2 * zeta_n * tau_i, 1.0])
    den = tau_i * np.array([tau_p**2, 2 * zeta_d * tau_p, 1.0, 0.0])
    return num, den


def pid_plus(m_eq: float, fs_hz: float, **design: float) -> ChannelFilter:
    """The PID+ of (3.22) discretised (bilinear) as a one-channel block: step(e) -> current [A].

    Parameters
    ----------
    m_eq : float
        Equivalent mass m / k_f [A s^2/m].
    fs_hz : float
        Sample rate [Hz] (the controller model's ``io.fs_hz``).
    **design : float
        Passed to :func:`pid_plus_tf` (crossover_hz, alpha, zeta_n, zeta_d).

    Returns
    -------
    ChannelFilter
    """
    num, den = pid_plus_tf(m_eq, **design)
    return tf_filter(num, den, fs_hz, channels=1)
