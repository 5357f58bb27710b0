"""The live viewer's cost on the 9 kHz loop: real-time factor with and without it attached.

The same scenario runs three times each way, alternating (best of three), with the viewer's
server running; attached, the loop publishes the plant's state at 30 Hz.  Target: under 5 %
slow-down.

    python scripts/bench_viewer.py [--scenario fb+ff-linear] [--duration 3]
"""

from __future__ import annotations

import argparse

import numpy as np

from avis_mb import AvisModel
from avis_mb.io.loop import run_loop
from avis_mb.sim.plant import Plant
from avis_mb.app.scenarios import SimulationConfig, build_controller
from avis_mb.io.sim_io import SimulatedIO
from avis_mb.viewer.view import AvisViewer, LiveView, ViewerServer


def run(model: AvisModel, scenario: str, n: int, viewer: AvisViewer | None) -> tuple[float, int]:
    plant = Plant(model)
    plant.static_equilibrium()
    io = SimulatedIO(plant)
    ctrl = build_controller(SimulationConfig(scenario=scenario))
    hook = LiveView(viewer, io) if viewer is not None else None
    res = run_loop(io, ctrl, ctrl.reference, n, on_sample=hook)
    if hook is not None:
        hook.close()
    return res.real_time_factor, (hook.frames if hook else 0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="fb+ff-linear", help="scenario of the timed runs (default fb+ff-linear)")
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds per run (default 3)")
    parser.add_argument("--repeat", type=int, default=5,
                        help="runs each way, alternating with and without the viewer; the best is reported (default 5)")
    args = parser.parse_args()
    model = AvisModel.default()
    n = int(args.duration * model.params.io.fs_hz)
    with ViewerServer() as server:
        viewer = AvisViewer(model, server.zmq_url, magnification=1e4)
        run(model, args.scenario, 900, viewer)  # warm-up (compiled kernels, sockets)
        off, on, frames = [], [], 0
        for _ in range(args.repeat):
            off.append(run(model, args.scenario, n, None)[0])
            rtf, frames = run(model, args.scenario, n, viewer)
            on.append(rtf)
    best_off, best_on = max(off), max(on)
    slow = 100 * (best_off / best_on - 1)
    paired = 100 * (np.median(np.array(off) / np.array(on)) - 1)
    print(f"{args.scenario}, {args.duration:g} s at 9 kHz, best of {args.repeat}\n")
    print("| viewer | real-time factor |")
    print("| --- | --- |")
    print(f"| not attached | {best_off:.2f} |")
    print(f"| live, 30 Hz ({frames} frames) | {best_on:.2f} |")
    print(f"\nslow-down {slow:.1f} % best against best, {paired:.1f} % median of the {args.repeat} alternating pairs "
          f"(target < 5 %: {'met' if max(slow, paired) < 5 else 'NOT met'}); runs on this machine vary by several "
          "percent on their own")


if __name__ == "__main__":
    main()
