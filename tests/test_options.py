"""Options checked before a run starts (issue 16, part 6; the command-line cases are in test_cli's table of bad
input), a reader that leaves early, and what a short run's summary says it covers (--settle)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from avis_mb.app.scenarios import ScenarioError, SimulationConfig, simulate

ROOT = Path(__file__).resolve().parent.parent

def test_the_library_refuses_the_same_before_creating_the_folder(tmp_path):
    with pytest.raises(ScenarioError, match="adapt_fraction"):
        simulate(SimulationConfig(scenario="adaptive", adapt_fraction=float("nan")), tmp_path / "x", progress=False)
    with pytest.raises(ScenarioError, match="p2_base"):
        simulate(SimulationConfig(scenario="fb+ff-linear", p2_base="p2.toml"), tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()


def test_a_reader_that_leaves_early_ends_the_command_quietly():
    """``avis check | head -1``: exit status 141 (SIGPIPE's) and no BrokenPipeError traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "avis_mb.app.cli", "check"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    first = proc.stdout.readline()
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert first.startswith("avis model:") and proc.returncode == 141 and "Traceback" not in err, err


def test_short_runs_say_what_their_figures_cover(tmp_path):
    """The default settle time (1 s) is left out of every run longer than it, so a 2 s and a 2.1 s run agree
    (they differed 36x when runs of 2 s or less kept their start-up transient); a shorter run says its figures
    include the transient, a window too short for the harmonics' PSD says so, and --settle is honoured."""
    two, longer = (simulate(SimulationConfig(duration=d, seed=4), tmp_path / str(d), progress=False) for d in (2.0, 2.1))
    assert two["settle_s"] == longer["settle_s"] == 1.0
    assert two["rms_a_i"]["x"] == pytest.approx(longer["rms_a_i"]["x"], rel=0.15)
    assert "psd_a_i_x_harmonics" not in two and "needs 1.28 s" in two["psd_note"]
    short = simulate(SimulationConfig(duration=0.5, seed=4), tmp_path / "short", progress=False)
    assert short["settle_s"] == 0.0 and "include the start-up transient" in short["settle_note"]
    assert short["rms_a_i"]["x"] > 10 * two["rms_a_i"]["x"]  # the transient, which it says it holds
    given = simulate(SimulationConfig(duration=2.0, seed=4, settle_s=0.5), tmp_path / "given", progress=False)
    assert given["settle_s"] == 0.5 and "psd_a_i_x_harmonics" in given and "settle_note" not in given
    with pytest.raises(ScenarioError, match=r"settle_s \(--settle\) must lie in \[0, duration = 2\)"):
        simulate(SimulationConfig(duration=2.0, settle_s=2.0), tmp_path / "bad", progress=False)
