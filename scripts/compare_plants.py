"""The same controllers on the ideal plant and on the experiment-like plant: table 4.1 side by side.

For each plant (``ideal``: the controller's own model; ``experiment``: six legs with local
sensors, sensor dynamics and mounting errors, thesis chapter 5) it runs the scenarios of
``--scenarios`` on one seed into ``<out>/<plant>/<scenario>/`` and writes

- ``harmonics.md`` / ``harmonics.csv``: the PSD of a_i,x at the odd harmonics of the reference
  per plant and scenario, and each scenario's reduction against passive on the same plant;
- ``fundamental.md``: the PSD of a_i at the reference's fundamental in all six axes against
  the median of the neighbouring bins (the noise floor), per plant and scenario (the coupling:
  thesis figure 5.5 shows the stage's fundamental in every axis);
- ``summary.txt``: one line per plant, also printed.

A folder that already holds results, an unknown plant or scenario and a ``--duration`` too short
for the PSD at the harmonics (1.28 s after the first second, left out as start-up transient) are
refused before any run.  Ctrl-C or SIGTERM stops the study at the next sample: the interrupted run
keeps its rows and summary (marked interrupted), no later run starts, and the tables hold the runs
that completed and say which were left out.  Exit status 0; 1 if a run raised; 2 for bad
arguments or a refused ``--out``; 130 or 143 when stopped by SIGINT or SIGTERM.

    python scripts/compare_plants.py --out out/plants [--duration 10] [--seed 0]
        [--scenarios passive,fb,fb+ff-linear]
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from avis_mb.app.analysis import HARMONICS, harmonic_psd, psd, settled_start
from avis_mb.app.cli import StopSignals
from avis_mb.app.scenarios import PLANTS, SCENARIOS, SETTLE_S, SimulationConfig, prepare_run_folder, simulate
from avis_mb.io.runlog import StorageError, log_fs_hz, read_log
from avis_mb.model.coordinates import AXES
from avis_mb.model.errors import AvisError


def fundamental_snr(log, f0_hz: float, settle_s: float = 1.0) -> dict[str, tuple[float, float]]:
    """Per axis: PSD of a_i at f0 and the median PSD of the 16 bins either side (excluding harmonics)."""
    fs = log_fs_hz(log)
    k0 = settled_start(log, settle_s)
    f, p = psd(log["a_i_true"][k0:], fs, resolution_hz=f0_hz / 8)
    i0 = int(np.argmin(np.abs(f - f0_hz)))
    near = [i for i in range(max(i0 - 16, 1), i0 + 17) if abs(i - i0) > 2]
    return {a: (float(p[i0, j]), float(np.median(p[near, j]))) for j, a in enumerate(AXES)}


def main(argv: list[str] | None = None) -> int:
    """Run the scenarios on both plants and write the tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path, help="output folder, new or empty (required)")
    ap.add_argument("--duration", type=float, default=10.0,
                    help="simulated seconds per run, the first second left out as start-up transient (default 10)")
    ap.add_argument("--seed", type=int, default=0, help="seed of every run's floor and sensor noise (default 0)")
    ap.add_argument("--scenarios", default="passive,fb,fb+ff-linear",
                    help="comma-separated scenario names; passive is always run, as the reference of the reductions "
                         "(default passive,fb,fb+ff-linear)")
    ap.add_argument("--plants", default=",".join(PLANTS),
                    help=f"comma-separated plant names (default {','.join(PLANTS)})")
    args = ap.parse_args(argv)
    if args.out.is_dir() and any(args.out.iterdir()):  # a file: prepare_run_folder says so below
        print(f"compare_plants: error: --out {args.out} already holds results; choose another --out",
              file=sys.stderr)
        return 2
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    plants = [s.strip() for s in args.plants.split(",") if s.strip()]
    for option, names, known in (("--scenarios", scenarios, SCENARIOS), ("--plants", plants, PLANTS)):
        unknown = [n for n in names if n not in known]
        if unknown or not names:
            print(f"compare_plants: error: {option}: unknown {', '.join(unknown) or '(none given)'}; choose from "
                  f"{', '.join(known)}", file=sys.stderr)
            return 2
    f0 = SimulationConfig().frequency_hz
    shortest = round(SETTLE_S + 8 / f0, 9)  # the harmonics' PSD: one Welch segment at f0 / 8 after the settle time
    if not (math.isfinite(args.duration) and args.duration >= shortest):
        print(f"compare_plants: error: --duration must be a finite number >= {shortest:g} s (the PSD at the "
              f"harmonics needs {8 / f0:g} s, 8 periods of {f0:g} Hz, after the first {SETTLE_S:g} s left out as "
              f"start-up transient), got {args.duration:g}", file=sys.stderr)
        return 2
    if "passive" not in scenarios:
        scenarios.insert(0, "passive")
    runs = [(plant, sc) for plant in plants for sc in scenarios]
    configs = {run: SimulationConfig(scenario=run[1], duration=args.duration, seed=args.seed, plant=run[0])
               for run in runs}
    try:
        for cfg in configs.values():
            cfg.validate()
        prepare_run_folder(args.out)
    except AvisError as exc:
        print(f"compare_plants: error: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, StorageError) else 2
    status, psds, snr, stopped = 0, {}, {}, None
    with StopSignals() as stop:
        for plant, sc in runs:
            try:
                s = simulate(configs[plant, sc], args.out / plant / sc, progress=False)
                if s["interrupted"]:
                    stopped = plant, sc
                    break
                snr[plant, sc] = fundamental_snr(read_log(args.out / plant / sc / "run.h5"), f0)
                psds[plant, sc] = {int(k): v for k, v in s["psd_a_i_x_harmonics"].items()}
            except KeyboardInterrupt:  # before or after the run's loop: that run is left out as well
                snr.pop((plant, sc), None)
                stopped = plant, sc
                break
            except AvisError as exc:
                print(f"{plant} / {sc}: {exc}", file=sys.stderr)
                status = 1
    note = ""
    if stopped is not None:
        later = runs[runs.index(stopped) + 1:]
        note = (f"INTERRUPTED by {stop.name or 'SIGINT'} during {'/'.join(stopped)}: that run (its rows are in "
                f"{args.out.joinpath(*stopped)}, marked interrupted) and the ones after it "
                f"({', '.join('/'.join(r) for r in later) or 'none'}) are not in this table.")
        status = stop.status
        if not psds:
            print(f"compare_plants: {note} No table written.", file=sys.stderr)
            return status
    head = "| plant | scenario | " + " | ".join(f"h{h}" for h in HARMONICS) + " |"
    lines = [f"PSD of a_i,x at the odd harmonics of {6.25:g} Hz [(m/s^2)^2/Hz], seed {args.seed}, "
             f"{args.duration:g} s, and in brackets the ratio to passive on the same plant.", "", head,
             "|" + " --- |" * (2 + len(HARMONICS))]
    rows = []
    for (plant, sc), p in psds.items():
        ref = psds.get((plant, "passive"))
        cells = [f"{p[h]:.3g}" + (f" ({p[h] / ref[h]:.2g})" if ref and sc != "passive" else "") for h in HARMONICS]
        lines.append(f"| {plant} | {sc} | " + " | ".join(cells) + " |")
        rows.append([plant, sc] + [p[h] for h in HARMONICS])
    if note:
        lines += ["", note]
    (args.out / "harmonics.md").write_text("\n".join(lines) + "\n")
    with open(args.out / "harmonics.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["plant", "scenario"] + [f"h{h}" for h in HARMONICS])
        w.writerows(rows)
    flines = ["PSD of a_i at the fundamental over the median of its neighbouring bins, per axis.", "",
              "| plant | scenario | " + " | ".join(AXES) + " |", "|" + " --- |" * 8]
    for (plant, sc), d in snr.items():
        flines.append(f"| {plant} | {sc} | " + " | ".join(f"{v / n:.3g}" for v, n in d.values()) + " |")
    if note:
        flines += ["", note]
    (args.out / "fundamental.md").write_text("\n".join(flines) + "\n")
    summary = []
    for plant in dict.fromkeys(p for p, _ in psds):  # the plants with a completed run
        red = [psds[plant, "passive"][h] / psds[plant, sc][h] for sc in scenarios if sc != "passive"
               and (plant, sc) in psds and (plant, "passive") in psds for h in (1, 3)]
        best = max(red) if red else float("nan")
        summary.append(f"{plant}: largest reduction at h1-h3 against passive {best:.3g}x")
    if note:
        summary.append(note)
    (args.out / "summary.txt").write_text("\n".join(summary) + "\n")
    print("\n".join(lines))
    print("\n".join(flines))
    print("\n".join(summary))
    return status


if __name__ == "__main__":
    raise SystemExit(main())
