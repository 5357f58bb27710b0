"""Figures of identified paths like the thesis's 5.2 (legs, local frames), 5.3 (base, P2,i) and 5.4 (stage, P2,m).

FRF, fit and coherence; the coherence of a 6x6 FRF gets a figure of its own.  A figure that cannot
be written (a read-only folder, a full disk) raises :class:`avis_mb.io.runlog.StorageError` naming
the file and the cause, and leaves no partial file.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import textwrap  # noqa: E402

import numpy as np  # noqa: E402

from avis_mb.io.runlog import StorageError  # noqa: E402
from avis_mb.model.coordinates import AXES  # noqa: E402

from .fit import BaseFit, StageFit  # noqa: E402
from .frf import FRF  # noqa: E402

__all__ = ["plot_stage", "plot_base", "plot_local", "plot_coherence"]


def _save(fig: plt.Figure, path: Path, dpi: int) -> Path:
    """Write ``fig`` as a PNG and close it; a file that cannot be written is one :class:`StorageError`."""
    try:
        fig.savefig(path, dpi=dpi)
    except OSError as exc:
        with contextlib.suppress(OSError):  # no half-written figure left behind
            Path(path).unlink(missing_ok=True)
        raise StorageError(f"{path}: cannot write the figure ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)
    return Path(path)


def _phases(measured: np.ndarray, model: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unwrapped phases [deg] along frequency of a measured FRF and its fit, the measured one moved by whole
    turns onto the fit's branch (a first line far off in phase would otherwise shift it by 360 deg)."""
    fit = np.degrees(np.unwrap(np.angle(model)))
    meas = np.degrees(np.unwrap(np.angle(measured)))
    ok = np.isfinite(meas) & np.isfinite(fit)
    if ok.any():
        meas = meas - 360.0 * np.round(np.median(meas[ok] - fit[ok]) / 360.0)
    return meas, fit


def _unit(axis: str) -> str:
    """The base FRF's unit on an axis: (m/s^2)/V along x, y, z, (rad/s^2)/V about them."""
    return "(rad/s$^2$)/V" if axis.startswith("theta") else "(m/s$^2$)/V"


def _name(axis: str) -> str:
    """theta_x -> θx."""
    return axis.replace("theta_", "\u03b8")


def plot_stage(frf: FRF, fit: StageFit, fs_hz: float, path: Path) -> Path:
    """Magnitude, phase and coherence of the stage FRF (current -> encoder) with the fit of (3.20).

    Parameters
    ----------
    frf : FRF
        Stage FRF; entry (0, 0) [m/A] is drawn.
    fit : StageFit
        The fit, drawn at the FRF's frequencies.
    fs_hz : float
        Sample rate of the fit's hold and delay [Hz].
    path : Path
        Image file to write (format from its suffix, e.g. PNG).

    Returns
    -------
    Path
        ``path``.
    """
    f, H = frf.f_hz, frf.H[:, 0, 0]
    model = fit.model(f, fs_hz)
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]})
    ax[0].loglog(f, np.abs(H), ".", ms=2, label="measured (multisine, exact bins)")
    ax[0].loglog(f, np.abs(model), "r", lw=1, label=(
        "fit of (3.20), 1 / (m_eq s^2 + d_eq s + k_eq) with the DAC's hold and a delay:\n"
        f"equivalent mass m_eq = m / k_f = {fit.m_eq:.4g} A s^2/m, damping d_eq = d / k_f = {fit.d_eq:.3g} A s/m,\n"
        f"stiffness k_eq = k / k_f = {fit.k_eq:.4g} A/m, delay {fit.delay_samples} samples "
        f"({fit.delay_samples / fs_hz * 1e6:.0f} us)"))
    ax[0].set_ylabel("|P2,m| [m/A]")
    ax[0].legend(fontsize=8)
    meas, fitted = _phases(H, model)
    ax[1].semilogx(f, meas, ".", ms=2, label="measured")
    ax[1].semilogx(f, fitted, "r", lw=1, label="fit")
    ax[1].set_ylabel("phase of P2,m [deg]\n(unwrapped)")
    ax[2].semilogx(f, frf.coherence[:, 0, 0], "k.", ms=2)
    ax[2].set_ylim(0, 1.05)
    ax[2].set_ylabel("coherence [1]")
    ax[2].set_xlabel("frequency [Hz]")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle("Stage secondary path P2,m: stage current [A] to encoder [m] (cf. thesis fig. 5.4)")
    fig.tight_layout()
    return _save(fig, path, 110)


def plot_base(frf: FRF, fit: BaseFit, fs_hz: float, path: Path, true: np.ndarray | None = None,
              holds_hz: list[float] | None = None, fit_band_hz: tuple[float, float] | None = None,
              title: str | None = None) -> Path:
    """The six diagonal entries of the base FRF (voltage -> acceleration) with the fit of (3.24)-(3.26).

    Parameters
    ----------
    frf : FRF
        Base FRF (F, 6, 6) [(m/s^2)/V, (rad/s^2)/V]; its diagonal is drawn.
    fit : BaseFit
        The fit, drawn at the FRF's frequencies.
    fs_hz : float
        Sample rate of the fit's hold and delay [Hz].
    path : Path
        Image file to write (format from its suffix, e.g. PNG).
    true : ndarray of complex, shape (F, 6, 6), optional
        A reference P2,i at the same frequencies, e.g. :func:`~identification.experiment.true_base_p2`,
        drawn dashed in the magnitude plots.
    holds_hz : list of float, optional
        Per axis, where the fit stops holding (:func:`identification.fit.fit_validity`) [Hz]: a
        vertical line.
    fit_band_hz : (float, float), optional
        The fitted band [Hz], shaded.
    title : str, optional
        The figure's title instead of the default.

    Returns
    -------
    Path
        ``path``.
    """
    f = frf.f_hz
    model = fit.model(f, fs_hz)
    fig, axs = plt.subplots(3, 6, figsize=(18, 8), sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]})
    for i in range(6):
        H = frf.H[:, i, i]
        a0, a1, a2 = axs[0, i], axs[1, i], axs[2, i]
        a0.loglog(f, np.abs(H), ".", ms=1.5, label="measured")
        a0.loglog(f, np.abs(model[:, i, i]), "r", lw=1, label="fit (3.24)")
        if true is not None:
            a0.loglog(f, np.abs(true[:, i, i]), "k--", lw=0.8, label="linearised model")
        a0.set_title(f"axis {_name(AXES[i])}")
        meas, fitted = _phases(H, model[:, i, i])
        a1.semilogx(f, meas, ".", ms=1.5)
        a1.semilogx(f, fitted, "r", lw=1)
        a2.semilogx(f, frf.coherence[:, i, i], "k.", ms=1.5)
        a2.set_ylim(0, 1.05)
        a2.set_xlabel("frequency [Hz]")
        a0.set_ylabel(f"|P2,i {_name(AXES[i])}| [{_unit(AXES[i])}]")
        a1.set_ylabel("phase [deg], unwrapped")
        a2.set_ylabel("coherence [1]")
        for a in (a0, a1, a2):
            a.grid(True, which="both", alpha=0.3)
            if fit_band_hz is not None:
                a.axvspan(*fit_band_hz, color="tab:green", alpha=0.07, lw=0)
            if holds_hz is not None and holds_hz[i] is not None:
                a.axvline(holds_hz[i], color="tab:purple", ls=":", lw=1.2)
        if holds_hz is not None and holds_hz[i] is not None:
            a0.set_title(f"{_name(AXES[i])}: fit holds to {holds_hz[i]:.0f} Hz")
    axs[0, 0].legend(fontsize=7)
    fig.suptitle(textwrap.fill(title or "Base secondary path P2,i, diagonal entries: VCM voltage of an axis [V] to "
                 "the base acceleration along or about it [m/s^2, rad/s^2] (cf. thesis fig. 5.3)"
                 + ("; shaded: fitted band, dotted: where the fit stops holding" if holds_hz is not None else ""), 150))
    fig.tight_layout()
    return _save(fig, path, 100)


def plot_local(frf: FRF, path: Path, true: np.ndarray | None = None, title: str | None = None) -> Path:
    """All 36 entries of a 6x6 FRF in magnitude (thesis fig. 5.2: P2 from each leg to each leg's sensor).

    Parameters
    ----------
    frf : FRF
        The FRF (F, 6, 6); row i is output i, column j input j (their names label the panels).
    path : Path
        Image file to write.
    true : ndarray of complex, shape (F, 6, 6), optional
        A reference at the same frequencies, drawn as a line.
    title : str, optional
        The figure's title.

    Returns
    -------
    Path
        ``path``.
    """
    f = frf.f_hz
    fig, axs = plt.subplots(6, 6, figsize=(18, 14), sharex=True, sharey=True)
    for i in range(6):
        for j in range(6):
            a = axs[i, j]
            a.loglog(f, np.abs(frf.H[:, i, j]), ".", ms=1, color="tab:blue" if i == j else "tab:gray")
            if true is not None:
                a.loglog(f, np.abs(true[:, i, j]), "k-", lw=0.6)
            a.grid(True, which="major", alpha=0.3)
            if i == 0:
                a.set_title(frf.inputs[j] if frf.inputs else f"input {j}", fontsize=9)
            if j == 0:
                a.set_ylabel((frf.outputs[i] if frf.outputs else f"output {i}") + "\n|H| [m/s^2 per V]", fontsize=8)
            if i == 5:
                a.set_xlabel("frequency [Hz]")
    fig.suptitle(textwrap.fill(title or "Secondary path in the legs' local frames: leg voltage (columns) to base reading along "
                 "each leg (rows); dots measured" + (", line: linearised plant" if true is not None else "")
                 + " (cf. thesis fig. 5.2)", 150))
    fig.tight_layout()
    return _save(fig, path, 90)


def plot_coherence(frf: FRF, path: Path, threshold: float = 0.9, fit_band_hz: tuple[float, float] | None = None,
                   title: str | None = None) -> Path:
    """The estimated coherence of every entry of a square FRF, one panel per entry.

    Parameters
    ----------
    frf : FRF
        The FRF whose ``coherence`` (F, n, n) is drawn; its names label the panels.
    path : Path
        Image file to write.
    threshold : float, optional
        The coherence below which lines are left out of the fit's check, drawn dashed.
    fit_band_hz : (float, float), optional
        The fitted band [Hz], shaded.
    title : str, optional
        The figure's title.

    Returns
    -------
    Path
        ``path``.
    """
    f = frf.f_hz
    n_out, n_in = frf.coherence.shape[1:]
    fig, axs = plt.subplots(n_out, n_in, figsize=(3 * n_in, 2.2 * n_out), sharex=True, sharey=True, squeeze=False)
    for i in range(n_out):
        for j in range(n_in):
            a = axs[i, j]
            c = frf.coherence[:, i, j]
            a.semilogx(f, c, ".", ms=1, color="tab:blue" if i == j else "tab:gray")
            a.axhline(threshold, color="tab:red", ls="--", lw=0.8)
            if fit_band_hz is not None:
                a.axvspan(*fit_band_hz, color="tab:green", alpha=0.08, lw=0)
            a.set_ylim(0, 1.05)
            a.grid(True, which="major", alpha=0.3)
            frac = float(np.mean(c >= threshold))
            a.text(0.02, 0.05, f"{100 * frac:.0f} % of lines >= {threshold:g}", transform=a.transAxes, fontsize=7)
            if i == 0:
                a.set_title(frf.inputs[j] if frf.inputs else f"input {j}", fontsize=9)
            if j == 0:
                a.set_ylabel((frf.outputs[i] if frf.outputs else f"output {i}") + "\ncoherence", fontsize=8)
            if i == n_out - 1:
                a.set_xlabel("frequency [Hz]")
    fig.suptitle(textwrap.fill(title or "Estimated coherence per entry (columns: excited input, rows: output): 1 - spread over "
                 f"periods / |mean|^2 at each multisine line; dashed {threshold:g}: lines below it are not used "
                 "to judge the fit" + ("; shaded: fitted band" if fit_band_hz is not None else ""), 150))
    fig.tight_layout()
    return _save(fig, path, 90)
