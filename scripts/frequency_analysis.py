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
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avis_mb import AvisModel  # noqa: E402
from avis_mb.app.analysis import axis_name, coincidence_note, coincidence_ranks, coincident_groups, draw_curve  # noqa: E402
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
    parser.add_argument("--out", type=Path, default=Path("out/frequency"),
                        help="folder for the figures, created if missing (default out/frequency)")
    args = parser.parse_args(argv)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        if not os.access(args.out, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(args.out))
        return _figures(args.out)
    except OSError as exc:  # the folder, a figure (or the model's files): the path and the cause
        print(f"frequency_analysis: error: {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1


def _stage_bode(f, pm, loop, margins, td: float, path: Path) -> None:
    """Figure 3.4: |P_m| [m/A] and the loop gain [dB] on their own axes, both phases, every margin marked."""
    mag = 20 * np.log10(np.abs(loop))
    fig, (a0, a1, a2) = plt.subplots(3, 1, figsize=(10, 10), sharex=True, gridspec_kw={"height_ratios": [2, 2, 2]})
    a0.loglog(f, np.abs(pm), color="C0", label="P_m: stage current to position (3.20)")
    a0.set_ylabel("|P_m| [m/A]")
    a0.set_title("Stage plant P_m", fontsize=10)
    a1.semilogx(f, mag, color="C1", label=f"C_PID P_m e^{{-s T_d}}, T_d = {td * 1e6:.0f} us (ADC + DAC)")
    a1.axhline(0.0, color="k", lw=0.6)
    a1.set_ylabel("open-loop gain [dB] (dimensionless)")
    a1.set_title("Open loop: PID+ (3.22) times P_m with the I/O delay", fontsize=10)
    ph_p = np.degrees(np.unwrap(np.angle(pm)))
    ph_l = np.degrees(np.unwrap(np.angle(loop)))
    a2.semilogx(f, ph_p, color="C0", label="P_m")
    a2.semilogx(f, ph_l, color="C1", label="C_PID P_m e^{-s T_d}")
    lo = min(ph_p.min(), ph_l.min())
    for k in range(0, -10, -1):  # -180, -540, ...: the phase crossings within the drawn range
        if -180 + 360 * k >= lo - 20:
            a2.axhline(-180 + 360 * k, color="k", lw=0.6)
    a2.set_ylabel("phase [deg]")
    a2.set_xlabel("frequency [Hz]")
    fc = margins.crossover_hz
    for a in (a1, a2):
        a.axvline(fc, color="grey", ls=":", lw=1.0)
    a1.plot([fc], [0.0], "o", color="k", ms=6,
            label=f"gain crossover {fc:.1f} Hz: phase margin {margins.phase_margin_deg:.1f} deg")
    a2.plot([fc], [np.interp(np.log(fc), np.log(f), ph_l)], "o", color="k", ms=6)
    for j, (g, fg) in enumerate(zip(margins.gain_margins_db, margins.gain_margin_hz)):
        how = "gain may rise" if g > 0 else "gain may fall"
        mk = "sv^D<>"[j % 6]
        a1.plot([fg], [np.interp(np.log(fg), np.log(f), mag)], mk, color="C3", ms=7, mfc="none", mew=1.5,
                label=f"phase crossover {j + 1}: {fg:.1f} Hz, gain margin {g:+.1f} dB ({how} {abs(g):.1f} dB)")
        a2.plot([fg], [np.interp(np.log(fg), np.log(f), ph_l)], mk, color="C3", ms=7, mfc="none", mew=1.5)
        a1.annotate(f"{j + 1}", (fg, np.interp(np.log(fg), np.log(f), mag)), textcoords="offset points",
                    xytext=(6, 6), color="C3", fontsize=9)
    for a in (a0, a1, a2):
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8, loc="lower left")
    fig.suptitle(textwrap.fill(
        f"Stage: Bode (fig. 3.4); phase margin {margins.phase_margin_deg:.1f} deg at {fc:.0f} Hz; "
        f"{len(margins.gain_margins_db)} phase crossovers (-180 deg modulo 360): "
        + ", ".join(f"{j + 1}: GM {g:+.1f} dB @ {fr:.0f} Hz" for j, (g, fr) in
                    enumerate(zip(margins.gain_margins_db, margins.gain_margin_hz))), 120), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    _stage_bode(f, pm, loop, m, td, out / "fig3_4_stage_bode.png")

    fig, ax = plt.subplots(figsize=(7, 6))
    ph = np.degrees(np.unwrap(np.angle(loop)))
    ax.plot(ph, 20 * np.log10(np.abs(loop)), label="C_PID P_m e^{-s T_d}, 1 Hz - 4 kHz")
    ax.plot([-180], [0], "r+", ms=14, label="critical point (-180 deg, 0 dB)")
    ax.set_xlabel("open-loop phase [deg]")
    ax.set_ylabel("open-loop gain |C_PID P_m| [dB]")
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
        "FB (skyhook)": base_responses(model, fb, skyhook=True),
        "FB + FF (weak integrators)": base_responses(model, fb, skyhook=True, feedforward=True),
        "FB + FF (exact integrators)": base_responses(model, fb, skyhook=True, feedforward=True, weak_integrators=False),
        "FB + FF, 10 % parameter mismatch": base_responses(model, fb, skyhook=True, feedforward=True,
                                                            controller_params=mismatched(p)),
    }
    names = list(cases)
    for kind, panels, title in (
            ("transmissibility", ((2, "z"), (0, "x")),
             "Transmissibility: base over floor acceleration, a_i / a_f, same axis (figs. 2.2, 3.6)"),
            ("compliance", ((0, "x"), (4, "theta_y")),
             "Reference compliance: base acceleration per unit of the stage's reference acceleration, a_i / r'' "
             "(figs. 2.3, 3.6)")):
        curves = [{label: np.abs(resp.transmissibility[:, i, i] if kind == "transmissibility" else resp.compliance[:, i])
                   for label, resp in cases.items()} for i, _ in panels]
        groups = [coincident_groups(c) for c in curves]
        ranks = coincidence_ranks(names, groups)
        members = {n for gs in groups for g in gs for n in g}
        note = coincidence_note(groups, [axis_name(a) for _, a in panels], f"{fb[0]:.2g}-{fb[-1]:g} Hz")
        fig, axes = plt.subplots(1, 2, figsize=(13, 5.8))
        for ax, (i, name), c in zip(axes, panels, curves):
            for label, y in c.items():
                draw_curve(ax, fb, 20 * np.log10(y + 1e-300), ranks[label], label in members, lw=1.4,
                           color=f"C{names.index(label)}", label=label)
            ax.set_xscale("log")
            ax.set_xlabel("frequency [Hz]")
            if kind == "transmissibility":
                unit = "1 (m/s$^2$ per m/s$^2$)" if i < 3 else "1 (rad/s$^2$ per rad/s$^2$)"
                ax.set_ylabel(f"|a_i,{axis_name(name)} / a_f,{axis_name(name)}| [dB re {unit}]")
                ax.set_title(f"{'translation along' if i < 3 else 'rotation about'} {name[-1]}", fontsize=10)
            else:
                unit = "1 (m/s$^2$ per m/s$^2$)" if i < 3 else "1 rad/m (rad/s$^2$ per m/s$^2$)"
                ax.set_ylabel(f"|a_i,{axis_name(name)} / r''| [dB re {unit}]")
                ax.set_title(f"base {'acceleration along' if i < 3 else 'angular acceleration about'} {name[-1]}",
                             fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
        axes[0].legend(fontsize=8)
        fig.suptitle("\n".join(textwrap.fill(line, 150) for line in (title + "; linearised model", note) if line),
                     fontsize=10)
        fig.tight_layout()
        fig.savefig(out / f"fig3_6_{kind}.png", dpi=110)
        plt.close(fig)
    print(f"figures in {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
