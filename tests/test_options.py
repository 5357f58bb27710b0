"""Options checked before a run starts (issue 16, part 6; the command-line cases are in test_cli's table of bad
input), a reader that leaves early, and what a short run's summary says it covers (--settle)."""

from __future__ import annotations

import subprocess
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from avis_mb.app.scenarios import ScenarioError, SimulationConfig, simulate

ROOT = Path(__file__).resolve().parent.parent

def test_the_library_refuses_the_same_before_creating_the_folder(tmp_path):
    with pytest.raises(ScenarioError, match="adapt_fraction"):
        simulate(SimulationConfig(scenario="adaptive", adapt_fraction=float("nan")), tmp_path / "x", progress=False)
    with pytest.raises(ScenarioError, match="p2_base"):
        simulate(SimulationConfig(scenario="fb+ff-linear", p2_base="p2.toml"), tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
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


def test_a_tuning_of_the_config_reaches_the_controller_and_a_bad_one_is_refused(tmp_path):
    """SimulationConfig.tuning: skyhook.zeta 0.35 gives the six suspension modes 0.35 of critical damping
    (the default: 0.7), pid_plus.crossover_hz changes the PID+ filter; an unknown block or field, a
    non-number and an option's own tuning are refused naming the key."""
    from avis_mb import AvisModel
    from avis_mb.app.scenarios import build_controller
    from controllers.skyhook import closed_loop_damping

    base = build_controller(SimulationConfig())
    half = build_controller(SimulationConfig(tuning={"skyhook.zeta": 0.35}))
    for ctrl, zeta in ((base, 0.7), (half, 0.35)):
        f, z = closed_loop_damping(AvisModel.default(), ctrl.skyhook_gains)
        suspension = (f > 30) & (f < 60)
        assert suspension.sum() == 6 and np.allclose(z[suspension], zeta, atol=0.02), (f, z)
    slow = build_controller(SimulationConfig(tuning={"pid_plus.crossover_hz": 50.0}))
    assert not np.allclose(slow.pid.C, base.pid.C)
    for tuning, match in (({"skyhok.zeta": 0.5}, "unknown tuning block 'skyhok'"),
                          ({"skyhook.zet": 0.5}, "unknown tuning 'skyhook.zet'"),
                          ({"skyhook.zeta": "high"}, "must be a finite float"),
                          ({"stage_adaptation.r_noise": 1.0}, "is the option adapt_r")):
        with pytest.raises(ScenarioError, match=re.escape(match)):
            SimulationConfig(tuning=tuning).validate()
