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

__all__ = ["settled_start", "psd", "StreamingWelch", "harmonic_psd", "line_prominence", "harmonic_table", "plot_chapter4", "plot_identifiability",
           "HARMONICS"]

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


class StreamingWelch:
    """Welch's PSD (Hann window, 50 % overlap, mean removed per segment) of a signal fed in pieces.

    Equal to :func:`psd` (``scipy.signal.welch``) of the whole signal, with memory of one segment:
    a run of any length is summarised from its log in chunks.

    Parameters
    ----------
    fs_hz : float
        Sample rate [Hz].
    nperseg : int
        Samples per segment (resolution ``fs_hz / nperseg`` [Hz]), even.
    width : int, optional
        Columns of the signal (default 1).
    """

    def __init__(self, fs_hz: float, nperseg: int, width: int = 1) -> None:
        if nperseg < 2 or nperseg % 2:
            raise ValueError(f"StreamingWelch: nperseg must be even and >= 2, got {nperseg}")
        self.fs_hz, self.nperseg, self.step = float(fs_hz), int(nperseg), int(nperseg) - int(nperseg) // 2
        self._win = sig.get_window("hann", self.nperseg)
        self._tail = np.zeros((0, width))
        self._sum = np.zeros((self.nperseg // 2 + 1, width))
        self.segments = 0

    def update(self, x: Array) -> None:
        """Feed the next samples.

        Parameters
        ----------
        x : ndarray, shape (n,) or (n, width)
            The signal's next samples [unit].
        """
        x = np.asarray(x, dtype=float).reshape(len(x), -1)
        buf = np.concatenate([self._tail, x]) if len(self._tail) else x
        n, i = self.nperseg, 0
        while i + n <= len(buf):
            seg = buf[i:i + n]
            spec = np.fft.rfft((seg - seg.mean(axis=0)) * self._win[:, None], axis=0)
            self._sum += spec.real**2 + spec.imag**2
            self.segments += 1
            i += self.step
        self._tail = buf[i:].copy()

    def result(self) -> tuple[Array, Array]:
        """Frequencies [Hz] and the PSD [unit^2/Hz] of the samples fed so far (one-sided).

        Returns
        -------
        f : ndarray, shape (nperseg // 2 + 1,)
        p : ndarray, shape (nperseg // 2 + 1, width)

        Raises
        ------
        ValueError
            Fewer samples than one segment.
        """
        if self.segments == 0:
            raise ValueError(f"StreamingWelch: fewer than one segment ({self.nperseg} samples) fed")
        p = self._sum / (self.segments * self.fs_hz * np.sum(self._win**2))
        p[1:-1] *= 2  # one-sided; DC and Nyquist (even nperseg) once
        return np.fft.rfftfreq(self.nperseg, 1.0 / self.fs_hz), p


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


def line_prominence(x: Array, fs_hz: float, f0_hz: float = 6.25, bins_per_f0: int = 16,
                    near: tuple[int, int] = (3, 10)) -> tuple[Array, float]:
    """How far a spectral line at ``f0_hz`` stands above the noise floor around it, per column.

    The Welch PSD (Hann, 50 % overlap, resolution ``f0_hz / bins_per_f0``) at ``f0_hz`` over the
    median of the PSD in the bins ``near[0]`` to ``near[1]`` away on either side (the line's own
    Hann leakage, one bin either side, left out; by default 2.3-5.1 and 7.4-10.2 Hz around
    6.25 Hz).  About 1 where there is no line; a sine of amplitude A in white noise of density S
    gives 1 + A^2 / (2 S ENBW), ENBW = 1.5 bins.

    Parameters
    ----------
    x : ndarray, shape (N,) or (N, m)
        Signal(s), time along axis 0.
    fs_hz : float
        Sample rate [Hz].
    f0_hz : float, optional
        Frequency of the line [Hz] (default the reference's fundamental, 6.25 Hz).
    bins_per_f0 : int, optional
        Resolution: ``f0_hz / bins_per_f0`` [Hz], so the line falls on a bin.
    near : (int, int), optional
        Nearest and farthest bin, counted from the line's, of the noise floor's estimate.

    Returns
    -------
    ratio : ndarray, shape (m,) or ()
        PSD at ``f0_hz`` over the median PSD of its neighbourhood [1].
    df : float
        Bin spacing [Hz].

    Raises
    ------
    ValueError
        A signal shorter than one Welch segment, or a neighbourhood beyond the spectrum's ends.
    """
    nperseg = int(round(fs_hz * bins_per_f0 / f0_hz))
    if len(x) < nperseg:
        raise ValueError(f"line_prominence: {len(x)} samples, one segment at {f0_hz / bins_per_f0:g} Hz "
                         f"resolution needs {nperseg} ({nperseg / fs_hz:g} s)")
    f, p = psd(x, fs_hz, f0_hz / bins_per_f0)
    df = float(f[1] - f[0])
    k = int(round(f0_hz / df))
    lo, hi = near
    if not 1 <= lo <= hi or k - hi < 1 or k + hi >= len(f):
        raise ValueError(f"line_prominence: bins {lo}-{hi} around {f0_hz:g} Hz do not fit the spectrum "
                         f"(resolution {df:g} Hz, {len(f)} bins)")
    neighbours = np.r_[k - hi:k - lo + 1, k + lo:k + hi + 1]
    return p[k] / np.median(p[neighbours], axis=0), df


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


def _pretty(name: str) -> str:
    """A psi or axis name for a figure: theta_x -> θx, a_f,x -> a_f,x."""
    return name.replace("theta_", "\u03b8")


def plot_identifiability(sigma_ratio: Array, w_over_true: Array, path: str | Path, column_names: list[str],
                         weak: float, title: str = "") -> Path:
    """The identifiability of each adapted gain of W (6 x 22) as two maps, written as a PNG.

    Top: sigma now over sigma at switch-on per gain (0: the excitation pinned it down, 1: nothing
    learnt), the gains above ``weak`` framed as weakly excited.  Bottom: the gain over the plant's
    true value, on a colour scale centred at 1, with the same frames.  Each cell carries its value;
    the structural zeros of W (not adapted) are blank.

    Parameters
    ----------
    sigma_ratio : ndarray, shape (6, 22)
        sqrt(P_jj / P_jj(switch-on)) per gain [1]; NaN for gains without uncertainty.
    w_over_true : ndarray, shape (6, 22)
        Final W over the true W per gain [1]; NaN where the true gain is 0.
    path : str or Path
        The PNG to write (its folder must exist).
    column_names : list of str
        The 22 names of psi's entries (the columns of W).
    weak : float
        The sigma ratio above which a gain is reported as weakly excited [1].
    title : str, optional
        A first title line (the run: scenario, seed, time).

    Returns
    -------
    Path
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.colors as mcolors
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    ratio = np.asarray(sigma_ratio, dtype=float)
    w = np.asarray(w_over_true, dtype=float)
    rows, cols = ratio.shape
    framed = np.argwhere(ratio > weak)
    fig, axes = plt.subplots(2, 1, figsize=(15, 8.6))
    panels = (
        (ratio, plt.get_cmap("viridis").with_extremes(bad="white"),
         mcolors.Normalize(0.0, max(1.0, float(np.nanmax(ratio)) if np.isfinite(ratio).any() else 1.0)),
         "sigma now / sigma at switch-on [1]",
         "How far the excitation reached each gain: standard deviation now over that at switch-on "
         "(0 = pinned down by the data, 1 = nothing learnt)"),
        (w, plt.get_cmap("RdBu_r").with_extremes(bad="white", under="#08306b", over="#67000d"),
         mcolors.TwoSlopeNorm(vcenter=1.0, vmin=0.0, vmax=2.0),
         "W / W_true [1]",
         "Final gain over the plant's true gain (1 = exact)"),
    )
    for ax, (data, cmap, norm, unit, head) in zip(axes, panels):
        image = ax.imshow(np.ma.masked_invalid(data), cmap=cmap, norm=norm, aspect="auto")
        bar = fig.colorbar(image, ax=ax, fraction=0.03, pad=0.01, extend="both" if data is w else "neither")
        bar.set_label(unit)
        for i in range(rows):
            for j in range(cols):
                v = data[i, j]
                if v == v:
                    shade = cmap(norm(v))
                    light = 0.299 * shade[0] + 0.587 * shade[1] + 0.114 * shade[2] > 0.55
                    ax.text(j, i, f"{v:.2g}" if abs(v) < 10 else f"{v:.0f}", ha="center", va="center",
                            fontsize=7, color="black" if light else "white")
        for i, j in framed:
            ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="#e41a1c", lw=2.6))
        ax.set_xticks(range(cols), [_pretty(n) for n in column_names], rotation=60, ha="right", fontsize=8)
        ax.set_yticks(range(rows), [_pretty(a) for a in AXES], fontsize=9)
        ax.set_ylabel("base axis (row of W:\nits VCM voltage)")
        ax.set_title(head, fontsize=10)
        ax.set_xticks(np.arange(-0.5, cols), minor=True)
        ax.set_yticks(np.arange(-0.5, rows), minor=True)
        ax.grid(which="minor", color="0.85", lw=0.5)
        ax.tick_params(which="minor", length=0)
    axes[-1].set_xlabel("regressor entry psi_j (column of W): floor acceleration, velocity, position per "
                        "axis (a_f, v_f, q_f), stage reference derivatives r3 ... r0")
    frame = f"red frame: weakly excited (sigma ratio > {weak:g}, {len(framed)} of " \
            f"{int(np.isfinite(ratio).sum())} adapted gains); blank: structural zero of W, not adapted"
    fig.suptitle((title + "\n" if title else "") + "Identifiability of the base feedforward gains W (6 x 22); "
                 + frame, fontsize=11)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
