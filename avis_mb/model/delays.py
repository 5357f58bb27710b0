"""The delay model of the sampled loop: how many samples each signal path has, in one place.

The real-time target (and :class:`avis_mb.io.sim_io.SimulatedIO`, which models it) has

- an ADC delay of ``io.adc_delay_samples`` whole samples: the controller's sample k sees
  the sensors of sample k - adc;
- a DAC delay of ``io.dac_delay_samples`` whole samples: the command of sample k reaches the
  actuators at sample k + dac;
- the DAC's zero-order hold: the command is then held over one sample, half a sample late on
  average; its response is ZOH(s) = (1 - e^{-sT}) / (sT), of phase exactly -sT/2;
- the base accelerometers' averaging: they report the mean acceleration over the sample just
  ended, (v_k - v_{k-1}) / T (an integrate-and-dump anti-aliasing filter, see
  :func:`avis_mb.sim.kernel.sense_sample`), the same one-sample boxcar, another half sample.
  The floor accelerometers and the stage encoder are point samples.

A path is therefore ``transport`` whole samples (ADC + DAC) and a number of one-sample
boxcars (``holds``); its mean delay is ``transport + holds / 2`` samples and its frequency
response ``exp(-s transport T) ZOH(s)^holds``.  The paths of the controller and its analysis:

============================  =========  =====  =======================================
path                          transport  holds  samples at the defaults (adc = dac = 1)
============================  =========  =====  =======================================
floor feedforward             adc + dac  1      2.5 (floor accelerometer -> base force)
skyhook                       adc + dac  2      3   (base accelerometer -> base force)
base secondary path           adc + dac  2      3   (base voltage -> measured a_i; = skyhook)
stage feedback                adc + dac  1      2.5 (encoder -> stage force)
stage secondary path          adc + dac  1      2.5 (stage current -> encoder)
actuation                     dac        1      1.5 (command -> actuator)
============================  =========  =====  =======================================

The base adaptation aligns the voltages with the measured acceleration they caused over the
base secondary path, 3 whole samples (:attr:`IoDelays.base_adaptation_samples`), the base's
identified P2 has the same structure (ZOH^2 and the transport, :meth:`PathDelay.response`),
the feedforwards preview a known reference by ``dac + 1/2`` samples
(:attr:`IoDelays.reference_lead_s`), the actuation path's mean delay, so that what is left of
it is the hold's magnitude, ZOH(s) e^{sT/2} = sinc (:meth:`IoDelays.reference_feedforward`), and the PID+ compares the encoder with the reference of
``adc`` samples ago (:attr:`IoDelays.reference_lag_s`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from avis_mb.model.parameters import AvisParameters

__all__ = ["DAC_HOLD_SAMPLES", "ACCELEROMETER_AVERAGING_SAMPLES", "zoh", "PathDelay", "IoDelays"]

DAC_HOLD_SAMPLES = 0.5
"""Mean delay of the DAC's zero-order hold [samples]: the command is held over one sample."""
ACCELEROMETER_AVERAGING_SAMPLES = 0.5
"""Mean delay of the base accelerometers' mean over the sample just ended [samples]."""


def zoh(f_hz: NDArray[np.float64] | float, fs_hz: float) -> NDArray[np.complex128]:
    """Frequency response of a one-sample boxcar (the DAC's hold, the accelerometers' mean), (1 - e^{-sT}) / (sT).

    Parameters
    ----------
    f_hz : float or ndarray
        Frequencies [Hz].
    fs_hz : float
        Sample rate [Hz], T = 1 / fs.

    Returns
    -------
    ndarray of complex
        The response on ``f_hz`` (1 at f = 0); its phase is -pi f T, half a sample.
    """
    s = 2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float)) / fs_hz
    out = np.ones_like(s)
    nz = s != 0
    out[nz] = (1 - np.exp(-s[nz])) / s[nz]
    return out


@dataclass(frozen=True)
class PathDelay:
    """The delay of one signal path: whole samples of transport and one-sample boxcars.

    Parameters
    ----------
    transport_samples : int
        Whole samples of ADC and DAC delay on the path.
    holds : int
        One-sample boxcars on the path (the DAC's zero-order hold, the base accelerometers'
        averaging), half a sample of mean delay each.
    fs_hz : float
        Sample rate [Hz].
    """

    transport_samples: int
    holds: int
    fs_hz: float

    @property
    def samples(self) -> float:
        """Mean delay [samples]: transport + holds / 2."""
        return self.transport_samples + 0.5 * self.holds

    @property
    def seconds(self) -> float:
        """Mean delay [s]."""
        return self.samples / self.fs_hz

    def response(self, f_hz: NDArray[np.float64] | float) -> NDArray[np.complex128]:
        """Frequency response exp(-s transport T) ZOH(s)^holds.

        Parameters
        ----------
        f_hz : float or ndarray
            Frequencies [Hz].

        Returns
        -------
        ndarray of complex
            The path's response on ``f_hz``.
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        return np.exp(-2j * np.pi * f * self.transport_samples / self.fs_hz) * zoh(f, self.fs_hz) ** self.holds


@dataclass(frozen=True)
class IoDelays:
    """The delays of every path of the loop, from the parameter set's I/O (see the module notes).

    Parameters
    ----------
    fs_hz : float
        Sample rate [Hz] (``io.fs_hz``).
    adc_samples, dac_samples : int
        ADC and DAC delays [samples] (``io.adc_delay_samples``, ``io.dac_delay_samples``).
    """

    fs_hz: float
    adc_samples: int
    dac_samples: int

    @classmethod
    def from_params(cls, params: AvisParameters) -> "IoDelays":
        """The delays of a parameter set.

        Parameters
        ----------
        params : AvisParameters
            Its ``io`` section gives fs and the ADC and DAC delays.

        Returns
        -------
        IoDelays
        """
        io = params.io
        return cls(fs_hz=float(io.fs_hz), adc_samples=int(io.adc_delay_samples), dac_samples=int(io.dac_delay_samples))

    @property
    def transport_samples(self) -> int:
        """ADC + DAC [whole samples]: the integer part of every measurement-to-actuator path."""
        return self.adc_samples + self.dac_samples

    def _path(self, holds: int) -> PathDelay:
        return PathDelay(self.transport_samples, holds, self.fs_hz)

    @property
    def floor_feedforward(self) -> PathDelay:
        """Floor accelerometer (a point sample) to base force: ADC + DAC + the DAC's hold (2.5 samples by default)."""
        return self._path(1)

    @property
    def base_secondary(self) -> PathDelay:
        """Base voltage to measured base acceleration: ADC + DAC + hold + the accelerometers' mean (3 by default)."""
        return self._path(2)

    @property
    def skyhook(self) -> PathDelay:
        """Base accelerometer to base force: the base secondary path's delays (3 samples by default)."""
        return self._path(2)

    @property
    def stage_feedback(self) -> PathDelay:
        """Encoder (a point sample) to stage force: ADC + DAC + the DAC's hold (2.5 samples by default)."""
        return self._path(1)

    @property
    def stage_secondary(self) -> PathDelay:
        """Stage current to encoder, the structure of the identified stage P2: transport + ZOH (2.5 by default)."""
        return self._path(1)

    @property
    def actuation(self) -> PathDelay:
        """Command to actuator: the DAC's delay and its hold (1.5 samples by default)."""
        return PathDelay(self.dac_samples, 1, self.fs_hz)

    def reference_feedforward(self, f_hz: NDArray[np.float64] | float) -> NDArray[np.complex128]:
        """Response of a feedforward on a previewed reference: e^{s lead} times the actuation path.

        Parameters
        ----------
        f_hz : float or ndarray
            Frequencies [Hz].

        Returns
        -------
        ndarray of complex
            exp(s reference_lead_s) exp(-s dac T) ZOH(s); real, sin(pi f T) / (pi f T), with the
            default lead.
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        return np.exp(2j * np.pi * f * self.reference_lead_s) * self.actuation.response(f)

    @property
    def base_adaptation_samples(self) -> int:
        """Whole samples between a base voltage and the measured acceleration it caused (3 by default).

        The base adaptation compares the measurement with the commands and regressors of this
        many samples ago: the base secondary path's mean delay, an integer since it has two
        half-sample boxcars.
        """
        n = self.base_secondary.samples
        if n != int(n):
            raise ValueError(f"the base secondary path's delay is not a whole number of samples: {n}")
        return int(n)

    @property
    def reference_lead_s(self) -> float:
        """How far ahead the feedforward reads a known reference [s]: DAC + hold, so its force is on time."""
        return (self.dac_samples + DAC_HOLD_SAMPLES) / self.fs_hz

    @property
    def reference_lag_s(self) -> float:
        """How far back the PID+ reads the reference to compare it with the encoder [s]: the ADC's delay."""
        return self.adc_samples / self.fs_hz
