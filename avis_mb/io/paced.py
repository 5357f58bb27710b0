"""The paced loop runner for hardware: samples at fs as closely as the OS allows, with its timing reported.

Each sample starts at ``t0 + k / fs`` (sleeping while far from it, spinning on
the clock for the last 0.3 ms).  A sample that starts less than a period late
keeps the schedule (no drift); one that starts later is an overrun: it is
counted and the schedule restarts from it (the lost time is not caught up with
a burst of samples), as a real-time target drops a missed deadline.  The
run is logged in the simulator's format, so analysis and identification work
on hardware data too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from avis_mb.io.loop import LoopResult, run_loop
from avis_mb.model.parameters import nominal_fs_hz

__all__ = ["Pacer", "PacedResult", "run_paced"]

Array = NDArray[np.float64]


class Pacer:
    """Called before every sample: waits for its scheduled start and records when it started.

    ``pacer(k)`` sleeps until ``spin_s`` before the due time ``t0 + k / fs`` (t0: the first
    call), then spins on ``time.perf_counter``.  A sample more than a period late is an
    overrun: counted, and the schedule restarts from it.

    Parameters
    ----------
    fs_hz : float
        Sample rate [Hz].
    n : int
        Number of samples to record (size of ``starts`` and ``due``).
    spin_s : float, optional
        Time before the due time spent spinning instead of sleeping [s].

    Attributes
    ----------
    starts : ndarray, shape (n,)
        ``time.perf_counter()`` when each sample started [s] (NaN if it did not run).
    due : ndarray, shape (n,)
        When each sample was due [s], same clock.
    overruns : int
        Samples that started more than a period late.
    """

    def __init__(self, fs_hz: float, n: int, spin_s: float = 3e-4) -> None:
        self.period, self.spin = 1.0 / fs_hz, spin_s
        self.starts = np.full(n, np.nan)
        self.due = np.full(n, np.nan)
        self.overruns = 0
        self._t0 = None

    def __call__(self, k: int) -> None:
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        due = self._t0 + k * self.period
        if now > due + self.period:  # missed by more than a period: count it, restart the schedule here
            self.overruns += 1
            self._t0 += now - due
            due = now
        if due - now > self.spin:
            time.sleep(due - now - self.spin)
        while time.perf_counter() < due:
            pass
        self.starts[k], self.due[k] = time.perf_counter(), due


@dataclass
class PacedResult:
    """What a paced run did, with its timing.

    Attributes
    ----------
    loop : LoopResult
        The result of :func:`avis_mb.io.loop.run_loop`.
    rate_hz : float
        Achieved sample rate, (samples - 1) over the time from the first start to the last [Hz]
        (0 with fewer than two samples).
    jitter_us : dict of str to float
        Start lateness (start minus due time) percentiles ``p50``, ``p99`` and ``max`` [us].
    overruns : int
        Samples that started more than a period late.
    """

    loop: LoopResult
    rate_hz: float
    jitter_us: dict[str, float]
    overruns: int

    def summary(self) -> str:
        """One line: achieved rate, samples, start jitter p50/p99/max and overruns.

        Returns
        -------
        str
            E.g. "achieved 8999.8 Hz over 9000 samples; start jitter p50 1.2 us, p99 8.0 us, ...".
        """
        j = self.jitter_us
        return (f"achieved {self.rate_hz:.1f} Hz over {self.loop.samples} samples; start jitter p50 {j['p50']:.1f} us, "
                f"p99 {j['p99']:.1f} us, max {j['max']:.1f} us; overruns {self.overruns}")


def run_paced(io, controller, reference, n_samples: int, log=None, fs_hz: float | None = None,
              on_sample=None) -> PacedResult:
    """:func:`avis_mb.io.loop.run_loop` at the target's rate, with the achieved rate, start jitter and overruns.

    Parameters
    ----------
    io : PlantIO
        Back-end (network target, simulated plant, replay).
    controller : Controller
        Stepped once per sample.
    reference : Reference
        Stage reference, stepped once per sample.
    n_samples : int
        Samples to run.
    log : RunLog, optional
        Run log written sample by sample (the simulator's format).
    fs_hz : float, optional
        Sample rate [Hz]; default the back-end's ``fs_hz``, else the nominal parameter set's.
    on_sample : callable, optional
        Hook called with (k, meas) after each read, see :func:`avis_mb.io.loop.run_loop`.

    Returns
    -------
    PacedResult
        The loop's result, achieved rate [Hz], start jitter [us] and overruns.
    """
    fs = fs_hz or getattr(io, "fs_hz", None) or nominal_fs_hz()
    pacer = Pacer(fs, n_samples)
    res = run_loop(io, controller, reference, n_samples, log, on_sample=on_sample, before_sample=pacer)
    ok = np.isfinite(pacer.starts[:res.samples])
    done, due = pacer.starts[:res.samples][ok], pacer.due[:res.samples][ok]
    late = (done - due) * 1e6
    rate = (done.size - 1) / (done[-1] - done[0]) if done.size > 1 else 0.0
    overruns = pacer.overruns
    jitter = {"p50": float(np.percentile(late, 50)), "p99": float(np.percentile(late, 99)),
              "max": float(np.max(late))} if late.size else {"p50": 0.0, "p99": 0.0, "max": 0.0}
    return PacedResult(loop=res, rate_hz=rate, jitter_us=jitter, overruns=overruns)
