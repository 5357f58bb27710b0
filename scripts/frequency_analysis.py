"""Frequency-domain figures from the linearised model (thesis figures 2.2, 2.3, 3.4, 3.5, 3.6).

- ``fig3_4_stage_bode.png``: Bode of the nominal stage P_m and of the loop C_PID P_m with the
  I/O delay, margins marked;
- ``fig3_5_stage_nichols.png``: Nichols of the same loop;
- ``fig3_6_transmissibility.png``: base transmissibility (a_i / a_f, axis z and x) for passive,
  skyhook (FB), FB + feedforward with weak integrators, FB + feedforward with exact integrators,
  and FB + feedforward with 10 % parameter mismatch;
- ``fig3_6_compliance.png``: reference compliance (a_i / r'', axes x and theta_y) for the same.

Prints the stage margins.  An ``--out`` that cannot be created or written into is one line naming
it and the cause, exit status 1, before anything is computed; so is a figure that cannot be
written.

    python scripts/frequency_analysis.py --out out/frequency
"""

from __future__ import annotations

import argparse
import errno
import os
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avis_mb import AvisModel  # noqa: E402
from avis_mb.model.delays import IoDelays  # noqa: E402
from controllers.loop_analysis import base_responses, stage_loop, stage_margins  # noqa: E402


def mismatched(params, scale: float = 1.1):
    """The parameter set with every suspension, stage and VCM constant off by ``scale``."""
    raw = params.raw
    changes = {f"suspension.{k}": [v * scale for v in raw["suspension"][k]] for k in ("stiffness", "damping")}
    changes.update({"stage.mass": raw["stage"]["mass"] * scale, "vcm.resistance": raw["vcm"]["resistance"] * scale,
                    "vcm.inductance": raw["vcm"]["inductance"] * scale})
    return params.with_values(changes)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/frequency"))
    args = parser.parse_args(argv)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        if not os.access(args.out, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(args.out))
        return _figures(args.out)
    except OSError as exc:  # the folder, a figure (or the model's files): the path and the cause
        print(f"frequency_analysis: error: {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1


def _figures(out: Path) -> int:
    """Print the stage margins and write the figures into ``out``; returns the exit status."""
    model = AvisModel.default()
    p = model.params
    m = stage_margins(p)
    print(f"stage loop with {IoDelays.from_params(p).transport_samples} samples of delay at "
          f"{p.io.fs_hz:g} Hz: phase margin {m.phase_margin_deg:.1f} deg at {m.crossover_hz:.1f} Hz; gain margins "
          + ", ".join(f"{g:.2f} dB at {f:.1f} Hz" for g, f in zip(m.gain_margins_db, m.gain_margin_hz)))

    P, K, td = stage_loop(p)
    f = np.logspace(0, np.log10(4000), 3000)
    s = 2j * np.pi * f
    pm = P(s)
    loop = K(s) * pm * np.exp(-s * td)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    a1.loglog(f, np.abs(pm), label="P_m [m/A]")
    a1.loglog(f, np.abs(loop), label="C_PID P_m e^{-s T_d} [-]")
    a1.axhline(1.0, color="k", lw=0.5)
    a1.axvline(m.crossover_hz, color="grey", ls=":", label=f"crossover {m.crossover_hz:.0f} Hz")
    a1.set_ylabel("magnitude")
    a1.legend()
    a1.grid(True, which="both", alpha=0.3)
    a2.semilogx(f, np.degrees(np.unwrap(np.angle(pm))), label="P_m")
    a2.semilogx(f, np.degrees(np.unwrap(np.angle(loop))), label="C_PID P_m e^{-s T_d}")
    a2.axhline(-180, color="k", lw=0.5)
    a2.set_xlabel("frequency [Hz]")
    a2.set_ylabel("phase [deg]")
    a2.grid(True, which="both", alpha=0.3)
    a2.legend()
    fig.suptitle(f"Stage: Bode (fig. 3.4); PM {m.phase_margin_deg:.1f} deg, "
                 + ", ".join(f"GM {g:.1f} dB @ {fr:.0f} Hz" for g, fr in zip(m.gain_margins_db, m.gain_margin_hz)
                             if 20 < fr < 1000))
    fig.tight_layout()
    fig.savefig(out / "fig3_4_stage_bode.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 6))
    ph = np.degrees(np.unwrap(np.angle(loop)))
    ax.plot(ph, 20 * np.log10(np.abs(loop)))
    ax.plot([-180], [0], "r+", ms=14, label="critical point")
    ax.set_xlabel("open-loop phase [deg]")
    ax.set_ylabel("open-loop gain [dB]")
    ax.set_title("Stage loop C_PID P_m e^{-s T_d}: Nichols (fig. 3.5)")
    ax.set_xlim(-400, 0)
    ax.set_ylim(-60, 60)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig3_5_stage_nichols.png", dpi=110)
    plt.close(fig)

    fb = np.logspace(-0.5, np.log10(1000), 500)
    cases = {
        "passive": base_responses(model, fb),
        "FB": base_responses(model, fb, skyhook=True),
        "FB + FF (weak integrators)": base_responses(model, fb, skyhook=True, feedforward=True),
        "FB + FF (exact integrators)": base_responses(model, fb, skyhook=True, feedforward=True, weak_integrators=False),
        "FB + FF, 10 % mismatch": base_responses(model, fb, skyhook=True, feedforward=True,
                                                   controller_params=mismatched(p)),
    }
    for kind, panels, ylabel, title in (
            ("transmissibility", ((2, "z"), (0, "x")), "|a_i / a_f| [dB]", "Transmissibility (figs. 2.2, 3.6)"),
            ("compliance", ((0, "x"), (4, "theta_y")), "|a_i / r''| [dB]", "Reference compliance (figs. 2.3, 3.6)")):
        fig, axes = plt.subplots(1, 2, figsize=(12, 5))
        for ax, (i, name) in zip(axes, panels):
            for label, resp in cases.items():
                y = resp.transmissibility[:, i, i] if kind == "transmissibility" else resp.compliance[:, i]
                ax.semilogx(fb, 20 * np.log10(np.abs(y) + 1e-300), label=label)
            ax.set_xlabel("frequency [Hz]")
            ax.set_ylabel(ylabel + (" (rad/m for theta_y)" if name == "theta_y" else ""))
            ax.set_title(f"{title}: axis {name}")
            ax.grid(True, which="both", alpha=0.3)
        axes[0].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / f"fig3_6_{kind}.png", dpi=110)
        plt.close(fig)
    print(f"figures in {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
