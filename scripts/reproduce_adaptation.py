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
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avis_mb.app.cli import parse_changes  # noqa: E402
from avis_mb.model.coordinates import AXES  # noqa: E402
from avis_mb.model.parameters import nominal_parameters  # noqa: E402
from avis_mb.io.runlog import log_fs_hz, read_log  # noqa: E402
from avis_mb.app.scenarios import SimulationConfig, simulate  # noqa: E402
from controllers.feedforward import StageFeedforward  # noqa: E402

NAMES = ("m_eq", "m_eq d/m", "m_eq k/m")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/adaptation"))
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--start", type=float, default=2.0, help="adaptation start [s]")
    parser.add_argument("--fraction", type=float, default=0.1, help="initial parameters / nominal")
    parser.add_argument("--window", type=float, default=5.0, help="seconds at the end for the 'after' PSDs")
    parser.add_argument("--no-base", action="store_true", help="adapt the stage feedforward only")
    parser.add_argument("--plant-param", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--laws", action="store_true", help="also run FeRLS and FeLMS and compare the laws")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    plant = nominal_parameters().with_values(parse_changes(args.plant_param)) if args.plant_param else nominal_parameters()
    cfg = SimulationConfig(scenario="adaptive", duration=args.duration, adapt_start_s=args.start,
                           adapt_fraction=args.fraction, adapt_base=not args.no_base)
    summary = simulate(cfg, args.out, plant_params=plant, progress=not args.quiet)
    log = read_log(args.out / "run.h5")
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
    before = slice(int(min(0.5, args.start / 2) * fs), int(args.start * fs))  # after the reference's fade-in
    after = slice(len(t) - int(1.0 * fs), len(t))
    lines = ["| parameter | true | final | error |", "| --- | --- | --- | --- |"]
    for i, name in enumerate(NAMES):
        lines.append(f"| {name} | {true[i]:.5g} | {log['stage_theta'][-1, i]:.5g} | {100 * (ratio[-1, i] - 1):+.2f} % |")
    err_b = np.max(np.abs(log["stage_error"][before])) * 1e9
    err_a = np.max(np.abs(log["stage_error"][after])) * 1e9
    text = "\n".join(lines) + f"\n\nstage error max: {err_b:.1f} nm in the second before adaptation, " \
                              f"{err_a:.1f} nm in the last second\n"
    if summary.get("adaptation_frozen"):
        text += f"\nadaptation frozen: {summary['adaptation_frozen']}\n"
    if "base_w_over_true" in summary:
        text += _base_figures(log, plant, args.out, before, slice(len(t) - int(args.window * fs), len(t)), fs)
        if summary.get("base_adaptation_frozen"):
            text += f"\nbase adaptation frozen: {summary['base_adaptation_frozen']}\n"
    (args.out / "final_errors.md").write_text(text)
    print(text)
    if args.laws:
        print(_compare_laws(cfg, plant, args, {"fekf": log}, true, before))
    return 0


def _compare_laws(cfg: SimulationConfig, plant, args, logs: dict, true: np.ndarray, before: slice) -> str:
    """The baselines in the same loop: laws_stage_parameters.png and laws.md; returns the markdown."""
    from dataclasses import replace

    for law in ("ferls", "felms"):
        simulate(replace(cfg, adapt_law=law), args.out / law, plant_params=plant, progress=not args.quiet)
        logs[law] = read_log(args.out / law / "run.h5")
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
    lines = ["| law | " + " | ".join(f"{n} error" for n in NAMES) + " | base filtered error power x, last s / before |",
             "| --- |" + " --- |" * (len(NAMES) + 1)]
    for law, log in logs.items():
        err = " | ".join(f"{100 * (log['stage_theta'][-1, i] / true[i] - 1):+.2f} %" for i in range(len(NAMES)))
        ef = log["e_filt_base"][:, 0]
        last_s = int(round(log_fs_hz(log)))  # the last second
        drop = np.nanmean(ef[-last_s:] ** 2) / np.nanmean(ef[before] ** 2) if np.isfinite(ef).any() else float("nan")
        lines.append(f"| {law} | {err} | {drop:.3g} |")
    text = "\n".join(lines) + "\n"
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
    lines = ["", "| base | before | after |", "| --- | --- | --- |"]
    lines += [f"| filtered error power, {a} [V^2] | {b:.3g} | {c:.3g} |" for a, b, c in zip(axes, band_b, band_a)]
    n_min = int(8 * fs / 6.25)  # the harmonic PSD resolves f0 / 8
    if min(before.stop - before.start, after.stop - after.start) >= n_min:
        h_b, _ = harmonic_psd(log["a_i_true"][before, 0], fs, 6.25)
        h_a, _ = harmonic_psd(log["a_i_true"][after, 0], fs, 6.25)
        lines += [f"| PSD a_i,x at harmonic {k} [(m/s^2)^2/Hz] | {h_b[k]:.3g} | {h_a[k]:.3g} |" for k in (1, 3)]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
