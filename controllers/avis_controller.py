"""The mixed feedback/feedforward controller of figure 3.3, one sample at a time.

Inputs per sample: the measurement (floor and base accelerometers, stage
encoder) and the stage reference [r, r', r'', r''']; output: six base VCM
voltages and the stage current.  Nothing else of the plant is seen.

- stage: inversion feedforward (3.21) plus PID+ (3.22) on r - encoder;
- base feedback: skyhook (3.19), optional;
- base feedforward: linear (3.17), extended or nonlinear, optional, fed by the
  floor accelerometers through 3rd-order 1 Hz weak integrators (3.15)-(3.16),
  the floor state predicted over the I/O delay, and, for the extended and
  nonlinear forms, by the base state estimated the same way from the base
  accelerometers (not predicted: the base barely moves).

A sample with a NaN or Inf measurement holds the previous command and is
counted in ``bad_samples`` (and reported by ``last_bad``).
"""

from __future__ import annotations

import dataclasses

import math

import numpy as np
from numpy.typing import NDArray

from avis_mb.io.interface import Command, Measurement
from avis_mb.model.errors import ConfigError
from avis_mb.model.delays import IoDelays
from avis_mb.model.layout import CONTROLLER_BANK, CONTROLLER_IN, CONTROLLER_OUT, PSI
from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import AvisParameters

from .feedforward import ExtendedFeedforward, LinearFeedforward, NonlinearFeedforward, StageFeedforward
from ._kernels import controller_core_nl_step, controller_core_step
from .filters import FilterBank, weak_integrator
from .pid_plus import pid_plus
from .skyhook import Skyhook, skyhook_gains
from .tuning import Tunings

__all__ = ["AvisController", "BASE_FF_FORMS", "io_delay_s"]

_U_ERR, _U_BASE = CONTROLLER_IN.offset("error"), CONTROLLER_IN["base_acc"].slice
_O_I, _O_PID = CONTROLLER_OUT.offset("stage_current"), CONTROLLER_OUT.offset("pid_current")
_PSI_V, _PSI_Q = PSI["v_f"].slice, PSI["q_f"].slice

Array = NDArray[np.float64]
BASE_FF_FORMS = ("linear", "extended", "nonlinear")


def io_delay_s(params: AvisParameters) -> float:
    """The delay a measured floor signal has when its feedforward force acts [s].

    The floor feedforward path of :class:`avis_mb.model.delays.IoDelays`: ADC + DAC + the DAC's
    half-sample hold.

    Parameters
    ----------
    params : AvisParameters
        The controller's parameter set (its ``io`` section).

    Returns
    -------
    float
        The delay [s].
    """
    return IoDelays.from_params(params).floor_feedforward.seconds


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
    tunings : controllers.tuning.Tunings, optional
        The PID+ design (``pid_plus``), the skyhook's target damping and weak integrator (``skyhook``:
        0.7, 1 rad/s, thesis) and the feedforward's weak integrators (``feedforward``: 1 Hz, 3rd
        order, thesis); default :class:`controllers.tuning.Tunings` ().
    stage_ff : bool
        Stage inversion feedforward on (default); off for loop measurements.
    stage_adaptation : StageAdaptation, optional
        Adapts the stage feedforward parameters online (its initial theta
        replaces the model's); updates start at ``adapt_from_s``.
    adapt_from_s : float
        Measurement time from which the adaptations update their parameters [s] (their filters
        run from the start).
    base_adaptation : BaseAdaptation, optional
        Adapts the linear base feedforward's W online (its W replaces the
        model's, and it is the array the feedforward uses); from ``adapt_from_s``.
    reference : object with ``at(t) -> (r, r', r'', r''')``, optional
        The stage reference generator.  With it the controller compensates
        its known I/O delays: the feedforward acts on the reference at the
        centre of the sample its command reaches the actuators,
        t + (dac_delay + 1/2) / fs, and the PID+ compares the encoder with
        the reference at the time the encoder was read, t - adc_delay / fs.
        Without it, the ``r`` passed to :meth:`step` is used for both.
    floor_lead_s : float, optional
        The base feedforward acts on the floor state predicted this far ahead,
        v_f + tau a_f and q_f + tau v_f + tau^2 a_f / 2 from the weak-integrator
        estimates and the measured a_f.  Default: the I/O delay the floor terms
        see, (adc_delay + dac_delay + 1/2) / fs; 0 is the thesis's (3.17), which
        leaves the floor forces late by that delay.  The nonlinear form combines the
        predicted floor state with the current base estimate.

    Raises
    ------
    ConfigError
        An unknown ``base_ff``, a negative or non-finite ``floor_lead_s``, or a base adaptation
        without the linear base feedforward.
    """

    def __init__(self, model: AvisModel, skyhook: bool = True, base_ff: str | None = "linear",
                 tunings: Tunings | None = None, reference=None,
                 stage_ff: bool = True, stage_adaptation=None, adapt_from_s: float = 0.0,
                 base_adaptation=None, floor_lead_s: float | None = None) -> None:
        if base_ff is not None and base_ff not in BASE_FF_FORMS:
            raise ConfigError(f"unknown base feedforward '{base_ff}'; choose one of {', '.join(BASE_FF_FORMS)}")
        p = model.params
        fs = p.io.fs_hz
        self.fs_hz = fs
        if floor_lead_s is None:
            floor_lead_s = io_delay_s(p)
        if not (math.isfinite(floor_lead_s) and floor_lead_s >= 0):
            raise ConfigError(f"floor_lead_s must be a finite time >= 0 [s], got {floor_lead_s}")
        self.floor_lead_s = float(floor_lead_s)
        st = p.stage
        self.stage_ff = StageFeedforward(p) if stage_ff else None
        if base_adaptation is not None and base_ff != "linear":
            raise ConfigError(f"base adaptation needs the linear base feedforward, not '{base_ff}'")
        self.stage_adaptation = stage_adaptation
        self.base_adaptation = base_adaptation
        self.adapt_from_s = adapt_from_s
        if stage_adaptation is not None and self.stage_ff is not None:
            self.stage_ff.theta = stage_adaptation.theta.copy()
        t = Tunings() if tunings is None else tunings
        self.tunings = t
        self.pid = pid_plus(st.body.mass / st.force_constant, fs, **dataclasses.asdict(t.pid_plus))
        self.skyhook_gains = skyhook_gains(model, t.skyhook.zeta)
        sky = dict(cutoff_rad_s=t.skyhook.integrator_cutoff_rad_s, order=t.skyhook.integrator_order)
        self.skyhook = Skyhook(self.skyhook_gains, p.vcm.force_constant, p.vcm.resistance, fs, **sky) if skyhook else None
        self.base_ff_form = base_ff
        self.base_ff = {None: None, "linear": lambda: LinearFeedforward(p), "extended": lambda: ExtendedFeedforward(model),
                        "nonlinear": lambda: NonlinearFeedforward(model)}[base_ff]
        if self.base_ff is not None:
            self.base_ff = self.base_ff()
        if base_adaptation is not None:  # the feedforward reads the gains the law updates in place
            self.base_ff.W = base_adaptation.W
        order, corner = t.feedforward.weak_integrator_order, t.feedforward.weak_integrator_hz
        self.floor_integrator = weak_integrator(order, corner, fs, channels=6)
        self.base_integrator = weak_integrator(order, corner, fs, channels=6)
        # every filter of the controller in one bank on u = [e, base_acc, floor_acc]: PID+, skyhook
        # velocity, floor weak integrators, and for the extended/nonlinear forms the base estimate
        velocity = (self.skyhook or Skyhook(self.skyhook_gains, p.vcm.force_constant, p.vcm.resistance, fs, **sky)).velocity
        u_at = CONTROLLER_IN.offset
        blocks = [(self.pid, u_at("error")), (velocity, u_at("base_acc")), (self.floor_integrator, u_at("floor_acc"))]
        if base_ff in ("extended", "nonlinear"):
            blocks.append((self.base_integrator, u_at("base_acc")))
        self.bank = FilterBank(blocks, CONTROLLER_IN.size)
        y = self.bank.y
        last = CONTROLLER_BANK["base_q" if len(blocks) == 4 else "floor_q"]
        if y.size != last.stop:  # the bank's outputs in the order of the layout the compiled core reads
            raise RuntimeError(f"controller filter bank: {y.size} outputs, the layout expects {last.stop}")
        est = slice(CONTROLLER_BANK.offset("base_v"), CONTROLLER_BANK["base_q"].stop)
        self._est = y[est].reshape(2, 6) if len(blocks) == 4 else None  # H a_b, H^2 a_b
        self._mode = ((1 if skyhook else 0) | (2 if base_ff in ("linear", "extended") else 0)
                      | (4 if stage_ff and stage_adaptation is None else 0) | (8 if base_ff == "nonlinear" else 0))
        # the nonlinear form's core kernel only where it runs (the others never compile the nonlinear feedforward)
        self._core, self._nl_args = ((controller_core_nl_step, self.base_ff.kernel_args) if base_ff == "nonlinear"
                                     else (controller_core_step, ()))
        # the linear and the extended forms are both gains on psi: W psi in the compiled core
        self._W = {"linear": lambda: self.base_ff.W, "extended": lambda: self.base_ff.W_psi}.get(
            base_ff, lambda: np.zeros((6, 22)))()
        self._gain_v = self.skyhook.gain_v if skyhook else np.zeros(6)
        self._theta = self.stage_ff.theta if self.stage_ff is not None else np.zeros(3)
        self._out = np.zeros(CONTROLLER_OUT.size)
        self._volts = self._out[CONTROLLER_OUT["volts"].slice]
        self._psi = self._out[CONTROLLER_OUT["psi"].slice]
        self._form_adaptation = False
        self._d, self._dd = np.zeros(21), np.zeros(21)
        self.command = Command(base_voltage=self._volts)
        self.bad_samples = 0
        self.last_bad = False
        self.reference = reference
        delays = IoDelays.from_params(p)
        self._offsets = (delays.reference_lead_s, -delays.reference_lag_s)
        self._rr = np.zeros((2, 4))  # reference for the feedforward (row 0) and for the error (row 1)

    def block_view(self) -> dict:
        """What a compiled loop needs to run :meth:`step` itself on this controller's buffers (then :meth:`block_done`).

        Returns
        -------
        dict
            ``bank``: the filter bank's (P, T, X, wk, u, y); ``W``, ``gain_v``, ``theta``: the
            linear/extended gains on psi, the skyhook gains, the stage feedforward's parameters;
            ``out``, ``rr``: the core's output and the two reference rows; ``nonlinear``: the nonlinear
            feedforward's kernel arguments or None; ``mode``: the core's mode bits; ``lead_s``: the
            floor prediction [s]; ``offsets_s``: the reference's lead for the feedforward and lag for
            the error [s]; ``form_adapted``: the extended or nonlinear form's parameters are adapted.
        """
        b = self.bank
        return {"bank": (b.P, b.T, b.X, b.wk, b.u, b.y), "W": self._W, "gain_v": self._gain_v, "theta": self._theta,
                "out": self._out, "rr": self._rr, "nonlinear": self._nl_args or None, "mode": self._mode,
                "lead_s": self.floor_lead_s, "offsets_s": self._offsets, "form_adapted": self._form_adaptation}

    def block_done(self, n: int) -> None:
        """Take back ``n`` good samples a compiled loop ran on :meth:`block_view`'s buffers.

        Parameters
        ----------
        n : int
            Samples (none of them bad); the extended form counts its own
            (:meth:`controllers.feedforward.ExtendedFeedforward.block_done`).
        """
        if n <= 0:
            return
        self.last_bad = False
        self.command.stage_current = self._out[_O_I]

    @property
    def base_filtered_error(self) -> Array | None:
        """The base adaptation's filtered error of the last sample [V] (None without base adaptation)."""
        return None if self.base_adaptation is None else self.base_adaptation.last_error

    @property
    def stage_theta(self) -> Array | None:
        """Stage feedforward parameters in use (None without stage feedforward)."""
        return None if self.stage_ff is None else self.stage_ff.theta

    def step(self, meas: Measurement, r: Array) -> Command:
        """One controller sample.

        Parameters
        ----------
        meas : Measurement
            This sample's time [s], floor and base accelerations [m/s^2, rad/s^2] and stage
            encoder position [m].
        r : ndarray, shape (4,)
            Stage reference and its derivatives [m, m/s, m/s^2, m/s^3] (unused with a
            ``reference`` generator).

        Returns
        -------
        Command
            An internal object, updated in place every sample.
        """
        rr = self._rr
        if self.reference is not None:
            rr[0] = self.reference.at(meas.time + self._offsets[0])
            rr[1] = self.reference.at(meas.time + self._offsets[1])
        else:
            rr[0] = r
            rr[1] = r
        bank, out = self.bank, self._out
        if self.base_ff_form == "extended":  # at the estimate of the previous sample
            if self._form_adaptation:  # adapted parameters enter at the re-linearisations
                self.base_ff.theta[:] = self.base_adaptation.theta
            self.base_ff.maybe_relinearize(self._est[1], self._est[0])
        if not self._core(bank.P, bank.T, bank.X, bank.wk, bank.u, bank.y, meas.floor_acc, meas.base_acc,
                          meas.stage_position, rr, self._W, self._gain_v, self._theta, self._mode,
                          self.floor_lead_s, out, *self._nl_args):
            self.bad_samples += 1
            self.last_bad = True
            if self.stage_adaptation is not None:  # keep its delay line aligned; no update
                self.stage_adaptation.step(bank.u[_U_ERR], out[_O_PID], rr[1], adapt=False)
            if self.base_adaptation is not None:  # the last finite base acceleration
                self._adapt_base(bank.u[_U_BASE], rr, adapt=False)
            return self.command
        self.last_bad = False
        cmd = self.command
        if self.stage_adaptation is not None:
            theta = self.stage_adaptation.step(bank.u[_U_ERR], out[_O_PID], rr[1], adapt=meas.time >= self.adapt_from_s)
            self.stage_ff.theta[:] = theta
            out[_O_I] += theta[0] * rr[0, 2] + theta[1] * rr[0, 1] + theta[2] * rr[0, 0]
        cmd.stage_current = out[_O_I]
        if self.base_adaptation is not None:
            self._adapt_base(meas.base_acc, rr, adapt=meas.time >= self.adapt_from_s, floor_acc=meas.floor_acc)
        return cmd

    def _adapt_base(self, base_acc: Array, rr: Array, adapt: bool, floor_acc: Array | None = None) -> None:
        if not self._form_adaptation:
            self.base_adaptation.step(base_acc, self._volts, self._psi, adapt=adapt)
            return
        d, dd, est = self._d, self._dd, self._est  # d and dd as the feedforward used them
        psi = self._psi  # the predicted floor state: [a_f, v_f, q_f] in psi
        if floor_acc is not None:
            d[12:18] = floor_acc
            dd[6:12] = floor_acc
        d[0:6], d[6:12], d[18:21] = psi[_PSI_Q], psi[_PSI_V], rr[0, :3]
        dd[0:6], dd[18:21] = psi[_PSI_V], rr[0, 1:4]
        if self.base_ff_form == "nonlinear":
            if floor_acc is not None:  # the feedforward itself, on the current (adapted) parameters
                self._volts += self.base_ff.voltage(d, dd, est[1], est[0], base_acc)
            self.base_adaptation.step(base_acc, self._volts, d, dd, adapt=adapt, q_b=est[1], v_b=est[0])
            self._nl_count += 1
            if self._nl_count % 90 == 0:  # the adapted parameters enter every 90 samples
                self.base_adaptation.push()
            return
        self.base_adaptation.step(base_acc, self._volts, d, dd, adapt=adapt)

    def attach_form_adaptation(self, adaptation) -> None:
        """Adapt the extended or nonlinear base feedforward with a :class:`controllers.base_adaptation.FormAdaptation`.

        With the nonlinear form the feedforward then runs in Python on its (adapted) parameters,
        not in the compiled core.

        Parameters
        ----------
        adaptation : FormAdaptation
            Built on this controller's feedforward (``self.base_ff``); it replaces any base
            adaptation and updates from ``adapt_from_s`` on.  The extended form takes its theta at
            each re-linearisation, the nonlinear form every 90 samples (:meth:`FormAdaptation.push`).

        Raises
        ------
        ConfigError
            If the base feedforward is not the extended or the nonlinear form.
        """
        if self.base_ff_form not in ("extended", "nonlinear"):
            raise ConfigError(f"form adaptation adapts the extended or nonlinear base feedforward, "
                             f"not '{self.base_ff_form}'")
        self.base_adaptation = adaptation
        self._form_adaptation = True
        if self.base_ff_form == "nonlinear":
            self._mode &= ~8
            self._core, self._nl_args = controller_core_step, ()
            self._nl_count = 0
