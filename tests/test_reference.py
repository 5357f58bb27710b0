"""Third-order stage references."""

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from controllers.reference import JerkSquareWave, PointToPoint, ReferenceError, check_stage_reference

FS = 9000.0


@pytest.mark.slow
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


def _integrate_square_jerk(t, jerk, period):
    """(r, r', r'', r''') of a jerk +J on the first, -J on the second half of each period, integrated
    exactly segment by segment (Taylor polynomials of a constant jerk) from the state at t = 0.

    The start state follows from the square wave's half-wave antisymmetry x(t + T/2) = -x(t)
    (only odd harmonics): a(T/2) = -a(0) gives a0 = -J T/4; v(T/2) = v0 + a0 T/2 + J T^2/8 = -v0
    gives v0 = 0; r(T/2) = r0 + a0 T^2/8 + J T^3/48 = -r0 gives r0 = J T^3/192.
    """
    half = period / 2
    n_seg = int(np.max(t) // half) + 1
    states = np.empty((n_seg + 1, 3))
    states[0] = (jerk * period**3 / 192, 0.0, -jerk * period / 4)
    jerks = jerk * np.where(np.arange(n_seg) % 2 == 0, 1.0, -1.0)
    for s in range(n_seg):  # carry the state across each switch: continuity is built in here
        r0, v0, a0 = states[s]
        js = jerks[s]
        states[s + 1] = (r0 + v0 * half + a0 * half**2 / 2 + js * half**3 / 6,
                         v0 + a0 * half + js * half**2 / 2, a0 + js * half)
    seg = np.minimum((t // half).astype(int), n_seg - 1)
    tau = t - seg * half
    r0, v0, a0 = states[seg].T
    js = jerks[seg]
    return np.array([r0 + v0 * tau + a0 * tau**2 / 2 + js * tau**3 / 6,
                     v0 + a0 * tau + js * tau**2 / 2, a0 + js * tau, js])


def test_step_and_samples_agree_exactly():
    """The per-sample stream (step(), as the controller reads it, and samples()) over 3 s, 18.75 periods,
    against the exact piecewise-polynomial integration of the square-wave jerk done here."""
    stroke, f = 2e-3, 6.25
    ref = JerkSquareWave(stroke=stroke, frequency_hz=f, fs_hz=FS)
    n = int(3 * FS)
    stepped = np.column_stack([ref.step().copy() for _ in range(n)])  # step() reuses its buffer
    jerk = 192 * f**3 * stroke / 2  # r between +-stroke/2: r0 = J T^3/192 = stroke/2
    exact = _integrate_square_jerk(np.arange(n) / FS, jerk, 1 / f)
    assert np.max(exact[0]) == pytest.approx(stroke / 2, rel=1e-6)
    for i in range(4):
        assert np.max(np.abs(stepped[i] - exact[i])) < 1e-10 * np.max(np.abs(exact[i])), i
    later = JerkSquareWave(stroke=stroke, frequency_hz=f, fs_hz=FS)
    later.samples(n // 2)
    part = later.samples(n - n // 2)  # continues from sample n/2
    assert np.max(np.abs(part[0] - exact[0, n // 2:])) < 1e-10 * stroke


def test_jerk_square_wave_is_continuous_across_its_switches():
    """r, r', r'' continuous at every jerk switch (half periods, 10 of them), the jerk jumping by 2 J."""
    ref = JerkSquareWave(stroke=2e-3, frequency_hz=6.25)
    J, half = ref.jerk, ref.period / 2
    eps = 1e-9
    v_max, a_max = J * ref.period**2 / 32, J * ref.period / 4  # peak |r'| (at quarter periods), |r''|
    for k in range(1, 11):
        before, after = ref.evaluate([k * half - eps, k * half + eps]).T
        jumps = np.abs(after - before)
        # across 2 eps a continuous function moves by at most 2 eps times its derivative's peak
        assert jumps[0] <= 2 * eps * v_max * 1.01 + 1e-18
        assert jumps[1] <= 2 * eps * a_max * 1.01 + 1e-15
        assert jumps[2] <= 2 * eps * J * 1.01 + 1e-12
        assert jumps[3] == pytest.approx(2 * J)
        assert abs(before[2]) == pytest.approx(a_max, rel=1e-6)  # the acceleration peaks at the switches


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
