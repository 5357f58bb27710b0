"""Weak integrators (3.15)-(3.16) as discrete blocks."""

import numpy as np
import pytest
import scipy.signal as sig

from controllers.filters import FilterBank, tf_filter, weak_integrator, weak_integrator_tf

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


def _rel(a, b):
    return np.max(np.abs(a - b)) / np.max(np.abs(b))


def _weak_integrator_sos(order, alpha):
    """H = ((s + a)^n - a^n) / (s (s + a)^n) from its zeros and poles (written here, not from
    weak_integrator_tf): zeros a (w - 1) for the n-th roots of unity w != 1, n poles at -a, gain 1;
    Tustin s = 2 fs (z - 1) / (z + 1) by scipy.signal.bilinear_zpk, run as second-order sections."""
    zeros = alpha * (np.exp(2j * np.pi * np.arange(1, order) / order) - 1)
    zd, pd, kd = sig.bilinear_zpk(zeros, -alpha * np.ones(order), 1.0, FS)
    return sig.zpk2sos(zd, pd, kd)


def _band_pass():
    """A SIMO test design with poles two decades apart (5 Hz and 500 Hz): rows w2 s and w1 w2 over
    (s + w1)(s + w2), so tf_filter's balancing and its leading-zero rows are both exercised."""
    w1, w2 = 2 * np.pi * 5, 2 * np.pi * 500
    return np.array([[0.0, w2, 0.0], [0.0, 0.0, w1 * w2]]), np.polymul([1, w1], [1, w2])


def test_weak_integrator_matches_the_tustin_design_run_by_scipy(rng):
    """[H a, H^2 a] against scipy's sosfilt of the Tustin-discretised H (and H twice in cascade).

    Tolerance 1e-9: both sides are the same discrete filter, but its triple pole at
    z = 1 - 7e-4 makes the output sensitive to the rounding of the coefficients; against a
    long-double run of the exact Tustin coefficients the block is off by 8e-11 and the SOS form
    by 1.2e-10 (measured), nine orders below a 1 % error."""
    u = rng.normal(size=(9000, 2))
    out = weak_integrator(order=3, cutoff_hz=1.0, fs_hz=FS, channels=2).run(u)
    sos = _weak_integrator_sos(3, 2 * np.pi)
    v = sig.sosfilt(sos, u, axis=0)
    x = sig.sosfilt(sos, v, axis=0)
    assert _rel(out[:, 0], v) < 1e-9
    assert _rel(out[:, 1], x) < 1e-9


def test_tf_filter_matches_lfilter_of_the_bilinear_design(rng):
    """tf_filter against scipy.signal.bilinear + lfilter of each numerator row: a well-conditioned
    design, so equal to 1e-12 (measured 2e-14)."""
    num, den = _band_pass()
    u = rng.normal(size=(5000, 3))
    out = tf_filter(num, den, FS, channels=3).run(u)
    for row in range(2):
        b, a = sig.bilinear(num[row], den, FS)
        assert _rel(out[:, row], sig.lfilter(b, a, u, axis=0)) < 1e-12


@pytest.mark.parametrize("make", ["weak_integrator", "tf_filter"])
def test_stepped_state_space_matches_dlsim(rng, make):
    """The compiled per-sample step against scipy.signal.dlsim of the block's own (A, B, C, D):
    the recursion x+ = A x + B u, y = C x + D u done by scipy, per channel, to 1e-12 (measured 2e-14)."""
    block = weak_integrator(channels=3) if make == "weak_integrator" else tf_filter(*_band_pass(), FS, channels=3)
    u = rng.normal(size=(3000, 3))
    stepped = np.array([block.step(row).copy() for row in u])  # (N, p, channels)
    for ch in range(3):
        _, y, _ = sig.dlsim((block.A, block.B, block.C, block.D, 1 / FS), u[:, ch])
        for r in range(y.shape[1]):
            assert _rel(stepped[:, r, ch], y[:, r]) < 1e-12


def test_filter_bank_matches_scipy_per_block(rng):
    """A bank of a weak integrator on inputs 0-1 and the band-pass on input 2, stepped in one compiled
    call, against scipy per block (dlsim to 1e-12; the independent designs as in the tests above)."""
    wi = weak_integrator(channels=2)
    num, den = _band_pass()
    bp = tf_filter(num, den, FS, channels=1)
    bank = FilterBank([(wi, 0), (bp, 2)], 3)
    u = rng.normal(size=(3000, 3))
    y = np.array([bank.step(row).copy() for row in u])  # wi: (2 rows x 2 channels) row-major, then bp: 2
    assert y.shape == (3000, 6)
    sos = _weak_integrator_sos(3, 2 * np.pi)
    for ch in range(2):
        _, ref, _ = sig.dlsim((wi.A, wi.B, wi.C, wi.D, 1 / FS), u[:, ch])
        assert _rel(y[:, ch], ref[:, 0]) < 1e-12 and _rel(y[:, 2 + ch], ref[:, 1]) < 1e-12
        assert _rel(y[:, ch], sig.sosfilt(sos, u[:, ch])) < 1e-9
    for row in range(2):
        b, a = sig.bilinear(num[row], den, FS)
        assert _rel(y[:, 4 + row], sig.lfilter(b, a, u[:, 2])) < 1e-12
    np.testing.assert_array_equal(wi.x, bank.X[:wi.x.size].reshape(wi.x.shape))  # the block's state is the bank's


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
