"""The simulated plant behind the I/O interface: sensors, actuators, ADC and DAC delays."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .disturbances import FloorMotion
from .interface import Command, Measurement, PlantIO
from ._plant_kernel import sense
from .plant import Plant

__all__ = ["SimulatedIO", "TRUTH_LAYOUT", "TRUTH_SIZE"]

Array = NDArray[np.float64]

TRUTH_LAYOUT = {"a_i": slice(0, 6), "a_f": slice(6, 12), "q_i": slice(12, 18), "dx_m": 18}
"""Where the true signals sit in :attr:`SimulatedIO.truth`."""
TRUTH_SIZE = 19
NOISE_BLOCK = 4096  # sensor noise is drawn this many samples at a time


class SimulatedIO(PlantIO):
    """The simulated plant with its sensors, actuators and I/O delays.

    Parameters
    ----------
    plant : Plant
        The plant (its model carries the true parameters, including ``io``).
    floor : FloorMotion, optional
        Prescribed floor motion, one row per sample; at rest if omitted (or
        after its last sample).
    seed : int
        Seed of the sensor noise.
    noise : bool
        Sensor noise and encoder quantisation on (default) or off.
    base_force : ndarray, shape (N, 6), optional
        Direct disturbance wrench on the base per sample [N, N m].

    Notes
    -----
    Sample k: ``read()`` returns the sensors as they were ``adc_delay_samples``
    samples ago; ``write()`` queues the command, which reaches the actuators
    ``dac_delay_samples`` samples later, and advances the plant one sample.
    Accelerometers measure the generalised accelerations of floor and base
    axes plus white noise of the stated density; the encoder measures dx_m
    rounded to its resolution.  The true signals of each sample are kept in
    ``truth`` for the log (layout :data:`TRUTH_LAYOUT`).
    """

    def __init__(self, plant: Plant, floor: FloorMotion | None = None, seed: int = 0, noise: bool = True,
                 base_force: Array | None = None) -> None:
        io = plant.model.params.io
        self.plant, self.floor, self.base_force = plant, floor, base_force
        self.fs_hz = plant.fs_hz
        self._rng = np.random.default_rng(seed)
        self._sigma = io.accelerometer_noise_density * np.sqrt(self.fs_hz / 2) if noise else 0.0
        self._res = io.encoder_resolution if noise else 0.0
        self._noise = np.zeros((NOISE_BLOCK, 12))
        # ring buffers: ADC rows [floor 6, base 6, encoder], DAC rows [voltages 6, current]
        self._adc = np.zeros((io.adc_delay_samples + 1, 13))
        self._dac = np.zeros((io.dac_delay_samples + 1, 7))
        self._floor_rows = None if floor is None else np.stack([floor.q, floor.v, floor.a], axis=1)
        self.k = 0
        self._sensed = -1
        self.truth = np.zeros(TRUTH_SIZE)
        """True signals of the current sample: a_i (6), a_f (6), q_i (6), dx_m (see TRUTH_LAYOUT)."""
        self._out = Measurement()
        self._zero = np.zeros(6)

    def _load_floor(self, k: int) -> None:
        """The plant's floor state at sample k (at rest at its last pose after the recorded motion)."""
        rows = self._floor_rows
        if rows is None:
            return
        if k < rows.shape[0]:
            self.plant.floor_state[:] = rows[k]
        else:
            fs = self.plant.floor_state
            fs[0], fs[1:] = rows[-1, 0], 0.0

    def activate(self) -> None:
        self._dac[:] = 0.0
        self.plant.floor_state[:] = 0.0
        self._load_floor(0)
        super().activate()

    def deactivate(self) -> None:
        self._dac[:] = 0.0
        super().deactivate()

    def _sense(self, slot: Array) -> None:
        plant, k = self.plant, self.k
        self._load_floor(k)
        self._sensed = k  # the plant already holds this sample's floor state
        noise = self._noise[k % NOISE_BLOCK]
        if self._sigma and k % NOISE_BLOCK == 0:
            self._rng.standard_normal(out=self._noise)
            self._noise *= self._sigma
        sense(plant._S, plant._P, slot, self.truth, noise, self._res)

    def read(self) -> Measurement:
        """The measurement of this sample, ``adc_delay_samples`` old (a buffer reused every call)."""
        adc, k = self._adc, self.k
        n = adc.shape[0]
        self._sense(adc[k % n])
        old = adc[(k + 1) % n]
        out = self._out
        out.floor_acc[:] = old[0:6]
        out.base_acc[:] = old[6:12]
        out.stage_position, out.sample, out.time = float(old[12]), k, k / self.fs_hz
        return out

    def write(self, command: Command) -> None:
        """Queue ``command`` and advance the plant by one sample."""
        dac, k = self._dac, self.k
        n = dac.shape[0]
        slot = dac[k % n]
        slot[:6] = command.base_voltage
        slot[6] = command.stage_current
        applied = dac[(k + 1) % n]
        if self.base_force is not None:
            self.plant.wrench[:] = self.base_force[k] if k < self.base_force.shape[0] else 0.0
        if self._sensed != k:
            self._load_floor(k)
        if not self.active:
            self.plant.step(self._zero, 0.0)
        else:
            self.plant.step(applied[:6], float(applied[6]))
        self.k += 1
