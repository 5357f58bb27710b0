"""The stage adaptation's switch-on: the plain filtered error (3.46) against the modified one, per seed.

Runs the ``adaptive`` scenario (stage feedforward and base W from 10 % of nominal,
adapted from 1 s on, defaults otherwise) twice per seed: with the stage adaptation
judged by the plain filtered error of (3.46), N [P2_hat^-1 e + I_fb], which reflects
the parameters in use when the encoder was read, and by the modified one,
N [P2_hat^-1 e + I_fb + I_ff] - (N psi)^T theta, the error of the current parameters
(the default, see :mod:`controllers.stage_adaptation`).  A seed's floor does not depend on the run's
length (:class:`avis_mb.sim.disturbances.FloorStream`): these are the first seconds of the 40 s runs of
``scripts/adaptation_montecarlo.py``.

Per seed and form the table gives the stage error's maximum |r - x_m| in the 0.5 s before
switch-on and after it (with its time), the lowest m_eq / true and the highest m_eq k/m / true
in the first 0.2 s after switch-on, and, for runs long enough, the largest deviation
max_j |theta_j / true_j - 1| at 30 s and the time from which it stays within 1 %, 0.5 % and
0.2 % to the end of the run ("-": not by the end).

It writes into ``--out``: ``stage_switch_on.png`` (the first seed: m_eq / true, m_eq k/m / true
and the stage error from 50 ms before to 250 ms after switch-on for both forms, and for the
plain form the error it is judged by, N [psi^T (theta_true - theta_used)], against the error of
its current parameters, (N psi)^T (theta_true - theta_hat), both rebuilt from the log),
``stage_switch_on.md`` and ``stage_switch_on.csv`` (the table), and the runs under
``seed_NNN/<form>/``.

    python scripts/stage_switch_on.py --out out/stage_switch_on [--seeds 8 --first-seed 0 --duration 40]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

from avis_mb.app.scenarios import SimulationConfig, simulate  # noqa: E402
from avis_mb.io.runlog import read_log  # noqa: E402
from avis_mb.model.delays import IoDelays  # noqa: E402
from avis_mb.model.parameters import nominal_parameters  # noqa: E402
from controllers.feedforward import StageFeedforward  # noqa: E402
from controllers.stage_adaptation import noise_shaping_tf  # noqa: E402

FORMS = ("plain", "modified")
COLOURS = {"plain": "tab:red", "modified": "tab:blue"}
LABELS = {"plain": "plain filtered error (3.46)", "modified": "modified filtered error (default)"}
BANDS = (0.01, 0.005, 0.002)
START_S = 1.0
PRE_S = 0.5  # the window before switch-on (the stroke is faded in over 0.32 s)


def run(seed: int, form: str, duration: float, out: Path) -> dict:
    """One adaptive run with the stage adaptation's error ``form``; its log read back.

    Parameters
    ----------
    seed : int
        Floor and sensor-noise seed.
    form : str
        "plain" or "modified".
    duration : float
        Simulated time [s].
    out : Path
        Folder of the run (``run.h5``, ``summary.json``).

    Returns
    -------
    dict
        The log's channels (:func:`avis_mb.io.runlog.read_log`).
    """
    config = SimulationConfig(scenario="adaptive", duration=duration, seed=seed, adapt_start_s=START_S,
                              extra={"stage_error": form})
    simulate(config, out, progress=False)
    return read_log(out / "run.h5")


def figures(log: dict, true: np.ndarray) -> dict:
    """The switch-on figures of one run.

    Parameters
    ----------
    log : dict
        The run's channels.
    true : ndarray, shape (3,)
        The plant's true theta [A s^2/m, A s/m, A/m].

    Returns
    -------
    dict
        ``pre_um``, ``post_um`` (stage error maxima before and after switch-on [um]), ``t_post_s``
        (time of the latter [s]), ``m_min``, ``k_max`` (extremes of m_eq / true and m_eq k/m / true in the
        first 0.2 s after switch-on), ``dev_30s`` (max_j |theta_j / true_j - 1| at 30 s, NaN for a shorter
        run) and ``within_<band>_s`` per band of :data:`BANDS` (the time from which the deviation stays
        within the band to the end, NaN when it does not end there).
    """
    t, e = log["t"], np.abs(log["stage_error"])
    ratio = log["stage_theta"] / true
    on = t >= START_S
    first = on & (t < START_S + 0.2)
    dev = np.max(np.abs(ratio - 1), axis=1)
    k_post = int(np.argmax(np.where(on, e, -1.0)))
    res = {"pre_um": 1e6 * e[(t >= START_S - PRE_S) & ~on].max(), "post_um": 1e6 * e[k_post], "t_post_s": t[k_post],
           "m_min": ratio[first, 0].min(), "k_max": ratio[first, 2].max(),
           "dev_30s": dev[np.searchsorted(t, 30.0) - 1] if t[-1] >= 30.0 else np.nan}
    for band in BANDS:
        outside = np.nonzero(dev > band)[0]
        res[f"within_{band:g}_s"] = (np.nan if len(outside) and outside[-1] == len(t) - 1
                                     else t[outside[-1] + 1] if len(outside) else t[0])
    return res


def judged_errors(log: dict, true: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """The plain form's innovation and the error of the law's current parameters, rebuilt from the log.

    psi = [r'', r', r] at the time the encoder was read (the logged reference ``adc`` samples earlier),
    theta_used the logged theta ``adc + dac`` samples earlier, theta_hat the one before this sample's
    update (one sample earlier); N the stage's noise-shaping band-pass (bilinear, as the law's).

    Parameters
    ----------
    log : dict
        The run's channels.
    true : ndarray, shape (3,)
        The plant's true theta.
    fs : float
        Sample rate [Hz].

    Returns
    -------
    plain : ndarray
        N [psi^T (theta_true - theta_used)] [A], what the plain form is judged by.
    current : ndarray
        (N psi)^T (theta_true - theta_hat) [A], the error of the law's current parameters.
    """
    delays = IoDelays.from_params(nominal_parameters())
    r, theta = log["r"], log["stage_theta"]
    psi = np.roll(r[:, [2, 1, 0]], delays.adc_samples, axis=0)
    psi[:delays.adc_samples] = 0.0
    used = np.roll(theta, delays.transport_samples, axis=0)
    used[:delays.transport_samples] = theta[0]
    now = np.roll(theta, 1, axis=0)
    now[0] = theta[0]
    b, a = signal.bilinear(*noise_shaping_tf(), fs)
    plain = signal.lfilter(b, a, np.einsum("ij,ij->i", psi, true - used))
    current = np.einsum("ij,ij->i", signal.lfilter(b, a, psi, axis=0), true - now)
    return plain, current


def _dip(log: dict, true: np.ndarray) -> tuple[float, float, float]:
    """When m_eq / true first falls below 1 % after switch-on, when it last is, and when it is back above its
    start value [ms after switch-on] (NaN where it does not)."""
    t = log["t"]
    ratio = log["stage_theta"][:, 0] / true[0]
    on = t >= START_S
    low = np.flatnonzero(on & (ratio < 0.01))
    if not len(low):
        return (np.nan, np.nan, np.nan)
    back = np.flatnonzero(on & (t > t[low[-1]]) & (ratio >= ratio[0]))
    ms = [1e3 * (t[low[0]] - START_S), 1e3 * (t[low[-1]] - START_S)]
    return (ms[0], ms[1], 1e3 * (t[back[0]] - START_S) if len(back) else np.nan)


def plot(logs: dict[str, dict], true: np.ndarray, seed: int, path: Path) -> None:
    """The switch-on figure of one seed, both forms.

    Parameters
    ----------
    logs : dict
        Form -> the run's channels.
    true : ndarray, shape (3,)
        The plant's true theta.
    seed : int
        For the title.
    path : Path
        The PNG.
    """
    fig, axes = plt.subplots(4, 1, figsize=(9, 13))
    window = (START_S - 0.05, START_S + 0.25)
    for form, log in logs.items():
        t = log["t"]
        sel = (t >= window[0]) & (t <= window[1])
        ratio = log["stage_theta"] / true
        c = COLOURS[form]
        axes[0].plot(1e3 * (t[sel] - START_S), ratio[sel, 0], color=c, label=LABELS[form])
        axes[1].plot(1e3 * (t[sel] - START_S), ratio[sel, 2], color=c, label=LABELS[form])
        axes[2].plot(1e3 * (t[sel] - START_S), 1e6 * log["stage_error"][sel], color=c, lw=0.9, label=LABELS[form])
    log = logs["modified"]
    t = log["t"]
    pre = 1e6 * np.abs(log["stage_error"][(t >= START_S - PRE_S) & (t < START_S)]).max()
    for s in (1, -1):
        axes[2].axhline(s * pre, color="k", ls="--", lw=0.8, label=f"max |error| in the {PRE_S:g} s before: "
                                                                      f"{pre:.2f} um" if s > 0 else None)
    fs = 1.0 / (t[1] - t[0])
    plain, current = judged_errors(logs["plain"], true, fs)
    t = logs["plain"]["t"]
    zoom = (-2.0, 30.0)  # [ms]
    sel = (t >= START_S + 1e-3 * zoom[0]) & (t <= START_S + 1e-3 * zoom[1])
    axes[3].plot(1e3 * (t[sel] - START_S), 1e3 * plain[sel], color="tab:red",
                 label="plain form's innovation: N[psi^T (theta_true - theta in use then)]")
    axes[3].plot(1e3 * (t[sel] - START_S), 1e3 * current[sel], color="tab:red", ls=":",
                 label="error of its current parameters: (N psi)^T (theta_true - theta_hat)")
    axes[3].axhline(0.0, color="0.6", lw=0.6)
    for ax in axes[:3]:
        ax.set_xlim(1e3 * (window[0] - START_S), 1e3 * (window[1] - START_S))
    axes[3].set_xlim(*zoom)
    dip = _dip(logs["modified"], true)
    f0 = SimulationConfig().frequency_hz
    axes[0].annotate(f"both forms: m_eq drops to its bound 0 within {dip[0]:.1f} ms of switch-on (modified: at 0 "
                     f"until {dip[1]:.0f} ms,\nback above its start value at {dip[2]:.0f} ms). At the reference's "
                     f"fundamental r'' = -(2 pi {f0:g} Hz)$^2$ r,\nso the regressors of m_eq (r'') and k_eq (r) are "
                     f"collinear: the first samples fix only\nk_eq - (2 pi {f0:g} Hz)$^2$ m_eq, and the diagonal P0 splits "
                     "the correction between them",
                     xy=(0.5 * (dip[0] + dip[1]), 0.0), xytext=(8.0, 3.0), fontsize=8, color="0.15",
                     arrowprops=dict(arrowstyle="->", color="0.3"), va="top")
    axes[0].set_ylim(-0.1, max(3.1, axes[0].get_ylim()[1]))  # room for the note above the curves
    for ax in axes:
        ax.axvline(0.0, color="0.4", lw=0.8)
        ax.grid(alpha=0.3)
    for ax in axes[1:]:
        ax.legend(fontsize=8, loc="best")
    axes[0].legend(fontsize=8, loc="center left")
    axes[0].set_ylabel("m_eq estimate / true [1]")
    axes[1].set_ylabel("k_eq estimate / true [1]")
    axes[2].set_ylabel("stage error r - x_m [um]")
    axes[3].set_ylabel("plain form's filtered\nerrors, rebuilt [mA]")
    axes[0].set_title("m_eq = m / k_f: stage mass over the VCM's force constant (the gain on r''), estimate over "
                      "the plant's", fontsize=9)
    axes[1].set_title("k_eq = m_eq k/m = k / k_f: flexure stiffness over the force constant (the gain on r), "
                      "estimate over the plant's", fontsize=9)
    axes[2].set_title("stage error: the reference minus the stage's displacement on the base", fontsize=9)
    for ax in axes:
        ax.set_xlabel(f"time after the adaptation's switch-on at {START_S:g} s [ms]", fontsize=8)
    post = {form: np.abs(1e6 * log["stage_error"][log["t"] >= START_S]).max() for form, log in logs.items()}
    fig.suptitle(f"Stage adaptation switch-on, adaptive scenario, seed {seed}; both forms start at "
                 f"{logs['modified']['stage_theta'][0, 0] / true[0]:.2g} of the true parameters\n"
                 f"plain form: m_eq overshoots the truth, the largest stage error after switch-on is "
                 f"{post['plain'] / pre:.2g}x that before; modified: {post['modified'] / pre:.2g}x, no overshoot\n"
                 "(before switch-on the two runs are the same: their curves coincide, the modified one drawn on top)",
                 fontsize=10)
    axes[3].set_title("why (zoom): the plain form's innovation keeps showing the old parameters' error for ~9 ms\n"
                      "after its own updates have cancelled it (<1 ms), so the law keeps pushing and overshoots",
                      fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(v: float, spec: str) -> str:
    return "-" if v != v else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/stage_switch_on"),
                        help="output folder (default out/stage_switch_on)")
    parser.add_argument("--seeds", type=int, default=1, help="number of seeds (default 1)")
    parser.add_argument("--first-seed", type=int, default=11, help="first seed (default 11), the figure's")
    parser.add_argument("--duration", type=float, default=1.3, help="simulated time per run [s] (default 1.3)")
    parser.add_argument("--quiet", action="store_true", help="no line per run on standard error (default: one per run)")
    args = parser.parse_args(argv)
    if args.seeds < 1 or not args.duration > START_S + 0.2:
        parser.error(f"--seeds must be >= 1 and --duration > {START_S + 0.2:g} s")
    args.out.mkdir(parents=True, exist_ok=True)
    true = StageFeedforward(nominal_parameters()).theta
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        logs = {}
        for form in FORMS:
            logs[form] = run(seed, form, args.duration, args.out / f"seed_{seed:03d}" / form)
            rows.append({"seed": seed, "form": form, **figures(logs[form], true)})
            if not args.quiet:
                r = rows[-1]
                print(f"seed {seed:3d} {form:8s}: stage error {r['pre_um']:.2f} um before, {r['post_um']:.2f} um "
                      f"after switch-on", file=sys.stderr)
        if seed == args.first_seed:
            plot(logs, true, seed, args.out / "stage_switch_on.png")
    keys = list(rows[0])
    with open(args.out / "stage_switch_on.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    head = ("| seed | form | max error before [um] | max error after [um] | at [s] | after / before | min m_eq/true "
            "| max k/true | dev at 30 s [%] | " + " | ".join(f"within {100 * b:g} % from [s]" for b in BANDS) + " |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        lines.append(f"| {r['seed']} | {r['form']} | {r['pre_um']:.3f} | {r['post_um']:.3f} | {r['t_post_s']:.4f} | "
                     f"{r['post_um'] / r['pre_um']:.3f} | {r['m_min']:.3f} | {r['k_max']:.3f} | "
                     f"{_fmt(100 * r['dev_30s'], '.3f')} | "
                     + " | ".join(_fmt(r[f'within_{b:g}_s'], '.2f') for b in BANDS) + " |")
    table = "\n".join(lines)
    (args.out / "stage_switch_on.md").write_text(table + "\n")
    print(table)
    for form in FORMS:
        sel = [r for r in rows if r["form"] == form]
        worst = max(r["post_um"] / r["pre_um"] for r in sel)
        print(f"{form}: max error after / before switch-on, worst of {len(sel)} seeds: {worst:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
