"""Chapter 4 results on the default model, measured from the logs with the analysis code."""


import numpy as np
import pytest

from avis_mb.app.analysis import harmonic_psd, psd
from avis_mb.io.runlog import read_log
from avis_mb.app.scenarios import SimulationConfig, simulate



@pytest.mark.slow
def test_scenario_ordering_over_ten_seconds(tmp_path):
    logs = {}
    for name in ("passive", "fb", "fb+ff-nonlinear"):
        simulate(SimulationConfig(scenario=name, duration=10.0, seed=0), tmp_path / name, progress=False)
        logs[name] = read_log(tmp_path / name / "run.h5")
    fs, start = 9000.0, 9000
    harm = {n: harmonic_psd(log["a_i_true"][start:, 0], fs)[0] for n, log in logs.items()}
    for k in (1, 3):
        assert harm["passive"][k] / harm["fb+ff-nonlinear"][k] >= 100, (k, harm)

    def peak(log):
        f, p = psd(log["a_i_true"][start:, 0], fs)
        band = (f > 20) & (f < 60)
        return p[band].max()

    assert peak(logs["passive"]) / peak(logs["fb"]) >= 10
    err = {n: np.max(np.abs(log["stage_error"][start:])) for n, log in logs.items()}
    assert err["passive"] > err["fb"] > err["fb+ff-nonlinear"], err


def _sdof(r, zeta):
    """|1 / (1 - r^2 + 2 j zeta r)|: the base's x mode driven by the stage's reaction force, at
    r = f / f_n with relative damping zeta (the skyhook's damping is absolute, so it adds to zeta)."""
    return 1.0 / np.abs(1 - r**2 + 2j * zeta * r)


@pytest.fixture(scope="module")
def short_runs(tmp_path_factory):
    """passive, fb and fb+ff-linear, 3 s each with the same seed (VC-D floor, noise on); analysed from
    0.64 s, after the reference's 0.32 s fade-in and two more periods."""
    out = tmp_path_factory.mktemp("ch4")
    logs = {}
    for name in ("passive", "fb", "fb+ff-linear"):
        simulate(SimulationConfig(scenario=name, duration=3.0, seed=0), out / name, progress=False)
        logs[name] = read_log(out / name / "run.h5")
    return logs, int(0.64 * 9000)


def test_scenario_ordering_in_a_short_run(short_runs, params):
    """Chapter 4's ordering, passive > fb > fb+ff, with margins from a one-mode model of the base's x axis.

    The stage's reaction drives the base's x mode, f_n = sqrt(k_x / (m_base + m_stage + m_c)) = 35 Hz,
    2 % damped passively; the skyhook is designed for 0.7 (thesis 3.19).  The power ratio
    passive / fb at harmonic k is then (|H(r, 0.02)| / |H(r, 0.72)|)^2 at r = 6.25 k / 35: 2.2, 40, 11, 3.1
    at k = 3, 5, 7, 9; the test asks for half of that (the x mode couples to theta_y, the loop has its
    delay, the floor adds its share), and for no more than 7 % loss at k = 1 (predicted a 7 % gain).  Above k = 9 the
    harmonics sink to the floor's and the sensors' level and the one-mode model no longer holds.
    The feedforward (exact model) cancels the reaction: what is left is the accelerometers' noise,
    1e-6 m/s^2/sqrt(Hz), i.e. 1e-12 (m/s^2)^2/Hz fed back by the skyhook: fb+ff must sit below
    1e-10 and 100 times below fb at every harmonic.  At the base mode (35 Hz bin), the floor drives
    the base through the suspension: the damping ratio alone gives (0.72 / 0.02)^2 ~ 1300 in power;
    the test asks for 100, and the floor feedforward another 100 on top."""
    logs, start = short_runs
    fs = 9000.0
    harm = {n: harmonic_psd(log["a_i_true"][start:, 0], fs)[0] for n, log in logs.items()}
    m_total = params.base.mass + params.stage.body.mass + params.compliant.body.mass
    k_x, c_x = params.suspension.stiffness[0], params.suspension.damping[0]
    f_n = np.sqrt(k_x / m_total) / (2 * np.pi)
    zeta_p = c_x / (2 * np.sqrt(k_x * m_total))
    assert f_n == pytest.approx(35.0, abs=0.5) and zeta_p == pytest.approx(0.02, abs=1e-3)
    for k in (1, 3, 5, 7, 9):
        r = 6.25 * k / f_n
        predicted = (_sdof(r, zeta_p) / _sdof(r, zeta_p + 0.7)) ** 2
        need = 0.93 if k == 1 else 0.5 * predicted
        assert harm["passive"][k] / harm["fb"][k] >= need, (k, predicted, harm["passive"][k] / harm["fb"][k])
    for k in (1, 3, 5, 7, 9, 11, 13):
        assert harm["fb+ff-linear"][k] < 1e-10, (k, harm["fb+ff-linear"][k])
        assert harm["fb"][k] / harm["fb+ff-linear"][k] >= 100, (k, harm)

    def at_mode(log):
        f, p = psd(log["a_i_true"][start:, 0], fs)
        return p[np.argmin(np.abs(f - f_n))]

    assert at_mode(logs["passive"]) / at_mode(logs["fb"]) >= 100
    assert at_mode(logs["fb"]) / at_mode(logs["fb+ff-linear"]) >= 100
    # the stage error follows the base's x acceleration (the encoder measures against the base):
    # each step cuts it, by more than 2x here (measured 7x and 30x)
    err = {n: np.max(np.abs(log["stage_error"][start:])) for n, log in logs.items()}
    assert err["passive"] > 2 * err["fb"] > 4 * err["fb+ff-linear"], err


@pytest.mark.slow
def test_reproduce_chapter4_writes_figures_and_table(tmp_path, run_script):
    res = run_script("scripts/reproduce_chapter4.py", "--out", str(tmp_path), "--duration", "0.5", "--scenarios", "passive,fb+ff-linear", "--quiet")
    assert res.returncode == 0, res.stderr
    for name in ("fig4_4_psd_a_i.png", "fig4_5_psd_a_ix_zoom.png", "fig4_6_cumulative_psd_a_ix.png",
                 "fig4_8_stage_error.png"):
        assert (tmp_path / name).stat().st_size > 10000, name
    rows = (tmp_path / "table_4_1.csv").read_text().splitlines()
    assert rows[0].startswith("run,window_from [s],window_to [s],psd_a_i_x_h1 [(m/s^2)^2/Hz]") and len(rows) == 3
    assert rows[0].endswith("stage_error_rms [nm],stage_error_max [nm]")
    table = (tmp_path / "table_4_1.md").read_text()
    assert "| passive | 0-0.5 s" in table and "Reduction against passive" in table and "RMS [nm]" in table
