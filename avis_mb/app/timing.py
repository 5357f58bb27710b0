"""Timing helpers for the benchmark scripts (never used in tests)."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np

__all__ = ["median_us", "mean_us"]


def median_us(fn: Callable[[], object], calls: int, warmup: int = 200) -> float:
    """Median wall time of ``fn()`` over ``calls`` calls after a warm-up [us].

    Each call is timed on its own with ``time.perf_counter``.

    Parameters
    ----------
    fn : callable
        Function of no arguments to time.
    calls : int
        Number of timed calls.
    warmup : int, optional
        Untimed calls before, at most ``calls``.

    Returns
    -------
    float
        Median time per call [us].
    """
    for _ in range(min(warmup, calls)):
        fn()
    times = np.empty(calls)
    for k in range(calls):
        t0 = time.perf_counter()
        fn()
        times[k] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def mean_us(fn: Callable[[], object], calls: int) -> float:
    """Mean wall time of ``fn()`` over ``calls`` consecutive calls [us] (for costs amortised over calls).

    One untimed call first, then the ``calls`` calls timed together.

    Parameters
    ----------
    fn : callable
        Function of no arguments to time.
    calls : int
        Number of timed calls.

    Returns
    -------
    float
        Total time divided by ``calls`` [us].
    """
    fn()
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls * 1e6
