"""AvisModel (Pinocchio) held against the independent augmented-form derivation."""

import numpy as np
import pytest

from avis_mb.derivation import augmented as aug
from avis_mb.derivation.check import free_vibration_energy, linearize_fd, random_state, rel_err
from avis_mb.derivation.constrained import ConstrainedAvis
from avis_mb.model.coordinates import DYNAMIC, FLOOR

D = DYNAMIC
N_CONFIGS = 25


@pytest.fixture(scope="module")
def states(model):
    rng = np.random.default_rng(2024)
    out = []
    for _ in range(N_CONFIGS):
        q, v = random_state(model, rng, tilt=0.5)
        out.append((q, v, rng.normal(size=8) * 10.0, rng.normal(size=6)))
    return out


def test_random_states_reach_large_rotations(states):
    rot = np.abs(np.array([s[0][np.r_[3:6, 9:12]] for s in states]))
    assert rot.max() > 0.45


def test_mass_matrix_symmetric_positive_definite(model, states):
    for q, *_ in states:
        m = model.mass_matrix(q)
        assert np.array_equal(m, m.T)
        assert np.linalg.eigvalsh(m).min() > 0


def test_mass_matrix_matches_augmented_reduction(model, params, states):
    for q, *_ in states:
        m_pin, m_aug = model.mass_matrix(q), aug.reduced_mass_matrix(params, q)
        assert rel_err(m_pin, m_aug) < 1e-9
        assert rel_err(m_pin[np.ix_(D, D)], m_aug[np.ix_(D, D)]) < 1e-9


def test_forces_match_augmented_reduction(model, params, states):
    for q, v, *_ in states:
        h_pin, h_aug = model.bias_forces(q, v), -aug.reduced_forces(params, q, v)
        assert rel_err(h_pin[D], h_aug[D]) < 1e-9
        assert rel_err(h_pin, h_aug) < 1e-9
        # the velocity-dependent part alone, where the Cardan terms live
        hv_pin = h_pin - model.bias_forces(q, 0 * v)
        hv_aug = h_aug + aug.reduced_forces(params, q, 0 * v)
        assert rel_err(hv_pin, hv_aug) < 1e-9


def _spring_damper_from_parameter_file(params):
    """K^ii and D^ii assembled here from the parameter file, by the README's conventions.

    The suspension acts per axis on q_i - q_f (x y z theta_x theta_y theta_z), the stage
    spring on dx_m (index 12), the compliant spring on dz_c (index 13); nothing else couples.
    Written elementwise from the energy 1/2 sum k_j (q_i,j - q_f,j)^2 + ..., not from the
    package's block assembly.
    """
    n = 14
    mats = []
    for sus, k_m, k_c in ((params.suspension.stiffness, params.stage.stiffness, params.compliant.stiffness),
                          (params.suspension.damping, params.stage.damping, params.compliant.damping)):
        mat = np.zeros((n, n))
        for j in range(6):
            f, b = j, 6 + j  # floor and base coordinate of axis j
            # d/dq of 1/2 k (q_b - q_f)^2: [+k, -k; -k, +k]
            mat[b, b] += sus[j]
            mat[f, f] += sus[j]
            mat[b, f] -= sus[j]
            mat[f, b] -= sus[j]
        mat[12, 12] += k_m
        mat[13, 13] += k_c
        mats.append(mat)
    return mats


def test_spring_damper_matrices_match_the_parameter_file(model, params):
    k_ref, d_ref = _spring_damper_from_parameter_file(params)
    # the file's numbers themselves (nominal.toml), so a mis-read field fails too
    assert params.suspension.stiffness[2] == 1.803e6 and params.suspension.damping[5] == 19.1
    assert params.stage.stiffness == 614.4 and params.compliant.damping == 75.4
    k_hat, d_hat = aug.reduced_stiffness_damping(params)
    for k, d in ((model.K, model.D), (k_hat, d_hat)):
        np.testing.assert_array_equal(k, k_ref)
        np.testing.assert_array_equal(d, d_ref)


def test_spring_damper_forces_match_the_parameter_file(model, params, states):
    """Forces per coordinate from the parameter file: suspension on q_i - q_f, stage, compliant."""
    sus_k, sus_d = params.suspension.stiffness, params.suspension.damping
    for q, v, *_ in states:
        f_ref = np.zeros(14)
        f_ref[6:12] = sus_k * (q[6:12] - q[0:6]) + sus_d * (v[6:12] - v[0:6])
        f_ref[0:6] = -f_ref[6:12]  # reaction on the floor
        f_ref[12] = params.stage.stiffness * q[12] + params.stage.damping * v[12]
        f_ref[13] = params.compliant.stiffness * q[13] + params.compliant.damping * v[13]
        # per entry, so the small stage and compliant forces are checked on their own scale
        np.testing.assert_allclose(model.spring_damper_forces(q, v), f_ref, rtol=1e-9, atol=0)


def test_velocity_terms_are_not_negligible(model, states):
    """The check above is meaningful: Cardan velocity terms are a sizeable part of h."""
    q, v, *_ = states[0]
    hv = model.bias_forces(q, v) - model.bias_forces(q, 0 * v)
    assert np.max(np.abs(hv[D])) > 1e-3


def test_forward_dynamics_three_ways_and_pinocchio_constraints(model, params, states):
    constrained = ConstrainedAvis(params)
    for q, v, tau, a_f in states:
        a_tree = model.forward_dynamics(q, v, tau, a_f)
        assert rel_err(aug.kkt_forward_dynamics(params, q, v, tau, a_f), a_tree) < 1e-9
        assert rel_err(aug.reduced_forward_dynamics(params, q, v, tau, a_f), a_tree) < 1e-9
        assert rel_err(constrained.forward_dynamics(q, v, tau), a_tree) < 1e-9
        q26, _ = constrained.state(q, v)
        assert constrained.constraint_residual(q26) < 1e-12


def test_inverse_dynamics_inverts_forward_dynamics(model, params, states):
    for q, v, tau, a_f in states:
        a = np.zeros(14)
        a[FLOOR] = a_f
        a[D] = model.forward_dynamics(q, v, tau, a_f)
        tau_id = model.inverse_dynamics(q, v, a)
        assert rel_err(tau_id[D], tau) < 1e-9
        assert rel_err(tau_id, aug.reduced_inverse_dynamics(params, q, v, a)) < 1e-9


def test_linearize_matches_central_differences(model, states):
    for q, v, tau, _ in states[:5]:
        lin = model.linearize(q, v, tau)
        fd_a, fd_b, fd_e = linearize_fd(model, q, v, tau)
        assert rel_err(lin.A, fd_a) < 1e-6
        assert rel_err(lin.B, fd_b) < 1e-6
        assert rel_err(lin.E, fd_e) < 1e-6


def test_linearize_at_rest_gives_the_natural_frequencies(model, params):
    """Stage mode at rest: sqrt(k/m) of the thesis's stage, within the coupling to the base."""
    f = model.natural_frequencies()
    f_stage = np.sqrt(params.stage.stiffness / params.stage.body.mass) / (2 * np.pi)
    assert np.min(np.abs(f - f_stage)) / f_stage < 0.01
    assert len(f) == 8


def test_forward_dynamics_rejects_bad_floor_acc(model):
    with pytest.raises(ValueError, match="floor_acc must have shape"):
        model.forward_dynamics(np.zeros(14), np.zeros(14), np.zeros(8), np.zeros(3))


@pytest.mark.parametrize("duration", [pytest.param(10.0, marks=pytest.mark.slow), 0.5])
def test_energy_conserved_in_free_vibration(model, duration):
    """Undamped, unforced, floor fixed; RK4 at dt = 1/18000 s on Pinocchio's dynamics (10 s in the slow set)."""
    rng = np.random.default_rng(7)
    q0, v0 = random_state(model, rng, tilt=0.1)
    t, e = free_vibration_energy(model, q0, v0, duration=duration, dt=1 / 18000)
    assert t[-1] == pytest.approx(duration)
    assert e[0] > 1.0  # a real vibration, not a state at rest
    assert np.max(np.abs(e - e[0])) / abs(e[0]) < 1e-6
