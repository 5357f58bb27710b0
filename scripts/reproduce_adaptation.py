"""Stage feedforward adaptation (thesis 4.3): figure 4.7, the stage error before/after, final errors.

Runs the ``adaptive`` scenario (stage feedforward from 10 % of nominal, adapted
from ``--start`` on) and writes into ``--out``:
``fig4_7_stage_parameters.png`` (parameters normalised to the plant's true
values over time), ``fig4_8_stage_error_adaptation.png`` (stage error over time
with the adaptation start marked), ``final_errors.md`` and the run's log.

    python scripts/reproduce_adaptation.py --out out/adaptation [--duration 20] [--plant-param stage.mass=0.22]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avis_mb.cli import _changes  # noqa: E402
from avis_mb.parameters import nominal_parameters  # noqa: E402
from avis_mb.runlog import read_log  # noqa: E402
from avis_mb.scenarios import SimulationConfig, simulate  # noqa: E402
from controllers.feedforward import StageFeedforward  # noqa: E402

NAMES = ("m_eq", "m_eq d/m", "m_eq k/m")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/adaptation"))
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--start", type=float, default=2.0, help="adaptation start [s]")
    parser.add_argument("--fraction", type=float, default=0.1, help="initial parameters / nominal")
    parser.add_argument("--plant-param", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    plant = nominal_parameters().with_values(_changes(args.plant_param)) if args.plant_param else nominal_parameters()
    cfg = SimulationConfig(scenario="adaptive", duration=args.duration, adapt_start_s=args.start,
                           adapt_fraction=args.fraction)
    summary = simulate(cfg, args.out, plant_params=plant, progress=not args.quiet)
    log = read_log(args.out / "run.h5")
    true = StageFeedforward(plant).theta
    ratio = log["stage_theta"] / true
    t = log["t"]
    fig, ax = plt.subplots(figsize=(9, 5))
    for i, name in enumerate(NAMES):
        ax.plot(t, ratio[:, i], label=name)
    ax.axvline(args.start, color="grey", ls=":", label="adaptation on")
    ax.axhline(1.0, color="k", lw=0.5)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("estimate / plant's true value")
    ax.set_title("Stage feedforward parameters during adaptation (fig. 4.7)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "fig4_7_stage_parameters.png", dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    ax.plot(t, log["stage_error"] * 1e9, lw=0.6)
    ax.axvline(args.start, color="grey", ls=":", label="adaptation on")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("stage error r - dx_m [nm]")
    ax.set_title("Stage error before and after adaptation (fig. 4.8)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out / "fig4_8_stage_error_adaptation.png", dpi=110)
    plt.close(fig)
    fs = 9000.0
    before = slice(int(max(args.start - 1.0, 0.5) * fs), int(args.start * fs))
    after = slice(len(t) - int(1.0 * fs), len(t))
    lines = ["| parameter | true | final | error |", "| --- | --- | --- | --- |"]
    for i, name in enumerate(NAMES):
        lines.append(f"| {name} | {true[i]:.5g} | {log['stage_theta'][-1, i]:.5g} | {100 * (ratio[-1, i] - 1):+.2f} % |")
    err_b = np.max(np.abs(log["stage_error"][before])) * 1e9
    err_a = np.max(np.abs(log["stage_error"][after])) * 1e9
    text = "\n".join(lines) + f"\n\nstage error max: {err_b:.1f} nm in the second before adaptation, " \
                              f"{err_a:.1f} nm in the last second\n"
    if summary.get("adaptation_frozen"):
        text += f"\nadaptation frozen: {summary['adaptation_frozen']}\n"
    (args.out / "final_errors.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
