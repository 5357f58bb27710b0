"""Figures of identified paths like the thesis's 5.4 (stage, P2,m) and 5.3 (base, P2,i): FRF, fit and coherence."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avis_mb.model.coordinates import AXES  # noqa: E402

from .fit import BaseFit, StageFit  # noqa: E402
from .frf import FRF  # noqa: E402

__all__ = ["plot_stage", "plot_base"]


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
    ax[0].loglog(f, np.abs(model), "r", lw=1, label=(f"fit: m_eq {fit.m_eq:.4g} A s^2/m, d {fit.d_eq:.3g} A s/m, "
                                                     f"k {fit.k_eq:.4g} A/m, delay {fit.delay_samples} samples"))
    ax[0].set_ylabel("|P2,m| [m/A]")
    ax[0].legend(fontsize=8)
    ax[1].semilogx(f, np.degrees(np.unwrap(np.angle(H))), ".", ms=2)
    ax[1].semilogx(f, np.degrees(np.unwrap(np.angle(model))), "r", lw=1)
    ax[1].set_ylabel("phase [deg]")
    ax[2].semilogx(f, frf.coherence[:, 0, 0], "k.", ms=2)
    ax[2].set_ylim(0, 1.05)
    ax[2].set_ylabel("coherence")
    ax[2].set_xlabel("frequency [Hz]")
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    fig.suptitle("Stage secondary path, current to encoder (cf. thesis fig. 5.4)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_base(frf: FRF, fit: BaseFit, fs_hz: float, path: Path, true: np.ndarray | None = None) -> Path:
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
        a0.set_title(AXES[i])
        a1.semilogx(f, np.degrees(np.angle(H)), ".", ms=1.5)
        a1.semilogx(f, np.degrees(np.angle(model[:, i, i])), "r", lw=1)
        a2.semilogx(f, frf.coherence[:, i, i], "k.", ms=1.5)
        a2.set_ylim(0, 1.05)
        a2.set_xlabel("frequency [Hz]")
        for a in (a0, a1, a2):
            a.grid(True, which="both", alpha=0.3)
    axs[0, 0].set_ylabel("|P2,i| [m/s^2 per V]")
    axs[1, 0].set_ylabel("phase [deg]")
    axs[2, 0].set_ylabel("coherence")
    axs[0, 0].legend(fontsize=7)
    fig.suptitle("Base secondary path, diagonal entries, VCM voltage to base acceleration (cf. thesis fig. 5.3)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
