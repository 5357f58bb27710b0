"""Runs that never lose data or lie (issue 16, parts 1-3): output folders, signals, a full disk.

A run never replaces or mixes with an earlier one; SIGINT and SIGTERM stop it at the next sample
with every row and a summary kept and an exit status a batch system understands; a full disk ends
in one line naming the file, exit status 1, and the rows written before stay readable.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from avis_mb.app import cli
from avis_mb.app.scenarios import SimulationConfig, simulate
from avis_mb.io.runlog import RunLog, StorageError, read_log
from avis_mb.model.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
CFG = SimulationConfig(scenario="fb+ff-linear", duration=0.2)


def _avis(*args: str, cwd: Path | None = None) -> SimpleNamespace:
    """``avis ARGS`` in this process (no interpreter start): its exit status and what it printed."""
    out, err = io.StringIO(), io.StringIO()
    here = Path.cwd()
    try:
        os.chdir(cwd or ROOT)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = cli.main(list(args))
    except SystemExit as exc:  # argparse's own errors
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(here)
    return SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_a_rerun_into_a_used_folder_is_refused_and_the_first_run_kept(tmp_path):
    simulate(CFG, tmp_path / "run", progress=False)
    before = _digest(tmp_path / "run")
    with pytest.raises(ConfigError, match="already holds run.h5, summary.json.*--overwrite"):
        simulate(CFG, tmp_path / "run", progress=False)
    res = _avis("simulate", "--duration", "0.2", "--quiet", "--out", str(tmp_path / "run"))
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and str(tmp_path / "run") in res.stderr, res.stderr
    assert _digest(tmp_path / "run") == before


def test_overwrite_replaces_a_runs_own_files_and_nothing_else(tmp_path):
    out = tmp_path / "run"
    simulate(CFG, out, progress=False)
    old = json.loads((out / "summary.json").read_text())
    s = simulate(SimulationConfig(scenario="fb+ff-linear", duration=0.3), out, progress=False, overwrite=True)
    assert s["samples"] == 2700 != old["samples"] and read_log(out / "run.h5")["t"].size == 2700
    assert sorted(p.name for p in out.iterdir()) == ["run.h5", "summary.json"]
    (out / "notes.txt").write_text("mine")
    with pytest.raises(ConfigError, match="notes.txt.*removes only an earlier run's own files"):
        simulate(CFG, out, progress=False, overwrite=True)
    assert (out / "notes.txt").read_text() == "mine" and (out / "run.h5").exists()


def test_without_out_each_run_gets_its_own_folder(tmp_path):
    for _ in range(2):
        res = _avis("simulate", "--duration", "0.05", "--quiet", cwd=tmp_path)
        assert res.returncode == 0, res.stderr
    runs = sorted((tmp_path / "out").iterdir())
    assert len(runs) == 2 and all((r / "run.h5").is_file() and (r / "summary.json").is_file() for r in runs)
    assert all(r.name.startswith("run-") and r.name.split("-")[3:5] == ["fb+ff", "linear"] for r in runs), runs


def test_an_out_that_is_a_file_is_one_line(tmp_path):
    (tmp_path / "f").write_text("x")
    res = _avis("simulate", "--duration", "0.05", "--quiet", "--out", str(tmp_path / "f"))
    assert res.returncode == 2 and "is a file, not a folder" in res.stderr and "Traceback" not in res.stderr


def _n_rows(path: Path) -> int:
    try:
        with h5py.File(path, "r", locking=False) as f:
            return int(f.attrs["n_samples"])
    except (OSError, KeyError):
        return 0


@pytest.mark.slow  # a subprocess; a signal inside a compiled block stays quick (tests/test_block_loop.py)
@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_stops_the_run_keeps_every_row_and_writes_the_summary(tmp_path, sig, status):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "avis_mb.app.cli", "simulate", "--duration", "60", "--quiet",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        deadline = time.monotonic() + 120
        while _n_rows(out / "run.h5") < 9000 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)  # at least one second of rows on disk (the kernels compile first)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == status, (stdout, stderr)
    assert f"INTERRUPTED by {sig.name}" in stdout and "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    log = read_log(out / "run.h5")
    assert summary["status"] == "interrupted" and summary["interrupted"] is True
    assert log["attrs"]["complete"] == False and log["attrs"]["interrupted"] == True  # noqa: E712 - numpy bools
    assert 9000 <= summary["samples"] == log["t"].size < 60 * 9000  # every sample run is in the log
    assert np.all(np.diff(log["t"]) > 0) and np.isfinite(log["u_base"]).all()


def test_a_full_disk_stops_the_log_cleanly_with_the_rows_before_readable(tmp_path, monkeypatch):
    """RunLog on a disk that fills up: the free space is checked before each chunk, so HDF5 never writes half."""
    path = tmp_path / "run.h5"
    log = RunLog(path, {"fs_hz": 1000.0}, chunk=100)
    free = {"bytes": 10 << 20}
    monkeypatch.setattr(shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(1 << 30, 0, free["bytes"]))
    for k in range(250):
        if k == 150:
            free["bytes"] = 1 << 19  # 0.5 MB left
        row = log.row()
        row[:] = 0.0
        row[0] = k / 1000.0
        try:
            log.commit()
        except StorageError as exc:
            assert str(path) in str(exc) and "no space left" in str(exc) and "100 rows" in str(exc)
            break
    else:
        pytest.fail("the full disk was not reported")
    log.close()  # nothing more to write; no error, no second report
    back = read_log(path)
    assert back["t"].size == 100 and back["attrs"]["complete"] == False  # noqa: E712
    assert "storage" in back["attrs"]["error"]


def test_avis_simulate_on_a_full_tmpfs_is_one_line_and_exit_1(tmp_path):
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=10m", "tmpfs", str(mnt)], capture_output=True).returncode:
        pytest.skip("mounting a 10 MB tmpfs needs root (CAP_SYS_ADMIN); the RunLog test above covers the check")
    try:
        res = _avis("simulate", "--duration", "2", "--quiet", "--out", str(mnt / "run"))  # 7.9 MB: fits up front
        assert res.returncode == 1, (res.stdout, res.stderr)
        assert res.stderr.count("\n") == 1 and "no space left" in res.stderr and "Traceback" not in res.stderr
        assert str(mnt / "run" / "run.h5") in res.stderr
        log = read_log(mnt / "run" / "run.h5")
        assert log["t"].size == 9000 and log["attrs"]["complete"] == False  # noqa: E712 - one second fitted
        summary = json.loads((mnt / "run" / "summary.json").read_text())
        assert summary["status"] == "failed" and "no space left" in summary["error"]
    finally:
        subprocess.run(["umount", str(mnt)], capture_output=True)


@pytest.mark.slow
def test_reproduce_chapter4_stops_at_a_signal_and_leaves_the_truncated_run_out_of_its_table(tmp_path):
    out = tmp_path / "ch4"
    script = ROOT / "scripts" / "reproduce_chapter4.py"
    proc = subprocess.Popen([sys.executable, str(script), "--out", str(out), "--duration", "30", "--scenarios",
                             "passive,fb,fb+ff-linear", "--quiet", "--serial"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT, env={**os.environ, "MPLBACKEND": "Agg"})
    try:
        deadline = time.monotonic() + 180
        while _n_rows(out / "fb" / "run.h5") < 9000 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 143, (stdout, stderr)
    table = (out / "table_4_1.md").read_text()
    assert "| passive |" in table and "| fb |" not in table and "| fb+ff-linear |" not in table
    assert "INTERRUPTED by SIGTERM during 'fb'" in table and "fb+ff-linear" in table.split("INTERRUPTED")[1]
    assert json.loads((out / "fb" / "summary.json").read_text())["interrupted"] is True
    assert not (out / "fb+ff-linear").exists()


@pytest.mark.slow
@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_reproduce_chapter4_on_its_default_cluster_stops_at_a_signal_with_the_finished_runs_tabled(tmp_path, sig,
                                                                                                    status):
    """The default path (a Dask LocalCluster): Ctrl-C to the whole process group (SIGINT) or SIGTERM to the
    script alone once a run has its row: the exit status says which, the table holds the finished runs and
    says that the study was interrupted, results.parquet has their rows."""
    out = tmp_path / "ch4"
    script = ROOT / "scripts" / "reproduce_chapter4.py"
    proc = subprocess.Popen([sys.executable, str(script), "--out", str(out), "--duration", "6", "--scenarios",
                             "passive,fb,fb+ff-linear,fb+ff-extended,fb+ff-nonlinear,adaptive", "--workers", "2",
                             "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
                            env={**os.environ, "MPLBACKEND": "Agg"}, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not list((out / "study" / "runs").glob("*.json")) and time.monotonic() < deadline \
                and proc.poll() is None:
            time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
        if sig == signal.SIGINT:
            os.killpg(proc.pid, sig)  # as a terminal's Ctrl-C: every process of the group
        else:
            proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == status, (stdout, stderr)
    import pandas as pd

    table = pd.read_parquet(out / "study" / "results.parquet")
    assert 1 <= len(table) < 6 and set(table.status) == {"ok"}
    text = (out / "table_4_1.md").read_text()
    assert f"INTERRUPTED by {signal.Signals(sig).name}" in text
    assert all(f"| {name} |" in text for name in table.scenario)
    assert "Traceback" not in stderr, stderr


def test_reproduce_chapter4_refuses_an_unknown_scenario_and_a_used_folder(tmp_path, run_script):
    res = run_script("scripts/reproduce_chapter4.py", "--out", tmp_path / "a", "--scenarios", "passive,foo")
    assert res.returncode == 2 and "unknown foo" in res.stderr and not (tmp_path / "a").exists()
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "x").write_text("kept")
    res = run_script("scripts/reproduce_chapter4.py", "--out", tmp_path / "b", "--duration", "0.1")
    assert res.returncode == 2 and "already holds files" in res.stderr and (tmp_path / "b" / "x").read_text() == "kept"


def _port_free(port: int) -> bool:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


@pytest.mark.slow  # the viewer's own tests start and stop its server; avis simulate's SIGTERM test stays quick
def test_sigterm_on_avis_view_stops_its_server_child_and_frees_the_port(tmp_path):
    from avis_mb.viewer.server import free_port

    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "avis_mb.app.cli", "view", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        line = proc.stdout.readline()
        assert f":{port}" in line and "open http" in line, (line, proc.stderr.read() if proc.poll() is not None else "")
        assert not _port_free(port)
        proc.send_signal(signal.SIGTERM)
        stdout, _ = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 143 and "viewer stopped by SIGTERM" in stdout
    deadline = time.monotonic() + 10
    while not _port_free(port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _port_free(port)  # the next avis view can have it


def test_avis_view_refuses_log_with_live_and_a_used_live_folder(tmp_path):
    res = _avis("view", "--log", str(tmp_path / "x.h5"), "--live", "fb")
    assert res.returncode == 2 and "give one of them" in res.stderr
    (tmp_path / "live").mkdir()
    (tmp_path / "live" / "run.h5").write_text("an earlier run")
    res = _avis("view", "--live", "fb", "--duration", "0.1", "--out", str(tmp_path / "live"), "--exit-after", "0")
    assert res.returncode == 2 and "already holds run.h5" in res.stderr and "open http" not in res.stdout
    assert (tmp_path / "live" / "run.h5").read_text() == "an earlier run"


@pytest.mark.slow
def test_the_io_benchmark_reports_a_watchdog_trip_as_its_result():
    """bench_hardware_io.py when its plant server stalls (SIGSTOP): the trip and the rate until then are printed,
    exit status 1, no WatchdogTrip traceback."""
    proc = subprocess.Popen([sys.executable, str(ROOT / "scripts" / "bench_hardware_io.py"), "--seconds", "20",
                             "--no-spin"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        child = ""
        deadline = time.monotonic() + 60
        while not child and time.monotonic() < deadline:
            child = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
            time.sleep(0.2)
        assert child, "no plant server started"
        line = proc.stderr.readline()
        while line and not line.startswith("running "):  # warnings may come first; then the paced loop starts
            line = proc.stderr.readline()
        assert line.startswith("running "), "the benchmark ended before its loop"
        time.sleep(1.0)
        os.kill(int(child[0]), signal.SIGSTOP)
        time.sleep(1.0)  # well past the watchdog's deadline
        os.kill(int(child[0]), signal.SIGCONT)  # so that the benchmark can stop it
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 1, (stdout, stderr[-2000:])
    assert "THE WATCHDOG TRIPPED" in stdout and "| achieved rate until then |" in stdout
    assert "Traceback" not in stderr


def test_memory_of_a_run_does_not_grow_with_its_length(tmp_path):
    """Python's and numpy's allocations (tracemalloc) peak at the same size for a 0.3 s and a 0.6 s run:
    the floor is generated block by block and the summary reads the log in blocks (a floor record of the
    whole run in memory would add 0.4 MB and more here; scripts/bench_memory.py
    measures the process's peak RSS at 10 s against 300 s)."""
    import tracemalloc

    simulate(SimulationConfig(duration=0.05), tmp_path / "warm", progress=False)  # kernels and caches loaded
    peaks = []
    for duration in (0.3, 0.6):
        tracemalloc.start()
        try:
            simulate(SimulationConfig(duration=duration), tmp_path / f"run{duration}", progress=False)
            peaks.append(tracemalloc.get_traced_memory()[1])
        finally:
            tracemalloc.stop()
    assert peaks[1] - peaks[0] < 0.3e6, peaks


def test_the_summary_reads_a_long_log_in_constant_memory(tmp_path):
    """summarize of a 20 s and a 60 s log (three channels at 9 kHz): tracemalloc's peaks within 0.5 MB (8.5 MB
    each), where reading the logs whole would hold 23 MB more for the longer one; the figures are those of
    the arrays."""
    import tracemalloc

    import h5py

    from avis_mb.app.scenarios import summarize

    rng = np.random.default_rng(0)
    peaks = []
    for seconds in (1, 20, 60):  # the first: imports and caches
        n = int(9000 * seconds)
        a, err = rng.normal(scale=1e-5, size=(n, 6)), rng.normal(scale=1e-9, size=n)
        path = tmp_path / f"{len(peaks)}.h5"
        RunLog(path, {"fs_hz": 9000.0}, channels=["a_i_true", "stage_error"]).close()
        with h5py.File(path, "a") as f:  # the rows as RunLog appends them, written at once
            for name, values in (("t", np.arange(n) / 9000.0), ("a_i_true", a), ("stage_error", err)):
                f[name].resize(n, axis=0)
                f[name][...] = values
            f.attrs["n_samples"] = n
        if seconds == 1:
            s = summarize(path)
            peaks.append(0)
        else:
            tracemalloc.start()
            try:
                s = summarize(path)
                peaks.append(tracemalloc.get_traced_memory()[1])
            finally:
                tracemalloc.stop()
        k = int(round(s["settle_s"] * 9000))
        np.testing.assert_allclose(list(s["rms_a_i"].values()), np.sqrt(np.mean(a[k:] ** 2, axis=0)), rtol=1e-12)
        assert s["stage_error_max_m"] == np.max(np.abs(err[k:]))
    assert peaks[2] - peaks[1] < 0.5e6, peaks
