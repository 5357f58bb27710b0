"""Weak integrators (3.15)-(3.16) as discrete blocks."""

import numpy as np
import pytest
import scipy.signal as sig

from controllers.filters import weak_integrator, weak_integrator_tf

FS = 9000.0


def _discrete_response(block, f_hz, row):
    """Frequency response of output ``row`` of a ChannelFilter (channel 0) at f_hz."""
    z = np.exp(2j * np.pi * f_hz / FS)
    n = block.A.shape[0]
    return (block.C[row] @ np.linalg.solve(z * np.eye(n) - block.A, block.B[:, 0]) + block.D[row, 0])


def test_transfer_function_is_one_minus_lowpass_over_s():
    alpha = 2 * np.pi * 1.0
    num, den = weak_integrator_tf(3, alpha)
    for w in (0.3, 2.0, 50.0, 3000.0):
        s = 1j * w
        expected = (1 - (alpha / (alpha + s)) ** 3) / s
        assert abs(np.polyval(num, s) / np.polyval(den, s) - expected) < 1e-12 * abs(expected)


@pytest.mark.parametrize("f_hz", [5.0, 6.25, 50.0, 200.0])
def test_discrete_block_follows_the_continuous_design(f_hz):
    block = weak_integrator(order=3, cutoff_hz=1.0, fs_hz=FS, channels=1)
    alpha, s = 2 * np.pi, 2j * np.pi * f_hz
    h = (1 - (alpha / (alpha + s)) ** 3) / s
    # bilinear: exact at the prewarped frequency, error ~ (w T)^2 / 12 elsewhere
    tol = 1.05 * (2 * np.pi * f_hz / FS) ** 2 / 12 + 1e-9
    assert abs(_discrete_response(block, f_hz, 0) / h - 1) < tol
    assert abs(_discrete_response(block, f_hz, 1) / h**2 - 1) < 2 * tol + 1e-9


def test_integrates_above_the_cutoff_and_not_at_dc():
    block = weak_integrator(order=3, cutoff_hz=1.0, fs_hz=FS, channels=1)
    w = 2 * np.pi * 50
    assert abs(_discrete_response(block, 50.0, 0) * 1j * w - 1) < 2e-3  # ~ 1/s
    dc = _discrete_response(block, 1e-9, 0)
    assert abs(dc - 3 / (2 * np.pi)) < 1e-6  # finite DC gain n / alpha


def test_velocity_and_position_of_a_sinusoidal_acceleration():
    """Steady state on a 6.25 Hz acceleration: H a and H^2 a as designed, within 0.5 % / 1 % of v and x."""
    block = weak_integrator(channels=6)
    t = np.arange(int(7 * FS)) / FS
    w = 2 * np.pi * 6.25
    gains = np.arange(1, 7)
    out = block.run(np.outer(np.sin(w * t), gains))
    last = t > 6.0  # the transient of the six 1 Hz poles of H^2 has decayed
    h = (1 - (2 * np.pi / (2 * np.pi + 1j * w)) ** 3) / (1j * w)
    for row, hh in ((0, h), (1, h * h)):
        expected = np.imag(hh * np.exp(1j * w * t[last]))[:, None] * gains
        assert np.max(np.abs(out[last, row] - expected)) / np.max(np.abs(expected)) < 1e-3
    v_true = -np.cos(w * t[last])[:, None] / w * gains
    x_true = -np.sin(w * t[last])[:, None] / w**2 * gains
    assert np.max(np.abs(out[last, 0] - v_true)) / np.max(np.abs(v_true)) < 5e-3
    assert np.max(np.abs(out[last, 1] - x_true)) / np.max(np.abs(x_true)) < 1e-2


def test_step_and_run_agree_exactly(rng):
    u = rng.normal(size=(2000, 6))
    a, b = weak_integrator(), weak_integrator()
    stepped = np.array([a.step(row).copy() for row in u])
    assert np.array_equal(stepped, b.run(u))


def test_nan_input_is_held_and_counted(rng):
    u = rng.normal(size=(500, 6))
    ref, bad = weak_integrator(), weak_integrator()
    held = u.copy()
    held[200] = held[199]
    u[200, 3] = np.nan
    u_ref = ref.run(held)
    u_bad = bad.run(u)
    assert bad.bad_samples == 1
    assert np.array_equal(u_ref, u_bad)
    assert np.isfinite(bad.x).all()


def test_bad_design_parameters():
    with pytest.raises(ValueError, match="order must be >= 1"):
        weak_integrator(order=0)
    with pytest.raises(ValueError, match="cut-off must be > 0"):
        weak_integrator(cutoff_hz=-1.0)


def test_matches_scipy_lsim_on_a_chirp():
    """Independent discretisation check: scipy's lsim of the continuous cascade on a fine grid."""
    block = weak_integrator(channels=1)
    t = np.arange(int(FS)) / FS
    u = sig.chirp(t, 2.0, 1.0, 80.0)
    out = block.run(u[:, None])[:, 0, 0]
    num, den = weak_integrator_tf(3, 2 * np.pi)
    _, y, _ = sig.lsim((num, den), u, t, interp=True)
    assert np.max(np.abs(out - y)) / np.max(np.abs(y)) < 2e-3
