"""The compiled closed loop: sensors, controller and plant of a block of samples in one call, log rows streamed.

:func:`closed_loop_block` runs, sample after sample, exactly what the read/step/write loop of
:func:`avis_mb.io.loop.run_loop` runs through :class:`~avis_mb.io.sim_io.SimulatedIO` and
:class:`~controllers.avis_controller.AvisController`: the same compiled kernels (sensing and
RK4 of :mod:`avis_mb.sim.kernel`, the controller core and the adaptation laws of
:mod:`controllers._kernels`, the reference of :func:`controllers.reference.jerk_square_wave_at`,
the log row of :func:`avis_mb.io.loop.fill_row`) on the same state buffers, so that both give
the same log bit for bit.  What is not arithmetic stays in Python, where the interface loop does
it, and the block hands the sample over:

- before a sample (a clean stop): the next block of sensor noise, an adaptation's checkpoint or
  switch-on, a full log buffer (the extended feedforward re-linearises inside the block, with its
  compiled stage Jacobian and gains);
- inside a sample (a dirty stop): a measurement that is not finite, an adaptation guard that
  must judge an update (an implausible innovation, a parameter at its bound), a base voltage held
  beyond the amplifiers' limit.  The block's state is then put back as it was at its start, the
  samples before the stop are run again (the same bits), and the stopping sample goes through the
  interface.

:class:`BlockRunner` does that bookkeeping for :func:`avis_mb.io.loop.run_loop` (its ``blocks``);
:func:`block_runner` builds one, or says why a run needs the interface loop (the experiment
plant, form adaptation, a per-sample hook, ...).  ``scripts/bench_sim.py`` measures both paths.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from avis_mb.io.loop import fill_row
from avis_mb.io.sim_io import SimulatedIO
from avis_mb.model.jit import kernel
from avis_mb.model.layout import BASE_ERROR_BANK, CONTROLLER_BANK, CONTROLLER_IN, CONTROLLER_OUT
from avis_mb.sim.experiment_kernel import actuate_sample as experiment_actuate_sample
from avis_mb.sim.experiment_kernel import sense_sample as experiment_sense_sample
from avis_mb.sim.kernel import actuate_sample, sense_sample
from controllers.compiled import (base_error_step, controller_core_nl_step, controller_core_step,
                                  extended_gains_into, fekf_block_update, filter_bank_step, stage_jacobian,
                                  subtract_prediction, transform_into)
from controllers.adaptation import FeKFBlock
from controllers.avis_controller import AvisController
from controllers.leg_frames import LegFrames
from controllers.reference import JerkSquareWave, jerk_square_wave_at

__all__ = ["closed_loop_block", "BlockRunner", "block_runner", "config_support", "CLEAN", "DIRTY"]

Array = NDArray[np.float64]

CLEAN, DIRTY = 1, 2
"""Stop codes of :func:`closed_loop_block`: before a sample the interface must run (or a full log
buffer), and inside one (the block's state is no longer that of a sample boundary)."""

# integer state I: counters the block advances and Python takes back, and flags
(I_DONE, I_STATUS, I_FLAGS, I_MODE, I_REF_K, I_CLIPPED, I_LOG_FILL, I_LOG_SKIP, I_LOG_EVERY, I_LOG_CHUNK,
 I_SEG_FIRST, I_S_K, I_S_EVERY, I_S_UPDATES, I_S_SKIPPED, I_B_K, I_B_EVERY, I_B_UPDATES, I_B_SKIPPED, I_B_OVER,
 I_B_NOVER, I_B_CODE, I_E_EVERY, I_E_COUNT, I_E_RELIN, I_SIZE) = range(26)
# flags
F_STAGE_MOD, F_STAGE_FROZEN, F_BASE_ON, F_BASE_FROZEN, F_LOG, F_THETA = (1 << i for i in range(6))
# float state F
(X_FS, X_LEAD, X_OFF_FF, X_OFF_ERR, X_RES, X_ADAPT_FROM, X_REF_FS, X_T, X_DT, X_S_FORGET, X_S_STEP, X_S_RATIO,
 X_B_FORGET, X_B_STEP, X_B_RATIO, X_B_VLIM, X_B_ALPHA, X_E_R, X_E_L, X_E_KF, X_SIZE) = range(21)

_U_ERR = CONTROLLER_IN.offset("error")
_Y_BV, _Y_BQ = CONTROLLER_BANK.offset("base_v"), CONTROLLER_BANK.offset("base_q")
_O_V, _O_I, _O_PID, _O_PSI = (CONTROLLER_OUT.offset(n) for n in ("volts", "stage_current", "pid_current", "psi"))
_E_PSI = CONTROLLER_OUT["psi"].stop
_BY_REG = BASE_ERROR_BANK.size  # the filtered regressor follows the base error bank's outputs


@kernel
def closed_loop_block(n, k0, plant, exp, ctrl, nl, legs, ext, stage, base, buf, I, X):  # pragma: no cover - compiled
    """Up to ``n`` closed-loop samples from sample ``k0``: sense, control, log, actuate, as the interface loop.

    The optional parts are None when the run has none: numba then prunes their branches and
    compiles neither them nor the kernels they call (the experiment plant's, the nonlinear or
    extended feedforward's, the adaptations'), so that each configuration compiles what it runs.

    Parameters
    ----------
    n, k0 : int
        Samples to run at most, and the first.
    plant : tuple
        (S, P, the floor state (3, 6), ADC ring, DAC ring, noise (``NOISE_BLOCK``, 12), floor rows (N, 3, 6),
        delayed ADC row (13), truth (19)) of :class:`~avis_mb.io.sim_io.SimulatedIO` and its plant.
    exp : tuple or None
        The experiment plant's packed accelerometer bank and its states
        (:class:`~avis_mb.sim.experiment.ExperimentPlant`); None: the ideal plant.
    ctrl : tuple
        The controller core's filter bank (P, T, X, wk, u, y), W, skyhook gains, stage theta, out, rr
        (2, 4), the loop's reference row (4) and the two references' parameters
        (:attr:`~controllers.reference.JerkSquareWave.kernel_params`).
    nl : tuple or None
        The nonlinear feedforward's arguments (P, gains, complex and real work).
    legs : tuple or None
        :class:`~controllers.leg_frames.LegFrames`' transformations and buffers.
    ext : tuple or None
        The extended form's re-linearisation: its parameter buffer, linearisation point q_b, v_b, stage
        Jacobian, complex work, theta, J and W_psi (the W of ``ctrl``)
        (:meth:`~controllers.feedforward.ExtendedFeedforward.block_view`).
    stage : tuple or None
        The stage adaptation's feedback ring, theta ring, filter bank (6), the law's state buffer and
        W view, its filtered error (1) and P_d.
    base : tuple or None
        The base adaptation's error filter bank (6), ring, [K D M], local-mode axes, voltage map, mean
        square, filtered error (6), gains W, column scales, scaled regressor (22), the law's state
        buffer, W view and P_d.
    buf : ndarray, shape (chunk, ROW_WIDTH)
        The log's row buffer (:meth:`avis_mb.io.runlog.RunLog.block_state`).
    I, X : ndarray
        Integer and float state (counters, flags, constants; layouts ``I_*``, ``X_*`` above).

    Returns
    -------
    int
        Samples run to the end (also in ``I[I_DONE]``); ``I[I_STATUS]``: 0 (all ``n``), :data:`CLEAN`
        or :data:`DIRTY`.
    """
    S, Pp, fstate, adc, dac, noise, floor, read, truth = plant
    bP, bT, bX, bwk, bu, by, W, gain_v, theta, out, rr, r, ref_ff, ref_loop = ctrl
    flags, mode = I[I_FLAGS], I[I_MODE]
    fs, lead, res, adapt_from = X[X_FS], X[X_LEAD], X[X_RES], X[X_ADAPT_FROM]
    no_rows = floor[:0]
    no_vec = read[:0]
    volts, psi = out[_O_V:_O_V + 6], out[_O_PSI:_E_PSI]
    floor_read, base_read = read[0:6], read[6:12]  # what the interface hands out (and logs)
    if legs is None:  # what the controller sees, and the voltages applied
        floor_acc, base_acc, applied = floor_read, base_read, volts
    else:
        floor_acc, base_acc, applied = legs[3], legs[4], legs[5]
    efilt = no_vec if base is None else base[11]
    s_every, b_every = I[I_S_EVERY], I[I_B_EVERY]
    I[I_STATUS] = 0
    I[I_DONE] = 0
    done = 0
    for i in range(n):
        k = k0 + i
        t = k / fs
        adapt = t >= adapt_from
        # clean stops: this sample takes a step the interface loop makes in Python
        if stage is not None and not flags & F_STAGE_FROZEN and s_every and (I[I_S_UPDATES] + 1) % s_every == 0:
            I[I_STATUS] = 1
            break
        if base is not None:
            if not flags & F_BASE_ON and adapt:
                I[I_STATUS] = 1
                break
            if not flags & F_BASE_FROZEN and b_every and (I[I_B_UPDATES] + 1) % b_every == 0:
                I[I_STATUS] = 1
                break
        # SimulatedIO.read
        if floor.shape[0] > 0:
            row = k - I[I_SEG_FIRST]
            for a in range(3):
                for j in range(6):
                    fstate[a, j] = floor[row, a, j]
        if exp is None:
            sense_sample(S, Pp, no_rows, k, adc, noise[k % noise.shape[0]], res, truth, read)
        else:
            experiment_sense_sample(S, Pp, exp[0], exp[1], no_rows, k, adc, noise[k % noise.shape[0]], res, truth,
                                    read)
        encoder = read[12]
        if legs is not None:  # LegFrames.step: readings along the legs to the axes
            transform_into(legs[0], floor_read, floor_acc)
            transform_into(legs[1], base_read, base_acc)
        # the loop's reference.step()
        ref_t = I[I_REF_K] / X[X_REF_FS]
        r[0], r[1], r[2], r[3] = jerk_square_wave_at(ref_t, ref_loop[0], ref_loop[1], ref_loop[2], ref_loop[3],
                                                     ref_loop[4])
        I[I_REF_K] += 1
        # AvisController.step
        tf = t + X[X_OFF_FF]
        rr[0, 0], rr[0, 1], rr[0, 2], rr[0, 3] = jerk_square_wave_at(tf, ref_ff[0], ref_ff[1], ref_ff[2], ref_ff[3],
                                                                     ref_ff[4])
        te = t + X[X_OFF_ERR]
        rr[1, 0], rr[1, 1], rr[1, 2], rr[1, 3] = jerk_square_wave_at(te, ref_ff[0], ref_ff[1], ref_ff[2], ref_ff[3],
                                                                     ref_ff[4])
        if ext is not None:  # ExtendedFeedforward.maybe_relinearize at the base estimate of the previous sample
            if I[I_E_COUNT] % I[I_E_EVERY] == 0:
                at_q, at_v = ext[1], ext[2]
                for j in range(6):
                    at_q[j], at_v[j] = by[_Y_BQ + j], by[_Y_BV + j]
                stage_jacobian(ext[0], at_q, at_v, ext[3], ext[4])
                extended_gains_into(ext[3], ext[5], X[X_E_R], X[X_E_L], X[X_E_KF], ext[6], ext[7])
                I[I_E_RELIN] += 1
            I[I_E_COUNT] += 1
        if nl is None:
            ok = controller_core_step(bP, bT, bX, bwk, bu, by, floor_acc, base_acc, encoder, rr, W, gain_v, theta,
                                      mode, lead, out)
        else:
            ok = controller_core_nl_step(bP, bT, bX, bwk, bu, by, floor_acc, base_acc, encoder, rr, W, gain_v, theta,
                                         mode, lead, out, nl[0], nl[1], nl[2], nl[3])
        if not ok:
            I[I_STATUS] = 2
            break
        if stage is not None:  # StageAdaptation.step
            fb, th_used, sP, sT, sX, swk, su, sy, sS, sW, sef, spd = stage
            nfb = fb.shape[0]
            i_now = I[I_S_K] % nfb
            fb[i_now] = out[_O_PID]
            I[I_S_K] += 1
            i_then = I[I_S_K] % nfb
            su[0], su[1] = bu[_U_ERR], fb[i_then]
            su[2], su[3], su[4] = rr[1, 2], rr[1, 1], rr[1, 0]
            w = sW[0]
            if flags & F_STAGE_MOD:
                su[1] += th_used[i_then, 0] * su[2] + th_used[i_then, 1] * su[3] + th_used[i_then, 2] * su[4]
            filter_bank_step(sP, sT, sX, swk, su, sy)
            ef = sy[0] + sy[1]
            if flags & F_STAGE_MOD:
                ef -= sy[2] * w[0] + sy[3] * w[1] + sy[4] * w[2]
            if adapt and math.isfinite(ef):
                sef[0] = ef
                if not flags & F_STAGE_FROZEN:
                    worst, clipped = fekf_block_update(sS, sy[2:5], sef, X[X_S_FORGET], spd, X[X_S_STEP])
                    if worst != worst:
                        I[I_S_SKIPPED] += 1
                    else:
                        I[I_S_UPDATES] += 1
                        if worst > X[X_S_RATIO] or clipped != 0:  # the guard judges it, in Python
                            I[I_STATUS] = 2
                            break
            th_used[i_now, 0], th_used[i_now, 1], th_used[i_now, 2] = w[0], w[1], w[2]
            theta[0], theta[1], theta[2] = w[0], w[1], w[2]
            out[_O_I] += w[0] * rr[0, 2] + w[1] * rr[0, 1] + w[2] * rr[0, 0]
        current = out[_O_I]
        if base is not None:  # BaseAdaptation.step
            fP, fT, fX, fwk, fu, fy, ring, kdm, mode_axes, vmap, ms, fef, Wg, scale, phis, bS, bW, bpd = base
            phi_b = fy[_BY_REG:_BY_REG + 22]
            code = base_error_step(fP, fT, fX, fwk, fu, fy, ring, I[I_B_K], base_acc, volts, psi, kdm, mode_axes,
                                   X[X_B_VLIM], vmap, ms, X[X_B_ALPHA], fef)
            I[I_B_CODE] = code
            I[I_B_K] += 1
            subtract_prediction(Wg, phi_b, fef)
            if flags & F_BASE_ON and adapt and code > 0 and not flags & F_BASE_FROZEN:
                for j in range(22):
                    phis[j] = phi_b[j] * scale[j]
                worst, clipped = fekf_block_update(bS, phis, fef, X[X_B_FORGET], bpd, X[X_B_STEP])
                if worst != worst:
                    I[I_B_SKIPPED] += 1
                else:
                    I[I_B_UPDATES] += 1
                    if worst > X[X_B_RATIO] or clipped != 0:
                        I[I_STATUS] = 2
                        break
                if code == 2:
                    I[I_B_OVER] += 1
                    if I[I_B_OVER] >= I[I_B_NOVER]:  # the law trips, in Python
                        I[I_STATUS] = 2
                        break
                else:
                    I[I_B_OVER] = 0
                for a in range(6):
                    for j in range(22):
                        Wg[a, j] = bW[a, j] * scale[j]
        if legs is not None:  # LegFrames.step: axis voltages to the legs
            transform_into(legs[2], volts, applied)
        # the log row, then SimulatedIO.write
        if flags & F_LOG:
            fill = I[I_LOG_FILL]
            fill_row(buf[fill], t, base_read, floor_read, encoder, r, applied, current, False,
                     theta if flags & F_THETA else no_vec, efilt, truth)
        if exp is None:
            if actuate_sample(S, Pp, dac, k, applied, current):
                I[I_CLIPPED] += 1
        elif experiment_actuate_sample(S, Pp, dac, k, applied, current):
            I[I_CLIPPED] += 1
        X[X_T] += X[X_DT]
        done += 1
        I[I_DONE] = done
        if flags & F_LOG:  # RunLog.commit
            if I[I_LOG_SKIP]:
                I[I_LOG_SKIP] -= 1
                if not I[I_LOG_SKIP]:
                    for c in range(buf.shape[1]):
                        buf[I[I_LOG_FILL], c] = np.nan
            else:
                I[I_LOG_SKIP] = I[I_LOG_EVERY] - 1
                I[I_LOG_FILL] += 1
                if I[I_LOG_FILL] == I[I_LOG_CHUNK]:
                    I[I_STATUS] = 1
                    break
    return done


def config_support(config, on_sample=None) -> str | None:
    """Why the compiled loop cannot run ``simulate(config)``, from the configuration alone (None: it can).

    The same reasons :func:`block_runner` finds on the built objects, known before anything is built
    (so that ``loop="block"`` is refused before a run folder exists).

    Parameters
    ----------
    config : SimulationConfig
        The run.
    on_sample : callable, optional
        The run's per-sample hook.

    Returns
    -------
    str or None
    """
    if on_sample is not None:
        return "a per-sample hook is set"
    if config.base_force_rms or config.resistance_drift:
        return "a base force or a resistance drift is applied per sample"
    if config.scenario == "adaptive":
        if config.adapt_base and config.adapt_form != "linear":
            return "the base feedforward's form is adapted"
        if config.adapt_law == "felms":
            return "the stage adaptation's law is FeLMS"
    return None


def _exact_law(law) -> bool:
    """A :class:`~controllers.adaptation.FeKFBlock` whose update is the block law's own (FeKF, FeRLS)."""
    return isinstance(law, FeKFBlock) and type(law).update is FeKFBlock.update


def block_runner(io, controller, reference, log=None, on_sample=None, before_sample=None) -> "BlockRunner | str":
    """A :class:`BlockRunner` for this run, or the reason it needs the read/step/write loop.

    Parameters
    ----------
    io, controller, reference, log, on_sample, before_sample
        As for :func:`avis_mb.io.loop.run_loop`.

    Returns
    -------
    BlockRunner or str
    """
    if on_sample is not None or before_sample is not None:
        return "a per-sample hook is set"
    if not isinstance(io, SimulatedIO):
        return f"the plant is behind a {type(io).__name__}"
    why = io.block_support()
    if why:
        return why
    inner = controller.inner if type(controller) is LegFrames else controller
    if type(inner) is not AvisController:
        return f"the controller is a {type(inner).__name__}"
    if type(reference) is not JerkSquareWave or type(inner.reference) is not JerkSquareWave:
        return "the reference is not a JerkSquareWave"
    if inner.block_view()["form_adapted"]:
        return "the base feedforward's form is adapted"
    if inner.base_ff_form == "extended" and inner.base_ff.block_view() is None:
        return "the extended form re-linearises through Pinocchio (its backend or stage parameters)"
    for name in ("stage", "base"):
        adaptation = getattr(inner, f"{name}_adaptation")
        if adaptation is not None and not _exact_law(adaptation.law):
            return f"the {name} adaptation's law is {type(adaptation.law).__name__}"
    return BlockRunner(io, controller, reference, log)


class BlockRunner:
    """Runs blocks of samples with :func:`closed_loop_block` for :func:`avis_mb.io.loop.run_loop`.

    Parameters
    ----------
    io : SimulatedIO
        The simulated plant (:meth:`~avis_mb.io.sim_io.SimulatedIO.block_support` None).
    controller : AvisController or LegFrames
        Its controller, with any stage and linear base adaptation (in the legs' frames on the
        experiment plant).
    reference : JerkSquareWave
        The loop's reference (``reference.step()`` of the interface loop).
    log : RunLog, optional
        The run's log.

    Notes
    -----
    A block's state is copied at its start; a dirty stop restores the copy, runs the samples
    before the stop again and leaves the stopping sample to the interface loop.  The blocks
    counted: :attr:`blocks`, :attr:`reruns`; samples through the interface: :attr:`handed_over`.
    """

    def __init__(self, io: SimulatedIO, controller: AvisController | LegFrames, reference: JerkSquareWave,
                 log=None) -> None:
        self.frames = controller if isinstance(controller, LegFrames) else None
        c = controller.inner if self.frames is not None else controller
        self.io, self.controller, self.reference, self.log = io, c, reference, log
        self.blocks = self.reruns = self.handed_over = 0
        sa, ba = c.stage_adaptation, c.base_adaptation
        self._stage_law = sa.law if sa is not None else None
        self._base_law = ba.law if ba is not None else None
        experiment, S, P, ebank, eX, fstate, adc, dac, read, truth, resolution = io.block_view()
        self._plant_arrays = (S, P, fstate, adc, dac, read, truth)
        self._exp = (ebank, eX) if experiment else None
        view = c.block_view()
        self._nl = view["nonlinear"]
        bank, theta = view["bank"], view["theta"]
        self._legs = self.frames.block_view() if self.frames is not None else None
        self._ctrl = (*bank, view["W"], view["gain_v"], theta, view["out"], view["rr"], reference.last,
                      c.reference.kernel_params, reference.kernel_params)
        self._mode = view["mode"]
        X = self._X = np.zeros(X_SIZE)
        self._I = np.zeros(I_SIZE, dtype=np.int64)
        X[X_FS], X[X_LEAD], X[X_REF_FS] = io.fs_hz, view["lead_s"], reference.fs_hz
        X[X_OFF_FF], X[X_OFF_ERR] = view["offsets_s"]
        X[X_RES], X[X_ADAPT_FROM], X[X_DT] = resolution, c.adapt_from_s, 1.0 / io.plant.fs_hz
        # what the snapshot of a block copies: every array the block writes
        arrays = [S, eX, adc, dac, read, truth, *bank[2:], theta, view["out"], view["rr"]]
        if self._legs is not None:
            arrays += list(self._legs[3:])
        if self._nl is not None:
            arrays += list(self._nl[2:])
        self._stage = self._base = self._ext = None
        self._s_every = self._b_every = 0
        if sa is not None:
            fb, th_used, *sbank, sef = sa.block_view()
            lS, lW, lpd, X[X_S_FORGET], X[X_S_STEP], X[X_S_RATIO], self._s_every = sa.law.block_view()
            self._stage = (fb, th_used, *sbank, lS, lW, sef, lpd)
            arrays += [fb, th_used, *sbank[2:], lS, sef]
        if ba is not None:
            fview, Wg, scale, phis, _, _, _ = ba.block_view()
            lS, lW, lpd, X[X_B_FORGET], X[X_B_STEP], X[X_B_RATIO], self._b_every = ba.law.block_view()
            X[X_B_VLIM] = ba.filter.v_limit
            self._base = (*fview, Wg, scale, phis, lS, lW, lpd)
            arrays += [*fview[2:7], fview[10], fview[11], Wg, phis, lS]
        ev = c.base_ff.block_view() if c.base_ff_form == "extended" else None
        self._e_every = 1
        if ev is not None:
            eP, at_q, at_v, jr, ecw, eth, X[X_E_R], X[X_E_L], X[X_E_KF], eJ, eW, self._e_every, _ = ev
            self._ext = (eP, at_q, at_v, jr, ecw, eth, eJ, eW)
            arrays += [at_q, at_v, jr, ecw, eJ, eW]
        self._buf = log.block_state()[0] if log is not None else np.zeros((1, 1))
        self._arrays = [a for a in arrays if a.size]
        self._saved = [np.empty_like(a) for a in self._arrays]

    def _python_gate(self) -> bool:
        """True when the next sample needs the interface loop whatever the block does (the guard's state)."""
        for law in (self._stage_law, self._base_law):
            if law is not None and not law.guard_quiet:  # the guard runs at every update then
                return True
        return False

    def _load(self) -> None:
        """The Python state into the block's integer and float state."""
        c, I, X = self.controller, self._I, self._X
        sa, ba = c.stage_adaptation, c.base_adaptation
        flags = 0
        I[I_MODE] = self._mode
        I[I_REF_K] = self.reference.sample
        I[I_CLIPPED] = 0
        if self.log is not None:
            _, fill, skip = self.log.block_state()
            flags |= F_LOG
            I[I_LOG_FILL], I[I_LOG_SKIP], I[I_LOG_EVERY], I[I_LOG_CHUNK] = fill, skip, self.log.every, self.log.chunk
        if c.stage_theta is not None:
            flags |= F_THETA
        if sa is not None:
            flags |= (F_STAGE_MOD if sa.modified else 0) | (F_STAGE_FROZEN if sa.law.frozen else 0)
            I[I_S_K], I[I_S_EVERY], I[I_S_UPDATES], I[I_S_SKIPPED] = sa.samples, self._s_every, sa.law.updates, \
                sa.law.skipped
        if ba is not None:
            _, _, _, _, on, over, n_over = ba.block_view()
            flags |= (F_BASE_ON if on else 0) | (F_BASE_FROZEN if ba.law.frozen else 0)
            I[I_B_K], I[I_B_EVERY], I[I_B_UPDATES], I[I_B_SKIPPED] = (ba.filter.samples, self._b_every,
                                                                      ba.law.updates, ba.law.skipped)
            I[I_B_OVER], I[I_B_NOVER] = over, n_over
            X[X_B_ALPHA] = ba.filter.mean_square_alpha
        if self._ext is not None:
            I[I_E_EVERY], I[I_E_COUNT], I[I_E_RELIN] = self._e_every, c.base_ff.block_view()[-1], 0
        I[I_FLAGS] = flags
        X[X_T] = self.io.plant.t

    def _store(self, done: int) -> None:
        """The block's counters back into the Python objects after ``done`` samples."""
        c, io, I, X = self.controller, self.io, self._I, self._X
        if done == 0:
            return
        io.block_done(done)
        io.plant.t = float(X[X_T])
        io.plant.clipped_samples += int(I[I_CLIPPED])
        self.reference.advance(done)
        (self.frames or c).block_done(done)
        if self._ext is not None:
            c.base_ff.block_done(done, int(I[I_E_RELIN]))
        sa, ba = c.stage_adaptation, c.base_adaptation
        if sa is not None:
            sa.block_done(done)
            sa.law.updates, sa.law.skipped = int(I[I_S_UPDATES]), int(I[I_S_SKIPPED])
        if ba is not None:
            ba.block_done(done, int(I[I_B_CODE]), int(I[I_B_OVER]))
            ba.law.updates, ba.law.skipped = int(I[I_B_UPDATES]), int(I[I_B_SKIPPED])
        if self.log is not None:
            self.log.commit_block(int(I[I_LOG_FILL]), int(I[I_LOG_SKIP]))

    def run(self, k: int, n: int) -> int:
        """Run up to ``n`` samples from sample ``k`` (the interface's next) in compiled blocks.

        Parameters
        ----------
        k : int
            The next sample.
        n : int
            Samples left in the run.

        Returns
        -------
        int
            Samples run (0: sample ``k`` goes through the interface loop).
        """
        limit, noise, floor, first = self.io.block_inputs(k)
        limit = min(limit, n)
        if limit == 0 or self._python_gate():
            self.handed_over += 1
            return 0
        self._load()
        self._I[I_SEG_FIRST] = first
        plant = (*self._plant_arrays[:5], noise, floor, *self._plant_arrays[5:])
        for a, s in zip(self._arrays, self._saved):
            s[...] = a
        saved_I, saved_X = self._I.copy(), self._X.copy()
        done = closed_loop_block(limit, k, plant, self._exp, self._ctrl, self._nl, self._legs, self._ext, self._stage,
                                 self._base, self._buf, self._I, self._X)
        self.blocks += 1
        if self._I[I_STATUS] == DIRTY:
            for a, s in zip(self._arrays, self._saved):
                a[...] = s
            self._I[...], self._X[...] = saved_I, saved_X
            if done:
                self.reruns += 1
                again = closed_loop_block(done, k, plant, self._exp, self._ctrl, self._nl, self._legs, self._ext,
                                          self._stage, self._base, self._buf, self._I, self._X)
                if again != done or self._I[I_STATUS] != 0:
                    raise RuntimeError(f"compiled loop: the rerun of samples {k}-{k + done - 1} did not repeat "
                                       f"the first run ({again} samples, status {int(self._I[I_STATUS])})")
        self._store(done)
        if done == 0:
            self.handed_over += 1
        return done
