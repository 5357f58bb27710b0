"""The floor's VC spectrum measured on generated floor motion, per one-third octave band.

The VC criteria give an RMS velocity per one-third octave band (VC-D 6.25 um/s, VC-A 50 um/s);
a band centred on fc runs from f1 = fc 2^(-1/6) to f2 = fc 2^(1/6) = f1 2^(1/3), width
0.2316 fc.  The floor's velocity PSD v^2 / (0.2316 f) integrates over a band to
v^2 ln(2^(1/3)) / 0.2316 = 0.9976 v^2: the criterion's value to 0.24 %.  The references below
are these integrals written out here, not the package's PSD function.
"""

import numpy as np
import pytest
import scipy.signal as sig
from scipy.integrate import cumulative_trapezoid

from avis_mb.sim import disturbances
from avis_mb.sim.disturbances import FloorSpectrum, FloorStream, floor_motion

FS = 500.0  # Hz: the criterion's band ends at 80 Hz, so 500 Hz resolves everything of interest
T = 256.0  # s of floor motion
N = int(FS * T)
CENTRES = np.array([8.0, 10.0, 12.5, 16.0, 20.0, 25.0, 31.5, 40.0, 50.0, 63.0])  # inside the 1-80 Hz criterion
F1, F2 = CENTRES * 2 ** (-1 / 6), CENTRES * 2 ** (1 / 6)
VC_UM_S = {"VC-D": 6.25, "VC-A": 50.0}  # the criteria, um/s per band (DESIGN.md)
ROTATION_LENGTH = 2.0  # m, FloorSpectrum's default span: rotations = translations / L


def _band_velocity_power(v_rms):
    """v^2 ln(f2/f1) / 0.2316 per band [(m/s)^2]: the flat criterion's PSD integrated over each band."""
    return np.full(len(CENTRES), v_rms**2 * np.log(2 ** (1 / 3)) / 0.2316)


def _welch_band_power(x):
    """Welch PSD (Hann, 16 s segments, half overlap) integrated over each band, the band edges
    interpolated in the cumulative integral (no whole-bin rounding at the edges)."""
    nper = int(16 * FS)
    f, p = sig.welch(x, FS, window="hann", nperseg=nper, noverlap=nper // 2, axis=0)
    c = cumulative_trapezoid(p, f, initial=0.0, axis=0)
    return np.interp(F2, f, c) - np.interp(F1, f, c)


def _periodogram_band_power(x, f1=F1, f2=F2):
    """The whole record's periodogram summed over the bins of each band."""
    f, p = sig.periodogram(x, FS, window="boxcar")
    return np.array([p[(f >= a) & (f < b)].sum() * f[1] for a, b in zip(f1, f2)])


@pytest.mark.parametrize("level", ["VC-D", "VC-A"])
def test_welch_psd_per_band_gives_the_criterion(level):
    """Welch's estimate per band within 3 sigma of a Gaussian noise's scatter, 1 / sqrt(B T) (14 % at
    8 Hz down to 5 % at 63 Hz; this synthesis, with exact amplitudes and random phases, scatters less:
    1 % measured); the ten bands together, 1 / sqrt(sum B T) = 0.8 %, within 2.5 %.  Translations
    at the criterion, rotations at it over the rocking span squared."""
    motion = floor_motion(FloorSpectrum(level=level), N, FS, seed=3)
    v = VC_UM_S[level] * 1e-6
    expected = _band_velocity_power(v)
    tol = 3 / np.sqrt(0.2316 * CENTRES * T)
    for axis, scale in ((0, 1.0), (2, 1.0), (3, 1 / ROTATION_LENGTH**2)):
        got = _welch_band_power(motion.v[:, axis])
        rel = got / (expected * scale) - 1
        assert np.all(np.abs(rel) < tol), (axis, np.round(rel, 3))
        assert abs(got.sum() / (expected.sum() * scale) - 1) < 0.025
        rms_um_s = np.sqrt(got / scale) * 1e6
        assert np.all(np.abs(rms_um_s / VC_UM_S[level] - 1) < 0.075)  # the band RMS the criterion names


def test_each_band_of_the_record_has_exactly_the_criterion():
    """The record's own periodogram (whole record, exact bins): velocity, acceleration and pose per band
    against the criterion's integrals to 1 % (the bins at the band edges: 2 df / B = 0.4 % at 8 Hz).
    Acceleration: (2 pi)^2 v^2 (f2^2 - f1^2) / (2 0.2316); pose: v^2 (1/f1^2 - 1/f2^2) / (2 (2 pi)^2 0.2316)."""
    motion = floor_motion(FloorSpectrum(level="VC-D", axes=("z",)), N, FS, seed=8)
    v = VC_UM_S["VC-D"] * 1e-6
    vel = _periodogram_band_power(motion.v[:, 2])
    acc = _periodogram_band_power(motion.a[:, 2])
    pose = _periodogram_band_power(motion.q[:, 2])
    np.testing.assert_allclose(vel, _band_velocity_power(v), rtol=0.01)
    np.testing.assert_allclose(acc, (2 * np.pi) ** 2 * v**2 * (F2**2 - F1**2) / (2 * 0.2316), rtol=0.01)
    np.testing.assert_allclose(pose, v**2 * (1 / F1**2 - 1 / F2**2) / (2 * (2 * np.pi) ** 2 * 0.2316), rtol=0.01)
    # only z was asked for
    assert np.all(motion.v[:, [0, 1, 3, 4, 5]] == 0)
    # above the criterion's 80 Hz the acceleration PSD rolls off as (80 / f)^4: the 100-200 Hz octave
    f_a, f_b = np.array([100.0]), np.array([200.0])
    s80 = (2 * np.pi) ** 2 * 80.0 * v**2 / 0.2316  # acceleration PSD at 80 Hz [(m/s^2)^2/Hz]
    expected = s80 * 80.0**4 * (f_a**-3 - f_b**-3) / 3
    np.testing.assert_allclose(_periodogram_band_power(motion.a[:, 2], f_a, f_b), expected, rtol=0.01)


def test_the_level_scales_as_the_criterion_velocity_squared(monkeypatch):
    """Same seed: VC-C (12.5 um/s) has 4x the power of VC-D (6.25 um/s) in every band, and a
    criterion velocity scaled by sqrt(2) doubles it."""
    base = _welch_band_power(floor_motion(FloorSpectrum(level="VC-D"), N, FS, seed=5).v[:, 0])
    four = _welch_band_power(floor_motion(FloorSpectrum(level="VC-C"), N, FS, seed=5).v[:, 0])
    np.testing.assert_allclose(four / base, 4.0, rtol=1e-9)
    monkeypatch.setitem(disturbances.VC_CURVES, "VC-D", disturbances.VC_CURVES["VC-D"] * np.sqrt(2))
    two = _welch_band_power(floor_motion(FloorSpectrum(level="VC-D"), N, FS, seed=5).v[:, 0])
    np.testing.assert_allclose(two / base, 2.0, rtol=1e-9)


def test_the_stream_has_the_criterion_per_band():
    """FloorStream (filtered white noise, overlap-add): Welch per band within the Gaussian scatter of the
    first test, translations and rotations, 256 s at 500 Hz (eight blocks)."""
    motion = FloorStream(FloorSpectrum(level="VC-D"), FS, seed=3, block=1 << 14).motion(N)
    v = VC_UM_S["VC-D"] * 1e-6
    expected = _band_velocity_power(v)
    tol = 3 / np.sqrt(0.2316 * CENTRES * T)
    for axis, scale in ((0, 1.0), (2, 1.0), (3, 1 / ROTATION_LENGTH**2)):
        got = _welch_band_power(motion.v[:, axis])
        assert np.all(np.abs(got / (expected * scale) - 1) < tol), (axis, np.round(got / (expected * scale) - 1, 3))
        assert abs(got.sum() / (expected.sum() * scale) - 1) < 0.05


def test_a_streamed_sample_does_not_depend_on_the_run_length_or_the_order_asked():
    """Sample k of a seed is one value: read in order, read out of order after a restart, read from a
    second stream; another seed gives another floor."""
    spectrum = FloorSpectrum(level="VC-D")
    ref = FloorStream(spectrum, 9000.0, seed=4, block=4096).motion(20000)
    other = FloorStream(spectrum, 9000.0, seed=4, block=4096)
    for k in (15000, 3, 4095, 4096, 19999, 0, 8191):
        np.testing.assert_array_equal(other.row(k), np.stack([ref.q[k], ref.v[k], ref.a[k]]))
    assert not np.allclose(FloorStream(spectrum, 9000.0, seed=5, block=4096).motion(2000).a, ref.a[:2000])
    only_z = FloorStream(FloorSpectrum(level="VC-D", axes=("z",)), 9000.0, seed=4, block=4096).motion(2000)
    assert np.all(only_z.a[:, [0, 1, 3, 4, 5]] == 0) and np.all(only_z.a[:, 2] == ref.a[:2000, 2])


def test_a_prefetched_segment_is_the_same_rows_and_costs_no_filtering_when_reached():
    spectrum = FloorSpectrum(level="VC-D")
    ref = FloorStream(spectrum, 9000.0, seed=4, block=4096).motion(12000)
    stream = FloorStream(spectrum, 9000.0, seed=4, block=4096)
    stream.prefetch()  # nothing before the first row
    for k in range(12000):
        if k % 4096 == 100:  # the next segment computed ahead ...
            stream.prefetch()
            stream._compute = _no_filtering  # ... so that reaching it filters nothing
        if k % 4096 == 0 and k:
            del stream._compute
        np.testing.assert_array_equal(stream.row(k), np.stack([ref.q[k], ref.v[k], ref.a[k]]))


def _no_filtering(j):
    raise AssertionError(f"block {j} filtered on the sample path")


def test_streamed_pose_velocity_and_acceleration_are_consistent_across_blocks():
    """Central differences of the pose give the velocity, of the velocity the acceleration, at 9 kHz over
    22 s (more than five blocks and their seams): to 0.1 % and 1 % of their RMS (the difference
    quotient's own error, (w dt)^2 / 6 over the 80 Hz band and its roll-off)."""
    m = FloorStream(FloorSpectrum(level="VC-D"), 9000.0, seed=1).motion(200000)
    dt = 1 / 9000.0
    for x, dx in ((m.q, m.v), (m.v, m.a)):
        fd = (x[2:] - x[:-2]) / (2 * dt)
        rel = np.std(fd - dx[1:-1], axis=0) / np.std(dx[1:-1], axis=0)
        assert np.all(rel < (1e-3 if x is m.q else 1e-2)), rel
