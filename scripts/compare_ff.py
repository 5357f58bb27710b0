"""Linear vs extended vs nonlinear base feedforward on the nonlinear plant.

The study a researcher runs to decide which feedforward this machine needs.
The plant is the nonlinear Pinocchio model with the base VCM dynamics, noise
free, base feedback off; the stage tracks the thesis's jerk-square-wave
reference with inversion feedforward (3.21) and PID+ (3.22).  Each base
feedforward form (thesis linear (3.17), extended, nonlinear) cancels the stage's
reaction on the base; what is left is the residual base acceleration, reported
per axis as RMS and at the odd harmonics of the reference, while sweeping what
moves the base away from zero:

- a static base tilt (a constant wrench on the base, like a centre of mass off
  the suspension centre), from 1 urad to 1 mrad about x and y;
- the stage stroke, two decades up to the joint limit;
- parameter errors of the controller's model, -10 % and +10 % on every mass,
  inertia, spring, damper and VCM constant;
- the I/O delay (samples of the commands, ADC + DAC).

The extended and nonlinear forms get the true base state (the best case for an
estimator: a static tilt is invisible to weak-integrated accelerometers).

    python scripts/compare_ff.py --out out/compare_ff [--quick]

writes ``table.md``, ``results.csv`` and ``compare_ff.png`` and prints the table
and a one-line summary.

A ``--duration`` or ``--settle`` that is not finite, a ``--settle`` outside [0, duration) and an
``--out`` that holds files are refused before any run (one line, exit status 2).  Ctrl-C or
SIGTERM stops the study in the run it is in: no later run starts, the interrupted case (all its
forms: each is compared with the nonlinear form of the same case) is left out of the table, the
CSV and the figure, the table says so, and the exit status is 130 or 143.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import textwrap
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from avis_mb import AvisModel, nominal_parameters
from avis_mb.app.analysis import coincidence_ranks, coincident_groups, draw_curve
from avis_mb.app.cli import StopSignals
from avis_mb.app.scenarios import prepare_run_folder
from avis_mb.io.runlog import StorageError
from avis_mb.model.coordinates import AXES
from avis_mb.model.errors import AvisError
from avis_mb.sim.plant import Plant
from controllers.feedforward import ExtendedFeedforward, LinearFeedforward, NonlinearFeedforward, StageFeedforward, disturbance
from controllers.pid_plus import pid_plus
from controllers.reference import JerkSquareWave, check_stage_reference

FS = nominal_parameters().io.fs_hz
FORMS = ("linear", "extended", "nonlinear")
HARMONICS = np.arange(1, 14, 2)
EDGE = 0.3  # m, half the base's width: rotations count as the acceleration they give at the base's edge


def edge_norm(v: np.ndarray) -> float:
    """sqrt(|a_translation|^2 + (0.3 m)^2 |a_rotation|^2): one acceleration figure for all six axes [m/s^2]."""
    return float(np.sqrt(np.sum(v[:3] ** 2) + EDGE**2 * np.sum(v[3:] ** 2)))


@dataclass
class Case:
    """One point of a sweep."""

    sweep: str
    value: float
    tilt_rad: float = 0.0
    stroke_m: float = 2e-3
    param_scale: float = 1.0
    delay_samples: int = 0
    preview: bool = False
    label: str = ""


@dataclass
class Result:
    case: Case
    form: str
    rms: np.ndarray = field(default_factory=lambda: np.zeros(6))
    harmonics: np.ndarray = field(default_factory=lambda: np.zeros((6, len(HARMONICS))))
    stage_error_max: float = 0.0
    signal: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)), repr=False)
    diff_rms: np.ndarray = field(default_factory=lambda: np.zeros(6))
    """RMS of (this form's base acceleration - the nonlinear form's), same case."""


def scaled_parameters(scale: float):
    """The nominal set with every mass, inertia, spring, damper and VCM constant scaled."""
    p = nominal_parameters()
    if scale == 1.0:
        return p
    changes = {}
    for body in ("base", "stage", "compliant"):
        changes[f"{body}.mass"] = p.raw[body]["mass"] * scale
        changes[f"{body}.inertia"] = [v * scale for v in p.raw[body]["inertia"]]
    for key in ("stiffness", "damping"):
        changes[f"suspension.{key}"] = [v * scale for v in p.raw["suspension"][key]]
        changes[f"stage.{key}"] = p.raw["stage"][key] * scale
        changes[f"compliant.{key}"] = p.raw["compliant"][key] * scale
    for key in ("force_constant", "resistance", "inductance"):
        changes[f"vcm.{key}"] = p.raw["vcm"][key] * scale
    changes["stage.force_constant"] = p.raw["stage"]["force_constant"] * scale
    return p.with_values(changes)


def run_case(case: Case, form: str, duration: float, settle: float) -> Result:
    """Simulate one case with one feedforward form and measure the residual."""
    plant_model = AvisModel(nominal_parameters())
    ctrl_params = scaled_parameters(case.param_scale)
    ctrl_model = AvisModel(ctrl_params)
    plant = Plant(plant_model, FS)
    kth = plant_model.params.suspension.stiffness
    plant.wrench[3:5] = kth[3:5] * case.tilt_rad  # static tilt about x and y
    plant.static_equilibrium()
    ref = JerkSquareWave(stroke=case.stroke_m, frequency_hz=6.25, fs_hz=FS)
    check_stage_reference(ref, plant_model.params)
    plant.x[6] = ref.r_max  # the stage starts at rest at the reference's start
    plant.static_equilibrium(stage_current=plant_model.params.stage.stiffness * ref.r_max
                             / plant_model.params.stage.force_constant)
    ff = {"linear": LinearFeedforward(ctrl_params), "extended": ExtendedFeedforward(ctrl_model),
          "nonlinear": NonlinearFeedforward(ctrl_model)}[form]
    stage_ff = StageFeedforward(ctrl_params)
    st = ctrl_params.stage
    pid = pid_plus(st.body.mass / st.force_constant, FS)
    n = int(round(duration * FS))
    r_now = ref.samples(n)  # what the stage position is compared with
    r_ff = r_now  # what the feedforward acts on
    if case.preview:  # known ahead: evaluate it at the centre of the held sample the delayed command lands in
        r_ff = ref.evaluate((np.arange(n) + case.delay_samples + 0.5) / FS)
    zero = np.zeros(6)
    delay = case.delay_samples
    v_buf = np.zeros((max(delay, 1), 6))  # a ring of `delay` commands: read the oldest, then overwrite it
    i_buf = np.zeros(max(delay, 1))
    i_buf[:] = plant_model.params.stage.stiffness * ref.r_max / plant_model.params.stage.force_constant
    acc = np.zeros((n, 6))
    err = np.zeros(n)
    e_in = np.zeros(1)
    for k in range(n):
        r4 = r_ff[:, k]
        x = plant.x
        q_b, v_b = x[0:6], x[8:14]
        d, dd = disturbance(zero, zero, zero, r4)
        if form == "linear":
            volts = ff.voltage(d, dd)
        elif form == "extended":
            volts = ff.voltage(d, dd, q_b, v_b)
        else:
            volts = ff.voltage(d, dd, q_b, v_b, plant.acceleration()[0:6])
        err[k] = r_now[0, k] - x[6]
        e_in[0] = err[k]
        current = stage_ff.current(r4) + float(pid.step(e_in)[0, 0])
        if delay == 0:
            v_out, i_out = volts, current
        else:
            slot = k % delay
            v_out, i_out = v_buf[slot].copy(), i_buf[slot]
            v_buf[slot], i_buf[slot] = volts, current
        plant.step(v_out, i_out)
        acc[k] = plant.acceleration()[0:6]
    keep = int(round(settle * FS))
    seg = acc[keep:]
    res = Result(case=case, form=form)
    res.rms = np.sqrt(np.mean((seg - seg.mean(0)) ** 2, axis=0))
    periods = seg.shape[0] / (FS / 6.25)
    spec = np.abs(np.fft.rfft(seg, axis=0)) * 2 / seg.shape[0]  # single-sided amplitude
    res.harmonics = spec[np.round(HARMONICS * periods).astype(int)].T
    res.stage_error_max = float(np.max(np.abs(err[keep:])))
    res.signal = seg
    return res


def build_cases(quick: bool) -> list[Case]:
    tilts = [1e-6, 1e-5, 1e-4, 1e-3] if not quick else [1e-6, 1e-3]
    strokes = [1e-4, 1e-3, 1e-2] if not quick else [1e-3]
    scales = [0.9, 1.1] if not quick else [1.1]
    delays = [0, 1, 2, 4] if not quick else [2]
    previews = [0, 2] if not quick else []
    cases = [Case("tilt", t, tilt_rad=t, label=f"tilt {t:.0e} rad") for t in tilts]
    cases += [Case("stroke", s, stroke_m=s, label=f"stroke {s * 1e3:g} mm") for s in strokes]
    cases += [Case("params", s, param_scale=s, label=f"params x{s:g}") for s in scales]
    cases += [Case("delay", d, delay_samples=d, label=f"delay {d} samples") for d in delays]
    cases += [Case("delay+preview", d, delay_samples=d, preview=True, label=f"delay {d} + preview")
              for d in previews]
    return cases


def pair_with_nonlinear(results: list[Result]) -> None:
    """Fill ``diff_rms``: what each form adds to the nonlinear form's residual in the same case."""
    ref = {id(r.case): r for r in results if r.form == "nonlinear"}
    for r in results:
        nl = ref[id(r.case)]
        r.diff_rms = np.sqrt(np.mean((r.signal - nl.signal) ** 2, axis=0))


def nl_rms(results: list[Result], r: Result) -> np.ndarray:
    """The nonlinear form's residual RMS per axis in the case of ``r``."""
    return next(x.rms for x in results if x.case is r.case and x.form == "nonlinear")


def write_outputs(results: list[Result], out: Path, note: str = "") -> str:
    """Write ``table.md``, ``results.csv`` and ``compare_ff.png`` into ``out``.

    Parameters
    ----------
    results : list of Result
        Every form of each case shown (each form is compared with the nonlinear one of its case).
    out : Path
        The output folder.
    note : str, optional
        A line that ends the table, e.g. which cases a signal left out.

    Returns
    -------
    str
        The table as markdown.
    """
    out.mkdir(parents=True, exist_ok=True)
    pair_with_nonlinear(results)
    lines = ["Residual base acceleration, RMS [m/s^2, rad/s^2] and amplitude at the 1st/3rd harmonic; "
             "'vs nonlinear' = RMS(a - a_nonlinear) / RMS(a_nonlinear), both as the acceleration at the base's edge "
             f"({EDGE} m) over all six axes.", "",
             "| case | form | RMS a_x | RMS a_z | RMS a_theta_y | a_x @ 6.25 Hz | a_x @ 18.75 Hz "
             "| vs nonlinear | stage error max [m] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["sweep", "value", "form", *[f"rms_{a}" for a in AXES],
                    *[f"harm{h}_{a}" for a in AXES for h in HARMONICS], *[f"diff_rms_{a}" for a in AXES],
                    "stage_error_max_m"])
        for r in results:
            w.writerow([r.case.sweep, r.case.value, r.form, *r.rms, *r.harmonics.ravel(), *r.diff_rms,
                        r.stage_error_max])
            ratio = edge_norm(r.diff_rms) / edge_norm(nl_rms(results, r))
            lines.append(f"| {r.case.label} | {r.form} | {r.rms[0]:.3e} | {r.rms[2]:.3e} | {r.rms[4]:.3e} "
                         f"| {r.harmonics[0, 0]:.3e} | {r.harmonics[0, 1]:.3e} | {ratio:.1e} "
                         f"| {r.stage_error_max:.3e} |")
    table = "\n".join(lines + (["", note] if note else []))
    (out / "table.md").write_text(table + "\n")
    plot(results, out / "compare_ff.png")
    return table


def plot(results: list[Result], path: Path) -> None:
    """Four panels, one per sweep: the residual (solid) and each form's difference from the nonlinear form (dashed).

    Curves of a panel that coincide (relative difference below 1e-3 at every point,
    ``avis_mb.app.analysis.coincident_groups``) are drawn one over another with shrinking markers,
    and the panel's title names them.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 9))
    colours = {"linear": "tab:blue", "extended": "tab:orange", "nonlinear": "tab:green"}
    panels = ((axes[0, 0], ("tilt",), "static base tilt about x and y [rad]", True),
              (axes[0, 1], ("stroke",), "stage stroke, peak to peak [m]", True),
              (axes[1, 0], ("params",), "controller's parameters / true values [1]", False),
              (axes[1, 1], ("delay", "delay+preview"), "I/O delay [samples at 9 kHz]", False))
    for ax, sweeps, xlabel, logx in panels:
        curves: dict[str, tuple] = {}  # label -> (x, y, colour, style, line width)
        for sweep in sweeps:
            tag = " + reference preview" if sweep == "delay+preview" else ""
            for form in FORMS:
                pts = sorted((r.case.value, edge_norm(r.rms), edge_norm(r.diff_rms)) for r in results
                             if r.case.sweep == sweep and r.form == form)
                if not pts:
                    continue
                xs, res, diff = map(np.array, zip(*pts))
                if form == "nonlinear" or not tag:
                    curves[f"{form} form: residual{tag}"] = (xs, res, colours[form], "o-" if not tag else "^-.",
                                                             1.5 if form == "nonlinear" else 0.8)
                if form != "nonlinear" and np.any(diff > 0) and not tag:
                    curves[f"{form} form: difference from nonlinear"] = (xs, diff, colours[form], "s--", 1.0)
        groups = coincident_groups({k: v[1] for k, v in curves.items()})
        ranks = coincidence_ranks(list(curves), [groups])
        members = {n for g in groups for n in g}
        for label, (xs, ys, colour, style, lw) in curves.items():
            if label in members:
                first = next(g[0] for g in groups if label in g)
                draw_curve(ax, xs, ys, ranks[label], True, log_x=logx, lw=1.2, points=True, color=colour,
                           label=label + ("" if label == first else f"  [= {first.split(':')[0]}'s]"))
            else:
                ax.plot(xs, ys, style, color=colour, lw=lw, label=label)
        if groups:
            ax.set_title(textwrap.fill("; ".join(" = ".join(g) for g in groups) + " (relative difference < 1e-3: "
                                       "drawn one over another, markers shrinking)", 90), fontsize=8)
        ax.set_yscale("log")
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"RMS base acceleration at {EDGE} m [m/s$^2$]")
        ax.grid(True, which="both", alpha=0.3)
    legend: dict[str, object] = {}
    for ax in axes.ravel():
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    fig.legend(list(legend.values()), list(legend), loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Base feedforward only (noise free, base feedback off): residual base acceleration, RMS over six "
                 f"axes with rotations\ncounted at {EDGE} m from the centre (solid), and the part each form adds to "
                 "the exact nonlinear form (dashed)", fontsize=11)
    fig.tight_layout(rect=(0, 0.025 * ((len(legend) + 2) // 3), 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def summary(results: list[Result]) -> str:
    """Where the linear form's extra error (vs nonlinear) exceeds, on some axis, the residual all forms share."""
    def pick(sweep: str, form: str) -> dict[float, Result]:
        return {r.case.value: r for r in results if r.case.sweep == sweep and r.form == form}

    parts = []
    for sweep, unit, fmt in (("tilt", "rad static tilt", "{:.0e}"), ("stroke", "m stroke", "{:.0e}")):
        lin = pick(sweep, "linear")
        if not lin:
            continue
        ratios = {v: edge_norm(r.diff_rms) / edge_norm(nl_rms(results, r)) for v, r in lin.items()}
        matter = [v for v in sorted(lin) if ratios[v] > 0.1]
        v = matter[0] if matter else max(lin)
        verb = "reaches" if matter else "stays below"
        parts.append(f"{'from' if matter else 'up to'} {fmt.format(v)} {unit} the linear form's error against the "
                     f"nonlinear one {verb} 10 % of the residual every form leaves ({ratios[v]:.1e})")
    base = pick("tilt", "nonlinear")
    par = pick("params", "nonlinear")
    if par and base:
        ref = base[min(base)].rms
        worst = max(edge_norm(r.rms) / edge_norm(ref) for r in par.values())
        parts.append(f"a 10 % parameter error raises the residual up to {worst:.1f}x")
    dl = pick("delay", "nonlinear")
    if len(dl) > 1:
        d = max(dl)
        parts.append(f"{d:g} samples of I/O delay raise it {edge_norm(dl[d].rms) / edge_norm(dl[min(dl)].rms):.1f}x")
    pv = pick("delay+preview", "nonlinear")
    if pv and dl:
        d = max(pv)
        if d in dl:
            parts.append(f"previewing the reference by the delay brings it to "
                         f"{edge_norm(pv[d].rms) / edge_norm(dl[min(dl)].rms):.1f}x")
    return "Summary: " + "; ".join(parts) + "."


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/compare_ff"),
                        help="output folder, new or empty (default out/compare_ff)")
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run (default 2)")
    parser.add_argument("--settle", type=float, default=1.04, help="seconds discarded before measuring (default 1.04)")
    parser.add_argument("--quick", action="store_true", help="a few cases only, for tests (default: all cases)")
    args = parser.parse_args(argv)
    if not (math.isfinite(args.duration) and args.duration > 0):
        print(f"compare_ff: error: --duration must be a finite number > 0 s, got {args.duration:g}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.settle) and 0 <= args.settle < args.duration):
        print(f"compare_ff: error: --settle {args.settle:g} s must lie in [0, --duration {args.duration:g} s): the "
              "residual is measured after it", file=sys.stderr)
        return 2
    try:
        prepare_run_folder(args.out)
    except AvisError as exc:
        print(f"compare_ff: error: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, StorageError) else 2
    results = []
    t0 = time.perf_counter()
    cases = build_cases(args.quick)
    stopped = running = None
    with StopSignals() as stop:
        for case in cases:
            done = []
            try:
                for form in FORMS:
                    running = case, form
                    done.append(run_case(case, form, args.duration, args.settle))
                    print(f"  {case.label:<20} {form:<10} RMS a_x {done[-1].rms[0]:.3e} m/s^2", file=sys.stderr)
                results += done
            except KeyboardInterrupt:  # the case is left out whole
                stopped = running
                break
    note = ""
    if stopped is not None:
        case, form = stopped
        later = cases[cases.index(case) + 1:]
        note = (f"INTERRUPTED by {stop.name or 'SIGINT'} during '{case.label}' ({form}): that case (with its "
                f"completed forms) and the {len(later)} after it ({', '.join(c.label for c in later) or 'none'}) "
                "are not in this table.")
        if not results:
            print(f"compare_ff: {note} No table written.", file=sys.stderr)
            return stop.status
    table = write_outputs(results, args.out, note)
    print(table)
    print()
    print(summary(results))
    print(f"\n{len(results)} runs of {args.duration} s in {time.perf_counter() - t0:.0f} s; "
          f"outputs in {args.out}/ (table.md, results.csv, compare_ff.png)")
    return stop.status if stopped is not None else 0


if __name__ == "__main__":
    sys.exit(main())
