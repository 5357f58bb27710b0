"""Chapter 5 of the thesis on the experiment-like plant: identification, scenarios, table 5.1, figures 5.2-5.7.

1. Identifies the secondary paths of the experiment plant as ``avis identify --plant experiment``
   does, into ``<out>/identify`` (figures 5.2 leg frames, 5.3 centre-of-mass frame, 5.4 stage,
   the coherence, and ``p2_base.toml``, the identified P2_hat).
2. Runs passive, fb, fb+ff-linear, fb+ff-extended, fb+ff-nonlinear and adaptive (the base
   adaptation's filtered error through that P2_hat) on the experiment plant, the floor excited in
   z, theta_x and theta_y as the thesis's three piezos excite it, each into ``<out>/<scenario>/``.
3. Runs passive, fb and fb+ff-linear on the ideal plant (all six floor axes, as chapter 4) into
   ``<out>/ideal/<scenario>/`` with its chapter-4 figures, for the "thesis vs here" comparison.

and writes into ``<out>``:

- ``table_5_1.md`` / ``table_5_1.csv``: the PSD of a_i,x at the odd harmonics 1-13 of 6.25 Hz per
  scenario, the thesis's experimental values (passive, FB+FF) beside, and the ratios to passive;
- ``stage_error.md``: max and RMS of the stage error, passive -> FB+FF -> adaptive (thesis 3 um ->
  about 300 nm), the adaptive run also over its last quarter (after adaptation);
- ``adaptation.md``: the adaptive run against the fixed nominal feedforward over the last quarter
  of the runs, after the adaptation's transient (which the whole-run table 5.1 includes);
- ``thesis_vs_here.md``: the reductions against passive of tables 4.1 (ideal plant) and 5.1
  (experiment plant) beside the thesis's, and why absolute values differ;
- ``fig5_5_filtered_error.png`` (PSD of the base's filtered error (3.46) of passive, FB and FB+FF,
  six axes) and ``fundamental.md``: the reference's fundamental against the noise floor per axis in
  the filtered error, the measured and the true a_i (the thesis saw it in all six axes);
- ``fig5_6_psd_a_i.png`` (PSD of a_i, six axes, per scenario), ``fig5_7_stage_error.png`` (the
  peak stage error per reference period of passive, FB+FF and adaptive over the whole run, log axis,
  and the last three periods on a linear axis), and
  copies of the identification's ``fig5_2_leg_frf.png``, ``fig5_3_base_frf.png``,
  ``fig5_4_stage_frf.png``;
- ``summary.json``: the numbers above and the wall times.

An ``--out`` that already holds files, a ``--duration`` too short for the PSD at the harmonics
(1.28 s after the first second), an identification option outside its range and an unknown
``--floor`` are refused before any work (one line, exit status 2).  Exit status 1 if the
identification or a run raised (the tables hold the others), else 0.  Ctrl-C or SIGTERM stops the
study at the next sample: the interrupted run keeps its rows and summary (marked interrupted), no
later step starts, the tables and figures hold the runs that completed (the tables say which were
left out), ``summary.json`` (written atomically) has ``"status": "interrupted"``, and the exit
status is 130 or 143.

    python scripts/reproduce_chapter5.py --out out/chapter5 [--duration 20] [--seed 0]
"""

from __future__ import annotations

import argparse
import csv
import math
import shutil
import sys
import time
import traceback
from dataclasses import replace
from pathlib import Path

import numpy as np

from avis_mb.app import cli
from avis_mb.app.analysis import (HARMONICS, axis_name, coincidence_note, coincidence_ranks, coincident_groups,
                                  draw_curve, harmonic_psd, harmonic_table, line_prominence, plot_chapter4, psd,
                                  settled_start)
from avis_mb.app.scenarios import (EXPERIMENT_PATH, SETTLE_S, SimulationConfig, prepare_run_folder, simulate,
                                   write_json_atomic)
from avis_mb.io.runlog import StorageError, log_fs_hz, read_log
from avis_mb.model.coordinates import AXES
from avis_mb.model.errors import AvisError
from avis_mb.model.legs import leg_geometry, sensor_transform
from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import load_parameters

EXPERIMENT_SCENARIOS = ("passive", "fb", "fb+ff-linear", "fb+ff-extended", "fb+ff-nonlinear", "adaptive")
"""The scenarios run on the experiment plant, in table order."""
IDEAL_SCENARIOS = ("passive", "fb", "fb+ff-linear")
"""The scenarios of table 4.1 run on the ideal plant for the comparison."""
PIEZO_AXES = ("z", "theta_x", "theta_y")
"""Floor axes the thesis's three piezo actuators excite (chapter 5)."""

THESIS_4_1 = {
    "passive": (1.45e-5, 5.34e-2, 2.15e-2, 8.45e-4, 2.17e-4, 2.51e-4, 2.15e-5),
    "fb": (1.23e-5, 4.73e-3, 7.61e-3, 6.54e-4, 2.04e-4, 2.49e-4, 2.22e-5),
    "fb+ff-linear": (1.15e-9, 7.15e-7, 4.44e-6, 1.20e-6, 9.02e-7, 2.02e-6, 2.96e-7),
}
"""Thesis table 4.1 (simulation): PSD of a_i,x at harmonics 1-13 [(m/s^2)^2/Hz]."""
THESIS_5_1 = {
    "passive": (2.06e-5, 6.04e-2, 6.66e-2, 1.25e-3, 3.09e-4, 3.85e-4, 3.37e-5),
    "fb+ff-linear": (1.82e-6, 8.58e-6, 1.48e-7, 5.97e-7, 8.97e-7, 1.48e-6, 1.90e-8),
}
"""Thesis table 5.1 (experiment): PSD of a_i,x at harmonics 1-13 [(m/s^2)^2/Hz]; its FB+FF is the linear form."""
FIG_5_5_SCENARIOS = ("passive", "fb", "fb+ff-linear")
"""The curves of thesis figures 5.5 and 5.6: passive, feedback, feedback + (linear) feedforward."""
VISIBLE = 3.0
"""A line counts as above the noise floor when its PSD is this many times its neighbourhood's median."""
THESIS_STAGE_ERROR = {"passive": 3e-6, "adaptive": 300e-9}
"""Thesis chapter 5: max stage error with the passive base, and after adaptation [m]."""

WHY_DIFFERENT = """\
Why absolute values differ.  The thesis gives the reductions its controllers reached, not every
number behind them: the floor spectrum its piezos played (level and shape), the base's mass,
inertia and suspension stiffness per axis, the VCM constants, the sensor noise, the accelerometer
conditioner's filter settings and the plant's mounting errors are not given.  Here the floor is a
VC-D criterion spectrum (6.25 um/s per one-third octave band) in z, theta_x, theta_y on the
experiment plant and in all six axes on the ideal one; the base's parameters are chosen so the
suspension modes land near 35 Hz (nominal.toml, experiment.toml, each value with its source or
reason); the legs' layout (three vertical, three tangential on a 0.25 m circle), the centre of mass
40 mm above the legs' plane, mounting errors of +-0.5 mm / +-5 mrad, the sensors' 5 kHz resonance,
0.1 Hz high-pass and 3 kHz second-order low-pass are chosen in experiment.toml.  The PSD levels
therefore scale with the chosen floor and masses; compare the ratios to passive.  The ideal plant
is the controller's own model, so its feedforward cancels far more than the thesis's simulation;
the experiment plant's coupling, sensor dynamics and mounting errors, which the controller does
not know, limit it as the thesis's experiment was limited (section 6.4); effects the plant does
not model yet (README, "The experiment-like plant") are not in these numbers either."""


def _fmt(v: float) -> str:
    return f"{v:.3g}" if v == v else "-"


def _harmonic_rows(logs: dict[str, dict], f0_hz: float) -> dict[str, list[float]]:
    if not logs:
        return {}
    _, rows = harmonic_table(logs, f0_hz)
    return {r[0]: [float(v) for v in r[1:]] for r in rows}


def table_5_1(psds: dict[str, list[float]], f0_hz: float = 6.25) -> tuple[str, list[list]]:
    """Table 5.1 as markdown and CSV rows: PSD per scenario, the thesis's values beside, the ratios to passive.

    Parameters
    ----------
    psds : dict of str to list of float
        Per scenario the PSD of a_i,x at :data:`HARMONICS` [(m/s^2)^2/Hz].
    f0_hz : float, optional
        The reference's fundamental [Hz].

    Returns
    -------
    text : str
        Markdown: one row per harmonic, per scenario the PSD here, the thesis's experimental
        passive and FB+FF columns, then the ratios to passive here and in the thesis.
    rows : list of list
        CSV rows (header first): harmonic, frequency, each scenario's PSD, the thesis's columns,
        each scenario's ratio to passive and the thesis's FB+FF ratio.
    """
    names = list(psds)
    ref = psds.get("passive")
    thesis_ratio = [f / p for f, p in zip(THESIS_5_1["fb+ff-linear"], THESIS_5_1["passive"])]
    head = (["harmonic", "f [Hz]"] + [f"{n} (here)" for n in names]
            + ["passive (thesis exp.)", "FB+FF (thesis exp.)"])
    lines = [f"Table 5.1: PSD of a_i,x at the odd harmonics of {f0_hz:g} Hz [(m/s^2)^2/Hz] on the experiment "
             "plant, beside the thesis's experimental values (table 5.1; its FB+FF is the linear feedforward).", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    csv_head = (["harmonic", "f_hz"] + [f"psd_{n}" for n in names] + ["psd_thesis_passive", "psd_thesis_fb+ff"]
                + [f"ratio_{n}" for n in names if n != "passive"] + ["ratio_thesis_fb+ff"])
    rows: list[list] = [csv_head]
    for k, h in enumerate(HARMONICS):
        cells = [str(h), f"{h * f0_hz:g}"] + [_fmt(psds[n][k]) for n in names] + [
            _fmt(THESIS_5_1["passive"][k]), _fmt(THESIS_5_1["fb+ff-linear"][k])]
        lines.append("| " + " | ".join(cells) + " |")
        ratios = [psds[n][k] / ref[k] if ref else float("nan") for n in names if n != "passive"]
        rows.append([h, h * f0_hz] + [psds[n][k] for n in names] + [THESIS_5_1["passive"][k],
                                                                      THESIS_5_1["fb+ff-linear"][k]]
                    + ratios + [thesis_ratio[k]])
    if ref:
        others = [n for n in names if n != "passive"]
        rhead = ["harmonic"] + [f"{n} / passive" for n in others] + ["thesis exp. FB+FF / passive"]
        lines += ["", "Ratio to passive (run PSD / passive PSD; smaller is better):", "",
                  "| " + " | ".join(rhead) + " |", "|" + " --- |" * len(rhead)]
        for k, h in enumerate(HARMONICS):
            lines.append(f"| {h} | " + " | ".join(_fmt(psds[n][k] / ref[k]) for n in others)
                         + f" | {_fmt(thesis_ratio[k])} |")
    return "\n".join(lines), rows


def thesis_vs_here(ideal: dict[str, list[float]], experiment: dict[str, list[float]]) -> str:
    """The reductions against passive of tables 4.1 and 5.1, thesis beside here, and why the absolute values differ.

    Parameters
    ----------
    ideal, experiment : dict of str to list of float
        Per scenario the PSD of a_i,x at :data:`HARMONICS`, on the ideal and the experiment plant.

    Returns
    -------
    str
        Markdown.
    """
    head = "| table | run | source | " + " | ".join(f"h{h}" for h in HARMONICS) + " |"
    lines = ["Thesis vs here: PSD of a_i,x at the odd harmonics over passive on the same plant (run / passive).",
             "Table 4.1 is the thesis's simulation (here: the ideal plant, six floor axes); table 5.1 its "
             "experiment (here: the experiment plant, floor in z, theta_x, theta_y).", "", head,
             "|" + " --- |" * (3 + len(HARMONICS))]

    def add(table: str, thesis: dict, here: dict, runs: tuple[str, ...]) -> None:
        for run in runs:
            t = [a / b for a, b in zip(thesis[run], thesis["passive"])]
            lines.append(f"| {table} | {run} | thesis | " + " | ".join(_fmt(v) for v in t) + " |")
            if run in here and "passive" in here:
                h = [a / b for a, b in zip(here[run], here["passive"])]
                lines.append(f"| {table} | {run} | here | " + " | ".join(_fmt(v) for v in h) + " |")
            else:
                lines.append(f"| {table} | {run} | here | " + " | ".join("-" for _ in HARMONICS) + " |")

    add("4.1", THESIS_4_1, ideal, ("fb", "fb+ff-linear"))
    add("5.1", THESIS_5_1, experiment, ("fb+ff-linear",))
    lines += ["", "Absolute PSD of passive at h1 and h3 [(m/s^2)^2/Hz]: thesis simulation "
              f"{THESIS_4_1['passive'][0]:.3g}, {THESIS_4_1['passive'][1]:.3g}; thesis experiment "
              f"{THESIS_5_1['passive'][0]:.3g}, {THESIS_5_1['passive'][1]:.3g}"]
    for name, d in (("ideal plant", ideal), ("experiment plant", experiment)):
        if "passive" in d:
            lines[-1] += f"; here, {name} {d['passive'][0]:.3g}, {d['passive'][1]:.3g}"
    lines[-1] += "."
    return "\n".join(lines) + "\n\n" + WHY_DIFFERENT + "\n"


def stage_errors(logs: dict[str, dict], settle_s: float = 1.0) -> dict[str, dict[str, float]]:
    """Max and RMS of the stage error per run after ``settle_s``, and over the last quarter of the run.

    Parameters
    ----------
    logs : dict of str to mapping
        Run logs by scenario (``stage_error`` [m]).
    settle_s : float, optional
        Start-up transient left out [s].

    Returns
    -------
    dict
        Per scenario ``max_m``, ``rms_m`` (after ``settle_s``), ``last_quarter_max_m``,
        ``last_quarter_rms_m`` [m].
    """
    out = {}
    for name, log in logs.items():
        e = np.asarray(log["stage_error"])
        s = e[settled_start(log, settle_s):]
        q = e[int(0.75 * len(e)):]
        out[name] = {"max_m": float(np.nanmax(np.abs(s))), "rms_m": float(np.sqrt(np.nanmean(s**2))),
                     "last_quarter_max_m": float(np.nanmax(np.abs(q))),
                     "last_quarter_rms_m": float(np.sqrt(np.nanmean(q**2)))}
    return out


def last_quarter_harmonics(logs: dict[str, dict], f0_hz: float) -> dict[str, list[float]]:
    """PSD of a_i,x at the odd harmonics over the last quarter of each run (after the adaptation's convergence).

    Parameters
    ----------
    logs : dict of str to run log
        Per scenario.
    f0_hz : float
        The reference's fundamental [Hz].

    Returns
    -------
    dict of str to list of float
        Per scenario, the PSD at :data:`HARMONICS` [(m/s^2)^2/Hz].
    """
    out = {}
    for name, log in logs.items():
        x = np.asarray(log["a_i_true"])[:, 0]
        values, _ = harmonic_psd(x[int(0.75 * len(x)):], log_fs_hz(log), f0_hz)
        out[name] = [values[h] for h in HARMONICS]
    return out


def adaptation_table(last: dict[str, list[float]]) -> str:
    """Markdown: the adaptive run against the fixed nominal feedforward over the last quarter of the runs.

    Parameters
    ----------
    last : dict of str to list of float
        :func:`last_quarter_harmonics` of at least ``fb+ff-linear`` and ``adaptive``.

    Returns
    -------
    str
        The table, or an empty string if either run is missing.
    """
    if "adaptive" not in last or "fb+ff-linear" not in last:
        return ""
    lines = ["Adaptation on the experiment plant: PSD of a_i,x at the odd harmonics over the last quarter of "
             "the run [(m/s^2)^2/Hz], the adaptive run (W from 10 % of nominal) against the fixed nominal "
             "feedforward (the whole-run values of table 5.1 include the adaptation's transient).", "",
             "| harmonic | passive | fb+ff-linear | adaptive | adaptive / fb+ff-linear |",
             "| --- | --- | --- | --- | --- |"]
    for k, h in enumerate(HARMONICS):
        ff, ad = last["fb+ff-linear"][k], last["adaptive"][k]
        pa = last["passive"][k] if "passive" in last else float("nan")
        lines.append(f"| {h} | {_fmt(pa)} | {_fmt(ff)} | {_fmt(ad)} | {_fmt(ad / ff)} |")
    return "\n".join(lines) + "\n"


def filtered_errors(logs: dict[str, dict], p2_path: Path | None) -> dict[str, np.ndarray]:
    """The base's filtered error (3.46), N P2_hat^-1 e_i, of each run, as the adaptation would see it.

    The twelve readings are turned into the base's axes with the controller's nominal geometry
    (:class:`controllers.leg_frames.LegFrames`' matrix), and N P2_hat^-1 is the base adaptation's own
    filter (:class:`controllers.base_adaptation.BaseErrorFilter`, with its delay), with the identified
    P2_hat when there is one, else the controller's model.

    Parameters
    ----------
    logs : dict of str to dict
        Run logs of the experiment plant by scenario (``a_i_meas`` along the six legs).
    p2_path : Path or None
        ``p2_base.toml`` of the identification, or None for the model's P2.

    Returns
    -------
    dict of str to ndarray, shape (N, 6)
        N P2_hat^-1 e_i per run [V].
    """
    from controllers.base_adaptation import BaseErrorFilter
    from identification.experiment import load_p2_base

    params = load_parameters(EXPERIMENT_PATH)  # the controller's knowledge, as in the runs
    model = AvisModel(params)
    to_axes = sensor_transform(leg_geometry(params), "base").to_body
    p2 = load_p2_base(p2_path) if p2_path is not None and p2_path.exists() else None
    out = {}
    for name, log in logs.items():
        err = BaseErrorFilter(model, 1, p2=p2)
        a = np.asarray(log["a_i_meas"]) @ to_axes.T
        v, reg = np.zeros(6), np.zeros(1)
        e = np.empty_like(a)
        for k in range(len(a)):  # N [0 - P2_hat^-1 a_i]: the voltage term left out, as (3.46) has it
            e[k] = -err.step(a[k], v, reg)[0]
        out[name] = e
    return out


def fundamental_table(signals: dict[str, dict[str, np.ndarray]], fs_hz: float, f0_hz: float,
                      settle_s: float = 1.0) -> tuple[str, dict]:
    """The reference's fundamental against the noise floor per axis (thesis figure 5.5: "visible in all directions").

    Parameters
    ----------
    signals : dict of str to dict of str to ndarray, shape (N, 6)
        Per signal name (e.g. "a_i measured") the runs' arrays by scenario, in the base's axes.
    fs_hz, f0_hz : float
        Sample rate and the reference's fundamental [Hz].
    settle_s : float, optional
        Start-up transient left out [s].

    Returns
    -------
    text : str
        Markdown: :func:`avis_mb.app.analysis.line_prominence` per signal, scenario and axis, those
        at or above :data:`VISIBLE` in bold.
    values : dict
        The same numbers, ``values[signal][scenario][axis]``.
    """
    start = int(settle_s * fs_hz)
    values: dict = {}
    lines = [f"The stage's fundamental ({f0_hz:g} Hz) against the noise floor around it: PSD at {f0_hz:g} Hz over "
             f"the median PSD 3-10 bins either side (resolution {f0_hz / 16:g} Hz; about 1: no line; bold: "
             f"at least {VISIBLE:g}, above the noise floor).", ""]
    for sig_name, runs in signals.items():
        values[sig_name] = {}
        lines += [f"**{sig_name}**", "", "| run | " + " | ".join(AXES) + " |", "| --- |" + " --- |" * len(AXES)]
        for name, x in runs.items():
            try:
                ratio, _ = line_prominence(x[start if len(x) > 2 * start else 0:], fs_hz, f0_hz)
            except ValueError as exc:  # a run too short for the resolution: say so in the table
                lines.append(f"| {name} | {exc} |" + " |" * (len(AXES) - 1))
                continue
            values[sig_name][name] = dict(zip(AXES, map(float, ratio)))
            lines.append(f"| {name} | " + " | ".join(f"**{r:.3g}**" if r >= VISIBLE else f"{r:.3g}" for r in ratio)
                         + " |")
        lines.append("")
    return "\n".join(lines), values


FIG_RTOL = 0.05
"""Curves of the chapter-5 spectra closer than this (relative, point by point) are drawn as coinciding: on
their log axes of 10 to 30 decades, 5 % is 0.02 decades, less than a line's width."""
RUN_WORDS = {"passive": "base not controlled", "fb": "skyhook feedback on the base",
             "fb+ff-linear": "skyhook + linear feedforward (thesis)",
             "fb+ff-extended": "skyhook + extended (re-linearised) feedforward",
             "fb+ff-nonlinear": "skyhook + nonlinear (inverse-dynamics) feedforward"}
"""What each scenario's controller does, for the figures' legends."""


def _colour(name: str) -> str:
    """A scenario's colour, the same in every figure."""
    return f"C{EXPERIMENT_SCENARIOS.index(name) if name in EXPERIMENT_SCENARIOS else 9}"


def _run_words(name: str, log: dict | None = None) -> str:
    """A scenario's name and what it does, for a legend (the adaptive run: its start value and switch-on)."""
    if name == "adaptive":
        config = (log or {}).get("attrs", {}).get("config") or {}
        fraction, start = config.get("adapt_fraction", 0.1), config.get("adapt_start_s", 1.0)
        return f"adaptive: fb+ff-linear adapted from {start:g} s, starting at {100 * fraction:g} % of nominal"
    return f"{name}: {RUN_WORDS[name]}" if name in RUN_WORDS else name


def _axis_title(axis: str, what: str) -> str:
    """A panel's title: the signal, the axis as a figure writes it, and the axis in words."""
    words = f"rotation about {axis[-1]}" if axis.startswith("theta_") else f"along {axis}"
    return f"{what},{axis_name(axis)}: {words}"


def _psd_panels(plt, spectra: dict[str, tuple[np.ndarray, np.ndarray]], labels: dict[str, str], what: str,
                unit: dict[str, str], f0_hz: float, band: tuple[float, float] | None = None):
    """Six log-log panels of spectra per axis; coinciding curves drawn apart.  Returns (fig, axes, note)."""
    names = list(spectra)
    shown = {n: (f > 0) & ((f >= band[0]) & (f <= band[1]) if band else True) for n, (f, p) in spectra.items()}
    panels = [{n: p[shown[n], i] for n, (f, p) in spectra.items()} for i in range(6)]
    groups = [coincident_groups(panel, rtol=FIG_RTOL) for panel in panels]
    ranks = coincidence_ranks(names, groups)
    members = {n for gs in groups for g in gs for n in g}
    lo_f = min(f[shown[n]][0] for n, (f, p) in spectra.items())
    hi_f = max(f[shown[n]][-1] for n, (f, p) in spectra.items())
    note = coincidence_note(groups, [axis_name(a) for a in AXES], f"{lo_f:.3g}-{hi_f:.4g} Hz", FIG_RTOL)
    fig, axes = plt.subplots(3, 2, figsize=(12, 11.5), sharex=True)
    for i, ax in enumerate(axes.T.ravel()):
        for n, (f, p) in spectra.items():
            draw_curve(ax, f[shown[n]], p[shown[n], i], ranks[n], n in members, lw=0.7, color=_colour(n),
                       label=labels[n] if i == 0 else None)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(_axis_title(AXES[i], what), fontsize=10)
        ax.set_ylabel(f"PSD [{unit[AXES[i]]}]")
        ax.axvline(f0_hz, color="k", lw=0.5, ls=":")
        if band:
            ax.set_xlim(*band)
        ax.grid(True, which="major", alpha=0.3)
        ax.grid(True, which="minor", alpha=0.1)
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    fig.legend(loc="lower center", ncol=2, fontsize=8.5, frameon=False)
    return fig, axes, note


def _finish(fig, lines: list[str], path: Path, legend_rows: int) -> Path:
    """Title of wrapped lines, room for a figure legend below, written and closed."""
    import textwrap

    import matplotlib.pyplot as plt

    text = "\n".join(textwrap.fill(line, 135) for line in lines if line)
    fig.suptitle(text, fontsize=10)
    w, h = fig.get_size_inches()
    top = 0.45 + 0.19 * (text.count("\n") + 1)
    fig.subplots_adjust(left=0.8 / w, right=1 - 0.2 / w, top=1 - top / h, bottom=(0.65 + 0.2 * legend_rows) / h,
                        hspace=0.28, wspace=0.22)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _plot_filtered_error(errors: dict[str, np.ndarray], fs_hz: float, out: Path, f0_hz: float, p2_name: str,
                         settle_s: float = 1.0) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    start = int(settle_s * fs_hz)
    band = (1.0, 2000.0)
    spectra = {name: psd(e[start if len(e) > 2 * start else 0:], fs_hz) for name, e in errors.items()}
    span = {name: (start if len(e) > 2 * start else 0) / fs_hz for name, e in errors.items()}
    labels = {n: _run_words(n) for n in spectra}
    fig, axes, note = _psd_panels(plt, spectra, labels, "filtered error e_f", {a: "V$^2$/Hz" for a in AXES}, f0_hz,
                                  band)
    for i, ax in enumerate(axes.T.ravel()):
        shown = [p[(f >= band[0]) & (f <= band[1]), i] for f, p in spectra.values()]
        lo, hi = min(s.min() for s in shown), max(s.max() for s in shown)
        if hi > 0:
            ax.set_ylim(max(lo, hi * 1e-12) / 3, hi * 3)
    starts = sorted(set(span.values()))
    res = next(iter(spectra.values()))[0][1]
    lines = ["Experiment plant: PSD of the base's filtered error e_f = N [0 - P2_hat^-1 a_i] ((3.46) without the "
             "voltage term; like thesis fig. 5.5) per axis, in volts of the base VCMs; a_i: the base accelerometers' "
             f"readings in the base's axes; P2_hat: {p2_name}; N: the noise-shaping band-pass, 5-500 Hz; "
             f"Welch, Hann, resolution {res:.3g} Hz, from t = {', '.join(f'{s:g}' for s in starts)} s to the end; "
             f"dotted vertical line: the reference's {f0_hz:g} Hz", note]
    return _finish(fig, lines, out / "fig5_5_filtered_error.png", (len(spectra) + 1) // 2)


def _plot(logs: dict[str, dict], out: Path, f0_hz: float, settle_s: float = 1.0) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    units = {a: "(m/s$^2$)$^2$/Hz" if not a.startswith("theta_") else "(rad/s$^2$)$^2$/Hz" for a in AXES}
    paths = []
    spectra, windows = {}, set()
    for name, log in logs.items():
        k0 = settled_start(log, settle_s)
        spectra[name] = psd(log["a_i_true"][k0:], log_fs_hz(log))
        t = np.asarray(log["t"])
        windows.add(f"{t[k0]:.3g}-{t[-1]:.3g} s")
    fig, axes, note = _psd_panels(plt, spectra, {n: _run_words(n, logs[n]) for n in spectra}, "a_i", units, f0_hz)
    res = next(iter(spectra.values()))[0][1]
    paths.append(_finish(fig, [
        "Experiment plant: PSD of the base acceleration a_i (true, the plant's) per axis and scenario (like thesis "
        f"fig. 5.6); Welch, Hann, resolution {res:.3g} Hz, over t = {', '.join(sorted(windows))} (the first "
        f"{settle_s:g} s left out: start-up transient; the adaptive run's window holds its adaptation's start-up, as "
        f"table 5.1 does); dotted vertical line: the reference's {f0_hz:g} Hz", note], out / "fig5_6_psd_a_i.png",
        (len(logs) + 1) // 2))

    shown = [n for n in ("passive", "fb+ff-linear", "adaptive") if n in logs]
    if not shown:
        return paths
    period = 1.0 / f0_hz
    fig, (left, right) = plt.subplots(1, 2, figsize=(14, 6.2), gridspec_kw={"width_ratios": [3, 2]})
    end = min(float(np.asarray(logs[n]["t"])[-1]) for n in shown)
    zoom_from = max(end - 3 * period, 0.0)
    for name in shown:
        t, e = np.asarray(logs[name]["t"]), np.asarray(logs[name]["stage_error"])
        m = max(int(round(log_fs_hz(logs[name]) / f0_hz)), 1)  # one reference period
        k = len(e) // m
        env = np.abs(e[:k * m]).reshape(k, m).max(axis=1) * 1e9
        left.semilogy(t[:k * m].reshape(k, m)[:, 0], env, color=_colour(name), lw=1.1, drawstyle="steps-post",
                      label=_run_words(name, logs[name]))
        z = (t >= zoom_from) & (t <= end)
        right.plot(t[z], e[z] * 1e9, color=_colour(name), lw=0.9)
    if "adaptive" in logs:
        config = logs["adaptive"].get("attrs", {}).get("config") or {}
        on = float(config.get("adapt_start_s", 1.0))
        left.axvline(on, color=_colour("adaptive"), ls=":", lw=1.2,
                     label=f"adaptive: adaptation switched on ({on:g} s)")
    left.axvspan(zoom_from, end, color="0.85", alpha=0.6, lw=0, label="zoom on the right")
    left.set_xlabel("time [s]")
    left.set_ylabel(f"largest |r - x_m| in each reference period ({period:.3g} s) [nm]")
    left.set_title("Whole run: peak stage error per period of the reference (log axis)", fontsize=10)
    left.grid(True, which="both", alpha=0.3)
    right.axhline(0.0, color="0.6", lw=0.6)
    right.set_xlabel("time [s]")
    right.set_ylabel("stage error r - x_m [nm]")
    right.set_title(f"Zoom: the last {end - zoom_from:.2g} s (3 periods), linear axis", fontsize=10)
    right.grid(True, alpha=0.3)
    handles, names = left.get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=2, fontsize=9, frameon=False)
    paths.append(_finish(fig, [
        "Experiment plant: stage error r - x_m (the reference minus the stage's true displacement on the base), "
        "passive base -> FB+FF -> adaptive (like thesis fig. 5.7); the adaptive run starts far off (its feedforward "
        "at a fraction of nominal), so its start-up sets the left panel's scale: the right panel shows the end of "
        "the runs on a linear axis"], out / "fig5_7_stage_error.png", (len(handles) + 1) // 2))
    return paths


def main(argv: list[str] | None = None) -> int:
    """Identify, run the scenarios on both plants, write the tables and figures; returns the exit status."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path, help="output folder, new or empty (required)")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per scenario (default 20)")
    ap.add_argument("--seed", type=int, default=0,
                    help="seed of the identification and of every run's floor and sensor noise (default 0)")
    ap.add_argument("--floor", default="VC-D", help="floor criterion (default VC-D)")
    ap.add_argument("--id-period", type=float, default=1.0,
                    help="identification: multisine period [s] (default 1, as avis identify)")
    ap.add_argument("--id-periods", type=int, default=4,
                    help="identification: periods per leg, the first left out (default 4, as avis identify)")
    ap.add_argument("--id-force", action="store_true",
                    help="identification: write P2_hat from a poor fit too (default: refuse it)")
    ap.add_argument("--jobs", type=int, default=1,
                    help="identification: processes for the six leg experiments (default 1)")
    ap.add_argument("--no-ideal", action="store_true",
                    help="skip the ideal-plant runs of table 4.1 (default: run them)")
    args = ap.parse_args(argv)
    f0 = SimulationConfig().frequency_hz
    shortest = round(SETTLE_S + 8 / f0, 9)  # table 5.1: one Welch segment at f0 / 8 after the settle time
    for refused, message in (
            (not (math.isfinite(args.duration) and args.duration >= shortest),
             f"--duration must be a finite number >= {shortest:g} s (the PSD at the harmonics needs {8 / f0:g} s, "
             f"8 periods of {f0:g} Hz, after the first {SETTLE_S:g} s), got {args.duration:g}"),
            (not (math.isfinite(args.id_period) and args.id_period > 0),
             f"--id-period must be a finite number > 0 s, got {args.id_period:g}"),
            (args.id_periods < 3, f"--id-periods must be >= 3 (one transient, two to average), got {args.id_periods}"),
            (args.jobs < 1, f"--jobs must be >= 1, got {args.jobs}")):
        if refused:
            print(f"reproduce_chapter5: error: {message}", file=sys.stderr)
            return 2
    if args.out.is_dir() and any(args.out.iterdir()):  # a file: prepare_run_folder says so below
        print(f"reproduce_chapter5: error: --out {args.out} already holds files; name a new or empty folder",
              file=sys.stderr)
        return 2
    out = args.out
    plan = [("experiment", name, out / name, PIEZO_AXES) for name in EXPERIMENT_SCENARIOS]
    if not args.no_ideal:
        plan += [("ideal", name, out / "ideal" / name, AXES) for name in IDEAL_SCENARIOS]
    configs = {(plant, name): SimulationConfig(scenario=name, duration=args.duration, seed=args.seed,
                                               floor_level=args.floor, floor_axes=axes, plant=plant)
               for plant, name, _, axes in plan}
    try:
        for cfg in configs.values():
            cfg.validate()
        prepare_run_folder(out)
    except AvisError as exc:
        print(f"reproduce_chapter5: error: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, StorageError) else 2
    t_start = time.perf_counter()
    wall: dict[str, float] = {}
    failed: list[str] = []
    folders = {"identify": out / "identify", **{f"{plant}/{name}": folder for plant, name, folder, _ in plan}}
    steps = list(folders)  # in the order they run
    stopped: str | None = None  # the step a signal stopped
    p2 = out / "identify" / "p2_base.toml"
    exp_logs, ideal_logs = {}, {}

    def run(plant: str, name: str, folder: Path) -> dict | None:
        nonlocal stopped
        cfg = configs[plant, name]
        if name == "adaptive" and p2.exists():
            cfg = replace(cfg, p2_base=str(p2))
        t1 = time.perf_counter()
        try:
            if simulate(cfg, folder, progress=False)["interrupted"]:
                stopped = f"{plant}/{name}"
                return None
            log = read_log(folder / "run.h5")
        except KeyboardInterrupt:  # before or after the run's loop: that run is left out as well
            stopped = f"{plant}/{name}"
            return None
        except Exception as exc:  # noqa: BLE001 - the table holds the others; the status says so
            traceback.print_exc()
            failed.append(f"{plant}/{name}: {type(exc).__name__}: {exc}")
            return None
        finally:
            wall[f"{plant}/{name}"] = time.perf_counter() - t1
        print(f"{plant:<10} {name:<16} {wall[f'{plant}/{name}']:.1f} s", flush=True)
        return log

    with cli.StopSignals() as stop:
        t0 = time.perf_counter()
        id_argv = ["identify", "--plant", "experiment", "--out", str(out / "identify"), "--seed", str(args.seed),
                   "--period", str(args.id_period), "--periods", str(args.id_periods), "--jobs", str(args.jobs)]
        if args.id_force:
            id_argv.append("--force")
        try:
            id_status = cli.main(id_argv)
        except KeyboardInterrupt:
            id_status, stopped = stop.status, "identify"
        except Exception:  # a bug in the identification: keep going with the runs, report it
            traceback.print_exc()
            id_status = 1
        wall["identify"] = time.perf_counter() - t0
        if id_status in (130, 143):  # stopped by a signal, whichever handler caught it
            stopped = "identify"
        elif id_status != 0 or not p2.exists():
            failed.append(f"identify (status {id_status})")
            print("reproduce_chapter5: the identification failed; adaptive runs with the controller's nominal P2",
                  file=sys.stderr)
        for plant, name, folder, _ in plan:
            if stopped is not None:
                break
            log = run(plant, name, folder)
            if log is not None:
                (exp_logs if plant == "experiment" else ideal_logs)[name] = log
    signal_status = (stop.status if stop.signum is not None else id_status) if stopped is not None else None
    for fig in ("fig5_2_leg_frf.png", "fig5_3_base_frf.png", "fig5_4_stage_frf.png"):
        if (out / "identify" / fig).exists():
            shutil.copyfile(out / "identify" / fig, out / fig)
    note = ""
    if stopped is not None:
        by = stop.name or {130: "SIGINT", 143: "SIGTERM"}.get(id_status, "SIGINT")
        later = steps[steps.index(stopped) + 1:]
        note = (f"INTERRUPTED by {by} during {stopped}: that step (its files are in {folders[stopped]}, marked "
                f"interrupted) and the ones after it ({', '.join(later) or 'none'}) are not in these tables.")
        if not exp_logs and not ideal_logs:
            write_json_atomic(out / "summary.json", {
                "status": "interrupted", "interrupted": stopped, "not_run": later, "duration_s": args.duration,
                "seed": args.seed, "failed": failed, "wall_time_s": wall})
            print(f"reproduce_chapter5: {note} No table written; {out / 'summary.json'} says so.", file=sys.stderr)
            return signal_status
    if ideal_logs:
        plot_chapter4(ideal_logs, out / "ideal")

    exp_psd = _harmonic_rows(exp_logs, f0)
    ideal_psd = _harmonic_rows(ideal_logs, f0)
    text, rows = table_5_1(exp_psd, f0)
    tail = f"\n\n{note}\n" if note else "\n"  # every table says which runs a signal left out
    (out / "table_5_1.md").write_text(text + tail)
    with open(out / "table_5_1.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(rows)

    errs = stage_errors(exp_logs)
    lines = ["Stage error on the experiment plant (after the first second; adaptive also over the last quarter "
             "of the run, after adaptation), thesis: 3 um with the passive base -> about 300 nm adapted.", "",
             "| run | max [nm] | RMS [nm] | last quarter max [nm] | last quarter RMS [nm] | thesis max [nm] |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name in ("passive", "fb", "fb+ff-linear", "fb+ff-extended", "fb+ff-nonlinear", "adaptive"):
        if name in errs:
            e = errs[name]
            th = THESIS_STAGE_ERROR.get(name)
            lines.append(f"| {name} | {e['max_m'] * 1e9:.4g} | {e['rms_m'] * 1e9:.4g} | "
                         f"{e['last_quarter_max_m'] * 1e9:.4g} | {e['last_quarter_rms_m'] * 1e9:.4g} | "
                         + (f"{th * 1e9:.0f}" if th else "-") + " |")
    (out / "stage_error.md").write_text("\n".join(lines) + tail)
    last = last_quarter_harmonics(exp_logs, f0)
    adaptation = adaptation_table(last)
    if adaptation:
        (out / "adaptation.md").write_text(adaptation + tail[1:])
    comparison = thesis_vs_here(ideal_psd, exp_psd)
    (out / "thesis_vs_here.md").write_text(comparison + tail[1:])
    figures = _plot(exp_logs, out, f0) if exp_logs else []
    fundamental: dict = {}
    curves = {name: exp_logs[name] for name in FIG_5_5_SCENARIOS if name in exp_logs}
    if curves:
        fs = log_fs_hz(next(iter(curves.values())))
        errors = filtered_errors(curves, p2 if p2.exists() else None)
        figures.append(_plot_filtered_error(errors, fs, out, f0, "identified" if p2.exists() else "the model's"))
        to_axes = sensor_transform(leg_geometry(load_parameters(EXPERIMENT_PATH)), "base").to_body
        text_f, fundamental = fundamental_table(
            {"filtered error N P2_hat^-1 e_i (fig. 5.5)": errors,
             "a_i measured (the twelve readings in the base's axes, fig. 5.6)":
                 {n: np.asarray(lg["a_i_meas"]) @ to_axes.T for n, lg in curves.items()},
             "a_i true": {n: np.asarray(lg["a_i_true"]) for n, lg in curves.items()}}, fs, f0)
        (out / "fundamental.md").write_text(text_f + tail)
    wall["total"] = time.perf_counter() - t_start
    status = "interrupted" if stopped is not None else "failed" if failed else "complete"
    summary = {"status": status, "interrupted": stopped,
               "not_run": steps[steps.index(stopped) + 1:] if stopped is not None else [],
               "duration_s": args.duration, "seed": args.seed, "floor": args.floor,
               "experiment_floor_axes": list(PIEZO_AXES), "p2_base": str(p2) if p2.exists() else None,
               "psd_a_i_x_harmonics": {"experiment": exp_psd, "ideal": ideal_psd},
               "psd_a_i_x_harmonics_last_quarter": {"experiment": last}, "stage_error": errs,
               "fundamental_prominence": fundamental,
               "failed": failed, "figures": [str(p) for p in figures], "wall_time_s": wall}
    write_json_atomic(out / "summary.json", summary)
    print(text, "", "\n".join(lines), "", adaptation, comparison, (out / "fundamental.md").read_text()
          if (out / "fundamental.md").exists() else "", sep="\n")
    print(f"wall time {wall['total']:.1f} s; files in {out}")
    if failed:
        print("failed: " + "; ".join(failed), file=sys.stderr)
    if stopped is not None:
        print(f"reproduce_chapter5: {note}", file=sys.stderr)
        return signal_status
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
