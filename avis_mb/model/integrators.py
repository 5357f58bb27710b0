"""Fixed-step integrators of the plants' reference (non-compiled) backends."""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["rk4_step", "rk4_held_voltage"]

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


def rk4_held_voltage(rhs: Callable[[float, Array, Array], Array], x: Array, currents: Array, voltages: Array,
                     resistance: float, inductance: float, dt: float, substeps: int) -> tuple[Array, Array]:
    """One sample of the mechanics by RK4 while the VCM currents follow a held voltage exactly.

    Over each of ``substeps`` steps of ``dt`` the currents are the exact response of
    L di/dt + R i = V, i(t) = V / R + (i_0 - V / R) exp(-t R / L) (at the step's start, middle and
    end for the four stages); the mechanical state x' = rhs(t, x, i) is integrated by classical RK4.

    Parameters
    ----------
    rhs : callable
        ``rhs(t, x, i)`` -> dx/dt, t the time into the step [s]; its result may be a reused buffer.
    x : ndarray
        Mechanical state [q, v] at the sample's start (not changed).
    currents : ndarray
        VCM currents at the sample's start [A] (not changed).
    voltages : ndarray
        The held VCM voltages [V], one per current.
    resistance, inductance : float
        Armature resistance [Ohm] and inductance [H] of every VCM.
    dt : float
        Step [s].
    substeps : int
        Steps per sample.

    Returns
    -------
    x : ndarray
        Mechanical state at the sample's end.
    currents : ndarray
        VCM currents at the sample's end [A].
    """
    i_ss = voltages / resistance
    e_half, e_full = np.exp(-0.5 * dt * resistance / inductance), np.exp(-dt * resistance / inductance)
    x, i0 = x.copy(), currents.copy()
    for k in range(substeps):
        t0 = k * dt
        i_half = i_ss + (i0 - i_ss) * e_half
        i_end = i_ss + (i0 - i_ss) * e_full
        k1 = rhs(t0, x, i0).copy()
        k2 = rhs(t0 + dt / 2, x + (dt / 2) * k1, i_half).copy()
        k3 = rhs(t0 + dt / 2, x + (dt / 2) * k2, i_half).copy()
        k4 = rhs(t0 + dt, x + dt * k3, i_end)
        x += (dt / 6) * (k1 + 2.0 * (k2 + k3) + k4)
        i0 = i_end
    return x, i0
