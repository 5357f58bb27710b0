"""Run logs in the forms other tools read: xarray, pandas, MATLAB, CSV and Parquet.

A run log (:mod:`avis_mb.io.runlog`, ``run.h5``) is HDF5 with one dataset per channel.  This module
labels its columns and writes it out for the tools people use:

================================ ==================================================================
function                         gives
================================ ==================================================================
:func:`to_xarray`                an :class:`xarray.Dataset`: dims ``time`` and ``axis`` / ``leg`` /
                                 ``derivative`` / ``parameter``, units and descriptions in attrs
:func:`to_dataframe`             a :class:`pandas.DataFrame`: index ``t`` [s], one column per
                                 scalar channel and per column of a wider one (``a_i_meas.x``)
:func:`export_log`               a ``.mat`` (MATLAB), ``.csv`` or ``.parquet`` file (never over an
                                 existing one, written under a temporary name and then renamed)
:func:`add_commands`             the ``avis export`` command
================================ ==================================================================

Column labels
-------------
A channel wider than one value gets a second dimension (:func:`channel_labels`), whose labels name
the DataFrame's columns ``<channel>.<label>``:

- six-axis channels: ``axis``, x y z theta_x theta_y theta_z (``a_i_true.theta_x``);
- ``r``: ``derivative``, r r_dot r_ddot r_dddot (the columns are the labels alone: ``r``, ``r_dot``, ...);
- ``stage_theta``: ``parameter``, m_eq m_eq_d_over_m m_eq_k_over_m (``stage_theta.m_eq``), the
  [m_eq, m_eq d/m, m_eq k/m] of the stage feedforward;
- ``a_i_meas``, ``a_f_meas``, ``u_base`` of a run in the legs' frames: ``leg``, the leg names of the
  controller's parameters (``u_base.vertical_90``);
- a scalar channel: none (the column is the channel's name, ``x_m_meas``).

A run with the controller in the legs' frames (``--plant experiment``, recorded as
``attrs["config"]["plant"] == "experiment"``) logs what its I/O saw and sent: ``a_i_meas`` and
``a_f_meas`` are the six readings along the legs [m/s^2] and ``u_base`` the six leg voltages [V];
those three are labelled by leg, not by axis (the true signals and ``e_filt_base`` stay in the axes).
The file's ``unit`` of the two accelerometer channels there reads ``m/s^2, rad/s^2``; a reading
along a leg is in m/s^2, and the export says so.

Memory: every function here reads the whole log (:func:`avis_mb.io.runlog.read_log`), about 4 MB per
simulated second at 9 kHz, and :func:`to_dataframe` (so the CSV and Parquet exports) holds a second
copy of it as one table.  For statistics over a long run read it block by block with
:func:`avis_mb.io.runlog.iter_log`, or export only the channels needed (``channels``).  Per simulated
second of a full log (9 kHz, every channel) the exports took 0.03 s for 4.0 MB of MAT-file, 0.15 s for
3.8 MB of Parquet and 0.6 s for 9.5 MB of CSV, which is text.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import h5py
import numpy as np

from avis_mb.io.runlog import CHANNELS, LogError, StorageError, read_log
from avis_mb.model.coordinates import AXES
from avis_mb.model.errors import ConfigError

if TYPE_CHECKING:  # imported when used: pandas and xarray take a while to import
    import pandas
    import xarray

__all__ = ["FORMATS", "LABELS", "LEG_CHANNELS", "Export", "channel_labels", "to_xarray", "to_dataframe",
           "default_output", "export_log", "run_export", "add_commands"]

FORMATS: dict[str, str] = {"mat": ".mat", "csv": ".csv", "parquet": ".parquet"}
"""The export formats and the suffix of their default output file (next to the log: ``run.mat``)."""

LABELS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "r": ("derivative", ("r", "r_dot", "r_ddot", "r_dddot"),
          "stage reference r [m] and its first three time derivatives dr/dt [m/s], d2r/dt2 [m/s^2], "
          "d3r/dt3 [m/s^3]"),
    "stage_theta": ("parameter", ("m_eq", "m_eq_d_over_m", "m_eq_k_over_m"),
                    "stage feedforward parameters theta = [m_eq, m_eq d/m, m_eq k/m] of I_FF = theta . [r'', r', r]: "
                    "m_eq, the stage mass over the stage VCM's force constant k_f,m [A s^2/m]; m_eq d/m, the stage "
                    "damping over k_f,m [A s/m]; m_eq k/m, the stage stiffness over k_f,m [A/m]"),
}
"""Channels with their own second dimension: name -> (dim, labels, long_name of the dim).  A six-wide
channel is labelled by :data:`avis_mb.model.coordinates.AXES` (dim ``axis``), or by leg (see
:data:`LEG_CHANNELS`); a channel of another width ``k`` not listed here gets dim ``<name>_index`` and
labels ``0 .. k-1``."""

AXIS_LONG_NAME = ("axis of the body (base or floor) in the inertial frame: translations along x, y, z and "
                  "rotations theta_x, theta_y, theta_z about them (Cardan XYZ); a variable's units name the "
                  "translations' unit first, then the rotations'")
LEG_CHANNELS: dict[str, str] = {
    "a_i_meas": "m/s^2",
    "a_f_meas": "m/s^2",
    "u_base": "V",
}
"""Channels a run in the legs' frames logs per leg (readings along the legs, leg voltages): name -> unit
of each column."""


@dataclass(frozen=True)
class Export:
    """What :func:`export_log` wrote.

    Attributes
    ----------
    path : Path
        The file written.
    format : str
        One of :data:`FORMATS`.
    rows : int
        Samples (rows of the log).
    columns : int
        Data columns besides the time (a six-axis channel counts six).
    channels : tuple of str
        The channels written besides ``t``, in the log's order.
    size_bytes : int
        Size of the file [B].
    """

    path: Path
    format: str
    rows: int
    columns: int
    channels: tuple[str, ...]
    size_bytes: int


# -- labels -------------------------------------------------------------------------------------------

def _leg_names(attrs: dict[str, Any]) -> tuple[str, ...] | None:
    """The legs' names when the run's controller worked in the legs' frames, else None."""
    config = attrs.get("config")
    if not (isinstance(config, dict) and config.get("plant") == "experiment"):
        return None
    for key in ("controller_parameters", "parameters"):
        params = attrs.get(key)
        legs = params.get("legs") if isinstance(params, dict) else None
        names = legs.get("names") if isinstance(legs, dict) else None
        if isinstance(names, list) and len(names) == 6 and len(set(map(str, names))) == 6:
            return tuple(str(n) for n in names)
    return tuple(f"leg_{i + 1}" for i in range(6))


def _split_units(unit: str, width: int) -> list[str]:
    """The unit of each of ``width`` columns from a channel's unit: ``"m/s^2, rad/s^2"`` of six columns
    gives three of each, ``"V"`` the same for all; parts that do not divide the width stay whole."""
    parts = [p.strip() for p in unit.split(",")]
    if width and len(parts) > 1 and width % len(parts) == 0:
        return [p for p in parts for _ in range(width // len(parts))]
    return [unit] * width


def channel_labels(name: str, width: int, attrs: dict[str, Any] | None = None) -> tuple[str, tuple[str, ...], str]:
    """The second dimension of a channel: its name, the labels of its columns and their long name.

    Parameters
    ----------
    name : str
        The channel.
    width : int
        Columns per sample (6 for ``a_i_meas``); 0 for a scalar channel.
    attrs : dict, optional
        The log's file attributes (as :func:`avis_mb.io.runlog.read_log` decodes them): a run in the
        legs' frames labels :data:`LEG_CHANNELS` by leg.

    Returns
    -------
    dim : str
        ``"axis"``, ``"leg"``, ``"derivative"``, ``"parameter"`` or ``"<name>_index"`` ("" for a scalar).
    labels : tuple of str
        One per column (empty for a scalar).
    long_name : str
        What the labels are.
    """
    if width == 0:
        return "", (), ""
    legs = _leg_names(attrs or {})
    if name in LEG_CHANNELS and legs is not None and width == 6:
        return "leg", legs, ("leg of the platform, in the order of the controller parameters' legs.names "
                             "(the controller ran in the legs' frames)")
    if name in LABELS and len(LABELS[name][1]) == width:
        return LABELS[name]
    if width == 6:
        return "axis", AXES, AXIS_LONG_NAME
    return f"{name}_index", tuple(str(i) for i in range(width)), f"column of {name}"


def _column_name(channel: str, label: str) -> str:
    """A DataFrame column: ``channel.label``, or the label alone where it names the quantity (``r_dot``)."""
    return label if channel == "r" else f"{channel}.{label}"


# -- reading ------------------------------------------------------------------------------------------

def _dataset_attrs(path: Path, names: Sequence[str]) -> dict[str, tuple[str, str]]:
    """``unit`` and ``description`` of each dataset named (those of :data:`CHANNELS` where the file has none)."""
    out = {}
    try:
        with h5py.File(path, "r") as f:
            for name in names:
                a = f[name].attrs
                unit, desc = CHANNELS[name][1], CHANNELS[name][2]
                out[name] = (str(a.get("unit", unit)), str(a.get("description", desc)))
    except (OSError, KeyError) as exc:
        raise LogError(f"{path}: not readable as HDF5 ({exc})") from None
    return out


@dataclass
class _Log:
    """A log read whole: its channels besides ``t``, their data, units, descriptions and labels."""

    path: Path
    t: np.ndarray
    data: dict[str, np.ndarray]
    units: dict[str, str]
    descriptions: dict[str, str]
    attrs: dict[str, Any]

    def labels(self, name: str) -> tuple[str, tuple[str, ...], str]:
        arr = self.data[name]
        return channel_labels(name, 0 if arr.ndim == 1 else int(arr.shape[1]), self.attrs)

    def unit(self, name: str) -> str:
        """The channel's unit, corrected for readings along the legs."""
        dim = self.labels(name)[0]
        return LEG_CHANNELS[name] if dim == "leg" else self.units[name]

    def description(self, name: str) -> str:
        desc = self.descriptions[name]
        if self.labels(name)[0] == "leg":
            desc += " (per leg: the controller ran in the legs' frames)"
        return desc

    def columns(self, name: str) -> list[tuple[str, str]]:
        """(column name, unit) of each column of a channel."""
        dim, labels, _ = self.labels(name)
        if not dim:
            return [(name, self.unit(name))]
        return list(zip((_column_name(name, lab) for lab in labels), _split_units(self.unit(name), len(labels))))


def _read(path: str | Path, channels: Sequence[str] | None) -> _Log:
    """Read a log whole and check it: a missing file or channel asked for, rows of unequal length."""
    path = Path(path)
    if isinstance(channels, str):
        raise ConfigError(f"{path}: channels must be a list of names, not the string {channels!r}")
    log = read_log(path, None if channels is None else ["t", *channels])
    attrs = log.pop("attrs")
    if "t" not in log:
        raise LogError(f"{path}: not an avis run log (no channel t)")
    missing = [c for c in (channels or ()) if c not in log]
    if missing:
        held = attrs.get("log_channels")
        held = ", ".join(map(str, held)) if isinstance(held, list) else "every channel"
        raise LogError(f"{path}: the log has no channel(s) {', '.join(missing)} (it was written with "
                       f"log_channels {held})")
    t = log.pop("t")
    lengths = {name: len(arr) for name, arr in log.items() if len(arr) != len(t)}
    if lengths:
        raise LogError(f"{path}: channels of unequal length ({len(t)} rows of t, "
                       + ", ".join(f"{n} of {name}" for name, n in lengths.items()) + ")")
    meta = _dataset_attrs(path, ["t", *log])
    return _Log(path, t, log, {n: u for n, (u, _) in meta.items()}, {n: d for n, (_, d) in meta.items()}, attrs)


def _matrix(arr: np.ndarray) -> np.ndarray:
    """A channel as rows = samples, one column per value (N-by-1 for a scalar channel; also for N = 0)."""
    return arr.reshape(len(arr), int(np.prod(arr.shape[1:], dtype=int)))


def _jsonable(value: Any) -> Any:
    """A file attribute as JSON can hold it (numpy arrays and scalars as lists and numbers)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    return value


def _netcdf_attr(value: Any) -> Any:
    """A file attribute as netCDF can hold it: dicts and lists as JSON strings, booleans as 0/1."""
    value = _jsonable(value)
    if isinstance(value, bool):
        return int(value)
    if value is None or isinstance(value, (dict, list)):
        return json.dumps(value)
    return value


# -- tables -------------------------------------------------------------------------------------------

def to_xarray(path: str | Path, channels: Sequence[str] | None = None) -> "xarray.Dataset":
    """A run log as an :class:`xarray.Dataset`, every channel a labelled data variable.

    Parameters
    ----------
    path : str or Path
        A run log (``run.h5``): of any run, interrupted, thinned (``log_every``) or with some channels
        (``log_channels``), which are exported as they are.
    channels : sequence of str, optional
        Only these channels (default: every channel the log has).

    Returns
    -------
    xarray.Dataset
        Coordinate ``time`` = the log's ``t`` [s] (attrs ``units = "s"``); one data variable per
        other channel, dims ``("time",)`` for a scalar channel and ``("time", dim)`` for a wider one,
        ``dim`` and its labels as :func:`channel_labels` gives them (``axis``: x ... theta_z,
        ``leg``, ``derivative``: r r_dot r_ddot r_dddot, ``parameter``: m_eq m_eq_d_over_m
        m_eq_k_over_m), each a coordinate with a ``long_name``.  Variable attrs: ``units`` (the
        dataset's ``unit`` attribute, e.g. ``"m/s^2, rad/s^2"``: translations then rotations) and
        ``long_name`` (its ``description``).  Values are read_log's arrays, bit for bit.  Dataset
        attrs: the file attributes in a form netCDF stores (``ds.to_netcdf`` works): dicts and lists
        as JSON strings (``json.loads(ds.attrs["parameters"])``), booleans as 1/0.

    Raises
    ------
    LogError
        If the file is missing, not a run log, or lacks a channel asked for.
    ConfigError
        If ``channels`` names something that is not a channel.

    Notes
    -----
    The whole log is read into memory (see the module's notes; :func:`avis_mb.io.runlog.iter_log`
    reads a long run block by block).
    """
    import xarray as xr

    log = _read(path, channels)
    coords: dict[str, Any] = {"time": ("time", log.t, {"units": log.units["t"], "long_name": log.descriptions["t"]})}
    variables: dict[str, Any] = {}
    for name, arr in log.data.items():
        dim, labels, long_name = log.labels(name)
        var_attrs = {"units": log.unit(name), "long_name": log.description(name)}
        if dim:
            if dim not in coords:
                coords[dim] = (dim, list(labels), {"long_name": long_name})
            elif list(coords[dim][1]) != list(labels):  # another channel with the same dim, other labels
                dim = f"{name}_{dim}"
                coords[dim] = (dim, list(labels), {"long_name": long_name})
            variables[name] = (("time", dim), arr, var_attrs)
        else:
            variables[name] = (("time",), arr, var_attrs)
    attrs = {str(k): _netcdf_attr(v) for k, v in log.attrs.items()}
    return xr.Dataset(variables, coords=coords, attrs=attrs)


def _frame(log: _Log) -> "pandas.DataFrame":
    """The DataFrame of a log read (see :func:`to_dataframe`)."""
    import pandas as pd

    names, units, by_channel, blocks = [], {"t": log.units["t"]}, {}, []
    for name, arr in log.data.items():
        cols = log.columns(name)
        by_channel[name] = [c for c, _ in cols]
        for col, unit in cols:
            names.append(col)
            units[col] = unit
        blocks.append(_matrix(arr))
    values = np.concatenate(blocks, axis=1) if blocks else np.empty((len(log.t), 0))
    index = pd.Index(log.t, name="t")
    df = pd.DataFrame(values, index=index, columns=names, copy=False)
    df.attrs.update({str(k): _jsonable(v) for k, v in log.attrs.items()})
    df.attrs["units"] = units
    df.attrs["columns"] = by_channel
    return df


def to_dataframe(path: str | Path, channels: Sequence[str] | None = None) -> "pandas.DataFrame":
    """A run log as a :class:`pandas.DataFrame`: one row per sample, one column per signal.

    Parameters
    ----------
    path : str or Path
        A run log (``run.h5``), thinned or with some channels as it is.
    channels : sequence of str, optional
        Only these channels (default: every channel the log has); ``t`` is always the index.

    Returns
    -------
    pandas.DataFrame
        Index ``t``, the time of the sample [s].  Columns: a scalar channel under its name
        (``x_m_meas``), a wider one per column as ``<channel>.<label>`` with the labels of
        :func:`channel_labels`: ``a_i_meas.x`` ... ``a_i_meas.theta_z``, ``stage_theta.m_eq``, per leg
        (``u_base.vertical_90``) for a run in the legs' frames, and the reference as ``r``,
        ``r_dot``, ``r_ddot``, ``r_dddot``.  ``df.attrs``: the file attributes (JSON decoded, as
        :func:`avis_mb.io.runlog.read_log` gives them) and two of its own, ``"units"`` (column,
        and ``"t"``, -> unit of that column: ``"m/s^2"`` for ``a_i_meas.x``, ``"rad/s^2"`` for
        ``a_i_meas.theta_x``) and ``"columns"`` (channel -> its column names).

    Raises
    ------
    LogError
        If the file is missing, not a run log, or lacks a channel asked for.
    ConfigError
        If ``channels`` names something that is not a channel.

    Notes
    -----
    The whole log is read, and copied once into the table: about twice the log's size in memory.
    """
    return _frame(_read(path, channels))


# -- files --------------------------------------------------------------------------------------------

MAT_VARIABLE_LIMIT = 2 ** 31
"""Largest variable a MAT-file of version 7 or earlier holds [B] (MATLAB's limit; scipy writes version 5)."""


def _write_mat(log: _Log, tmp: Path) -> int:
    import scipy.io

    variables: dict[str, Any] = {"t": _matrix(log.t)}
    for name, arr in log.data.items():
        variables[name] = _matrix(arr)  # N-by-k, rows = samples, as MATLAB shows it
    big = [name for name, arr in variables.items() if arr.nbytes >= MAT_VARIABLE_LIMIT]
    if big:
        raise ConfigError(f"{log.path}: {', '.join(big)} too large for a MAT-file (MATLAB's limit is 2 GB per "
                          "variable): export fewer rows or channels, use --format parquet, or read the HDF5 "
                          "log directly (h5read)")
    units = {"t": log.units["t"], **{name: log.unit(name) for name in log.data}}
    columns = {name: np.array([c for c, _ in log.columns(name)], dtype=object).reshape(1, -1) for name in log.data}
    variables["units"] = units
    variables["columns"] = columns
    variables["attrs"] = json.dumps(_jsonable(log.attrs))
    scipy.io.savemat(str(tmp), variables, format="5", long_field_names=True, do_compression=False, oned_as="column")
    return sum(len(log.columns(name)) for name in log.data)


def _write_csv(log: _Log, tmp: Path) -> int:
    df = _frame(log)
    units = df.attrs["units"]
    header = [f"{col} [{units[col]}]" for col in df.columns]
    df.to_csv(tmp, header=header, index_label=f"t [{units['t']}]", na_rep="NaN", compression=None)
    return df.shape[1]


def _write_parquet(log: _Log, tmp: Path) -> int:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ConfigError(f"{log.path}: --format parquet needs pyarrow (pip install 'avis[export]')") from None
    df = _frame(log)
    units = df.attrs["units"]
    table = pa.Table.from_pandas(df, preserve_index=True)
    fields = [field.with_metadata({b"unit": units.get(field.name, "").encode()}) for field in table.schema]
    schema = pa.schema(fields, metadata={
        **(table.schema.metadata or {}),
        b"avis.units": json.dumps(units).encode(),
        b"avis.columns": json.dumps(df.attrs["columns"]).encode(),
        b"avis.attrs": json.dumps(_jsonable(log.attrs)).encode(),
        b"PANDAS_ATTRS": json.dumps(df.attrs).encode(),  # pandas.read_parquet gives them back as df.attrs
    })
    pq.write_table(pa.Table.from_arrays(table.columns, schema=schema), tmp)
    return df.shape[1]


_WRITERS = {"mat": _write_mat, "csv": _write_csv, "parquet": _write_parquet}


def _check_format(fmt: str) -> str:
    name = str(fmt).strip().lower()
    if name not in FORMATS:
        raise ConfigError(f"unknown export format {fmt!r} (allowed: {', '.join(FORMATS)})")
    return name


def default_output(path: str | Path, fmt: str) -> Path:
    """The file :func:`export_log` writes without ``out``: the log's name with the format's suffix.

    Parameters
    ----------
    path : str or Path
        The run log (``out/demo/run.h5``).
    fmt : str
        One of :data:`FORMATS`.

    Returns
    -------
    Path
        ``out/demo/run.mat``, ``run.csv`` or ``run.parquet``.

    Raises
    ------
    ConfigError
        For an unknown format.
    """
    return Path(path).with_suffix(FORMATS[_check_format(fmt)])


def _publish(tmp: Path, out: Path) -> None:
    """Give the finished temporary file its name, refusing (not replacing) a file that appeared meanwhile."""
    from avis_mb.app.scenarios import publish_new

    publish_new(tmp, out, f"{out}: exists already; export does not overwrite (name another --out)")


def export_log(path: str | Path, out: str | Path | None = None, fmt: str = "mat",
               channels: Sequence[str] | None = None) -> Export:
    """Write a run log as a MATLAB, CSV or Parquet file.

    Parameters
    ----------
    path : str or Path
        The run log (``run.h5``), thinned or with some channels as it is.
    out : str or Path, optional
        The file to write (default: :func:`default_output`, next to the log: ``run.mat``).  It must not
        exist: an export never replaces an earlier file.  Its folder is created if need be.
    fmt : str, optional
        ``"mat"`` (default), ``"csv"`` or ``"parquet"``:

        - ``mat``: a MAT-file (version 5, :func:`scipy.io.savemat`).  ``load('run.mat')`` in MATLAB gives
          each channel as a double matrix with one row per sample: ``t`` N-by-1 [s], ``a_i_meas``
          N-by-6 (columns x y z theta_x theta_y theta_z, or per leg: see ``columns``), ``r`` N-by-4,
          ``stage_theta`` N-by-3, ``x_m_meas`` N-by-1; ``units``, a struct of char (``units.a_i_meas``
          is ``'m/s^2, rad/s^2'``: translations, then rotations); ``columns``, a struct of cell arrays
          of the column labels (``columns.a_i_meas`` is ``{'a_i_meas.x', ...}``); ``attrs``, the file
          attributes as one JSON char array (``jsondecode(attrs)``).  A variable of 2 GB or more
          (about 5000 s of a six-axis channel at 9 kHz) is refused: MAT-files up to version 7 hold
          no more.
        - ``csv``: the table of :func:`to_dataframe`, a header row of ``name [unit]``
          (``t [s]``, ``a_i_meas.x [m/s^2]``, ``a_i_meas.theta_x [rad/s^2]``), values at full
          precision (they read back bit for bit), ``NaN`` for a missing value.  The file attributes
          are not in it.
        - ``parquet``: the table of :func:`to_dataframe` (index ``t`` as a column) through pyarrow
          (``pip install 'avis[export]'``); each field's metadata holds its ``unit``, the schema's
          metadata ``avis.units`` (column -> unit), ``avis.columns`` (channel -> columns) and
          ``avis.attrs`` (the file attributes) as JSON, and ``PANDAS_ATTRS``, so that
          ``pandas.read_parquet`` returns ``df.attrs`` as :func:`to_dataframe` has them.
    channels : sequence of str, optional
        Only these channels (default: every channel the log has; ``t`` always).

    Returns
    -------
    Export
        The file, its format, rows, columns and size.

    Raises
    ------
    ConfigError
        For an unknown format or channel, an output file that exists, or a MAT variable of 2 GB or more;
        the message names it.
    LogError
        If the log is missing, not a run log, or lacks a channel asked for.
    StorageError
        If the output cannot be written (a full disk, a read-only folder); nothing is left behind.

    Notes
    -----
    The file is written under a temporary name in the output's folder and renamed when complete, so
    a reader never sees half of it and an interrupted export leaves no file of that name.  The whole
    log is read into memory (twice its size for CSV and Parquet).

    Reading ``run.h5`` itself in MATLAB: ``h5read('run.h5', '/a_i_meas')`` returns a 6-by-N matrix,
    the transpose of this export's.  The log is written by h5py in HDF5's row-major (C) order: the
    dataset's dimensions are (N, 6) and the six values of a sample are adjacent in the file; MATLAB is
    column-major and reports HDF5 dimensions reversed, so ``a = h5read('run.h5', '/a_i_meas')'``
    gives N-by-6.  A scalar channel (``/t``) reads as an N-by-1 column, units with
    ``h5readatt('run.h5', '/a_i_meas', 'unit')`` and the JSON attributes with
    ``jsondecode(h5readatt('run.h5', '/', 'parameters'))``.
    """
    name = _check_format(fmt)
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such run log")
    out = default_output(path, name) if out is None else Path(out)
    if out.exists() or out.is_symlink():
        raise ConfigError(f"{out}: exists already; export does not overwrite (name another --out)")
    log = _read(path, channels)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        columns = _WRITERS[name](log, tmp)
        _publish(tmp, out)
        size = out.stat().st_size
    except OSError as exc:
        raise StorageError(f"{out}: cannot write the export ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)
    return Export(out, name, len(log.t), columns, tuple(log.data), size)


# -- command line -------------------------------------------------------------------------------------

def _size(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def run_export(args: argparse.Namespace) -> int:
    """Handler of ``avis export``: write the file, print what was written.

    Parameters
    ----------
    args : argparse.Namespace
        ``log``, ``format``, ``out`` (or None) and ``channels`` (comma-separated, or None) as
        :func:`add_commands` parses them.

    Returns
    -------
    int
        The exit status, 0 (errors raise an :class:`avis_mb.AvisError`, which ``avis`` prints as one
        line with status 2, or 1 for a :class:`~avis_mb.io.runlog.StorageError`).
    """
    channels = None
    if args.channels is not None:
        channels = [c.strip() for c in args.channels.split(",") if c.strip()]
        if not channels:
            raise ConfigError(f"--channels: no channel named in {args.channels!r}")
    done = export_log(args.log, args.out, args.format, channels)
    print(f"wrote {done.path}: {done.rows} rows x {done.columns} columns ({len(done.channels)} channels and t), "
          f"{_size(done.size_bytes)}")
    return 0


def add_commands(sub: Any) -> None:
    """Register ``avis export LOG --format mat|csv|parquet [--out FILE] [--channels a,b]``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of the ``avis`` parser (``parser.add_subparsers()``); the command's handler is
        set as ``func`` (``args.func(args)`` returns the exit status).
    """
    p = sub.add_parser("export", help="write a run log as a MATLAB (.mat), CSV or Parquet file",
                       description="Write a run log (run.h5) as a MATLAB .mat file (load('run.mat'): one N-by-k "
                                   "matrix per channel, rows = samples, with structs units and columns and the "
                                   "attributes as JSON in attrs), a CSV file (header 'name [unit]') or a Parquet "
                                   "file (units and attributes in its metadata). An existing file is never "
                                   "replaced. The whole log is read into memory.")
    p.add_argument("log", type=Path, metavar="LOG", help="the run log (run.h5)")
    p.add_argument("--format", required=True, choices=tuple(FORMATS), help="output format")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="file to write (default: next to the log, run.mat / run.csv / run.parquet); must not exist")
    p.add_argument("--channels", default=None, metavar="A,B",
                   help=f"only these channels, comma-separated (default: all the log has; t always): "
                        f"{', '.join(c for c in CHANNELS if c != 't')}")
    p.set_defaults(func=run_export)
