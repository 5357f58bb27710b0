"""The loop runner: controller and plant meet only through the read/step/write interface."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np
from numpy.typing import NDArray

from avis_mb.io.interface import Command, Measurement, PlantIO
from avis_mb.io.runlog import RunLog
from avis_mb.model.jit import kernel
from avis_mb.model.layout import LOG_ROW, TRUTH

# first columns of the channels in a log row (compile-time constants of fill_row), and where the stage
# displacement sits in the truth vector
_T, _AI, _AF, _XM, _R = (LOG_ROW.offset(c) for c in ("t", "a_i_meas", "a_f_meas", "x_m_meas", "r"))
_UB, _US, _BAD, _TH = (LOG_ROW.offset(c) for c in ("u_base", "u_stage", "bad_sample", "stage_theta"))
_EF = LOG_ROW.offset("e_filt_base")
_TRUE, _ERR = LOG_ROW.offset("a_i_true"), LOG_ROW.offset("stage_error")
_TRUTH_XM = TRUTH.offset("dx_m")

__all__ = ["Controller", "Reference", "Blocks", "LoopResult", "run_loop", "Progress"]

Array = NDArray[np.float64]


class Controller(Protocol):
    """What the loop needs of a controller."""

    bad_samples: int
    last_bad: bool

    def step(self, meas: Measurement, r: Array) -> Command:
        """One controller sample.

        Parameters
        ----------
        meas : Measurement
            The measurement of the sample.
        r : ndarray, shape (4,)
            Stage reference and derivatives.

        Returns
        -------
        Command
            The command to write.
        """
        ...


class Reference(Protocol):
    """A reference generator with a per-sample ``step`` returning [r, r', r'', r''']."""

    def step(self) -> Array:
        """The reference of the next sample.

        Returns
        -------
        ndarray, shape (4,)
            The reference and its first three derivatives.
        """
        ...


@dataclass
class LoopResult:
    """What a run did.

    Attributes
    ----------
    samples : int
        Samples run.
    interrupted : bool
        Ended by Ctrl-C before ``n_samples``.
    wall_s : float
        Wall time of the loop [s].
    bad_samples : int
        Samples whose measurement was NaN/Inf (command held).
    real_time_factor : float
        Simulated seconds per wall second at the back-end's sample rate (0 if it has none).
    """

    samples: int
    interrupted: bool
    wall_s: float
    bad_samples: int
    real_time_factor: float = 0.0


class Progress:
    """A progress bar on standard error (tqdm), silent when standard error is not a terminal.

    Parameters
    ----------
    total : int
        Samples of the run.
    label : str
        Text before the bar.
    stream : file-like, optional
        Where to write (default: standard error); a stream that is not a terminal gets no bar.
    """

    def __init__(self, total: int, label: str = "", stream: Any = None) -> None:
        from tqdm import tqdm

        stream = sys.stderr if stream is None else stream
        self.total = total
        self._bar = tqdm(total=total, desc=label.strip(), unit=" samples", unit_scale=True, file=stream,
                         disable=not getattr(stream, "isatty", lambda: False)(), mininterval=0.5, leave=True)
        self._done = 0

    def __call__(self, k: int) -> None:
        if k - self._done >= 4096 or k >= self.total:  # tqdm's own call costs about 1 us; every sample is too often
            self._bar.update(k - self._done)
            self._done = k
            if k >= self.total:
                self._bar.close()


@kernel
def fill_row(row, t, a_i, a_f, x_m, r, u_base, u_stage, bad, theta, e_filt, truth):  # pragma: no cover - compiled
    """One log row in the layout :data:`avis_mb.model.layout.LOG_ROW` (:data:`avis_mb.io.runlog.COLUMNS`).

    Parameters
    ----------
    row : ndarray, shape (ROW_WIDTH,)
        Out: the row (:meth:`avis_mb.io.runlog.RunLog.row`); channels not given stay as they are (NaN).
    t : float
        Time of the sample [s].
    a_i, a_f : ndarray, shape (6,)
        Base and floor accelerometers as the controller saw them.
    x_m : float
        Stage encoder [m].
    r : ndarray, shape (4,)
        Stage reference and derivatives.
    u_base : ndarray, shape (6,)
        Base VCM voltages [V].
    u_stage : float
        Stage current [A].
    bad : bool
        The sample's measurement was not finite.
    theta, e_filt : ndarray, shape (3,) and (6,), or empty
        Stage feedforward parameters, the base adaptation's filtered error; empty: left NaN.
    truth : ndarray, shape (19,), or empty
        The true signals (layout :data:`avis_mb.model.layout.TRUTH`); empty: left NaN.
    """
    row[_T] = t
    for i in range(6):
        row[_AI + i] = a_i[i]
        row[_AF + i] = a_f[i]
        row[_UB + i] = u_base[i]
    row[_XM] = x_m
    for i in range(4):
        row[_R + i] = r[i]
    row[_US] = u_stage
    row[_BAD] = 1.0 if bad else 0.0
    for i in range(theta.shape[0]):
        row[_TH + i] = theta[i]
    for i in range(e_filt.shape[0]):
        row[_EF + i] = e_filt[i]
    if truth.shape[0] > 0:  # SimulatedIO.truth (layout TRUTH: a_i, a_f, q_i, dx_m, as the true columns)
        for i in range(truth.shape[0]):
            row[_TRUE + i] = truth[i]
        row[_ERR] = r[0] - truth[_TRUTH_XM]


class Blocks(Protocol):
    """A compiled path for runs of samples (:class:`avis_mb.app.block_loop.BlockRunner`)."""

    def run(self, k: int, n: int) -> int:
        """Run up to ``n`` samples from sample ``k`` at once.

        Parameters
        ----------
        k : int
            The next sample.
        n : int
            Samples left in the run.

        Returns
        -------
        int
            Samples run (0: sample ``k`` needs the read/step/write path).
        """
        ...


class _NoSignals:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc: object) -> None:
        return None


class _DeferredSignals:
    """SIGINT and SIGTERM held while a compiled block and its bookkeeping run, delivered between blocks.

    A signal arriving inside a block would otherwise raise KeyboardInterrupt between the block and
    the update of its counters.  :meth:`deliver` calls the handler that was installed before (which
    raises KeyboardInterrupt, or ends the process for the default SIGTERM action).  Outside the main
    thread (a Dask worker's task) nothing is installed: signals reach the main thread only.
    """

    def __init__(self) -> None:
        self.pending: list[int] = []
        self._old: dict[int, Any] = {}

    def __enter__(self) -> "_DeferredSignals":
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, lambda signum, frame: self.pending.append(signum))
        return self

    def deliver(self) -> None:
        """Act on a signal that came (as its earlier handler would have); nothing when none came."""
        if not self.pending:
            return
        import signal

        sig = self.pending.pop(0)
        old = self._old.get(sig)
        self.__exit__()
        if callable(old):
            old(sig, None)
        elif old != signal.SIG_IGN:
            signal.raise_signal(sig)

    def __exit__(self, *exc: object) -> None:
        import signal

        for sig, handler in self._old.items():
            signal.signal(sig, handler)
        self._old = {}


def run_loop(io: PlantIO, controller: Controller, reference: Reference, n_samples: int,
             log: RunLog | None = None, progress: Callable[[int], None] | None = None,
             on_sample: Callable[[int, Measurement], None] | None = None,
             before_sample: Callable[[int], None] | None = None, blocks: Blocks | None = None) -> LoopResult:
    """Step controller and plant sample by sample, logging every sample.

    Per sample: ``meas = io.read()``, ``r = reference.step()``,
    ``cmd = controller.step(meas, r)``, ``io.write(cmd)``.  A
    KeyboardInterrupt ends the run cleanly: the samples done are in the log,
    which is closed with ``complete = False``; any other exception also closes
    the log with ``complete = False`` (and its message in ``error``) and is
    raised again.

    Parameters
    ----------
    io : PlantIO
        Back-end (simulated plant, network target, replay).
    controller : Controller
    reference : Reference
    n_samples : int
    log : RunLog, optional
    progress : callable, optional
        Called with the sample count now and then.
    on_sample : callable, optional
        Hook called with (k, meas) after each read (tests use it to inject faults); if it has an
        attribute ``every``, only every ``every``-th sample (a display hook costs nothing in between).
    before_sample : callable, optional
        Called with k before each read (the paced runner waits there for the sample's time).
    blocks : Blocks, optional
        A compiled path that runs whole blocks of samples (sensors, controller, plant, log rows in
        one call) with the same arithmetic: the loop asks it first at each sample and steps through
        the interface only the samples it leaves (:class:`avis_mb.app.block_loop.BlockRunner`).
        Signals are then held during a block and acted on between blocks.

    Returns
    -------
    LoopResult
        Samples run, whether interrupted, wall time, bad samples, real-time factor.
    """
    truth = getattr(io, "truth", None)
    no_truth, no_theta = np.zeros(0), np.zeros(0)
    hook_every = int(getattr(on_sample, "every", 1)) if on_sample is not None else 1
    t0 = time.perf_counter()
    done = 0  # samples stepped through the plant and committed to the log
    interrupted = failed = False
    signals = _DeferredSignals() if blocks is not None else None
    try:
        with io, (signals or _NoSignals()):
            k = 0
            while k < n_samples:
                if signals is not None:
                    signals.deliver()
                    ran = blocks.run(k, n_samples - k)
                    if ran:
                        k += ran
                        done = k
                        if progress is not None:
                            progress(k)
                        continue
                if before_sample is not None:
                    before_sample(k)
                meas = io.read()
                if on_sample is not None and k % hook_every == 0:
                    on_sample(k, meas)
                r = reference.step()
                cmd = controller.step(meas, r)
                if log is not None:
                    theta = getattr(controller, "stage_theta", None)
                    e_filt = getattr(controller, "base_filtered_error", None)
                    fill_row(log.row(), meas.time, meas.base_acc, meas.floor_acc, meas.stage_position, r,
                             cmd.base_voltage, cmd.stage_current, controller.last_bad,
                             no_theta if theta is None else theta, no_theta if e_filt is None else e_filt,
                             no_truth if truth is None else truth)
                io.write(cmd)
                if log is not None:
                    log.commit()
                k += 1
                done = k
                if progress is not None:
                    progress(k)
            if signals is not None:  # one that came in the last block
                signals.deliver()
    except KeyboardInterrupt:
        interrupted = True
    except BaseException as exc:
        failed = True
        if log is not None:
            log.close(complete=False, interrupted=False, samples_run=done, error=f"{type(exc).__name__}: {exc}")
        raise
    finally:
        wall = time.perf_counter() - t0
        if log is not None and not failed:
            log.close(complete=not interrupted, interrupted=interrupted, samples_run=done)
    fs = getattr(io, "fs_hz", None)
    return LoopResult(samples=done, interrupted=interrupted, wall_s=wall, bad_samples=controller.bad_samples,
                      real_time_factor=(done / fs) / wall if fs and wall > 0 else 0.0)
