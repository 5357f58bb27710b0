"""Throughput of a study: runs per minute on a Dask LocalCluster against a serial loop, and Dask's cost per task.

The same study (by default 8 runs of fb+ff-linear, 2 s each: 8 seeds on the ideal plant) is run
three ways: one after the other in this process (``run_study(serial=True)``), and on a LocalCluster
of ``--workers`` worker processes with one thread each, once cold (the workers' first runs pay their
imports and the kernels' compilation) and once warm (a second study of new seeds on the same
cluster).  The scheduler's overhead per task is the wall time of ``--empty`` no-op tasks through the
same cluster, submitted and gathered one by one in a window as a study does, per task.  The two
workers share the machine's cores with anything else running: the ratio is bounded by the cores.

    python scripts/bench_study.py [--runs 8] [--duration 2] [--workers 2] [--empty 200]
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

from avis_mb.app.study import parse_study, run_study


def _study(scenario: str, runs: int, duration: float, first_seed: int) -> str:
    seeds = list(range(first_seed, first_seed + runs))
    return (f'[study]\nname = "bench"\nscenarios = ["{scenario}"]\nplants = ["ideal"]\nseeds = {seeds}\n'
            f'duration = {duration!r}\n[metrics]\nkeep = ["rms_a_i", "stage_error_rms"]\n')


def _cpu(client=None) -> float:
    """CPU seconds used so far by this process, or by the client's workers together."""
    if client is None:
        return time.process_time()
    return sum(client.run(time.process_time).values())


def _timed(text: str, out: Path, client=None, **kw) -> tuple[int, float, float]:
    """The rows one study computed, its wall time [s] and the CPU time its runs took [s]."""
    cpu, start = _cpu(client), time.perf_counter()
    outcome = run_study(parse_study(text, "bench"), out, progress=False, client=client, **kw)
    return outcome.computed, time.perf_counter() - start, _cpu(client) - cpu


def _noop(i: int) -> int:
    return i


def _overhead(client, n: int, window: int) -> float:
    """Seconds per no-op task, submitted in a window and gathered one at a time (as a study does)."""
    from distributed import as_completed

    start = time.perf_counter()
    todo = iter(range(n))
    futures = as_completed([client.submit(_noop, i, pure=False) for i, _ in zip(todo, range(window))])
    for fut in futures:
        fut.result()
        nxt = next(todo, None)
        if nxt is not None:
            futures.add(client.submit(_noop, nxt, pure=False))
    return (time.perf_counter() - start) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=8, help="runs per study (default 8)")
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run (default 2)")
    parser.add_argument("--scenario", default="fb+ff-linear", help="the scenario (default fb+ff-linear)")
    parser.add_argument("--workers", type=int, default=2, help="LocalCluster worker processes (default 2)")
    parser.add_argument("--empty", type=int, default=200, help="no-op tasks for the overhead per task (default 200)")
    args = parser.parse_args()
    if args.runs < 1 or args.workers < 1 or args.empty < 1 or not args.duration > 0:
        parser.error("--runs, --workers and --empty must be >= 1 and --duration > 0")
    from distributed import Client, LocalCluster

    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-study-") as tmp:
        tmp = Path(tmp)
        rows.append(("serial, in process", *_timed(_study(args.scenario, args.runs, args.duration, 0),
                                                   tmp / "serial", serial=True)))
        start = time.perf_counter()
        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                          silence_logs=logging.ERROR) as cluster, Client(cluster) as client:
            startup = time.perf_counter() - start
            for how, first in (("cold", 100), ("warm", 200)):
                rows.append((f"LocalCluster {args.workers} workers, {how}",
                             *_timed(_study(args.scenario, args.runs, args.duration, first), tmp / how,
                                     client=client)))
            per_task = _overhead(client, args.empty, max(4, 2 * args.workers))
    serial_rate = rows[0][1] / rows[0][2] * 60
    print(f"study: {args.runs} runs of {args.scenario}, {args.duration:g} s each, ideal plant")
    print(f"{'how':<32} {'runs':>5} {'wall [s]':>9} {'runs/min':>9} {'vs serial':>10} {'CPU [s]':>8} "
          f"{'CPU/wall':>9}")
    for how, n, wall, cpu in rows:
        rate = n / wall * 60
        print(f"{how:<32} {n:>5} {wall:>9.2f} {rate:>9.1f} {rate / serial_rate:>9.2f}x {cpu:>8.2f} "
              f"{cpu / wall:>9.2f}")
    print("CPU/wall: cores the runs got on average (the serial loop at most 1, the cluster at most --workers; "
          "less when the machine is shared)")
    print(f"cluster start-up: {startup:.2f} s; scheduler overhead per task ({args.empty} no-op tasks, "
          f"one by one in a window): {per_task * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
