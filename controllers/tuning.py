"""Every controller tuning of the package: one default each, with its unit and its source.

The classes and functions of :mod:`controllers` take their keyword defaults from here, and
so do the scenarios (:class:`avis_mb.app.scenarios.SimulationConfig`,
:func:`avis_mb.app.scenarios.build_controller`) and the scripts; change a value here and every
one of them follows.  Each block is a frozen dataclass whose fields carry ``unit`` and
``source`` in their metadata; :func:`tuning_table` lists them all.

"Thesis (3.22)" names an equation of the thesis, "thesis 4.1" a section; "chosen" values are
the project's, with the reason given.  Relative values ("_rel") multiply the nominal value of
the parameter they belong to (the controller model's).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

from avis_mb.model.errors import ConfigError

__all__ = [
    "PidPlusTuning", "SkyhookTuning", "FeedforwardTuning", "NoiseShapingTuning", "StageAdaptationTuning",
    "BaseAdaptationTuning", "FormAdaptationTuning", "LawTuning", "GuardTuning",
    "PID_PLUS", "SKYHOOK", "FEEDFORWARD", "NOISE_SHAPING", "STAGE_ADAPTATION", "BASE_ADAPTATION",
    "FORM_ADAPTATION", "LAW", "GUARDS", "Tunings", "tuning_table",
]


def _t(default: float, unit: str, source: str):
    """A tuning field: its default, unit and source."""
    return field(default=default, metadata={"unit": unit, "source": source})


@dataclass(frozen=True)
class PidPlusTuning:
    """PID+ of the stage (3.22).

    Parameters
    ----------
    crossover_hz : float
        Target crossover w_c / (2 pi) [Hz].
    alpha : float
        Lead ratio: tau_i = sqrt(1/alpha) / w_c, tau_p = 1 / (sqrt(1/alpha) w_c) [1].
    zeta_n, zeta_d : float
        Relative damping of the PID+'s complex zeros and of its roll-off poles [1].
    """

    crossover_hz: float = _t(100.0, "Hz", "thesis 3.3, (3.22)")
    alpha: float = _t(0.1, "1", "thesis 3.3, (3.22)")
    zeta_n: float = _t(1 / math.sqrt(2), "1", "thesis 3.3, (3.22)")
    zeta_d: float = _t(1 / math.sqrt(2), "1", "thesis 3.3, (3.22)")


@dataclass(frozen=True)
class SkyhookTuning:
    """Skyhook damping of the base (3.19).

    Parameters
    ----------
    zeta : float
        Target relative damping of the base modes [1].
    integrator_cutoff_rad_s : float
        Cut-off of the weak integrator that estimates the base velocity [rad/s].
    integrator_order : int
        Its order n of (3.15).
    """

    zeta: float = _t(0.7, "1", "thesis 3.3 after (3.19): k_v tuned for about 0.7 damping at the resonance")
    integrator_cutoff_rad_s: float = _t(1.0, "rad/s", "thesis 3.3 after (3.19): weak integrators at 1 rad/s")
    integrator_order: int = _t(1, "1", "thesis (3.19): one integration, acceleration to velocity; (3.15) with n = 1")


@dataclass(frozen=True)
class FeedforwardTuning:
    """The weak integrators of the base feedforward (3.15)-(3.16), floor and base state estimates.

    Parameters
    ----------
    weak_integrator_order : int
        n of (3.16).
    weak_integrator_hz : float
        Cut-off alpha / (2 pi) [Hz].
    """

    weak_integrator_order: int = _t(3, "1", "thesis 4.1 (after [12], [22]), (3.15)-(3.16)")
    weak_integrator_hz: float = _t(1.0, "Hz", "thesis 4.1 (after [12], [22]), (3.15)-(3.16)")


@dataclass(frozen=True)
class NoiseShapingTuning:
    """The noise-shaping band-pass N of the filtered error (3.46), stage and base.

    Parameters
    ----------
    f_low_hz, f_high_hz : float
        Pass band [Hz].
    high_order : int
        Poles at the upper corner (stage and base): enough for N P2_hat^-1 to be proper.
    stage_low_order : int
        Zeros at s = 0 of the stage's N.
    base_low_order : int
        Zeros at s = 0 of the base's N: two cancel P2_hat^-1's 1/s^2, four leave a
        fourth-order high-pass (see :mod:`controllers.base_adaptation`).
    """

    f_low_hz: float = _t(5.0, "Hz", "thesis 4.1 and 4.3: pass band 5 to 500 Hz")
    f_high_hz: float = _t(500.0, "Hz", "thesis 4.1 and 4.3: pass band 5 to 500 Hz")
    high_order: int = _t(2, "1", "chosen: the fewest poles that make N P2_hat^-1 proper (P2_hat^-1 ~ s^2)")
    stage_low_order: int = _t(1, "1", "chosen: a first-order high-pass at f_low")
    base_low_order: int = _t(6, "1", "chosen: 2 cancel 1/s^2 of P2_hat^-1, 4 keep weak-integrator drift and "
                                     "floor motion below 5 Hz out (controllers.base_adaptation)")


@dataclass(frozen=True)
class StageAdaptationTuning:
    """The filtered-error Kalman adaptation of the stage feedforward theta = [m_eq, m_eq d/m, m_eq k/m].

    Parameters
    ----------
    r_noise : float
        R, the filtered-error variance the law trusts [A^2].
    sigma0_rel : float
        Initial standard deviation per parameter, relative to its nominal value (P0 = diag(sigma0^2)).
    q_drift_rel : float
        Standard deviation of the parameter drift per sample, relative to the nominal value (Q).
    lower_rel, upper_rel : float
        Bounds, relative to the nominal value; updates are clipped to them.
    """

    r_noise: float = _t(1e-2, "A^2", "chosen (the adaptive scenario's): converges in seconds; with the plain "
                                     "filtered error (3.46) 1e-4 took the stage error to 34 um at switch-on and "
                                     "1e-6 tripped the divergence guard; with the modified error (the default) "
                                     "both stay stable (seed 0, 4 s: 3.3 and 8.2 um, no guard event); 1e-8 "
                                     "trips it 10 ms after switch-on")
    sigma0_rel: float = _t(1.0, "1", "chosen: starting from 10 % of nominal (thesis 4.3) the error is 90 % of "
                                     "the value, so one nominal value of uncertainty covers it")
    q_drift_rel: float = _t(1e-7, "1 per sample", "thesis 3.5 after (3.52): Q keeps P from collapsing after "
                                                  "convergence; chosen small, a random walk of 3e-5 of nominal "
                                                  "over 10 s, below any measurable parameter noise")
    lower_rel: float = _t(0.0, "1", "physics: mass, damping and stiffness are not negative")
    upper_rel: float = _t(10.0, "1", "chosen: an order of magnitude above nominal, reached only by a runaway "
                                     "update, which the bound then stops")


@dataclass(frozen=True)
class BaseAdaptationTuning:
    """The filtered-error Kalman adaptation of the base's linear feedforward W (6 x 22).

    Parameters
    ----------
    r_noise_factor : float
        R per axis as this multiple of the variance the accelerometer noise leaves in the
        filtered error (:meth:`controllers.base_adaptation.BaseAdaptation.sensor_noise_variance`).
    sigma0_rel : float
        Initial standard deviation of each gain relative to its nominal value (a zero keeps
        a structural zero of W fixed).
    q_resistance, q_other : float
        Drift per sample of the gains containing the VCM resistance and of the others,
        relative to their sigma0 (Q); 0: none.
    bound_rel : float
        Bounds +-bound_rel |W_nom|.
    p0_voltage_rel : float
        At switch-on, the prior standard deviation of each gain W_ij is limited so that it moves
        the command by at most this fraction of the VCM voltage limit at the RMS its regressor
        column psi_j had before switch-on; 0: no limit.
    p0_window_s : float
        Time constant of the running mean square of psi measured before switch-on [s].
    drift_stationary_rel : float
        The drift Q sets is a first-order Gauss-Markov process about the gains at switch-on whose
        stationary variance is this multiple of each gain's prior variance there (after the
        switch-on limit): a gain the excitation does not reach keeps its prior variance and is
        drawn back to its prior mean instead of random-walking; inf: the random walk of (3.52).
    step_max : float
        The Kalman law's step cap (:class:`controllers.adaptation.FeKFBlock`): one update removes
        at most this share of a row's innovation from its predicted error; 1: none.
    """

    r_noise_factor: float = _t(1000.0, "1", "chosen: the exact gains leave about 25x the sensor-noise variance "
                                            "(stage servo noise, floor below the band); 1000 keeps the first "
                                            "gain changes gentle (controllers.base_adaptation)")
    sigma0_rel: float = _t(1.0, "1", "chosen: from 10 % of nominal (thesis 4.3) the error is 90 % of the gain")
    q_resistance: float = _t(0.0, "1 per sample", "chosen: off at the nominal resistance; thesis (3.52) "
                                                  "gives these columns more drift when R changes "
                                                  "(SimulationConfig.base_q_resistance sets it)")
    q_other: float = _t(0.0, "1 per sample", "chosen: the mechanical gains do not drift (thesis 3.5 after (3.52))")
    bound_rel: float = _t(10.0, "1", "chosen: an order of magnitude about nominal, reached only by a runaway update")
    p0_voltage_rel: float = _t(0.05, "1", "chosen: the floor-position gains act on a regressor whose power lies "
                                         "mostly below N's band, 160-330x their filtered one (seed 11 ran away "
                                         "at switch-on); one prior sigma may then move the command by 5 % of "
                                         "the 10 V limit (0.5 V)")
    p0_window_s: float = _t(0.2, "s", "chosen: longer than a reference period (0.16 s), shorter than the "
                                      "1 s before the default switch-on")
    drift_stationary_rel: float = _t(1.0, "1", "chosen: the prior is what is known of a gain without data, so "
                                               "drift without data should not leave it; in steady state an "
                                               "excited gain (sigma ratio s) is drawn towards its prior mean by "
                                               "about s^2 / 2 of its distance from it")
    step_max: float = _t(1e-3, "1", "measured: on the experiment plant (identified P2_hat, compliant floor) the "
                                    "prior's near dead-beat steps drove x and theta_y into a 100 Hz oscillation "
                                    "within 20 ms of switch-on (seeds 0-2, even with R 100x at switch-on); a cap "
                                    "of 1e-2 still let it grow 1.5 s later, 1e-3 did not; on the ideal plant it "
                                    "halves the command's peak in the first 0.1 s (16 seeds) and replaces the "
                                    "earlier ramp of R, which P2_hat errors of 10-20 % needed there")


@dataclass(frozen=True)
class FormAdaptationTuning:
    """The adaptation of the extended or nonlinear form's 22 physical parameters [pi_stage, k_s, d_s].

    Parameters
    ----------
    sigma0_rel : float
        Initial standard deviation relative to the nominal value.
    sigma0_floor : float
        Initial standard deviation of a parameter whose nominal value is zero (the stage's
        centre-of-mass offsets and products of inertia) [their SI unit: kg m, kg m^2].
    bound_rel, bound_floor : float
        Bounds +-(bound_rel |theta_nom| + bound_floor).
    q_rel : float
        Drift per sample relative to sigma0 (Q); 0: none.
    """

    sigma0_rel: float = _t(1.0, "1", "chosen: as for W, from 10 % of nominal")
    sigma0_floor: float = _t(1e-3, "kg m, kg m^2", "chosen: a 1 mm offset of the 0.17 kg stage's centre of mass is "
                                                   "2e-4 kg m: the floor leaves such parameters free to move")
    bound_rel: float = _t(10.0, "1", "chosen: as for W")
    bound_floor: float = _t(1e-3, "kg m, kg m^2", "chosen: the same floor, so zero-nominal parameters get bounds too")
    q_rel: float = _t(0.0, "1 per sample", "chosen: the physical parameters do not drift")


@dataclass(frozen=True)
class LawTuning:
    """The baselines' tuning: FeRLS's forgetting factor and FeLMS's step (stage and base).

    Parameters
    ----------
    rls_forgetting : float
        lambda of FeRLS [1].
    lms_step : float
        Normalised step mu of FeLMS [1].
    lms_eps : float
        Regularisation of FeLMS's normalisation [1].
    """

    rls_forgetting: float = _t(0.99999, "1", "chosen (the adaptive scenario's): a memory of 1 / (1 - lambda) = "
                                             "1e5 samples, 11 s at 9 kHz, about the stage's convergence time "
                                             "(thesis 4.3)")
    lms_step: float = _t(1e-3, "1", "chosen (the adaptive scenario's, commit 6ef4569): 0.01 made bursts on the "
                                    "base's z; the stage then moves slowly (scripts/reproduce_adaptation.py --laws)")
    lms_eps: float = _t(1e-12, "regressor units^2", "chosen: only guards the division at zero excitation")


@dataclass(frozen=True)
class GuardTuning:
    """The divergence guard of every law (:class:`controllers.adaptation.Safeguards`).

    Parameters
    ----------
    divergence_ratio : float
        A sample is implausible when e_f^2 / S exceeds this (consistent filter: about 1).
    divergence_samples : int
        The guard's memory, the time constant of the running share of implausible samples [samples].
    trip_share : float
        The guard trips (and reverts the parameters) when the running share exceeds this.
    reset_share : float
        An alarm episode ends when the share falls below this.
    checkpoint_s : float
        Interval of the checkpoints of parameters and covariance taken while the guard is quiet [s].
    recover_p_shrink : float
        On a trip the covariance of the restored checkpoint is multiplied by this.
    max_recoveries : int
        Trips that recover (restore, shrink, resume); the next one holds the restored parameters.
    over_limit_s : float
        The base adaptation trips its guard when a commanded voltage stays beyond the VCM limit
        this long [s] (the amplifier clips it, and the filtered error, built on the command,
        is then wrong).
    at_bound_s : float
        A law whose guards trip at the bounds (``Safeguards.freeze_outside_bounds``, the base's W)
        trips when its updates put a parameter back in its bounds in most of the updates of this
        long [s] (a running share above ``trip_share``): parameters held by their bounds are a
        runaway, a transient overshoot is not.
    """

    divergence_ratio: float = _t(1e4, "1", "chosen: a 100-sigma innovation, far outside a consistent filter's "
                                           "chi-square tail")
    divergence_samples: int = _t(90, "samples", "chosen: 10 ms at 9 kHz, short against the adaptation's seconds; "
                                                "with the compliant mode in P2_hat none of 18 floor records trips "
                                                "it (commit 6ef4569, which dropped the base's 0.2 s window)")
    trip_share: float = _t(0.5, "1", "chosen: most of the recent samples (a share, so that an oscillating "
                                     "divergence trips it too)")
    reset_share: float = _t(1e-3, "1", "chosen: the share has decayed for about 7 memories, exp(-7)")
    checkpoint_s: float = _t(0.5, "s", "chosen: three reference periods; a trip restores the older of the last two "
                                       "checkpoints, 0.5-1 s before it, longer than the 3 ms in which seed 11's "
                                       "runaway reached the voltage limit")
    recover_p_shrink: float = _t(0.1, "1", "chosen: the restored law adapts 10x more cautiously")
    max_recoveries: int = _t(3, "1", "chosen: a fourth trip means the tuning, not a transient, is at fault")
    over_limit_s: float = _t(1e-3, "s", "chosen: 9 samples at 9 kHz; a runaway crosses the limit within ms, a "
                                        "transient peak of the exact feedforward does not stay there")
    at_bound_s: float = _t(0.1, "s", "measured: a P2_hat with 0.8 times the gain held one gain of W (theta_z / "
                                     "v_f) at 10x nominal in 12 % of the samples of the first 0.1 s after "
                                     "switch-on and then converged; a sign error on x held x gains there in "
                                     "20-77 % of the samples per 0.5 s (seed 5), without tripping the others")


PID_PLUS = PidPlusTuning()
"""The stage's PID+ (3.22)."""
SKYHOOK = SkyhookTuning()
"""The base's skyhook (3.19)."""
FEEDFORWARD = FeedforwardTuning()
"""The feedforward's weak integrators (3.15)-(3.16)."""
NOISE_SHAPING = NoiseShapingTuning()
"""N of the filtered errors (3.46)."""
STAGE_ADAPTATION = StageAdaptationTuning()
"""R, P0, Q and bounds of the stage adaptation."""
BASE_ADAPTATION = BaseAdaptationTuning()
"""R, P0, Q and bounds of the base's W."""
FORM_ADAPTATION = FormAdaptationTuning()
"""P0, Q and bounds of the extended / nonlinear forms' parameters."""
LAW = LawTuning()
"""FeRLS forgetting, FeLMS step."""
GUARDS = GuardTuning()
"""The divergence guard."""

_BLOCKS = {"PID_PLUS": PID_PLUS, "SKYHOOK": SKYHOOK, "FEEDFORWARD": FEEDFORWARD, "NOISE_SHAPING": NOISE_SHAPING,
           "STAGE_ADAPTATION": STAGE_ADAPTATION, "BASE_ADAPTATION": BASE_ADAPTATION,
           "FORM_ADAPTATION": FORM_ADAPTATION, "LAW": LAW, "GUARDS": GUARDS}


@dataclass(frozen=True)
class Tunings:
    """Every tuning block of one controller: what a run's configuration may change.

    The defaults are this module's blocks as they are when an instance is made.  Blocks are named
    as the lower-case constants (``skyhook``, ``pid_plus``, ...); :meth:`with_values` takes dotted
    keys ``"block.field"``.

    Attributes
    ----------
    pid_plus, skyhook, feedforward, noise_shaping, stage_adaptation, base_adaptation, form_adaptation, law, guards
        One block each (:class:`PidPlusTuning` ... :class:`GuardTuning`).
    """

    pid_plus: PidPlusTuning = field(default_factory=lambda: PID_PLUS)
    skyhook: SkyhookTuning = field(default_factory=lambda: SKYHOOK)
    feedforward: FeedforwardTuning = field(default_factory=lambda: FEEDFORWARD)
    noise_shaping: NoiseShapingTuning = field(default_factory=lambda: NOISE_SHAPING)
    stage_adaptation: StageAdaptationTuning = field(default_factory=lambda: STAGE_ADAPTATION)
    base_adaptation: BaseAdaptationTuning = field(default_factory=lambda: BASE_ADAPTATION)
    form_adaptation: FormAdaptationTuning = field(default_factory=lambda: FORM_ADAPTATION)
    law: LawTuning = field(default_factory=lambda: LAW)
    guards: GuardTuning = field(default_factory=lambda: GUARDS)

    def with_values(self, changes: Mapping[str, Any], source: str = "tuning") -> "Tunings":
        """A copy with ``{"block.field": value}`` changed, each checked for name and type.

        Parameters
        ----------
        changes : mapping of str to value
            Dotted keys, e.g. ``{"skyhook.zeta": 0.5}``, in each field's unit (:func:`tuning_table`).
        source : str, optional
            Where the changes come from, for the error message (a file, an option).

        Returns
        -------
        Tunings

        Raises
        ------
        ConfigError
            An unknown block or field, or a value of the wrong type or not finite.
        """
        blocks = {f.name: getattr(self, f.name) for f in fields(self)}
        for key, value in changes.items():
            name, _, attr = key.partition(".")
            if name not in blocks:
                raise ConfigError(f"{source}: unknown tuning block '{name}' in '{key}'; the blocks are "
                                  f"{', '.join(blocks)}")
            known = {f.name: f for f in fields(blocks[name])}
            if attr not in known:
                raise ConfigError(f"{source}: unknown tuning '{key}'; [{name}] has {', '.join(known)}")
            default = getattr(blocks[name], attr)
            kind = int if isinstance(default, int) and not isinstance(default, bool) else float
            ok = (isinstance(value, int) if kind is int else isinstance(value, (int, float))) \
                and not isinstance(value, bool) and (math.isfinite(value) or (key in _INFINITE_OK and value == math.inf))
            if not ok:
                raise ConfigError(f"{source}: tuning '{key}' must be a finite {kind.__name__}, got {value!r}")
            blocks[name] = dataclasses.replace(blocks[name], **{attr: kind(value)})
        return Tunings(**blocks)

    def changes(self) -> dict[str, Any]:
        """The fields that differ from this module's defaults.

        Returns
        -------
        dict of str to value
            ``{"block.field": value}`` in each field's unit.
        """
        base = Tunings()
        return {f"{b.name}.{f.name}": getattr(getattr(self, b.name), f.name)
                for b in fields(self) for f in fields(getattr(self, b.name))
                if getattr(getattr(self, b.name), f.name) != getattr(getattr(base, b.name), f.name)}


_INFINITE_OK = {"base_adaptation.drift_stationary_rel"}
"""Tunings for which +inf means something (a random walk instead of a Gauss-Markov drift)."""


def tuning_table() -> list[tuple[str, float, str, str]]:
    """Every tuning with its default, unit and source.

    Returns
    -------
    list of (str, float, str, str)
        (name "BLOCK.field", default, unit, source), in the order of this module.
    """
    return [(f"{name}.{f.name}", getattr(block, f.name), f.metadata["unit"], f.metadata["source"])
            for name, block in _BLOCKS.items() for f in fields(block)]
