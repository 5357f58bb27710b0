"""Run logs: the samples of a run in one HDF5 file, written so that an interrupted run keeps what it had.

Rows are buffered and appended to resizable datasets every ``chunk`` samples
(and on close), each time flushed to disk; ``attrs["n_samples"]`` always
equals the rows on disk and ``attrs["complete"]`` says whether the run ended
normally.  The same layout serves simulated and hardware runs (true signals
are NaN where a back-end has none).

Layout (N samples; units in each dataset's ``unit`` attribute):

============== ======= ========================================================
dataset        shape   content
============== ======= ========================================================
t              (N,)    time of the sample [s]
a_i_meas       (N, 6)  base accelerometers as the controller saw them [m/s^2, rad/s^2]
a_i_true       (N, 6)  true base acceleration, mean over the sample (x y z theta_x theta_y theta_z)
a_f_meas       (N, 6)  floor accelerometers as the controller saw them
a_f_true       (N, 6)  true floor acceleration
q_i_true       (N, 6)  true base pose [m, rad]
r              (N, 4)  stage reference r, r', r'', r''' [m, m/s, m/s^2, m/s^3]
x_m_meas       (N,)    stage encoder [m]
x_m_true       (N,)    true stage displacement dx_m [m]
stage_error    (N,)    r - x_m_true [m]
u_base         (N, 6)  controller output, base VCM voltages [V]
u_stage        (N,)    controller output, stage current [A]
bad_sample     (N,)    1 where a measurement was NaN/Inf and the command was held
stage_theta    (N, 3)  stage feedforward parameters in use (adapted or fixed)
e_filt_base    (N, 6)  filtered error of the base adaptation [V] (NaN without it)
============== ======= ========================================================

File attributes: ``parameters`` (the plant's parameter set, JSON),
``controller_parameters`` (JSON), ``git_revision``, ``scenario``, ``seed``,
``fs_hz``, ``n_samples``, ``complete`` and any others the caller passes.

Compact logs
------------
A log may keep only every n-th sample, only some channels, and compress its datasets
(:class:`RunLog` ``every``, ``channels``, ``compression``).  Its attributes say so:

================== ==========================================================================
attribute          meaning
================== ==========================================================================
``fs_hz``          rate of the rows in the file [Hz]: the loop's rate / ``log_every``
``loop_fs_hz``     rate of the loop that produced them [Hz] (the caller's ``fs_hz``)
``log_every``      rows kept: loop samples 0, n, 2n, ... (1: every sample)
``log_channels``   the channels written (JSON list, row order; ``t`` always); the others are absent
``compression``    ``"none"`` or ``"gzip-N"``: HDF5's deflate filter at level N after its shuffle
                   filter, which every HDF5 reader decodes
``n_samples``      rows on disk
``loop_samples``   loop samples committed when the rows were last written (after a normal end:
                   all); ``n_samples == ceil(loop_samples / log_every)``.  ``samples_run``, if the
                   loop runner records it, counts the same loop samples.
================== ==========================================================================

Thinning drops samples without an anti-alias filter: spectra of a thinned log hold what lay
above its Nyquist frequency folded back.  Logs written before these attributes existed have
none of them and every channel at the loop's rate; :func:`read_log` and :func:`log_fs_hz` read
both kinds alike.  :func:`iter_log` reads a long log in blocks of rows, in constant memory.
"""

from __future__ import annotations

import functools
import json
import shutil
import subprocess
from pathlib import Path
from typing import Any, Iterator, Sequence

import h5py
import numpy as np
from numpy.typing import NDArray

from avis_mb.model.errors import AvisError, ConfigError
from avis_mb.model.parameters import nominal_fs_hz
from avis_mb.model.layout import LOG_CHANNELS, LOG_ROW

__all__ = ["CHANNELS", "COLUMNS", "COMPRESSIONS", "RunLog", "read_log", "iter_log", "log_fs_hz", "git_revision",
           "LogError", "StorageError"]

Array = NDArray[np.float64]

CHANNELS: dict[str, tuple[tuple[int, ...], str, str]] = {
    name: (shape, unit, description) for name, shape, unit, description in LOG_CHANNELS}
"""The channels: name -> (shape per sample, unit, description), in row order; the table is
:data:`avis_mb.model.layout.LOG_CHANNELS`, which the compiled row filler (:func:`avis_mb.io.loop.fill_row`)
reads its offsets from too."""

COLUMNS: dict[str, slice] = {field.name: field.slice for field in LOG_ROW}
"""Where each channel sits in a row of :meth:`RunLog.row` (the true signals a_i, a_f, q_i, x_m are contiguous);
:data:`avis_mb.model.layout.LOG_ROW`."""
ROW_WIDTH = LOG_ROW.size


class LogError(AvisError, ValueError):
    """A run log is missing, unreadable or not in this layout; the message names the file."""


RESERVE_BYTES = 1 << 20
"""Free space a run log keeps in hand beyond its rows: its attributes, chunk index and the closing records [B]."""


class StorageError(LogError):
    """A run log cannot be written (a full disk, a quota, a read-only folder); the message names the file
    and the cause, and the rows written before stay readable."""


def git_revision(path: Path | None = None) -> str:
    """The git revision of the source tree (with '+dirty' for local changes), or 'unknown'.

    Asked of git once per process and folder: the code a process runs is what it imported, whatever
    happens to the files later.

    Parameters
    ----------
    path : Path, optional
        A folder inside the work tree to ask.  Default: the folder of this module, which counts
        only when git tracks this module there (a checkout, editable install); an installed copy
        (site-packages, also a virtual environment inside a checkout) gives
        ``'unknown (installed avis <version>)'``, not the revision of whatever repository
        happens to enclose it.

    Returns
    -------
    str
        ``'<sha>'``, ``'<sha>+dirty'`` or ``'unknown...'``.
    """
    return _git_revision(None if path is None else Path(path).resolve())


@functools.lru_cache(maxsize=8)
def _git_revision(path: Path | None) -> str:
    """:func:`git_revision`, asked of git."""
    here = Path(__file__).resolve()
    cwd = here.parent if path is None else path
    try:
        if path is None:
            tracked = subprocess.run(["git", "ls-files", "--error-unmatch", here.name], cwd=cwd,
                                     capture_output=True, text=True, timeout=5)
            if tracked.returncode != 0:
                return _installed_revision()
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                               capture_output=True, text=True, timeout=5)
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _installed_revision() -> str:
    from importlib import metadata

    try:
        return f"unknown (installed avis {metadata.version('avis')})"
    except metadata.PackageNotFoundError:
        return "unknown"


COMPRESSIONS: tuple[str, ...] = ("none", "gzip", *(f"gzip-{level}" for level in range(1, 10)))
"""Values of :class:`RunLog` ``compression``: none, or HDF5's deflate filter (``gzip``: level 1, ``gzip-N``:
level N, 1 fastest to 9 smallest), always after the shuffle filter.  Only filters built into every HDF5
library are offered, so that any HDF5 reader (MATLAB, h5py, HDFView, the C library) opens the file."""


def _log_channels(channels: Sequence[str] | None, what: str) -> tuple[str, ...]:
    """The channels to write or read, in row order: all of :data:`CHANNELS` for None.

    Parameters
    ----------
    channels : sequence of str, optional
        Channel names (any order, repeats allowed).
    what : str
        Who asks, for the message (e.g. the file).

    Returns
    -------
    tuple of str
        The names in the order of :data:`CHANNELS`.

    Raises
    ------
    ConfigError
        If a name is not a channel (a bare string, too); the message names it and the allowed ones.
    """
    if channels is None:
        return tuple(CHANNELS)
    if isinstance(channels, str):
        raise ConfigError(f"{what}: channels must be a list of names, not the string {channels!r}")
    unknown = [name for name in channels if name not in CHANNELS]
    if unknown:
        raise ConfigError(f"{what}: unknown log channel(s) {', '.join(map(repr, unknown))} "
                          f"(allowed: {', '.join(CHANNELS)})")
    wanted = set(channels)
    return tuple(name for name in CHANNELS if name in wanted)


def _compression(compression: str | None, what: str) -> tuple[str, dict[str, Any]]:
    """The label recorded in ``attrs["compression"]`` and the h5py dataset options of a compression setting.

    Parameters
    ----------
    compression : str, optional
        One of :data:`COMPRESSIONS` (case-insensitive), or None for none.
    what : str
        Who asks, for the message.

    Returns
    -------
    label : str
        ``"none"`` or ``"gzip-N"``.
    options : dict
        Keyword arguments for :meth:`h5py.Group.create_dataset` (empty for none).

    Raises
    ------
    ConfigError
        If the setting is not one of :data:`COMPRESSIONS`.
    """
    name = "none" if compression is None else str(compression).strip().lower()
    if name not in COMPRESSIONS:
        raise ConfigError(f"{what}: unknown log compression {compression!r} (allowed: {', '.join(COMPRESSIONS)}; "
                          "only filters every HDF5 reader has)")
    if name == "none":
        return name, {}
    level = 1 if name == "gzip" else int(name.split("-")[1])
    return f"gzip-{level}", {"compression": "gzip", "compression_opts": level, "shuffle": True}


def _rate_hz(attrs: dict[str, Any]) -> float:
    """``fs_hz`` of a file's (or a caller's) attributes, else the ``io.fs_hz`` of their ``parameters``, else
    the nominal parameter set's rate [Hz]."""
    if attrs.get("fs_hz"):
        return float(attrs["fs_hz"])
    params = attrs.get("parameters")
    if isinstance(params, dict) and isinstance(params.get("io"), dict) and "fs_hz" in params["io"]:
        return float(params["io"]["fs_hz"])
    return nominal_fs_hz()


class RunLog:
    """Append-only HDF5 log of one run.

    The caller fills :meth:`row` and calls :meth:`commit` once per loop sample; with ``every`` > 1 only
    loop samples 0, n, 2n, ... become rows (a skipped sample's row is written over by the next one).

    Parameters
    ----------
    path : Path
        File to create (overwritten).
    metadata : dict
        File attributes; dicts and lists are stored as JSON.  Its ``fs_hz`` is the loop's rate [Hz]
        (default: the ``io.fs_hz`` of its ``parameters``, else the nominal parameter set's rate); the
        file records it as ``loop_fs_hz`` and the rate of its rows, ``fs_hz / every``, as ``fs_hz``.
    chunk : int, optional
        Rows buffered between writes (default one second of rows: ``fs_hz / every``).
    every : int, optional
        Keep every n-th loop sample (default 1: all), recorded as ``log_every``.  The samples are
        dropped, not filtered: a spectrum of the rows folds what lies above ``fs_hz / (2 every)`` back
        below it, and RMS values and maxima are those of the kept samples.
    channels : sequence of str, optional
        The channels of :data:`CHANNELS` to write (default all; ``t`` is always written), recorded as
        ``log_channels``.  The others get no dataset; their columns of :meth:`row` may still be filled.
    compression : str, optional
        One of :data:`COMPRESSIONS` (default None: none), recorded as ``compression``.

    Raises
    ------
    ConfigError
        For an unknown channel or compression, or ``every`` or ``chunk`` < 1 (before any file is made).
    StorageError
        If the file cannot be created or written.
    """

    def __init__(self, path: str | Path, metadata: dict[str, Any], chunk: int | None = None, *, every: int = 1,
                 channels: Sequence[str] | None = None, compression: str | None = None) -> None:
        self.path = Path(path)
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise ConfigError(f"{self.path}: every must be a whole number >= 1 (got {every!r})")
        self.every = int(every)
        names = _log_channels(channels, str(self.path))
        self.channels: tuple[str, ...] = names if "t" in names else _log_channels(("t", *names), str(self.path))
        """The channels written, in row order."""
        self.compression, filters = _compression(compression, str(self.path))
        self._direct = not filters
        loop_fs = _rate_hz(metadata)
        self.fs_hz = loop_fs / self.every
        """Rate of the rows written [Hz]."""
        if chunk is None:
            chunk = max(1, int(round(self.fs_hz)))
        if chunk < 1:
            raise ConfigError(f"{self.path}: chunk must be >= 1 row (got {chunk!r})")
        self.failed: str | bool = False
        """False, or the storage error that ended the writing (the rows on disk before it stay)."""
        self._fill = 0
        self._skip = 0  # loop samples still to drop before the next kept one
        self.n_samples = 0
        """Rows on disk."""
        self.chunk = chunk
        self._buf = np.full((chunk, ROW_WIDTH), np.nan)
        self._row_bytes = 8 * sum(COLUMNS[name].stop - COLUMNS[name].start for name in self.channels)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            free = shutil.disk_usage(self.path.parent).free
            if free < RESERVE_BYTES:
                raise StorageError(f"{self.path}: cannot create the run log (no space left on the device: "
                                   f"{free / 1e6:.2f} MB free, {RESERVE_BYTES / 1e6:.2f} MB needed)")
            self._file = h5py.File(self.path, "w")
        except OSError as exc:
            raise StorageError(f"{self.path}: cannot create the run log ({self._cause(exc)})") from None
        try:
            for key, value in metadata.items():
                self._file.attrs[key] = json.dumps(value) if isinstance(value, (dict, list)) else value
            self._file.attrs.update({
                "fs_hz": self.fs_hz, "loop_fs_hz": loop_fs, "log_every": self.every,
                "log_channels": json.dumps(list(self.channels)), "compression": self.compression,
                "n_samples": 0, "loop_samples": 0, "complete": False})
            for name in self.channels:
                shape, unit, desc = CHANNELS[name]
                # uncompressed: one HDF5 chunk per buffer of rows, written whole (write_direct_chunk)
                ds = self._file.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape), dtype="f8",
                                               chunks=(chunk if self._direct else min(chunk, 4096), *shape),
                                               **filters)
                ds.attrs["unit"], ds.attrs["description"] = unit, desc
            self._file.flush()
        except (OSError, RuntimeError) as exc:
            self.failed = f"{type(exc).__name__}: {exc}".splitlines()[0]
            self._abandon()
            raise StorageError(f"{self.path}: cannot write the run log ({self._cause(exc)})") from None

    @property
    def loop_samples(self) -> int:
        """Loop samples committed so far (kept and skipped)."""
        kept = self.n_samples + self._fill
        return kept * self.every - self._skip if kept else 0

    def row(self) -> Array:
        """The next row, a view to fill in place with the columns of :data:`COLUMNS` (then :meth:`commit`).

        Columns left unfilled stay NaN.

        Returns
        -------
        ndarray, shape (ROW_WIDTH,)
            View into the buffer; each channel in its unit of :data:`CHANNELS` (SI).
        """
        return self._buf[self._fill]

    def commit(self) -> None:
        """Finish the current loop sample: keep its row (one in ``every``), write the buffer when it is full."""
        if self._skip:
            self._skip -= 1
            if not self._skip:  # the next sample is kept: it starts from a blank row, not from the skipped ones
                self._buf[self._fill] = np.nan
            return
        self._skip = self.every - 1
        self._fill += 1
        if self._fill == self.chunk:
            self._write()

    def block_state(self) -> tuple[Array, int, int]:
        """The row buffer and its counters, for a compiled writer that fills rows as :meth:`commit` does.

        Returns
        -------
        buffer : ndarray, shape (chunk, ROW_WIDTH)
            The rows (:meth:`row` is ``buffer[fill]``).
        fill : int
            Rows kept in the buffer so far.
        skip : int
            Loop samples still to drop before the next kept one (``every`` > 1).
        """
        return self._buf, self._fill, self._skip

    def commit_block(self, fill: int, skip: int) -> None:
        """Take the counters back from a compiled writer (:meth:`block_state`); write a full buffer.

        Parameters
        ----------
        fill, skip : int
            The counters after the writer's rows, ``fill`` at most ``chunk``.
        """
        self._fill, self._skip = int(fill), int(skip)
        if self._fill == self.chunk:
            self._write()

    def _room_for(self, n_rows: int) -> None:
        """Refuse to write ``n_rows`` more unless the disk has room for them and a reserve.

        HDF5 cannot be trusted once a write failed half-way (the file may not open again), so the free
        space is checked first: twice the rows' bytes (uncompressed, of the channels written) and
        :data:`RESERVE_BYTES` for the file's own records.  Short of it the file is closed intact, marked
        incomplete with the reason, and a :class:`StorageError` names it; the rows written before stay readable.
        """
        need = 2 * n_rows * self._row_bytes + RESERVE_BYTES
        try:
            free = shutil.disk_usage(self.path.parent).free
        except OSError:  # cannot tell: let the write itself report
            return
        if free >= need:
            return
        self.failed = f"no space left on the device ({free / 1e6:.2f} MB free, {need / 1e6:.2f} MB needed)"
        try:
            self._file.attrs["complete"] = False
            self._file.attrs["error"] = f"storage: {self.failed}"
        except (OSError, RuntimeError):
            pass
        self._abandon()
        raise StorageError(f"{self.path}: cannot write the run log ({self.failed}); the {self.n_samples} rows "
                           "written before stay readable")

    def _write(self) -> None:
        n = self._fill
        if self.failed:
            return
        if n == 0:
            self._file.attrs["loop_samples"] = self.loop_samples
            return
        self._room_for(n)
        # a full buffer at a chunk boundary goes to disk as one raw chunk, past HDF5's chunk cache (2 ms less
        # per 9000 rows of every channel); a partial one (the last) through the usual selection
        whole = self._direct and n == self.chunk and self.n_samples % self.chunk == 0
        try:
            for name in self.channels:
                ds = self._file[name]
                ds.resize(self.n_samples + n, axis=0)
                rows = self._buf[:n, COLUMNS[name]].reshape(n, *CHANNELS[name][0])
                if whole:
                    ds.id.write_direct_chunk((self.n_samples,) + (0,) * (rows.ndim - 1), np.ascontiguousarray(rows))
                else:
                    ds[self.n_samples:] = rows
            self._file.attrs["n_samples"] = self.n_samples + n
            self._file.attrs["loop_samples"] = self.loop_samples
            self._file.flush()
        except (OSError, RuntimeError) as exc:  # full disk, quota, a vanished or read-only folder
            self.failed = f"{type(exc).__name__}: {exc}".splitlines()[0]
            self._abandon()
            raise StorageError(f"{self.path}: cannot write the run log ({self._cause(exc)}); the "
                               f"{self.n_samples} rows written before stay readable") from None
        self.n_samples += n
        self._fill = 0
        self._buf[:n] = np.nan  # only after every channel is on disk

    @staticmethod
    def _cause(exc: BaseException) -> str:
        """The operating system's reason in a few words (errno 28: no space left on the device)."""
        text = str(exc)
        for errno_name, words in (("errno = 28", "no space left on the device"), ("errno = 30", "read-only file system"),
                                  ("errno = 122", "disk quota exceeded"), ("No space left", "no space left on the device"),
                                  ("Read-only", "read-only file system")):
            if errno_name in text:
                return words
        return text.splitlines()[0] if text else type(exc).__name__

    def _abandon(self) -> None:
        """Close the file without writing more (after a storage error); HDF5's complaints are swallowed."""
        try:
            self._file.close()
        except Exception:  # noqa: BLE001 - the file is lost for writing; what is on disk stays as it was
            pass

    def close(self, complete: bool = True, **attrs: Any) -> None:
        """Write what is buffered, record whether the run completed, close the file.

        Does nothing if the file is closed already.

        Parameters
        ----------
        complete : bool, optional
            Value of ``attrs["complete"]``: whether the run ended normally.
        **attrs
            Further file attributes (e.g. counters of the run); dicts and lists are stored as JSON.
        """
        if self.failed or not self._file.id.valid:
            return
        self._write()
        self._file.attrs["complete"] = complete
        for key, value in attrs.items():
            self._file.attrs[key] = json.dumps(value) if isinstance(value, (dict, list)) else value
        self._file.close()

    def __enter__(self) -> "RunLog":
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(complete=exc_type is None)


def log_fs_hz(log: dict[str, Any]) -> float:
    """The rate of the rows of a run log [Hz].

    Parameters
    ----------
    log : dict
        A log as :func:`read_log` returns it.

    Returns
    -------
    float
        Its ``fs_hz`` attribute (a thinned log records its rows' rate there), else the ``io.fs_hz`` of
        its ``parameters`` attribute, else the nominal parameter set's rate, divided by its
        ``log_every`` (1 if absent).
    """
    attrs = log.get("attrs", {})
    if "fs_hz" in attrs:
        return float(attrs["fs_hz"])
    return _rate_hz(attrs) / int(attrs.get("log_every", 1))


def _decoded_attrs(f: h5py.File) -> dict[str, Any]:
    """A file's attributes: strings starting with ``{`` or ``[`` decoded from JSON where they parse, numpy
    scalars as Python scalars."""
    attrs = {}
    for key, value in f.attrs.items():
        if isinstance(value, str) and value[:1] in "{[":
            try:
                value = json.loads(value)
            except json.JSONDecodeError:
                pass
        attrs[key] = value.item() if isinstance(value, np.generic) else value
    return attrs


def _written_channels(f: h5py.File, path: Path) -> tuple[str, ...]:
    """The channels a log holds: its ``log_channels`` attribute, else all of :data:`CHANNELS`.

    Raises
    ------
    LogError
        If one of them has no dataset, or ``log_channels`` is not a list of channel names.
    """
    listed = f.attrs.get("log_channels")
    if listed is None:
        names = tuple(CHANNELS)
    else:
        try:
            decoded = json.loads(listed)
            names = _log_channels(decoded, str(path)) if isinstance(decoded, list) else None
        except (TypeError, json.JSONDecodeError, ConfigError):
            names = None
        if names is None:
            raise LogError(f"{path}: not an avis run log (log_channels is {listed!r}, not a list of channels)")
    missing = [name for name in names if name not in f]
    if missing:
        raise LogError(f"{path}: not an avis run log (missing channel(s) {', '.join(missing)})")
    return names


def _open_log(path: Path) -> h5py.File:
    """Open a run log for reading; LogError if it is missing or not HDF5."""
    if not path.exists():
        raise LogError(f"{path}: no such run log")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise LogError(f"{path}: not readable as HDF5 ({exc})") from None


def read_log(path: str | Path, channels: Sequence[str] | None = None) -> dict[str, Any]:
    """Read a run log: the datasets as arrays and ``attrs`` (JSON attributes decoded).

    Parameters
    ----------
    path : str or Path
        HDF5 file written by :class:`RunLog` (possibly of an interrupted run, thinned, with some
        channels or compressed).
    channels : sequence of str, optional
        Read only these channels of :data:`CHANNELS` (default: every channel the log has).

    Returns
    -------
    dict of str to object
        Each channel read as an ndarray of shape (N, ...) in its unit (SI), one row per row of the log
        (at :func:`log_fs_hz`), and ``"attrs"``: the file attributes, strings starting with ``{`` or
        ``[`` decoded from JSON where they parse, numpy scalars as Python scalars.  A channel its
        writer left out (not in ``attrs["log_channels"]``) is absent.

    Raises
    ------
    LogError
        If the file is missing, not HDF5, or lacks a channel it should have: one of its
        ``log_channels``, or, for a log without that attribute, any of :data:`CHANNELS`.
    ConfigError
        If ``channels`` names something that is not a channel.
    """
    path = Path(path)
    wanted = _log_channels(channels, str(path))
    f = _open_log(path)
    try:
        with f:
            present = _written_channels(f, path)
            out: dict[str, Any] = {name: f[name][...] for name in wanted if name in present}
            out["attrs"] = _decoded_attrs(f)
            return out
    except OSError as exc:
        raise LogError(f"{path}: not readable as HDF5 ({exc})") from None


def iter_log(path: str | Path, channels: Sequence[str] | None, start: int = 0,
             chunk: int = 65536) -> Iterator[dict[str, Array]]:
    """Read a run log in blocks of rows, for statistics over a long run in constant memory.

    The file is checked when this is called (a missing file or channel raises at once, not on the
    first block) and held open while the blocks are read.

    Parameters
    ----------
    path : str or Path
        HDF5 file written by :class:`RunLog`.
    channels : sequence of str, optional
        The channels of :data:`CHANNELS` to read; None: every channel the log has.  A channel its
        writer left out (not in ``attrs["log_channels"]``) is absent from the blocks, as in :func:`read_log`.
    start : int, optional
        First row to read (rows are at :func:`log_fs_hz`, so row ``k`` is at ``t[k]`` [s]).
    chunk : int, optional
        Rows per block, at most (default 65536: 7.3 s at 9 kHz, 3.1 MB for a six-axis channel).

    Yields
    ------
    dict of str to ndarray
        The rows ``start + i*chunk`` up to ``start + (i+1)*chunk`` (fewer in the last block) of each
        channel, shape (rows, ...), in the channel's unit (SI).  Concatenated, the blocks equal
        ``read_log(path)[name][start:]``.

    Raises
    ------
    LogError
        As :func:`read_log`.
    ConfigError
        If ``channels`` names something that is not a channel, or ``start`` < 0 or ``chunk`` < 1.

    Examples
    --------
    RMS of the true base acceleration over a run, block by block::

        total, n = np.zeros(6), 0
        for block in iter_log("run.h5", ["a_i_true"]):
            total += np.sum(block["a_i_true"] ** 2, axis=0)
            n += len(block["a_i_true"])
        rms = np.sqrt(total / n)  # [m/s^2, rad/s^2]
    """
    path = Path(path)
    wanted = _log_channels(channels, str(path))
    if start < 0 or chunk < 1:
        raise ConfigError(f"{path}: iter_log needs start >= 0 and chunk >= 1 (got start={start}, chunk={chunk})")
    with _open_log(path) as f:
        names = tuple(name for name in wanted if name in _written_channels(f, path))
    return _blocks(path, names, int(start), int(chunk))


def _blocks(path: Path, names: tuple[str, ...], start: int, chunk: int) -> Iterator[dict[str, Array]]:
    """The blocks of :func:`iter_log` (the file opened on the first one, closed after the last)."""
    with _open_log(path) as f:
        rows = min((f[name].shape[0] for name in names), default=0)
        for first in range(start, rows, chunk):
            last = min(first + chunk, rows)
            yield {name: f[name][first:last] for name in names}
