"""Chapter 4 of the thesis on the default model: the scenarios, figures 4.4-4.6 and 4.8, table 4.1.

Runs passive, fb and the fb+ff scenarios with the same seed (same floor motion
and sensor noise), then writes into one folder: each run's ``run.h5`` and
``summary.json``, the PSD figures (4.4 all axes, 4.5 x zoom 5-500 Hz, 4.6
cumulative), the stage error over time (4.8), and table 4.1 (PSD of a_i,x at
the odd harmonics of 6.25 Hz) as ``table_4_1.md`` and ``table_4_1.csv``, with
the reductions against passive.

An ``--out`` that already holds files and an unknown scenario name are refused before any run
(exit status 2).  Ctrl-C or SIGTERM stops the study at the next sample: the interrupted run keeps
its rows and summary (marked interrupted), the tables and figures hold the runs that completed
and say which one was left out, and the exit status is 130 or 143.

    python scripts/reproduce_chapter4.py --out out/chapter4 [--duration 20] [--scenarios passive,fb,fb+ff-linear]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from avis_mb.app.analysis import HARMONICS, harmonic_table, plot_chapter4
from avis_mb.app.cli import StopSignals
from avis_mb.app.scenarios import SCENARIOS, SimulationConfig, simulate
from avis_mb.io.runlog import read_log
from avis_mb.model.errors import AvisError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/chapter4"))
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds per scenario")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated scenario names")
    parser.add_argument("--floor", default="VC-D", help="floor criterion, or none")
    parser.add_argument("--no-floor-prediction", action="store_true",
                        help="the thesis's psi (3.17): floor feedforward on the estimated, not the predicted, floor state")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    names = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    unknown = [n for n in names if n not in SCENARIOS]
    if unknown or not names:
        print(f"reproduce_chapter4: error: --scenarios: unknown {', '.join(unknown) or '(none given)'}; choose "
              f"from {', '.join(SCENARIOS)}", file=sys.stderr)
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
    text, rows = harmonic_table(logs)
    if "passive" in logs:
        ref = next(r for r in rows if r[0] == "passive")
        text += "\n\nReduction against passive (passive PSD / run PSD):\n\n| run | " + " | ".join(
            str(k) for k in HARMONICS) + " |\n| --- |" + " --- |" * len(HARMONICS)
        for row in rows:
            text += f"\n| {row[0]} | " + " | ".join(f"{p / v:.3g}" for p, v in zip(ref[1:], row[1:])) + " |"
    if stopped is not None:
        text += (f"\n\nINTERRUPTED by {stop.name or 'SIGINT'} during '{stopped}': that run (its rows are in "
                 f"{args.out / stopped}, marked interrupted) and the ones after it "
                 f"({', '.join(names[names.index(stopped) + 1:]) or 'none'}) are not in this table.")
    (args.out / "table_4_1.md").write_text(text + "\n")
    with open(args.out / "table_4_1.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", *[f"harmonic_{k}" for k in HARMONICS]])
        w.writerows(rows)
    paths = plot_chapter4(logs, args.out)
    print(text)
    print("\nfigures: " + ", ".join(str(p) for p in paths))
    return stop.status if stopped is not None else 0


if __name__ == "__main__":
    sys.exit(main())
