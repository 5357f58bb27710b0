"""Reports of the thesis's studies: the figures and tables their scripts write, from a study's kept logs.

``scripts/reproduce_chapter4.py`` and ``scripts/reproduce_adaptation.py`` run their study
(``scripts/studies/chapter4.toml``, ``scripts/studies/adaptation_laws.toml``) through
:func:`avis_mb.app.study.run_study` with every run's log kept (``[study] keep_logs = "all"``), then
call :func:`chapter4_report` or :func:`adaptation_report` on those logs.  The compare_ff study's report
is :mod:`avis_mb.app.ff_compare`.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avis_mb.io.runlog import log_fs_hz  # noqa: E402
from avis_mb.model.coordinates import AXES  # noqa: E402

from .analysis import HARMONICS, harmonic_table, measurement_window, plot_chapter4, run_signals, stage_error_stats

__all__ = ["chapter4_report", "adaptation_report", "stopped_note"]

NAMES = ("m_eq", "m_eq d/m", "m_eq k/m")
"""The stage feedforward's parameters as the tables name them."""


def stopped_note(signal: str, stopped: str, later: Sequence[str], where: str, what: str = "run") -> str:
    """The line a report ends with when a signal stopped its study.

    Parameters
    ----------
    signal : str
        "SIGINT" or "SIGTERM".
    stopped : str
        The name of the run it stopped.
    later : sequence of str
        The runs that had not started.
    where : str
        Where the stopped run's rows are.
    what : str
        How the runs are called ("run").

    Returns
    -------
    str
    """
    return (f"INTERRUPTED by {signal} during '{stopped}': that {what} (its rows are in {where}, marked interrupted) "
            f"and the ones after it ({', '.join(later) or 'none'}) are not in this table.")


def chapter4_report(logs: Mapping[str, dict], out: str | Path, settle: float = 1.0, adapted_from: float | None = None,
                    note: str = "") -> tuple[str, list[Path]]:
    """Table 4.1 (``table_4_1.md``, ``table_4_1.csv``) and figures 4.4-4.8 of the chapter-4 study's runs.

    Each run is measured over its own window (:func:`avis_mb.app.analysis.measurement_window`): a run
    without adaptation from ``settle`` to its end, the adaptive run over its last quarter (not before
    switch-on + ``settle``) or from ``adapted_from``.  With a passive run the table gives each run's
    reduction against it.

    Parameters
    ----------
    logs : mapping
        Scenario -> its run log (:func:`avis_mb.io.runlog.read_log`), in the table's order.
    out : str or Path
        The folder the tables and figures go to.
    settle : float
        Start-up transient left out [s].
    adapted_from : float, optional
        Measure the adaptive run from this time on [s].
    note : str
        A paragraph that ends the markdown table (e.g. which run a signal stopped).

    Returns
    -------
    text : str
        The markdown table.
    figures : list of Path
        The figures written.
    """
    from avis_mb.io.runlog import log_fs_hz

    out = Path(out)
    windows = {name: measurement_window(log, settle, adapted_from) for name, log in logs.items()}
    text, rows = harmonic_table(logs, windows=windows)
    if "passive" in logs:
        ref = next(r for r in rows if r[0] == "passive")
        text += ("\n\nReduction against passive (passive PSD / run PSD at each harmonic, each over its window) [1]:"
                 "\n\n| run | " + " | ".join(f"h{k}" for k in HARMONICS) + " |\n| --- |" + " --- |" * len(HARMONICS))
        for row in rows:
            text += f"\n| {row[0]} | " + " | ".join(f"{p / v:.3g}" for p, v in zip(ref[1:], row[1:])) + " |"
    errors = {}
    for name, log in logs.items():
        e = run_signals(log)["stage_error"]
        errors[name] = stage_error_stats(e, windows[name][0]) if e is not None else (float("nan"), float("nan"))
    text += ("\n\nStage error r - dx_m over each run's window (the true displacement of the plant):\n\n"
             "| run | window | RMS [nm] | largest [nm] |\n| --- | --- | --- | --- |")
    for name, (rms, peak) in errors.items():
        text += f"\n| {name} | {windows[name][1]} | {rms * 1e9:.3g} | {peak * 1e9:.3g} |"
    if note:
        text += f"\n\n{note}"
    (out / "table_4_1.md").write_text(text + "\n")
    fs = {name: log_fs_hz(log) for name, log in logs.items()}
    with open(out / "table_4_1.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["run", "window_from [s]", "window_to [s]",
                    *[f"psd_a_i_x_h{k} [(m/s^2)^2/Hz]" for k in HARMONICS],
                    "stage_error_rms [nm]", "stage_error_max [nm]"])
        for row in rows:
            log, start = logs[row[0]], windows[row[0]][0]
            rms, peak = errors[row[0]]
            w.writerow([row[0], f"{start / fs[row[0]]:g}", f"{len(log['t']) / fs[row[0]]:g}", *row[1:],
                        rms * 1e9, peak * 1e9])
    return text, plot_chapter4(logs, out, settle, windows)


def adaptation_report(logs: Mapping[str, dict], summaries: Mapping[str, dict], plant, cfg, out: str | Path,
                      window_s: float = 5.0, laws: bool = False, note: str = "") -> str:
    """Figures 4.7-4.10, ``final_errors.md`` and (``laws``) ``laws_stage_parameters.png`` and ``laws.md``.

    From the FeKF run's log (and the other laws' logs, which ran with the same floor, noise and
    reference): the stage parameters over their true values, the stage error before and after the
    adaptation, the base's filtered and unfiltered error PSDs in the second before the adaptation
    starts and in the last ``window_s`` seconds, and the final errors.

    Parameters
    ----------
    logs : mapping
        Law ("fekf", "ferls", "felms") -> its run log; "fekf" is required.
    summaries : mapping
        Law -> its ``summary.json``.
    plant : AvisParameters
        The simulated plant's parameters (the true values).
    cfg : SimulationConfig
        The FeKF run's configuration (adaptation start, the laws' tunings).
    out : str or Path
        The folder the figures and tables go to.
    window_s : float
        Seconds at the end for the "after" PSDs [s].
    laws : bool
        Also compare the laws.
    note : str
        A line that ends ``laws.md`` (the runs a signal left out).

    Returns
    -------
    str
        ``final_errors.md``'s text, followed by ``laws.md``'s with ``laws``.
    """
    from avis_mb.io.runlog import log_fs_hz
    from controllers.feedforward import StageFeedforward

    out = Path(out)
    start = cfg.adapt_start_s
    log, summary = logs["fekf"], summaries["fekf"]
    true = StageFeedforward(plant).theta
    ratio = log["stage_theta"] / true
    t = log["t"]
    _fig_parameters(log, true, start, out / "fig4_7_stage_parameters.png")
    _fig_stage_error(log, start, out / "fig4_8_stage_error_adaptation.png")
    fs = log_fs_hz(log)
    n_after = len(t) - int(start * fs)  # samples after the adaptation start
    b0 = min(0.5, start / 2)  # past the reference's 0.32 s fade-in (from start / 2 for an earlier start)
    before = slice(int(b0 * fs), int(start * fs))
    after = slice(len(t) - min(int(1.0 * fs), n_after), len(t))
    window = slice(len(t) - min(int(window_s * fs), n_after), len(t))
    lines = ["| parameter | true | final | error |", "| --- | --- | --- | --- |"]
    for i, name in enumerate(NAMES):
        lines.append(f"| {name} | {true[i]:.5g} | {log['stage_theta'][-1, i]:.5g} | {100 * (ratio[-1, i] - 1):+.2f} % |")
    err_b = np.max(np.abs(log["stage_error"][before])) * 1e9
    err_a = np.max(np.abs(log["stage_error"][after])) * 1e9
    text = "\n".join(lines) + f"\n\nstage error max: {err_b:.1f} nm before adaptation ({b0:g} to {start:g} s), " \
                              f"{err_a:.1f} nm in the last {_span(after, fs)} s\n"
    if summary.get("adaptation_frozen"):
        text += f"\nadaptation frozen: {summary['adaptation_frozen']}\n"
    if "base_w_over_true" in summary:
        text += _base_figures(log, plant, out, before, window, fs)
        if summary.get("base_adaptation_frozen"):
            text += f"\nbase adaptation frozen: {summary['base_adaptation_frozen']}\n"
    (out / "final_errors.md").write_text(text)
    if laws:
        text += "\n" + _compare_laws(cfg, start, out, logs, true, before, after, note)
    return text


# ---------------------------------------------------------------------------------------------- adaptation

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


def _span(sl: slice, fs: float) -> str:
    """The length of a window of samples in seconds, as printed in the tables."""
    return f"{(sl.stop - sl.start) / fs:g}"


def _compare_laws(cfg, start: float, out: Path, logs: dict, true: np.ndarray, before: slice,
                  after: slice, note: str = "") -> str:
    """The laws that ran in the same loop: laws_stage_parameters.png and laws.md; returns the markdown.

    ``note`` (the runs a signal left out) ends the table.
    """
    _fig_laws(logs, true, start, out / "laws_stage_parameters.png", cfg.rls_forgetting, cfg.lms_step)
    lines = ["| law | " + " | ".join(f"{n} error" for n in NAMES)
             + f" | base filtered error power x, last {_span(after, log_fs_hz(logs['fekf']))} s / before |",
             "| --- |" + " --- |" * (len(NAMES) + 1)]
    for law, log in logs.items():
        err = " | ".join(f"{100 * (log['stage_theta'][-1, i] / true[i] - 1):+.2f} %" for i in range(len(NAMES)))
        ef = log["e_filt_base"][:, 0]
        drop = np.nanmean(ef[after] ** 2) / np.nanmean(ef[before] ** 2) if np.isfinite(ef).any() else float("nan")
        lines.append(f"| {law} | {err} | {drop:.3g} |")
    text = "\n".join(lines) + "\n" + (f"\n{note}\n" if note else "")
    (out / "laws.md").write_text(text)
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
