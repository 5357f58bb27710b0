"""PID+ (3.22) on the nominal stage: the thesis's margins come out with two samples of delay."""

import numpy as np
import pytest

from controllers.pid_plus import pid_plus, pid_plus_tf

FS = 9000.0


def _loop(params, f, delay_samples):
    st = params.stage
    m_eq = st.body.mass / st.force_constant
    num, den = pid_plus_tf(m_eq)
    s = 2j * np.pi * f
    k = np.polyval(num, s) / np.polyval(den, s)
    p = (1 / m_eq) / (s**2 + st.damping / st.body.mass * s + st.stiffness / st.body.mass)  # (3.20)
    return k * p * np.exp(-s * delay_samples / FS)


def test_margins_match_the_thesis_with_two_samples_of_delay(params):
    """Thesis 3.3: GM 7.61 dB @ 217 Hz and 12.6 dB @ 33.7 Hz, PM 30.9 deg @ 101 Hz."""
    f = np.logspace(0.5, 3.3, 400000)
    loop = _loop(params, f, 2)
    mag, ph = np.abs(loop), np.angle(loop)
    cross = np.where(np.diff(np.sign(mag - 1.0)))[0]
    assert len(cross) == 1
    assert f[cross[0]] == pytest.approx(101, abs=1.0)
    assert np.degrees(ph[cross[0]]) + 180 == pytest.approx(30.9, abs=0.5)
    flips = [i for i in np.where(np.diff(np.sign(ph)))[0] if abs(ph[i]) > 3.0]  # -180 deg crossings
    gm = {round(f[i]): -20 * np.log10(mag[i]) for i in flips}
    upper = [fi for fi in gm if fi > 150]
    assert len(upper) == 1 and upper[0] == pytest.approx(217, abs=2)
    assert gm[upper[0]] == pytest.approx(7.61, abs=0.1)
    mid = [fi for fi in gm if 20 < fi < 60]
    assert len(mid) == 1 and mid[0] == pytest.approx(33.7, abs=0.5)
    assert -gm[mid[0]] == pytest.approx(12.6, abs=0.1)  # gain-decrease margin


def test_discrete_block_matches_the_continuous_design(params):
    st = params.stage
    m_eq = st.body.mass / st.force_constant
    block = pid_plus(m_eq, FS)
    num, den = pid_plus_tf(m_eq)
    for f_hz in (10.0, 100.0, 300.0):
        z = np.exp(2j * np.pi * f_hz / FS)
        n = block.A.shape[0]
        hd = block.C[0] @ np.linalg.solve(z * np.eye(n) - block.A, block.B[:, 0]) + block.D[0, 0]
        hc = np.polyval(num, 2j * np.pi * f_hz) / np.polyval(den, 2j * np.pi * f_hz)
        assert abs(hd / hc - 1) < 1.05 * (2 * np.pi * f_hz / FS) ** 2 / 12 * 3 + 1e-9
