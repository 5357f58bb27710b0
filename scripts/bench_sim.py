"""Real-time factor of the closed loop per scenario, and the controller's per-sample cost alone.

Real-time factor = simulated seconds per wall second of the whole loop (plant
with RK4, sensors, controller, logging) on one core at 9 kHz; the controller
alone is timed on recorded-like measurements (median per sample).  Targets:
the closed loop at least 5x faster than real time, the controller under 20 us.

    python scripts/bench_sim.py [--duration 2]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from avis_mb.io.interface import Measurement
from avis_mb.model.parameters import nominal_fs_hz
from avis_mb.app.scenarios import SCENARIOS, SimulationConfig, build_controller, simulate
from avis_mb.app.timing import median_us


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per scenario")
    parser.add_argument("--calls", type=int, default=5000)
    parser.add_argument("--repeat", type=int, default=3, help="runs per scenario; the best is reported")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    meas = Measurement(floor_acc=rng.normal(size=6) * 1e-3, base_acc=rng.normal(size=6) * 1e-3,
                       stage_position=1e-4, sample=1000, time=1000 / nominal_fs_hz())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in SCENARIOS:
            rtf = max(simulate(SimulationConfig(scenario=name, duration=args.duration), Path(tmp) / name,
                               progress=False)["real_time_factor"] for _ in range(args.repeat))
            ctrl = build_controller(SimulationConfig(scenario=name))  # as the scenario builds it
            r = np.array(ctrl.reference.at(meas.time))
            rows.append((name, rtf, median_us(lambda: ctrl.step(meas, r), args.calls)))
    print(f"Closed loop at 9 kHz, {args.duration:g} s per scenario (best of {args.repeat}), one core\n")
    print("| scenario | real-time factor (sim s / wall s) | controller alone [us/sample] |")
    print("| --- | --- | --- |")
    for name, rtf, us in rows:
        print(f"| {name} | {rtf:.2f} | {us:.1f} |")
    core = [r for r in rows if r[0] != "adaptive"]  # the targets are the closed-loop scenarios
    worst = min(r[1] for r in core)
    plant_rows = _plant_costs()
    print("\nThe plant alone (the integrator; accuracy against 32 RK4 steps per sample, 0.2 s of white-noise voltages)\n")
    print("| RK4 steps per sample | us/sample | positions, rel. error | velocities, rel. error |")
    print("| --- | --- | --- | --- |")
    for sub, us, eq, ev in plant_rows:
        print(f"| {sub} | {us:.1f} | {eq:.1e} | {ev:.1e} |")
    print(f"\ntargets (passive ... fb+ff-extended): closed loop >= 5x real time ({'met' if worst >= 5 else 'NOT met'}: "
          f"slowest {worst:.2f}x); controller < 20 us ({'met' if max(r[2] for r in core) < 20 else 'NOT met'}); "
          "9 kHz budget 111 us.  adaptive adds the stage and base adaptation (132 + 3 parameters) every sample.")


def _plant_costs() -> list[tuple[int, float, float, float]]:
    from avis_mb import AvisModel
    from avis_mb.sim.plant import Plant

    model = AvisModel.default()
    fine = Plant(model, substeps=32)
    q_eq = fine.static_equilibrium()
    out = []
    for sub in (1, 2):
        plant = Plant(model, substeps=sub)
        plant.static_equilibrium()
        ref = Plant(model, substeps=32)
        ref.static_equilibrium()
        rng = np.random.default_rng(1)
        for _ in range(1800):
            volts, current = rng.normal(size=6), 0.1 * rng.normal()
            plant.step(volts, current)
            ref.step(volts, current)
        eq = np.max(np.abs(plant.x[:8] - ref.x[:8])) / np.max(np.abs(ref.x[:8] - q_eq))
        ev = np.max(np.abs(plant.x[8:16] - ref.x[8:16])) / np.max(np.abs(ref.x[8:16]))
        table = rng.normal(size=(64, 6))  # excited (a state decayed to denormal numbers is slow to compute)
        it = iter(range(10**9))
        out.append((sub, median_us(lambda: plant.step(table[next(it) % 64], 0.0), 20000), eq, ev))
    return out


if __name__ == "__main__":
    main()
