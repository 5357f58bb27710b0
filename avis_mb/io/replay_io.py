"""Replay of a logged run behind the read/write interface: check a controller offline against recorded data.

``read`` hands out the measurements of the log, sample by sample, exactly as the
controller saw them then (``a_f_meas``, ``a_i_meas``, ``x_m_meas``, ``t``);
``write`` records the commands, which :attr:`ReplayIO.commands` holds for
comparison with the log's ``u_base`` and ``u_stage``.  Works on simulator and
hardware logs alike.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from avis_mb.io.interface import Command, Measurement, PlantIO
from avis_mb.io.runlog import LogError, log_fs_hz, read_log

__all__ = ["ReplayIO"]


class ReplayIO(PlantIO):
    """The measurements of a run log, one per ``read``; the commands of ``write`` kept in ``commands`` (N, 7).

    Parameters
    ----------
    log_path : str or Path
        A run log of :mod:`avis_mb.io.runlog`; its sample rate (:func:`avis_mb.io.runlog.log_fs_hz`) becomes ``fs_hz``.

    Attributes
    ----------
    commands : ndarray, shape (N, 7)
        Per sample the written base voltages [V] (6) and stage current [A]; NaN where none was written.

    Raises
    ------
    LogError
        If the file is missing or not a run log, or a thinned one (every n-th sample, or without the
        measurements a controller reads).
    """

    NEEDED = ("a_f_meas", "a_i_meas", "x_m_meas")
    """The channels a replay hands to the controller."""

    def __init__(self, log_path: str | Path) -> None:
        self.path = Path(log_path)
        log = read_log(self.path)
        every = int(log["attrs"].get("log_every", 1))
        if every != 1:
            raise LogError(f"{self.path}: the log keeps every {every}th sample (--log-every); a replay needs every one")
        missing = [c for c in self.NEEDED if c not in log]
        if missing:
            raise LogError(f"{self.path}: the log leaves out {', '.join(missing)} (--log-channels); a replay needs "
                           f"{', '.join(self.NEEDED)}")
        self.log = log
        self.fs_hz = log_fs_hz(log)
        self.n = len(log["t"])
        self.commands = np.full((self.n, 7), np.nan)
        self.k = 0
        self._meas = Measurement()

    def activate(self) -> None:
        """Rewind to the log's first sample and start."""
        self.k = 0
        super().activate()

    def read(self) -> Measurement:
        """The logged measurement of the current sample, as the controller saw it.

        Returns
        -------
        Measurement
            ``a_f_meas`` and ``a_i_meas`` [m/s^2, rad/s^2], ``x_m_meas`` [m] and ``t`` [s] of sample k;
            the same object is refilled every sample.

        Raises
        ------
        LogError
            If the replay runs past the end of the log.
        """
        k = self.k
        if k >= self.n:
            raise LogError(f"{self.path}: replay ran past the log's {self.n} samples")
        m, log = self._meas, self.log
        m.floor_acc[:] = log["a_f_meas"][k]
        m.base_acc[:] = log["a_i_meas"][k]
        m.stage_position = float(log["x_m_meas"][k])
        m.time, m.sample = float(log["t"][k]), k
        return m

    def write(self, command: Command) -> None:
        """Record the command of the current sample in ``commands`` and advance to the next sample.

        Parameters
        ----------
        command : Command
            Base VCM voltages [V] and stage current [A].
        """
        self.commands[self.k, :6] = command.base_voltage
        self.commands[self.k, 6] = command.stage_current
        self.k += 1
