"""The simulated plant behind the I/O interface: sensors, actuators, ADC and DAC delays."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .disturbances import FloorMotion
from .interface import Command, Measurement, PlantIO
from .plant import Plant

__all__ = ["SimulatedIO"]

Array = NDArray[np.float64]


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
    ``truth`` for the log.
    """

    def __init__(self, plant: Plant, floor: FloorMotion | None = None, seed: int = 0, noise: bool = True,
                 base_force: Array | None = None) -> None:
        io = plant.model.params.io
        self.plant, self.floor, self.base_force = plant, floor, base_force
        self.fs_hz = plant.fs_hz
        self._rng = np.random.default_rng(seed)
        self._sigma = io.accelerometer_noise_density * np.sqrt(self.fs_hz / 2) if noise else 0.0
        self._res = io.encoder_resolution if noise else 0.0
        self._adc = [Measurement() for _ in range(io.adc_delay_samples + 1)]
        self._dac = [Command() for _ in range(io.dac_delay_samples + 1)]
        self.k = 0
        self._sensed = -1
        self.truth = {"a_i": np.zeros(6), "a_f": np.zeros(6), "q_i": np.zeros(6), "dx_m": 0.0, "dz_c": 0.0}
        self._out = Measurement()
        self._zero = np.zeros(6)

    def _floor_sample(self, k: int) -> tuple[Array, Array, Array]:
        fl = self.floor
        if fl is None:
            return self._zero, self._zero, self._zero
        if k >= fl.a.shape[0]:  # after the recorded motion: the floor rests at its last pose
            return fl.q[-1], self._zero, self._zero
        return fl.q[k], fl.v[k], fl.a[k]

    def activate(self) -> None:
        for c in self._dac:
            c.base_voltage[:] = 0.0
            c.stage_current = 0.0
        self.plant.set_floor(*self._floor_sample(0))
        super().activate()

    def deactivate(self) -> None:
        for c in self._dac:
            c.base_voltage[:] = 0.0
            c.stage_current = 0.0
        super().deactivate()

    def _sense(self, slot: Measurement) -> None:
        plant, k = self.plant, self.k
        q_f, v_f, a_f = self._floor_sample(k)
        plant.set_floor(q_f, v_f, a_f)
        self._sensed = k  # the plant already holds this sample's floor state
        acc = plant.acceleration()
        truth = self.truth
        truth["a_i"][:] = acc[:6]
        truth["a_f"][:] = a_f
        truth["q_i"][:] = plant.x[:6]
        truth["dx_m"], truth["dz_c"] = plant.x[6], plant.x[7]
        slot.floor_acc[:] = a_f
        slot.base_acc[:] = acc[:6]
        if self._sigma:
            slot.floor_acc += self._sigma * self._rng.standard_normal(6)
            slot.base_acc += self._sigma * self._rng.standard_normal(6)
        x_m = plant.x[6]
        slot.stage_position = float(np.round(x_m / self._res) * self._res) if self._res else float(x_m)
        slot.sample, slot.time = k, k / self.fs_hz

    def read(self) -> Measurement:
        """The measurement of this sample, ``adc_delay_samples`` old (a buffer reused every call)."""
        n = len(self._adc)
        self._sense(self._adc[self.k % n])
        old = self._adc[(self.k + 1) % n] if n > 1 else self._adc[0]
        out = self._out
        out.floor_acc[:] = old.floor_acc
        out.base_acc[:] = old.base_acc
        out.stage_position, out.sample, out.time = old.stage_position, self.k, self.k / self.fs_hz
        return out

    def write(self, command: Command) -> None:
        """Queue ``command`` and advance the plant by one sample."""
        n = len(self._dac)
        slot = self._dac[self.k % n]
        slot.base_voltage[:] = command.base_voltage
        slot.stage_current = command.stage_current
        applied = self._dac[(self.k + 1) % n] if n > 1 else slot
        if self.base_force is not None:
            if self.k < self.base_force.shape[0]:
                self.plant.wrench[:] = self.base_force[self.k]
            else:
                self.plant.wrench[:] = 0.0
        if not self.active:
            self.plant.step(self._zero, 0.0, None if self._sensed == self.k else self._floor_sample(self.k))
        else:
            self.plant.step(applied.base_voltage, applied.stage_current,
                            None if self._sensed == self.k else self._floor_sample(self.k))
        self.k += 1
