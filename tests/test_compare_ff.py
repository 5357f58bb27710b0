"""End to end: the linear vs nonlinear feedforward study on a few cases."""

import csv

import numpy as np



def test_quick_study_runs_and_orders_the_forms(tmp_path, run_script):
    out = tmp_path / "cff"
    res = run_script("scripts/compare_ff.py", "--quick", "--duration", "0.3", "--settle", "0.16", "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert "Summary:" in res.stdout
    assert (out / "compare_ff.png").stat().st_size > 20000
    rows = list(csv.DictReader(open(out / "results.csv")))
    axes = ("x", "y", "z", "theta_x", "theta_y", "theta_z")

    def diff(sweep, value, form):
        row = next(r for r in rows if r["sweep"] == sweep and float(r["value"]) == value and r["form"] == form)
        v = np.array([float(row[f"diff_rms_{a}"]) for a in axes])
        return np.sqrt(np.sum(v[:3] ** 2) + 0.09 * np.sum(v[3:] ** 2))

    # the linear form's error against the nonlinear one is first order in the tilt ...
    ratio = diff("tilt", 1e-3, "linear") / diff("tilt", 1e-6, "linear")
    assert 100 < ratio < 1e4
    # ... and the extended form removes most of it
    assert diff("tilt", 1e-3, "extended") < 0.1 * diff("tilt", 1e-3, "linear")
    assert diff("tilt", 1e-3, "nonlinear") == 0.0
