"""Real-time factor of the closed loop per scenario on both plants, the controller's and the plants' per-sample costs.

Real-time factor = simulated seconds per wall second of the whole loop (plant
with RK4, sensors, controller, logging) on one core at 9 kHz, on the ideal
plant and on the experiment plant (compiled backend); the controller alone is
timed on recorded-like measurements (median per sample).  Then each plant
alone: per-sample cost of ``step`` (median) and of a sample behind
``SimulatedIO`` (sensors, noise, ADC and DAC rings; mean), the experiment plant
on both backends, and the accuracy of 1, 2 and 4 RK4 steps per sample against
32 over 0.2 s of white-noise voltages.  Targets: the closed loop at least 5x
faster than real time on the ideal plant and at least 1x on the experiment
plant, the controller under 20 us.

    python scripts/bench_sim.py [--duration 2] [--no-closed-loop]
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
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per scenario (default 2)")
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
        for name in SCENARIOS:
            start = dict(adapt_start_s=min(1.0, args.duration / 2)) if name == "adaptive" else {}  # within the run
            rtf = {plant: max(simulate(SimulationConfig(scenario=name, duration=args.duration, plant=plant, **start),
                                       Path(tmp) / f"{name}-{plant}-{i}", progress=False)["real_time_factor"]
                              for i in range(args.repeat)) for plant in ("ideal", "experiment")}
            ctrl = build_controller(SimulationConfig(scenario=name))  # as the scenario builds it
            r = np.array(ctrl.reference.at(meas.time))
            rows.append((name, rtf["ideal"], rtf["experiment"], median_us(lambda: ctrl.step(meas, r), args.calls)))
    aba = _aba_us(args.calls)  # one bare Pinocchio forward-dynamics call from Python, timed in the same run
    print(f"Closed loop at 9 kHz, {args.duration:g} s per scenario (best of {args.repeat}), one core; one pin.aba "
          f"call of the model from Python: {aba:.2f} us (median of {args.calls})\n")
    print("| scenario | real-time factor, ideal plant | closed loop [us/sample], ideal | ratio to pin.aba | "
          "real-time factor, experiment plant | controller alone [us/sample] |")
    print("| --- | --- | --- | --- | --- | --- |")
    fs = nominal_fs_hz()
    for name, rtf_i, rtf_e, us in rows:
        per_sample = 1e6 / (rtf_i * fs)
        print(f"| {name} | {rtf_i:.2f} | {per_sample:.1f} | {per_sample / aba:.2f} | {rtf_e:.2f} | {us:.1f} |")
    core = [r for r in rows if r[0] != "adaptive"]  # the targets are the closed-loop scenarios
    worst_i, worst_e = min(r[1] for r in core), min(r[2] for r in rows)
    print(f"\ntargets (passive ... fb+ff-extended): closed loop >= 5x real time on the ideal plant "
          f"({'met' if worst_i >= 5 else 'NOT met'}: slowest {worst_i:.2f}x); every scenario >= 1x on the experiment "
          f"plant ({'met' if worst_e >= 1 else 'NOT met'}: slowest {worst_e:.2f}x); controller < 20 us "
          f"({'met' if max(r[3] for r in core) < 20 else 'NOT met'}); 9 kHz budget 111 us.  adaptive adds the stage "
          "and base adaptation (132 + 3 parameters) every sample.\n")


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
