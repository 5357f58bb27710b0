"""Identification on the experiment plant: P2 per leg and in the centre-of-mass frame, where the fit holds,
the stage's reduced mass, and the refusals of ``avis identify``."""

import json
import warnings

import numpy as np
import pytest

from avis_mb.app.cli import main
from avis_mb.app.scenarios import EXPERIMENT_PATH
from avis_mb.model.coordinates import AXES, DYNAMIC, STAGE
from avis_mb.model.multibody import AvisModel
from avis_mb.model.parameters import load_parameters, nominal_parameters
from identification.experiment import identify_base, identify_stage, make_plant
from identification.fit import FitWarning, fit_errors, fit_validity
from identification.frf import IdentificationError
from identification.legs import coupling, identify_legs, linearised_plant, true_leg_p2

FS = 9000.0
# entries the ideal plant couples physically (the stage and compliant frame sit above the base's
# centre of mass): x <-> theta_y, y <-> theta_x; every other off-diagonal entry is zero there
PHYSICAL = {(0, 4), (4, 0), (1, 3), (3, 1)}
ZERO_IN_IDEAL = [(i, j) for i in range(6) for j in range(6) if i != j and (i, j) not in PHYSICAL]


@pytest.fixture(scope="module")
def exp_params():
    return load_parameters(EXPERIMENT_PATH)


@pytest.fixture(scope="module")
def legs(exp_params, tmp_path_factory):
    out = tmp_path_factory.mktemp("legs")
    return identify_legs(exp_params, out, period_s=0.25, periods=4)


@pytest.fixture(scope="module")
def rigid_floor(tmp_path_factory):
    """The experiment plant on the prescribed floor: its legs' identification and the linearised reference."""
    params = load_parameters(EXPERIMENT_PATH, {"floor_support.model": "rigid"})
    legs = identify_legs(params, tmp_path_factory.mktemp("legs_rigid"), period_s=0.5, periods=4)
    return legs, true_leg_p2(params, legs.com.f_hz)


@pytest.mark.slow
def test_com_frame_fit_matches_the_linearised_plant_where_it_holds(rigid_floor):
    """On the prescribed floor (the compliant floor's modes, 74-143 Hz, are not in (3.24)), the reference is
    the plant linearised from its own equations (finite differences), not a simulation.

    The fit (5-300 Hz) ends where the parasitic modes begin, on every axis between 350 and 650 Hz
    (the stage guide's mode near 408 Hz on x, the plate's near 638 Hz, the coils' near 940 Hz
    lifting the mass line).  Measured against the reference: within 1 dB / 3 deg from above the
    suspension modes to where the fit holds (coherent lines).  Fit against it: within 1 dB / 6 deg
    over the fitted 5-300 Hz away from the suspension modes (measured 0.59 dB / 4.0 deg), within
    2.5 dB / 35 deg on their peaks, 25-65 Hz (measured 1.85 dB / 30 deg: the coils' masses and the
    lift of their modes are not in (3.24)), and within 3 dB / 33 deg up to where the fit holds
    (the 3 dB that end it are against the measurement).
    """
    legs, (_, com) = rigid_floor
    f = legs.com.f_hz
    model = legs.fit.model(f, FS)
    for i, a in enumerate(AXES):
        v = legs.validity[i]
        assert v["ends"], (a, v)
        assert 350.0 < v["holds_up_to_hz"] < 650.0, (a, v)
        up = f <= v["holds_up_to_hz"]
        coh = legs.com.coherence[:, i, i] >= 0.9
        db, deg = fit_errors(com[:, i, i], legs.com.H[:, i, i])
        sel = coh & up & (f >= v["checked_from_hz"])
        assert db[sel].max() < 1.0 and deg[sel].max() < 3.0, (a, db[sel].max(), deg[sel].max())
        db, deg = fit_errors(com[:, i, i], model[:, i, i])
        peaks = (f >= 25.0) & (f <= 65.0)
        band = (f >= 5.0) & (f <= 300.0) & ~peaks
        assert db[band].max() < 1.0 and deg[band].max() < 6.0, (a, db[band].max(), deg[band].max())
        assert db[peaks].max() < 2.5 and deg[peaks].max() < 35.0, (a, db[peaks].max(), deg[peaks].max())
        sel = (f >= 5.0) & up
        assert db[sel].max() < 3.0 and deg[sel].max() < 33.0, (a, db[sel].max(), deg[sel].max())
    assert np.all(np.diag(legs.fit.rel_residual) < 0.1)


def _plant_modes(params):
    """Frequencies [Hz] of the linearised plant's modes dominated by the plate's and each coil's coordinate."""
    plant = make_plant(params, "experiment")
    A, _ = linearised_plant(plant)
    n = A.shape[0] // 2
    w, V = np.linalg.eig(A)
    up = w.imag > 0
    w, V = w[up], np.abs(V[:n, up])
    V /= np.linalg.norm(V, axis=0)
    return {coord: abs(w[np.argmax(V[coord])]) / (2 * np.pi) for coord in (8, *range(10, 16))}


@pytest.mark.slow  # an identification of the experiment plant; the ideal plant's stays quick
def test_leg_frame_frfs_show_the_coil_and_plate_modes_at_the_plants_frequencies(exp_params, legs):
    """Each leg's own FRF (its voltage to its base accelerometer) peaks at its coil's mode, and the
    vertical legs' at the plate's, within 2 % of the eigenfrequencies of the plant linearised from its
    equations (measured: coils 0.2 %, plate 0.4 %, at the 2 Hz line spacing); the peak stands out of
    the band around it (a mode, not a ripple)."""
    modes = _plant_modes(exp_params)
    f, H = legs.local.f_hz, np.abs(legs.local.H)
    checks = [(10 + j, j) for j in range(6)] + [(8, j) for j in range(3)]  # coils; the plate on the vertical legs
    for coord, leg in checks:
        f_mode = modes[coord]
        assert 500.0 < f_mode < 1200.0, (coord, f_mode)
        win = (f > 0.9 * f_mode) & (f < 1.1 * f_mode)
        h = H[win, leg, leg]
        f_peak = f[win][np.argmax(h)]
        assert abs(f_peak / f_mode - 1) < 0.02, (coord, leg, f_peak, f_mode)
        assert h.max() > 1.3 * np.median(h), (coord, leg)


@pytest.mark.slow
def test_local_frame_is_coupled_and_the_com_frame_keeps_what_the_nominal_transforms_miss(legs, tmp_path):
    """Leg to leg the FRF is strongly coupled (geometry); in the CoM frame the entries that are zero on
    the ideal plant stay nonzero (mounting errors, the base's centre of mass off its nominal place),
    while on the ideal plant they are at the noise level."""
    f = legs.com.f_hz
    band = (f >= 60.0) & (f <= 500.0)
    local = np.median(coupling(legs.local.H)[band], axis=0)
    off = ~np.eye(6, dtype=bool)
    assert local[off].max() > 0.2
    com = np.median(coupling(legs.com.H)[band], axis=0)
    exp_zero = np.array([com[i, j] for i, j in ZERO_IN_IDEAL])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        _, ideal = identify_base(nominal_parameters(), tmp_path)
    fi = ideal.f_hz
    ci = np.median(coupling(ideal.H)[(fi >= 60.0) & (fi <= 500.0)], axis=0)
    ideal_zero = np.array([ci[i, j] for i, j in ZERO_IN_IDEAL])
    assert ideal_zero.max() < 1e-3 and np.median(ideal_zero) < 2e-4, ideal_zero
    assert np.median(exp_zero) > 1e-3 and np.median(exp_zero) > 10 * np.median(ideal_zero), (exp_zero, ideal_zero)
    for i, j in PHYSICAL:  # the physical pairs on both
        assert ci[i, j] > 0.02 and com[i, j] > 0.02


@pytest.mark.slow
def test_stage_fit_on_the_floating_base_is_the_reduced_mass(exp_params, tmp_path):
    """The encoder sees the relative motion: m_eq k_f,m is 1 / (M^-1)_mm of the plant's mass matrix
    (0.16779 kg, about m_m M / (m_m + M) = 0.16785 kg) within 0.15 %, and not the stage's 0.1689 kg.
    With the guide made stiff (10 kg at 2 kHz: its compliance lifts the mass line by 0.04 % at 300 Hz);
    on the plant as it is, the guide's 400 Hz mode lifts the fitted mass by several per cent."""
    stiff = load_parameters(EXPERIMENT_PATH, {"stage_guide.mass": 10.0, "stage_guide.frequency_hz": 2000.0})
    fit, _ = identify_stage(stiff, tmp_path / "stiff", plant="experiment")
    soft, _ = identify_stage(exp_params, tmp_path / "soft", plant="experiment")
    kf = exp_params.stage.force_constant
    mass = AvisModel(exp_params).mass_matrix(np.zeros(14))[np.ix_(DYNAMIC, DYNAMIC)]
    k = list(np.arange(14)[DYNAMIC]).index(STAGE)
    m_rel = 1.0 / np.linalg.inv(mass)[k, k]
    m_m = exp_params.stage.body.mass
    m_other = exp_params.base.mass + exp_params.compliant.body.mass
    assert m_rel == pytest.approx(m_m * m_other / (m_m + m_other), rel=1e-3)
    assert fit.m_eq * kf == pytest.approx(m_rel, rel=1.5e-3)
    assert abs(fit.m_eq * kf / m_m - 1) > 4e-3  # the stage's own mass is 0.65 % away
    assert soft.m_eq * kf > 1.02 * m_rel


def test_fit_validity_ends_on_a_run_of_misfits_in_the_coherent_band():
    f = np.arange(10.0, 2001.0, 10.0)
    H = np.ones(f.size, dtype=complex)
    model = H * np.exp(1j * np.radians(40.0) * (f > 1000.0))  # 40 deg off above 1 kHz
    model[50] *= 2.0  # one line 6 dB off at 510 Hz does not end it
    coh = np.ones(f.size)
    coh[(f > 1000.0) & (f < 1100.0)] = 0.5  # not coherent: not judged
    v = fit_validity(f, H, model, coh, f_from_hz=100.0)
    assert v["ends"] and v["cause"] == "phase"
    assert v["first_failure_hz"] == 1100.0 and v["holds_up_to_hz"] == 1000.0
    assert v["max_db"] == pytest.approx(20 * np.log10(2.0))
    v = fit_validity(f, H, H, coh, f_from_hz=100.0)
    assert not v["ends"] and v["holds_up_to_hz"] == 2000.0


def _run(capsys, *args):
    code = main(["identify", *map(str, args)])
    return code, capsys.readouterr()


@pytest.mark.slow
def test_identify_refuses_excitation_above_the_amplifiers_limit(tmp_path, capsys):
    code, out = _run(capsys, "--plant", "experiment", "--base-amplitude", 12, "--out", tmp_path / "a")
    assert code == 2 and "--base-amplitude = 12 exceeds the amplifier's limit vcm.voltage_limit = 10" in out.err
    code, out = _run(capsys, "--path", "stage", "--stage-amplitude", 3, "--out", tmp_path / "b")
    assert code == 2 and "--stage-amplitude = 3 exceeds the amplifier's limit stage.current_limit = 2" in out.err
    with pytest.raises(IdentificationError, match="base excitation peak = 10.5 exceeds"):
        from identification.experiment import run_excitation

        run_excitation(nominal_parameters(), tmp_path / "c.h5", base=np.full((10, 6), 10.5))


def test_identify_refuses_a_non_empty_out_for_both_plants(tmp_path, capsys):
    (tmp_path / "old.txt").write_text("an earlier run")
    for plant in ("ideal", "experiment"):
        code, out = _run(capsys, "--plant", plant, "--out", tmp_path)
        assert code == 2 and f"--out {tmp_path} is not an empty folder" in out.err, out.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.txt"]


@pytest.mark.slow
def test_identify_writes_no_parameter_files_from_a_poor_fit_unless_forced(tmp_path, capsys):
    code, out = _run(capsys, "--path", "stage", "--max-residual", 0.001, "--out", tmp_path / "poor")
    assert code == 2 and "poor fit, parameter files not written (stage fit relative residual" in out.err
    assert "--force" in out.err
    assert not (tmp_path / "poor" / "identified.toml").exists()
    report = json.loads((tmp_path / "poor" / "identification.json").read_text())
    assert report["poor_fits"] and report["parameter_files_written"] is False
    code, out = _run(capsys, "--path", "stage", "--max-residual", 0.001, "--force", "--out", tmp_path / "forced")
    assert code == 0 and "poor fit (--force)" in out.out
    assert (tmp_path / "forced" / "identified.toml").exists()


@pytest.mark.slow
def test_identify_experiment_cli_writes_its_figures_and_files(tmp_path, capsys):
    from identification.experiment import load_p2_base

    code, out = _run(capsys, "--plant", "experiment", "--path", "base", "--period", 0.5, "--periods", 4,
                     "--out", tmp_path)
    assert code == 0, out.err
    assert "fit holds" in out.out and "wall time" in out.out
    for name in ("fig5_2_leg_frf.png", "fig5_3_base_frf.png", "coherence_legs.png", "p2_base.toml",
                 "identification.json"):
        assert (tmp_path / name).stat().st_size > 100, name
    identified = load_parameters(tmp_path / "identified.toml")  # extends the experiment plant's file
    assert identified.raw.get("legs") is not None
    M, D, K, modes = load_p2_base(tmp_path / "p2_base.toml")
    assert M.shape == (6, 6) and 2 in modes  # the compliant frame's mode on z
    report = json.loads((tmp_path / "identification.json").read_text())
    assert set(report["base"]["axes"]) == set(AXES)
    assert all(350 < report["base"]["axes"][a]["holds_up_to_hz"] < 650 for a in AXES)  # the parasitic modes
