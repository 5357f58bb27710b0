"""Linear vs extended vs nonlinear base feedforward on the nonlinear plant: the runs and the report.

The study ``scripts/compare_ff.py`` runs (``scripts/studies/compare_ff.toml``, ``[study] kind = "compare_ff"``
of :mod:`avis_mb.app.study`).  The plant is the nonlinear Pinocchio model with the base VCM dynamics, noise
free, base feedback off; the stage tracks the thesis's jerk-square-wave reference with inversion
feedforward (3.21) and PID+ (3.22).  Each base feedforward form (thesis linear (3.17), extended,
nonlinear) cancels the stage's reaction on the base; what is left is the residual base acceleration, per
axis as RMS and at the odd harmonics of the reference.  One study run is one case (:class:`Case`: a static
base tilt, a stroke, a scale on the controller's parameters, an I/O delay, a reference preview) with
every form (:func:`run_case_task`), since each form is compared with the nonlinear form of its case.  The
extended and nonlinear forms get the true base state (the best case for an estimator: a static tilt is
invisible to weak-integrated accelerometers).

:func:`results_from_table` turns the study's table back into :class:`Result` objects, and
:func:`write_outputs` and :func:`summary` write ``table.md``, ``results.csv``, ``compare_ff.png`` and the
one-line summary.
"""

from __future__ import annotations

import csv
import math
import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from avis_mb import AvisModel, nominal_parameters
from avis_mb.model.coordinates import AXES
from avis_mb.model.errors import ConfigError
from avis_mb.sim.plant import Plant
from controllers import reference as _reference
from controllers.feedforward import ExtendedFeedforward, LinearFeedforward, NonlinearFeedforward, StageFeedforward, disturbance
from controllers.pid_plus import pid_plus

from .analysis import coincidence_ranks, coincident_groups, draw_curve

FS = nominal_parameters().io.fs_hz
FORMS = ("linear", "extended", "nonlinear")
HARMONICS = np.arange(1, 14, 2)
EDGE = 0.3  # m, half the base's width: rotations count as the acceleration they give at the base's edge


def edge_norm(v: np.ndarray) -> float:
    """sqrt(|a_translation|^2 + (0.3 m)^2 |a_rotation|^2): one acceleration figure for all six axes.

    Parameters
    ----------
    v : ndarray, shape (6,)
        Per axis [m/s^2, rad/s^2].

    Returns
    -------
    float
        [m/s^2]
    """
    return float(np.sqrt(np.sum(v[:3] ** 2) + EDGE**2 * np.sum(v[3:] ** 2)))


@dataclass
class Case:
    """One point of a sweep.

    Attributes
    ----------
    sweep : str
        The sweep it belongs to (tilt, stroke, params, delay, delay+preview).
    value : float
        Its x value in that sweep.
    tilt_rad : float
        Static base tilt about x and y [rad].
    stroke_m : float
        Stage stroke, peak to peak [m].
    param_scale : float
        Factor on every mass, inertia, spring, damper and VCM constant of the controller's model [1].
    delay_samples : int
        I/O delay of the commands [samples].
    preview : bool
        The feedforward sees the reference ahead by the delay.
    label : str
        The table's name of the case.
    """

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
    """One form's residual in one case.

    Attributes
    ----------
    case : Case
        The case.
    form : str
        linear, extended or nonlinear.
    rms : ndarray, shape (6,)
        RMS of the base acceleration per axis after the settle time [m/s^2, rad/s^2].
    harmonics : ndarray, shape (6, 7)
        Its amplitude at the odd harmonics 1-13 of 6.25 Hz [m/s^2, rad/s^2].
    stage_error_max : float
        Largest stage error after the settle time [m].
    signal : ndarray, shape (N, 6)
        The base acceleration after the settle time (empty when read back from a table).
    diff_rms : ndarray, shape (6,)
        RMS of (this form's base acceleration - the nonlinear form's), same case.
    """

    case: Case
    form: str
    rms: np.ndarray = field(default_factory=lambda: np.zeros(6))
    harmonics: np.ndarray = field(default_factory=lambda: np.zeros((6, len(HARMONICS))))
    stage_error_max: float = 0.0
    signal: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)), repr=False)
    diff_rms: np.ndarray = field(default_factory=lambda: np.zeros(6))


def scaled_parameters(scale: float):
    """The nominal set with every mass, inertia, spring, damper and VCM constant scaled.

    Parameters
    ----------
    scale : float
        The factor [1].

    Returns
    -------
    AvisParameters
    """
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
    """Simulate one case with one feedforward form and measure the residual.

    Parameters
    ----------
    case : Case
        The case.
    form : str
        linear, extended or nonlinear.
    duration : float
        Simulated time [s].
    settle : float
        Time left out before measuring [s].

    Returns
    -------
    Result
        With ``signal`` (``diff_rms`` is filled by :func:`pair_with_nonlinear`).
    """
    plant_model = AvisModel(nominal_parameters())
    ctrl_params = scaled_parameters(case.param_scale)
    ctrl_model = AvisModel(ctrl_params)
    plant = Plant(plant_model, FS)
    kth = plant_model.params.suspension.stiffness
    plant.wrench[3:5] = kth[3:5] * case.tilt_rad  # static tilt about x and y
    plant.static_equilibrium()
    ref = _reference.JerkSquareWave(stroke=case.stroke_m, frequency_hz=6.25, fs_hz=FS)
    _reference.check_stage_reference(ref, plant_model.params)  # looked up at each call (tests replace it)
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
    """The sweeps' cases: tilt, stroke, parameter scale, delay, delay with preview.

    Parameters
    ----------
    quick : bool
        A few cases only (tests).

    Returns
    -------
    list of Case
    """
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
    """Fill ``diff_rms``: what each form adds to the nonlinear form's residual in the same case.

    Parameters
    ----------
    results : list of Result
        Every form of each case, with their signals.
    """
    ref = {id(r.case): r for r in results if r.form == "nonlinear"}
    for r in results:
        nl = ref[id(r.case)]
        r.diff_rms = np.sqrt(np.mean((r.signal - nl.signal) ** 2, axis=0))


def nl_rms(results: list[Result], r: Result) -> np.ndarray:
    """The nonlinear form's residual RMS per axis in the case of ``r``.

    Parameters
    ----------
    results : list of Result
        Every form of each case.
    r : Result
        One of them.

    Returns
    -------
    ndarray, shape (6,)
        [m/s^2, rad/s^2]
    """
    return next(x.rms for x in results if x.case is r.case and x.form == "nonlinear")


def write_outputs(results: list[Result], out: Path, note: str = "") -> str:
    """Write ``table.md``, ``results.csv`` and ``compare_ff.png`` into ``out``.

    Parameters
    ----------
    results : list of Result
        Every form of each case shown, with ``diff_rms`` (each form compared with the nonlinear one of its case).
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

    Parameters
    ----------
    results : list of Result
        Every form of each case, with ``diff_rms``.
    path : Path
        The PNG.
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
    """Where the linear form's extra error (vs nonlinear) exceeds, on some axis, the residual all forms share.

    Parameters
    ----------
    results : list of Result
        Every form of each case, with ``diff_rms``.

    Returns
    -------
    str
        One line, "Summary: ...".
    """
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


CASE_KEYS = {"tilt_rad": (float, 0.0), "stroke_m": (float, 2e-3), "param_scale": (float, 1.0),
             "delay_samples": (int, 0), "preview": (bool, False)}
"""The ``case:`` keys of a ``compare_ff`` study: :class:`Case` fields, their types and defaults."""
SWEEP_KEYS = {"tilt": "tilt_rad", "stroke": "stroke_m", "params": "param_scale", "delay": "delay_samples",
              "delay+preview": "delay_samples"}
"""A case's ``group`` (its sweep) -> the key whose value is the sweep's x axis."""
_UNIT = {a: ("m/s^2" if i < 3 else "rad/s^2") for i, a in enumerate(AXES)}
METRICS: dict[str, tuple[tuple[str, str], ...]] = {
    "edge": tuple((f"{what}_edge_{f}", "m/s^2") for what in ("residual", "diff") for f in FORMS),
    "rms": tuple((f"rms_{f}_{a}", _UNIT[a]) for f in FORMS for a in AXES),
    "harmonics": tuple((f"harm{h}_{f}_{a}", _UNIT[a]) for f in FORMS for a in AXES for h in HARMONICS),
    "diff_rms": tuple((f"diff_rms_{f}_{a}", _UNIT[a]) for f in FORMS for a in AXES),
    "stage_error_max": tuple((f"stage_error_max_{f}", "m") for f in FORMS),
}
"""The table columns of a ``compare_ff`` run, per metric name, with units: ``edge``: the residual and the
difference from the nonlinear form as one acceleration at the base's edge (:func:`edge_norm`); ``rms``: the
residual's RMS per axis; ``harmonics``: its amplitude at the odd harmonics 1-13 of 6.25 Hz; ``diff_rms``:
RMS of (this form's base acceleration - the nonlinear form's); ``stage_error_max``: the largest stage error,
each after the settle time and per form."""


def check_case(name: str, value: Any) -> None:
    """Refuse a ``case:`` key or value a :class:`Case` cannot take.

    Parameters
    ----------
    name : str
        The key without its prefix (:data:`CASE_KEYS`).
    value : object
        Its value.

    Raises
    ------
    ConfigError
        An unknown key, a value of the wrong type, a stroke or a parameter scale not > 0, a negative delay.
    """
    if name not in CASE_KEYS:
        raise ConfigError(f"unknown case key '{name}'; a compare_ff case has {', '.join(CASE_KEYS)}")
    kind = CASE_KEYS[name][0]
    ok = (isinstance(value, bool) if kind is bool else
          isinstance(value, int) and not isinstance(value, bool) if kind is int else
          isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value))
    if not ok:
        raise ConfigError(f"case:{name} must be {'a boolean' if kind is bool else 'an integer' if kind is int else 'a finite number'}, "
                          f"got {value!r}")
    if name in ("stroke_m", "param_scale") and not value > 0:
        raise ConfigError(f"case:{name} must be > 0, got {value!r}")
    if name == "delay_samples" and value < 0:
        raise ConfigError(f"case:delay_samples must be >= 0, got {value!r}")


def run_case_task(case: Mapping[str, Any], duration: float, settle: float, metrics: Sequence[str],
                  log_dir: str | None = None) -> dict[str, float]:
    """One study run: a case with every form, each compared with the nonlinear form.

    Parameters
    ----------
    case : mapping
        :data:`CASE_KEYS` -> value (the others at their defaults).
    duration : float
        Simulated time per form [s].
    settle : float
        Time left out before measuring [s].
    metrics : sequence of str
        :data:`METRICS` names to return.
    log_dir : str, optional
        Keep the residual base accelerations (after ``settle``) here, ``residual.npz`` (one array per form,
        shape (N, 6), [m/s^2, rad/s^2]).

    Returns
    -------
    dict
        The metric columns.

    Raises
    ------
    KeyboardInterrupt
        A signal stopped it; its argument names the form that was running.
    """
    c = Case(sweep="", value=math.nan, **{k: CASE_KEYS[k][0](v) for k, v in case.items()})
    results = []
    for form in FORMS:
        try:
            results.append(run_case(c, form, duration, settle))
        except KeyboardInterrupt:
            raise KeyboardInterrupt(form) from None
    pair_with_nonlinear(results)
    if log_dir is not None:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
        np.savez_compressed(Path(log_dir) / "residual.npz", **{r.form: r.signal for r in results})
    nl = results[-1]
    out: dict[str, float] = {}
    for r in results:
        f = r.form
        if "edge" in metrics:
            out[f"residual_edge_{f}"] = edge_norm(r.rms)
            out[f"diff_edge_{f}"] = edge_norm(r.diff_rms)
        for i, a in enumerate(AXES):
            if "rms" in metrics:
                out[f"rms_{f}_{a}"] = float(r.rms[i])
            if "diff_rms" in metrics:
                out[f"diff_rms_{f}_{a}"] = float(r.diff_rms[i])
            if "harmonics" in metrics:
                out.update({f"harm{h}_{f}_{a}": float(r.harmonics[i, j]) for j, h in enumerate(HARMONICS)})
        if "stage_error_max" in metrics:
            out[f"stage_error_max_{f}"] = r.stage_error_max
    assert nl.form == "nonlinear"
    return out


def results_from_table(table) -> list[Result]:
    """The :class:`Result` of every form of each ok case in a ``compare_ff`` study's table, in its order.

    Parameters
    ----------
    table : pandas.DataFrame
        ``results.parquet`` of a study of kind ``compare_ff`` keeping the metrics rms, harmonics, diff_rms and
        stage_error_max (columns ``label`` and ``group`` name the case and its sweep).

    Returns
    -------
    list of Result
        Three per case (linear, extended, nonlinear), sharing one :class:`Case`.
    """
    out = []
    for row in table[table.status == "ok"].to_dict("records"):
        settings = {k: CASE_KEYS[k][1] for k in CASE_KEYS}
        for k in CASE_KEYS:
            v = row.get(f"case:{k}")
            if v is not None and not (isinstance(v, float) and math.isnan(v)):
                settings[k] = CASE_KEYS[k][0](v)
        group = str(row.get("group") or "")
        case = Case(sweep=group, value=settings[SWEEP_KEYS.get(group, "tilt_rad")],
                    label=str(row.get("label") or row["run_id"]), **settings)
        for f in FORMS:
            r = Result(case=case, form=f)
            r.rms = np.array([row[f"rms_{f}_{a}"] for a in AXES])
            r.harmonics = np.array([[row[f"harm{h}_{f}_{a}"] for h in HARMONICS] for a in AXES])
            r.diff_rms = np.array([row[f"diff_rms_{f}_{a}"] for a in AXES])
            r.stage_error_max = float(row[f"stage_error_max_{f}"])
            out.append(r)
    return out


def study_cases(cases: Sequence[Case]) -> list[dict[str, Any]]:
    """The ``[[cases]]`` entries of a compare_ff study for these cases (label, group and the keys that differ
    from the defaults).

    Parameters
    ----------
    cases : sequence of Case
        E.g. :func:`build_cases`.

    Returns
    -------
    list of dict
    """
    out = []
    for c in cases:
        entry: dict[str, Any] = {"label": c.label, "group": c.sweep}
        for k, (_, default) in CASE_KEYS.items():
            v = getattr(c, k)
            if v != default or k == SWEEP_KEYS.get(c.sweep):
                entry[f"case:{k}"] = v
        out.append(entry)
    return out
