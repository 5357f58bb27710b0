"""Third-order stage references."""

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from controllers.reference import JerkSquareWave, PointToPoint, ReferenceError, check_stage_reference

FS = 9000.0


def test_jerk_square_wave_matches_its_fourier_series():
    """Independent derivation: r = 4J/(pi w^3) sum_k odd cos(k w t)/k^4 and its derivatives."""
    ref = JerkSquareWave(stroke=2e-3, frequency_hz=6.25)
    t = np.linspace(0.0, 0.32, 777)
    w, J = 2 * np.pi * 6.25, ref.jerk
    k = np.arange(1, 40001, 2)[:, None]
    c, s = np.cos(k * w * t), np.sin(k * w * t)
    series = 4 * J / np.pi * np.array([
        (c / (k**4 * w**3)).sum(0), (-s / (k**3 * w**2)).sum(0), (-c / (k**2 * w)).sum(0)])
    r = ref.evaluate(t)
    # truncation of the series at k = 40000: 1/k^4, 1/k^3, 1/k^2 convergence
    for i, tol in enumerate((1e-9, 1e-8, 2e-5)):
        assert np.max(np.abs(r[i] - series[i])) < tol * np.max(np.abs(r[i]))


def test_jerk_square_wave_stroke_symmetry_and_odd_harmonics():
    ref = JerkSquareWave(stroke=2e-3, frequency_hz=6.25)
    n = int(FS / 6.25) * 8  # eight periods
    r = ref.samples(n)
    assert r[0].max() == pytest.approx(1e-3) and r[0].min() == pytest.approx(-1e-3, rel=1e-6)
    spectrum = np.abs(np.fft.rfft(r[0])) / n
    fundamental = 8  # bin of 6.25 Hz over eight periods
    odd = spectrum[fundamental * np.arange(1, 14, 2)]
    even = spectrum[fundamental * np.arange(2, 14, 2)]
    assert np.allclose(odd[:4] / odd[0], 1.0 / np.arange(1, 8, 2) ** 4, rtol=1e-3)  # 1/k^4
    assert np.max(even) < 1e-12 * odd[0]
    assert np.all(np.abs(np.abs(r[3]) - ref.jerk) == 0.0)


def test_derivatives_integrate_to_each_other():
    for ref in (JerkSquareWave(stroke=2e-3), PointToPoint(0.0, 3e-3, v_max=0.05, a_max=2.0, j_max=300.0)):
        t = np.linspace(0, 0.39, 200001)  # not ending on a jerk switch
        r = ref.evaluate(t)
        dt = t[1] - t[0]
        for i in range(3):
            integrated = r[i, 0] + cumulative_trapezoid(r[i + 1], t, initial=0.0)
            err = np.max(np.abs(integrated - r[i]))
            if i < 2:  # continuous integrands: trapezoid error O(dt^2)
                assert err < 1e-6 * np.max(np.abs(r[i]))
            else:  # the jerk jumps: each switch costs the trapezoid up to |j| dt / 2
                switches = np.count_nonzero(np.diff(r[3]))
                assert err <= np.max(np.abs(r[3])) * dt / 2 * switches * (1 + 1e-9)


def test_point_to_point_respects_its_limits_and_ends_at_rest():
    ref = PointToPoint(-1e-3, 3e-3, v_max=0.05, a_max=2.0, j_max=300.0, t_start=0.01)
    t = np.arange(0, ref.t_start + ref.duration + 0.05, 1 / FS)
    r, v, a, j = ref.evaluate(t)
    assert r[0] == -1e-3 and r[-1] == 3e-3
    assert np.max(np.abs(v)) <= 0.05 * (1 + 1e-12)
    assert np.max(np.abs(a)) <= 2.0 * (1 + 1e-12)
    assert np.max(np.abs(j)) <= 300.0
    eps = 1e-9
    end = ref.evaluate([ref.t_start + ref.duration - eps])[:, 0]  # continuity into the rest state
    assert abs(end[0] - 3e-3) < 300.0 * eps**3 and abs(end[1]) < 300.0 * eps**2 and abs(end[2]) <= 300.0 * eps * 1.01
    assert ref.tv > 0 and ref.ta > 0  # this move reaches both limits


def test_short_move_is_jerk_limited():
    ref = PointToPoint(0.0, 1e-6, v_max=1.0, a_max=100.0, j_max=100.0)
    assert ref.ta == 0.0 and ref.tv == pytest.approx(0.0, abs=1e-12)
    assert ref.evaluate([ref.duration])[0, 0] == pytest.approx(1e-6)


def test_step_and_samples_agree_exactly():
    a, b = JerkSquareWave(stroke=2e-3), JerkSquareWave(stroke=2e-3)
    stepped = np.column_stack([a.step().copy() for _ in range(3000)])  # step() reuses its buffer
    assert np.array_equal(stepped, b.samples(3000))


def test_reference_beyond_the_joint_limit_is_refused(params):
    with pytest.raises(ReferenceError, match=r"beyond the stage joint limit 'stage.stroke' = 0.005 m"):
        check_stage_reference(JerkSquareWave(stroke=0.012), params)


def test_reference_faster_than_the_stage_can_follow_is_refused(params):
    with pytest.raises(ReferenceError, match=r"'stage.current_limit' = 2.0 A"):
        check_stage_reference(JerkSquareWave(stroke=0.008, frequency_hz=60.0), params)
    peak = check_stage_reference(JerkSquareWave(stroke=2e-3), params)
    assert 0 < peak < params.stage.current_limit


def test_bad_reference_parameters():
    with pytest.raises(ReferenceError, match="stroke must be a positive number"):
        JerkSquareWave(stroke=-1.0)
    with pytest.raises(ReferenceError, match="j_max must be positive"):
        PointToPoint(0, 1, 1, 1, 0.0)


def test_ramped_wave_starts_from_rest_and_stays_consistent():
    ref = JerkSquareWave(stroke=2e-3, frequency_hz=6.25, ramp_s=0.32)
    start = ref.evaluate([0.0])[:, 0]
    assert np.array_equal(start, np.zeros(4))
    t = np.linspace(0, 0.5, 400001)
    r = ref.evaluate(t)
    for i in range(2):  # position and velocity from their derivatives (continuous integrands)
        integrated = r[i, 0] + cumulative_trapezoid(r[i + 1], t, initial=0.0)
        assert np.max(np.abs(integrated - r[i])) < 1e-6 * np.max(np.abs(r[i]))
    after = t > 0.32
    assert np.array_equal(r[:, after], JerkSquareWave(stroke=2e-3).evaluate(t[after]))
