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
from avis_mb.model.errors import ConfigError

__all__ = ["settled_start", "psd", "StreamingWelch", "harmonic_psd", "line_prominence", "harmonic_table",
           "measurement_window", "reference_frequency", "run_signals", "stage_error_stats", "axis_name",
           "max_relative_difference", "coincident_groups", "coincidence_ranks", "coincidence_note", "draw_curve",
           "plot_chapter4", "chapter4_figures", "plot_identifiability", "HARMONICS", "COINCIDE_RTOL",
           "ADAPTED_FRACTION"]

Array = NDArray[np.float64]
HARMONICS = (1, 3, 5, 7, 9, 11, 13)
_UNITS = {a: ("m/s$^2$" if i < 3 else "rad/s$^2$") for i, a in enumerate(AXES)}
COINCIDE_RTOL = 1e-3
"""Curves whose relative difference stays below this over what a figure shows are drawn as coinciding [1]."""
ADAPTED_FRACTION = 0.75
"""An adaptive run is measured from this fraction of its length on (its last quarter), after the
adaptation converged (:func:`measurement_window`)."""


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


def axis_name(axis: str) -> str:
    """An axis of :data:`AXES` as a figure writes it: x, y, z, θx, θy, θz.

    Parameters
    ----------
    axis : str
        One of :data:`AXES`.

    Returns
    -------
    str
    """
    return axis.replace("theta_", "\u03b8")


def _axis_words(axis: str, what: str = "acceleration") -> str:
    """'acceleration along x' or 'angular acceleration about x'."""
    return f"angular {what} about {axis[-1]}" if axis.startswith("theta_") else f"{what} along {axis}"


def _adaptation_start(log: Mapping[str, Any]) -> float | None:
    """When the adaptation of an ``adaptive`` run switched on [s], from its attributes; None for another run."""
    attrs = log.get("attrs", {})
    if attrs.get("scenario") != "adaptive":
        return None
    config = attrs.get("config")
    return float(config.get("adapt_start_s", 1.0)) if isinstance(config, dict) else 1.0


def reference_frequency(log: Mapping[str, Any], default: float = 6.25) -> float:
    """The stage reference's fundamental of a run [Hz], from its ``config`` attribute.

    Parameters
    ----------
    log : mapping
        A run log as read by :func:`avis_mb.io.runlog.read_log`.
    default : float, optional
        For a log that does not record it [Hz] (the thesis's 6.25 Hz).

    Returns
    -------
    float
    """
    config = log.get("attrs", {}).get("config")
    value = config.get("frequency_hz") if isinstance(config, dict) else None
    return float(value) if value else float(default)


def measurement_window(log: Mapping[str, Any], settle_s: float = 1.0,
                       adapted_from_s: float | None = None) -> tuple[int, str]:
    """Where a run's figures and table rows are measured: its first row and the window in words.

    A run without adaptation is measured after its start-up transient (:func:`settled_start`).  An
    ``adaptive`` run (its ``scenario`` attribute) is measured after its adaptation converged, not
    across its switch-on: from ``adapted_from_s`` if given, else over the last quarter of the run
    (:data:`ADAPTED_FRACTION`; from 15 s in a 20 s run whose adaptation switched on at 1 s), but
    not before switch-on + ``settle_s`` (a run too short for that: its last quarter, or from
    switch-on if that is later).

    Parameters
    ----------
    log : mapping
        A run log as read by :func:`avis_mb.io.runlog.read_log` (``t`` and ``attrs`` are used).
    settle_s : float, optional
        Start-up transient left out [s].
    adapted_from_s : float, optional
        An adaptive run's window starts here [s] (must lie inside the run).

    Returns
    -------
    start : int
        Index of the first row of the window (it ends with the run).
    text : str
        The window, e.g. ``"1-20 s"`` or ``"15-20 s (the last quarter; adaptation on at 1 s)"``.

    Raises
    ------
    ConfigError
        ``adapted_from_s`` at or beyond the end of the run, or negative.
    """
    fs = log_fs_hz(log)
    n = len(log["t"])
    end_s = n / fs
    on = _adaptation_start(log)
    if on is None:
        start = settled_start(log, settle_s)
        why = "" if start else " (the whole run: too short to leave the start-up transient out)"
        return start, f"{start / fs:g}-{end_s:g} s{why}"
    if adapted_from_s is not None:
        if not 0 <= adapted_from_s < end_s:
            raise ConfigError(f"--adapted-from {adapted_from_s:g} s: must lie inside the adaptive run "
                              f"(0-{end_s:g} s)")
        start = int(round(adapted_from_s * fs))
        return start, f"{start / fs:g}-{end_s:g} s (adaptation on at {on:g} s)"
    quarter = ADAPTED_FRACTION * end_s
    start_s = max(on + settle_s, quarter) if on + settle_s < end_s else max(on, quarter)
    start = int(round(start_s * fs))
    part = "the last quarter" if start_s == quarter else f"from {start_s - on:g} s after switch-on"
    return start, f"{start / fs:g}-{end_s:g} s ({part}; adaptation on at {on:g} s)"


def run_signals(log: Mapping[str, Any]) -> dict[str, Any]:
    """The base acceleration and the stage error a run log holds: the true ones, else the measured ones.

    A simulated run logs the true signals; a run against a target (``avis control``) has NaN there
    and is shown with what the controller saw: the base accelerometers ``a_i_meas`` and the
    reference minus the encoder, r[k - d] - x_m_meas[k] with d the controller's
    ``io.adc_delay_samples`` (the reading is d samples old), as :func:`avis_mb.app.scenarios.summarize`.

    Parameters
    ----------
    log : mapping
        A run log as read by :func:`avis_mb.io.runlog.read_log` (possibly thinned, or with some channels).

    Returns
    -------
    dict
        ``a_i`` (N, 6) [m/s^2, rad/s^2] or None; ``a_i_source``: "true" or "measured" (or "");
        ``stage_error`` (N,) [m] or None; ``error_source``; ``measured``: True if either is measured;
        ``missing``: what the log lacks, in words.
    """
    out: dict[str, Any] = {"a_i": None, "a_i_source": "", "stage_error": None, "error_source": "",
                           "measured": False, "missing": []}
    a = log.get("a_i_true")
    if a is not None and np.isfinite(a).any():
        out.update(a_i=a, a_i_source="true")
    elif log.get("a_i_meas") is not None:
        out.update(a_i=log["a_i_meas"], a_i_source="measured", measured=True)
    else:
        out["missing"].append("no base acceleration (neither a_i_true nor a_i_meas): no spectra")
    e = log.get("stage_error")
    if e is not None and np.isfinite(e).any():
        out.update(stage_error=e, error_source="true")
    elif log.get("r") is not None and log.get("x_m_meas") is not None:
        attrs = log.get("attrs", {})
        ctrl = attrs.get("controller_parameters")
        delay = int(ctrl["io"]["adc_delay_samples"]) if isinstance(ctrl, dict) else 0
        every = int(attrs.get("log_every", 1))
        if delay % every:
            out["missing"].append(f"no stage error: the encoder reads {delay} sample(s) late and the log keeps "
                                  f"every {every}th sample, so the reference it belongs to is not in the log")
        else:
            d = delay // every
            r, x = log["r"][:, 0], log["x_m_meas"]
            err = np.full(len(x), np.nan)
            err[d:] = r[:len(x) - d] - x[d:]
            out.update(stage_error=err, error_source="measured", measured=True)
    else:
        out["missing"].append("no stage error (neither stage_error nor r and x_m_meas)")
    return out


def stage_error_stats(error: Array, start: int = 0) -> tuple[float, float]:
    """RMS and largest absolute value of a stage error from row ``start`` on (NaN rows left out).

    Parameters
    ----------
    error : ndarray, shape (N,)
        Stage error [m].
    start : int, optional
        First row.

    Returns
    -------
    rms, peak : float
        [m]; NaN if no finite row is left.
    """
    e = np.asarray(error, dtype=float)[start:]
    e = e[np.isfinite(e)]
    if not len(e):
        return float("nan"), float("nan")
    return float(np.sqrt(np.mean(e**2))), float(np.max(np.abs(e)))


def harmonic_table(logs: Mapping[str, Mapping[str, Any]], f0_hz: float = 6.25, signal: str = "a_i_true",
                   axis: int = 0, settle_s: float = 1.0,
                   windows: Mapping[str, tuple[int, str]] | None = None) -> tuple[str, list[list[Any]]]:
    """Table 4.1 for a set of runs: markdown text and rows (run, PSD at each odd harmonic).

    Each run is measured over its window: as given in ``windows``, else after the first
    ``settle_s`` seconds (if the run is long enough, :func:`settled_start`).  The markdown says
    which window each row uses.

    Parameters
    ----------
    logs : mapping of str to mapping
        Run logs (as read by :func:`avis_mb.io.runlog.read_log`) by run name.
    f0_hz : float, optional
        Fundamental, the reference's frequency [Hz].
    signal : str, optional
        Logged channel, shape (N, 6) (default the true base acceleration ``a_i_true`` [m/s^2, rad/s^2]);
        "auto": the true base acceleration where the log has it, else the accelerometers
        (:func:`run_signals`), the row saying which.
    axis : int, optional
        Column of ``signal``, an index into ``AXES`` (0: x).
    settle_s : float, optional
        Start-up transient left out [s], see :func:`settled_start`.
    windows : mapping of str to (int, str), optional
        Per run name, its first row and the window in words (:func:`measurement_window`).

    Returns
    -------
    text : str
        Markdown table with a caption naming signal, unit, resolution and each row's window.
    rows : list of list
        Per run: name, then the PSD at each of ``HARMONICS`` [unit^2/Hz].

    Raises
    ------
    ConfigError
        ``signal="auto"`` and a log without base acceleration.
    """
    rows, spans, sources = [], [], []
    res = None
    for name, log in logs.items():
        fs = log_fs_hz(log)
        start, span = (windows or {}).get(name) or (settled_start(log, settle_s), "")
        if not span:
            span = f"{start / fs:g}-{len(log['t']) / fs:g} s"
        if signal == "auto":
            sigs = run_signals(log)
            if sigs["a_i"] is None:
                raise ConfigError(f"{name}: the log holds no base acceleration (a_i_true or a_i_meas)")
            x, source = sigs["a_i"], ("a_i_true" if sigs["a_i_source"] == "true" else "a_i_meas (measured)")
        else:
            x, source = log[signal], signal
        vals, res = harmonic_psd(x[start:, axis], fs, f0_hz)
        rows.append([name, *[vals[k] for k in HARMONICS]])
        spans.append(span)
        sources.append(source)
    unit = _UNITS[AXES[axis]].replace("$", "")
    what = (f"{signal}[{AXES[axis]}]" if signal != "auto" else
            f"the base acceleration a_i,{AXES[axis]} (true, or measured where the run has no true signals)")
    head = "| run | window | " + ("signal | " if signal == "auto" else "") + " | ".join(
        f"h{k}: {k * f0_hz:g} Hz" for k in HARMONICS) + " |"
    lines = [f"PSD of {what} at the odd harmonics of the reference ({f0_hz:g} Hz) [({unit})^2/Hz], "
             f"Welch, Hann, resolution {res:g} Hz; 'window': the part of each run measured [s]", "",
             head, "| --- | --- |" + (" --- |" if signal == "auto" else "") + " --- |" * len(HARMONICS)]
    for row, span, source in zip(rows, spans, sources):
        lines.append(f"| {row[0]} | {span} | " + (f"{source} | " if signal == "auto" else "")
                     + " | ".join(f"{v:.3g}" for v in row[1:]) + " |")
    return "\n".join(lines), rows


def max_relative_difference(a: Any, b: Any, pointwise: bool = True) -> float:
    """How far two curves are apart, relative to their size: the test of :func:`coincident_groups`.

    Parameters
    ----------
    a, b : array_like
        The curves' values at the same abscissae (same shape; NaN where a curve has none).
    pointwise : bool, optional
        True: max |a - b| / max(|a|, |b|) point by point (for spectra and FRFs, which stay away from
        zero); False: max |a - b| over the larger of max |a| and max |b| (for signals that cross zero).

    Returns
    -------
    float
        The largest relative difference [1]; inf for curves of different shape or NaN pattern.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return float("inf")
    fa, fb = np.isfinite(a), np.isfinite(b)
    if not np.array_equal(fa, fb):
        return float("inf")
    if not fa.any():
        return 0.0
    a, b = a[fa], b[fa]
    diff = np.abs(a - b)
    if pointwise:
        scale = np.maximum(np.abs(a), np.abs(b))
        return float(np.max(np.where(scale > 0, diff / np.where(scale > 0, scale, 1.0), 0.0)))
    scale = max(float(np.max(np.abs(a))), float(np.max(np.abs(b))))
    return float(np.max(diff) / scale) if scale > 0 else 0.0


def coincident_groups(curves: Mapping[str, Any], rtol: float = COINCIDE_RTOL,
                      pointwise: bool = True) -> list[list[str]]:
    """Curves that lie on top of each other in a plot: groups whose relative difference is below ``rtol``.

    A curve joins the first group whose first member it coincides with
    (:func:`max_relative_difference` < ``rtol`` over what is plotted).

    Parameters
    ----------
    curves : mapping of str to array_like
        Name -> the values drawn (the plotted band only; any shape, equal for comparable curves).
    rtol : float, optional
        Largest relative difference of coinciding curves [1] (default :data:`COINCIDE_RTOL`, 1e-3:
        well below what a line's width shows on a log axis of a few decades).
    pointwise : bool, optional
        As :func:`max_relative_difference`.

    Returns
    -------
    list of list of str
        The groups of two or more coinciding curves, each in the order of ``curves``.
    """
    groups: list[list[str]] = []
    for name, values in curves.items():
        for group in groups:
            if max_relative_difference(curves[group[0]], values, pointwise) < rtol:
                group.append(name)
                break
        else:
            groups.append([name])
    return [g for g in groups if len(g) > 1]


def coincidence_ranks(names: list[str], panel_groups: list[list[list[str]]]) -> dict[str, int]:
    """Each curve's place among the curves it coincides with in any panel (0: first drawn, or alone).

    Parameters
    ----------
    names : list of str
        The curves, in drawing order.
    panel_groups : list of (list of list of str)
        Per panel, :func:`coincident_groups` of its curves.

    Returns
    -------
    dict of str to int
        Name -> rank; curves with rank > 0 get their own line style and markers in :func:`draw_curve`.
    """
    parent = {n: n for n in names}

    def root(n: str) -> str:
        while parent[n] != n:
            n = parent[n]
        return n

    for groups in panel_groups:
        for group in groups:
            for other in group[1:]:
                ra, rb = root(group[0]), root(other)
                if ra != rb:
                    parent[max(ra, rb, key=names.index)] = min(ra, rb, key=names.index)
    ranks, seen = {}, {}
    for n in names:
        r = root(n)
        ranks[n] = seen.get(r, 0)
        seen[r] = ranks[n] + 1
    return ranks


def coincidence_note(panel_groups: list[list[list[str]]], panel_names: list[str], band: str,
                     rtol: float = COINCIDE_RTOL) -> str:
    """A line for a title saying which curves coincide, and in which panels; "" if none do.

    Parameters
    ----------
    panel_groups : list of (list of list of str)
        Per panel, :func:`coincident_groups` of its curves.
    panel_names : list of str
        The panels' names, for groups that hold in some panels only.
    band : str
        What the test covered, e.g. "0.78-4500 Hz".
    rtol : float, optional
        The test's tolerance [1].

    Returns
    -------
    str
    """
    where: dict[tuple[str, ...], list[str]] = {}
    for groups, panel in zip(panel_groups, panel_names):
        for group in groups:
            where.setdefault(tuple(group), []).append(panel)
    if not where:
        return ""
    parts = []
    for group, panels in where.items():
        tail = "" if len(panels) == len(panel_names) else f" (in {', '.join(panels)})"
        parts.append(" = ".join(group) + tail)
    return ("; ".join(parts) + f": these curves coincide (relative difference < {rtol:g} over {band}), drawn on "
            "top of each other: the first wide and pale, the others dashed or dotted with open markers")


_RANK_STYLE = (("-", None), ((0, (5, 3)), "o"), ((0, (1, 2)), "^"), ((0, (6, 2, 1, 2)), "s"), ((0, (2, 2)), "D"))


def draw_curve(ax: Any, x: Any, y: Any, rank: int = 0, coincides: bool = False, log_x: bool = True,
               lw: float = 0.9, points: bool = False, **kwargs: Any) -> Any:
    """Draw one curve so that curves lying on top of each other stay visible.

    A curve alone is solid and drawn above the coinciding ones; a coinciding group's first member
    (``rank`` 0) is wide and pale, the others dashed or dotted on top of it, with open markers at a
    few abscissae offset from each other's (at every point, shrinking with the rank, for a curve
    of a few ``points``).

    Parameters
    ----------
    ax : matplotlib Axes
        Where to draw.
    x, y : array_like
        The curve.
    rank : int, optional
        Its place in a coinciding group (:func:`coincidence_ranks`).
    coincides : bool, optional
        Whether it belongs to a coinciding group (the first member is drawn thicker).
    log_x : bool, optional
        Markers evenly spaced in log(x) (else in x).
    lw : float, optional
        Line width of a curve alone [pt].
    points : bool, optional
        A curve of a few measured points: markers at every point, smaller with each rank.
    **kwargs
        Passed to ``ax.plot`` (``color``, ``label``, ...).

    Returns
    -------
    list of Line2D
    """
    style, marker = _RANK_STYLE[rank % len(_RANK_STYLE)]
    x = np.asarray(x, dtype=float)
    opts: dict[str, Any] = {"ls": style, "lw": lw}
    zorder = 3.0  # a curve alone above a coinciding group, whose later members lie above its first
    if points:
        opts.update(marker=marker or "o", ms=max(11 - 3 * rank, 4), mfc="none" if rank else None, mew=1.4)
        zorder = 2.0 + 0.1 * rank
    elif rank:
        opts.update(lw=lw * 0.9, marker=marker, ms=6.5, mfc="none", mew=1.3, markevery=_marks(x, rank, log_x))
        zorder = 2.0 + 0.1 * rank
    elif coincides:
        opts.update(lw=lw * 3.0, alpha=0.5)
        zorder = 1.5
    opts.update(kwargs)
    return ax.plot(x, y, zorder=zorder, **opts)


def _marks(x: Array, rank: int, log_x: bool, count: int = 9) -> list[int]:
    """Indices of about ``count`` markers along x, evenly spaced (in log x if ``log_x``), offset by rank."""
    ok = np.isfinite(x) & ((x > 0) if log_x else True)
    if ok.sum() < 2:
        return [0]
    u = np.log10(x[ok]) if log_x else x[ok]
    lo, hi = u.min(), u.max()
    step = (hi - lo) / count
    at = lo + step * (np.arange(count) + 0.2 + 0.27 * ((rank - 1) % 3))
    idx = np.flatnonzero(ok)[np.clip(np.searchsorted(u, at), 0, ok.sum() - 1)]
    return sorted(set(int(i) for i in idx))


def _grid(ax: Any) -> None:
    """A light grid; minor ticks and lines along a log y axis only where it spans a few decades (cheaper to draw)."""
    from matplotlib.ticker import NullLocator

    ax.grid(True, which="major", alpha=0.3)
    if ax.get_yscale() == "log":
        lo, hi = ax.get_ylim()
        if lo > 0 and hi / lo > 1e5:
            ax.yaxis.set_minor_locator(NullLocator())
    ax.grid(True, which="minor", alpha=0.15)


def _savefig(fig: Any, path: Path, dpi: int = 110) -> Path:
    """Write a figure and close it."""
    import matplotlib.pyplot as plt

    try:
        fig.savefig(path, dpi=dpi)
    finally:
        plt.close(fig)
    return path


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_chapter4(logs: Mapping[str, Mapping[str, Any]], out_dir: str | Path, settle_s: float = 1.0,
                  windows: Mapping[str, tuple[int, str]] | None = None) -> list[Path]:
    """The chapter-4 figures of a set of runs as PNGs in ``out_dir``: :func:`chapter4_figures` without its notes.

    Parameters
    ----------
    logs : mapping of str to mapping
        Run logs by run name (one curve each).
    out_dir : str or Path
        Folder for the figures (created if missing).
    settle_s : float, optional
        Start-up transient left out of the spectra [s], see :func:`measurement_window`.
    windows : mapping of str to (int, str), optional
        Per run, the window of its spectra (default :func:`measurement_window`).

    Returns
    -------
    list of Path
        The PNG files written.
    """
    return chapter4_figures(logs, out_dir, settle_s, windows)[0]


def chapter4_figures(logs: Mapping[str, Mapping[str, Any]], out_dir: str | Path, settle_s: float = 1.0,
                     windows: Mapping[str, tuple[int, str]] | None = None,
                     adapted_from_s: float | None = None) -> tuple[list[Path], list[str]]:
    """The chapter-4 figures of a set of runs as PNGs in ``out_dir``, and what could not be drawn.

    - ``fig4_4_psd_a_i.png``: PSD of the base acceleration, six panels (thesis fig. 4.4);
    - ``fig4_5_psd_a_ix_zoom.png``: its x axis, 5-500 Hz (fig. 4.5);
    - ``fig4_6_cumulative_psd_a_ix.png``: the cumulative PSD of a_i,x up to 500 Hz, log axis (fig. 4.6);
    - ``fig4_7_stage_parameters.png`` (adaptive runs): the stage feedforward's parameters over time (fig. 4.7);
    - ``fig4_8_stage_error.png``: the stage error, the largest per reference period over the whole
      run on a log axis, and a zoom on the last periods (after adaptation) (fig. 4.8);
    - ``base_filtered_error.png`` (runs with a base adaptation): its filtered error per axis over time.

    Spectra use each run's window (:func:`measurement_window`).  A run without true signals (a
    target's log) is drawn with its measured ones and labelled so; a channel a log lacks leaves that
    run out of the figures that need it, and the returned notes say so.  Curves that coincide
    (:func:`coincident_groups`) are drawn apart by style and named in the figure's title.

    Parameters
    ----------
    logs : mapping of str to mapping
        Run logs by run name (one curve each), as read by :func:`avis_mb.io.runlog.read_log`.
    out_dir : str or Path
        Folder for the figures (created if missing).
    settle_s : float, optional
        Start-up transient left out of the spectra [s].
    windows : mapping of str to (int, str), optional
        Per run, the first row of its spectra and the window in words (default :func:`measurement_window`).
    adapted_from_s : float, optional
        An adaptive run's window starts here [s] (default: see :func:`measurement_window`).

    Returns
    -------
    paths : list of Path
        The PNG files written, in the order above.
    notes : list of str
        Per run, what its log lacks for a figure (empty if nothing).
    """
    plt = _pyplot()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    names = list(logs)
    colours = {n: f"C{i % 10}" for i, n in enumerate(names)}
    sigs = {n: run_signals(log) for n, log in logs.items()}
    notes = [f"{n}: {m}" for n, s in sigs.items() for m in s["missing"]]
    wins = {n: (windows or {}).get(n) or measurement_window(log, settle_s, adapted_from_s) for n, log in logs.items()}
    thinned = sorted({int(log.get("attrs", {}).get("log_every", 1)) for log in logs.values()} - {1})
    alias = (f"; log thinned to every {', '.join(map(str, thinned))}th sample (no anti-alias filter: content above "
             "its Nyquist frequency is folded back)") if thinned else ""

    def label(n: str, window: bool = True) -> str:  # window: a spectrum's label (its base acceleration)
        tag = " (measured)" if sigs[n]["a_i_source" if window else "error_source"] == "measured" else ""
        return f"{n}{tag}" + (f", {wins[n][1].split(' (')[0]}" if window else "")

    def source(key: str, words: str) -> str:
        measured = [n for n in names if sigs[n][key] == "measured"]
        if not measured:
            return ""
        who = "the run" if len(names) == 1 else ("all runs" if len(measured) == len(names) else ", ".join(measured))
        return f"; {who}: measured, {words} (the log holds no true signal)"

    source_a = source("a_i_source", "the base accelerometers a_i_meas")
    source_e = source("error_source", "the reference minus the encoder, r[k - d] - x_m_meas[k] (d: ADC delay)")
    spectra = {}
    for n, log in logs.items():
        if sigs[n]["a_i"] is None:
            continue
        a = sigs[n]["a_i"][wins[n][0]:]
        if len(a) < 16:
            notes.append(f"{n}: window {wins[n][1]} holds {len(a)} rows: too few for a spectrum")
            continue
        spectra[n] = psd(a, log_fs_hz(log))
    paths: list[Path] = []
    if spectra:
        res = min(f[1] - f[0] for f, _ in spectra.values())
        top = max(f[-1] for f, _ in spectra.values())
        paths.append(_fig_psd_axes(plt, spectra, colours, label, out / "fig4_4_psd_a_i.png",
                                   f"{res:.3g}-{top:g} Hz", source_a + alias))
        paths.append(_fig_psd_x(plt, spectra, colours, label, out / "fig4_5_psd_a_ix_zoom.png", source_a + alias))
        paths.append(_fig_cumulative(plt, spectra, colours, label, out / "fig4_6_cumulative_psd_a_ix.png",
                                     source_a + alias))
    adaptive = {n: log for n, log in logs.items() if _adaptation_start(log) is not None and "stage_theta" in log}
    if adaptive:
        paths.append(_fig_parameters(plt, adaptive, colours, out / "fig4_7_stage_parameters.png"))
    errors = {n: (logs[n]["t"], sigs[n]["stage_error"]) for n in names if sigs[n]["stage_error"] is not None}
    if errors:
        f0 = reference_frequency(next(iter(logs.values())))
        switch = {n: _adaptation_start(logs[n]) for n in errors if _adaptation_start(logs[n]) is not None}
        paths.append(_fig_stage_error(plt, errors, colours, lambda n: label(n, False), f0, switch,
                                      out / "fig4_8_stage_error.png", source_e))
    filtered = {n: log for n, log in logs.items()
                if log.get("e_filt_base") is not None and np.isfinite(log["e_filt_base"]).any()}
    if filtered:
        f0 = reference_frequency(next(iter(filtered.values())))
        paths.append(_fig_filtered_error(plt, filtered, colours, f0, out / "base_filtered_error.png"))
    return paths, notes


def _ranked(panels: list[dict[str, Any]], names: list[str], panel_names: list[str], band: str,
            pointwise: bool = True) -> tuple[dict[str, int], set[str], str]:
    """Coincidence over a figure's panels: ranks, the curves in a group, the title's note."""
    groups = [coincident_groups(p, pointwise=pointwise) for p in panels]
    ranks = coincidence_ranks(names, groups)
    members = {n for gs in groups for g in gs for n in g}
    return ranks, members, coincidence_note(groups, panel_names, band)


def _title(fig: Any, lines: list[str], width: int = 150) -> int:
    """A figure title of several lines, each wrapped at ``width`` characters; returns the number of lines."""
    import textwrap

    text = "\n".join(textwrap.fill(line, width) for line in lines if line)
    fig.suptitle(text, fontsize=10)
    return text.count("\n") + 1


def _layout(fig: Any, title_lines: int, legend_rows: int = 0, *, left: float = 0.95, right: float = 0.25,
            bottom: float = 0.6, hspace: float = 0.3, wspace: float = 0.22, panel_title: bool = True) -> None:
    """Margins for a figure of known layout, in inches (cheaper than tight_layout, which draws it once more):
    room for the title's lines above, a figure legend's rows below, axis labels at the left and bottom."""
    w, h = fig.get_size_inches()
    top = 0.15 + 0.19 * title_lines + (0.3 if panel_title else 0.08)
    fig.subplots_adjust(left=left / w, right=1 - right / w, top=1 - top / h, bottom=(bottom + 0.22 * legend_rows) / h,
                        hspace=hspace, wspace=wspace)


def _fig_psd_axes(plt: Any, spectra: dict, colours: dict, label: Any, path: Path, band: str, source: str) -> Path:
    names = list(spectra)
    panels = [{n: p[1:, i] for n, (f, p) in spectra.items()} for i in range(6)]
    ranks, members, note = _ranked(panels, names, [axis_name(a) for a in AXES], band)
    fig, axes = plt.subplots(3, 2, figsize=(12, 11), sharex=True)
    for i, ax in enumerate(axes.T.ravel()):
        for n, (f, p) in spectra.items():
            draw_curve(ax, f[1:], p[1:, i], ranks[n], n in members, color=colours[n],
                       label=label(n) if i == 0 else None)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"a_i,{axis_name(AXES[i])}: base {_axis_words(AXES[i])}", fontsize=10)
        ax.set_ylabel(f"PSD [({_UNITS[AXES[i]]})$^2$/Hz]")
        _grid(ax)
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    fig.legend(loc="lower center", ncol=min(len(names), 3), fontsize=9, frameon=False)
    lines = _title(fig, ["PSD of the base acceleration a_i per axis (thesis fig. 4.4); Welch, Hann window, "
                         f"resolution {next(iter(spectra.values()))[0][1]:.3g} Hz; legend: run, the part of it measured"
                         + source, note])
    _layout(fig, lines, (len(names) + 2) // 3 + 0.5, hspace=0.25)
    return _savefig(fig, path)


def _fig_psd_x(plt: Any, spectra: dict, colours: dict, label: Any, path: Path, source: str) -> Path:
    names = list(spectra)
    band = {n: (f >= 5) & (f <= 500) for n, (f, p) in spectra.items()}
    ranks, members, note = _ranked([{n: p[band[n], 0] for n, (f, p) in spectra.items()}], names, ["x"], "5-500 Hz")
    fig, ax = plt.subplots(figsize=(10, 6))
    for n, (f, p) in spectra.items():
        draw_curve(ax, f[band[n]], p[band[n], 0], ranks[n], n in members, lw=1.0, color=colours[n], label=label(n))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD of a_i,x [(m/s$^2$)$^2$/Hz]")
    _grid(ax)
    ax.legend(fontsize=9)
    _layout(fig, _title(fig, ["PSD of the base acceleration along x, a_i,x, 5-500 Hz (thesis fig. 4.5)" + source,
                              note], 110), panel_title=False)
    return _savefig(fig, path)


def _fig_cumulative(plt: Any, spectra: dict, colours: dict, label: Any, path: Path, source: str) -> Path:
    names = list(spectra)
    cum = {}
    for n, (f, p) in spectra.items():
        m = (f > 0) & (f <= 500)
        cum[n] = (f[m], np.cumsum(p[m, 0]) * (f[1] - f[0]))
    ranks, members, note = _ranked([{n: c for n, (f, c) in cum.items()}], names, ["x"], "0-500 Hz")
    fig, ax = plt.subplots(figsize=(10, 6))
    for n, (f, c) in cum.items():
        draw_curve(ax, f, c, ranks[n], n in members, lw=1.2, color=colours[n],
                   label=f"{label(n)}: RMS up to 500 Hz {np.sqrt(c[-1]):.3g} m/s$^2$")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("frequency f [Hz]")
    ax.set_ylabel("cumulative PSD of a_i,x, $\\int_0^f$ PSD df [(m/s$^2$)$^2$]")
    _grid(ax)
    ax.legend(fontsize=9)
    _layout(fig, _title(fig, ["Cumulative PSD of the base acceleration along x up to 500 Hz (thesis fig. 4.6): the "
                              "mean square of a_i,x below f; log axis" + source, note], 110), panel_title=False)
    return _savefig(fig, path)


_THETA = (("m / k_f: gain on r'' (stage mass over force constant)", "A s$^2$/m", "mass"),
          ("d / k_f: gain on r' (stage damping over force constant)", "A s/m", "damping"),
          ("k / k_f: gain on r (stage stiffness over force constant)", "A/m", "stiffness"))


def _thin(n: int, most: int = 6000) -> slice:
    """Every k-th row so that at most ``most`` are drawn."""
    return slice(None, None, max(1, n // most))


def _fig_parameters(plt: Any, logs: dict, colours: dict, path: Path) -> Path:
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for n, log in logs.items():
        t, theta = log["t"], log["stage_theta"]
        k = _thin(len(t))
        stage = log.get("attrs", {}).get("parameters", {}).get("stage", {})
        true = ([stage[key] / stage["force_constant"] for key in ("mass", "damping", "stiffness")]
                if {"mass", "damping", "stiffness", "force_constant"} <= set(stage) else None)
        for j, ax in enumerate(axes):
            tail = f": {theta[-1, j] / true[j]:.4g} x true at {t[-1]:.3g} s" if true else ""
            ax.plot(t[k], theta[k, j], color=colours[n], lw=1.2, label=f"{n}{tail}")
            if true:
                ax.axhline(true[j], color=colours[n], ls="--", lw=0.9,
                           label=f"plant's true value ({n}): {true[j]:.4g} {_THETA[j][1].replace('$', '')}")
        on = _adaptation_start(log)
        for ax in axes:
            ax.axvline(on, color="grey", ls=":", lw=1.0)
    for ax, (words, unit, _) in zip(axes, _THETA):
        ax.set_ylabel(f"{words.split(':')[0]} [{unit}]")
        ax.set_title(words, fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    _layout(fig, _title(fig, ["Stage feedforward parameters theta = [m, d, k] / k_f over time, as adapted (thesis "
                              "fig. 4.7); dotted: adaptation switched on; dashed: the plant's true values"], 110),
            hspace=0.3)
    return _savefig(fig, path)


def _period_peaks(t: Array, e: Array, period_s: float) -> tuple[Array, Array]:
    """Largest |e| in each reference period: centres [s] and peaks (NaN-free periods only)."""
    fs = 1.0 / np.median(np.diff(t)) if len(t) > 1 else 1.0
    per = max(int(round(period_s * fs)), 1)
    m = len(e) // per
    if m == 0:
        finite = np.abs(e[np.isfinite(e)])
        return np.array([t[len(t) // 2]]), np.array([finite.max() if len(finite) else np.nan])
    blocks = np.abs(e[:m * per]).reshape(m, per)
    peaks = np.where(np.isfinite(blocks), blocks, -1.0).max(axis=1)
    peaks[peaks < 0] = np.nan  # a period without a finite sample
    centres = t[:m * per].reshape(m, per).mean(axis=1)
    return centres, peaks


def _fig_stage_error(plt: Any, errors: dict, colours: dict, label: Any, f0: float, switch: dict, path: Path,
                     source: str) -> Path:
    names = list(errors)
    period = 1.0 / f0
    end = min(t[-1] for t, _ in errors.values())
    zoom_from = max(end - 3 * period, min(t[0] for t, _ in errors.values()))
    same = len({len(e) for _, e in errors.values()}) == 1
    ranks, members, note = _ranked([{n: e for n, (t, e) in errors.items()}] if same else [{}], names,
                                   ["error"], "the whole run", pointwise=False)
    fig, (left, right) = plt.subplots(1, 2, figsize=(14, 6.4), gridspec_kw={"width_ratios": [3, 2]})
    smallest, largest = np.inf, 0.0  # the zoom's smallest and largest peak |e| over the runs [m]
    for n, (t, e) in errors.items():
        centres, peaks = _period_peaks(t, e, period)
        draw_curve(left, centres, peaks * 1e9, ranks[n], n in members, log_x=False, lw=1.3,
                   points=len(centres) <= 12, color=colours[n], label=label(n))
        z = (t >= zoom_from) & (t <= end)
        if z.any():
            draw_curve(right, t[z], e[z] * 1e9, ranks[n], n in members, log_x=False, lw=0.9, color=colours[n])
            finite = np.abs(e[z][np.isfinite(e[z])])
            if len(finite) and finite.max() > 0:
                smallest, largest = min(smallest, finite.max()), max(largest, finite.max())
    for n, on in switch.items():
        left.axvline(on, color=colours[n], ls=":", lw=1.2, label=f"{n}: adaptation switched on ({on:g} s)")
    left.axvspan(zoom_from, end, color="0.85", alpha=0.6, lw=0, label="zoom on the right")
    left.set_yscale("log")
    left.set_xlabel("time [s]")
    left.set_ylabel(f"largest |r - x_m| in each reference period ({period:.3g} s) [nm]")
    left.set_title("Whole run: peak stage error per period of the reference (log axis)", fontsize=10)
    _grid(left)
    handles, labels = left.get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=9, frameon=False)
    if np.isfinite(smallest) and largest > 30 * smallest:  # curves decades apart: a symmetric log axis
        lin = smallest / 2  # [m]: linear within the smallest curve's half-peak
        right.set_yscale("symlog", linthresh=lin * 1e9)
        decades = 10.0 ** np.arange(np.ceil(np.log10(lin * 1e9 * 1.2)), np.floor(np.log10(largest * 1e9)) + 1)
        ticks = np.r_[-decades[::-1], 0.0, decades]  # 0 and the decades beyond the linear part, plainly
        right.set_yticks(ticks, [f"{v:g}" for v in ticks])
        scale = f"symmetric log axis,\nlinear within +-{lin * 1e9:.2g} nm"
    else:
        scale = "linear axis"
    right.set_xlabel("time [s]")
    right.set_ylabel("stage error r - x_m [nm]")
    right.set_title(f"Zoom: the last {end - zoom_from:.2g} s" + (" (after adaptation)" if switch else "")
                    + f"; {scale}", fontsize=10)
    _grid(right)
    lines = _title(fig, ["Stage error r - x_m over time (thesis fig. 4.8): the reference r minus the stage's "
                         "displacement on the base (true signals: r - dx_m of the plant)" + source, note], 140)
    _layout(fig, lines + 1 if np.isfinite(smallest) and largest > 30 * smallest else lines,
            (len(labels) + 3) // 4 + 0.5, wspace=0.2)
    return _savefig(fig, path)


def _fig_filtered_error(plt: Any, logs: dict, colours: dict, f0: float, path: Path) -> Path:
    fig, axes = plt.subplots(3, 2, figsize=(12, 9), sharex=True)
    for n, log in logs.items():
        t, e = log["t"], log["e_filt_base"]
        fs = log_fs_hz(log)
        per = max(int(round(fs / f0)), 1)
        m = len(t) // per
        if m == 0:
            continue
        with np.errstate(all="ignore"):
            rms = np.sqrt(np.nanmean(e[:m * per].reshape(m, per, 6) ** 2, axis=1))
        centres = t[:m * per].reshape(m, per).mean(axis=1)
        on = _adaptation_start(log)
        for i, ax in enumerate(axes.T.ravel()):
            ax.plot(centres, rms[:, i], color=colours[n], lw=1.2, marker="." if m <= 40 else None,
                    label=n if i == 0 else None)
            if on is not None:
                ax.axvline(on, color=colours[n], ls=":", lw=1.0)
    for i, ax in enumerate(axes.T.ravel()):
        ax.set_yscale("log")
        ax.set_title(f"axis {axis_name(AXES[i])}", fontsize=10)
        ax.set_ylabel("RMS per period [V]")
        _grid(ax)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=8)
    _layout(fig, _title(fig, ["Filtered error of the base adaptation, N[V - P2^-1 a_i] - (N psi)^T w_hat ((3.46) on "
                              f"the current gains), RMS over each reference period ({1 / f0:.3g} s) per axis; dotted: "
                              "adaptation switched on"], 110), hspace=0.3)
    return _savefig(fig, path)


_REFERENCE_TICKS = {"r3": "r'''", "r2": "r''", "r1": "r'", "r0": "r"}
"""psi's stage-reference entries as a figure writes them: the reference r and its derivatives."""


def _pretty(name: str) -> str:
    """A psi or axis name for a figure: theta_x -> θx, a_f,x -> a_f,x, r3 ... r0 -> r''' ... r."""
    return _REFERENCE_TICKS.get(name, name.replace("theta_", "\u03b8"))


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
         "\u03c3 now / \u03c3 at switch-on [1]",
         "How far the excitation reached each gain: its standard deviation \u03c3 (from the law's covariance P) now "
         "over that at switch-on (0 = pinned down by the data, 1 = nothing learnt)"),
        (w, plt.get_cmap("RdBu_r").with_extremes(bad="white", under="#08306b", over="#67000d"),
         mcolors.TwoSlopeNorm(vcenter=1.0, vmin=0.0, vmax=2.0),
         "W / W_true [1]",
         "Final gain over the plant's true gain (1 = exact; below 0 or above 2: the end colours); "
         "red frames as above"),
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
    axes[-1].set_xlabel("regressor entry psi_j (column of W): the floor's acceleration a_f, velocity v_f and "
                        "position q_f per axis; the stage reference r and its derivatives r', r'', r'''")
    frame = f"red frame: weakly excited (\u03c3 ratio > {weak:g}, {len(framed)} of " \
            f"{int(np.isfinite(ratio).sum())} adapted gains); blank: structural zero of W, not adapted"
    fig.suptitle((title + "\n" if title else "") + "Identifiability of the base feedforward gains W (6 x 22); "
                 + frame, fontsize=11)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
