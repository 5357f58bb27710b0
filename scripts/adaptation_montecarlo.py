"""Monte Carlo of the ``adaptive`` scenario over seeds: divergence, clipping and the residual against the exact feedforward.

For each seed the ``adaptive`` scenario (stage feedforward and the base's W from
10 % of nominal, adapted from ``adapt_start_s``, defaults otherwise) and the
``fb+ff-linear`` scenario (the exact linear feedforward, the reference the
adaptation should reach) run for ``--duration`` seconds on the same seed, each
into its own folder ``<out>/seed_NNN/<scenario>/`` (``run.h5``, ``summary.json``),
in parallel over ``--jobs`` processes.  Per seed the table gives:

- the divergence guard's verdict (``base_adaptation_frozen``, ``adaptation_frozen`` of the summary);
- clipped command samples: the plant's count over the run, and from the log the samples whose
  base voltage or stage current exceed the limits after switch-on + 0.1 s, and the first such time;
- max |u_base| [V] (the commanded, unclipped voltage of the log) in the first 0.1 s after switch-on and after
  switch-on (with its time), and the ``fb+ff-linear`` run's after switch-on (what the exact gains need);
- RMS a_i,x [m/s^2] and the stage error's maximum [m] (both from 1 s on, as in the summary);
- W / true: median, min and max over the non-zero gains at the end;
- the residual: the PSD of a_i,x (true base acceleration) at the odd harmonics 1-13 of the
  reference after ``--residual-from`` seconds, divided by the ``fb+ff-linear`` run's on the same
  seed, per harmonic, and its maximum.

A seed's floor motion does not depend on ``--duration`` (:class:`avis_mb.sim.disturbances.FloorStream`):
the first seconds of a 40 s run can be rerun alone.

It writes ``montecarlo.md`` (the table), ``montecarlo.csv``, ``montecarlo.png`` and
``summary.txt`` (the one-line summary, also printed last) into ``--out``, and
``montecarlo.json`` (the settings, checked on ``--resume``).  A folder that already holds
results is refused unless ``--resume`` is given, which keeps every run whose
``summary.json`` exists (of a complete run) and redoes the others; the folder of a run that
did not complete is kept, renamed ``<scenario>.partial-K``, never overwritten.

``--plant experiment`` runs both scenarios on the experiment-like plant (the floor excited in z,
theta_x, theta_y by its piezos, as in chapter 5), the adaptive one with ``--p2-base`` (the
identified P2_hat of ``avis identify --plant experiment``) in its filtered error.  There
``fb+ff-linear`` is the fixed nominal feedforward, no longer the exact one: the ratio then says
how far the adaptation improved on it (below 1: better).

Exit status 0 when every seed completed (diverged seeds included: they are results), 1 when a
run raised (the error is in the table and in ``seed_NNN/error.txt``, which stays after a ``--resume`` that
completes the seed) or the study was
interrupted (Ctrl-C: the runs under way stop, the table holds the seeds done), 2 for bad
arguments or a refused ``--out``.

    python scripts/adaptation_montecarlo.py --out out/montecarlo [--seeds 64] [--duration 40] [--jobs 2] [--resume]
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing
import os
import sys
import time
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avis_mb.app.analysis import HARMONICS, harmonic_psd  # noqa: E402
from avis_mb.app.scenarios import SimulationConfig, simulate  # noqa: E402
from avis_mb.io.runlog import log_fs_hz, read_log  # noqa: E402
from avis_mb.model.parameters import nominal_parameters  # noqa: E402

SCENARIO = "adaptive"
REFERENCE = "fb+ff-linear"
EXPERIMENT_FLOOR_AXES = ("z", "theta_x", "theta_y")
"""Floor axes on the experiment plant: its three piezos (thesis chapter 5)."""
SETTINGS_FILE = "montecarlo.json"
SETTLE_ON_S = 0.1  # s after switch-on from which a clipped sample counts against the goal
MIN_RESIDUAL_S = 2.56  # s: two Welch segments at f0 / 8 resolution


def seed_dir(out: Path, seed: int) -> Path:
    """The folder of one seed's runs.

    Parameters
    ----------
    out : Path
        The study's folder.
    seed : int
        The seed.

    Returns
    -------
    Path
        ``out / "seed_NNN"``.
    """
    return out / f"seed_{seed:03d}"


def residual_window(duration: float, residual_from: float) -> float:
    """Start of the window for the harmonic residual [s]: ``residual_from``, or the second half of a short run.

    Parameters
    ----------
    duration : float
        Run length [s].
    residual_from : float
        Requested start [s].

    Returns
    -------
    float
        ``residual_from`` if at least :data:`MIN_RESIDUAL_S` remain after it, else ``duration / 2``.
    """
    return residual_from if duration - residual_from >= MIN_RESIDUAL_S else duration / 2


def _keep_partial(run_dir: Path) -> None:
    """Move the folder of a run that did not complete aside (``<name>.partial-K``), never deleting it."""
    if not run_dir.exists():
        return
    k = 1
    while run_dir.with_name(f"{run_dir.name}.partial-{k}").exists():
        k += 1
    run_dir.rename(run_dir.with_name(f"{run_dir.name}.partial-{k}"))


def _complete_summary(run_dir: Path) -> dict[str, Any] | None:
    """The summary of a completed run in ``run_dir``, or None (missing, unreadable or interrupted)."""
    path = run_dir / "summary.json"
    if not path.exists():
        return None
    try:
        summary = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    expected = round(float(summary.get("duration_s", 0.0)) * nominal_parameters().io.fs_hz)
    if summary.get("interrupted") or summary.get("samples", 0) < expected:
        return None
    return summary


def _config(scenario: str, seed: int, duration: float, plant: str = "ideal", p2_base: str | None = None) -> SimulationConfig:
    """The run of one seed: defaults on the ideal plant; on the experiment plant the floor in z, theta_x, theta_y
    (its piezos, as in chapter 5) and the adaptation's filtered error through ``p2_base``."""
    if plant == "experiment":
        return SimulationConfig(scenario=scenario, duration=duration, seed=seed, plant=plant,
                                floor_axes=EXPERIMENT_FLOOR_AXES, p2_base=p2_base if scenario == SCENARIO else None)
    return SimulationConfig(scenario=scenario, duration=duration, seed=seed, p2_base=p2_base if scenario == SCENARIO
                            else None)


def _run(scenario: str, seed: int, duration: float, run_dir: Path, plant: str = "ideal",
         p2_base: str | None = None) -> dict[str, Any]:
    """One run (or the summary of a completed earlier one); a folder without a complete run is moved aside."""
    summary = _complete_summary(run_dir)
    if summary is not None:
        return summary
    _keep_partial(run_dir)
    summary = simulate(_config(scenario, seed, duration, plant, p2_base), run_dir, progress=False)
    if summary.get("interrupted"):
        raise KeyboardInterrupt(f"{scenario} seed {seed} interrupted after {summary.get('samples')} samples")
    return summary


def seed_metrics(seed: int, duration: float, out: str, residual_from: float, plant: str = "ideal",
                 p2_base: str | None = None) -> dict[str, Any]:
    """Run (or reuse) one seed's ``adaptive`` and ``fb+ff-linear`` runs and compute its row of the table.

    Parameters
    ----------
    seed : int
        The seed (floor motion and sensor noise).
    duration : float
        Simulated time of each run [s].
    out : str
        The study's folder; the runs go into :func:`seed_dir`.
    residual_from : float
        Start of the harmonic residual's window [s] (see :func:`residual_window`).
    plant : str
        "ideal" or "experiment" (see :func:`_config`).
    p2_base : str, optional
        The adaptive runs' P2_hat (``p2_base.toml``); None: the controller's model.

    Returns
    -------
    dict
        The row: ``seed``, ``status`` ("ok" or "error"), and with "ok" the figures described in
        the module docstring (also written to ``seed_NNN/metrics.json``); with "error" the
        ``error`` message (the traceback in ``seed_NNN/error.txt``).
    """
    sdir = seed_dir(Path(out), seed)
    sdir.mkdir(parents=True, exist_ok=True)
    row: dict[str, Any] = {"seed": seed, "status": "ok", "error": ""}
    t0 = time.perf_counter()
    try:
        summary = _run(SCENARIO, seed, duration, sdir / SCENARIO, plant, p2_base)
        ref_summary = _run(REFERENCE, seed, duration, sdir / REFERENCE, plant)
        row.update(_adaptive_figures(summary, sdir / SCENARIO / "run.h5", residual_from))
        ref, row["ref_u_base_max_after_on"] = _reference_figures(sdir / REFERENCE / "run.h5", residual_from,
                                                                row["t_on_s"])
        row["ref_rms_a_i_x"] = ref_summary["rms_a_i"]["x"]
        ratios = {k: row["psd_adaptive"][k] / ref[k] for k in HARMONICS}
        row["psd_reference"] = ref
        row["harmonic_ratio"] = ratios
        worst = max(ratios, key=lambda k: ratios[k])
        row["max_ratio"], row["max_ratio_harmonic"] = ratios[worst], worst
    except BaseException as exc:  # noqa: BLE001 - a run's error is a result of the study; Ctrl-C too
        row.update(status="error", error=f"{type(exc).__name__}: {exc}")
        (sdir / "error.txt").write_text(traceback.format_exc())
        if not isinstance(exc, Exception):
            row["interrupted"] = True
    row["wall_s"] = time.perf_counter() - t0
    if row["status"] == "ok":
        (sdir / "metrics.json").write_text(json.dumps(row, indent=2))
    return row


def _reference_figures(log_path: Path, residual_from: float, t_on: float) -> tuple[dict[int, float], float]:
    """The reference run's PSD of a_i,x at the odd harmonics in the residual window [(m/s^2)^2/Hz] and its
    max |u_base| from ``t_on`` on [V]."""
    log = read_log(log_path)
    fs = log_fs_hz(log)
    t = log["t"]
    f0 = log["attrs"]["config"]["frequency_hz"]
    start = residual_window(float(t[-1] + 1.0 / fs), residual_from)
    vals, _ = harmonic_psd(log["a_i_true"][t >= start, 0], fs, f0)
    after_on = t >= t_on
    return vals, float(np.max(np.abs(log["u_base"][after_on]))) if after_on.any() else math.nan


def _adaptive_figures(summary: dict[str, Any], log_path: Path, residual_from: float) -> dict[str, Any]:
    """The adaptive run's figures from its summary and its log."""
    log = read_log(log_path)
    fs = log_fs_hz(log)
    attrs = log["attrs"]
    t_on = attrs["config"]["adapt_start_s"]
    params = attrs["parameters"]
    v_lim, i_lim = params["vcm"]["voltage_limit"], params["stage"]["current_limit"]
    t = log["t"]
    u_max = np.max(np.abs(log["u_base"]), axis=1)
    over = (u_max > v_lim) | (np.abs(log["u_stage"]) > i_lim)
    after_on = t >= t_on
    late = t >= t_on + SETTLE_ON_S
    first = np.flatnonzero(over & after_on)
    f0 = attrs["config"]["frequency_hz"]
    start = residual_window(float(t[-1] + 1.0 / fs), residual_from)
    psd_adaptive, _ = harmonic_psd(log["a_i_true"][t >= start, 0], fs, f0)
    w = summary.get("base_w_over_true", {})
    window = after_on & ~late
    i_max = int(np.argmax(np.where(after_on, u_max, -np.inf)))
    return {
        "t_on_s": t_on,
        "u_base_max_switch_on": float(np.max(u_max[window])) if window.any() else math.nan,
        "t_u_base_max_s": float(t[i_max]) if after_on.any() else math.nan,
        "base_frozen": summary.get("base_adaptation_frozen") or "",
        "stage_frozen": summary.get("adaptation_frozen") or "",
        "diverged": bool(summary.get("base_adaptation_frozen") or summary.get("adaptation_frozen")),
        "guard_events": int(summary.get("guard_events_count", 0)),
        "clipped_total": int(summary["clipped_samples"]),
        "clipped_after_on": int(np.count_nonzero(over & after_on)),
        "clipped_after_settle": int(np.count_nonzero(over & late)),
        "first_over_s": float(t[first[0]]) if first.size else math.nan,
        "u_base_max_after_on": float(np.max(u_max[after_on])) if after_on.any() else math.nan,
        "rms_a_i_x": summary["rms_a_i"]["x"],
        "stage_error_max_m": summary["stage_error_max_m"],
        "w_median": w.get("median", math.nan), "w_min": w.get("min", math.nan), "w_max": w.get("max", math.nan),
        "residual_from_s": start,
        "psd_adaptive": psd_adaptive,
    }


def _short(reason: str) -> str:
    """A divergence reason for a table cell."""
    return reason.replace("normalised innovation ", "").replace(" in most of the last ", " in ")


def table(rows: list[dict[str, Any]], settings: dict[str, Any]) -> str:
    """The markdown table of the study.

    Parameters
    ----------
    rows : list of dict
        One per seed, from :func:`seed_metrics`.
    settings : dict
        The study's settings (``duration``, ``residual_from``, voltage limit).

    Returns
    -------
    str
        Caption, the table (one line per seed) and the one-line summary.
    """
    harm = " | ".join(f"h{k}" for k in HARMONICS)
    lines = [f"`adaptive` over {len(rows)} seeds x {settings['duration']:g} s on the {settings.get('plant', 'ideal')} "
             f"plant (defaults; P2_hat {settings.get('p2_base') or 'of the model'}; adaptation from "
             f"{settings['adapt_start_s']:g} s). Clipped: command samples over the limits (plant's count over the "
             f"run; from the log after switch-on + {SETTLE_ON_S:g} s); max abs u_b: max commanded base voltage [V] "
             f"(limit {settings['voltage_limit']:g} V) in the first {SETTLE_ON_S:g} s after switch-on, after "
             f"switch-on (at the time given), and of `fb+ff-linear` on the same seed after switch-on; h1..h13: PSD of a_i,x at the odd harmonics "
             f"after {settings['residual_window_s']:g} s divided by `fb+ff-linear`'s on the same seed.", "",
             f"| seed | status | diverged | guard events | clipped | clipped > on+{SETTLE_ON_S:g} s | first over [s] | max abs u_b on+{SETTLE_ON_S:g} s [V] "
             f"| max abs u_b [V] (at [s]) | ref max abs u_b [V] | RMS a_i,x [m/s^2] | stage err max [um] | W/true med | min | max | {harm} | max ratio |",
             "| ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
             + " ---: |" * len(HARMONICS) + " ---: |"]
    for r in rows:
        if r["status"] != "ok":
            lines.append(f"| {r['seed']} | error: {r['error']} |" + " |" * (14 + len(HARMONICS)))
            continue
        div = "; ".join(f"{who}: {_short(why)}" for who, why in (("base", r["base_frozen"]), ("stage", r["stage_frozen"]))
                        if why) or "no"
        first = "-" if math.isnan(r["first_over_s"]) else f"{r['first_over_s']:.4f}"
        ratios = " | ".join(f"{r['harmonic_ratio'][k]:.3g}" for k in HARMONICS)
        lines.append(f"| {r['seed']} | ok | {div} | {r['guard_events']} | {r['clipped_total']} | {r['clipped_after_settle']} | {first} "
                     f"| {r['u_base_max_switch_on']:.2f} | {r['u_base_max_after_on']:.2f} ({r['t_u_base_max_s']:.3f}) "
                     f"| {r['ref_u_base_max_after_on']:.2f} | {r['rms_a_i_x']:.3g} | {r['stage_error_max_m'] * 1e6:.2f} "
                     f"| {r['w_median']:.3f} | {r['w_min']:.3f} | {r['w_max']:.3f} | {ratios} "
                     f"| {r['max_ratio']:.3g} (h{r['max_ratio_harmonic']}) |")
    lines += ["", one_line(rows, settings)]
    return "\n".join(lines) + "\n"


def one_line(rows: list[dict[str, Any]], settings: dict[str, Any]) -> str:
    """The study in one line: seeds run, failed, diverged, clipping after switch-on, worst harmonic ratio.

    Parameters
    ----------
    rows : list of dict
        One per seed, from :func:`seed_metrics`.
    settings : dict
        The study's settings (``duration``, ``seeds_requested``).

    Returns
    -------
    str
        The summary line.
    """
    ok = [r for r in rows if r["status"] == "ok"]
    failed = [r["seed"] for r in rows if r["status"] != "ok"]
    div = [r["seed"] for r in ok if r["diverged"]]
    clip = [r["seed"] for r in ok if r["clipped_after_settle"]]
    parts = [f"{len(ok)} of {settings['seeds_requested']} seeds x {settings['duration']:g} s run on the "
             f"{settings.get('plant', 'ideal')} plant"]
    if failed:
        parts.append(f"{len(failed)} failed ({', '.join(map(str, failed))})")
    parts.append(f"{len(div)} diverged" + (f" ({', '.join(map(str, div))})" if div else ""))
    acted = [r["seed"] for r in ok if r.get("guard_events")]
    parts.append(f"{len(acted)} with guard events" + (f" ({', '.join(map(str, acted))})" if acted else ""))
    parts.append(f"{len(clip)} with clipping after switch-on + {SETTLE_ON_S:g} s"
                 + (f" ({', '.join(map(str, clip))})" if clip else ""))
    if ok:
        worst = max(ok, key=lambda r: r["max_ratio"])
        conv = [r for r in ok if not r["diverged"]]
        parts.append(f"worst harmonic ratio {worst['max_ratio']:.3g} (seed {worst['seed']}, "
                     f"h{worst['max_ratio_harmonic']})")
        if conv and len(conv) < len(ok):
            w2 = max(conv, key=lambda r: r["max_ratio"])
            parts.append(f"worst without divergence {w2['max_ratio']:.3g} (seed {w2['seed']}, h{w2['max_ratio_harmonic']})")
        within = sum(r["max_ratio"] <= 2.0 for r in ok)
        parts.append(f"{within} within 2x of fb+ff-linear at h1-h13")
    return "adaptation Monte Carlo: " + "; ".join(parts) + "."


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    """The table as CSV, one row per seed (PSDs and ratios per harmonic as columns).

    Parameters
    ----------
    rows : list of dict
        One per seed, from :func:`seed_metrics`.
    path : Path
        The CSV file to write.
    """
    cols = ["seed", "status", "error", "diverged", "guard_events", "base_frozen", "stage_frozen", "clipped_total", "clipped_after_on",
            "clipped_after_settle", "first_over_s", "u_base_max_switch_on", "u_base_max_after_on", "t_u_base_max_s",
            "ref_u_base_max_after_on", "rms_a_i_x", "ref_rms_a_i_x",
            "stage_error_max_m", "w_median", "w_min", "w_max", "residual_from_s"]
    cols += [f"ratio_h{k}" for k in HARMONICS] + ["max_ratio", "max_ratio_harmonic"]
    cols += [f"psd_h{k}" for k in HARMONICS] + [f"psd_ref_h{k}" for k in HARMONICS] + ["wall_s"]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        writer.writeheader()
        for r in rows:
            flat = dict(r)
            for k in HARMONICS:
                if r["status"] == "ok":
                    flat[f"ratio_h{k}"] = r["harmonic_ratio"][k]
                    flat[f"psd_h{k}"] = r["psd_adaptive"][k]
                    flat[f"psd_ref_h{k}"] = r["psd_reference"][k]
            writer.writerow(flat)


def plot(rows: list[dict[str, Any]], path: Path, voltage_limit: float, settings: dict[str, Any] | None = None) -> None:
    """Per seed: the worst harmonic ratio and the max commanded base voltage after switch-on.

    Parameters
    ----------
    rows : list of dict
        One per seed, from :func:`seed_metrics`.
    path : Path
        The PNG to write.
    voltage_limit : float
        The VCM amplifiers' limit [V], drawn as a line.
    settings : dict, optional
        The study's settings (as :func:`table` takes them), for the title.
    """
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok:
        return
    seeds = np.array([r["seed"] for r in ok])
    bad = np.array([bool(r["diverged"]) for r in ok])
    ratio = np.array([r["max_ratio"] for r in ok], dtype=float)
    u_adaptive = np.array([r["u_base_max_after_on"] for r in ok], dtype=float)
    u_reference = np.array([r["ref_u_base_max_after_on"] for r in ok], dtype=float)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 7.4), sharex=True)
    ms = 7 if len(ok) <= 20 else 4
    for mask, colour, words in ((~bad, "tab:blue", "adaptive"),
                                (bad, "tab:red", "adaptive, the divergence guard froze an adaptation")):
        if mask.any():
            ax1.plot(seeds[mask], ratio[mask], "o", color=colour, ms=ms, ls="none", label=words)
            ax2.plot(seeds[mask], u_adaptive[mask], "o", color=colour, ms=ms, ls="none", label=words)
    if len(ok) <= 20:  # few seeds: which harmonic is the worst
        for r in ok:
            ax1.annotate(f"h{r['max_ratio_harmonic']}", (r["seed"], r["max_ratio"]), xytext=(6, 0),
                         textcoords="offset points", va="center", fontsize=8)
    ax1.axhline(2.0, color="k", ls=":", label="goal: within 2x of fb+ff-linear")
    ax1.axhline(1.0, color="0.5", ls="-", lw=0.8, label="1: as fb+ff-linear")
    ax1.set_yscale("log")
    ax1.set_ylabel("worst odd harmonic h1-h13 (labelled):\nPSD of a_i,x, adaptive / fb+ff-linear [1]")
    ax1.set_title("Residual at the reference's odd harmonics after adaptation (log axis)", fontsize=10)
    ax2.plot(seeds, u_reference, "k_", ms=12 if len(ok) <= 20 else 6, mew=2, ls="none",
             label="fb+ff-linear (same seed)")
    ax2.axhline(voltage_limit, color="k", ls=":", label=f"amplifier limit {voltage_limit:g} V")
    ax2.set_ylim(0.0, 1.12 * max(voltage_limit, float(np.nanmax(np.r_[u_adaptive, u_reference]))))
    ax2.set_ylabel("largest |commanded base VCM voltage|\nover the six axes, after switch-on [V]")
    ax2.set_title("Peak base voltage command after the adaptation's switch-on (linear axis)", fontsize=10)
    ax2.set_xlabel("seed (floor and sensor noise)")
    from matplotlib.ticker import MaxNLocator

    ax2.xaxis.set_major_locator(MaxNLocator(integer=True))
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    if settings:
        title = (f"Adaptation Monte Carlo: the adaptive scenario on {len(ok)} seeds x {settings['duration']:g} s, "
                 f"{settings.get('plant', 'ideal')} plant, adaptation from {settings['adapt_start_s']:g} s; "
                 f"harmonics over t >= {settings['residual_window_s']:g} s")
    else:
        title = f"Adaptation Monte Carlo: the adaptive scenario on {len(ok)} seeds"
    if len(ok) < len(rows):
        title += f" ({len(rows) - len(ok)} seeds whose run failed or stopped left out)"
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _has_results(out: Path) -> bool:
    return out.exists() and ((out / SETTINGS_FILE).exists() or any(out.glob("seed_*")))


def main(argv: list[str] | None = None) -> int:
    """Run the study; see the module docstring.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0 completed, 1 a run raised or the study was interrupted, 2 bad arguments or
        a refused ``--out``.
    """
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/montecarlo"),
                        help="output folder, new or empty unless --resume (default out/montecarlo)")
    parser.add_argument("--seeds", type=int, default=64, help="number of seeds (default 64)")
    parser.add_argument("--first-seed", type=int, default=0,
                        help="the first seed; the runs use seeds first-seed ... first-seed + seeds - 1 (default 0)")
    parser.add_argument("--duration", type=float, default=40.0, help="simulated time per run [s] (default 40)")
    parser.add_argument("--residual-from", type=float, default=30.0,
                        help="start of the harmonic residual's window [s] (default 30; a run too short for it "
                             "uses its second half)")
    parser.add_argument("--jobs", type=int, default=len(os.sched_getaffinity(0)),
                        help="processes (default: the cores available)")
    parser.add_argument("--resume", action="store_true",
                        help="continue a study in --out: keep the completed runs (default: off)")
    parser.add_argument("--plant", choices=("ideal", "experiment"), default="ideal",
                        help="the simulated plant (experiment: its floor excited in z, theta_x, theta_y) "
                             "(default ideal)")
    parser.add_argument("--p2-base", type=Path,
                        help="the adaptive runs' P2_hat (p2_base.toml of avis identify) (default: the model's exact "
                             "P2)")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.jobs < 1 or not args.duration > 0 or args.first_seed < 0:
        parser.error("--seeds and --jobs must be >= 1, --duration > 0, --first-seed >= 0")
    out = args.out
    cfg = SimulationConfig(scenario=SCENARIO, duration=args.duration)
    settings = {"duration": args.duration, "residual_from": args.residual_from,
                "residual_window_s": residual_window(args.duration, args.residual_from),
                "adapt_start_s": cfg.adapt_start_s, "voltage_limit": nominal_parameters().vcm.voltage_limit,
                "scenario": SCENARIO, "reference": REFERENCE, "plant": args.plant,
                "p2_base": None if args.p2_base is None else str(args.p2_base.resolve())}
    if args.p2_base is not None and not args.p2_base.is_file():
        parser.error(f"--p2-base {args.p2_base}: no such file")
    if _has_results(out):
        if not args.resume:
            print(f"adaptation_montecarlo: error: {out} already holds results; give --resume to continue that study "
                  "or another --out", file=sys.stderr)
            return 2
        old_path = out / SETTINGS_FILE
        if old_path.exists():
            old = json.loads(old_path.read_text())
            differ = [k for k in ("duration", "residual_from", "scenario", "reference", "plant", "p2_base")
                      if old.get(k, {"plant": "ideal"}.get(k)) != settings[k]]
            if differ:
                print(f"adaptation_montecarlo: error: {out} holds a study with other settings "
                      f"({', '.join(f'{k}: {old.get(k)} there, {settings[k]} here' for k in differ)}); "
                      "not mixing them", file=sys.stderr)
                return 2
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    settings["seeds_requested"] = len(seeds)
    (out / SETTINGS_FILE).write_text(json.dumps({k: v for k, v in settings.items() if k != "seeds_requested"},
                                                indent=2))
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
        os.environ.setdefault(var, "1")  # one core per job
    rows: dict[int, dict[str, Any]] = {}
    interrupted = False
    t0 = time.perf_counter()
    pool = ProcessPoolExecutor(max_workers=min(args.jobs, len(seeds)), mp_context=multiprocessing.get_context("spawn"))
    pending: dict[Any, int] = {}

    def collect(fut: Any) -> None:
        seed = pending.pop(fut)
        try:
            row = fut.result()
        except BaseException as exc:  # noqa: BLE001 - the worker itself died (or was interrupted)
            row = {"seed": seed, "status": "error", "error": f"{type(exc).__name__}: {exc}"}
        rows[seed] = row
        state = row["status"] if row["status"] != "ok" else ("diverged" if row["diverged"] else "ok")
        extra = f" max ratio {row['max_ratio']:.3g}" if row["status"] == "ok" else f" {row['error']}"
        print(f"seed {seed:3d}: {state}{extra} ({len(rows)}/{len(seeds)}, {time.perf_counter() - t0:.0f} s)",
              file=sys.stderr, flush=True)

    try:
        pending.update({pool.submit(seed_metrics, s, args.duration, str(out), args.residual_from, args.plant,
                                    settings["p2_base"]): s for s in seeds})
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                collect(fut)
    except KeyboardInterrupt:
        interrupted = True
        print("adaptation_montecarlo: interrupted; the runs under way stop, the table keeps the seeds done",
              file=sys.stderr)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        for fut in [f for f in pending if f.done() and not f.cancelled()]:
            collect(fut)
    interrupted |= any(r.get("interrupted") for r in rows.values())
    ordered = [rows[s] for s in seeds if s in rows]
    text = table(ordered, settings)
    (out / "montecarlo.md").write_text(text)
    write_csv(ordered, out / "montecarlo.csv")
    plot(ordered, out / "montecarlo.png", settings["voltage_limit"], settings)
    line = one_line(ordered, settings)
    if interrupted:
        line += " (interrupted)"
    (out / "summary.txt").write_text(line + "\n")
    print(text.rstrip("\n").rsplit("\n", 1)[0])
    print(line)
    failed = any(r["status"] != "ok" for r in ordered)
    return 1 if interrupted or failed or len(ordered) < len(seeds) else 0


if __name__ == "__main__":
    sys.exit(main())
