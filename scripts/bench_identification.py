"""Time to estimate the base's 6x6 FRF from 60 s of 9 kHz data and to fit it; target under 30 s.

Six experiments of 10 s (one band-limited noise per VCM, 2-1000 Hz, sensor noise on)
are simulated first (not timed), then H1 (Welch, Hann, 1 Hz resolution, stacked
experiments) and the fit of (3.24)-(3.26) are timed.

    python scripts/bench_identification.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from avis_mb.model.parameters import nominal_parameters
from avis_mb.io.runlog import read_log
from identification.excitation import band_noise
from identification.experiment import AXES, run_excitation, true_base_p2
from identification.fit import FitWarning, fit_base
from identification.frf import h1, signals_from_log


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="simulated seconds per experiment, six experiments (default 10)")
    args = parser.parse_args()
    p = nominal_parameters()
    fs = p.io.fs_hz
    n = int(args.seconds * fs)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        logs = []
        for j in range(6):
            u = np.zeros((n, 6))
            u[:, j] = band_noise(n, 2.0, 1000.0, 1.0, fs, seed=j)
            logs.append(read_log(run_excitation(p, Path(tmp) / f"{j}.h5", base=u, seed=j)))
        t_sim = time.perf_counter() - t0
        t0 = time.perf_counter()
        experiments = [(signals_from_log(log, "u_base"), signals_from_log(log, "a_i_meas")) for log in logs]
        frf = h1(experiments, fs, resolution_hz=1.0, inputs=tuple(f"u_base[{a}]" for a in AXES))
        t_frf = time.perf_counter() - t0
        t0 = time.perf_counter()
        with warnings.catch_warnings(record=True):
            warnings.simplefilter("always", FitWarning)
            fit = fit_base(frf, fs, p.vcm.force_constant, p.vcm.inductance, p.vcm.resistance)
        t_fit = time.perf_counter() - t0
    band = (frf.f_hz >= 5) & (frf.f_hz <= 500)
    model, true = fit.model(frf.f_hz[band], fs), true_base_p2(p, frf.f_hz[band])
    err = [np.max(np.abs(20 * np.log10(np.abs(model[:, i, i] / true[:, i, i])))) for i in range(6)]
    total = 6 * args.seconds
    print(f"6x6 FRF from {total:g} s of {fs:g} Hz data ({6 * n} samples of 6 inputs and 6 outputs)\n")
    print("| step | seconds |")
    print("| --- | --- |")
    print(f"| simulate the six experiments (not counted) | {t_sim:.1f} |")
    print(f"| H1 estimate, 6x6, 1 Hz resolution | {t_frf:.2f} |")
    print(f"| fit (3.24)-(3.26), 7 delays | {t_fit:.2f} |")
    print(f"\nestimate + fit {t_frf + t_fit:.2f} s (target < 30 s: {'met' if t_frf + t_fit < 30 else 'NOT met'}); "
          f"delay {fit.delay_samples} samples; fit vs linearised model, max dB 5-500 Hz: "
          + ", ".join(f"{a} {e:.2f}" for a, e in zip(AXES, err)))


if __name__ == "__main__":
    main()
