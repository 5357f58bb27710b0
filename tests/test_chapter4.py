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


def test_reproduce_chapter4_writes_figures_and_table(tmp_path, run_script):
    res = run_script("scripts/reproduce_chapter4.py", "--out", str(tmp_path), "--duration", "0.5", "--scenarios", "passive,fb+ff-linear", "--quiet")
    assert res.returncode == 0, res.stderr
    for name in ("fig4_4_psd_a_i.png", "fig4_5_psd_a_ix_zoom.png", "fig4_6_cumulative_psd_a_ix.png",
                 "fig4_8_stage_error.png"):
        assert (tmp_path / name).stat().st_size > 10000, name
    rows = (tmp_path / "table_4_1.csv").read_text().splitlines()
    assert rows[0].startswith("run,harmonic_1") and len(rows) == 3
    table = (tmp_path / "table_4_1.md").read_text()
    assert "| passive |" in table and "Reduction against passive" in table
