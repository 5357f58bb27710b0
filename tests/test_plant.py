"""The simulated plant: rest, VCM electrical dynamics, step size, limits, and the linearisation."""

import numpy as np
import pytest
import scipy.linalg as sla

from avis_mb import AvisModel
from avis_mb.sim.plant import Plant

FS = 9000.0


@pytest.fixture
def plant(model):
    p = Plant(model, FS)
    p.static_equilibrium()
    return p


def test_static_equilibrium_stays_at_rest(plant):
    x0 = plant.x.copy()
    for _ in range(900):
        plant.step(np.zeros(6), 0.0)
    assert np.max(np.abs(plant.acceleration())) < 1e-11
    assert np.max(np.abs(plant.x - x0)) < 1e-15 + 1e-12 * np.max(np.abs(x0))
    assert x0[2] < 0  # gravity sags the base


def test_vcm_current_is_a_first_order_lag(plant, params):
    """L di/dt + R i = V: i(t) = V/R (1 - exp(-t R / L)) for a held voltage."""
    volts = np.array([1.0, -2.0, 0.5, 0.3, -0.7, 0.2])
    n = 9
    for _ in range(n):
        plant.step(volts, 0.0)
    t = n / FS
    R, L = params.vcm.resistance, params.vcm.inductance
    expected = volts / R * (1 - np.exp(-t * R / L))
    # RK4 at h R / L = 0.11 has a local error (h R / L)^5 / 120 ~ 1.4e-7 per step
    assert np.max(np.abs(plant.x[16:] - expected)) < 1e-6 * np.max(np.abs(expected))


def test_one_step_per_sample_agrees_with_a_finer_step(model, rng):
    coarse, fine = Plant(model, FS, substeps=1), Plant(model, FS, substeps=32)
    for p in (coarse, fine):
        q_eq = p.static_equilibrium()
    for _ in range(1800):
        volts = rng.normal(size=6)
        current = rng.normal() * 0.1
        coarse.step(volts, current)
        fine.step(volts, current)
    dq = coarse.x[:8] - fine.x[:8]
    motion = np.max(np.abs(fine.x[:8] - q_eq))
    assert motion > 1e-7  # the random input really moved the plant
    assert np.max(np.abs(dq)) < 1e-6 * motion
    # white-noise voltages up to Nyquist are the hardest case for the velocities
    assert np.max(np.abs(coarse.x[8:16] - fine.x[8:16])) < 2e-5 * np.max(np.abs(fine.x[8:16]))
    assert np.max(np.abs(coarse.x[16:] - fine.x[16:])) < 1e-12 * np.max(np.abs(fine.x[16:]))  # currents exact


def test_small_signal_response_matches_the_linearisation(model, params):
    """A held voltage step on the plant against expm of the linearised model (16 states + 6 currents)."""
    plant = Plant(model, FS, substeps=4)
    q_eq = plant.static_equilibrium()
    q, v = np.zeros(14), np.zeros(14)
    q[6:] = q_eq
    lin = model.linearize(q, v, np.zeros(8))
    kf, R, L = params.vcm.force_constant, params.vcm.resistance, params.vcm.inductance
    a = np.zeros((22, 22))
    a[:16, :16] = lin.A
    a[:16, 16:] = lin.B[:, :6] * kf
    a[16:, 16:] = -R / L * np.eye(6)
    b = np.zeros((22, 6))
    b[16:] = np.eye(6) / L
    volts = np.array([0.01, 0.0, 0.02, 0.0, -0.01, 0.005])
    n = 180
    x0 = plant.x.copy()
    for _ in range(n):
        plant.step(volts, 0.0)
    t = n / FS
    phi = sla.expm(np.block([[a, b], [np.zeros((6, 28))]]) * t)
    dx_lin = phi[:22, 22:] @ volts
    dx = plant.x - x0
    assert np.max(np.abs(dx[:8] - dx_lin[:8])) < 1e-4 * np.max(np.abs(dx_lin[:8]))


def test_commands_are_clipped_at_the_limits(plant, params):
    plant.step(np.full(6, 100.0), 10.0)
    assert plant.clipped_samples == 1
    assert plant._v_cmd.max() == params.vcm.voltage_limit
    assert plant.stage_force == pytest.approx(params.stage.force_constant * params.stage.current_limit)


def test_compiled_kernel_dynamics_equal_pinocchio(model, rng):
    """The closed-form kernel is a third derivation of the equations of motion (floor at rest)."""
    from avis_mb.model.kernel import dynamics_into, pack_parameters, parameter_views
    from avis_mb.derivation.check import random_state, rel_err

    kp = parameter_views(pack_parameters(model))[:5]
    out, M, h, w = np.zeros(8), np.zeros((8, 8)), np.zeros(8), np.zeros(64)
    for _ in range(25):
        q, v = random_state(model, rng, tilt=0.5)
        q[:6], v[:6] = 0.0, 0.0
        tau = rng.normal(size=8) * 10
        dynamics_into(q[6:].copy(), v[6:].copy(), tau, *kp, out, M, h, w)
        assert rel_err(out, model.forward_dynamics(q, v, tau)) < 1e-12


def test_compiled_and_pinocchio_backends_give_the_same_trajectory(model, rng):
    a, b = Plant(model, FS, backend="compiled"), Plant(model, FS, backend="pinocchio")
    for p in (a, b):
        p.static_equilibrium()
    floor = (rng.normal(size=6) * 1e-7, rng.normal(size=6) * 1e-5, rng.normal(size=6) * 1e-3)
    a.set_floor(*floor)
    b.set_floor(*floor)
    for _ in range(900):
        volts, current = rng.normal(size=6), rng.normal() * 0.1
        a.step(volts, current)
        b.step(volts, current)
    assert np.max(np.abs(a.x - b.x)) < 1e-10 * np.max(np.abs(b.x))
    assert np.max(np.abs(a.acceleration() - b.acceleration())) < 1e-9 * np.max(np.abs(b.acceleration()))
    with pytest.raises(ValueError, match="unknown plant backend 'mujoco'"):
        Plant(model, FS, backend="mujoco")


def test_the_simulated_pose_the_live_view_reads_is_the_floor_given_and_the_integrated_base(model, rng):
    """SimulatedIO.pose_into: the floor pose of the prescribed motion at this sample, the base and stage as
    integrated (against the plant's state vector and the floor record, not against q_into itself)."""
    from avis_mb.io.interface import Command
    from avis_mb.io.sim_io import SimulatedIO
    from avis_mb.sim.disturbances import FloorSpectrum, floor_motion

    plant = Plant(model, FS)
    plant.static_equilibrium()
    floor = floor_motion(FloorSpectrum(level="VC-A"), 400, FS, seed=3)
    io = SimulatedIO(plant, floor, noise=False)
    cmd, out = Command(), np.full(14, np.nan)
    with io:
        for k in range(300):
            io.read()
            cmd.base_voltage[:] = rng.normal(scale=0.5, size=6)
            io.write(cmd)
        io.read()  # sample 300: the floor of that sample is loaded, the base as integrated to it
        io.pose_into(out)
    assert np.array_equal(out[:6], floor.q[300])
    assert np.array_equal(out[6:], plant.x[:8]) and np.all(np.isfinite(out))
    assert np.max(np.abs(out[6:12])) > 0  # the base moved
