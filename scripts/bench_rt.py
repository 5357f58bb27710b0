"""avis-rt (the generated C controller in a compiled loop) beside the Python paced runner, on one plant server.

One ``avis plant-server`` (a subprocess on 127.0.0.1, a free port) serves both
runners in turn, each for the same scenario, seed and duration: the Python
paced runner (:func:`avis_mb.io.paced.run_paced` with :class:`NetworkIO`, as
``scripts/bench_hardware_io.py``) and ``avis-rt`` (written and compiled here by
:func:`avis_mb.app.export_c.generate` / :func:`build_rt`).  Each pair runs
``--repeats`` times; printed per runner: achieved rate, start jitter p50/p99/max
and overruns of the best run (highest rate) and the spread over the runs, then
the controller's cost per sample: ``avis-rt --bench`` (avis_step in a tight C
loop) against ``AvisController.step`` (median of blocks of 1000 samples, on the
measurements avis-rt logged).

``--echo`` then runs both again against ``scripts/rt_echo_target.c`` (compiled here), a target that
answers at once with zero measurements: what the runner and the machine reach without the plant
server's Python on the other side of the socket.

``--plant experiment`` serves the experiment-like plant and runs its controller in the legs'
frames (both runners); ``--scenario adaptive`` adapts from ``adapt_start_s`` (1 s), and the Python
controller's cost is timed on the log's last samples, where it adapts.

    python scripts/bench_rt.py [--seconds 5] [--repeats 3] [--scenario fb+ff-linear] [--plant ideal] [--spin] [--fifo 50]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from avis_mb.app.export_c import build_rt, generate, read_rt_log
from avis_mb.app.scenarios import SimulationConfig, run_controller
from avis_mb.io.interface import Measurement
from avis_mb.io.net_io import NetworkIO, WatchdogTrip
from avis_mb.io.paced import run_paced
from avis_mb.model.parameters import nominal_fs_hz
from controllers.reference import JerkSquareWave


def free_port() -> int:
    """A UDP port on 127.0.0.1 that is free now.

    Returns
    -------
    int
        The port number.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def python_run(port: int, config: SimulationConfig, fs: float, n: int, seed: int, spin: bool) -> dict:
    """The Python paced runner against the server: rate [Hz], jitter [us], overruns, retries.

    Parameters
    ----------
    port : int
        The plant server's UDP port.
    config : SimulationConfig
        The controller's scenario and plant.
    fs : float
        Sample rate [Hz].
    n : int
        Samples.
    seed : int
        Sent with *start*.
    spin : bool
        Busy-poll the socket (NetworkIO ``spin``).

    Returns
    -------
    dict
        ``rate_hz``, ``jitter_us`` (p50, p99, max), ``overruns``, ``retries``, ``samples``, ``fault``.
    """
    io = NetworkIO(port=port, fs_hz=fs, seed=seed, spin=spin)
    ctrl = run_controller(config)
    t0 = time.perf_counter()
    try:
        res = run_paced(io, ctrl, JerkSquareWave(2e-3, ramp_s=0.32), n)
    except WatchdogTrip as exc:
        wall = time.perf_counter() - t0
        return {"rate_hz": io.k / wall, "jitter_us": {"p50": np.nan, "p99": np.nan, "max": np.nan},
                "overruns": -1, "retries": io.counters.retries, "samples": io.k, "fault": str(exc)}
    finally:
        io.close()
    return {"rate_hz": res.rate_hz, "jitter_us": res.jitter_us, "overruns": res.overruns,
            "retries": io.counters.retries, "samples": res.loop.samples, "fault": ""}


def c_run(program: Path, port: int, fs: float, n: int, seed: int, spin: bool, fifo: int, cpu: int,
          log: Path, spin_us: float = 300.0) -> dict:
    """avis-rt against the server: its JSON summary (rate [Hz], jitter [us], overruns, ...).

    Parameters
    ----------
    program : Path
        The avis-rt executable.
    port : int
        The plant server's UDP port.
    fs : float
        Sample rate [Hz].
    n : int
        Samples.
    seed : int
        Sent with *start*.
    spin : bool
        Busy-poll the socket (``--spin``).
    fifo : int
        SCHED_FIFO priority (0: none).
    cpu : int
        CPU to pin to (-1: none).
    log : Path
        The ``--log`` file.
    spin_us : float
        ``--spin-us``: time spun on the clock before each sample [us].

    Returns
    -------
    dict
        The summary avis-rt prints (``rate_hz``, ``jitter_us``, ``overruns``, ``retries``, ...) and ``stderr``.
    """
    args = [str(program), "--port", str(port), "--rate", repr(fs), "--samples", str(n), "--seed", str(seed),
            "--log", str(log), "--spin-us", repr(spin_us), *(["--spin"] if spin else []), *(["--fifo", str(fifo)] if fifo else []),
            *(["--cpu", str(cpu)] if cpu >= 0 else [])]
    done = subprocess.run(args, capture_output=True, text=True, timeout=60 + 2 * n / fs)
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    summary["stderr"] = done.stderr.strip()
    return summary


def python_step_cost_us(config: SimulationConfig, log: dict, blocks: int = 20, per: int = 1000) -> tuple[float, int]:
    """Median cost of the Python controller's ``step`` per sample [us], over blocks of the log's last measurements.

    Parameters
    ----------
    config : SimulationConfig
        The controller's scenario and plant.
    log : dict
        An avis-rt log (:func:`read_rt_log`): its measurements are stepped.
    blocks, per : int
        Blocks timed and samples per block.

    Returns
    -------
    float
        Median over the blocks of the time per sample [us].
    int
        The log's samples they were timed on (the last ``blocks * per``, or all of a shorter log).
    """
    ctrl, m, r = run_controller(config), Measurement(), np.zeros(4)
    n = log["n_samples"]
    first = max(n - blocks * per, 0)  # the last samples (an adaptive controller adapts there)
    for k in range(first):  # the controller's state at the first timed sample
        m.floor_acc[:], m.base_acc[:] = log["a_f_meas"][k], log["a_i_meas"][k]
        m.stage_position, m.time, m.sample = float(log["x_m_meas"][k]), float(log["t"][k]), k
        ctrl.step(m, r)
    cost = []
    for b in range(blocks):
        t0 = time.perf_counter()
        for j in range(per):
            k = first + (b * per + j) % (n - first)
            m.floor_acc[:], m.base_acc[:] = log["a_f_meas"][k], log["a_i_meas"][k]
            m.stage_position, m.time, m.sample = float(log["x_m_meas"][k]), float(log["t"][k]), k
            ctrl.step(m, r)
        cost.append((time.perf_counter() - t0) / per)
    return 1e6 * float(np.median(cost)), n - first


def server_setup(priority: int, cpu: int):
    """A ``preexec_fn`` that puts the plant server under SCHED_FIFO at ``priority`` and on CPU ``cpu``
    (None when neither is asked for), with a warning for what is refused.

    Parameters
    ----------
    priority : int
        SCHED_FIFO priority, 1-99; 0 for none.
    cpu : int
        The CPU to pin it to; -1 for none.

    Returns
    -------
    callable or None
        The function, run in the child before it executes.
    """
    if not priority and cpu < 0:
        return None

    def apply() -> None:
        if cpu >= 0:
            try:
                os.sched_setaffinity(0, {cpu})
            except OSError as exc:
                os.write(2, f"bench_rt: plant server not pinned to CPU {cpu} ({exc.strerror})\n".encode())
        if priority:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            except OSError as exc:
                os.write(2, f"bench_rt: plant server not under SCHED_FIFO ({exc.strerror})\n".encode())

    return apply


def print_runs(runs: dict[str, list[dict]], fs: float) -> None:
    """The markdown table of each runner's best run and the spread over its runs.

    Parameters
    ----------
    runs : dict of str to list of dict
        Per runner, the summaries of its runs (:func:`python_run`, :func:`c_run`).
    fs : float
        The asked rate [Hz].
    """
    print("| runner | achieved rate (best; spread) | start jitter p50 / p99 / max [us] (best run) | "
          "max jitter spread [us] | overruns (best; spread) | retries | faults |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, rs in runs.items():
        best = max(rs, key=lambda r: r["rate_hz"])
        j = best["jitter_us"]
        rates = [r["rate_hz"] for r in rs]
        jmax = [r["jitter_us"]["max"] for r in rs]
        over = [r["overruns"] for r in rs]
        faults = sum(1 for r in rs if r["fault"])
        print(f"| {name} | {best['rate_hz']:.1f} Hz ({100 * best['rate_hz'] / fs:.2f} %); "
              f"{min(rates):.1f}-{max(rates):.1f} | {j['p50']:.1f} / {j['p99']:.1f} / {j['max']:.1f} | "
              f"{min(jmax):.0f}-{max(jmax):.0f} | {best['overruns']} of {best['samples']}; {min(over)}-{max(over)} | "
              f"{best['retries']} | {faults} |")


def echo_pairs(args: argparse.Namespace, config: SimulationConfig, n: int, tmp: Path,
               program: Path) -> dict[str, list[dict]]:
    """Both runners against rt_echo_target.c (compiled into ``tmp``), ``args.repeats`` pairs.

    Parameters
    ----------
    args : argparse.Namespace
        The options (rate, spin, priorities and CPUs as for the plant server).
    config : SimulationConfig
        The controller.
    n : int
        Samples per run.
    tmp : Path
        Where to compile the target and write avis-rt's log.
    program : Path
        The avis-rt executable.

    Returns
    -------
    dict of str to list of dict
        Per runner, the summaries of its runs.
    """
    echo = tmp / "rt-echo"
    subprocess.run([shutil.which("cc") or "gcc", "-O2", "-std=c99", "-o", str(echo),
                    str(Path(__file__).with_name("rt_echo_target.c"))], check=True)
    port = free_port()
    target = subprocess.Popen([str(echo), str(port), "1" if args.spin else "0", repr(args.fs)], stdout=subprocess.PIPE,
                              text=True,
                              preexec_fn=server_setup(args.server_fifo, args.server_cpu))
    target.stdout.readline()
    try:
        return pairs(args, config, n, port, program, tmp / "echo.bin")
    finally:
        target.send_signal(signal.SIGTERM)
        target.communicate(timeout=20)


def pairs(args: argparse.Namespace, config: SimulationConfig, n: int, port: int, program: Path,
          log: Path) -> dict[str, list[dict]]:
    """``args.repeats`` alternating runs of the Python paced runner and avis-rt against the target on ``port``.

    Parameters
    ----------
    args : argparse.Namespace
        The options (rate, spin, priority, CPU, clock spin).
    config : SimulationConfig
        The controller.
    n : int
        Samples per run.
    port : int
        The target's UDP port.
    program : Path
        The avis-rt executable.
    log : Path
        avis-rt's ``--log`` file (the last run's stays).

    Returns
    -------
    dict of str to list of dict
        Per runner, the summaries of its runs.
    """
    runs: dict[str, list[dict]] = {"Python paced runner (NetworkIO)": [], "avis-rt (C)": []}
    for rep in range(args.repeats):
        print(f"pair {rep + 1} of {args.repeats}: {n} samples at {args.fs:g} Hz each, load "
              f"{os.getloadavg()[0]:.2f}", file=sys.stderr, flush=True)
        runs["Python paced runner (NetworkIO)"].append(python_run(port, config, args.fs, n, rep, args.spin))
        runs["avis-rt (C)"].append(c_run(program, port, args.fs, n, rep, args.spin, args.fifo, args.cpu, log,
                                         args.spin_us))
    return runs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=5.0, help="length of each run [s] (default 5)")
    parser.add_argument("--fs", type=float, default=nominal_fs_hz(), help="sample rate [Hz] (default io.fs_hz)")
    parser.add_argument("--repeats", type=int, default=3, help="pairs of runs (default 3)")
    parser.add_argument("--scenario", default="fb+ff-linear", help="controller (default fb+ff-linear)")
    parser.add_argument("--plant", default="ideal", choices=("ideal", "experiment"),
                        help="the served plant; experiment: the controller in the legs' frames (default ideal)")
    parser.add_argument("--spin", action="store_true",
                        help="busy-poll on all sides (the server, NetworkIO and avis-rt; needs idle cores; default off)")
    parser.add_argument("--fifo", type=int, default=0, help="avis-rt --fifo PRIORITY (default none)")
    parser.add_argument("--cpu", type=int, default=-1, help="avis-rt --cpu N (default none)")
    parser.add_argument("--server-fifo", type=int, default=0,
                        help="run the plant server under SCHED_FIFO at this priority (both runners then meet a "
                             "server that the machine's other work does not preempt; default none)")
    parser.add_argument("--server-cpu", type=int, default=-1,
                        help="pin the plant server to this CPU (with --cpu on another: the two never share a core; "
                             "default none)")
    parser.add_argument("--echo", action="store_true",
                        help="also run both against rt_echo_target.c, a target that answers at once (default off)")
    parser.add_argument("--spin-us", type=float, default=300.0,
                        help="avis-rt --spin-us: clock spin before each sample [us] (default 300, as the Pacer)")
    args = parser.parse_args()
    n = int(round(args.seconds * args.fs))
    config = SimulationConfig(scenario=args.scenario, plant=args.plant)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, text in generate(config).items():
            (tmp / name).write_text(text)
        program = build_rt(tmp)
        port = free_port()
        server = subprocess.Popen([sys.executable, "-m", "avis_mb.app.cli", "plant-server", "--port", str(port),
                                   "--plant", args.plant, *(["--spin"] if args.spin else [])], stdout=subprocess.PIPE, text=True,
                                  preexec_fn=server_setup(args.server_fifo, args.server_cpu))
        server.stdout.readline()
        try:
            runs = pairs(args, config, n, port, program, tmp / "rt.bin")
            log = read_rt_log(tmp / "rt.bin")
            bench = subprocess.run([str(program), "--bench", "200000"], capture_output=True, text=True, check=True)
            c_cost = json.loads(bench.stdout)["step_us_median"]
        finally:
            server.send_signal(signal.SIGTERM)
            server.communicate(timeout=20)
        if args.echo:  # after the server stopped: a spinning server would take a core from them
            echo_runs = echo_pairs(args, config, n, tmp, program)
    py_cost, timed_on = python_step_cost_us(config, log)
    notes = {r.get("stderr", "") for r in runs["avis-rt (C)"]} - {""}
    print(f"\n{args.scenario} ({args.plant} plant), {args.seconds:g} s ({n} samples) at {args.fs:g} Hz against avis plant-server on "
          f"127.0.0.1{' (all busy-polling)' if args.spin else ''}; avis-rt --spin-us {args.spin_us:g}"
          f"{f' --fifo {args.fifo}' if args.fifo else ''}{f' --cpu {args.cpu}' if args.cpu >= 0 else ''}"
          f"{f'; plant server SCHED_FIFO {args.server_fifo}' if args.server_fifo else ''}"
          f"{f'; plant server on CPU {args.server_cpu}' if args.server_cpu >= 0 else ''}; "
          f"{args.repeats} runs each, alternating; load "
          f"average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores\n")
    print_runs(runs, args.fs)
    if args.echo:
        print(f"\nThe same against rt_echo_target.c, a target that answers at once "
              f"(the runners and the machine alone):\n")
        print_runs(echo_runs, args.fs)
    print(f"\n| controller cost per sample | {args.scenario} |")
    print("| --- | --- |")
    print(f"| C avis_step (avis-rt --bench, tight loop, median of blocks) | {c_cost:.3f} us |")
    print(f"| Python controller step (median of blocks of 1000, the log's last {timed_on} samples) | {py_cost:.2f} us |")
    print(f"| ratio | {py_cost / c_cost:.1f} x |")
    for note in sorted(notes):
        print(f"\navis-rt said: {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
