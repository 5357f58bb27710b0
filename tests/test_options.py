"""Every option of avis simulate checked before the run starts (issue 16, part 6): one line naming the
option and its allowed range, exit status 2, and no folder left behind."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from avis_mb.app.scenarios import ScenarioError, SimulationConfig, simulate

ROOT = Path(__file__).resolve().parent.parent

CASES = [
    (["--duration", "inf"], "duration must be a finite number > 0 s"),
    (["--duration", "nan"], "duration must be a finite number > 0 s"),
    (["--duration", "1e9"], "its log would take about"),
    (["--scenario", "adaptive", "--adapt-fraction", "nan"], "--adapt-fraction"),
    (["--scenario", "adaptive", "--adapt-fraction", "-1"], "--adapt-fraction"),
    (["--scenario", "adaptive", "--adapt-start", "100", "--duration", "2"], "the adaptation would never start"),
    (["--adapt-start", "3"], "--adapt-start) applies to the adaptive scenario only"),
    (["--scenario", "fb", "--law", "felms"], "--law) applies to the adaptive scenario only"),
    (["--scenario", "adaptive", "--base-band", "5,6000"], "below the Nyquist frequency, 4500 Hz"),
    (["--plant-param", "io.fs_hz=1000"], "the plant runs at 1000 Hz and the controller at 9000 Hz"),
    (["--stroke=-1e-3"], "stroke must be a finite number > 0"),
]


@pytest.mark.parametrize("args, message", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_a_bad_option_is_one_line_before_the_run_and_leaves_nothing(tmp_path, args, message):
    out = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "avis_mb.app.cli", "simulate", *args, "--quiet", "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"})
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert res.stderr.startswith("avis: error: ") and res.stderr.count("\n") == 1 and message in res.stderr, res.stderr
    assert not out.exists()


def test_the_library_refuses_the_same_before_creating_the_folder(tmp_path):
    with pytest.raises(ScenarioError, match="adapt_fraction"):
        simulate(SimulationConfig(scenario="adaptive", adapt_fraction=float("nan")), tmp_path / "x", progress=False)
    with pytest.raises(ScenarioError, match="p2_base"):
        simulate(SimulationConfig(scenario="fb+ff-linear", p2_base="p2.toml"), tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()
