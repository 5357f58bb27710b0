"""Base feedforward adaptation: the filtered-error model against the simulated plant, and in the loop."""

import numpy as np
import pytest
import scipy.signal as sig

from avis_mb.analysis import harmonic_psd
from avis_mb.interface import Command
from avis_mb.plant import Plant
from avis_mb.runlog import read_log
from avis_mb.scenarios import SimulationConfig, simulate
from avis_mb.sim_io import SimulatedIO
from controllers.base_adaptation import BaseAdaptation
from controllers.feedforward import thesis_W

FS = 9000.0


def test_filtered_error_model_matches_the_simulated_plant(model, rng):
    """N V(k - 2.5) = N P2_hat^-1 a_i on the nonlinear plant with its VCMs, ZOH and I/O delays.

    P2_hat is the thesis's base-only (3.24); the z axis is left out: the 156 Hz compliant mode,
    which P2_hat does not have, sits inside the 5-500 Hz band there.
    """
    plant = Plant(model, FS)
    plant.static_equilibrium()
    io = SimulatedIO(plant, None, noise=False)
    io.activate()
    W = thesis_W(model.params)
    ba = BaseAdaptation(model, W, np.abs(W))
    n = int(2 * FS)
    volts = sig.sosfilt(sig.butter(2, [5, 300], btype="band", fs=FS, output="sos"), rng.normal(size=(n, 6)), axis=0)
    cmd = Command()
    n_fb, p2_inv = np.zeros((n, 6)), np.zeros((n, 6))
    for k in range(n):
        meas = io.read()
        cmd.base_voltage[:] = volts[k]
        ba.step(meas.base_acc, volts[k], np.zeros(22), adapt=False)
        n_fb[k] = ba._nfb
        p2_inv[k] = n_fb[k] - ba.last_error
        io.write(cmd)
    s = slice(n // 4, n)
    err = np.linalg.norm(n_fb[s] - p2_inv[s], axis=0) / np.linalg.norm(n_fb[s], axis=0)
    assert np.all(err[[0, 1, 3, 4, 5]] < 0.05), err
    assert err[2] > 0.1  # the compliant mode really is outside the model (so the check can fail)


def _x_harmonics(log, seconds):
    a = log["a_i_true"][-int(seconds * FS):, 0]
    return harmonic_psd(a, FS, 6.25)[0]


def test_base_adaptation_from_ten_percent_reduces_the_stage_harmonics(tmp_path):
    """Four seconds: W adapted from 10 % of nominal against the exact W (the stage adapts in both)."""
    common = dict(scenario="adaptive", duration=4.0, adapt_start_s=1.0)
    simulate(SimulationConfig(**common), tmp_path / "adapted", progress=False)
    simulate(SimulationConfig(**common, adapt_base=False, adapt_fraction=1.0), tmp_path / "exact", progress=False)
    log = read_log(tmp_path / "adapted" / "run.h5")
    ef = log["e_filt_base"]
    assert np.isfinite(ef[int(FS):]).all()
    h_adapted = _x_harmonics(log, 1.5)
    h_exact = _x_harmonics(read_log(tmp_path / "exact" / "run.h5"), 1.5)
    assert h_adapted[1] < 5 * h_exact[1]
    # the filtered error (band-limited to 5-500 Hz by N) drops as the gains converge: its power in
    # the last second against the 0.4 s before the adaptation starts, on the axes the stage drives
    before, last = ef[int(0.6 * FS):int(1.0 * FS)], ef[-int(FS):]
    assert np.all(np.mean(last[:, :2] ** 2, axis=0) < 0.2 * np.mean(before[:, :2] ** 2, axis=0))
