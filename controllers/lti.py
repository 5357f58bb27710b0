"""The controllers' linear blocks as python-control systems with named signals, continuous or discrete.

Each builder takes the tuning of :mod:`controllers.tuning` and the controller's parameter set, as
the discrete-time block of the running controller does, and returns a ``control.StateSpace``:

- continuous (``dt=None``): the design in s, each transfer function in the balanced companion
  form of :func:`avis_mb.model.lti.ss_from_tf`;
- discrete (``dt`` given, normally ``1 / io.fs_hz``): the very matrices of the block the
  controller steps (:class:`controllers.filters.ChannelFilter`: bilinear unless asked otherwise),
  so a discrete closed loop built from them reproduces the controller sample by sample.

The builders:

- :func:`skyhook_lti`: ``a_i[<axis>]`` -> ``u_v[<axis>]``, the skyhook (3.19) with its weak
  integrator (3.15), n = 1;
- :func:`pid_plus_lti`: ``e_m`` -> ``i_m``, the PID+ (3.22);
- :func:`weak_integrator_lti`: ``a_f[<axis>]`` -> ``v_f_hat[<axis>]``, ``q_f_hat[<axis>]``, the
  feedforward's weak integrators (3.15)-(3.16);
- :func:`noise_shaping_lti`: ``e[<axis>]`` -> ``N_e[<axis>]`` (or ``e_m`` -> ``N_e_m``), N of (3.46).
"""

from __future__ import annotations

from collections.abc import Sequence

import control as ct
import numpy as np
import scipy.signal as sig
from numpy.typing import NDArray
from scipy.linalg import block_diag

from avis_mb.model.coordinates import AXES
from avis_mb.model.lti import axis_signals, ss_from_tf
from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import AvisParameters

from .filters import ChannelFilter, tf_filter, weak_integrator, weak_integrator_tf
from .pid_plus import pid_plus, pid_plus_tf
from .skyhook import skyhook_gains
from .stage_adaptation import noise_shaping_tf
from .tuning import (FEEDFORWARD, NOISE_SHAPING, PID_PLUS, SKYHOOK, NoiseShapingTuning, PidPlusTuning,
                     SkyhookTuning)

__all__ = ["skyhook_lti", "pid_plus_lti", "weak_integrator_lti", "noise_shaping_lti", "block_lti"]

Array = NDArray[np.float64]


def _axes(axes: Sequence[str | int]) -> list[str]:
    out = []
    for a in axes:
        if isinstance(a, (int, np.integer)):
            out.append(AXES[int(a)])
        elif a in AXES:
            out.append(a)
        else:
            raise ValueError(f"unknown axis {a!r}: one of {AXES} or an index 0-5")
    return out


def block_lti(block: ChannelFilter, inputs: str | list[str], outputs: str | list[str], gain: Array | float = 1.0,
              name: str | None = None, dt: float | None = None) -> ct.StateSpace:
    """A discrete block (one channel) as a discrete state space, its outputs times ``gain``.

    Parameters
    ----------
    block : ChannelFilter
        The block (``A``, ``B``, ``C``, ``D``, ``dt`` [s]); one channel of it.
    inputs, outputs : str or list of str
        The signal names (one input, one per output of the block).
    gain : float or ndarray, shape (p,)
        Factor on each output.
    name : str, optional
        The system's name.
    dt : float, optional
        The sample time [s] (default ``block.dt``; give the one the block was built for, 1 / fs,
        so that systems built at one rate share one time base exactly).

    Returns
    -------
    control.StateSpace
        ``x[k+1] = A x[k] + B u[k]``, ``y[k] = gain (C x[k] + D u[k])``.
    """
    g = np.reshape(np.asarray(gain, dtype=float), (-1, 1))
    return ct.ss(block.A, block.B, g * block.C, g * block.D, block.dt if dt is None else dt, inputs=inputs,
                 outputs=outputs, name=name)


def _diagonal(systems: list[ct.StateSpace], inputs: list[str], outputs: list[str], name: str) -> ct.StateSpace:
    """Block-diagonal union of systems with one sample time, renamed."""
    A = block_diag(*[s.A for s in systems])
    B = block_diag(*[s.B for s in systems])
    C = block_diag(*[s.C for s in systems])
    D = block_diag(*[s.D for s in systems])
    return ct.ss(A, B, C, D, systems[0].dt, inputs=inputs, outputs=outputs, name=name)


def skyhook_lti(model: AvisModel, tuning: SkyhookTuning = SKYHOOK, axes: Sequence[str | int] = AXES,
                dt: float | None = None) -> ct.StateSpace:
    """The skyhook C_FB,i of (3.19) on each axis: ``u_v = -(R / k_f) c H(s) a_i``.

    H is the weak integrator (3.15) of order n (thesis: 1) and cut-off w_i (thesis: 1 rad/s),
    H = 1 / (s + w_i) for n = 1; c the damping gains of :func:`controllers.skyhook.skyhook_gains`
    for the tuning's zeta (the thesis's k_v) [N s/m, N m s/rad], R / k_f the VCM's resistance over
    force constant [V/N]: the voltage for the damping force, as :class:`controllers.skyhook.Skyhook`.
    The feedback's sign is in the system: the loop is closed by connecting its output to the plant's
    input as is.

    Parameters
    ----------
    model : AvisModel
        The controller's model (gains and VCM constants).
    tuning : controllers.tuning.SkyhookTuning
        zeta [-], the weak integrator's cut-off w_i [rad/s] and order n (default
        :data:`controllers.tuning.SKYHOOK`; a run's is ``Tunings.skyhook``).
    axes : sequence of str or int
        The axes, names of :data:`avis_mb.model.coordinates.AXES` or indices (default all six;
        one axis: a SISO system).
    dt : float, optional
        None: continuous.  A sample time [s]: the weak integrator discretised as
        :class:`controllers.skyhook.Skyhook` does (:func:`controllers.filters.tf_filter`, bilinear,
        at fs = 1 / dt), times its voltage gains.

    Returns
    -------
    control.StateSpace
        Inputs ``a_i[<axis>]`` [m/s^2, rad/s^2], outputs ``u_v[<axis>]`` [V], n states per axis
        (diagonal); name ``skyhook``.
    """
    names = _axes(axes)
    idx = [AXES.index(a) for a in names]
    p = model.params
    c = skyhook_gains(model, tuning.zeta)
    gain_v = -c * p.vcm.resistance / p.vcm.force_constant  # V per m/s
    num, den = weak_integrator_tf(tuning.integrator_order, tuning.integrator_cutoff_rad_s)
    if dt is None:
        one = ss_from_tf(num, den)
        per = [ct.ss(one.A, one.B, gain_v[i] * one.C, gain_v[i] * one.D) for i in idx]
    else:
        velocity = tf_filter(num, den, 1.0 / dt, channels=1)  # Skyhook.velocity, one channel
        per = [block_lti(velocity, "a", "u", gain_v[i], dt=dt) for i in idx]
    return _diagonal(per, axis_signals("a_i", names), axis_signals("u_v", names), "skyhook")


def pid_plus_lti(params: AvisParameters, tuning: PidPlusTuning = PID_PLUS, dt: float | None = None,
                 method: str = "bilinear") -> ct.StateSpace:
    """The stage's PID+ K(s) of (3.22) for m_eq = m / k_f of the controller's parameters.

    ``K = k_p (tau_i^2 s^2 + 2 zeta_n tau_i s + 1) / (tau_i s (tau_p^2 s^2 + 2 zeta_d tau_p s + 1))``,
    tau_i = sqrt(1/alpha) / w_c, tau_p = 1 / (sqrt(1/alpha) w_c), k_p = m_eq w_c^2 / sqrt(1/alpha)
    (:func:`controllers.pid_plus.pid_plus_tf`).

    Parameters
    ----------
    params : AvisParameters
        The controller's parameter set (stage mass [kg] and force constant [N/A]).
    tuning : controllers.tuning.PidPlusTuning
        The design: crossover [Hz], alpha, zeta_n, zeta_d [-] (default
        :data:`controllers.tuning.PID_PLUS`, the thesis's; a run's is ``Tunings.pid_plus``).
    dt : float, optional
        None: continuous.  A sample time [s]: the block :func:`controllers.pid_plus.pid_plus` at
        fs = 1 / dt (``method="bilinear"``, the controller's) or discretised by another method of
        ``scipy.signal.cont2discrete`` (e.g. "zoh", the thesis's sampled loop).
    method : str
        The discretisation (with ``dt``).

    Returns
    -------
    control.StateSpace
        Input ``e_m`` (stage error r - x_m) [m], output ``i_m`` [A]; name ``pid_plus``.
    """
    st = params.stage
    m_eq = st.body.mass / st.force_constant
    design = dict(crossover_hz=tuning.crossover_hz, alpha=tuning.alpha, zeta_n=tuning.zeta_n, zeta_d=tuning.zeta_d)
    if dt is None:
        return ss_from_tf(*pid_plus_tf(m_eq, **design), inputs="e_m", outputs="i_m", name="pid_plus")
    block = (pid_plus(m_eq, 1.0 / dt, **design) if method == "bilinear"
             else tf_filter(*pid_plus_tf(m_eq, **design), 1.0 / dt, channels=1, method=method))
    return block_lti(block, "e_m", "i_m", name="pid_plus", dt=dt)


def _hat(signal: str, letter: str) -> str:
    if not signal.startswith("a"):
        raise ValueError(f"a weak integrator integrates an acceleration, a signal named a...: got {signal!r}")
    return f"{letter}{signal[1:]}_hat"


def weak_integrator_lti(signal: str = "a_f", axes: Sequence[str | int] = AXES,
                        order: int = FEEDFORWARD.weak_integrator_order,
                        cutoff_rad_s: float = 2 * np.pi * FEEDFORWARD.weak_integrator_hz, cascade: bool = True,
                        dt: float | None = None) -> ct.StateSpace:
    """Weak integrators H_{a,n} (3.15)-(3.16): velocity and position estimates from accelerations.

    ``H = (1 - (alpha / (alpha + s))^n) / s`` (:func:`controllers.filters.weak_integrator_tf`).
    With ``cascade`` the feedforward's pair [H a, H^2 a] per axis
    (:func:`controllers.filters.weak_integrator`, thesis: n = 3, 1 Hz), else H a alone (the
    skyhook's, n = 1, 1 rad/s, as in :class:`controllers.skyhook.Skyhook`).

    Parameters
    ----------
    signal : str
        The acceleration's name, e.g. "a_f" (floor) or "a_i" (base); the outputs are named
        ``v<rest>_hat`` and ``q<rest>_hat`` (``v_f_hat``, ``q_f_hat``).
    axes : sequence of str or int
        The axes (default all six).
    order : int
        n of (3.16).
    cutoff_rad_s : float
        alpha [rad/s].
    cascade : bool
        Both outputs (True) or the velocity only.
    dt : float, optional
        None: continuous; a sample time [s]: the block discretised bilinearly at fs = 1 / dt, the
        controller's.

    Returns
    -------
    control.StateSpace
        Inputs ``<signal>[<axis>]`` [m/s^2, rad/s^2]; outputs ``v..._hat[<axis>]`` [m/s, rad/s]
        for every axis, then (cascade) ``q..._hat[<axis>]`` [m, rad]; name ``weak_integrator``.
    """
    names = _axes(axes)
    num, den = weak_integrator_tf(order, cutoff_rad_s)
    if dt is None:
        a1, b1, c1, d1 = sig.tf2ss(num, den)
        n = a1.shape[0]
        if cascade:  # u -> H -> y1 -> H -> y2, as controllers.filters.weak_integrator
            A = np.block([[a1, np.zeros((n, n))], [b1 @ c1, a1]])
            B = np.vstack([b1, b1 @ d1])
            C = np.block([[c1, np.zeros((1, n))], [d1 @ c1, c1]])
            D = np.vstack([d1, d1 @ d1])
            one = ct.ss(A, B, C, D)
        else:
            one = ss_from_tf(num, den)
    else:
        block = (weak_integrator(order, cutoff_rad_s / (2 * np.pi), 1.0 / dt, channels=1) if cascade
                 else tf_filter(num, den, 1.0 / dt, channels=1))
        one = block_lti(block, "a", ["v", "q"] if cascade else "v", dt=dt)
    per = [one] * len(names)
    sys = _diagonal(per, [f"in{i}" for i in range(len(names))], [f"out{i}" for i in range(one.noutputs * len(names))],
                    "weak_integrator")
    # per axis block the outputs are [v, q]; order them [v for every axis, q for every axis]
    k = one.noutputs
    order_out = [a * k + j for j in range(k) for a in range(len(names))]
    outs = axis_signals(_hat(signal, "v"), names) + (axis_signals(_hat(signal, "q"), names) if cascade else [])
    return ct.ss(sys.A, sys.B, sys.C[order_out], sys.D[order_out], sys.dt, inputs=axis_signals(signal, names),
                 outputs=outs, name="weak_integrator")


def noise_shaping_lti(path: str = "base", tuning: NoiseShapingTuning = NOISE_SHAPING, signal: str | None = None,
                      axes: Sequence[str | int] = AXES, dt: float | None = None, f_low_hz: float | None = None,
                      f_high_hz: float | None = None) -> ct.StateSpace:
    """The noise-shaping band-pass N of the filtered error (3.46), ``N = (s / (s + w_l))^l (w_h / (s + w_h))^n``.

    l = ``base_low_order`` (6) for the base, ``stage_low_order`` (1) for the stage, n =
    ``high_order`` (2) of the tuning (:func:`controllers.stage_adaptation.noise_shaping_tf`).

    Parameters
    ----------
    path : {"base", "stage"}
        Whose N: the base's (six axes) or the stage's (one channel).
    tuning : controllers.tuning.NoiseShapingTuning
        Band and orders (default :data:`controllers.tuning.NOISE_SHAPING`; a run's is
        ``Tunings.noise_shaping``).
    signal : str, optional
        The filtered signal's name (default "e": the base's ``e[<axis>]``, the stage's ``e_m``);
        outputs ``N_<signal>``.
    axes : sequence of str or int
        The base's axes (default all six).
    dt : float, optional
        None: continuous; a sample time [s]: discretised bilinearly at fs = 1 / dt, as the
        adaptations' ``regressor_filter`` and ``fb_filter``.
    f_low_hz, f_high_hz : float, optional
        The pass band [Hz] (default the tuning's, thesis 5-500 Hz; a run may set the base's apart,
        ``SimulationConfig.base_band_hz``).

    Returns
    -------
    control.StateSpace
        Unit gain in band; name ``noise_shaping``.
    """
    if path not in ("base", "stage"):
        raise ValueError(f"path must be 'base' or 'stage', got {path!r}")
    low = tuning.base_low_order if path == "base" else tuning.stage_low_order
    num, den = noise_shaping_tf(tuning.f_low_hz if f_low_hz is None else f_low_hz,
                                tuning.f_high_hz if f_high_hz is None else f_high_hz,
                                high_order=tuning.high_order, low_order=low)
    one = ss_from_tf(num, den) if dt is None else block_lti(tf_filter(num, den, 1.0 / dt, channels=1), "u", "y", dt=dt)
    if path == "stage":
        sig_name = signal or "e_m"
        return ct.ss(one.A, one.B, one.C, one.D, one.dt, inputs=sig_name, outputs=f"N_{sig_name}",
                     name="noise_shaping")
    names = _axes(axes)
    sig_name = signal or "e"
    return _diagonal([one] * len(names), axis_signals(sig_name, names), axis_signals(f"N_{sig_name}", names),
                     "noise_shaping")
