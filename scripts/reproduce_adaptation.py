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
    _fig_parameters(log, true, args.start, args.out / "fig4_7_stage_parameters.png")
    _fig_stage_error(log, args.start, args.out / "fig4_8_stage_error_adaptation.png")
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


PARAMETER_WORDS = ("m_eq = m / k_f: stage mass over the VCM's force constant, the gain on r''",
                   "d_eq = m_eq d/m = d / k_f: damping over force constant, the gain on r'",
                   "k_eq = m_eq k/m = k / k_f: flexure stiffness over force constant, the gain on r")
"""The stage feedforward's parameters (the tables' m_eq, m_eq d/m, m_eq k/m) in words, for the figures."""
SHORT_WORDS = ("m_eq = m / k_f", "d_eq = m_eq d/m = d / k_f", "k_eq = m_eq k/m = k / k_f")
LINE_STYLES = ("-", "--", "-.")


def _switch_on_dip(t: np.ndarray, m_ratio: np.ndarray, start: float, f0_hz: float = 6.25) -> str:
    """A note on m_eq's dip to its bound 0 just after switch-on, from the run; "" if it does not dip.

    At the reference's fundamental r'' = -(2 pi f0)^2 r, so m_eq's regressor (r'') and k_eq's (r) are
    collinear: the first samples fix only k_eq - (2 pi f0)^2 m_eq, and m_eq is driven to its bound.
    """
    on = t >= start
    low = np.flatnonzero(on & (m_ratio < 0.01))
    if not len(low) or m_ratio[0] < 0.01:  # no dip, or a start at 0
        return ""
    back = np.flatnonzero(on & (t > t[low[-1]]) & (m_ratio >= m_ratio[0]))
    recovered = f", back above its start value after {1e3 * (t[back[0]] - start):.0f} ms" if len(back) else ""
    return (f"m_eq drops to its bound 0 within {1e3 * (t[low[0]] - start):.1f} ms of switch-on{recovered}: at the "
            f"reference's fundamental r'' = -(2 pi {f0_hz:g} Hz)$^2$ r, so m_eq's and k_eq's regressors are collinear "
            f"and the first samples fix only k_eq - (2 pi {f0_hz:g} Hz)$^2$ m_eq; the stage error does not grow "
            "(fig. 4.8)")


def _fig_parameters(log: dict, true: np.ndarray, start: float, path: Path) -> None:
    """Fig. 4.7: the stage feedforward's parameters over their true values, over time."""
    import textwrap

    t = log["t"]
    ratio = log["stage_theta"] / true
    fig, ax = plt.subplots(figsize=(10, 5.8))
    for i, words in enumerate(PARAMETER_WORDS):
        ax.plot(t, ratio[:, i], ls=LINE_STYLES[i], lw=1.3, label=f"{words}: {ratio[-1, i]:.4g} at {t[-1]:.3g} s")
    ax.axvline(start, color="grey", ls=":", label=f"adaptation switched on ({start:g} s)")
    ax.axhline(1.0, color="k", lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("estimate / the plant's true value [1]")
    ax.set_ylim(min(-0.05, ax.get_ylim()[0]), ax.get_ylim()[1])
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="center right", bbox_to_anchor=(1.0, 0.6))
    same = np.ptp(ratio[0]) < 1e-9 * max(1.0, abs(ratio[0, 0]))
    title = ["Stage feedforward parameters [m_eq, d_eq, k_eq] over the plant's true values during adaptation "
             "(thesis fig. 4.7)" + (f"; before switch-on all three sit at their start value {ratio[0, 0]:.3g} "
                                    "(their curves coincide, drawn dashed over solid)" if same else "")]
    dip = _switch_on_dip(t, ratio[:, 0], start)
    if dip:
        i_low = int(np.argmin(np.where(t >= start, ratio[:, 0], np.inf)))
        ax.annotate(textwrap.fill(dip, 80), xy=(t[i_low], ratio[i_low, 0]),
                    xytext=(start + 0.3 * (t[-1] - start), 0.12), fontsize=8, color="0.15", va="bottom",
                    bbox=dict(boxstyle="round", fc="white", ec="0.7", alpha=0.9),
                    arrowprops=dict(arrowstyle="->", color="0.3"))
    fig.suptitle("\n".join(textwrap.fill(x, 110) for x in title), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig_stage_error(log: dict, start: float, path: Path, f0_hz: float = 6.25) -> None:
    """Fig. 4.8: the stage error over the whole run, its peak per period (log axis) and the last periods."""
    t, e = log["t"], log["stage_error"] * 1e9
    fs = log_fs_hz(log)
    period = 1.0 / f0_hz
    fig = plt.figure(figsize=(13, 8))
    grid = fig.add_gridspec(2, 2, width_ratios=[3, 2])
    whole, peaks, zoom = fig.add_subplot(grid[0, :]), fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[1, 1])
    whole.plot(t, e, lw=0.6, color="tab:blue")
    whole.set_ylabel("r - x_m [nm]")
    whole.set_title("Whole run, linear axis (its scale is set by the error before adaptation)", fontsize=10)
    m = max(int(round(fs * period)), 1)
    k = len(e) // m
    peak = np.abs(e[:k * m]).reshape(k, m).max(axis=1)
    peaks.semilogy(t[:k * m].reshape(k, m)[:, 0], peak, color="tab:blue", lw=1.2, drawstyle="steps-post")
    peaks.set_ylabel(f"largest |r - x_m| per period ({period:.3g} s) [nm]")
    peaks.set_title("Peak per period of the reference, log axis", fontsize=10)
    zoom_from = max(t[-1] - 3 * period, start)
    z = t >= zoom_from
    zoom.plot(t[z], e[z], lw=0.9, color="tab:blue")
    zoom.axhline(0.0, color="0.6", lw=0.6)
    zoom.set_ylabel("r - x_m [nm]")
    zoom.set_title(f"Zoom: the last {t[-1] - zoom_from:.2g} s (after adaptation), linear axis", fontsize=10)
    for ax in (whole, peaks):
        ax.axvline(start, color="grey", ls=":", label=f"adaptation switched on ({start:g} s)")
        ax.axvspan(zoom_from, t[-1], color="0.85", alpha=0.6, lw=0, label="zoomed on the lower right")
    whole.legend(fontsize=8, loc="upper right")
    for ax in (whole, peaks, zoom):
        ax.set_xlabel("time [s]")
        ax.grid(True, which="major", alpha=0.3)
    fig.suptitle("Stage error r - x_m (the reference minus the stage's displacement on the base) before and after "
                 "adaptation (thesis fig. 4.8)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    _fig_laws(logs, true, args.start, args.out / "laws_stage_parameters.png", cfg.rls_forgetting, cfg.lms_step)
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


LAWS_RTOL = 0.01
"""Laws' parameter curves closer than this (over the panel's largest value) are drawn as coinciding: on these
linear panels of height about 1 it is about two pixels."""


def _fig_laws(logs: dict, true: np.ndarray, start: float, path: Path, forgetting: float, step: float) -> None:
    """The stage parameters over their true values per adaptation law: laws_stage_parameters.png."""
    import textwrap

    from avis_mb.app.analysis import coincidence_note, coincidence_ranks, coincident_groups, draw_curve

    labels = {"fekf": "FeKF (Kalman)", "ferls": f"FeRLS (Q = 0, forgetting {forgetting:g})",
              "felms": f"FeLMS (scaled NLMS, step {step:g})"}
    names = list(logs)
    same_length = len({len(log["t"]) for log in logs.values()}) == 1
    panels = [{n: log["stage_theta"][:, i] / true[i] for n, log in logs.items()} if same_length else {}
              for i in range(len(NAMES))]
    groups = [coincident_groups(p, rtol=LAWS_RTOL, pointwise=False) for p in panels]
    ranks = coincidence_ranks(names, groups)
    members = {n for gs in groups for g in gs for n in g}
    note = coincidence_note([[[labels[n].split(" (")[0] for n in g] for g in gs] for gs in groups],
                            [w.split(":")[0] for w in SHORT_WORDS], "the whole run", LAWS_RTOL)
    fig, axs = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    colours = {"fekf": "C0", "ferls": "C1", "felms": "C2"}
    for law, log in logs.items():
        k = slice(None, None, max(1, len(log["t"]) // 6000))
        for i, ax in enumerate(axs):
            draw_curve(ax, log["t"][k], (log["stage_theta"][:, i] / true[i])[k], ranks[law], law in members,
                       log_x=False, lw=1.3, color=colours.get(law, "C3"), label=labels[law] if i == 0 else None)
    for i, ax in enumerate(axs):
        ax.axvline(start, color="grey", ls=":", label=f"adaptation switched on ({start:g} s)" if i == 0 else None)
        ax.axhline(1.0, color="k", lw=0.5)
        ax.set_ylabel(f"{SHORT_WORDS[i].split(' =')[0]} estimate / true [1]")
        ax.set_title(PARAMETER_WORDS[i], fontsize=9)
        ax.grid(True, alpha=0.3)
    axs[0].legend(fontsize=8, loc="center right")
    axs[-1].set_xlabel("time [s]")
    dip = _switch_on_dip(logs["fekf"]["t"], logs["fekf"]["stage_theta"][:, 0] / true[0], start) if "fekf" in logs else ""
    lines = ["Stage feedforward parameters over the plant's true values per adaptation law (the same loop: the "
             "same errors and regressors); before switch-on all laws hold the start values (their curves coincide there)", note, ("FeKF: " + dip.replace("$^2$", "^2")) if dip else ""]
    fig.suptitle("\n".join(textwrap.fill(x, 125) for x in lines if x), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _base_figures(log: dict, plant, out: Path, before: slice, after: slice, fs: float) -> str:
    """Figures 4.9 and 4.10 and the base part of the table; returns its markdown."""
    from avis_mb.app.analysis import psd, harmonic_psd
    from controllers.feedforward import thesis_W
    from controllers.tuning import NOISE_SHAPING

    config = log["attrs"].get("config")  # N's pass band as the run had it
    band = (config or {}).get("base_band_hz") or (NOISE_SHAPING.f_low_hz, NOISE_SHAPING.f_high_hz)

    import textwrap

    from avis_mb.app.analysis import axis_name

    axes = AXES
    windows = (f"before adaptation ({before.start / fs:g}-{before.stop / fs:g} s)",
               f"after adaptation (last {_span(after, fs)} s)")
    for name, key, fig_no in (("adaptation's filtered error N[V - P2^-1 a_i] - (N psi)^T w_hat ((3.46) on the current gains), in volts",
                               "e_filt_base", "4_9"),
                              ("unfiltered error: the measured base acceleration a_i", "a_i_meas", "4_10")):
        fig, axs = plt.subplots(2, 3, figsize=(13, 7.4), sharex=True)
        for i, ax in enumerate(axs.ravel()):
            shown = []
            for sl, label, color in ((before, windows[0], "tab:blue"), (after, windows[1], "tab:red")):
                f, p = psd(log[key][sl, i], fs, resolution_hz=2.0)
                ax.loglog(f[1:], p[1:], color=color, lw=0.8, label=label)
                shown.append(p[(f >= 1) & (f <= 2000)])
            shown = np.concatenate(shown)
            shown = shown[shown > 0]
            if shown.size:
                ax.set_ylim(shown.min() / 3, shown.max() * 3)  # the decades the curves span in view
            ax.axvspan(*band, color="0.9", zorder=0)
            rot = axes[i].startswith("theta_")
            ax.set_title(f"{axis_name(axes[i])}: " + (f"rotation about {axes[i][-1]}" if rot else f"along {axes[i]}"),
                         fontsize=10)
            ax.set_xlim(1, 2000)
            ax.grid(True, which="both", alpha=0.3)
            unit = "V$^2$/Hz" if key == "e_filt_base" else ("(rad/s$^2$)$^2$/Hz" if rot else "(m/s$^2$)$^2$/Hz")
            ax.set_ylabel(f"PSD [{unit}]")
            if i >= 3:
                ax.set_xlabel("frequency [Hz]")
        axs[0, 0].legend(fontsize=8)
        fig.suptitle(textwrap.fill(f"Base {name}, before and after adaptation, per axis (thesis fig. "
                                   f"{fig_no.replace('_', '.')}); Welch, Hann, resolution 2 Hz; grey: the pass band "
                                   f"of the noise shaping N ({band[0]:g}-{band[1]:g} Hz)", 140), fontsize=10)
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
