"""Skyhook damping of the base (3.19): weak-integrated base acceleration times k_v.

The base acceleration is integrated by a first-order weak integrator
H = 1 / (s + w_i) (3.15 with n = 1, w_i = 1 rad/s) and fed back as a damping
force ``F = -c v_hat`` per axis; the VCM voltage is ``V = R F / k_f`` (the
electrical pole at R / (2 pi L) is far above the base modes).  The gains c
(the thesis's k_v, here in N s/m and N m s/rad) are tuned per axis so the
base modes get a relative damping of about 0.7.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from avis_mb.model.coordinates import BASE, DYNAMIC
from avis_mb.model.multibody import AvisModel

from .filters import tf_filter, weak_integrator_tf
from .tuning import SKYHOOK

__all__ = ["skyhook_gains", "closed_loop_damping", "Skyhook"]

Array = NDArray[np.float64]


def skyhook_gains(model: AvisModel, zeta: float = SKYHOOK.zeta) -> Array:
    """Per-axis skyhook damping c_i = 2 zeta sqrt(k_i m_i) - d_i [N s/m, N m s/rad].

    ``m_i`` is the base block of the mass matrix at rest (stage and compliant
    mode included), ``k_i``, ``d_i`` the suspension's.  A modal estimate; the
    damping it achieves on the coupled model is what :func:`closed_loop_damping`
    reports.  Negative values (a suspension already damped beyond zeta) are set to zero.

    Parameters
    ----------
    model : AvisModel
        The controller's model (mass matrix at q = 0, suspension stiffness [N/m, N m/rad] and
        damping [N s/m, N m s/rad]).
    zeta : float
        Target relative damping of each base mode [-] (thesis: about 0.7).

    Returns
    -------
    ndarray, shape (6,)
        Skyhook gains c (k_v of (3.19)) per base axis [N s/m, N m s/rad], >= 0.
    """
    m = np.diag(model.mass_matrix(np.zeros(14)))[BASE]
    k, d = model.params.suspension.stiffness, model.params.suspension.damping
    return np.maximum(2 * zeta * np.sqrt(k * m) - d, 0.0)


def closed_loop_damping(model: AvisModel, gains: Array) -> tuple[Array, Array]:
    """Natural frequencies [Hz] and relative damping of the 8 modes with ideal skyhook (F = -c v_b).

    From the linearised model at rest; returns the modes sorted by frequency.  The skyhook
    force acts on the base velocity directly (no weak integrator, no VCM dynamics or delay).

    Parameters
    ----------
    model : AvisModel
        The model to linearise at q = 0, v = 0.
    gains : ndarray, shape (6,)
        Skyhook damping per base axis [N s/m, N m s/rad] (e.g. :func:`skyhook_gains`).

    Returns
    -------
    f_n : ndarray, shape (n_modes,)
        Natural frequencies |lambda| / (2 pi) of the closed-loop oscillatory modes (eigenvalues
        with Im > 0; 8 when all are underdamped) [Hz], ascending.
    zeta : ndarray, shape (n_modes,)
        Their relative damping -Re(lambda) / |lambda| [-].
    """
    q0 = np.zeros(14)
    lin = model.linearize(q0, q0, model.bias_forces(q0, q0)[DYNAMIC])
    a = lin.A.copy()
    c = np.zeros((8, 16))
    c[:6, 8:14] = np.diag(gains)
    a -= lin.B @ c
    lam = np.linalg.eigvals(a)
    lam = lam[lam.imag > 0]
    wn = np.abs(lam)
    order = np.argsort(wn)
    return wn[order] / (2 * np.pi), (-lam.real / wn)[order]


class Skyhook:
    """Skyhook block: ``step(base_acc) -> voltages``.

    Parameters
    ----------
    gains : ndarray, shape (6,)
        Damping per axis [N s/m, N m s/rad].
    force_constant, resistance : float
        VCM k_f [N/A] and R [Ohm] for V = R F / k_f.
    fs_hz : float
        Sample rate [Hz].
    cutoff_rad_s : float
        Weak integrator cut-off w_i [rad/s] (thesis: 1 rad/s).
    order : int
        Order n of the weak integrator (3.15) (thesis (3.19): 1, acceleration to velocity).
    """

    def __init__(self, gains: Array, force_constant: float, resistance: float, fs_hz: float,
                 cutoff_rad_s: float = SKYHOOK.integrator_cutoff_rad_s, order: int = SKYHOOK.integrator_order) -> None:
        num, den = weak_integrator_tf(order, cutoff_rad_s)
        self.velocity = tf_filter(num, den, fs_hz, channels=6)
        self.gain_v = -np.asarray(gains, dtype=float) * resistance / force_constant  # V per (m/s)
        self._out = np.zeros(6)

    def step(self, base_acc: Array) -> Array:
        """Voltages for this sample [V] (an internal buffer).

        V = -(R / k_f) c H a_i with the weak integrator H of (3.15) (n = 1), the feedback
        C_FB,i of (3.19).

        Parameters
        ----------
        base_acc : ndarray, shape (6,)
            Measured base acceleration [m/s^2, rad/s^2].

        Returns
        -------
        ndarray, shape (6,)
            Skyhook VCM voltages [V] (an internal buffer the next call overwrites).
        """
        np.multiply(self.gain_v, self.velocity.step(base_acc)[0], out=self._out)
        return self._out
