"""Size and cost of the run log per simulated second for each compact-log setting.

A short simulated run (``adaptive`` by default, so that every channel carries data: the adapted
stage parameters and the base adaptation's filtered error too) gives realistic rows at 9 kHz; they
are then written again through :class:`avis_mb.io.runlog.RunLog` with each setting, the way the
loop runner writes them (fill ``row()``, ``commit()`` per loop sample, ``close()``), and read back
with :func:`avis_mb.io.runlog.read_log`.  Per setting: the file's size per simulated second [MB/s]
and for a 300 s run [MB], the time RunLog adds per simulated second [ms/s] (the loop that only
copies the rows into the buffer is timed alone and subtracted), and the time to read the whole
file back per simulated second [ms/s].  Each time is the best of ``--repeat`` passes over the
run's rows (the machine is shared).  The sizes come from one pass over the rows repeated to
``--size-seconds`` (time continued): HDF5 allocates whole chunks (4096 rows), so a file of a few
seconds would count its last, part-filled chunks; each chunk is compressed on its own, so the
repetition does not help the compression.  lzf is informational: it is a filter of h5py only
(other HDF5 readers do not decode it), so RunLog refuses it; its row uses RunLog with that
filter swapped in.

    python scripts/bench_log.py [--duration 2] [--scenario adaptive] [--repeat 3] [--size-seconds 30]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any, Callable
from unittest import mock

import numpy as np

from avis_mb.app.scenarios import SimulationConfig, simulate
from avis_mb.io import runlog
from avis_mb.io.runlog import CHANNELS, COLUMNS, ROW_WIDTH, RunLog, log_fs_hz, read_log

REDUCED = ("t", "a_i_meas", "u_base", "stage_error")
"""A reduced channel set: what the controller saw and did, and the stage's error."""

SETTINGS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("none", {}),
    ("gzip-1", {"compression": "gzip-1"}),
    ("gzip-4", {"compression": "gzip-4"}),
    ("gzip-9", {"compression": "gzip-9"}),
    ("lzf (h5py-only filter, informational)", {"compression": "lzf"}),
    ("every=9", {"every": 9}),
    ("every=9 + gzip-1", {"every": 9, "compression": "gzip-1"}),
    (f"channels {', '.join(REDUCED)}", {"channels": REDUCED}),
    (f"channels {', '.join(REDUCED)} + gzip-1", {"channels": REDUCED, "compression": "gzip-1"}),
)
"""(label, RunLog keyword arguments) of each row of the table."""


def recorded_rows(scenario: str, duration_s: float, folder: Path) -> tuple[np.ndarray, float]:
    """The rows of a simulated run, in the layout of :meth:`RunLog.row`.

    Parameters
    ----------
    scenario : str
        Scenario of :data:`avis_mb.app.scenarios.SCENARIOS`.
    duration_s : float
        Simulated time [s].
    folder : Path
        Where the run's files go.

    Returns
    -------
    rows : ndarray, shape (N, ROW_WIDTH)
        One row per sample, each channel in its unit (SI).
    fs_hz : float
        The run's sample rate [Hz].
    """
    simulate(SimulationConfig(scenario=scenario, duration=duration_s, adapt_start_s=min(1.0, duration_s / 2)),
             folder, progress=False)
    log = read_log(folder / "run.h5")
    n = log["t"].shape[0]
    rows = np.full((n, ROW_WIDTH), np.nan)
    for name in CHANNELS:
        rows[:, COLUMNS[name]] = log[name].reshape(n, -1)
    return rows, log_fs_hz(log)


_ORIGINAL_COMPRESSION = runlog._compression


def _lzf(compression: str | None, what: str) -> tuple[str, dict[str, Any]]:
    """RunLog's filter choice with lzf allowed (it is refused in RunLog: other HDF5 readers lack it)."""
    if compression == "lzf":
        return "lzf", {"compression": "lzf", "shuffle": True}
    return _ORIGINAL_COMPRESSION(compression, what)


def write_seconds(rows: np.ndarray, path: Path, fs_hz: float, options: dict[str, Any]) -> float:
    """Write the rows through RunLog as the loop runner does.

    Returns
    -------
    float
        Wall time of the pass, creation to close [s].
    """
    t0 = time.perf_counter()
    with mock.patch.object(runlog, "_compression", _lzf):
        log = RunLog(path, {"fs_hz": fs_hz, "scenario": "bench"}, **options)
    for values in rows:
        log.row()[:] = values
        log.commit()
    log.close(samples_run=len(rows))
    return time.perf_counter() - t0


def feed_seconds(rows: np.ndarray) -> float:
    """Wall time of the same pass without a log: only the copy of each row into a buffer row [s]."""
    buf = np.full((9000, ROW_WIDTH), np.nan)
    t0 = time.perf_counter()
    for k, values in enumerate(rows):
        buf[k % 9000][:] = values
    return time.perf_counter() - t0


def best(repeat: int, timed: Callable[[], float]) -> float:
    """The least of ``repeat`` timings [s]."""
    return min(timed() for _ in range(repeat))


def read_seconds(path: Path) -> float:
    """Wall time of :func:`read_log` of the whole file [s]."""
    t0 = time.perf_counter()
    read_log(path)
    return time.perf_counter() - t0


def repeated(rows: np.ndarray, fs_hz: float, seconds: float) -> np.ndarray:
    """The rows repeated to ``seconds`` of samples, with the time column continued [s]."""
    n = int(round(seconds * fs_hz))
    long = np.tile(rows, (-(-n // len(rows)), 1))[:n]
    long[:, COLUMNS["t"]] = np.arange(n)[:, None] / fs_hz
    return long


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds of the recorded run (default 2)")
    parser.add_argument("--scenario", default="adaptive",
                        help="scenario of the recorded run (default adaptive: every channel carries data)")
    parser.add_argument("--repeat", type=int, default=3,
                        help="passes per setting; the quickest is reported (default 3)")
    parser.add_argument("--size-seconds", type=float, default=30.0,
                        help="length of the log the sizes are taken from [s] (default 30)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        rows, fs = recorded_rows(args.scenario, args.duration, folder / "run")
        seconds = len(rows) / fs
        long = repeated(rows, fs, args.size_seconds)
        feed = best(args.repeat, lambda: feed_seconds(rows))
        print(f"{len(rows)} rows of a {seconds:g} s '{args.scenario}' run at {fs:g} Hz, all {len(CHANNELS)} channels "
              f"({ROW_WIDTH * 8} B per row, {ROW_WIDTH * 8 * fs / 1e6:.2f} MB per s raw); times: best of "
              f"{args.repeat} passes over them; sizes: those rows repeated to {args.size_seconds:g} s\n")
        print("| setting | size [MB per simulated s] | 300 s run [MB] | write [ms per simulated s] "
              "| read back [ms per simulated s] |")
        print("| --- | --- | --- | --- | --- |")
        for i, (label, options) in enumerate(SETTINGS):
            path = folder / f"{i}.h5"
            write_seconds(long, path, fs, options)
            mb = path.stat().st_size / 1e6 / args.size_seconds
            write = best(args.repeat, lambda: write_seconds(rows, path, fs, options)) - feed
            read = best(args.repeat, lambda: read_seconds(path))
            print(f"| {label} | {mb:.3f} | {300 * mb:.0f} | {1e3 * write / seconds:.1f} | {1e3 * read / seconds:.1f} |")
        print(f"\nwrite: RunLog's row(), commit() and close() net of copying the rows alone "
              f"({1e3 * feed / seconds:.1f} ms per simulated s here); read back: read_log of every channel in the file")


if __name__ == "__main__":
    main()
