"""The paced runner against ``avis plant-server`` over loopback at 9 kHz: achieved rate, jitter, round trip.

The controller (fb+ff-linear) runs in this process through NetworkIO, paced at
fs by :func:`avis_mb.io.paced.run_paced`; the simulated plant runs in a second
process behind the UDP protocol.  Printed: achieved sample rate, start jitter
(p50, p99, max), overruns, retries, and the UDP round trip (command sent to
measurement received, including the server's plant step).

    python scripts/bench_hardware_io.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

from avis_mb.io.net_io import NetworkIO, WatchdogTrip
from avis_mb.io.paced import run_paced
from avis_mb.io.runlog import RunLog
from avis_mb.model.parameters import nominal_fs_hz
from avis_mb.app.scenarios import SimulationConfig, build_controller
from controllers.reference import JerkSquareWave


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0, help="length of the paced run [s] (default 10)")
    parser.add_argument("--fs", type=float, default=nominal_fs_hz(),
                        help="sample rate [Hz] (default the nominal io.fs_hz)")
    parser.add_argument("--spin", action=argparse.BooleanOptionalAction, default=True,
                        help="busy-poll on both sides (default; one core each on this 2-core machine)")
    args = parser.parse_args()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen([sys.executable, "-m", "avis_mb.app.cli", "plant-server", "--port", str(port),
                               *(["--spin"] if args.spin else [])],
                              stdout=subprocess.PIPE, text=True)
    server.stdout.readline()
    n = int(args.seconds * args.fs)
    trip = None
    try:
        io = NetworkIO(port=port, fs_hz=args.fs, seed=0, spin=args.spin)
        ctrl = build_controller(SimulationConfig(scenario="fb+ff-linear"))
        with tempfile.TemporaryDirectory() as tmp:
            log_path = Path(tmp) / "run.h5"
            print(f"running {n} samples at {args.fs:g} Hz against the plant server on port {port}", file=sys.stderr,
                  flush=True)
            t0 = time.perf_counter()
            try:
                res = run_paced(io, ctrl, JerkSquareWave(2e-3, ramp_s=0.32), n, RunLog(log_path, {"fs_hz": args.fs}))
            except WatchdogTrip as exc:  # a result of the benchmark (a loaded machine), not a crash
                wall = time.perf_counter() - t0
                with h5py.File(log_path, "r") as f:
                    done = int(f.attrs["n_samples"])
                trip = (exc, done, wall)
        rtt = io.round_trips()[1:] * 1e6
    finally:
        server.send_signal(signal.SIGTERM)
        server.communicate(timeout=20)
    if trip is not None:
        exc, done, wall = trip
        print(f"Paced runner, {args.seconds:g} s at {args.fs:g} Hz, controller fb+ff-linear over UDP on 127.0.0.1"
              f"{', busy-polling' if args.spin else ''}: THE WATCHDOG TRIPPED\n")
        print("| figure | value |")
        print("| --- | --- |")
        print(f"| watchdog | tripped after {done} of {n} samples ({wall:.2f} s): {exc} |")
        print(f"| achieved rate until then | {done / wall:.1f} Hz ({100 * done / wall / args.fs:.2f} % of fs) |")
        print(f"| retries (measurement not within 2 ms) | {io.counters.retries} |")
        if rtt.size:
            print(f"| UDP round trip p50 / p99 / max | {np.percentile(rtt, 50):.1f} / {np.percentile(rtt, 99):.1f} / "
                  f"{np.max(rtt):.1f} us |")
        return 1
    j = res.jitter_us
    print(f"Paced runner, {args.seconds:g} s at {args.fs:g} Hz, controller fb+ff-linear over UDP on 127.0.0.1"
          f"{', busy-polling' if args.spin else ''}\n")
    print("| figure | value |")
    print("| --- | --- |")
    print(f"| achieved rate | {res.rate_hz:.1f} Hz ({100 * res.rate_hz / args.fs:.2f} % of fs) |")
    print(f"| start jitter p50 / p99 / max | {j['p50']:.1f} / {j['p99']:.1f} / {j['max']:.1f} us |")
    print(f"| overruns (a sample started more than a period late) | {res.overruns} of {res.loop.samples} |")
    print(f"| retries (measurement not within 2 ms) | {io.counters.retries} |")
    print(f"| UDP round trip p50 / p99 / max | {np.percentile(rtt, 50):.1f} / {np.percentile(rtt, 99):.1f} / "
          f"{np.max(rtt):.1f} us |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
