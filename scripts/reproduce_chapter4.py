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

The runs are the study ``scripts/studies/chapter4.toml`` with this call's options written into it,
run through ``avis_mb.app.study`` into ``OUT/study`` (``runs/<id>.json``, ``results.parquet``,
``provenance.json``) with each run's log in ``OUT/<scenario>``: in parallel on a Dask LocalCluster (the
default: the cores, or ``--workers N``; ``--scheduler ADDRESS`` for a running one) or in this process
one after the other (``--serial``);
the tables and figures are then written from those logs (``avis_mb.app.reports.chapter4_report``).

An ``--out`` that already holds files and an unknown scenario name are refused before any run
(exit status 2).  A run that fails is reported (its error on standard error) and left out of the
tables (exit status 1).  Ctrl-C or SIGTERM stops the study at the next sample: the interrupted run keeps
its rows and summary (marked interrupted), the tables and figures hold the runs that completed
and say which one was left out, and the exit status is 130 or 143.

    python scripts/reproduce_chapter4.py --out out/chapter4 [--duration 20] [--scenarios passive,fb,fb+ff-linear] [--serial | --workers 2]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from avis_mb.app import study as st
from avis_mb.app.reports import chapter4_report, stopped_note
from avis_mb.app.scenarios import SCENARIOS
from avis_mb.io.runlog import StorageError, read_log
from avis_mb.model.errors import AvisError

STUDY = Path(__file__).resolve().parent / "studies" / "chapter4.toml"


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
    parser.add_argument("--quiet", action="store_true", help="no progress bar (default: one over the runs)")
    st.add_run_options(parser)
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
    try:
        options = st.run_options(args, "reproduce_chapter4")
        study = st.override(STUDY, {"study": {"scenarios": names, "duration": args.duration, "seeds": [args.seed]},
                                    "fixed": {"config:floor_level": args.floor,
                                              "config:floor_prediction": not args.no_floor_prediction}},
                            "scripts/reproduce_chapter4.py")
        outcome = st.run_study(study, args.out / "study", handle_signals=True, progress=not args.quiet,
                               log_folder=lambda task: args.out / task.config.scenario, **options)
    except AvisError as exc:
        print(f"reproduce_chapter4: error: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, StorageError) else 2
    import pandas as pd

    table = pd.read_parquet(outcome.table)
    status = dict(zip(table.scenario, table.status))
    for r in table[table.status != "ok"].itertuples():
        print(f"reproduce_chapter4: error: {r.scenario}: {r.error}", file=sys.stderr)
    logs = {name: read_log(args.out / name / "run.h5") for name in names if status.get(name) == "ok"}
    note = ""
    if outcome.signal is not None:
        left = [n for n in names if n not in status]
        stopped = outcome.running.config.scenario if outcome.running is not None else left[0]
        note = stopped_note(outcome.signal, stopped, [n for n in left if n != stopped], str(args.out / stopped))
        if not logs:
            print(f"reproduce_chapter4: INTERRUPTED by {outcome.signal} in the first run ({stopped}); no table "
                  f"written (its rows are in {args.out / stopped})", file=sys.stderr)
            return outcome.status
    if not logs:
        print("reproduce_chapter4: error: no run finished; no table written", file=sys.stderr)
        return 1
    text, paths = chapter4_report(logs, args.out, args.settle, args.adapted_from, note)
    print(text)
    print("\nfigures: " + ", ".join(str(p) for p in paths))
    return outcome.status


if __name__ == "__main__":
    sys.exit(main())
