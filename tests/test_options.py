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


OTHER_COMMANDS = [
    (["urdf", "--out", "/nonexistent-avis-dir/x.urdf"], "--out /nonexistent-avis-dir/x.urdf: cannot write"),
    (["check", "--n", "0"], "--n: the number of random states must be >= 1"),
    (["check", "--tilt", "2"], "must lie in [0, suspension.tilt_limit"),
    (["plant-server", "--port", "70000"], "--port must lie in 0-65535"),
    (["plant-server", "--drop", "2"], "--drop is the fraction of packets lost each way"),
    (["plant-server", "--floor", "VC-Q"], "unknown floor level 'VC-Q'"),
    (["view", "--magnification", "-5", "--exit-after", "0"], "--magnification must be a finite number > 0"),
]


@pytest.mark.parametrize("args, message", OTHER_COMMANDS, ids=[" ".join(a) for a, _ in OTHER_COMMANDS])
def test_other_commands_refuse_bad_options_in_one_line(tmp_path, args, message):
    res = subprocess.run([sys.executable, "-m", "avis_mb.app.cli", *args], capture_output=True, text=True,
                         cwd=tmp_path, env={**os.environ, "MPLBACKEND": "Agg"}, timeout=120)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert res.stderr.startswith("avis: error: ") and res.stderr.count("\n") == 1 and message in res.stderr, res.stderr
    assert "open http" not in res.stdout and "plant server on" not in res.stdout  # refused before starting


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
