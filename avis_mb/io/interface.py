"""The controller's only view of the world: a read/write cycle per sample.

``read() -> Measurement`` (floor accelerations 6, base accelerations 6, stage
encoder, sample counter, time) and ``write(Command)`` (6 base VCM voltages,
stage current), with a lifecycle: ``configure``, ``activate`` (outputs start at
zero), ``deactivate`` (outputs to zero) and context-manager use.  The
simulated plant (:mod:`avis_mb.io.sim_io`) is one implementation; network and
replay back-ends implement the same interface.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["Measurement", "Command", "PlantIO"]

Array = NDArray[np.float64]


@dataclass
class Measurement:
    """One sample of sensor data, as the controller sees it (after the ADC delay).

    Attributes
    ----------
    floor_acc : ndarray, shape (6,)
        Floor accelerometers, axes x y z theta_x theta_y theta_z [m/s^2, rad/s^2].
    base_acc : ndarray, shape (6,)
        Base accelerometers [m/s^2, rad/s^2].
    stage_position : float
        Stage encoder dx_m [m], quantised.
    sample : int
        Sample counter.
    time : float
        Time of the sample [s].
    """

    floor_acc: Array = field(default_factory=lambda: np.zeros(6))
    base_acc: Array = field(default_factory=lambda: np.zeros(6))
    stage_position: float = 0.0
    sample: int = 0
    time: float = 0.0


@dataclass
class Command:
    """One sample of actuator commands (before the DAC delay).

    Attributes
    ----------
    base_voltage : ndarray, shape (6,)
        Base VCM voltages [V].
    stage_current : float
        Stage VCM current [A].
    """

    base_voltage: Array = field(default_factory=lambda: np.zeros(6))
    stage_current: float = 0.0


class PlantIO:
    """Base class of the I/O back-ends (simulated plant, network target, replayed log)."""

    active: bool = False

    def configure(self) -> None:
        """Prepare the back-end (allocate, connect)."""

    def activate(self) -> None:
        """Start exchanging samples; outputs start at zero."""
        self.active = True

    def deactivate(self) -> None:
        """Stop; outputs go to zero."""
        self.active = False

    def read(self) -> Measurement:  # pragma: no cover - interface
        """The measurement of the current sample.

        Returns
        -------
        Measurement
            Floor and base accelerations [m/s^2, rad/s^2], stage encoder [m], sample counter, time [s].
        """
        raise NotImplementedError

    def write(self, command: Command) -> None:  # pragma: no cover - interface
        """Apply the command of the current sample and advance to the next one.

        Parameters
        ----------
        command : Command
            Base VCM voltages [V] and stage VCM current [A].
        """
        raise NotImplementedError

    def __enter__(self) -> "PlantIO":
        self.configure()
        self.activate()
        return self

    def __exit__(self, *exc: object) -> None:
        self.deactivate()
