"""Stage feedforward adaptation in the closed loop (thesis 4.3, figure 4.7)."""

import numpy as np
import pytest

from avis_mb import nominal_parameters
from avis_mb.io.runlog import read_log
from avis_mb.app.scenarios import SimulationConfig, simulate
from controllers.feedforward import StageFeedforward


def _ratio(log, plant_params):
    return log["stage_theta"][-1] / StageFeedforward(plant_params).theta


@pytest.mark.slow
def test_adaptation_moves_the_stage_parameters_from_ten_percent_towards_the_truth(tmp_path):
    summary = simulate(SimulationConfig(scenario="adaptive", duration=3.0, adapt_start_s=1.0), tmp_path,
                       progress=False)
    log = read_log(tmp_path / "run.h5")
    start = log["stage_theta"][0] / StageFeedforward(nominal_parameters()).theta
    assert np.allclose(start, 0.1)
    ratio = _ratio(log, nominal_parameters())
    assert np.all(np.abs(ratio - 1) < 0.2), ratio  # from 0.9 off to within 20 % in 2 s
    assert summary["adaptation_frozen"] is False
    assert np.allclose(summary["stage_theta_over_true"], ratio)
    before = int(1.0 * 9000) - 1
    assert np.array_equal(log["stage_theta"][before], log["stage_theta"][0])  # nothing before the start


@pytest.mark.slow
@pytest.mark.parametrize("mass_scale", [1.0, 1.3])
def test_stage_converges_within_two_percent_in_ten_seconds(tmp_path, mass_scale):
    plant = nominal_parameters().with_values({"stage.mass": 0.1689 * mass_scale})
    simulate(SimulationConfig(scenario="adaptive", duration=11.0, adapt_start_s=1.0), tmp_path,
             plant_params=plant, progress=False)
    ratio = _ratio(read_log(tmp_path / "run.h5"), plant)
    assert np.all(np.abs(ratio - 1) < 0.02), ratio


@pytest.mark.slow
def test_reproduce_adaptation_script_writes_figures_and_table(tmp_path, run_script):

    res = run_script("scripts/reproduce_adaptation.py", "--out", str(tmp_path), "--duration", "1.5", "--start", "0.6", "--quiet")
    assert res.returncode == 0, res.stderr
    assert "| m_eq |" in res.stdout and "stage error max" in res.stdout and "filtered error power, x" in res.stdout
    for name in ("fig4_7_stage_parameters.png", "fig4_8_stage_error_adaptation.png", "fig4_9_filtered_error_psd.png",
                 "fig4_10_unfiltered_error_psd.png", "final_errors.md", "run.h5"):
        assert (tmp_path / name).stat().st_size > 100, name


@pytest.mark.slow
def test_reproduce_adaptation_compares_the_laws(tmp_path, run_script):
    """--laws: FeKF and FeRLS bring the stage within 2 % in 10 s; FeLMS is still far off."""
    res = run_script("scripts/reproduce_adaptation.py", "--out", str(tmp_path), "--duration", "12", "--laws", "--quiet")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "laws_stage_parameters.png").stat().st_size > 20000
    rows = {line.split("|")[1].strip(): [float(c.strip().rstrip(" %")) for c in line.split("|")[2:5]]
            for line in (tmp_path / "laws.md").read_text().splitlines()[2:]}
    assert max(abs(v) for v in rows["fekf"]) < 2 and max(abs(v) for v in rows["ferls"]) < 2, rows
    assert max(abs(v) for v in rows["felms"]) > 5, rows


def _switch_on(tmp_path, stage_error):
    """Seed 11 to 0.25 s after switch-on: the stage error before and after it."""
    config = SimulationConfig(scenario="adaptive", duration=1.25, seed=11, adapt_start_s=1.0,
                              extra={"stage_error": stage_error})
    simulate(config, tmp_path, progress=False, figures=False)
    log = read_log(tmp_path / "run.h5")
    t, e = log["t"], np.abs(log["stage_error"])
    theta = log["stage_theta"] / StageFeedforward(nominal_parameters()).theta
    on = t >= 1.0
    return e[(t >= 0.5) & ~on].max(), e[on].max(), theta[on]


def test_stage_error_does_not_grow_at_switch_on(tmp_path):
    """The law is judged by the error of its current parameters: the first updates, which move theta within
    milliseconds, do not overshoot m_eq k/m (the plain filtered error of (3.46) took it to 1.6x true
    with m_eq at its bound 0, and the stage error to 5.6 um from 3.4 um)."""
    before, after, theta = _switch_on(tmp_path, "modified")
    assert after <= before, (after, before)
    assert theta[:, 2].max() < 1.0, theta[:, 2].max()  # m_eq k/m approaches the truth from below


@pytest.mark.slow
def test_switch_on_script_compares_the_plain_and_modified_errors(tmp_path, run_script):
    """scripts/stage_switch_on.py on seed 11: the thesis's plain form, kept to compare, overshoots (m_eq k/m past
    1.3x, the stage error up 1.4x and more), the modified one does not; the figure and the table are written."""
    res = run_script("scripts/stage_switch_on.py", "--out", str(tmp_path), "--duration", "1.25", "--quiet")
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "stage_switch_on.png").stat().st_size > 50000
    import csv

    rows = {r["form"]: r for r in csv.DictReader(open(tmp_path / "stage_switch_on.csv"))}
    plain, modified = rows["plain"], rows["modified"]
    assert float(plain["post_um"]) > 1.4 * float(plain["pre_um"]) and float(plain["k_max"]) > 1.3, plain
    assert float(modified["post_um"]) <= float(modified["pre_um"]) and float(modified["k_max"]) < 1.0, modified
    assert "| 11 | plain |" in res.stdout and "| 11 | modified |" in res.stdout


def test_unknown_error_form_is_refused():
    from avis_mb.model.errors import ConfigError
    from controllers.stage_adaptation import StageAdaptation

    p = nominal_parameters()
    theta = StageFeedforward(p).theta
    with pytest.raises(ConfigError, match="modified"):
        StageAdaptation(p, theta, theta, error="delayed")
