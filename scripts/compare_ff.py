"""Linear vs extended vs nonlinear base feedforward on the nonlinear plant.

The study a researcher runs to decide which feedforward this machine needs.
The plant is the nonlinear Pinocchio model with the base VCM dynamics, noise
free, base feedback off; the stage tracks the thesis's jerk-square-wave
reference with inversion feedforward (3.21) and PID+ (3.22).  Each base
feedforward form (thesis linear (3.17), extended, nonlinear) cancels the stage's
reaction on the base; what is left is the residual base acceleration, reported
per axis as RMS and at the odd harmonics of the reference, while sweeping what
moves the base away from zero:

- a static base tilt (a constant wrench on the base, like a centre of mass off
  the suspension centre), from 1 urad to 1 mrad about x and y;
- the stage stroke, two decades up to the joint limit;
- parameter errors of the controller's model, -10 % and +10 % on every mass,
  inertia, spring, damper and VCM constant;
- the I/O delay (samples of the commands, ADC + DAC).

The extended and nonlinear forms get the true base state (the best case for an
estimator: a static tilt is invisible to weak-integrated accelerometers).

    python scripts/compare_ff.py --out out/compare_ff [--quick] [--serial | --workers 2]

runs the study ``scripts/studies/compare_ff.toml`` (its cases, or a few with ``--quick``, with this
call's ``--duration`` and ``--settle``) through ``avis_mb.app.study`` into ``OUT/study`` (one run per
case with all three forms: ``runs/<id>.json``, ``results.parquet``, ``provenance.json``), in parallel on
a Dask LocalCluster (the default: the cores, or ``--workers N``; ``--scheduler ADDRESS`` for a running
one) or in this process one after the other (``--serial``), then writes from its table
``table.md``, ``results.csv`` and ``compare_ff.png`` (``avis_mb.app.ff_compare``) and prints the table
and a one-line summary.

A ``--duration`` or ``--settle`` that is not finite, a ``--settle`` outside [0, duration) and an
``--out`` that holds files are refused before any run (one line, exit status 2).  Ctrl-C or
SIGTERM stops the study in the run it is in: no later run starts, the interrupted case (all its
forms: each is compared with the nonlinear form of the same case) is left out of the table, the
CSV and the figure, the table says so, and the exit status is 130 or 143 (stopped in the first case,
nothing is written and ``OUT`` is left empty).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from avis_mb.app import study as st
from avis_mb.app.ff_compare import build_cases, results_from_table, study_cases, summary, write_outputs
from avis_mb.app.scenarios import prepare_run_folder
from avis_mb.io.runlog import StorageError
from avis_mb.model.errors import AvisError

STUDY = Path(__file__).resolve().parent / "studies" / "compare_ff.toml"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/compare_ff"),
                        help="output folder, new or empty (default out/compare_ff)")
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run (default 2)")
    parser.add_argument("--settle", type=float, default=1.04, help="seconds discarded before measuring (default 1.04)")
    parser.add_argument("--quick", action="store_true", help="a few cases only, for tests (default: all cases)")
    st.add_run_options(parser)
    args = parser.parse_args(argv)
    if not (math.isfinite(args.duration) and args.duration > 0):
        print(f"compare_ff: error: --duration must be a finite number > 0 s, got {args.duration:g}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.settle) and 0 <= args.settle < args.duration):
        print(f"compare_ff: error: --settle {args.settle:g} s must lie in [0, --duration {args.duration:g} s): the "
              "residual is measured after it", file=sys.stderr)
        return 2
    try:
        options = st.run_options(args, "compare_ff")
        changes = {"study": {"duration": args.duration, "settle": args.settle}}
        if args.quick:
            changes["cases"] = study_cases(build_cases(True))
        study = st.override(STUDY, changes, "scripts/compare_ff.py" + (" --quick" if args.quick else ""))
        prepare_run_folder(args.out)
        t0 = time.perf_counter()
        outcome = st.run_study(study, args.out / "study", handle_signals=True, progress=False, **options)
    except AvisError as exc:
        print(f"compare_ff: error: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, StorageError) else 2
    import pandas as pd

    table = pd.read_parquet(outcome.table)
    results = results_from_table(table)
    for r in results:
        print(f"  {r.case.label:<20} {r.form:<10} RMS a_x {r.rms[0]:.3e} m/s^2", file=sys.stderr)
    note = ""
    if outcome.signal is not None:
        done = set(table.run_id[table.status == "ok"])
        tasks = st.expand(study)
        left = [t for t in tasks if t.run_id not in done]
        stopped = outcome.running or left[0]
        later = [t for t in left if t is not stopped]
        form = f" ({outcome.detail})" if outcome.detail else ""
        note = (f"INTERRUPTED by {outcome.signal} during '{stopped.values.get('label', stopped.run_id)}'{form}: that "
                f"case (with its completed forms) and the {len(later)} after it "
                f"({', '.join(t.values.get('label', t.run_id) for t in later) or 'none'}) are not in this table.")
        if not results:
            st.remove_if_empty(args.out / "study")
            print(f"compare_ff: {note} No table written.", file=sys.stderr)
            return outcome.status
    failed = table[table.status != "ok"]
    for r in failed.itertuples():
        print(f"compare_ff: case '{r.label}' failed: {r.error}", file=sys.stderr)
    text = write_outputs(results, args.out, note)
    print(text)
    print()
    print(summary(results))
    print(f"\n{len(results)} runs of {args.duration} s in {time.perf_counter() - t0:.0f} s; "
          f"outputs in {args.out}/ (table.md, results.csv, compare_ff.png; the study's table in {args.out}/study)")
    return outcome.status


if __name__ == "__main__":
    sys.exit(main())
