"""Feedforward adaptation (thesis 4.3): figures 4.7-4.10 and the final parameter errors.

Runs the ``adaptive`` scenario (stage and base feedforward from 10 % of
nominal, adapted from ``--start`` on) and writes into ``--out``:
``fig4_7_stage_parameters.png`` (parameters normalised to the plant's true
values over time), ``fig4_8_stage_error_adaptation.png`` (stage error over time
with the adaptation start marked, its peak per reference period on a log axis and a zoom on the
last three periods), ``fig4_9_filtered_error_psd.png`` and
``fig4_10_unfiltered_error_psd.png`` (PSD of the base's filtered error and of
the measured base acceleration, per axis, in the second before the adaptation
starts and in the last ``--window`` seconds), ``final_errors.md`` and the run's log.
With ``--laws`` it also runs the baselines FeRLS and FeLMS in the same loop and writes
``laws_stage_parameters.png`` (the three stage parameters over time, one line per law)
and ``laws.md`` (final stage errors and the base's filtered-error power per law).

    python scripts/reproduce_adaptation.py --out out/adaptation [--duration 20] [--plant-param stage.mass=0.22] [--laws]

The runs are the study ``scripts/studies/adaptation_laws.toml`` (only its ``fekf`` run without
``--laws``) with this call's options written into it, run through ``avis_mb.app.study`` into
``OUT/study`` (``runs/<id>.json``, ``results.parquet``, ``provenance.json``) with each law's log in
``OUT/<law>`` (the FeKF run's ``run.h5`` and ``summary.json`` also as ``OUT/run.h5`` and
``OUT/summary.json``, hard links where the file system has them), in parallel on a Dask LocalCluster
(the default: the cores, or ``--workers N``; ``--scheduler ADDRESS`` for a running one) or in this
process one after the other (``--serial``); the figures
and tables are then drawn from those logs (``avis_mb.app.reports.adaptation_report``).

Options that cannot give meaningful figures are refused before any run (one line, exit status 2):
``--start`` below two periods of the 6.25 Hz reference (0.32 s: the "before" figures need one
period from ``min(0.5 s, start / 2)`` to the start), a ``--duration`` that does not reach one
period past ``--start``, a ``--window`` that is not a finite number > 0, a negative ``--fraction``,
an ``--out`` that holds files.  The "after" figures are taken from the last second and the last
``--window`` seconds, each cut to the part after the adaptation start (the tables say how long).
Ctrl-C or SIGTERM stops at the next sample: the interrupted run keeps its rows and its summary
(marked interrupted), no later run starts, the figures and tables leave it out (``laws.md`` and the
last line on standard error say which runs), and the exit status is 130 or 143.
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import sys
from pathlib import Path

from avis_mb.app import study as st
from avis_mb.app.cli import parse_changes
from avis_mb.app.reports import adaptation_report
from avis_mb.app.scenarios import SimulationConfig, prepare_run_folder
from avis_mb.io.runlog import StorageError, read_log
from avis_mb.model.errors import AvisError
from avis_mb.model.parameters import nominal_parameters

STUDY = Path(__file__).resolve().parent / "studies" / "adaptation_laws.toml"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/adaptation"),
                        help="output folder, new or empty (default out/adaptation)")
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds of the run (default 20)")
    parser.add_argument("--start", type=float, default=2.0, help="adaptation start [s] (default 2)")
    parser.add_argument("--fraction", type=float, default=0.1, help="initial parameters / nominal (default 0.1)")
    parser.add_argument("--window", type=float, default=5.0, help="seconds at the end for the 'after' PSDs (default 5)")
    parser.add_argument("--no-base", action="store_true",
                        help="adapt the stage feedforward only (default: the base's too)")
    parser.add_argument("--plant-param", action="append", default=[], metavar="KEY=VALUE",
                        help="a parameter of the simulated plant off the controller's model, e.g. stage.mass=0.22; "
                             "repeatable (default: none, the plant equals the model)")
    parser.add_argument("--laws", action="store_true",
                        help="also run FeRLS and FeLMS and compare the laws (default: FeKF only)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar (default: one over the runs)")
    st.add_run_options(parser)
    args = parser.parse_args(argv)
    refusal = option_refusal(args.duration, args.start, args.window, args.fraction)
    if refusal:
        print(f"reproduce_adaptation: error: {refusal}", file=sys.stderr)
        return 2
    laws = ("fekf", "ferls", "felms") if args.laws else ("fekf",)
    try:
        changes = parse_changes(args.plant_param, "--plant-param") if args.plant_param else {}
        plant = nominal_parameters().with_values(changes) if changes else nominal_parameters()
        cfg = SimulationConfig(scenario="adaptive", duration=args.duration, adapt_start_s=args.start,
                               adapt_fraction=args.fraction, adapt_base=not args.no_base)
        cfg.validate()
        options = st.run_options(args, "reproduce_adaptation")
        study = st.override(STUDY, {"study": {"duration": args.duration},
                                    "vary": {"config:adapt_law": {"grid": list(laws)}},
                                    "fixed": {"config:adapt_start_s": args.start, "config:adapt_fraction": args.fraction,
                                              "config:adapt_base": not args.no_base, **changes}},
                            "scripts/reproduce_adaptation.py")
        prepare_run_folder(args.out)
        outcome = st.run_study(study, args.out / "study", handle_signals=True, progress=not args.quiet,
                               log_folder=lambda task: args.out / task.config.adapt_law, **options)
    except AvisError as exc:
        print(f"reproduce_adaptation: error: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, StorageError) else 2
    import pandas as pd

    table = pd.read_parquet(outcome.table)
    status = {law: s for law, s in zip(table["config:adapt_law"], table.status)}
    if (args.out / "fekf" / "summary.json").exists():  # the FeKF run where it always was: OUT/run.h5
        for name in ("run.h5", "summary.json", "identifiability.png"):
            if (args.out / "fekf" / name).exists():
                _publish(args.out / "fekf" / name, args.out / name)
    folders = {law: args.out / law for law in laws}
    for r in table[table.status != "ok"].to_dict("records"):
        print(f"reproduce_adaptation: error: {r['config:adapt_law']}: {r['error']}", file=sys.stderr)
    logs, summaries = {}, {}
    for law in laws:
        if status.get(law) == "ok":
            logs[law] = read_log(folders[law] / "run.h5")
            summaries[law] = json_load(folders[law] / "summary.json")
    note = ""
    if outcome.signal is not None:
        left = [law for law in laws if law not in status]
        stopped = outcome.running.config.adapt_law if outcome.running is not None else left[0]
        later = [law for law in left if law != stopped]
        where = args.out if stopped == "fekf" else folders[stopped]
        note = (f"INTERRUPTED by {outcome.signal} during the '{stopped}' run: that run (its rows are in "
                f"{where}, marked interrupted) and the ones after it ({', '.join(later) or 'none'}) "
                "are not in these figures and tables.")
    if "fekf" not in logs:
        print(f"reproduce_adaptation: {note or 'the fekf run failed.'} No figure or table written.", file=sys.stderr)
        return outcome.status if outcome.signal is not None else 1
    run_cfg = st.expand(study)[0].config
    print(adaptation_report(logs, summaries, plant, run_cfg, args.out, args.window, args.laws, note))
    if outcome.signal is not None:
        print(f"reproduce_adaptation: {note}", file=sys.stderr)
    return outcome.status


def json_load(path: Path) -> dict:
    """A run's ``summary.json``."""
    import json

    return json.loads(path.read_text())


def _publish(src: Path, dst: Path) -> None:
    """``dst`` as a second name of ``src`` (a hard link; a copy where the file system has none)."""
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def option_refusal(duration: float, start: float, window: float, fraction: float = 0.1,
                   frequency_hz: float = 6.25) -> str | None:
    """Why these options cannot give meaningful figures, as the one line to print; None when they can.

    Parameters
    ----------
    duration, start, window : float
        ``--duration``, ``--start`` and ``--window`` [s].
    fraction : float, optional
        ``--fraction``, the initial feedforward parameters over nominal.
    frequency_hz : float, optional
        The stage reference's fundamental [Hz]; its period is the shortest window judged.

    Returns
    -------
    str or None
        The message (it names the option or options and the allowed range), or None.
    """
    period = 1.0 / frequency_hz
    for option, value in (("--duration", duration), ("--start", start), ("--window", window)):
        if not (math.isfinite(value) and value > 0):
            return f"{option} must be a finite number > 0 s, got {value:g}"
    if not (math.isfinite(fraction) and fraction >= 0):
        return f"--fraction must be a finite number >= 0 (initial parameters / nominal), got {fraction:g}"
    if start < 2 * period:
        return (f"--start {start:g} s must be >= {2 * period:g} s: the 'before' figures need one period of the "
                f"{frequency_hz:g} Hz reference between min(0.5 s, start / 2) and the adaptation start")
    if duration < start + period:
        return (f"--duration {duration:g} must be longer than --start {start:g} s by at least one period of the "
                f"{frequency_hz:g} Hz reference: give --duration >= {start + period:g} s (the 'after' figures "
                "come from the run after the adaptation start)")
    return None


if __name__ == "__main__":
    sys.exit(main())
