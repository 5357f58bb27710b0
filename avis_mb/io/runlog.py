"""Run logs: every sample of a run in one HDF5 file, written so that an interrupted run keeps what it had.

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
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from numpy.typing import NDArray

from avis_mb.model.errors import AvisError
from avis_mb.model.parameters import nominal_fs_hz
from avis_mb.model.layout import LOG_CHANNELS, LOG_ROW

__all__ = ["CHANNELS", "COLUMNS", "RunLog", "read_log", "log_fs_hz", "git_revision", "LogError", "StorageError"]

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


class RunLog:
    """Append-only HDF5 log of one run.

    Parameters
    ----------
    path : Path
        File to create (overwritten).
    metadata : dict
        File attributes; dicts and lists are stored as JSON.
    chunk : int, optional
        Rows buffered between writes (default one second at the metadata's ``fs_hz``, or at the
        nominal parameter set's rate).
    """

    def __init__(self, path: str | Path, metadata: dict[str, Any], chunk: int | None = None) -> None:
        if chunk is None:
            chunk = max(1, int(round(float(metadata.get("fs_hz") or nominal_fs_hz()))))
        self.path = Path(path)
        self.failed: str | bool = False
        """False, or the storage error that ended the writing (the rows on disk before it stay)."""
        self._fill = 0
        self.n_samples = 0
        self.chunk = chunk
        self._buf = np.full((chunk, ROW_WIDTH), np.nan)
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
            self._file.attrs["n_samples"] = 0
            self._file.attrs["complete"] = False
            for name, (shape, unit, desc) in CHANNELS.items():
                ds = self._file.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape), dtype="f8",
                                               chunks=(min(chunk, 4096), *shape))
                ds.attrs["unit"], ds.attrs["description"] = unit, desc
            self._file.flush()
        except (OSError, RuntimeError) as exc:
            self.failed = f"{type(exc).__name__}: {exc}".splitlines()[0]
            self._abandon()
            raise StorageError(f"{self.path}: cannot write the run log ({self._cause(exc)})") from None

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
        """Finish the current row; writes the buffer to disk when it is full."""
        self._fill += 1
        if self._fill == self.chunk:
            self._write()

    def _room_for(self, n_rows: int) -> None:
        """Refuse to write ``n_rows`` more unless the disk has room for them and a reserve.

        HDF5 cannot be trusted once a write failed half-way (the file may not open again), so the free
        space is checked first: twice the rows' bytes and :data:`RESERVE_BYTES` for the file's own
        records.  Short of it the file is closed intact, marked incomplete with the reason, and a
        :class:`StorageError` names it; the rows written before stay readable.
        """
        need = 2 * n_rows * ROW_WIDTH * 8 + RESERVE_BYTES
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
        if n == 0 or self.failed:
            return
        self._room_for(n)
        try:
            for name, (shape, _, _) in CHANNELS.items():
                ds = self._file[name]
                ds.resize(self.n_samples + n, axis=0)
                ds[self.n_samples:] = self._buf[:n, COLUMNS[name]].reshape(n, *shape)
            self._file.attrs["n_samples"] = self.n_samples + n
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
    """The sample rate of a run log [Hz].

    Parameters
    ----------
    log : dict
        A log as :func:`read_log` returns it.

    Returns
    -------
    float
        Its ``fs_hz`` attribute, else the ``io.fs_hz`` of its ``parameters`` attribute, else the
        nominal parameter set's rate.
    """
    attrs = log.get("attrs", {})
    if "fs_hz" in attrs:
        return float(attrs["fs_hz"])
    params = attrs.get("parameters")
    if isinstance(params, dict) and isinstance(params.get("io"), dict) and "fs_hz" in params["io"]:
        return float(params["io"]["fs_hz"])
    return nominal_fs_hz()


def read_log(path: str | Path) -> dict[str, Any]:
    """Read a run log: the datasets as arrays and ``attrs`` (JSON attributes decoded).

    Parameters
    ----------
    path : str or Path
        HDF5 file written by :class:`RunLog` (possibly of an interrupted run).

    Returns
    -------
    dict of str to object
        Each channel of :data:`CHANNELS` as an ndarray of shape (N, ...) in its unit (SI), and
        ``"attrs"``: the file attributes, strings starting with ``{`` or ``[`` decoded from JSON
        where they parse, numpy scalars as Python scalars.

    Raises
    ------
    LogError
        If the file is missing, not HDF5, or lacks a channel of :data:`CHANNELS`.
    """
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such run log")
    try:
        with h5py.File(path, "r") as f:
            missing = [name for name in CHANNELS if name not in f]
            if missing:
                raise LogError(f"{path}: not an avis run log (missing channel(s) {', '.join(missing)})")
            out: dict[str, Any] = {name: f[name][...] for name in CHANNELS}
            attrs = {}
            for key, value in f.attrs.items():
                if isinstance(value, str) and value[:1] in "{[":
                    try:
                        value = json.loads(value)
                    except json.JSONDecodeError:
                        pass
                attrs[key] = value.item() if isinstance(value, np.generic) else value
            out["attrs"] = attrs
            return out
    except OSError as exc:
        raise LogError(f"{path}: not readable as HDF5 ({exc})") from None
