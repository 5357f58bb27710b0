"""The controller's compiled per-sample core against its blocks stepped one by one."""

import numpy as np
import pytest

from avis_mb.io.interface import Measurement
from controllers.avis_controller import AvisController
from controllers.feedforward import LinearFeedforward, StageFeedforward
from controllers.filters import FilterBank, weak_integrator
from controllers.pid_plus import pid_plus
from controllers.skyhook import Skyhook, skyhook_gains

FS = 9000.0


def test_filter_bank_equals_its_blocks_stepped_alone(rng):
    alone = [weak_integrator(3, 1.0, FS, channels=6), pid_plus(0.1, FS), weak_integrator(1, 5.0, FS, channels=2)]
    banked = [weak_integrator(3, 1.0, FS, channels=6), pid_plus(0.1, FS), weak_integrator(1, 5.0, FS, channels=2)]
    bank = FilterBank([(banked[0], 0), (banked[1], 6), (banked[2], 7)], 9)
    for _ in range(2000):
        u = rng.normal(size=9)
        expected = np.concatenate([alone[0].step(u[0:6]).ravel(), alone[1].step(u[6:7]).ravel(),
                                   alone[2].step(u[7:9]).ravel()])
        assert np.array_equal(bank.step(u), expected)  # the same arithmetic, bit for bit
    assert np.array_equal(banked[0].x, alone[0].x)  # the blocks' states are the bank's


def _predicted(fl, a_f, tau):
    """The floor state tau ahead: v + tau a, q + tau v + tau^2 a / 2 (written out independently of the core)."""
    return fl[0] + tau * a_f, fl[1] + tau * fl[0] + tau**2 / 2 * a_f


@pytest.mark.parametrize("lead", [None, 0.0])
def test_controller_core_equals_the_blocks_of_figure_3_3(model, params, rng, lead):
    """Skyhook + linear base feedforward + PID+ with stage feedforward, assembled by hand from the blocks
    (with the floor state predicted over the I/O delay, and without: the thesis's psi)."""
    ctrl = AvisController(model, skyhook=True, base_ff="linear", floor_lead_s=lead)
    io = params.io
    tau = (io.adc_delay_samples + io.dac_delay_samples + 0.5) / FS if lead is None else lead
    assert ctrl.floor_lead_s == tau
    pid = pid_plus(params.stage.body.mass / params.stage.force_constant, FS)
    sky = Skyhook(skyhook_gains(model), params.vcm.force_constant, params.vcm.resistance, FS)
    floor = weak_integrator(3, 1.0, FS, channels=6)
    lin, stage = LinearFeedforward(params), StageFeedforward(params)
    meas = Measurement()
    worst = 0.0
    for k in range(3000):
        meas.floor_acc[:] = rng.normal(size=6) * 1e-3
        meas.base_acc[:] = rng.normal(size=6) * 1e-4
        meas.stage_position = 1e-4 * np.sin(k / 50)
        r = np.array([1e-4 * np.sin(k / 40), 1e-2, 1.0, 100.0]) * rng.uniform(0.5, 1.5)
        cmd = ctrl.step(meas, r)
        i_exp = pid.step(np.array([r[0] - meas.stage_position]))[0, 0] + stage.current(r)
        v_f, q_f = _predicted(floor.step(meas.floor_acc), meas.floor_acc, tau)
        psi = np.concatenate([meas.floor_acc, v_f, q_f, r[::-1]])
        v_exp = sky.step(meas.base_acc) + lin.W @ psi
        assert abs(cmd.stage_current - i_exp) <= 1e-12 * abs(i_exp)
        worst = max(worst, np.max(np.abs(cmd.base_voltage - v_exp)) / np.max(np.abs(v_exp)))
    assert worst < 1e-12


def test_controller_nonlinear_path_equals_the_pinocchio_feedforward(model, params, rng):
    """The compiled core's nonlinear form against NonlinearFeedforward on Pinocchio, fed by the same estimates."""
    from controllers.feedforward import NonlinearFeedforward, disturbance

    ctrl = AvisController(model, skyhook=False, base_ff="nonlinear", stage_ff=False)
    floor, base = weak_integrator(3, 1.0, FS, channels=6), weak_integrator(3, 1.0, FS, channels=6)
    ff = NonlinearFeedforward(model, backend="pinocchio")
    meas = Measurement()
    worst = 0.0
    for k in range(500):
        meas.floor_acc[:] = rng.normal(size=6) * 1e-2
        meas.base_acc[:] = rng.normal(size=6) * 1e-2
        r = np.array([1e-3 * np.sin(k / 30), 3e-2, 1.5, 60.0]) * rng.uniform(0.5, 1.5)
        volts = ctrl.step(meas, r).base_voltage
        v_f, q_f = _predicted(floor.step(meas.floor_acc), meas.floor_acc, ctrl.floor_lead_s)
        est = base.step(meas.base_acc)
        d, dd = disturbance(q_f, v_f, meas.floor_acc, r)
        expected = ff.voltage(d, dd, est[1], est[0], meas.base_acc)
        worst = max(worst, np.max(np.abs(volts - expected)) / np.max(np.abs(expected)))
    assert worst < 1e-10
