"""The study scripts tell the truth by exit code (issue 16): bad options, storage errors, signals.

Options that cannot give meaningful tables are refused before any work, one line naming them and
the allowed range, exit status 2; a folder that cannot be written is one line naming it and the
cause, exit status 1; SIGINT or SIGTERM stops a multi-run study in the run it is in (no later run
starts), the tables leave that run out and say so, and the exit status is 130 or 143.
"""

from __future__ import annotations

import json
import os
import signal
import stat
from pathlib import Path

import numpy as np
import pytest

from avis_mb.app import scenarios
from avis_mb.io.runlog import StorageError, read_log
from avis_mb.io.sim_io import SimulatedIO
from avis_mb.model.parameters import nominal_parameters
from identification.experiment import Identified, run_excitation, write_identified
from identification.fit import StageFit


def _one_line(text: str) -> bool:
    return text.count("\n") == 1 and "Traceback" not in text


def _read_only_folder(tmp_path: Path) -> Path:
    """An empty folder this process cannot write into; skips where chmod does not bind (root)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR | stat.S_IRGRP | stat.S_IXGRP | stat.S_IROTH | stat.S_IXOTH)  # 0o555
    if os.access(folder, os.W_OK):
        folder.chmod(0o755)
        pytest.skip("running as root: chmod 0o555 does not stop this process writing (the path-under-a-file "
                    "cases cover the same handling)")
    return folder


@pytest.fixture
def cleanup_read_only(tmp_path):
    yield
    for p in tmp_path.rglob("*"):  # let pytest remove its tmp_path
        if p.is_dir():
            p.chmod(0o755)


# ---- item 1: options that cannot give meaningful tables --------------------------------------------

@pytest.mark.parametrize("script, args, named", [
    ("scripts/reproduce_adaptation.py", ["--duration", "1"], ["--duration 1", "--start 2", ">= 2.16"]),
    ("scripts/reproduce_adaptation.py", ["--duration", "2.1", "--start", "2"], ["--duration 2.1", "--start 2"]),
    ("scripts/reproduce_adaptation.py", ["--start", "0"], ["--start", "> 0"]),
    ("scripts/reproduce_adaptation.py", ["--start", "0.1", "--duration", "3"], ["--start 0.1", ">= 0.32"]),
    ("scripts/reproduce_adaptation.py", ["--duration", "nan"], ["--duration", "finite"]),
    ("scripts/reproduce_adaptation.py", ["--window", "0"], ["--window", "> 0"]),
    ("scripts/reproduce_adaptation.py", ["--fraction", "-1"], ["--fraction", ">= 0"]),
    ("scripts/compare_plants.py", ["--duration", "1"], ["--duration", ">= 2.28"]),
    ("scripts/compare_plants.py", ["--duration", "inf"], ["--duration", ">= 2.28"]),
    ("scripts/compare_plants.py", ["--scenarios", "passive,foo"], ["--scenarios", "unknown foo"]),
    ("scripts/compare_plants.py", ["--plants", "ideal,lab"], ["--plants", "unknown lab"]),
    ("scripts/compare_ff.py", ["--duration", "1", "--settle", "1.04"], ["--settle 1.04", "--duration 1"]),
    ("scripts/compare_ff.py", ["--duration", "nan"], ["--duration", "finite"]),
    ("scripts/reproduce_chapter5.py", ["--duration", "inf"], ["--duration", ">= 2.28"]),
    ("scripts/reproduce_chapter5.py", ["--id-periods", "2"], ["--id-periods", ">= 3"]),
    ("scripts/reproduce_chapter5.py", ["--id-period", "0"], ["--id-period", "> 0"]),
    ("scripts/reproduce_chapter5.py", ["--jobs", "0"], ["--jobs", ">= 1"]),
])
def test_options_without_meaningful_tables_are_refused_before_any_work(tmp_path, run_script, script, args, named):
    out = tmp_path / "out"
    res = run_script(script, "--out", out, *args)
    assert res.returncode == 2, (res.stdout, res.stderr)
    name = Path(script).stem
    assert res.stderr.startswith(f"{name}: error: ") and _one_line(res.stderr), res.stderr
    assert all(n in res.stderr for n in named), res.stderr
    assert not out.exists() and res.stdout == ""


def test_a_used_out_is_refused_and_kept(tmp_path, run_script):
    (tmp_path / "keep.md").write_text("mine")
    for script in ("scripts/reproduce_adaptation.py", "scripts/compare_ff.py", "scripts/compare_plants.py"):
        res = run_script(script, "--out", tmp_path)
        assert res.returncode == 2 and _one_line(res.stderr) and str(tmp_path) in res.stderr, (script, res.stderr)
    assert [p.name for p in tmp_path.iterdir()] == ["keep.md"]


# ---- item 2: a folder that cannot be written --------------------------------------------------------

def test_identify_into_a_path_under_a_file_is_one_line_and_exit_1(tmp_path, run_script):
    (tmp_path / "f").write_text("x")
    res = run_script("scripts/identify.py", "--path", "stage", "--out", tmp_path / "f" / "sub")
    assert res.returncode == 1 and _one_line(res.stderr), res.stderr
    assert str(tmp_path / "f" / "sub") in res.stderr and "Not a directory" in res.stderr


def test_identify_into_a_read_only_folder_is_one_line_and_exit_1(tmp_path, run_script, cleanup_read_only):
    ro = _read_only_folder(tmp_path)
    res = run_script("scripts/identify.py", "--path", "stage", "--out", ro)
    assert res.returncode == 1 and _one_line(res.stderr), res.stderr
    assert str(ro) in res.stderr and "permission denied" in res.stderr.lower()
    assert list(ro.iterdir()) == []


def test_identify_into_a_new_folder_in_a_read_only_one_is_one_line_and_exit_1(tmp_path, run_script,
                                                                             cleanup_read_only):
    ro = _read_only_folder(tmp_path)
    res = run_script("scripts/identify.py", "--path", "stage", "--out", ro / "sub")
    assert res.returncode == 1 and _one_line(res.stderr) and str(ro / "sub") in res.stderr, res.stderr


def _stage_fit() -> StageFit:
    return StageFit(m_eq=0.1, d_eq=1.0, k_eq=100.0, delay_samples=2, rel_residual=0.01, std=np.zeros(3))


def test_write_identified_where_it_cannot_write_raises_storage_error_and_leaves_nothing(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(StorageError, match=r"f/sub: cannot create the folder \(Not a directory\)"):
        write_identified(tmp_path / "f" / "sub", nominal_parameters(), Identified(_stage_fit(), None))
    out = tmp_path / "out"
    out.mkdir()
    (out / "identified.toml").mkdir()  # the file's name taken by a folder: its rename fails
    with pytest.raises(StorageError, match="identified.toml: cannot write"):
        write_identified(out, nominal_parameters(), Identified(_stage_fit(), None))
    assert sorted(p.name for p in out.iterdir()) == ["identified.toml"]  # no temporary file left
    par, p2 = write_identified(tmp_path / "good", nominal_parameters(), Identified(_stage_fit(), None))
    assert p2 is None and "[stage]" in par.read_text() and sorted(p.name for p in par.parent.iterdir()) == [
        "identified.toml"]


def test_an_interrupted_excitation_is_not_estimated_from(tmp_path, monkeypatch):
    """Ctrl-C in an identification experiment: the log is kept, marked interrupted, and nothing is fitted."""
    read, calls = SimulatedIO.read, []

    def stop_at_100(self):
        calls.append(1)
        if len(calls) == 100:
            raise KeyboardInterrupt
        return read(self)

    monkeypatch.setattr(SimulatedIO, "read", stop_at_100)
    with pytest.raises(KeyboardInterrupt):
        run_excitation(nominal_parameters(), tmp_path / "stage.h5", stage=np.full(900, 0.01))
    log = read_log(tmp_path / "stage.h5")
    assert log["t"].size == len(calls) - 1 < 900 and log["attrs"]["interrupted"] == True  # noqa: E712 - numpy bool
    assert log["attrs"]["complete"] == False  # noqa: E712


def test_frequency_analysis_into_a_path_under_a_file_is_one_line_and_exit_1(tmp_path, run_script):
    (tmp_path / "f").write_text("x")
    res = run_script("scripts/frequency_analysis.py", "--out", tmp_path / "f" / "sub")
    assert res.returncode == 1 and _one_line(res.stderr), res.stderr
    assert str(tmp_path / "f" / "sub") in res.stderr and "Not a directory" in res.stderr and res.stdout == ""


# ---- item 3: a signal stops the study ---------------------------------------------------------------

def _sigterm_in_run(monkeypatch, which: int, at_sample: int = 100) -> list[str]:
    """Make run number ``which`` (1-based) of avis_mb.app.scenarios.simulate deliver SIGTERM to this process."""
    real, runs = scenarios.simulate, []

    def simulate(config, out_dir, *args, **kwargs):
        runs.append(config.scenario)
        if len(runs) == which:
            kwargs["on_sample"] = lambda k, meas: os.kill(os.getpid(), signal.SIGTERM) if k == at_sample else None
        return real(config, out_dir, *args, **kwargs)

    monkeypatch.setattr(scenarios, "simulate", simulate)
    return runs


def test_compare_plants_stops_at_sigterm_and_leaves_the_run_out_of_its_tables(tmp_path, run_script, monkeypatch):
    runs = _sigterm_in_run(monkeypatch, which=2)
    handler = signal.getsignal(signal.SIGTERM)
    out = tmp_path / "plants"
    res = run_script("scripts/compare_plants.py", "--out", out, "--duration", "2.28", "--plants", "ideal",
                     "--scenarios", "passive,fb,fb+ff-linear")
    assert res.returncode == 143, (res.stdout, res.stderr)
    assert runs == ["passive", "fb"] and not (out / "ideal" / "fb+ff-linear").exists()  # no later run started
    assert json.loads((out / "ideal" / "fb" / "summary.json").read_text())["status"] == "interrupted"
    for name in ("harmonics.md", "fundamental.md", "summary.txt"):
        text = (out / name).read_text()
        assert "INTERRUPTED by SIGTERM during ideal/fb" in text and "(ideal/fb+ff-linear)" in text, name
    table = (out / "harmonics.md").read_text()
    assert "| ideal | passive |" in table and "| ideal | fb |" not in table
    assert [r.split(",")[1] for r in (out / "harmonics.csv").read_text().splitlines()[1:]] == ["passive"]
    assert signal.getsignal(signal.SIGTERM) is handler  # the study's handler is gone


def _sigterm_in_compare_ff_run(monkeypatch, which: int) -> list[int]:
    """Make compare_ff's run number ``which`` (1-based) deliver SIGTERM to this process as it starts."""
    import controllers.reference

    real, runs = controllers.reference.check_stage_reference, []

    def check(*args, **kwargs):  # called once per run, at its start
        runs.append(1)
        if len(runs) == which:
            os.kill(os.getpid(), signal.SIGTERM)
        return real(*args, **kwargs)

    monkeypatch.setattr(controllers.reference, "check_stage_reference", check)
    return runs


def test_compare_ff_stopped_in_its_first_case_writes_no_table(tmp_path, run_script, monkeypatch):
    runs = _sigterm_in_compare_ff_run(monkeypatch, which=2)  # the first case's extended form
    out = tmp_path / "cff"
    res = run_script("scripts/compare_ff.py", "--quick", "--duration", "0.1", "--settle", "0.02", "--out", out,
                     "--serial")
    assert res.returncode == 143, (res.stdout, res.stderr)
    assert len(runs) == 2 and list(out.iterdir()) == []  # no later run, no table from a part of a case
    assert "INTERRUPTED by SIGTERM during 'tilt 1e-06 rad' (extended)" in res.stderr and _one_line(
        res.stderr.splitlines(keepends=True)[-1])
    assert "No table written" in res.stderr


@pytest.mark.slow
def test_compare_ff_stops_at_sigterm_and_leaves_the_case_out_of_its_table(tmp_path, run_script, monkeypatch):
    runs = _sigterm_in_compare_ff_run(monkeypatch, which=5)  # the second case's extended form
    out = tmp_path / "cff"
    res = run_script("scripts/compare_ff.py", "--quick", "--duration", "0.1", "--settle", "0.02", "--out", out,
                     "--serial")
    assert res.returncode == 143, (res.stdout, res.stderr)
    assert len(runs) == 5  # no later run started
    table = (out / "table.md").read_text()
    assert "| tilt 1e-06 rad | nonlinear |" in table and "tilt 1e-03 rad |" not in table
    assert "INTERRUPTED by SIGTERM during 'tilt 1e-03 rad' (extended)" in table and "params x1.1" in table
    assert {r.split(",")[1] for r in (out / "results.csv").read_text().splitlines()[1:]} == {"1e-06"}


def test_reproduce_adaptation_stopped_in_its_first_run_writes_no_table(tmp_path, run_script, monkeypatch):
    runs = _sigterm_in_run(monkeypatch, which=1)
    out = tmp_path / "adapt"
    res = run_script("scripts/reproduce_adaptation.py", "--out", out, "--duration", "0.5", "--start", "0.32",
                     "--laws", "--quiet", "--serial")
    assert res.returncode == 143, (res.stdout, res.stderr)
    assert runs == ["adaptive"] and not (out / "ferls").exists()
    assert "INTERRUPTED by SIGTERM during the 'fekf' run" in res.stderr and "(ferls, felms)" in res.stderr
    assert not (out / "final_errors.md").exists() and not (out / "fig4_7_stage_parameters.png").exists()
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"



def test_identify_stopped_by_a_signal_says_so_and_writes_no_parameter_file(tmp_path, monkeypatch, capsys):
    """Ctrl-C (or SIGTERM) during the experiments: exit 130, identification.json says interrupted, no
    parameter file, one line on stderr."""
    import identification.experiment as experiment
    from avis_mb.app import cli

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(experiment, "identify_stage", stopped)
    assert cli.main(["identify", "--path", "stage", "--out", str(tmp_path / "id")]) == 130
    assert json.loads((tmp_path / "id" / "identification.json").read_text())["status"] == "interrupted"
    assert not list((tmp_path / "id").glob("*.toml"))
    assert "INTERRUPTED by SIGINT" in capsys.readouterr().err
