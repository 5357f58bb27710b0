"""The mixed feedback/feedforward controller of figure 3.3, one sample at a time.

Inputs per sample: the measurement (floor and base accelerometers, stage
encoder) and the stage reference [r, r', r'', r''']; output: six base VCM
voltages and the stage current.  Nothing else of the plant is seen.

- stage: inversion feedforward (3.21) plus PID+ (3.22) on r - encoder;
- base feedback: skyhook (3.19), optional;
- base feedforward: linear (3.17), extended or nonlinear, optional, fed by the
  floor accelerometers through 3rd-order 1 Hz weak integrators (3.15)-(3.16)
  and, for the extended and nonlinear forms, by the base state estimated the
  same way from the base accelerometers.

A sample with a NaN or Inf measurement holds the previous command and is
counted in ``bad_samples`` (and reported by ``last_bad``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from avis_mb.interface import Command, Measurement
from avis_mb.model import AvisModel

from .feedforward import ExtendedFeedforward, LinearFeedforward, NonlinearFeedforward, StageFeedforward
from .filters import weak_integrator
from .pid_plus import pid_plus
from .skyhook import Skyhook, skyhook_gains

__all__ = ["AvisController", "BASE_FF_FORMS"]

Array = NDArray[np.float64]
BASE_FF_FORMS = ("linear", "extended", "nonlinear")


class AvisController:
    """Skyhook + base feedforward + stage PID+ with inversion feedforward.

    Parameters
    ----------
    model : AvisModel
        The controller's model (its parameters may differ from the plant's).
    skyhook : bool
        Base velocity feedback on.
    base_ff : str or None
        "linear", "extended", "nonlinear" or None (off).
    skyhook_zeta : float
        Target relative damping of the base modes (thesis: 0.7).
    weak_integrator_hz : float
        Cut-off of the feedforward weak integrators (thesis: 1 Hz, 3rd order).
    stage_ff : bool
        Stage inversion feedforward on (default); off for loop measurements.
    stage_adaptation : StageAdaptation, optional
        Adapts the stage feedforward parameters online (its initial theta
        replaces the model's); updates start at ``adapt_from_s``.
    reference : object with ``at(t) -> (r, r', r'', r''')``, optional
        The stage reference generator.  With it the controller compensates
        its known I/O delays: the feedforward acts on the reference at the
        centre of the sample its command reaches the actuators,
        t + (dac_delay + 1/2) / fs, and the PID+ compares the encoder with
        the reference at the time the encoder was read, t - adc_delay / fs.
        Without it, the ``r`` passed to :meth:`step` is used for both.
    """

    def __init__(self, model: AvisModel, skyhook: bool = True, base_ff: str | None = "linear",
                 skyhook_zeta: float = 0.7, weak_integrator_hz: float = 1.0, reference=None,
                 stage_ff: bool = True, stage_adaptation=None, adapt_from_s: float = 0.0) -> None:
        if base_ff is not None and base_ff not in BASE_FF_FORMS:
            raise ValueError(f"unknown base feedforward '{base_ff}'; choose one of {', '.join(BASE_FF_FORMS)}")
        p = model.params
        fs = p.io.fs_hz
        self.fs_hz = fs
        st = p.stage
        self.stage_ff = StageFeedforward(p) if stage_ff else None
        self.stage_adaptation = stage_adaptation
        self.adapt_from_s = adapt_from_s
        if stage_adaptation is not None and self.stage_ff is not None:
            self.stage_ff.theta = stage_adaptation.theta.copy()
        self.pid = pid_plus(st.body.mass / st.force_constant, fs)
        self.skyhook_gains = skyhook_gains(model, skyhook_zeta)
        self.skyhook = Skyhook(self.skyhook_gains, p.vcm.force_constant, p.vcm.resistance, fs) if skyhook else None
        self.base_ff_form = base_ff
        self.base_ff = {None: None, "linear": lambda: LinearFeedforward(p), "extended": lambda: ExtendedFeedforward(model),
                        "nonlinear": lambda: NonlinearFeedforward(model)}[base_ff]
        if self.base_ff is not None:
            self.base_ff = self.base_ff()
        self.floor_integrator = weak_integrator(3, weak_integrator_hz, fs, channels=6)
        self.base_integrator = weak_integrator(3, weak_integrator_hz, fs, channels=6)
        self.command = Command()
        self.bad_samples = 0
        self.last_bad = False
        self._e = np.zeros(1)
        self._d, self._dd = np.zeros(21), np.zeros(21)
        self._psi = np.zeros(22)
        self.reference = reference
        self._offsets = ((p.io.dac_delay_samples + 0.5) / fs, -p.io.adc_delay_samples / fs)
        self._r_ff, self._r_err = np.zeros(4), np.zeros(4)
        self._i_fb = 0.0

    @property
    def stage_theta(self) -> Array | None:
        """Stage feedforward parameters in use (None without stage feedforward)."""
        return None if self.stage_ff is None else self.stage_ff.theta

    def step(self, meas: Measurement, r: Array) -> Command:
        """One controller sample.

        Parameters
        ----------
        meas : Measurement
        r : ndarray, shape (4,)
            Stage reference and its derivatives [m, m/s, m/s^2, m/s^3].

        Returns
        -------
        Command
            An internal object, updated in place every sample.
        """
        total = meas.floor_acc.sum() + meas.base_acc.sum() + meas.stage_position + r.sum()
        if not math.isfinite(total):
            self.bad_samples += 1
            self.last_bad = True
            if self.stage_adaptation is not None:  # keep its delay line aligned; no update
                self.stage_adaptation.step(self._e[0], self._i_fb, self._r_err, adapt=False)
            return self.command
        self.last_bad = False
        cmd = self.command
        r_err = r
        if self.reference is not None:
            r, r_err = self._r_ff, self._r_err
            r[:] = self.reference.at(meas.time + self._offsets[0])
            r_err[:] = self.reference.at(meas.time + self._offsets[1])
        self._e[0] = r_err[0] - meas.stage_position
        i_fb = float(self.pid.step(self._e)[0, 0])
        self._i_fb = i_fb
        cmd.stage_current = i_fb
        if self.stage_adaptation is not None and self.stage_ff is not None:
            theta = self.stage_adaptation.step(self._e[0], i_fb, r_err, adapt=meas.time >= self.adapt_from_s)
            self.stage_ff.theta[:] = theta
        if self.stage_ff is not None:
            cmd.stage_current += self.stage_ff.current(r)
        volts = cmd.base_voltage
        volts[:] = 0.0
        if self.skyhook is not None:
            volts += self.skyhook.step(meas.base_acc)
        if self.base_ff_form == "linear":  # psi of (3.17) assembled directly
            fl = self.floor_integrator.step(meas.floor_acc)  # rows: H a_f, H^2 a_f
            p = self._psi
            p[0:6] = meas.floor_acc
            p[6:12] = fl[0]
            p[12:18] = fl[1]
            p[18], p[19], p[20], p[21] = r[3], r[2], r[1], r[0]
            volts += self.base_ff.voltage_psi(p)
        elif self.base_ff is not None:
            fl = self.floor_integrator.step(meas.floor_acc)  # rows: H a_f, H^2 a_f
            d, dd = self._d, self._dd
            d[0:6], d[6:12], d[12:18], d[18:21] = fl[1], fl[0], meas.floor_acc, r[:3]
            dd[0:6], dd[6:12], dd[18:21] = fl[0], meas.floor_acc, r[1:4]
            est = self.base_integrator.step(meas.base_acc)
            q_b, v_b = est[1], est[0]
            if self.base_ff_form == "extended":
                volts += self.base_ff.voltage(d, dd, q_b, v_b)
            else:
                volts += self.base_ff.voltage(d, dd, q_b, v_b, meas.base_acc)
        return cmd
