"""``avis plot`` and ``avis compare``: the chapter-4 figures of saved run logs, and runs overlaid with a harmonic table.

``avis plot LOG... --out DIR`` draws, for each run log (``run.h5`` of ``avis simulate``, ``avis
control`` or a study), the figures of thesis chapter 4 (:func:`avis_mb.app.analysis.chapter4_figures`):
the PSD of the base acceleration per axis (fig. 4.4), its x axis 5-500 Hz (4.5), the cumulative PSD
of a_i,x on a log axis (4.6), the stage feedforward's parameters over time for an adaptive run
(4.7), the stage error over the run with a zoom on its last periods (4.8), and the base
adaptation's filtered error where the log has it.  One log: the figures in DIR; several: one
folder per log in DIR.

``avis compare LOG1 LOG2 ... --out DIR`` overlays the runs in the same figures and prints and
writes ``harmonics.md`` and ``harmonics.csv``: the PSD of a_i,x at the odd harmonics 1-13 of the
reference (the thesis's table 4.1) and the stage error per run, with the reductions against the
first log.

A log of a run against a target (``avis control``) has no true signals (NaN): its base
accelerometers ``a_i_meas`` and the reference minus the encoder stand in, and the figures say so.
A thinned log or one with some channels only draws what it has; what is missing is printed and
listed in ``figures.txt``.  Each run is measured over its window (after the start-up transient;
an adaptive run after its adaptation converged, :func:`avis_mb.app.analysis.measurement_window`),
named in the legends and the table.

``--out`` must be new or empty: figures never mix with earlier results.  Exit status 0; 2 for bad
input (a missing or unreadable log, a used ``--out``, an option out of range: one line
``avis: error: ...``); 1 if ``--out`` cannot be created or written.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path
from typing import Any, Sequence

from avis_mb.app.analysis import (HARMONICS, chapter4_figures, harmonic_table, measurement_window,
                                  reference_frequency, run_signals, stage_error_stats)
from avis_mb.io.runlog import StorageError, log_fs_hz, read_log
from avis_mb.model.coordinates import AXES
from avis_mb.model.errors import AvisError, ConfigError

__all__ = ["add_commands", "cmd_plot", "cmd_compare", "compare_table", "main", "LOG_CHANNELS_USED"]

LOG_CHANNELS_USED = ("t", "a_i_true", "a_i_meas", "stage_error", "r", "x_m_meas", "stage_theta", "e_filt_base")
"""The channels the figures read (a log's others stay on disk)."""


def add_commands(sub: Any) -> None:
    """Register ``plot`` and ``compare`` on the ``avis`` command's subparsers.

    Parameters
    ----------
    sub : argparse subparsers object
        What ``ArgumentParser.add_subparsers`` returned; each command's handler is its ``func`` default.
    """
    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--out", type=Path, required=True, help="folder for the figures, new or empty")
        p.add_argument("--settle", type=float, default=1.0,
                       help="start-up transient left out of the spectra and the table [s] (default 1; a run not "
                            "twice as long is measured whole)")
        p.add_argument("--adapted-from", type=float, default=None, metavar="S",
                       help="measure adaptive runs from S seconds on (default: their last quarter, not before "
                            "switch-on + --settle)")
        p.add_argument("--names", default=None, metavar="A,B,...",
                       help="the runs' names in legends and tables (default: each log's folder name)")

    p = sub.add_parser("plot", help="draw the chapter-4 figures of saved run logs",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="run logs (run.h5)")
    common(p)
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("compare", help="overlay saved runs in the chapter-4 figures and tabulate their harmonics",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("logs", nargs="+", type=Path, metavar="LOG", help="run logs (run.h5); the first is the reference")
    common(p)
    p.add_argument("--axis", choices=AXES, default="x", help="axis of a_i in the harmonic table (default x)")
    p.set_defaults(func=cmd_compare)


def _check_out(out: Path) -> None:
    """Refuse an ``--out`` that is a file or holds files (before anything is read or drawn)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out}: is a file, not a folder")
    held = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    if held:
        shown = ", ".join(held[:5]) + (" ..." if len(held) > 5 else "")
        raise ConfigError(f"--out {out}: already holds {shown}; figures never mix with earlier results: "
                          "name a new or empty folder")


def _make_out(out: Path) -> Path:
    """Create ``--out`` (empty by now); StorageError (exit 1) if it cannot be created or written."""
    from avis_mb.app.scenarios import prepare_run_folder

    return prepare_run_folder(out)


def _names(paths: Sequence[Path], given: str | None) -> list[str]:
    """The runs' names: as given, else each log's folder (``run.h5``) or file stem, made unique."""
    if given is not None:
        names = [n.strip() for n in given.split(",")]
        if len(names) != len(paths) or not all(names) or len(set(names)) != len(names):
            raise ConfigError(f"--names: {len(paths)} distinct non-empty names wanted (one per log), got {given!r}")
        return names
    names = []
    for path in paths:
        base = path.parent.name if path.name == "run.h5" and path.parent.name else path.stem
        name, k = base or str(path), 2
        while name in names:
            name, k = f"{base} ({k})", k + 1
        names.append(name)
    return names


def _read(paths: Sequence[Path], names: list[str]) -> dict[str, dict[str, Any]]:
    """Read the logs (the channels the figures use); a log without two rows is refused."""
    logs = {}
    for name, path in zip(names, paths):
        log = read_log(path, channels=LOG_CHANNELS_USED)
        if len(log["t"]) < 2:
            raise ConfigError(f"{path}: holds {len(log['t'])} row(s): nothing to draw")
        logs[name] = log
    return logs


def _check_times(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.settle) and args.settle >= 0):
        raise ConfigError(f"--settle {args.settle:g}: must be a finite number of seconds >= 0")
    if args.adapted_from is not None and not (math.isfinite(args.adapted_from) and args.adapted_from >= 0):
        raise ConfigError(f"--adapted-from {args.adapted_from:g}: must be a finite number of seconds >= 0")


def _log_notes(name: str, log: dict[str, Any]) -> list[str]:
    """What a reader should know about a log beyond its figures: an interrupted run, thinning."""
    attrs, notes = log.get("attrs", {}), []
    if attrs.get("complete") is False or attrs.get("interrupted"):
        notes.append(f"{name}: the log is of a run that did not complete ({len(log['t']) / log_fs_hz(log):g} s)")
    every = int(attrs.get("log_every", 1))
    if every > 1:
        notes.append(f"{name}: the log keeps every {every}th sample ({log_fs_hz(log):g} Hz): its spectra end at "
                     f"{log_fs_hz(log) / 2:g} Hz with what lay above folded back")
    return notes


def _write_listing(out: Path, paths: Sequence[Path], names: list[str], logs: dict, windows: dict,
                   figures: list[Path], notes: list[str], extra: Sequence[str] = ()) -> Path:
    """``figures.txt``: the logs, each one's window, the files written, what was missing."""
    lines = ["Run logs (name: file, the part of it measured):"]
    lines += [f"  {n}: {p}, {windows[n][1]}" for n, p in zip(names, paths)]
    lines += ["", "Files written:"] + [f"  {Path(f).relative_to(out)}" for f in [*figures, *extra]]
    lines += ["", "Not drawn or to note:"] + ([f"  {n}" for n in notes] or ["  nothing"])
    path = out / "figures.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def cmd_plot(args: argparse.Namespace) -> int:
    """``avis plot``: the chapter-4 figures of each log (one folder per log when there are several).

    Parameters
    ----------
    args : argparse.Namespace
        ``logs``, ``out``, ``settle``, ``adapted_from``, ``names``.

    Returns
    -------
    int
        0 (bad input raises :class:`avis_mb.AvisError`).
    """
    _check_times(args)
    _check_out(args.out)
    names = _names(args.logs, args.names)
    logs = _read(args.logs, names)
    out = _make_out(args.out)
    for (name, log), path in zip(logs.items(), args.logs):
        folder = out if len(logs) == 1 else _make_out(out / name.replace("/", "_"))
        windows = {name: measurement_window(log, args.settle, args.adapted_from)}
        figures, notes = chapter4_figures({name: log}, folder, args.settle, windows)
        notes = _log_notes(name, log) + notes
        listing = _write_listing(folder, [path], [name], logs, windows, figures, notes)
        print(f"{name} ({path}, measured {windows[name][1]}): " + ", ".join(str(f) for f in [*figures, listing]))
        for note in notes:
            print(f"  {note}")
    return 0


def compare_table(logs: dict[str, dict[str, Any]], windows: dict[str, tuple[int, str]], paths: Sequence[Path],
                  axis: int = 0) -> tuple[str, list[list[Any]]]:
    """The harmonic table of a set of runs with the reductions against the first, as markdown and CSV rows.

    Parameters
    ----------
    logs : dict of str to dict
        Run logs by name, the reference first.
    windows : dict of str to (int, str)
        Per run, the first row measured and the window in words (:func:`~avis_mb.app.analysis.measurement_window`).
    paths : sequence of Path
        The logs' files, in the order of ``logs``.
    axis : int, optional
        Index into ``AXES`` of the base acceleration tabulated (0: x).

    Returns
    -------
    text : str
        Markdown: PSD at the odd harmonics (:func:`~avis_mb.app.analysis.harmonic_table`), the
        reductions against the first run, the stage error per run.
    rows : list of list
        The CSV: a header, then per run its name, file, signal, window [s], PSD at each harmonic
        [unit^2/Hz], reduction at each [1], stage error RMS and largest [nm].

    Raises
    ------
    ConfigError
        Runs of different reference frequencies, or a log without base acceleration.
    """
    f0s = {name: reference_frequency(log) for name, log in logs.items()}
    if len(set(f0s.values())) > 1:
        raise ConfigError("the runs' reference frequencies differ ("
                          + ", ".join(f"{n}: {f:g} Hz" for n, f in f0s.items())
                          + "): the harmonic table compares the same harmonics")
    f0 = next(iter(f0s.values()))
    text, rows = harmonic_table(logs, f0, signal="auto", axis=axis, windows=windows)
    first = rows[0]
    unit = "(m/s^2)^2/Hz" if axis < 3 else "(rad/s^2)^2/Hz"
    text += (f"\n\nReduction against {first[0]} (its PSD / the run's, at each harmonic, each over its window) [1]:"
             "\n\n| run | " + " | ".join(f"h{k}" for k in HARMONICS) + " |\n| --- |" + " --- |" * len(HARMONICS))
    for row in rows:
        text += f"\n| {row[0]} | " + " | ".join(f"{p / v:.3g}" for p, v in zip(first[1:], row[1:])) + " |"
    text += ("\n\nStage error over each run's window (true: r - dx_m of the plant; measured: r - encoder):\n\n"
             "| run | window | signal | RMS [nm] | largest [nm] |\n| --- | --- | --- | --- | --- |")
    table = [["run", "log", "signal", "window_from [s]", "window_to [s]",
              *[f"psd_a_i_{AXES[axis]}_h{k} [{unit}]" for k in HARMONICS],
              *[f"reduction_h{k} [1]" for k in HARMONICS], "stage_error_rms [nm]", "stage_error_max [nm]"]]
    for row, path in zip(rows, paths):
        log = logs[row[0]]
        sigs = run_signals(log)
        rms, peak = (stage_error_stats(sigs["stage_error"], windows[row[0]][0]) if sigs["stage_error"] is not None
                     else (float("nan"), float("nan")))
        fs = log_fs_hz(log)
        text += (f"\n| {row[0]} | {windows[row[0]][1]} | {sigs['error_source'] or 'none'} | {rms * 1e9:.3g} "
                 f"| {peak * 1e9:.3g} |")
        table.append([row[0], str(path), sigs["a_i_source"], windows[row[0]][0] / fs, len(log["t"]) / fs, *row[1:],
                      *[p / v for p, v in zip(first[1:], row[1:])], rms * 1e9, peak * 1e9])
    return text, table


def cmd_compare(args: argparse.Namespace) -> int:
    """``avis compare``: the runs overlaid in the chapter-4 figures, and their harmonic table.

    Parameters
    ----------
    args : argparse.Namespace
        ``logs``, ``out``, ``settle``, ``adapted_from``, ``names``, ``axis``.

    Returns
    -------
    int
        0 (bad input raises :class:`avis_mb.AvisError`).
    """
    _check_times(args)
    if len(args.logs) < 2:
        raise ConfigError(f"avis compare: needs two or more logs, got {len(args.logs)} (avis plot draws one)")
    _check_out(args.out)
    names = _names(args.logs, args.names)
    logs = _read(args.logs, names)
    windows = {n: measurement_window(log, args.settle, args.adapted_from) for n, log in logs.items()}
    text, table = compare_table(logs, windows, args.logs, AXES.index(args.axis))
    out = _make_out(args.out)
    (out / "harmonics.md").write_text(text + "\n")
    with open(out / "harmonics.csv", "w", newline="") as fh:
        csv.writer(fh).writerows(table)
    figures, notes = chapter4_figures(logs, out, args.settle, windows)
    notes = [n for name, log in logs.items() for n in _log_notes(name, log)] + notes
    listing = _write_listing(out, args.logs, names, logs, windows, figures, notes,
                             [out / "harmonics.md", out / "harmonics.csv"])
    print(text)
    print("\nfiles: " + ", ".join(str(f) for f in [out / "harmonics.md", out / "harmonics.csv", *figures, listing]))
    for note in notes:
        print(f"  {note}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m avis_mb.app.plot_cli plot|compare ...``: the two commands on their own, with avis's error handling.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0, 2 for bad input (one line ``avis: error: ...``), 1 for an ``--out``
        that cannot be written.
    """
    parser = argparse.ArgumentParser(prog="avis", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except AvisError as exc:
        message = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
        print(f"avis: error: {message or type(exc).__name__}", file=sys.stderr)
        return 1 if isinstance(exc, StorageError) else 2


if __name__ == "__main__":
    sys.exit(main())
