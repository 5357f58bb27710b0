"""Closed-loop scenarios of chapter 4: assembly of plant, I/O, controller and reference, and one run.

Scenarios (the base controllers; the stage always runs PID+ with inversion
feedforward):

- ``passive``: base uncontrolled;
- ``fb``: skyhook;
- ``fb+ff-linear``, ``fb+ff-nonlinear``, ``fb+ff-extended``: skyhook plus that base feedforward;
- ``adaptive``: skyhook and base feedforward, the stage feedforward and the base
  feedforward (the linear W, or with ``adapt_form`` the extended or nonlinear form's
  physical parameters) starting at ``adapt_fraction`` of nominal and adapted online
  (filtered-error Kalman) from ``adapt_start_s`` on.

This module belongs to the application layer, the one place where the plant side
(``avis_mb.sim``, ``avis_mb.io``) and the controller side (``controllers``) are put
together: controllers never import the plant and the plant never imports a controller
(``tests/test_architecture.py`` holds this).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
from importlib import resources
from dataclasses import MISSING, asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Callable

import numpy as np

from avis_mb.model.coordinates import AXES
from avis_mb.sim.disturbances import FloorSpectrum, FloorStream
from avis_mb.io.interface import Measurement
from avis_mb.io.loop import LoopResult, Progress, run_loop
from avis_mb.model.errors import AvisError, ConfigError
from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import AvisParameters, load_parameters, nominal_parameters, parameters_from_tree
from avis_mb.sim.plant import Plant
from avis_mb.io.runlog import CHANNELS, COMPRESSIONS, RunLog, StorageError, git_revision, iter_log, log_fs_hz, read_log
from avis_mb.io.sim_io import SimulatedIO
from controllers.tuning import BASE_ADAPTATION, LAW, NOISE_SHAPING, STAGE_ADAPTATION, Tunings

__all__ = ["SCENARIOS", "SimulationConfig", "build_controller", "run_controller", "simulate", "summarize",
           "ScenarioError", "prepare_run_folder", "write_json_atomic", "RUN_FILES"]

PLANTS = ("ideal", "experiment")
"""The simulated plants: the controller's own model, or the experiment-like plant of thesis chapter 5."""
SETTLE_S = 1.0
"""The start-up transient a summary leaves out by default [s] (the stroke fades in over 0.32 s, the skyhook's
weak integrator and the floor filters settle within a second)."""
ADAPTIVE_ONLY = ("adapt_fraction", "adapt_start_s", "adapt_r", "base_adapt_r", "base_q_resistance", "base_band_hz",
                 "p2_base", "adapt_form", "adapt_law", "rls_forgetting", "lms_step", "base_gains")
"""Options of the ``adaptive`` scenario; another scenario given one of them is refused, not silently run without it
(``adapt_start_s`` also starts a ``resistance_drift``, so it is allowed with one)."""
OPTION_NAMES = {"adapt_fraction": "--adapt-fraction", "adapt_start_s": "--adapt-start", "adapt_r": "--adapt-r",
                "base_band_hz": "--base-band", "p2_base": "--p2-base", "adapt_form": "--adapt-form",
                "adapt_law": "--law"}
"""The ``avis simulate`` option of a configuration field, for messages."""
BASE_GAINS = ("auto", "model", "all")
"""Which gains of W the linear base adaptation adapts (:attr:`SimulationConfig.base_gains`)."""
EXPERIMENT_PATH = Path(str(resources.files("avis_mb.model") / "data" / "experiment.toml"))
"""The experiment plant's parameter file (extends the nominal set with legs, mounting errors, sensors)."""

SCENARIOS: dict[str, tuple[bool, str | None]] = {
    "passive": (False, None),
    "fb": (True, None),
    "fb+ff-linear": (True, "linear"),
    "fb+ff-nonlinear": (True, "nonlinear"),
    "fb+ff-extended": (True, "extended"),
    "adaptive": (True, "linear"),
}
"""name -> (skyhook on, base feedforward form)."""


TUNING_OPTIONS = {"stage_adaptation.r_noise": "adapt_r (--adapt-r)",
                  "base_adaptation.q_resistance": "base_q_resistance",
                  "law.rls_forgetting": "rls_forgetting", "law.lms_step": "lms_step"}
"""Tunings that are options of :class:`SimulationConfig` of their own (config field and command-line option)."""


class ScenarioError(AvisError, ValueError):
    """A bad scenario request (name, duration, options); the message names it."""


@dataclass
class SimulationConfig:
    """Everything that defines a run besides the two parameter sets.

    Attributes
    ----------
    scenario : str
        One of :data:`SCENARIOS`.
    duration : float
        Simulated time [s].
    seed : int
        Seeds the floor motion and the sensor noise.
    floor_level : str
        VC criterion of the floor ("VC-D", ...), or "none" for a still floor.
    floor_axes : tuple of str
        Excited floor axes; the experiment's case is ("z", "theta_x", "theta_y").
    stroke : float
        Stage reference stroke, peak to peak [m].
    frequency_hz : float
        Stage reference fundamental [Hz] (thesis: 6.25 Hz).
    noise : bool
        Sensor noise and encoder quantisation.
    substeps : int
        RK4 steps per sample (see :class:`~avis_mb.sim.plant.Plant`).
    base_force_rms : float
        RMS of an optional direct disturbance force on the base, white and band-limited
        to 500 Hz, on every axis [N, and N m on rotations]; 0 = off.
    adapt_fraction, adapt_start_s : float
        ``adaptive`` scenario: the stage feedforward starts at this fraction of the
        controller's nominal values (thesis: 10 %) and adapts from this time on [s].
    adapt_r : float
        R of the stage adaptation [A^2]: the filtered-error variance it trusts; smaller
        adapts faster (default :data:`controllers.tuning.STAGE_ADAPTATION`, 1e-2, converges
        in seconds; 1e-8 is unstable on this loop and trips the divergence guard).
    adapt_base : bool
        ``adaptive`` scenario: adapt the base feedforward W too (from ``adapt_fraction``).
    base_adapt_r : float or six floats, optional
        R of the base adaptation per axis [V^2]; default 1000 times the variance the
        accelerometer noise leaves in the filtered error (:data:`controllers.tuning.BASE_ADAPTATION`)
        (:meth:`controllers.base_adaptation.BaseAdaptation.sensor_noise_variance`).
    base_band_hz : (float, float)
        Pass band of the base adaptation's noise-shaping filter N [Hz] (default
        :data:`controllers.tuning.NOISE_SHAPING`, thesis: 5-500 Hz).
    base_q_resistance : float
        Drift per sample of the gains that contain the VCM resistance, relative to their
        initial uncertainty (Q of those columns); 0: none.
    adapt_form : str
        ``adaptive`` scenario: the base feedforward adapted, "linear" (the thesis's W, 132 gains)
        "extended" or "nonlinear" (their 22 physical parameters through their regressors).
    p2_base : str, optional
        File of an identified base P2_hat (``avis identify``) for the base adaptation.
    resistance_drift : float
        Relative change of the plant's VCM resistance per minute (e.g. 0.2: +20 % over a
        minute, from ``adapt_start_s`` on); the controller's model keeps its value.
    floor_prediction : bool
        The base feedforward acts on the floor state predicted over the I/O delay (default);
        False: the thesis's psi of (3.17), whose floor forces arrive 2.5 samples late.
    adapt_law : str
        ``adaptive`` scenario, stage and linear base: "fekf" (filtered-error Kalman), or the
        baselines "ferls" (Q = 0 with ``rls_forgetting``) and "felms" (normalised step ``lms_step``).
    rls_forgetting, lms_step : float
        The baselines' forgetting factor and normalised step size.
    base_gains : str
        ``adaptive`` scenario, linear base: which gains of W adapt.  "model": the non-zero gains of
        the controller's W (24; its structural zeros stay zero, as on the ideal plant, whose
        structure it is); "all": all 132 (the thesis's 6 x 22), the zeros with the prior and bounds
        of their column's largest nominal gain, so that couplings the model lacks can be learnt
        (the experiment plant's legs and compliant floor couple x with theta_y and y with
        theta_x); "auto" (default): "all" on the experiment plant, "model" on the ideal one.
    settle_s : float, optional
        Start-up transient left out of the summary's figures [s]; None: :data:`SETTLE_S` where the run
        is longer, else nothing (the summary then says its figures include the transient).
    plant : str
        "ideal" (the controller's model, :class:`avis_mb.sim.plant.Plant`) or "experiment" (six legs
        with local sensors and mounting errors, :class:`avis_mb.sim.experiment.ExperimentPlant`; its
        parameters default to ``experiment.toml``, and the controller runs in the legs' frames
        through :class:`controllers.leg_frames.LegFrames` with the file's nominal geometry).
    log_every, log_channels, log_compression : int, tuple of str or None, str
        What the run log keeps (:class:`avis_mb.io.runlog.RunLog`): every n-th sample (no anti-alias
        filter: PSDs of the log above fs / (2 n) fold back), the channels (None: all), and the HDF5
        filter ("none", "gzip" = "gzip-1" ... "gzip-9"); recorded in the log's attributes.
    tuning : dict
        Changes to the controller's tunings, ``{"block.field": value}`` (:class:`controllers.tuning.Tunings`,
        every field with its unit and source in :func:`controllers.tuning.tuning_table`); the fields that
        are options of their own (:data:`TUNING_OPTIONS`) are refused here.
    """

    scenario: str = "fb+ff-linear"
    duration: float = 10.0
    seed: int = 0
    floor_level: str = "VC-D"
    floor_axes: tuple[str, ...] = AXES
    stroke: float = 2e-3
    frequency_hz: float = 6.25
    noise: bool = True
    substeps: int = 1
    base_force_rms: float = 0.0
    adapt_fraction: float = 0.1
    adapt_start_s: float = 1.0
    adapt_r: float = STAGE_ADAPTATION.r_noise
    adapt_base: bool = True
    base_adapt_r: float | tuple[float, ...] | None = None
    base_q_resistance: float = BASE_ADAPTATION.q_resistance
    base_band_hz: tuple[float, float] = (NOISE_SHAPING.f_low_hz, NOISE_SHAPING.f_high_hz)
    resistance_drift: float = 0.0
    p2_base: str | None = None
    adapt_form: str = "linear"
    floor_prediction: bool = True
    adapt_law: str = "fekf"
    rls_forgetting: float = LAW.rls_forgetting
    lms_step: float = LAW.lms_step
    base_gains: str = "auto"
    settle_s: float | None = None
    plant: str = "ideal"
    log_every: int = 1
    log_channels: tuple[str, ...] | None = None
    log_compression: str = "none"
    tuning: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    def tunings(self) -> Tunings:
        """The controller's tunings: the defaults with :attr:`tuning` applied and the options' values.

        Returns
        -------
        controllers.tuning.Tunings

        Raises
        ------
        ScenarioError
            An unknown block or field, or a value of the wrong type.
        """
        try:
            t = Tunings().with_values(self.tuning, "tuning")
        except ConfigError as exc:
            raise ScenarioError(str(exc)) from None
        return dataclasses.replace(
            t, stage_adaptation=dataclasses.replace(t.stage_adaptation, r_noise=self.adapt_r),
            base_adaptation=dataclasses.replace(t.base_adaptation, q_resistance=self.base_q_resistance),
            law=dataclasses.replace(t.law, rls_forgetting=self.rls_forgetting, lms_step=self.lms_step))

    def validate(self) -> None:
        """Check every option before a run starts (the message names the option and its allowed range).

        Raises
        ------
        ScenarioError
            An unknown scenario, plant or ``base_gains``; a duration or floor duration that is not a
            finite number > 0 s; a stroke or frequency that is not > 0; for ``adaptive`` an
            ``adapt_fraction`` < 0 or NaN or an ``adapt_start_s`` outside the run; for any other
            scenario an option of :data:`ADAPTIVE_ONLY` away from its default; a base band not
            0 < low < high; a negative ``base_force_rms``.
        ConfigError
            A floor level or axis that :class:`avis_mb.sim.disturbances.FloorSpectrum` does not know.
        """
        if self.scenario not in SCENARIOS:
            raise ScenarioError(f"unknown scenario '{self.scenario}'; choose one of {', '.join(SCENARIOS)}")
        if self.plant not in PLANTS:
            raise ScenarioError(f"unknown plant '{self.plant}'; choose one of {', '.join(PLANTS)}")
        if self.base_gains not in BASE_GAINS:
            raise ScenarioError(f"unknown base_gains '{self.base_gains}'; choose one of {', '.join(BASE_GAINS)}")
        if not (self.duration > 0 and math.isfinite(self.duration)):
            raise ScenarioError(f"duration must be a finite number > 0 s, got {self.duration}")
        for name, value, lowest in (("stroke", self.stroke, 0.0), ("frequency_hz", self.frequency_hz, 0.0)):
            if not (value > lowest and math.isfinite(value)):
                raise ScenarioError(f"{name} must be a finite number > {lowest:g}, got {value}")
        if self.scenario == "adaptive":
            from controllers.adaptation import LAWS

            if self.adapt_law not in LAWS:
                raise ScenarioError(f"adapt_law (--law) must be one of {', '.join(LAWS)}, got '{self.adapt_law}'")
            if self.adapt_form not in ("linear", "extended", "nonlinear"):
                raise ScenarioError(f"adapt_form (--adapt-form) must be 'linear', 'extended' or 'nonlinear', "
                                    f"got '{self.adapt_form}'")
            if not (self.adapt_fraction >= 0 and math.isfinite(self.adapt_fraction)):
                raise ScenarioError(f"adapt_fraction (--adapt-fraction) must be a finite number >= 0 (the share of "
                                    f"nominal the feedforward starts from), got {self.adapt_fraction}")
            if not (0 <= self.adapt_start_s < self.duration):
                raise ScenarioError(f"adapt_start_s (--adapt-start) must lie in [0, duration = {self.duration:g}) s: "
                                    f"the adaptation would never start; got {self.adapt_start_s}")
        else:
            used = {"adapt_start_s"} if self.resistance_drift else set()  # the drift starts at adapt_start_s too
            adaptive_only = [f.name for f in fields(self) if f.name in ADAPTIVE_ONLY and f.name not in used
                             and getattr(self, f.name) != (f.default if f.default is not MISSING else f.default_factory())]
            if adaptive_only:
                named = [f"{name} ({OPTION_NAMES[name]})" if name in OPTION_NAMES else name for name in adaptive_only]
                raise ScenarioError(f"{', '.join(named)} appl{'ies' if len(adaptive_only) == 1 else 'y'} to the "
                                    f"adaptive scenario only, not to '{self.scenario}' (nothing would use "
                                    f"{'it' if len(adaptive_only) == 1 else 'them'})")
        if self.settle_s is not None and not (0 <= self.settle_s < self.duration):
            raise ScenarioError(f"settle_s (--settle) must lie in [0, duration = {self.duration:g}) s, got {self.settle_s}")
        low, high = self.base_band_hz
        if not (0 < low < high and math.isfinite(high)):
            raise ScenarioError(f"base_band_hz (--base-band) must be 0 < low < high [Hz], got {low:g}, {high:g}")
        if not self.base_force_rms >= 0:
            raise ScenarioError(f"base_force_rms must be >= 0, got {self.base_force_rms}")
        if self.floor_level != "none":
            FloorSpectrum(level=self.floor_level, axes=tuple(self.floor_axes))  # raises on bad names
        if isinstance(self.log_every, bool) or not isinstance(self.log_every, int) or self.log_every < 1:
            raise ScenarioError(f"log_every (--log-every) must be an integer >= 1, got {self.log_every!r}")
        unknown = [c for c in (self.log_channels or ()) if c not in CHANNELS]
        if unknown:
            raise ScenarioError(f"log_channels (--log-channels): unknown channel(s) {', '.join(unknown)}; "
                                f"choose from {', '.join(CHANNELS)}")
        for key in self.tuning:
            if key in TUNING_OPTIONS:
                raise ScenarioError(f"tuning '{key}' is the option {TUNING_OPTIONS[key]}; set it there")
        self.tunings()  # raises on an unknown block, field or value
        if str(self.log_compression).lower() not in COMPRESSIONS:
            raise ScenarioError(f"log_compression (--log-compression) must be one of {', '.join(COMPRESSIONS)}, "
                                f"got {self.log_compression!r}")


def build_controller(config: SimulationConfig, controller_params: AvisParameters | None = None):
    """The scenario's controller on the controller's model (nominal by default).

    The reference is the scenario's (a jerk square wave faded in over two
    periods); the ``adaptive`` scenario adapts the stage feedforward from
    ``adapt_fraction`` of nominal, from ``adapt_start_s`` on, and with ``adapt_base`` the base
    feedforward too: the linear W by :class:`controllers.base_adaptation.BaseAdaptation` or the
    extended or nonlinear form's 22 parameters by :class:`controllers.base_adaptation.FormAdaptation`
    (initial uncertainties, drift and bounds from :mod:`controllers.tuning`).

    Parameters
    ----------
    config : SimulationConfig
        The scenario and its options (reference stroke [m] and frequency [Hz], adaptation
        settings, floor prediction).
    controller_params : AvisParameters, optional
        The controller's parameter set (default :func:`avis_mb.model.parameters.nominal_parameters`);
        its ``io.fs_hz`` is the reference's sample rate.

    Returns
    -------
    controllers.avis_controller.AvisController
        The controller, with its reference generator and any adaptations attached.

    Raises
    ------
    ScenarioError
        An unknown ``adapt_law`` or ``adapt_form`` (``adaptive`` scenario).
    """
    from controllers.avis_controller import AvisController
    from controllers.reference import JerkSquareWave

    controller_params = controller_params or nominal_parameters()
    fs = controller_params.io.fs_hz
    skyhook, form = SCENARIOS[config.scenario]
    t = config.tunings()
    gt = t.guards
    adaptation = base_adaptation = None
    if config.scenario == "adaptive":
        from controllers.adaptation import LAWS, Safeguards
        from controllers.feedforward import StageFeedforward
        from controllers.stage_adaptation import StageAdaptation

        theta_nom = StageFeedforward(controller_params).theta
        st = t.stage_adaptation  # P0, Q and bounds relative to the nominal parameters (their reasons there)
        guards = Safeguards(lower=st.lower_rel * theta_nom[None, :], upper=st.upper_rel * theta_nom[None, :],
                            divergence_ratio=gt.divergence_ratio, divergence_samples=gt.divergence_samples,
                            tuning=gt)  # clipped
        if config.adapt_law not in LAWS:
            raise ScenarioError(f"adapt_law must be one of {', '.join(LAWS)}, got '{config.adapt_law}'")
        law = dict(law=config.adapt_law, forgetting=config.rls_forgetting, mu=config.lms_step)
        adaptation = StageAdaptation(controller_params, config.adapt_fraction * theta_nom,
                                     sigma0=st.sigma0_rel * theta_nom, r_noise=config.adapt_r,
                                     q_drift=theta_nom * st.q_drift_rel, guards=guards,
                                     error=config.extra.get("stage_error", "modified"), **law,
                                     f_low_hz=t.noise_shaping.f_low_hz, f_high_hz=t.noise_shaping.f_high_hz,
                                     noise_shaping=t.noise_shaping, lms_eps=t.law.lms_eps)  # "plain": (3.46)
        if config.adapt_form not in ("linear", "extended", "nonlinear"):
            raise ScenarioError(f"adapt_form must be 'linear', 'extended' or 'nonlinear', got '{config.adapt_form}'")
        if config.adapt_base and config.adapt_form == "linear":
            from controllers.base_adaptation import BaseAdaptation
            from controllers.feedforward import thesis_W

            w_nom = thesis_W(controller_params)
            p2 = None
            if config.p2_base:
                from identification.experiment import load_p2_base

                p2 = load_p2_base(Path(config.p2_base))
            scale, ba = np.abs(w_nom), t.base_adaptation
            if config.base_gains == "all" or (config.base_gains == "auto" and config.plant == "experiment"):
                scale = np.broadcast_to(scale.max(axis=0), scale.shape).copy()  # each column's largest gain
            base_adaptation = BaseAdaptation(
                AvisModel(controller_params), config.adapt_fraction * w_nom, sigma0=ba.sigma0_rel * scale,
                r_noise=config.base_adapt_r, q_resistance=config.base_q_resistance, f_low_hz=config.base_band_hz[0],
                f_high_hz=config.base_band_hz[1],
                guards=Safeguards(lower=-ba.bound_rel * scale, upper=ba.bound_rel * scale, freeze_outside_bounds=True,
                                  bound_updates=max(int(round(gt.at_bound_s * fs)), 1),
                                  divergence_ratio=gt.divergence_ratio, divergence_samples=gt.divergence_samples,
                                  tuning=gt),
                p2=p2, **law, tuning=ba, noise_shaping=t.noise_shaping,
                lms_eps=t.law.lms_eps)  # a gain held at +-10x nominal is a runaway: trip (and recover), not only clip
            if config.plant == "experiment":  # the amplifiers clip leg voltages (LegFrames' J^-T), not axis voltages
                from avis_mb.model.legs import actuator_transform, leg_geometry

                base_adaptation.set_voltage_map(actuator_transform(leg_geometry(controller_params)).to_legs)
    reference = JerkSquareWave(stroke=config.stroke, frequency_hz=config.frequency_hz, fs_hz=fs,
                               ramp_s=2.0 / config.frequency_hz)
    lead = None if config.floor_prediction else 0.0  # None: the controller's I/O delay
    if config.scenario == "adaptive" and config.adapt_base and config.adapt_form != "linear":
        from controllers.base_adaptation import FormAdaptation

        model = AvisModel(controller_params)
        ctrl = AvisController(model, skyhook=skyhook, base_ff=config.adapt_form, reference=reference,
                              stage_adaptation=adaptation, adapt_from_s=config.adapt_start_s, floor_lead_s=lead,
                              tunings=t)
        theta_nom = ctrl.base_ff.theta.copy()
        scale = np.abs(theta_nom)
        p2 = None
        if config.p2_base:
            from identification.experiment import load_p2_base

            p2 = load_p2_base(Path(config.p2_base))
        fa = t.form_adaptation
        ctrl.attach_form_adaptation(FormAdaptation(
            model, ctrl.base_ff, config.adapt_fraction * theta_nom,
            sigma0=np.where(scale > 0, fa.sigma0_rel * scale, fa.sigma0_floor), q_rel=fa.q_rel,
            r_noise=config.base_adapt_r, f_low_hz=config.base_band_hz[0], f_high_hz=config.base_band_hz[1],
            guards=Safeguards(lower=-fa.bound_rel * scale - fa.bound_floor, upper=fa.bound_rel * scale + fa.bound_floor,
                              divergence_ratio=gt.divergence_ratio, divergence_samples=gt.divergence_samples,
                              tuning=gt), p2=p2, noise_shaping=t.noise_shaping,
            r_noise_factor=t.base_adaptation.r_noise_factor))
        return ctrl
    return AvisController(AvisModel(controller_params), skyhook=skyhook, base_ff=form, reference=reference,
                          stage_adaptation=adaptation, adapt_from_s=config.adapt_start_s,
                          base_adaptation=base_adaptation, floor_lead_s=lead, tunings=t)


RUN_FILES = ("run.h5", "summary.json", "identifiability.png")
"""The files one run writes into its folder (what ``overwrite`` may remove)."""


def prepare_run_folder(out_dir: str | Path, overwrite: bool = False) -> Path:
    """The folder of a new run: created if missing, refused if it holds files, unless ``overwrite``.

    A run never deletes or mixes with an earlier one: a folder that holds files is refused.  With
    ``overwrite`` an earlier run's files (:data:`RUN_FILES`) are removed first; a folder holding any
    other file is refused even then (nothing but a run's own files is ever deleted).

    Parameters
    ----------
    out_dir : str or Path
        The folder.
    overwrite : bool
        Replace an earlier run in it.

    Returns
    -------
    Path
        The folder, existing and empty.

    Raises
    ------
    ConfigError
        The path is a file, or the folder holds files (without ``overwrite``, or other than a run's).
    avis_mb.io.runlog.StorageError
        The folder cannot be created or written (the message names it and the cause; exit status 1).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: is a file, not a folder")
    held = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if held:
        others = [n for n in held if n not in RUN_FILES]
        if not overwrite or others:
            shown = ", ".join((others or held)[:5]) + (" ..." if len(others or held) > 5 else "")
            raise ConfigError(f"--out {out}: already holds {shown}; a run never replaces another: name a new folder"
                              + (" (--overwrite removes only an earlier run's own files: "
                                 f"{', '.join(RUN_FILES)})" if others else " or give --overwrite"))
        for name in held:
            (out / name).unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"--out {out}: cannot create the folder ({exc.strerror or exc})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise StorageError(f"--out {out}: cannot write into the folder (permission denied)")
    return out


def publish_new(tmp: Path, out: Path, refusal: str) -> None:
    """Give a finished temporary file its name, refusing (never replacing) a file that is there or appeared meanwhile.

    Parameters
    ----------
    tmp : Path
        The written file, in the folder of ``out``.
    out : Path
        Its name.
    refusal : str
        The message of the ConfigError raised when ``out`` exists.

    Raises
    ------
    ConfigError
        ``out`` exists (``tmp`` is left for the caller to remove).
    """
    try:
        os.link(tmp, out)  # fails if ``out`` exists: never replaces an earlier result
    except FileExistsError:
        raise ConfigError(refusal) from None
    except OSError:  # a file system without hard links
        if out.exists():
            raise ConfigError(refusal) from None
        os.replace(tmp, out)
        return
    tmp.unlink()


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` as JSON to ``path`` through a temporary file and a rename, so no reader ever sees half of it.

    Parameters
    ----------
    path : Path
        The file.
    data : dict
        JSON-serialisable content.

    Raises
    ------
    avis_mb.io.runlog.StorageError
        The file cannot be written (a full disk, a read-only folder); nothing is left behind.
    """
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2))
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        from avis_mb.io.runlog import StorageError

        raise StorageError(f"{path}: cannot write ({exc.strerror or exc})") from None


def simulate(config: SimulationConfig, out_dir: str | Path, plant_params: AvisParameters | None = None,
             controller_params: AvisParameters | None = None, progress: bool = True,
             on_sample: Callable[[int, Measurement], None] | None = None, overwrite: bool = False,
             loop: str = "auto", figures: bool = True) -> dict[str, Any]:
    """Run one scenario; write ``run.h5`` and ``summary.json`` (and, adapting W, ``identifiability.png``) into ``out_dir``.

    Parameters
    ----------
    config : SimulationConfig
        The run (validated first).
    out_dir : path
        Directory for ``run.h5`` and ``summary.json``: new or empty (see :func:`prepare_run_folder`).
    plant_params, controller_params : AvisParameters, optional
        The simulated plant's true values and the controller's model (both
        nominal by default; differ for mismatch studies).
    progress : bool
        Show a progress bar on standard error.
    on_sample : callable, optional
        Hook after each read (fault injection in tests).
    overwrite : bool
        Replace an earlier run's files in ``out_dir`` instead of refusing the folder.
    loop : str
        "auto" (default): the compiled closed loop (:mod:`avis_mb.app.block_loop`) where it runs this
        configuration, else the read/step/write loop through :class:`~avis_mb.io.sim_io.SimulatedIO`;
        "block": the compiled loop or a :class:`ScenarioError` that says why not; "io": the
        interface loop.  Both give the same log, bit for bit; the summary's ``"loop"`` says which ran.
    figures : bool
        Draw ``identifiability.png`` of an adapted W (about 1 s); False: the summary's figures only (a
        study's runs, which keep their metrics).

    Returns
    -------
    dict
        The summary written to ``summary.json`` (atomically; a run that raises leaves a summary with
        ``"status": "failed"``, the error and the samples run, then raises): the figures of :func:`summarize` (RMS base
        acceleration [m/s^2, rad/s^2], stage error [m], PSD of a_i,x at the odd harmonics
        [(m/s^2)^2/Hz]), the run's counters (samples, bad and clipped samples, real-time factor),
        the plant's final VCM resistance [Ohm], the skyhook gains [N s/m, N m s/rad] and closed-loop
        modes, and for ``adaptive`` the adapted parameters relative to the plant's true ones (with
        the linear W also its identifiability per gain, drawn in ``identifiability.png``, see
        :func:`avis_mb.app.analysis.plot_identifiability`).

    Raises
    ------
    ScenarioError
        A bad configuration (:meth:`SimulationConfig.validate`).
    controllers.reference.ReferenceError
        A reference beyond the plant's stage stroke or current limit.
    """
    config.validate()
    if loop not in LOOPS:
        raise ScenarioError(f"loop must be one of {', '.join(LOOPS)}, got '{loop}'")
    if loop == "block":
        from avis_mb.app.block_loop import config_support

        why = config_support(config, on_sample)
        if why:
            raise ScenarioError(f"loop 'block': the compiled loop cannot run this configuration ({why})")
    experiment = config.plant == "experiment"
    if experiment:  # the controller's knowledge comes from the file, never from the plant's values
        plant_params = plant_params or load_parameters(EXPERIMENT_PATH)
        controller_params = controller_params or load_parameters(EXPERIMENT_PATH)
    plant_params = plant_params or nominal_parameters()
    controller_params = controller_params or plant_params
    fs = plant_params.io.fs_hz
    if controller_params.io.fs_hz != fs:
        raise ScenarioError(f"io.fs_hz: the plant runs at {fs:g} Hz and the controller at {controller_params.io.fs_hz:g} "
                            "Hz; one loop has one sample rate (set both, or neither)")
    n = _check_run(config, fs, out_dir)
    out_dir = prepare_run_folder(out_dir, overwrite)
    if experiment:
        from avis_mb.sim.experiment import ExperimentPlant

        plant = ExperimentPlant(plant_params, fs, config.substeps)
    else:
        plant = Plant(AvisModel(plant_params), fs, config.substeps)
    reference = _reference(config, fs, plant_params)
    plant.static_equilibrium()
    floor = None
    if config.floor_level != "none":
        floor = FloorStream(FloorSpectrum(level=config.floor_level, axes=tuple(config.floor_axes)), fs, config.seed)
    drift = (config.resistance_drift / 60.0, config.adapt_start_s) if config.resistance_drift else None
    io = SimulatedIO(plant, floor, seed=config.seed + 1, noise=config.noise,
                     base_force=_base_force(config, n, fs), resistance_drift=drift)
    return _run(config, out_dir, io, n, reference, controller_params, progress, on_sample, plant, plant_params,
                loop=loop, figures=figures)


LOOPS = ("auto", "block", "io")
"""The closed loops :func:`simulate` may run (its ``loop``)."""

PLANT_OPTIONS = {"noise": "--no-noise", "base_force_rms": "--base-force", "resistance_drift": "--resistance-drift",
                 "floor_level": "--floor", "floor_axes": "--floor-axes", "substeps": "substeps"}
"""Options of the simulated plant (config field -> command-line option): a target has its own."""


def control(config: SimulationConfig, out_dir: str | Path, host: str, port: int,
            controller_params: AvisParameters | None = None, progress: bool = True, overwrite: bool = False,
            timeout_s: float = 0.5, watchdog_s: float = 5.0, start_timeout_s: float = 30.0) -> dict[str, Any]:
    """Run a scenario's controller against a target over UDP (``avis plant-server`` or a real-time target).

    The same controller, reference, log and summary as :func:`simulate`, with
    :class:`avis_mb.io.net_io.NetworkIO` as the plant: against ``avis plant-server`` started with
    the same plant and floor, the same seed gives the same log as ``avis simulate``, sample for sample
    (measurements and commands; the true signals are NaN, a target has none).

    Parameters
    ----------
    config : SimulationConfig
        The scenario, duration, seed (sent to the target with *start*) and controller options; its
        plant-side options (:data:`PLANT_OPTIONS`) must keep their defaults: they are the target's.
        ``plant`` says which controller runs ("experiment": in the legs' frames).
    out_dir : path
        Directory for ``run.h5`` and ``summary.json``: new or empty (see :func:`prepare_run_folder`).
    host, port : str, int
        The target's UDP address.
    controller_params : AvisParameters, optional
        The controller's model (default: nominal, or ``experiment.toml`` for the experiment plant).
    progress : bool
        Show a progress bar on standard error.
    overwrite : bool
        Replace an earlier run's files in ``out_dir`` instead of refusing the folder.
    timeout_s, watchdog_s, start_timeout_s : float
        Wait for a measurement before asking again, without one before the watchdog trips, and for
        the first one after *start* [s].

    Returns
    -------
    dict
        The summary (:func:`simulate`), its figures from the measured signals (``"signals"``).

    Raises
    ------
    ScenarioError
        A bad configuration, or a plant-side option set.
    avis_mb.io.net_io.WatchdogTrip
        The target did not answer (the log and a failed summary hold the samples run).
    """
    from avis_mb.io.net_io import NetworkIO

    config.validate()
    defaults = SimulationConfig()
    for name, option in PLANT_OPTIONS.items():
        if getattr(config, name) != getattr(defaults, name):
            raise ScenarioError(f"{option} is an option of the simulated plant; against a target it is the "
                                f"target's (start avis plant-server with it)")
    if not 0 <= int(port) <= 65535:
        raise ScenarioError(f"target port must lie in 0-65535, got {port}")
    for name, value in (("timeout", timeout_s), ("watchdog", watchdog_s), ("start-timeout", start_timeout_s)):
        if not (value > 0 and math.isfinite(value)):
            raise ScenarioError(f"--{name} must be a finite time > 0 s, got {value}")
    if controller_params is None:
        controller_params = load_parameters(EXPERIMENT_PATH) if config.plant == "experiment" else nominal_parameters()
    fs = controller_params.io.fs_hz
    n = _check_run(config, fs, out_dir)
    out_dir = prepare_run_folder(out_dir, overwrite)
    reference = _reference(config, fs, controller_params)
    io = NetworkIO(host, int(port), fs_hz=fs, timeout_s=timeout_s, watchdog_s=watchdog_s,
                   voltage_limit=controller_params.vcm.voltage_limit,
                   current_limit=controller_params.stage.current_limit, seed=config.seed,
                   start_timeout_s=start_timeout_s)
    try:
        return _run(config, out_dir, io, n, reference, controller_params, progress, None, None, None,
                    target=f"{host}:{port}")
    finally:
        io.close()


def _check_run(config: SimulationConfig, fs: float, out_dir: str | Path) -> int:
    """Samples of the run; refuses a band above Nyquist and a log that would not fit the free disk."""
    if config.scenario == "adaptive" and not config.base_band_hz[1] < fs / 2:
        raise ScenarioError(f"base_band_hz (--base-band): the upper corner {config.base_band_hz[1]:g} Hz must lie "
                            f"below the Nyquist frequency, {fs / 2:g} Hz")
    n = int(round(config.duration * fs))
    kept = CHANNELS if config.log_channels is None else {"t", *config.log_channels}
    row_bytes = 8 * sum(int(np.prod(CHANNELS[c][0], dtype=int)) for c in kept)
    log_bytes = -(-n // config.log_every) * row_bytes  # uncompressed: an upper bound
    where = Path(out_dir).absolute()
    while not where.exists():  # the nearest existing folder: nothing is created for a run that is refused
        where = where.parent
    free = shutil.disk_usage(where).free
    if log_bytes > free:
        raise ScenarioError(f"duration {config.duration:g} s: its log would take about {log_bytes / 1e9:.3g} GB "
                            f"({row_bytes * fs / config.log_every / 1e6:.2f} MB per simulated second), {free / 1e9:.3g} GB are free "
                            f"in {where}")
    return n


def run_controller(config: SimulationConfig, controller_params: AvisParameters | None = None):
    """The controller a run of ``config`` steps: :func:`build_controller`, on the experiment plant in the legs' frames.

    Parameters
    ----------
    config : SimulationConfig
        The run.
    controller_params : AvisParameters, optional
        The controller's parameter set (default: the experiment file's on the experiment plant, else nominal).

    Returns
    -------
    AvisController or controllers.leg_frames.LegFrames
        On the experiment plant the controller in :class:`~controllers.leg_frames.LegFrames` with the
        parameter set's nominal leg geometry.
    """
    if config.plant != "experiment":
        return build_controller(config, controller_params)
    from avis_mb.model.legs import leg_geometry
    from controllers.leg_frames import LegFrames

    controller_params = controller_params or load_parameters(EXPERIMENT_PATH)
    return LegFrames(build_controller(config, controller_params), leg_geometry(controller_params))


def _reference(config: SimulationConfig, fs: float, params: AvisParameters):
    """The stage reference, its stroke faded in over two periods from rest at r = 0 (a start without
    steps), checked against the stage's stroke and current limit in ``params``."""
    from controllers.reference import JerkSquareWave, check_stage_reference

    reference = JerkSquareWave(stroke=config.stroke, frequency_hz=config.frequency_hz, fs_hz=fs,
                               ramp_s=2.0 / config.frequency_hz)
    check_stage_reference(reference, params, duration=reference.ramp_s + 1.0 / config.frequency_hz)
    return reference


def _run(config: SimulationConfig, out_dir: Path, io, n: int, reference, controller_params: AvisParameters,
         progress: bool, on_sample, plant, plant_params: AvisParameters | None, target: str | None = None,
         loop: str = "io", figures: bool = True) -> dict:
    """The scenario's controller against ``io`` for ``n`` samples: log, summary (see :func:`simulate`)."""
    experiment = config.plant == "experiment"
    fs = controller_params.io.fs_hz
    skyhook, form = SCENARIOS[config.scenario]
    from controllers.skyhook import closed_loop_damping

    controller = run_controller(config, controller_params)
    adaptation = controller.stage_adaptation
    meta = {
        "scenario": config.scenario, "seed": config.seed, "fs_hz": fs, "config": _jsonable(asdict(config)),
        "parameters": (plant_params or controller_params).to_dict(), "controller_parameters": controller_params.to_dict(),
        "git_revision": git_revision(), "skyhook_gains": controller.skyhook_gains.tolist(),
    }
    from avis_mb.app.run_config import RunSpec, show

    # the whole run as a configuration file, parameter values included: avis config show --log, then --config
    meta["run_config"] = show(RunSpec(config=config), (plant_params or controller_params, controller_params))
    if target is not None:
        meta.update(target=target, parameters_source="the controller's model: the target's own values are not known")
    log = RunLog(out_dir / "run.h5", meta, every=config.log_every, channels=config.log_channels,
                 compression=config.log_compression)
    bar = Progress(n, f"{config.scenario:<16}") if progress else None
    blocks, why = None, "not asked for"
    if loop != "io":
        from avis_mb.app.block_loop import block_runner

        runner = block_runner(io, controller, reference, log, on_sample)
        if isinstance(runner, str):
            why = runner
            if loop == "block":
                log.close(complete=False, samples_run=0, error=f"the compiled loop cannot run this: {runner}")
                raise ScenarioError(f"loop 'block': the compiled loop cannot run this configuration ({runner})")
        else:
            blocks = runner
    try:
        result = run_loop(io, controller, reference, n, log, bar, on_sample, blocks=blocks)
    except BaseException as exc:  # the log holds the rows up to the failure: say so beside it, then raise
        try:
            write_json_atomic(out_dir / "summary.json", {
                "status": "failed", "error": f"{type(exc).__name__}: {exc}", "scenario": config.scenario,
                "duration_s": config.duration, "seed": config.seed, "samples": log.loop_samples, "interrupted": False,
                "log": str(out_dir / "run.h5")})
        except AvisError:  # a full disk: the error raised says what happened
            (out_dir / "summary.json.tmp").unlink(missing_ok=True)
        raise
    summary = summarize(out_dir / "run.h5", config.frequency_hz, config.settle_s,
                        signals="true" if target is None else "measured")
    summary.update({
        "status": "interrupted" if result.interrupted else "complete",
        "scenario": config.scenario, "duration_s": config.duration, "seed": config.seed,
        "samples": result.samples, "interrupted": result.interrupted, "real_time_factor": result.real_time_factor,
        "bad_samples": result.bad_samples,
        "clipped_samples": plant.clipped_samples if plant is not None else io.counters.clipped,
        "skyhook_gains": controller.skyhook_gains.tolist(), "log": str(out_dir / "run.h5"),
        "loop": ({"kind": "compiled blocks", "blocks": blocks.blocks, "reruns": blocks.reruns,
                  "samples_through_the_interface": blocks.handed_over} if blocks is not None
                 else {"kind": "interface", "why": why}),
    })
    if plant is not None:
        summary["plant_resistance_end_ohm"] = plant.resistance
    else:
        summary.update(target=target, io=io.stats())
    summary["ratios_against"] = ("the plant's true values" if plant_params is not None else
                                 "the controller's nominal model (a target's true values are not known)")
    plant_params = plant_params or controller_params
    if adaptation is not None:
        from controllers.feedforward import StageFeedforward

        true = StageFeedforward(plant_params).theta
        summary["stage_theta"] = adaptation.theta.tolist()
        summary["stage_theta_over_true"] = (adaptation.theta / true).tolist()
        if adaptation.theta_std is not None:  # the Kalman and RLS laws: what the excitation taught them
            names = ("m_eq", "d_eq", "k_eq")
            summary["stage_theta_std_over_true"] = (adaptation.theta_std / np.abs(true)).tolist()
            summary["stage_sigma_ratio"] = adaptation.sigma_ratio.tolist()
            summary["stage_weakly_excited"] = [n for n, r in zip(names, adaptation.sigma_ratio) if r > WEAKLY_EXCITED]
        summary["adaptation_frozen"] = adaptation.law.freeze_reason or False
    if controller.base_adaptation is not None and config.adapt_form != "linear":
        from controllers.feedforward import ExtendedFeedforward

        law = controller.base_adaptation.law
        from controllers.feedforward import INERTIAL_NAMES

        true = ExtendedFeedforward(AvisModel(plant_params)).theta
        names = [f"stage {n}" for n in INERTIAL_NAMES] + [f"k_s,{a}" for a in AXES] + [f"d_s,{a}" for a in AXES]
        theta = controller.base_adaptation.theta
        summary["base_theta_over_true"] = {n: float(v / t) for n, v, t in zip(names, theta, true) if t != 0}
        law_std = controller.base_adaptation.theta_std
        summary["base_theta_std_over_true"] = {n: float(s / abs(t)) for n, s, t in zip(names, law_std, true) if t != 0}
        ratio = controller.base_adaptation.sigma_ratio
        summary["base_sigma_ratio"] = {n: float(r) for n, r in zip(names, ratio)}
        summary["base_weakly_excited_parameters"] = [n for n, r in zip(names, ratio) if r > WEAKLY_EXCITED]
        summary["base_adaptation_frozen"] = law.freeze_reason or False
        summary["base_adaptation_skipped"] = law.skipped
    elif controller.base_adaptation is not None:
        from controllers.feedforward import thesis_W

        law, w = controller.base_adaptation.law, controller.base_adaptation.W
        w_true = thesis_W(plant_params)
        nz = w_true != 0
        summary["base_w_over_true"] = {"min": float(np.min(w[nz] / w_true[nz])),
                                       "median": float(np.median(w[nz] / w_true[nz])),
                                       "max": float(np.max(w[nz] / w_true[nz]))}
        summary["base_adaptation_frozen"] = law.freeze_reason or False
        summary["base_adaptation_skipped"] = law.skipped
        ratio = controller.base_adaptation.sigma_ratio()
        if ratio is not None:  # identifiability: what the excitation reached
            names = psi_names()
            summary["base_gain_sigma_ratio"] = {f"{AXES[i]}/{names[j]}": round(float(ratio[i, j]), 4)
                                                for i in range(6) for j in range(len(names)) if ratio[i, j] == ratio[i, j]}
            weak = {k: v for k, v in summary["base_gain_sigma_ratio"].items() if v > WEAKLY_EXCITED}
            summary["base_weakly_excited_gains"] = weak
            if figures:
                from avis_mb.app.analysis import plot_identifiability

                with np.errstate(invalid="ignore", divide="ignore"):
                    w_rel = np.where(nz, w / np.where(nz, w_true, 1.0), np.nan)
                fig = plot_identifiability(ratio, w_rel, out_dir / "identifiability.png", names, WEAKLY_EXCITED,
                                           f"{config.scenario}, seed {config.seed}, at t = {result.samples / fs:g} s "
                                           f"(W from {config.adapt_fraction:g} of nominal, adapted from "
                                           f"{config.adapt_start_s:g} s)")
                summary["identifiability_figure"] = str(fig)
    if skyhook:
        freq, zeta = closed_loop_damping(AvisModel(plant_params), controller.skyhook_gains)
        summary["skyhook_modes"] = [{"f_hz": float(f), "damping": float(z)} for f, z in zip(freq, zeta)]
    events = {"stage": getattr(adaptation, "events", []), "base": getattr(controller.base_adaptation, "events", [])}
    if adaptation is not None or controller.base_adaptation is not None:
        summary["guard_events"] = {k: v for k, v in events.items() if v}
        summary["guard_events_count"] = sum(len(v) for v in events.values())
        _record_events(out_dir / "run.h5", summary["guard_events"])
    write_json_atomic(out_dir / "summary.json", summary)
    return summary


WEAKLY_EXCITED = 0.5
"""A gain whose standard deviation is still above this fraction of its switch-on value is reported as
weakly excited (the excitation has taught the law less than a factor 4 in variance about it)."""


def psi_names() -> list[str]:
    """Names of the 22 entries of psi (:data:`avis_mb.model.layout.PSI`): a_f,x ... q_f,theta_z, r3 ... r0.

    Returns
    -------
    list of str
    """
    from avis_mb.model.layout import PSI

    names = []
    for f in PSI:
        names += [f"{f.name},{a}" for a in AXES] if f.shape == (6,) else [f.name]
    return names


def _record_events(log_path: Path, events: dict[str, list[dict]]) -> None:
    """The adaptation guards' events (time, cause, action) as the log's ``guard_events`` attribute (JSON)."""
    import h5py

    try:
        with h5py.File(log_path, "a") as f:
            f.attrs["guard_events"] = json.dumps(events)
    except OSError:  # the log is kept as it is; the summary still lists the events
        pass


def _base_force(config: SimulationConfig, n: int, fs: float) -> np.ndarray | None:
    """White force noise band-limited to 500 Hz (4th-order Butterworth), scaled to the RMS asked."""
    if config.base_force_rms == 0.0:
        return None
    import scipy.signal as sig

    rng = np.random.default_rng(config.seed + 2)
    sos = sig.butter(4, 500.0, fs=fs, output="sos")
    w = sig.sosfilt(sos, rng.standard_normal((n, 6)), axis=0)
    return w * (config.base_force_rms / np.sqrt(np.mean(w**2, axis=0)))


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def summarize(log_path: str | Path, frequency_hz: float = 6.25, settle_s: float | None = None,
              signals: str = "true") -> dict[str, Any]:
    """Figures of a run log: RMS of a_i per axis, stage error, PSD of a_i,x at the odd harmonics.

    Read block by block (:func:`avis_mb.io.runlog.iter_log`), so a run of any length is summarised
    in constant memory.  The first ``settle_s`` seconds (start-up transient) are left out: as
    given, or by default :data:`SETTLE_S` where the log is longer (else none, and ``settle_note``
    says the figures include the transient).  The harmonics' PSD needs one Welch segment at f0 / 8
    resolution (8 periods) after the settle time; a shorter window gets ``psd_note`` instead.
    Channels a thinned log left out are left out of the figures.

    Parameters
    ----------
    log_path : str or Path
        A run log (:class:`avis_mb.io.runlog.RunLog`) with ``t`` and, for the figures, ``a_i_true``
        and ``stage_error``.
    frequency_hz : float
        Fundamental of the stage reference [Hz] (thesis: 6.25 Hz), for the harmonics.
    settle_s : float, optional
        Start-up transient left out [s].
    signals : str, optional
        "true": the figures of the true base acceleration ``a_i_true`` and stage error (a simulated
        plant); "measured": of the base accelerometers ``a_i_meas`` and the reference minus the
        encoder, r[k - d] - x_m_meas[k] with d the controller's ``io.adc_delay_samples`` (the
        encoder's reading is d samples old; a target has no true signals); on the experiment plant
        the readings along the legs turned into the base's axes with the controller's nominal
        geometry, as the controller turns them.

    Returns
    -------
    dict
        ``signals`` as given; ``settle_s`` [s] actually left out; ``rms_a_i`` per axis [m/s^2, rad/s^2];
        ``stage_error_max_m`` and ``stage_error_rms_m`` [m]; with 8 periods of data after the
        settle time, ``psd_a_i_x_harmonics``, the PSD of a_i,x at each odd harmonic
        [(m/s^2)^2/Hz], else ``psd_note``; ``settle_note`` when the default settle time did not fit.
    """
    from avis_mb.app.analysis import HARMONICS, StreamingWelch

    if signals not in ("true", "measured"):
        raise ScenarioError(f"summarize: signals must be 'true' or 'measured', got {signals!r}")
    err_note = None
    to_axes = None
    head = read_log(log_path, channels=())
    if signals == "true":
        acc, err_of = "a_i_true", lambda b: b["stage_error"]
    else:
        ctrl = head["attrs"].get("controller_parameters")
        delay = int(ctrl["io"]["adc_delay_samples"]) if isinstance(ctrl, dict) else 0
        every = int(head["attrs"].get("log_every", 1))
        if delay % every:  # the reference the encoder's reading belongs to is not in the log
            err_note = (f"no stage error: the encoder reads {delay} sample(s) late and the log keeps every "
                        f"{every}th sample, so the reference it belongs to is not in the log")
        delay //= every
        to_axes = None
        config = head["attrs"].get("config")
        if isinstance(config, dict) and config.get("plant") == "experiment" and isinstance(ctrl, dict):
            from avis_mb.model.legs import leg_geometry, sensor_transform  # readings along the legs

            to_axes = sensor_transform(leg_geometry(parameters_from_tree(ctrl, "controller_parameters")),
                                       "base").to_body
        held = np.full(delay, np.nan)  # r of the last ``delay`` samples of the block before

        def err_of(b: dict) -> np.ndarray:
            nonlocal held
            r = np.concatenate([held, b["r"][:, 0]])
            held = r[len(r) - delay:]
            return r[:len(r) - delay] - b["x_m_meas"]

        acc = "a_i_meas"
    fs = log_fs_hz(head)
    n_rows = int(head["attrs"].get("n_samples", len(head.get("t", ()))))
    notes = {}
    if settle_s is None:
        start = int(round(SETTLE_S * fs))
        if start >= n_rows:
            notes["settle_note"] = (f"the run ({n_rows / fs:g} s) is not longer than the default settle time "
                                    f"({SETTLE_S:g} s): its figures include the start-up transient")
            start = 0
    else:
        start = int(round(settle_s * fs))
    res = frequency_hz / 8  # one Welch segment at f0 / 8: the harmonics fall on bins
    need = int(round(fs / res))
    welch = StreamingWelch(fs, need + need % 2)
    sq, count, err_sq, err_n, err_max, rows = np.zeros(6), np.zeros(6), 0.0, 0, float("nan"), 0
    has_a = has_e = False
    names = (acc, "stage_error") if signals == "true" else (acc, "r", "x_m_meas")
    if err_note is not None:
        names = (acc,)
    for block in iter_log(log_path, names, start=start):
        if acc in block:
            a = block[acc] if signals == "true" or to_axes is None else block[acc] @ to_axes.T
            has_a, rows = True, rows + len(a)
            ok = np.isfinite(a)
            sq += np.sum(np.where(ok, a, 0.0) ** 2, axis=0)
            count += ok.sum(axis=0)
            welch.update(a[:, 0])
        if err_note is None and all(name in block for name in names[1:]):
            e = err_of(block)
            e = e[np.isfinite(e)]
            has_e = True
            if len(e):
                err_sq, err_n = err_sq + float(np.sum(e**2)), err_n + len(e)
                err_max = float(np.nanmax([err_max, np.max(np.abs(e))]))
    with np.errstate(invalid="ignore", divide="ignore"):
        out: dict[str, Any] = {
            "signals": signals,
            "settle_s": start / fs,
            "rms_a_i": dict(zip(AXES, np.sqrt(sq / count).tolist())) if has_a and rows else {},
            "stage_error_max_m": err_max,
            "stage_error_rms_m": float(np.sqrt(err_sq / err_n)) if err_n else float("nan"),
        }
    if not has_a:
        out["psd_note"] = f"the log holds no {acc} (left out of a thinned log)"
    elif welch.segments:
        f, p = welch.result()
        df = f[1] - f[0]
        out["psd_a_i_x_harmonics"] = {str(k): float(p[int(round(k * frequency_hz / df)), 0]) for k in HARMONICS}
    else:
        out["psd_note"] = (f"{rows / fs:g} s after the settle time: too short for the PSD at the harmonics "
                           f"(needs {need / fs:g} s)")
    if err_note is not None:
        out["stage_error_note"] = err_note
    elif not has_e:
        out["stage_error_note"] = f"the log holds no {' or '.join(names[1:])} (left out of a thinned log)"
    out.update(notes)
    return out
