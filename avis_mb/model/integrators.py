"""Fixed-step integrators for the 8 dynamic coordinates with the floor prescribed."""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["rk4_step"]

Array = NDArray[np.float64]


def rk4_step(f: Callable[[float, Array], Array], t: float, x: Array, dt: float) -> Array:
    """One classical fourth-order Runge-Kutta step of dx/dt = f(t, x).

    Parameters
    ----------
    f : callable
        Right-hand side ``f(t, x)``.
    t : float
        Time at the start of the step [s].
    x : ndarray
        State at ``t``.
    dt : float
        Step [s].

    Returns
    -------
    ndarray
        State at ``t + dt``; local error O(dt^5).
    """
    k1 = f(t, x)
    k2 = f(t + 0.5 * dt, x + 0.5 * dt * k1)
    k3 = f(t + 0.5 * dt, x + 0.5 * dt * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
