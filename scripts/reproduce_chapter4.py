"""Chapter 4 of the thesis on the default model: the scenarios, figures 4.4-4.8, table 4.1.

Runs passive, fb, the fb+ff scenarios and adaptive with the same seed (same floor motion and
sensor noise), then writes into one folder: each run's ``run.h5`` and ``summary.json``, the PSD
figures (4.4 all axes, 4.5 x zoom 5-500 Hz, 4.6 cumulative on a log axis), the stage feedforward's
parameters over time (4.7, adaptive run), the stage error over time with a zoom on the last
periods (4.8), the base adaptation's filtered error, and table 4.1 (PSD of a_i,x at the odd
harmonics of 6.25 Hz, the stage error's RMS and peak) as ``table_4_1.md`` and ``table_4_1.csv``,
with the reductions against passive.

Each run is measured over its own window, which the table names per row: a run without
adaptation from ``--settle`` (1 s, the start-up transient) to its end; the adaptive run after its
adaptation converged, not across its switch-on (at 1 s, from 10 % of nominal, when the stage error
is microns): over the last quarter of the run (15-20 s of the default 20 s), not before
switch-on + ``--settle``, or from ``--adapted-from`` (see ``avis_mb.app.analysis.measurement_window``).

An ``--out`` that already holds files and an unknown scenario name are refused before any run
(exit status 2).  Ctrl-C or SIGTERM stops the study at the next sample: the interrupted run keeps
its rows and summary (marked interrupted), the tables and figures hold the runs that completed
and say which one was left out, and the exit status is 130 or 143.

    python scripts/reproduce_chapter4.py --out out/chapter4 [--duration 20] [--scenarios passive,fb,fb+ff-linear]
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from avis_mb.app.analysis import (HARMONICS, harmonic_table, measurement_window, plot_chapter4, run_signals,
                                  stage_error_stats)
from avis_mb.app.cli import StopSignals
from avis_mb.app.scenarios import SCENARIOS, SimulationConfig, simulate
from avis_mb.io.runlog import log_fs_hz, read_log
from avis_mb.model.errors import AvisError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/chapter4"),
                        help="output folder, new or empty (default out/chapter4)")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds per scenario (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every run's floor and sensor noise (default 0)")
    parser.add_argument("--scenarios", default=",".join(SCENARIOS),
                        help="comma-separated scenario names (default: all scenarios)")
    parser.add_argument("--floor", default="VC-D", help="floor criterion, or none (default VC-D)")
    parser.add_argument("--no-floor-prediction", action="store_true",
                        help="the thesis's psi (3.17): floor feedforward on the estimated, not the predicted, "
                             "floor state "
                             "(default: the predicted)")
    parser.add_argument("--settle", type=float, default=1.0,
                        help="start-up transient left out of every run's figures and table row [s] (default 1; a run not "
                             "twice as long is measured whole)")
    parser.add_argument("--adapted-from", type=float, default=None, metavar="S",
                        help="measure the adaptive run from S seconds on (default: its last quarter, not before "
                             "switch-on + --settle)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar (default: one while a run simulates)")
    args = parser.parse_args(argv)
    names = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown or not names:
        print(f"reproduce_chapter4: error: --scenarios: unknown {', '.join(unknown) or '(none given)'}; choose "
              f"from {', '.join(SCENARIOS)}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.settle) and args.settle >= 0):
        print(f"reproduce_chapter4: error: --settle {args.settle:g} s must be a finite number >= 0 (a run not twice "
              "as long keeps its transient)", file=sys.stderr)
        return 2
    if args.adapted_from is not None and not (math.isfinite(args.adapted_from)
                                              and 0 <= args.adapted_from < args.duration and "adaptive" in names):
        print(f"reproduce_chapter4: error: --adapted-from {args.adapted_from:g} s: needs the adaptive scenario and "
              f"a time in [0, --duration {args.duration:g} s)", file=sys.stderr)
        return 2
    if args.out.exists() and (not args.out.is_dir() or any(args.out.iterdir())):
        print(f"reproduce_chapter4: error: --out {args.out} already holds files; name a new or empty folder",
              file=sys.stderr)
        return 2
    logs = {}
    stopped = None
    with StopSignals() as stop:
        for name in names:
            cfg = SimulationConfig(scenario=name, duration=args.duration, seed=args.seed, floor_level=args.floor,
                                   floor_prediction=not args.no_floor_prediction)
            try:
                summary = simulate(cfg, args.out / name, progress=not args.quiet)
            except AvisError as exc:
                print(f"reproduce_chapter4: error: {name}: {exc}", file=sys.stderr)
                return 2
            if summary["interrupted"]:  # the study stops here; the truncated run stays out of the tables
                stopped = name
                break
            logs[name] = read_log(args.out / name / "run.h5")
    if not logs:
        print(f"reproduce_chapter4: INTERRUPTED by {stop.name or 'SIGINT'} in the first run ({stopped}); no table "
              f"written (its rows are in {args.out / stopped})", file=sys.stderr)
        return stop.status
    windows = {name: measurement_window(log, args.settle, args.adapted_from) for name, log in logs.items()}
    text, rows = harmonic_table(logs, windows=windows)
    if "passive" in logs:
        ref = next(r for r in rows if r[0] == "passive")
        text += ("\n\nReduction against passive (passive PSD / run PSD at each harmonic, each over its window) [1]:"
                 "\n\n| run | " + " | ".join(f"h{k}" for k in HARMONICS) + " |\n| --- |" + " --- |" * len(HARMONICS))
        for row in rows:
            text += f"\n| {row[0]} | " + " | ".join(f"{p / v:.3g}" for p, v in zip(ref[1:], row[1:])) + " |"
    errors = {}
    for name, log in logs.items():
        e = run_signals(log)["stage_error"]
        errors[name] = stage_error_stats(e, windows[name][0]) if e is not None else (float("nan"), float("nan"))
    text += ("\n\nStage error r - dx_m over each run's window (the true displacement of the plant):\n\n"
             "| run | window | RMS [nm] | largest [nm] |\n| --- | --- | --- | --- |")
    for name, (rms, peak) in errors.items():
        text += f"\n| {name} | {windows[name][1]} | {rms * 1e9:.3g} | {peak * 1e9:.3g} |"
    if stopped is not None:
        text += (f"\n\nINTERRUPTED by {stop.name or 'SIGINT'} during '{stopped}': that run (its rows are in "
                 f"{args.out / stopped}, marked interrupted) and the ones after it "
                 f"({', '.join(names[names.index(stopped) + 1:]) or 'none'}) are not in this table.")
    (args.out / "table_4_1.md").write_text(text + "\n")
    fs = {name: log_fs_hz(log) for name, log in logs.items()}
    with open(args.out / "table_4_1.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", "window_from [s]", "window_to [s]",
                    *[f"psd_a_i_x_h{k} [(m/s^2)^2/Hz]" for k in HARMONICS],
                    "stage_error_rms [nm]", "stage_error_max [nm]"])
        for row in rows:
            log, start = logs[row[0]], windows[row[0]][0]
            rms, peak = errors[row[0]]
            w.writerow([row[0], f"{start / fs[row[0]]:g}", f"{len(log['t']) / fs[row[0]]:g}", *row[1:],
                        rms * 1e9, peak * 1e9])
    paths = plot_chapter4(logs, args.out, args.settle, windows)
    print(text)
    print("\nfigures: " + ", ".join(str(p) for p in paths))
    return stop.status if stopped is not None else 0


if __name__ == "__main__":
    sys.exit(main())
