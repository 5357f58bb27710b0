"""The adaptive loop's stability condition for a scenario: its controller, P2_hat, plant and floor wired together.

:func:`adaptive_stability` evaluates :func:`controllers.adaptation_stability.adaptive_loop_stability`
for the ``adaptive`` scenario's base adaptation (its P2_hat: the model's, or an identified one by
``p2_base``) against the plant's linearised closed loop (skyhook and stage loop closed), with the
regressor spectrum of the scenario's floor and reference.  :func:`p2_variant` builds a P2_hat with
a stated error (a sign flipped on some axes, a mass or mode scaled) and :func:`write_p2_base`
stores it where ``SimulationConfig.p2_base`` reads it, so the prediction can be held against a
simulation with the same P2_hat.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import AvisParameters, load_parameters, nominal_parameters
from avis_mb.sim.disturbances import FloorSpectrum
from controllers.adaptation_stability import AdaptiveLoopStability, adaptive_loop_stability, regressor_spectrum
from controllers.base_adaptation import base_secondary_path, local_modes
from controllers.filters import weak_integrator_tf
from controllers.loop_analysis import BaseResponses, base_responses
from controllers.tuning import Tunings

from .scenarios import EXPERIMENT_PATH, SCENARIOS, SimulationConfig, build_controller

__all__ = ["adaptive_stability", "experiment_responses", "p2_variant", "write_p2_base", "DEFAULT_GRID"]

Array = NDArray[np.float64]

DEFAULT_GRID = np.geomspace(0.05, 4000.0, 1500)
"""Frequency grid of the condition and of the regressor's continuous spectrum [Hz]."""


def adaptive_stability(config: SimulationConfig, controller_params: AvisParameters | None = None,
                       plant_params: AvisParameters | None = None, f_hz: Array | None = None) -> AdaptiveLoopStability:
    """The stability condition of the base adaptation of ``config`` (scenario ``adaptive``, linear W).

    Parameters
    ----------
    config : SimulationConfig
        The run: floor level and axes, reference stroke and frequency, noise, ``base_adapt_r``,
        ``base_band_hz``, ``p2_base`` (the P2_hat under test); the scenario is taken as ``adaptive``.
    controller_params, plant_params : AvisParameters, optional
        The controller's and the plant's parameter sets (default nominal, or ``experiment.toml``
        for ``config.plant == "experiment"``; the plant's default is the controller's, and the
        experiment plant adds its mounting errors and parasitic bodies to it, as in a run).
    f_hz : ndarray, optional
        Frequency grid [Hz] (default :data:`DEFAULT_GRID`).

    Returns
    -------
    AdaptiveLoopStability
        The condition over frequency, its margin, and the averaged loop at switch-on (the gains'
        variances after the switch-on limit, computed from the regressor's RMS as the run would).
    """
    default = load_parameters(EXPERIMENT_PATH) if config.plant == "experiment" else nominal_parameters()
    cp = controller_params or default
    pp = plant_params or cp
    config = dataclasses.replace(config, scenario="adaptive", adapt_base=True, adapt_form="linear")
    ctrl = build_controller(config, cp)
    ba = ctrl.base_adaptation
    f = DEFAULT_GRID if f_hz is None else np.asarray(f_hz, dtype=float)
    floor = (np.zeros((len(f), 6)) if config.floor_level == "none"
             else FloorSpectrum(level=config.floor_level, axes=tuple(config.floor_axes)).acceleration_psd(f))
    t = ctrl.tunings  # the run's: the same skyhook, PID+ and weak integrators as its controller
    wi = weak_integrator_tf(t.feedforward.weak_integrator_order, 2 * np.pi * t.feedforward.weak_integrator_hz)
    spec = regressor_spectrum(f, floor, ctrl.floor_lead_s, wi, config.stroke, config.frequency_hz,
                              noise_density=pp.io.accelerometer_noise_density if config.noise else 0.0)
    skyhook = SCENARIOS["adaptive"][0]
    if config.plant == "experiment":
        resp, line_resp = (experiment_responses(pp, cp, fr, skyhook, tunings=t) for fr in (f, spec.line_hz))
    else:
        plant = AvisModel(pp)
        resp = base_responses(plant, f, skyhook=skyhook, controller_params=cp, tunings=t)
        line_resp = base_responses(plant, spec.line_hz, skyhook=skyhook, controller_params=cp, tunings=t)
    var = np.einsum("ijj->ij", ba.law.P) * ba.scale**2  # the prior [V^2 per unit of psi_j^2]
    if ba.p0_voltage > 0:  # the switch-on limit, from the regressor's RMS as the run measures it
        rms = np.sqrt(spec.mean_square())
        with np.errstate(divide="ignore"):
            var = np.minimum(var, np.where(rms > 0, (ba.p0_voltage / rms) ** 2, np.inf))
    return adaptive_loop_stability(ba.filter, resp, line_resp, spec, var, np.array(ba.law.R), t.law.lms_eps)


def experiment_responses(plant_params: AvisParameters, controller_params: AvisParameters, f_hz: Array,
                         skyhook: bool = True, tunings: Tunings | None = None) -> BaseResponses:
    """The experiment plant's closed-loop secondary path T_v in the controller's axes, for the condition.

    T_v = (I + P2 K_sky)^-1 P2 with P2 the experiment plant's linearised path from axis voltages
    to measured base accelerations through the controller's nominal leg transforms
    (:func:`identification.legs.true_leg_p2`: legs, coils, plate, guide, floor on its supports,
    sensor dynamics and delays) and K_sky the controller's skyhook (diagonal).  The stage loop's
    reaction, which :func:`controllers.loop_analysis.base_responses` includes on the ideal plant,
    is left out here (the 0.17 kg stage on a 25 kg base); so is the path from the base voltages
    through the compliant floor back into the measured floor accelerations, the regressor (the
    condition takes the regressor as given).

    Parameters
    ----------
    plant_params, controller_params : AvisParameters
        The experiment plant's and the controller's parameter sets.
    f_hz : ndarray, shape (F,)
        Frequencies [Hz].
    skyhook : bool
        Close the skyhook (the ``adaptive`` scenario does).
    tunings : controllers.tuning.Tunings, optional
        The controller's tunings (default the thesis's).

    Returns
    -------
    BaseResponses
        ``voltage`` = T_v and ``feedback`` = the skyhook's gains on ``f_hz``; ``transmissibility``
        and ``compliance`` are the controller's model's (not used by the condition).
    """
    from identification.legs import true_leg_p2

    f_hz = np.asarray(f_hz, dtype=float)
    model = base_responses(AvisModel(controller_params), f_hz, skyhook=skyhook, controller_params=controller_params,
                           tunings=tunings)
    _, p2 = true_leg_p2(plant_params, f_hz)
    k_sky = np.einsum("fi,ij->fij", model.feedback, np.eye(6))
    t_v = np.linalg.solve(np.eye(6)[None] + p2 @ k_sky, p2)
    return BaseResponses(f_hz=f_hz, transmissibility=model.transmissibility, compliance=model.compliance,
                         voltage=t_v, feedback=model.feedback)


def p2_variant(params: AvisParameters, flip_axes: tuple[int, ...] = (), gain: float = 1.0, mass_scale: float = 1.0,
               mode_stiffness_scale: float = 1.0) -> tuple[Array, Array, Array, dict[int, tuple[float, float, float]]]:
    """The model's P2_hat (M, D, K, local modes) with a deliberate error, for stability studies.

    Parameters
    ----------
    params : AvisParameters
        The controller's parameter set.
    flip_axes : tuple of int
        Axes (indices into ``AXES``) whose row of M, D, K is negated: a sign error of P2_hat^-1 there.
    gain : float
        Factor on all of P2_hat^-1 (M, D, K and the local modes'), as an error of the VCMs' force
        constant would give; the modes stay where they are [-].
    mass_scale : float
        Factor on M (the local modes' masses too, which moves them) [-].
    mode_stiffness_scale : float
        Factor on the local modes' stiffness: the modes move by its square root [-].

    Returns
    -------
    M, D, K : ndarray, shape (6, 6)
        As :func:`controllers.base_adaptation.base_secondary_path` with the compliant mass taken out
        of M (it is a local mode) [kg, kg m, kg m^2; N s/m ...; N/m ...].
    modes : dict of int to (float, float, float)
        {axis: (m, d, k)} of the local modes.
    """
    model = AvisModel(params)
    M, D, K = base_secondary_path(model)
    modes = {}
    for j, (m, d, k) in local_modes(model).items():
        M[j, j] -= m
        modes[j] = (gain * m * mass_scale, gain * d, gain * k * mode_stiffness_scale)
    M, D, K = gain * mass_scale * M, gain * D, gain * K
    for j in flip_axes:
        M[j], D[j], K[j] = -M[j], -D[j], -K[j]
    return M, D, K, modes


def write_p2_base(path: str | Path, p2: tuple) -> Path:
    """Write (M, D, K[, modes]) as a ``p2_base.toml`` that ``SimulationConfig.p2_base`` loads.

    Parameters
    ----------
    path : str or Path
        The file to write (its folder must exist).
    p2 : (M, D, K) or (M, D, K, modes)
        As :func:`p2_variant` returns.

    Returns
    -------
    Path
        ``path``.
    """
    from identification.experiment import p2_base_toml

    path = Path(path)
    path.write_text(p2_base_toml(*p2[:3], modes=p2[3] if len(p2) > 3 else None))
    return path
