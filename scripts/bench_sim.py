"""Real-time factor of the closed loop per scenario on both plants, the controller's and the plants' per-sample costs.

Real-time factor = simulated seconds per wall second of the whole loop (plant
with RK4, sensors with noise, floor stream, controller, log rows written to
disk) on one core at 9 kHz.  On the ideal plant both loops run side by side:
the compiled closed loop (``simulate(loop="block")``, :mod:`avis_mb.app.block_loop`:
a block of samples in one compiled call) and the read/step/write loop through
``SimulatedIO`` (``loop="io"``, the path a hardware target takes); their cost
per sample is printed against one ``pin.aba`` call of the model from Python,
timed in the same run (goal: under 1 for passive ... fb+ff-extended, under 2
for adaptive); the experiment plant on both loops too.  The controller alone is timed on recorded-like measurements
(median per sample).  Then each plant alone: per-sample cost of ``step``
(median) and of a sample behind ``SimulatedIO`` (sensors, noise, ADC and DAC
rings; mean), the experiment plant on both backends, and the accuracy of 1, 2
and 4 RK4 steps per sample against 32 over 0.2 s of white-noise voltages.

    python scripts/bench_sim.py [--duration 10] [--no-closed-loop]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from avis_mb.io.interface import Command, Measurement
from avis_mb.model.parameters import nominal_fs_hz
from avis_mb.app.scenarios import SCENARIOS, SimulationConfig, build_controller, simulate
from avis_mb.app.timing import median_us


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=10.0,
                        help="simulated seconds per scenario and loop (default 10: a run's fixed costs, the floor "
                             "stream's first block and the log file, then weigh little)")
    parser.add_argument("--calls", type=int, default=5000,
                        help="timed calls of the controller and of each plant's step; the median is reported "
                             "(default 5000)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per scenario; the best is reported (default 3)")
    parser.add_argument("--no-closed-loop", action="store_true",
                        help="only the plants alone (default: the closed loop too)")
    args = parser.parse_args()
    if not args.no_closed_loop:
        _closed_loop(args)
    _plants()


def _closed_loop(args: argparse.Namespace) -> None:
    rng = np.random.default_rng(0)
    meas = Measurement(floor_acc=rng.normal(size=6) * 1e-3, base_acc=rng.normal(size=6) * 1e-3,
                       stage_position=1e-4, sample=1000, time=1000 / nominal_fs_hz())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        def best(name: str, plant: str, loop: str) -> float:
            start = dict(adapt_start_s=min(1.0, args.duration / 2)) if name == "adaptive" else {}  # within the run
            cfg = SimulationConfig(scenario=name, duration=args.duration, plant=plant, **start)
            rtf = 0.0
            for i in range(args.repeat):
                out = Path(tmp) / f"{name}-{plant}-{loop}-{i}"
                summary = simulate(cfg, out, progress=False, loop=loop)
                if loop == "block" and summary["loop"]["kind"] != "compiled blocks":
                    raise RuntimeError(f"{name}: the compiled loop did not run ({summary['loop']})")
                rtf = max(rtf, summary["real_time_factor"])
                (out / "run.h5").unlink()
            return rtf

        for name in SCENARIOS:
            ctrl = build_controller(SimulationConfig(scenario=name))  # as the scenario builds it
            r = np.array(ctrl.reference.at(meas.time))
            rows.append((name, best(name, "ideal", "block"), best(name, "ideal", "io"), best(name, "experiment", "block"),
                         best(name, "experiment", "io"), median_us(lambda: ctrl.step(meas, r), args.calls)))
    aba = _aba_us(args.calls)  # one bare Pinocchio forward-dynamics call from Python, timed in the same run
    fs = nominal_fs_hz()
    print(f"Closed loop at 9 kHz, {args.duration:g} s per scenario and loop (best of {args.repeat}), one core, the "
          f"log written; one pin.aba call of the model from Python: {aba:.2f} us (median of {args.calls})\n")
    print("| scenario | compiled loop, ideal [us/sample] | ratio to pin.aba | real-time factor | interface loop, ideal "
          "[us/sample] | ratio to pin.aba | real-time factor | speed-up | experiment plant, compiled / interface "
          "[real-time factor] | controller alone [us/sample] |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    ratios = {}
    for name, rtf_b, rtf_i, rtf_e, rtf_ei, us in rows:
        per_b, per_i = 1e6 / (rtf_b * fs), 1e6 / (rtf_i * fs)
        ratios[name] = per_b / aba
        print(f"| {name} | {per_b:.2f} | {per_b / aba:.2f} | {rtf_b:.1f} | {per_i:.1f} | {per_i / aba:.2f} | "
              f"{rtf_i:.2f} | {rtf_b / rtf_i:.1f}x | {rtf_e:.2f} / {rtf_ei:.2f} | {us:.1f} |")
    core = [r for r in rows if r[0] != "adaptive"]  # the targets are the closed-loop scenarios
    worst_core = max(v for k, v in ratios.items() if k != "adaptive")
    worst_e = min(r[4] for r in rows)  # the interface loop: what a hardware-like run gets
    print(f"\ngoals: the compiled loop of passive ... fb+ff-extended under one pin.aba call per sample "
          f"({'met' if worst_core < 1 else 'NOT met'}: worst {worst_core:.2f}), adaptive under two "
          f"({'met' if ratios['adaptive'] < 2 else 'NOT met'}: {ratios['adaptive']:.2f}); every scenario >= 1x real "
          f"time on the experiment plant through the interface ({'met' if worst_e >= 1 else 'NOT met'}: slowest "
          f"{worst_e:.2f}x); controller < 20 us ({'met' if max(r[5] for r in core) < 20 else 'NOT met'}); 9 kHz budget "
          "111 us.  adaptive adds the "
          "stage and base adaptation (3 + 132 parameters) every sample.\n")


def _aba_us(calls: int) -> float:
    """Median time of one ``pin.aba`` of the nominal model at a random state, from Python [us]."""
    import pinocchio as pin

    from avis_mb import AvisModel

    model = AvisModel.default()
    pm, data = model.model, model.model.createData()
    rng = np.random.default_rng(2)
    q, v, tau = pin.randomConfiguration(pm), rng.normal(size=pm.nv), rng.normal(size=pm.nv)
    return median_us(lambda: pin.aba(pm, data, q, v, tau), calls)


def _plants() -> None:
    from avis_mb import AvisModel
    from avis_mb.model.parameters import load_parameters, NOMINAL_PATH
    from avis_mb.sim.experiment import ExperimentPlant
    from avis_mb.sim.plant import Plant

    model = AvisModel.default()
    experiment = load_parameters(NOMINAL_PATH.parent / "experiment.toml")
    plants = {
        "ideal": lambda sub, backend="compiled": Plant(model, substeps=sub, backend=backend),
        "experiment": lambda sub, backend="compiled": ExperimentPlant(experiment, substeps=sub, backend=backend),
    }
    fs = nominal_fs_hz()
    print("The plants alone at 9 kHz: us/sample of step (median) and behind SimulatedIO (sensors, noise, rings; "
          "mean), real-time factor behind SimulatedIO; accuracy of the state against 32 RK4 steps per sample "
          "after 0.2 s of white-noise voltages\n")
    print("| plant | backend | RK4 steps per sample | step [us/sample] | behind SimulatedIO [us/sample] | "
          "real-time factor | positions, rel. error | velocities, rel. error | base velocities, rel. error |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for name, make in plants.items():
        ref = make(32)
        n = (ref.x.size - 6) // 2  # positions, velocities, then the six VCM currents
        q_eq = ref.x[:n].copy()
        runs = [(sub, "compiled") for sub in (1, 2, 4)] + [(1, "pinocchio"), (4, "pinocchio")]
        rng = np.random.default_rng(1)
        inputs = [(rng.normal(size=6), 0.1 * rng.normal()) for _ in range(int(0.2 * fs))]
        for volts, current in inputs:
            ref.step(volts, current)
        for sub, backend in runs:
            plant = make(sub, backend)
            for volts, current in inputs:
                plant.step(volts, current)
            eq = np.max(np.abs(plant.x[:n] - ref.x[:n])) / np.max(np.abs(ref.x[:n] - q_eq))
            ev = np.max(np.abs(plant.x[n:2 * n] - ref.x[n:2 * n])) / np.max(np.abs(ref.x[n:2 * n]))
            eb = np.max(np.abs(plant.x[n:n + 6] - ref.x[n:n + 6])) / np.max(np.abs(ref.x[n:n + 6]))
            calls = 20000 if backend == "compiled" else 1000
            table = rng.normal(size=(64, 6))  # excited (a state decayed to denormal numbers is slow to compute)
            it = iter(range(10**9))
            us_step = median_us(lambda: plant.step(table[next(it) % 64], 0.0), calls)
            us_io = _behind_io(make(sub, backend), table, calls)
            print(f"| {name} | {backend} | {sub} | {us_step:.1f} | {us_io:.1f} | {1e6 / (us_io * fs):.2f} | "
                  f"{eq:.1e} | {ev:.1e} | {eb:.1e} |")


def _behind_io(plant, table: np.ndarray, calls: int) -> float:
    """Mean wall time of one sample (read and write) of ``SimulatedIO`` on ``plant`` with noise [us]."""
    from avis_mb.io.sim_io import SimulatedIO

    io = SimulatedIO(plant, seed=3, noise=True)
    commands = [Command(base_voltage=0.1 * row, stage_current=0.0) for row in table]
    for k in range(min(200, calls)):
        io.read()
        io.write(commands[k % 64])
    t0 = time.perf_counter()
    for k in range(calls):
        io.read()
        io.write(commands[k % 64])
    return (time.perf_counter() - t0) / calls * 1e6


if __name__ == "__main__":
    main()
