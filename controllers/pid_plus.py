"""PID+ stage feedback (3.22): PID with phase lead at the crossover and a second-order roll-off."""

from __future__ import annotations

import numpy as np

from .filters import ChannelFilter, tf_filter

__all__ = ["pid_plus_tf", "pid_plus"]


def pid_plus_tf(m_eq: float, crossover_hz: float = 100.0, alpha: float = 0.1, zeta_n: float = 1 / np.sqrt(2),
                zeta_d: float = 1 / np.sqrt(2)) -> tuple[np.ndarray, np.ndarray]:
    """K(s) of (3.22), numerator and denominator (highest power first).

    ``tau_i = sqrt(1/alpha) / w_c``, ``tau_p = 1 / (sqrt(1/alpha) w_c)``,
    ``k_p = m_eq w_c^2 / sqrt(1/alpha)`` and
    ``K = k_p (s^2 tau_i^2 + 2 zeta_n tau_i s + 1) / (s tau_i (s^2 tau_p^2 + 2 zeta_d tau_p s + 1))``.

    Parameters
    ----------
    m_eq : float
        Equivalent mass of (3.20), m / k_f [A s^2/m]; K is then in [A/m].
    crossover_hz : float
        Target crossover w_c / (2 pi) [Hz] (thesis: 100 Hz).
    alpha : float
        Lead ratio (thesis: 0.1).
    """
    wc = 2 * np.pi * crossover_hz
    g = np.sqrt(1 / alpha)
    tau_i, tau_p, k_p = g / wc, 1 / (g * wc), m_eq * wc**2 / g
    num = k_p * np.array([tau_i**2, 2 * zeta_n * tau_i, 1.0])
    den = tau_i * np.array([tau_p**2, 2 * zeta_d * tau_p, 1.0, 0.0])
    return num, den


def pid_plus(m_eq: float, fs_hz: float = 9000.0, **design: float) -> ChannelFilter:
    """The PID+ of (3.22) discretised (bilinear) as a one-channel block: step(e) -> current [A].

    ``design`` is passed to :func:`pid_plus_tf` (crossover_hz, alpha, zeta_n, zeta_d).
    """
    num, den = pid_plus_tf(m_eq, **design)
    return tf_filter(num, den, fs_hz, channels=1)
