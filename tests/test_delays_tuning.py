"""The delay model and the tuning table: one place each, read by the blocks that use them."""

import inspect

import numpy as np
import pytest

from avis_mb import AvisModel
from avis_mb.model.delays import IoDelays, PathDelay, zoh


def test_the_paths_of_the_default_io(params):
    d = IoDelays.from_params(params)
    assert (d.adc_samples, d.dac_samples) == (params.io.adc_delay_samples, params.io.dac_delay_samples) == (1, 1)
    assert d.floor_feedforward.samples == d.stage_feedback.samples == d.stage_secondary.samples == 2.5
    assert d.skyhook.samples == d.base_secondary.samples == 3.0 and d.base_adaptation_samples == 3
    assert d.reference_lead_s == pytest.approx(1.5 / params.io.fs_hz)
    assert d.reference_lag_s == pytest.approx(1.0 / params.io.fs_hz)


def test_a_path_response_is_transport_times_boxcars():
    fs = 1000.0
    f = np.array([0.0, 1.0, 50.0, 400.0])
    path = PathDelay(2, 2, fs)
    s = 2j * np.pi * f
    box = np.where(f > 0, (1 - np.exp(-s / fs)) / np.where(f > 0, s / fs, 1.0), 1.0)
    assert np.allclose(path.response(f), np.exp(-2 * s / fs) * box**2, rtol=1e-14, atol=1e-15)
    # the boxcar is exactly half a sample of phase: the path's phase is its mean delay
    assert np.allclose(np.angle(zoh(f[1:3], fs)), -np.pi * f[1:3] / fs)
    assert np.allclose(np.angle(path.response(f[1:3])), -2 * np.pi * f[1:3] * path.seconds)


def test_a_base_path_of_no_whole_number_of_samples_is_refused():
    """The base adaptation delays its ring by whole samples: a fractional transport cannot be aligned."""
    with pytest.raises(ValueError, match="whole number"):
        IoDelays(1000.0, 1, 0.5).base_adaptation_samples


def test_the_controllers_read_the_delay_model(params):
    from controllers.avis_controller import AvisController, io_delay_s
    from controllers.base_adaptation import BaseAdaptation
    from controllers.feedforward import thesis_W

    d = IoDelays.from_params(params)
    model = AvisModel(params)
    assert io_delay_s(params) == d.floor_feedforward.seconds
    assert AvisController(model).floor_lead_s == d.floor_feedforward.seconds
    W = thesis_W(params)
    assert BaseAdaptation(model, W, np.abs(W)).delay == d.base_adaptation_samples


def test_every_tuning_has_a_unit_and_a_source():
    from controllers.tuning import tuning_table

    rows = tuning_table()
    assert len(rows) == len({name for name, *_ in rows}) > 30
    for name, value, unit, source in rows:
        assert unit and len(source) > 5 and np.isfinite(value), name


def test_the_blocks_take_their_defaults_from_the_tuning_table():
    from avis_mb.app.scenarios import SimulationConfig
    from controllers import adaptation, avis_controller, base_adaptation, pid_plus, skyhook, stage_adaptation
    from controllers import tuning as t

    def default(fn, name):
        return inspect.signature(fn).parameters[name].default

    assert default(pid_plus.pid_plus_tf, "crossover_hz") == t.PID_PLUS.crossover_hz == 100.0
    assert default(pid_plus.pid_plus_tf, "alpha") == t.PID_PLUS.alpha == 0.1
    tunings = avis_controller.AvisController(AvisModel.default()).tunings  # the controller's default tunings
    assert default(skyhook.skyhook_gains, "zeta") == tunings.skyhook.zeta == t.SKYHOOK.zeta == 0.7
    assert tunings.feedforward.weak_integrator_hz == t.FEEDFORWARD.weak_integrator_hz == 1.0
    assert tunings == t.Tunings()
    lms = {default(adaptation.FeLMS, "mu"), default(adaptation.block_law, "mu"),
           default(stage_adaptation.StageAdaptation, "mu"), default(base_adaptation.BaseAdaptation, "mu"),
           SimulationConfig().lms_step}
    assert lms == {t.LAW.lms_step} == {1e-3}
    rls = {default(adaptation.FeRLS, "forgetting"), default(adaptation.block_law, "forgetting"),
           default(stage_adaptation.StageAdaptation, "forgetting"), SimulationConfig().rls_forgetting}
    assert rls == {t.LAW.rls_forgetting}
    assert default(stage_adaptation.StageAdaptation, "r_noise") == SimulationConfig().adapt_r == t.STAGE_ADAPTATION.r_noise
    assert SimulationConfig().base_band_hz == (t.NOISE_SHAPING.f_low_hz, t.NOISE_SHAPING.f_high_hz) == (5.0, 500.0)
    g = adaptation.Safeguards()
    assert (g.divergence_ratio, g.divergence_samples) == (t.GUARDS.divergence_ratio, t.GUARDS.divergence_samples)
