"""PSDs, the harmonic table (thesis table 4.1) and the chapter-4 figures from run logs.

Welch estimates use a Hann window with 50 % overlap and a resolution of
``f0 / 8`` (0.78125 Hz for the 6.25 Hz reference), so every harmonic of the
reference falls exactly on a bin.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
import scipy.signal as sig
from numpy.typing import NDArray

from avis_mb.io.runlog import log_fs_hz
from avis_mb.model.coordinates import AXES

__all__ = ["settled_start", "psd", "harmonic_psd", "harmonic_table", "plot_chapter4", "HARMONICS"]

Array = NDArray[np.float64]
HARMONICS = (1, 3, 5, 7, 9, 11, 13)
_UNITS = {a: ("m/s$^2$" if i < 3 else "rad/s$^2$") for i, a in enumerate(AXES)}


def settled_start(log: Mapping[str, Any], settle_s: float) -> int:
    """First sample after the start-up transient: ``settle_s`` in, if the run is at least twice as long.

    Parameters
    ----------
    log : mapping
        A run log as read by :func:`avis_mb.io.runlog.read_log`: ``t`` and its sample rate
        (:func:`avis_mb.io.runlog.log_fs_hz`) are used.
    settle_s : float
        Length of the transient to leave out [s].

    Returns
    -------
    int
        Index of the first sample to use: ``int(settle_s * fs)``, or 0 if the log has at most twice that many.
    """
    fs = log_fs_hz(log)
    start = int(settle_s * fs)
    return start if len(log["t"]) > 2 * start else 0


def psd(x: Array, fs_hz: float, resolution_hz: float = 0.78125) -> tuple[Array, Array]:
    """One-sided Welch PSD with a Hann window, 50 % overlap, bin spacing ``resolution_hz``.

    Returns frequencies [Hz] and the PSD [unit^2/Hz] along axis 0.

    Parameters
    ----------
    x : ndarray, shape (N,) or (N, m)
        Signal(s), time along axis 0 [unit, e.g. m/s^2].
    fs_hz : float
        Sample rate [Hz].
    resolution_hz : float, optional
        Bin spacing [Hz]: segments of ``round(fs_hz / resolution_hz)`` samples (at most N).

    Returns
    -------
    f : ndarray, shape (nperseg // 2 + 1,)
        Frequencies [Hz].
    p : ndarray, shape (nperseg // 2 + 1,) or (nperseg // 2 + 1, m)
        Power spectral density [unit^2/Hz].
    """
    nperseg = int(round(fs_hz / resolution_hz))
    nperseg = min(nperseg, len(x))
    return sig.welch(x, fs_hz, window="hann", nperseg=nperseg, noverlap=nperseg // 2, axis=0)


def harmonic_psd(x: Array, fs_hz: float, f0_hz: float = 6.25,
                 harmonics: tuple[int, ...] = HARMONICS) -> tuple[dict[int, float], float]:
    """PSD values of ``x`` at the harmonics k f0 (thesis table 4.1) and the resolution used [Hz].

    The Welch resolution is ``f0_hz / 8``, so each harmonic falls on a bin.

    Parameters
    ----------
    x : ndarray, shape (N,)
        Signal [unit, e.g. m/s^2].
    fs_hz : float
        Sample rate [Hz].
    f0_hz : float, optional
        Fundamental, the reference's frequency [Hz].
    harmonics : tuple of int, optional
        Harmonic numbers k (default the odd ones 1 to 13).

    Returns
    -------
    values : dict of int to float
        PSD at k f0 for each k [unit^2/Hz].
    df : float
        Bin spacing of the estimate [Hz].
    """
    res = f0_hz / 8
    f, p = psd(x, fs_hz, res)
    df = f[1] - f[0]
    return {k: float(p[int(round(k * f0_hz / df))]) for k in harmonics}, float(df)


def harmonic_table(logs: Mapping[str, Mapping[str, Any]], f0_hz: float = 6.25, signal: str = "a_i_true",
                   axis: int = 0, settle_s: float = 1.0) -> tuple[str, list[list[Any]]]:
    """Table 4.1 for a set of runs: markdown text and rows (run, PSD at each odd harmonic).

    The first ``settle_s`` seconds of each run are left out (if the run is long enough).

    Parameters
    ----------
    logs : mapping of str to mapping
        Run logs (as read by :func:`avis_mb.io.runlog.read_log`) by run name.
    f0_hz : float, optional
        Fundamental, the reference's frequency [Hz].
    signal : str, optional
        Logged channel, shape (N, 6) (default the true base acceleration ``a_i_true`` [m/s^2, rad/s^2]).
    axis : int, optional
        Column of ``signal``, an index into ``AXES`` (0: x).
    settle_s : float, optional
        Start-up transient left out [s], see :func:`settled_start`.

    Returns
    -------
    text : str
        Markdown table with a caption naming signal, unit and resolution.
    rows : list of list
        Per run: name, then the PSD at each of ``HARMONICS`` [unit^2/Hz].
    """
    rows = []
    res = None
    for name, log in logs.items():
        fs = log_fs_hz(log)
        start = settled_start(log, settle_s)
        vals, res = harmonic_psd(log[signal][start:, axis], fs, f0_hz)
        rows.append([name, *[vals[k] for k in HARMONICS]])
    head = "| run | " + " | ".join(f"{k} ({k * f0_hz:g} Hz)" for k in HARMONICS) + " |"
    lines = [f"PSD of {signal}[{AXES[axis]}] at the odd harmonics of {f0_hz:g} Hz "
             f"[({_UNITS[AXES[axis]].replace('$', '')})^2/Hz], Welch, Hann, resolution {res:g} Hz", "",
             head, "| --- |" + " --- |" * len(HARMONICS)]
    for row in rows:
        lines.append(f"| {row[0]} | " + " | ".join(f"{v:.3g}" for v in row[1:]) + " |")
    return "\n".join(lines), rows


def plot_chapter4(logs: Mapping[str, Mapping[str, Any]], out_dir: str | Path, settle_s: float = 1.0) -> list[Path]:
    """The chapter-4 figures of a set of runs as PNGs in ``out_dir``.

    Figures 4.4 (PSD of a_i, 6 axes), 4.5 (x, 5-500 Hz), 4.6 (cumulative PSD of a_i,x) and
    4.8 (stage error over time) as PNGs in ``out_dir``; returns their paths.

    Parameters
    ----------
    logs : mapping of str to mapping
        Run logs by run name (one curve each); ``t``, ``a_i_true`` and ``stage_error`` are used.
    out_dir : str or Path
        Folder for the figures (created if missing).
    settle_s : float, optional
        Start-up transient left out of the spectra [s], see :func:`settled_start`.

    Returns
    -------
    list of Path
        The four PNG files, in the order of the figures.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spectra = {}
    for name, log in logs.items():
        fs = log_fs_hz(log)
        start = settled_start(log, settle_s)
        spectra[name] = psd(log["a_i_true"][start:], fs)
    paths = []

    fig, axes = plt.subplots(3, 2, figsize=(11, 10), sharex=True)
    for i, ax in enumerate(axes.T.ravel()):
        for name, (f, p) in spectra.items():
            ax.loglog(f[1:], p[1:, i], label=name, lw=0.8)
        ax.set_title(f"a_i,{AXES[i]}")
        ax.set_ylabel(f"PSD [({_UNITS[AXES[i]]})$^2$/Hz]")
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("PSD of the base acceleration a_i (fig. 4.4)")
    fig.tight_layout()
    paths.append(out / "fig4_4_psd_a_i.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 5))
    for name, (f, p) in spectra.items():
        m = (f >= 5) & (f <= 500)
        ax.loglog(f[m], p[m, 0], label=name, lw=0.9)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD of a_i,x [(m/s$^2$)$^2$/Hz]")
    ax.set_title("PSD of a_i,x, 5-500 Hz (fig. 4.5)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    paths.append(out / "fig4_5_psd_a_ix_zoom.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 5))
    for name, (f, p) in spectra.items():
        m = f <= 500
        cum = np.cumsum(p[m, 0]) * (f[1] - f[0])
        ax.semilogx(f[m][1:], cum[1:], label=name)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("cumulative PSD of a_i,x [(m/s$^2$)$^2$]")
    ax.set_title("Cumulative PSD of a_i,x up to 500 Hz (fig. 4.6)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    paths.append(out / "fig4_6_cumulative_psd_a_ix.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(10, 4.5))
    for name, log in logs.items():
        ax.plot(log["t"], log["stage_error"] * 1e9, label=name, lw=0.7)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("stage error r - dx_m [nm]")
    ax.set_title("Stage error over time (fig. 4.8)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    paths.append(out / "fig4_8_stage_error.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
