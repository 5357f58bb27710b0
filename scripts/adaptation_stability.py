"""Stability of the base adaptation's filtered-error loop for a P2_hat: the condition over frequency, held against simulation.

For the ``adaptive`` scenario (defaults otherwise) and the P2_hat of the filtered error (the
model's, an identified ``p2_base.toml``, or the model's with a deliberate error), it prints

- the condition over frequency: Delta = (K_sky + P2_hat^-1 e^{s tau}) T_v (the identity when
  P2_hat is exact), its margin 90 deg - max |phase| of the eigenvalues of Delta (6x6) and of
  Delta_ii (per axis) in the band that holds 99 % of the filtered regressor's power;
- the averaged loop at switch-on: the smallest real part of the eigenvalues of the per-sample
  averaged step (negative: slow adaptation diverges), the smallest stable R factor and the
  largest stable FeLMS step of the averaged recursion
  (:mod:`controllers.adaptation_stability`);
- with ``--simulate T``: the verdict of simulations of T seconds with the same P2_hat for each
  factor of ``--r-factors`` on R and each FeLMS step of ``--lms-steps`` (guard events, W / true
  at the end, RMS a_i,x), so the prediction can be checked (the averaged limits on R and on the
  FeLMS step are far too optimistic for the first steps after switch-on: with the exact P2_hat
  FeLMS ran away at a step of 0.1 on seed 3, where the averaged bound is 2);

and writes ``stability.png`` (regressor power, phase and magnitude of Delta per axis and of its
eigenvalues over frequency) and ``stability.json`` into ``--out`` (refused if it holds results).
``--plant experiment`` takes T_v from the experiment plant's linearised loop
(:func:`avis_mb.app.stability.experiment_responses`) and runs its simulations there, with the
floor excited in z, theta_x, theta_y as in chapter 5; give it the identified P2_hat of
``avis identify --plant experiment`` with ``--p2-base``.
Exit status 0, 2 for bad arguments or a refused ``--out``, 1 when a simulation raised.

    python scripts/adaptation_stability.py --out out/stability [--plant experiment] [--p2-base FILE | --flip-axis x
        --gain 1.2 --mass-scale 1.1 --mode-stiffness-scale 0.5] [--simulate 3 --r-factors 1,10,100]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avis_mb.app.analysis import axis_name, coincidence_note, coincidence_ranks, coincident_groups, draw_curve  # noqa: E402
from avis_mb.app.scenarios import EXPERIMENT_PATH, SimulationConfig, build_controller, simulate  # noqa: E402
from avis_mb.app.stability import adaptive_stability, p2_variant, write_p2_base  # noqa: E402
from avis_mb.model.coordinates import AXES  # noqa: E402
from avis_mb.model.errors import AvisError  # noqa: E402
from avis_mb.model.parameters import load_parameters, nominal_parameters  # noqa: E402
from controllers.tuning import BASE_ADAPTATION  # noqa: E402


STYLE_RTOL = 0.005
"""Curves of stability.png closer than this fraction of their panel's range are drawn as coinciding (2 deg of the
phase panel's 400, under a line's width)."""


def _coinciding(curves: dict[str, np.ndarray], span: float) -> list[list[str]]:
    """:func:`avis_mb.app.analysis.coincident_groups` relative to a panel's range: each curve is given the range as
    one more value, so that the test's scale is the panel's, not the curves' (phases near 0 would never coincide)."""
    return coincident_groups({n: np.r_[v, span] for n, v in curves.items()}, rtol=STYLE_RTOL, pointwise=False)


def plot(st, label: str, path: Path) -> None:
    """stability.png: the regressor's power, then phase and magnitude of Delta over frequency."""
    f = st.f_hz
    sel = (f >= 0.5) & (f <= 2000)
    fig, ax = plt.subplots(3, 1, figsize=(9, 9.5), sharex=True)
    lo, hi = st.band_hz
    for a in ax:
        a.axvspan(lo, hi, color="0.9", zorder=0)
        a.grid(True, which="both", alpha=0.3)
    ax[0].loglog(f[sel], np.maximum(st.power[sel], 1e-12), "k")
    ax[0].set_ylabel("filtered regressor\npower density [1/Hz, peak = 1]")
    ax[0].set_ylim(1e-8, 2)
    ax[0].set_title(f"Base adaptation with P2_hat: {label}\nshaded: band with 99 % of the filtered "
                    f"regressor power ({lo:.1f}-{hi:.0f} Hz); margin {st.margin_deg:.1f} deg")
    phase = {f"Delta_ii, {axis_name(name)}": st.axis_phase_deg[sel, i] for i, name in enumerate(AXES)}
    phase["max |phase| of the eigenvalues of Delta (6x6)"] = np.max(np.abs(st.eig_phase_deg[sel]), axis=1)
    gain = {f"Delta_ii, {axis_name(name)}": 20 * np.log10(np.abs(st.delta[sel, i, i])) for i, name in enumerate(AXES)}
    spans = (400.0, max(float(np.ptp(np.concatenate(list(gain.values())))), 1e-9))  # the panels' ranges [deg, dB]
    groups = [_coinciding(curves, span) for curves, span in zip((phase, gain), spans)]
    names = list(phase)
    ranks = coincidence_ranks(names, groups)
    members = {n for gs in groups for g in gs for n in g}
    colours = {n: ("k" if n.startswith("max") else f"C{i}") for i, n in enumerate(names)}
    for a, curves in zip(ax[1:], (phase, gain)):
        for n, y in curves.items():
            opts = dict(lw=2.0, ls=(0, (4, 2))) if n.startswith("max") and not ranks[n] else {}  # dashed: shows what it lies on
            draw_curve(a, f[sel], y, ranks[n], n in members, color=colours[n], label=n, **opts)
        a.set_xscale("log")
    note = coincidence_note(groups, ["phase", "magnitude"], f"{f[sel][0]:.2g}-{f[sel][-1]:.4g} Hz, of each panel's "
                            "range", STYLE_RTOL)
    if note:
        fig.text(0.5, 0.022, textwrap.fill(note, 150), fontsize=7, ha="center", va="bottom")
    for y in (-90, 90):
        ax[1].axhline(y, color="r", lw=1.5)
    ax[1].text(f[sel][0] * 1.1, 95, "stability limit +-90 deg", color="r", va="bottom")
    ax[1].set_ylim(-200, 200)
    ax[1].set_ylabel("phase of Delta [deg]")
    ax[1].legend(fontsize=7, ncol=2, loc="lower left")
    ax[2].set_ylabel("|Delta_ii| [dB]")
    ax[2].set_xlabel("frequency [Hz]")
    ax[2].legend(fontsize=7, ncol=3, loc="upper left")
    fig.text(0.01, 0.005, "Delta = (K_sky + P2_hat^-1 e^{s tau}) T_v: the filtered error per unit of gain error times "
             "psi (identity for an exact P2_hat)", fontsize=7)
    fig.tight_layout(rect=(0, 0.055 if note else 0.02, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Run the analysis (and the simulations) and write the figure and the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path, help="output folder, new or empty (required)")
    ap.add_argument("--p2-base",
                    help="identified P2_hat (p2_base.toml of `avis identify`) (default: the model's exact P2)")
    ap.add_argument("--flip-axis", action="append", default=[], choices=AXES,
                    help="negate P2_hat^-1 on this axis; repeatable (default: none)")
    ap.add_argument("--gain", type=float, default=1.0, help="factor on all of P2_hat^-1 (default 1)")
    ap.add_argument("--mass-scale", type=float, default=1.0, help="factor on P2_hat's mass matrix (default 1)")
    ap.add_argument("--mode-stiffness-scale", type=float, default=1.0,
                    help="factor on the local modes' stiffness (default 1)")
    ap.add_argument("--plant", choices=("ideal", "experiment"), default="ideal",
                    help="the plant whose linearised closed loop holds T_v (experiment: its parameter file, floor "
                         "excited in z, theta_x, theta_y as in chapter 5) (default ideal)")
    ap.add_argument("--seed", type=int, default=3,
                    help="seed of the simulated runs' floor and sensor noise (default 3)")
    ap.add_argument("--simulate", type=float, default=0.0, metavar="T",
                    help="simulate T seconds per R factor (default 0: no simulation, the linear analysis only)")
    ap.add_argument("--r-factors", default="1", help="comma-separated factors on the base adaptation's R (default 1)")
    ap.add_argument("--lms-steps", default="",
                    help="comma-separated FeLMS steps to simulate as well (law felms) (default: none)")
    args = ap.parse_args(argv)
    out: Path = args.out
    if out.exists() and any(out.iterdir()):
        print(f"{out} already holds results; choose another --out", file=sys.stderr)
        return 2
    try:
        factors = [float(x) for x in args.r_factors.split(",")]
        steps = [float(x) for x in args.lms_steps.split(",")] if args.lms_steps else []
    except ValueError:
        print(f"--r-factors, --lms-steps: not a comma-separated list of numbers: {args.r_factors!r}, "
              f"{args.lms_steps!r}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    experiment = args.plant == "experiment"
    params = load_parameters(EXPERIMENT_PATH) if experiment else nominal_parameters()
    variant = dict(flip_axes=tuple(AXES.index(a) for a in args.flip_axis), gain=args.gain,
                   mass_scale=args.mass_scale, mode_stiffness_scale=args.mode_stiffness_scale)
    if args.p2_base:
        p2, label = args.p2_base, Path(args.p2_base).name
    elif any(variant[k] != 1.0 for k in ("gain", "mass_scale", "mode_stiffness_scale")) or variant["flip_axes"]:
        p2 = str(write_p2_base(out / "p2_base.toml", p2_variant(params, **variant)))
        label = ", ".join([f"sign flipped on {'+'.join(args.flip_axis)}"] * bool(args.flip_axis)
                          + [f"{k} {v:g}" for k, v in variant.items() if k != "flip_axes" and v != 1.0])
    else:
        p2, label = None, "the model's (exact)"
    cfg = SimulationConfig(scenario="adaptive", duration=max(args.simulate, 2.0), seed=args.seed, p2_base=p2,
                           plant=args.plant, **(dict(floor_axes=("z", "theta_x", "theta_y")) if experiment else {}))
    try:
        st = adaptive_stability(cfg, params)
    except AvisError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    lam = st.eigenvalues
    print(f"plant: {args.plant}; P2_hat: {label}")
    print(f"powered band {st.band_hz[0]:.2f}-{st.band_hz[1]:.1f} Hz; margin (6x6) {st.margin_deg:.1f} deg, "
          f"worst at {st.worst_hz:.1f} Hz")
    print("margin per axis [deg]: " + ", ".join(f"{a} {m:.1f}" for a, m in zip(AXES, st.axis_margin_deg)))
    print(f"averaged step at switch-on: {len(lam)} gains, min Re(lambda) {lam.real.min():.3g}, "
          f"max |lambda| {np.abs(lam).max():.3g} -> slow adaptation {'converges' if st.slow_stable else 'DIVERGES'}")
    print(f"averaged recursion (slow adaptation; the first steps after switch-on are not covered, check them "
          f"with --simulate): stable for R above {st.r_factor_min:g} x the law's R (while the Kalman law's step "
          f"cap, {BASE_ADAPTATION.step_max:g} of an innovation per sample, is idle); FeLMS step up to "
          f"{st.lms_step_max:.3g}")
    plot(st, f"{label} on the {args.plant} plant", out / "stability.png")
    result = {"plant": args.plant, "p2_hat": label, "band_hz": st.band_hz, "margin_deg": st.margin_deg,
              "axis_margin_deg": dict(zip(AXES, map(float, st.axis_margin_deg))), "worst_hz": st.worst_hz,
              "min_re_lambda": float(lam.real.min()), "slow_stable": st.slow_stable,
              "r_factor_min": st.r_factor_min, "lms_step_max": st.lms_step_max, "simulations": []}
    status = 0
    if args.simulate > 0:
        r0 = build_controller(cfg, params).base_adaptation.law.R.copy()
        runs = [(f"R x {fac:g}", f"sim_r{fac:g}", dict(base_adapt_r=tuple(r0 * fac)), {"r_factor": fac}) for fac in factors]
        runs += [(f"FeLMS step {mu:g}", f"sim_lms{mu:g}", dict(adapt_law="felms", lms_step=mu), {"lms_step": mu})
                 for mu in steps]
        for name, folder, change, key in runs:
            run = dataclasses.replace(cfg, duration=args.simulate, **change)
            try:
                s = simulate(run, out / folder, progress=False)
            except AvisError as exc:
                print(f"{name}: the simulation raised: {exc}", file=sys.stderr)
                result["simulations"].append({**key, "error": str(exc)})
                status = 1
                continue
            events = s.get("guard_events", {}).get("base", [])
            ratio = s.get("base_w_over_true", {})
            verdict = "diverged (guard acted)" if events else "stable"
            first = f", first guard event at t = {events[0]['t_s']:.4f} s: {events[0]['cause']}" if events else ""
            print(f"simulation, {name}, {args.simulate:g} s, seed {args.seed}: {verdict}; {len(events)} guard "
                  f"event(s){first}; W / true median {ratio.get('median', float('nan')):.3f}; RMS a_i,x "
                  f"{s['rms_a_i']['x']:.3g} m/s^2")
            result["simulations"].append({**key, "guard_events": events, "verdict": verdict, "W_ratio": ratio,
                                          "rms_a_i_x": s["rms_a_i"]["x"]})
    (out / "stability.json").write_text(json.dumps(result, indent=2, default=float))
    print(f"wrote {out / 'stability.png'} and {out / 'stability.json'}")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
