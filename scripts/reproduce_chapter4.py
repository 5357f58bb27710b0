"""Chapter 4 of the thesis on the default model: the scenarios, figures 4.4-4.6 and 4.8, table 4.1.

Runs passive, fb and the fb+ff scenarios with the same seed (same floor motion
and sensor noise), then writes into one folder: each run's ``run.h5`` and
``summary.json``, the PSD figures (4.4 all axes, 4.5 x zoom 5-500 Hz, 4.6
cumulative), the stage error over time (4.8), and table 4.1 (PSD of a_i,x at
the odd harmonics of 6.25 Hz) as ``table_4_1.md`` and ``table_4_1.csv``, with
the reductions against passive.

    python scripts/reproduce_chapter4.py --out out/chapter4 [--duration 20] [--scenarios passive,fb,fb+ff-linear]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from avis_mb.app.analysis import HARMONICS, harmonic_table, plot_chapter4
from avis_mb.io.runlog import read_log
from avis_mb.app.scenarios import SCENARIOS, SimulationConfig, simulate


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
    logs = {}
    for name in names:
        cfg = SimulationConfig(scenario=name, duration=args.duration, seed=args.seed, floor_level=args.floor,
                               floor_prediction=not args.no_floor_prediction)
        simulate(cfg, args.out / name, progress=not args.quiet)
        logs[name] = read_log(args.out / name / "run.h5")
    text, rows = harmonic_table(logs)
    if "passive" in logs:
        ref = next(r for r in rows if r[0] == "passive")
        text += "\n\nReduction against passive (passive PSD / run PSD):\n\n| run | " + " | ".join(
            str(k) for k in HARMONICS) + " |\n| --- |" + " --- |" * len(HARMONICS)
        for row in rows:
            text += f"\n| {row[0]} | " + " | ".join(f"{p / v:.3g}" for p, v in zip(ref[1:], row[1:])) + " |"
    (args.out / "table_4_1.md").write_text(text + "\n")
    with open(args.out / "table_4_1.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", *[f"harmonic_{k}" for k in HARMONICS]])
        w.writerows(rows)
    paths = plot_chapter4(logs, args.out)
    print(text)
    print("\nfigures: " + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    sys.exit(main())
