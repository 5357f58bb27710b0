"""Feedforward adaptation (thesis 4.3): figures 4.7-4.10 and the final parameter errors.

Runs the ``adaptive`` scenario (stage and base feedforward from 10 % of
nominal, adapted from ``--start`` on) and writes into ``--out``:
``fig4_7_stage_parameters.png`` (parameters normalised to the plant's true
values over time), ``fig4_8_stage_error_adaptation.png`` (stage error over time
with the adaptation start marked), ``fig4_9_filtered_error_psd.png`` and
``fig4_10_unfiltered_error_psd.png`` (PSD of the base's filtered error and of
the measured base acceleration, per axis, in the second before the adaptation
starts and in the last ``--window`` seconds), ``final_errors.md`` and the run's log.
With ``--laws`` it also runs the baselines FeRLS and FeLMS in the same loop and writes
``laws_stage_parameters.png`` (the three stage parameters over time, one line per law)
and ``laws.md`` (final stage errors and the base's filtered-error power per law).

    python scripts/reproduce_adaptation.py --out out/adaptation [--duration 20] [--plant-param stage.mass=0.22] [--laws]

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
import sys
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avis_mb.app.cli import StopSignals, parse_changes  # noqa: E402
from avis_mb.model.coordinates import AXES  # noqa: E402
from avis_mb.model.errors import AvisError  # noqa: E402
from avis_mb.model.parameters import nominal_parameters  # noqa: E402
from avis_mb.io.runlog import StorageError, log_fs_hz, read_log  # noqa: E402
from avis_mb.app.scenarios import SimulationConfig, prepare_run_folder, simulate  # noqa: E402
from controllers.feedforward import StageFeedforward  # noqa: E402

NAMES = ("m_eq", "m_eq d/m", "m_eq k/m")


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
    parser.add_argument("--quiet", action="store_true", help="no progress bar (default: one while a run simulates)")
    args = parser.parse_args(argv)
    refusal = option_refusal(args.duration, args.start, args.window, args.fraction)
    if refusal:
        print(f"reproduce_adaptation: error: {refusal}", file=sys.stderr)
        return 2
    try:
        plant = nominal_parameters().with_values(parse_changes(args.plant_param, "--plant-param")) if args.plant_param \
            else nominal_parameters()
        cfg = SimulationConfig(scenario="adaptive", duration=args.duration, adapt_start_s=args.start,
                               adapt_fraction=args.fraction, adapt_base=not args.no_base)
        cfg.validate()
        prepare_run_folder(args.out)
    except AvisError as exc:
        print(f"reproduce_adaptation: error: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, StorageError) else 2
    laws = ("fekf", "ferls", "felms") if args.laws else ("fekf",)
    folders = {law: args.out if law == "fekf" else args.out / law for law in laws}
    logs, summaries, stopped, note = {}, {}, None, ""
    with StopSignals() as stop:
        for law in laws:
            try:
                summaries[law] = simulate(replace(cfg, adapt_law=law), folders[law], plant_params=plant,
                                          progress=not args.quiet)
                if summaries[law]["interrupted"]:
                    stopped = law
                    break
                logs[law] = read_log(folders[law] / "run.h5")
            except KeyboardInterrupt:  # before or after the run's loop: that run is left out as well
                stopped = law
                break
            except AvisError as exc:
                print(f"reproduce_adaptation: error: {law}: {exc}", file=sys.stderr)
                return 1 if isinstance(exc, StorageError) else 2
    if stopped is not None:
        later = laws[laws.index(stopped) + 1:]
        note = (f"INTERRUPTED by {stop.name or 'SIGINT'} during the '{stopped}' run: that run (its rows are in "
                f"{folders[stopped]}, marked interrupted) and the ones after it ({', '.join(later) or 'none'}) "
                "are not in these figures and tables.")
    if "fekf" not in logs:
        print(f"reproduce_adaptation: {note} No figure or table written.", file=sys.stderr)
        return stop.status
    log, summary = logs["fekf"], summaries["fekf"]
    true = StageFeedforward(plant).theta
    ratio = log["stage_theta"] / true
    t = log["t"]
    fig, ax = plt.subplots(figsize=(9, 5))
    for i, name in enumerate(NAMES):
        ax.plot(t, ratio[:, i], label=name)
    ax.axvline(args.start, color="grey", ls=":", label="adaptation on")
    ax.axhline(1.0, color="k", lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("estimate / plant's true value")
    ax.set_title("Stage feedforward parameters during adaptation (fig. 4.7)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "fig4_7_stage_parameters.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    ax.plot(t, log["stage_error"] * 1e9, lw=0.6)
    ax.axvline(args.start, color="grey", ls=":", label="adaptation on")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("stage error r - dx_m [nm]")
    ax.set_title("Stage error before and after adaptation (fig. 4.8)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "fig4_8_stage_error_adaptation.png", dpi=110)
    plt.close(fig)
    fs = log_fs_hz(log)
    n_after = len(t) - int(args.start * fs)  # samples after the adaptation start
    b0 = min(0.5, args.start / 2)  # past the reference's 0.32 s fade-in (from start / 2 for an earlier start)
    before = slice(int(b0 * fs), int(args.start * fs))
    after = slice(len(t) - min(int(1.0 * fs), n_after), len(t))
    window = slice(len(t) - min(int(args.window * fs), n_after), len(t))
    lines = ["| parameter | true | final | error |", "| --- | --- | --- | --- |"]
    for i, name in enumerate(NAMES):
        lines.append(f"| {name} | {true[i]:.5g} | {log['stage_theta'][-1, i]:.5g} | {100 * (ratio[-1, i] - 1):+.2f} % |")
    err_b = np.max(np.abs(log["stage_error"][before])) * 1e9
    err_a = np.max(np.abs(log["stage_error"][after])) * 1e9
    text = "\n".join(lines) + f"\n\nstage error max: {err_b:.1f} nm before adaptation ({b0:g} to {args.start:g} s), " \
                              f"{err_a:.1f} nm in the last {_span(after, fs)} s\n"
    if summary.get("adaptation_frozen"):
        text += f"\nadaptation frozen: {summary['adaptation_frozen']}\n"
    if "base_w_over_true" in summary:
        text += _base_figures(log, plant, args.out, before, window, fs)
        if summary.get("base_adaptation_frozen"):
            text += f"\nbase adaptation frozen: {summary['base_adaptation_frozen']}\n"
    (args.out / "final_errors.md").write_text(text)
    print(text)
    if args.laws:
        print(_compare_laws(cfg, args, logs, true, before, after, note if stopped else ""))
    if stopped is not None:
        print(f"reproduce_adaptation: {note}", file=sys.stderr)
        return stop.status
    return 0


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


def _span(sl: slice, fs: float) -> str:
    """The length of a window of samples in seconds, as printed in the tables."""
    return f"{(sl.stop - sl.start) / fs:g}"


def _compare_laws(cfg: SimulationConfig, args: argparse.Namespace, logs: dict, true: np.ndarray, before: slice,
                  after: slice, note: str = "") -> str:
    """The laws that ran in the same loop: laws_stage_parameters.png and laws.md; returns the markdown.

    ``note`` (the runs a signal left out) ends the table.
    """
    fig, axs = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    labels = {"fekf": "FeKF (Kalman)", "ferls": f"FeRLS (Q = 0, forgetting {cfg.rls_forgetting:g})",
              "felms": f"FeLMS (scaled NLMS, step {cfg.lms_step:g})"}
    styles = {"fekf": "-", "ferls": "--", "felms": "-"}
    for law, log in logs.items():
        for i, ax in enumerate(axs):
            ax.plot(log["t"], log["stage_theta"][:, i] / true[i], styles[law], label=labels[law])
    for i, ax in enumerate(axs):
        ax.axvline(args.start, color="grey", ls=":")
        ax.axhline(1.0, color="k", lw=0.5)
        ax.set_ylabel(f"{NAMES[i]} / true")
        ax.grid(True, alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("time [s]")
    fig.suptitle("Stage parameters by adaptation law (same loop, errors and regressors)")
    fig.tight_layout()
    fig.savefig(args.out / "laws_stage_parameters.png", dpi=110)
    plt.close(fig)
    lines = ["| law | " + " | ".join(f"{n} error" for n in NAMES)
             + f" | base filtered error power x, last {_span(after, log_fs_hz(logs['fekf']))} s / before |",
             "| --- |" + " --- |" * (len(NAMES) + 1)]
    for law, log in logs.items():
        err = " | ".join(f"{100 * (log['stage_theta'][-1, i] / true[i] - 1):+.2f} %" for i in range(len(NAMES)))
        ef = log["e_filt_base"][:, 0]
        drop = np.nanmean(ef[after] ** 2) / np.nanmean(ef[before] ** 2) if np.isfinite(ef).any() else float("nan")
        lines.append(f"| {law} | {err} | {drop:.3g} |")
    text = "\n".join(lines) + "\n" + (f"\n{note}\n" if note else "")
    (args.out / "laws.md").write_text(text)
    return text


def _base_figures(log: dict, plant, out: Path, before: slice, after: slice, fs: float) -> str:
    """Figures 4.9 and 4.10 and the base part of the table; returns its markdown."""
    from avis_mb.app.analysis import psd, harmonic_psd
    from controllers.feedforward import thesis_W
    from controllers.tuning import NOISE_SHAPING

    config = log["attrs"].get("config")  # N's pass band as the run had it
    band = (config or {}).get("base_band_hz") or (NOISE_SHAPING.f_low_hz, NOISE_SHAPING.f_high_hz)

    axes = AXES
    for name, key, unit, fig_no in (("filtered error", "e_filt_base", "V^2/Hz", "4_9"),
                                    ("unfiltered error (base acceleration)", "a_i_meas", "(m/s^2)^2/Hz or (rad/s^2)^2/Hz",
                                     "4_10")):
        fig, axs = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
        for i, ax in enumerate(axs.ravel()):
            shown = []
            for sl, label, color in ((before, "before adaptation", "tab:blue"), (after, "after adaptation", "tab:red")):
                f, p = psd(log[key][sl, i], fs, resolution_hz=2.0)
                ax.loglog(f[1:], p[1:], color=color, lw=0.8, label=label)
                shown.append(p[(f >= 1) & (f <= 2000)])
            shown = np.concatenate(shown)
            shown = shown[shown > 0]
            if shown.size:
                ax.set_ylim(shown.min() / 3, shown.max() * 3)  # the decades the curves span in view
            ax.axvspan(*band, color="0.9", zorder=0)
            ax.set_title(axes[i])
            ax.set_xlim(1, 2000)
            ax.grid(True, which="both", alpha=0.3)
            if i % 3 == 0:
                ax.set_ylabel(f"PSD [{unit}]")
            if i >= 3:
                ax.set_xlabel("frequency [Hz]")
        axs[0, 0].legend(fontsize=8)
        fig.suptitle(f"Base {name} before and after adaptation (fig. {fig_no.replace('_', '.')}); "
                     "grey: pass band of N")
        fig.tight_layout()
        fig.savefig(out / f"fig{fig_no}_{'filtered' if key == 'e_filt_base' else 'unfiltered'}_error_psd.png", dpi=110)
        plt.close(fig)
    ef = log["e_filt_base"]
    band_b = np.nanmean(ef[before] ** 2, axis=0)
    band_a = np.nanmean(ef[after] ** 2, axis=0)
    lines = ["", f"| base | before ({_span(before, fs)} s) | after (last {_span(after, fs)} s) |",
             "| --- | --- | --- |"]
    lines += [f"| filtered error power, {a} [V^2] | {b:.3g} | {c:.3g} |" for a, b, c in zip(axes, band_b, band_a)]
    n_min = int(8 * fs / 6.25)  # the harmonic PSD resolves f0 / 8
    if min(before.stop - before.start, after.stop - after.start) >= n_min:
        h_b, _ = harmonic_psd(log["a_i_true"][before, 0], fs, 6.25)
        h_a, _ = harmonic_psd(log["a_i_true"][after, 0], fs, 6.25)
        lines += [f"| PSD a_i,x at harmonic {k} [(m/s^2)^2/Hz] | {h_b[k]:.3g} | {h_a[k]:.3g} |" for k in (1, 3)]
    else:
        lines += ["", f"(no PSD of a_i,x at the harmonics: it needs {n_min / fs:g} s in both windows)"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
