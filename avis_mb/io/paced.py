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

__all__ = ["Pacer", "PacedResult", "run_paced"]

Array = NDArray[np.float64]


class Pacer:
    """Called before every sample: waits for its scheduled start and records when it started."""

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
    loop: LoopResult
    rate_hz: float
    jitter_us: dict[str, float]
    overruns: int

    def summary(self) -> str:
        j = self.jitter_us
        return (f"achieved {self.rate_hz:.1f} Hz over {self.loop.samples} samples; start jitter p50 {j['p50']:.1f} us, "
                f"p99 {j['p99']:.1f} us, max {j['max']:.1f} us; overruns {self.overruns}")


def run_paced(io, controller, reference, n_samples: int, log=None, fs_hz: float | None = None,
              on_sample=None) -> PacedResult:
    """:func:`avis_mb.io.loop.run_loop` at the target's rate, with the achieved rate, start jitter and overruns."""
    fs = fs_hz or getattr(io, "fs_hz", 9000.0)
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
