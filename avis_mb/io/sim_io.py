"""The simulated plant behind the I/O interface: sensors, actuators, ADC and DAC delays."""

from __future__ import annotations

import threading

import numpy as np
from numpy.typing import NDArray

from avis_mb.sim.disturbances import FloorMotion, FloorStream
from avis_mb.io.interface import Command, Measurement, PlantIO
from avis_mb.model.layout import TRUTH
from avis_mb.sim.experiment import ExperimentPlant
from avis_mb.sim.plant import Plant

__all__ = ["SimulatedIO", "TRUTH_LAYOUT", "TRUTH_SIZE"]

Array = NDArray[np.float64]

TRUTH_LAYOUT = {f.name: (f.slice if f.shape else f.offset) for f in TRUTH}
"""Where the true signals sit in :attr:`SimulatedIO.truth` (from :data:`avis_mb.model.layout.TRUTH`)."""
TRUTH_SIZE = TRUTH.size
NOISE_BLOCK = 4096  # sensor noise is drawn this many samples at a time


class SimulatedIO(PlantIO):
    """The simulated plant with its sensors, actuators and I/O delays.

    Parameters
    ----------
    plant : Plant
        The plant (its model carries the true parameters, including ``io``).
    floor : FloorMotion or FloorStream, optional
        Prescribed floor motion: a record, one row per sample (the floor at rest after its last
        sample), or a stream of any length in constant memory; at rest if omitted.
    seed : int
        Seed of the sensor noise.
    noise : bool
        Sensor noise and encoder quantisation on (default) or off.
    base_force : ndarray, shape (N, 6), optional
        Direct disturbance wrench on the base per sample [N, N m].
    resistance_drift : (float, float), optional
        (relative change per second, start time [s]): the VCM resistance drifts linearly,
        R(t) = R0 (1 + rate (t - start)) after the start (a temperature drift).

    Notes
    -----
    Sample k: ``read()`` returns the sensors as they were ``adc_delay_samples``
    samples ago; ``write()`` queues the command, which reaches the actuators
    ``dac_delay_samples`` samples later and is held over that sample, and advances
    the plant one sample (the delays each path sees: :class:`avis_mb.model.delays.IoDelays`).
    Accelerometers measure the generalised accelerations of floor and base
    axes plus white noise of the stated density, the base's as their mean over
    the sample just ended (see :func:`avis_mb.sim.kernel.sense_sample`); the encoder measures dx_m
    rounded to its resolution.  The true signals of each sample are kept in
    ``truth`` for the log (layout :data:`TRUTH_LAYOUT`).  A sample is one
    compiled call each for ``read`` and ``write`` (sensing uses the closed-form
    accelerations of :mod:`avis_mb.model.kernel`, equal to Pinocchio's to
    1e-15; with ``Plant(backend="pinocchio")`` the integration stays Pinocchio's).
    """

    def __init__(self, plant: Plant, floor: FloorMotion | FloorStream | None = None, seed: int = 0, noise: bool = True,
                 base_force: Array | None = None, resistance_drift: tuple[float, float] | None = None) -> None:
        io = plant.model.params.io
        self.plant, self.floor, self.base_force = plant, floor, base_force
        self.fs_hz = plant.fs_hz
        self._rng = np.random.default_rng(seed)
        self._sigma = io.accelerometer_noise_density * np.sqrt(self.fs_hz / 2) if noise else 0.0
        self._res = io.encoder_resolution if noise else 0.0
        self._noise = np.zeros((NOISE_BLOCK, 12))
        self._spare = np.zeros((NOISE_BLOCK, 12))  # the next block, when prefetch() drew it
        self._ahead = False
        self._drawn = 0  # blocks of noise drawn
        self._lock = threading.Lock()
        # ring buffers: ADC rows [floor 6, base 6, encoder], DAC rows [voltages 6, current]
        self._adc = np.zeros((io.adc_delay_samples + 1, 13))
        self._dac = np.zeros((io.dac_delay_samples + 1, 7))
        self._drift = resistance_drift
        self._r0 = plant.resistance
        self._stream = floor if isinstance(floor, FloorStream) else None
        self._floor_rows = (np.zeros((0, 3, 6)) if floor is None or self._stream is not None
                            else np.ascontiguousarray(np.stack([floor.q, floor.v, floor.a], axis=1)))
        self.k = 0
        self._sensed = -1
        self.truth = np.zeros(TRUTH_SIZE)
        """True signals of the current sample: a_i (6), a_f (6), q_i (6), dx_m (see TRUTH_LAYOUT)."""
        self._read = np.zeros(13)  # the delayed ADC row handed out: [floor 6, base 6, encoder]
        self._out = Measurement(floor_acc=self._read[0:6], base_acc=self._read[6:12])
        self._zero = np.zeros(6)

    def _load_floor(self, k: int) -> None:
        """The plant's floor state at sample k (at rest at its last pose after the recorded motion)."""
        if self._stream is not None:
            self.plant.floor_state[:] = self._stream.row(k)
            return
        rows = self._floor_rows
        if rows.shape[0] == 0:
            return
        if k < rows.shape[0]:
            self.plant.floor_state[:] = rows[k]
        else:
            fs = self.plant.floor_state
            fs[0], fs[1:] = rows[-1, 0], 0.0

    def activate(self) -> None:
        """Start the run: the DAC ring emptied, the floor at its first sample."""
        self._dac[:] = 0.0
        self.plant.floor_state[:] = 0.0
        self._load_floor(0)
        super().activate()

    def deactivate(self) -> None:
        """End the run: the DAC ring emptied (the actuators get zero from now on)."""
        self._dac[:] = 0.0
        super().deactivate()

    def read(self) -> Measurement:
        """The measurement of this sample, ``adc_delay_samples`` old.

        Returns
        -------
        Measurement
            A buffer reused every call.
        """
        k, plant = self.k, self.plant
        j = k % NOISE_BLOCK
        if self._sigma and j == 0:
            self._next_noise()
        if self._stream is not None:  # the kernel then leaves the floor state as loaded here
            self.plant.floor_state[:] = self._stream.row(k)
        plant.sense_into(self._floor_rows, k, self._adc, self._noise[j], self._res, self.truth, self._read)
        self._sensed = k  # the plant already holds this sample's floor state
        out = self._out
        out.stage_position, out.sample, out.time = float(self._read[12]), k, k / self.fs_hz
        return out

    def _next_noise(self) -> None:
        """The next block of sensor noise: the one :meth:`prefetch` drew, or drawn now."""
        with self._lock:
            if self._ahead:
                self._noise, self._spare = self._spare, self._noise
                self._ahead = False
            else:
                self._rng.standard_normal(out=self._noise)
                self._noise *= self._sigma
            self._drawn += 1

    def prefetch(self) -> None:
        """Draw the next block of sensor noise and compute the floor stream's next segment now.

        For a server that must answer every sample in time: called from a second thread, it takes the
        0.5 ms draw of a noise block and the floor's 17 ms of FFTs (:meth:`FloorStream.prefetch`) off
        the samples that need them.  The same values in the same order as without it (the draws of
        the generator keep their order under a lock).
        """
        if self._sigma:
            with self._lock:
                if not self._ahead and self._drawn > 0:
                    self._rng.standard_normal(out=self._spare)
                    self._spare *= self._sigma
                    self._ahead = True
        if self._stream is not None:
            self._stream.prefetch()

    def block_support(self) -> str | None:
        """None when a compiled loop can run this plant's samples itself, else the reason it cannot.

        It can for the compiled ideal or experiment plant with a floor at rest or streamed
        (:class:`FloorStream`), without a base force or a resistance drift; :meth:`block_view`,
        :meth:`block_inputs` and :meth:`block_done` then hand over and take back the state.

        Returns
        -------
        str or None
        """
        if type(self.plant) not in (Plant, ExperimentPlant) or self.plant.backend != "compiled":
            return f"the plant is a {type(self.plant).__name__} ({getattr(self.plant, 'backend', '?')} backend)"
        if self.floor is not None and self._stream is None:
            return "the floor is a recorded motion"
        if self.base_force is not None or self._drift is not None:
            return "a base force or a resistance drift is applied per sample"
        return None

    def block_view(self) -> tuple[bool, Array, Array, Array, Array, Array, Array, Array, Array, Array, float]:
        """The buffers a compiled loop senses and actuates through, as :meth:`read` and :meth:`write` do.

        Returns
        -------
        tuple
            (whether the plant is the experiment plant, its state S and parameters P, the accelerometers'
            packed bank and states (experiment plant; else empty), the floor state (3, 6) the floor is
            loaded into, ADC ring, DAC ring, the delayed ADC row handed out, the truth, encoder
            resolution [m]).
        """
        S, P = self.plant.kernel_buffers
        experiment = isinstance(self.plant, ExperimentPlant)
        bank, X = self.plant.sensor_buffers if experiment else (np.zeros((0, 0)), np.zeros((0, 0)))
        return (experiment, S, P, bank, X, self.plant.floor_state, self._adc, self._dac, self._read, self.truth,
                self._res)

    def block_inputs(self, k: int) -> tuple[int, Array, Array, int]:
        """What a compiled loop from sample k reads: how far it may go, the noise and the floor.

        Parameters
        ----------
        k : int
            The next sample (:attr:`k`).

        Returns
        -------
        limit : int
            Samples it may run from k before this interface must step one (0 at a sample that draws
            the next block of noise).
        noise : ndarray, shape (NOISE_BLOCK, 12)
            The noise of sample j in row j % NOISE_BLOCK (zero without noise).
        floor : ndarray, shape (N, 3, 6)
            Rows [q, v, a] of the floor stream from sample ``first`` on (N = 0: the floor state stays).
        first : int
            The sample of ``floor[0]``.
        """
        j = k % NOISE_BLOCK
        if j == 0:
            return 0, self._noise, self._floor_rows, 0
        if self._stream is None:
            return NOISE_BLOCK - j, self._noise, self._floor_rows, 0
        rows, first = self._stream.segment(k)
        return min(NOISE_BLOCK - j, first + rows.shape[0] - k), self._noise, rows, first

    def block_done(self, n: int) -> None:
        """Take back the state after a compiled loop ran ``n`` samples from :attr:`k` (sensed, commanded).

        Parameters
        ----------
        n : int
            Samples run; the ADC ring, the delayed row and the truth hold the last one's.
        """
        if n <= 0:
            return
        self.k += n
        last = self.k - 1
        self._sensed = last
        out = self._out
        out.stage_position, out.sample, out.time = float(self._read[12]), last, last / self.fs_hz

    def pose_into(self, out: Array) -> Array:
        """The simulated state's 14 coordinates (thesis order) at this sample, into ``out``.

        Parameters
        ----------
        out : ndarray, shape (14,)
            Filled with the floor pose and the 8 dynamic coordinates [m, rad].

        Returns
        -------
        ndarray
            ``out``.
        """
        return self.plant.q_into(out)

    def write(self, command: Command) -> None:
        """Queue ``command`` and advance the plant by one sample.

        Parameters
        ----------
        command : Command
            Base voltages and stage current of this sample (applied ``dac_delay_samples`` later).
        """
        k, plant = self.k, self.plant
        if self.base_force is not None:
            plant.wrench[:] = self.base_force[k] if k < self.base_force.shape[0] else 0.0
        if self._drift is not None:
            rate, start = self._drift
            t = k / self.fs_hz
            if t > start:
                plant.set_resistance(self._r0 * (1.0 + rate * (t - start)))
        if self._sensed != k:
            self._load_floor(k)
        if not self.active:
            plant.step(self._zero, 0.0)
        else:  # queue, apply the delayed command and integrate (one compiled call)
            plant.actuate(self._dac, k, command.base_voltage, command.stage_current)
        self.k += 1
