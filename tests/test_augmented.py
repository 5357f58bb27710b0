"""The augmented form (3.1)-(3.10): constraints, analytic Jacobians, and the derived (3.11)."""

import numpy as np
import pytest

from avis_mb.derivation import augmented as aug
from avis_mb.derivation.check import random_state, rel_err
from avis_mb.model.coordinates import BASE, FLOOR


def _central(f, x, h=1e-7):
    cols = []
    for k in range(len(x)):
        dx = np.zeros_like(x)
        dx[k] = h
        cols.append((f(x + dx) - f(x - dx)) / (2 * h))
    return np.column_stack(cols)


def _random_augmented(model, params, rng):
    q, v = random_state(model, rng, tilt=0.5)
    return aug.absolute_coordinates(params, q, v)


def test_cardan_rotation_is_xyz_and_rate_matrix_gives_body_rates(rng):
    th, thd = rng.uniform(-0.5, 0.5, 3), rng.normal(size=3)
    r = aug.cardan_rotation(th)
    rx = aug.cardan_rotation([th[0], 0, 0])
    ry = aug.cardan_rotation([0, th[1], 0])
    rz = aug.cardan_rotation([0, 0, th[2]])
    assert np.allclose(r, rx @ ry @ rz, atol=1e-15)
    assert np.allclose(rx[1:, 1:], [[np.cos(th[0]), -np.sin(th[0])], [np.sin(th[0]), np.cos(th[0])]])
    rdot = _central(lambda t: aug.cardan_rotation(t).ravel(), th) @ thd
    omega_skew = r.T @ rdot.reshape(3, 3)  # R^T R_dot = [omega]x
    omega = np.array([omega_skew[2, 1], omega_skew[0, 2], omega_skew[1, 0]])
    assert np.allclose(omega, aug.cardan_rate_matrix(th) @ thd, atol=1e-8)
    sdot = _central(lambda t: aug.cardan_rate_matrix(t).ravel(), th) @ thd
    assert np.allclose(sdot.reshape(3, 3), aug.cardan_rate_matrix_dot(th, thd), atol=1e-8)


def test_dependent_coordinates_satisfy_the_constraints(model, params, rng):
    for _ in range(10):
        qa, va = _random_augmented(model, params, rng)
        assert np.max(np.abs(aug.constraints(params, qa))) < 1e-15
        assert np.max(np.abs(aug.constraint_jacobian(params, qa) @ va)) < 1e-14


def test_constraint_jacobian_matches_finite_differences(model, params, rng):
    for _ in range(10):
        qa, _ = _random_augmented(model, params, rng)
        fd = _central(lambda x: aug.constraints(params, x), qa)
        assert rel_err(aug.constraint_jacobian(params, qa), fd) < 1e-8


def test_gamma_matches_finite_differences(model, params, rng):
    """gamma = -d/dt(Phi_q) qd, with d/dt(Phi_q) from central differences along qd."""
    for _ in range(10):
        qa, va = _random_augmented(model, params, rng)
        h = 1e-6
        phidot = (aug.constraint_jacobian(params, qa + h * va) - aug.constraint_jacobian(params, qa - h * va)) / (2 * h)
        assert rel_err(aug.constraint_gamma(params, qa, va), -phidot @ va) < 1e-7


def test_reduced_mass_matrix_is_the_small_angle_constant_at_rest(params):
    """At q = 0 the reduced mass matrix is the thesis's constant one: masses and offsets."""
    m = aug.reduced_mass_matrix(params, np.zeros(14))
    mm, mc = params.stage.body.mass, params.compliant.body.mass
    hm = params.stage.body.height - params.base.height
    total = params.base.mass + mm + mc
    assert m[6, 6] == pytest.approx(total) and m[8, 8] == pytest.approx(total)
    assert m[6, 12] == pytest.approx(mm)  # base x <-> dx_m
    assert m[10, 12] == pytest.approx(mm * hm)  # base theta_y <-> dx_m
    assert m[8, 13] == pytest.approx(mc)  # base z <-> dz_c
    assert np.all(m[np.ix_(FLOOR, np.arange(6, 14))] == 0.0)


def test_derived_feedforward_equals_pinocchio_inverse_dynamics(model, params, rng):
    for _ in range(25):
        q_f = rng.uniform(model.lower[FLOOR], model.upper[FLOOR])
        q_f[3:] = rng.uniform(-0.5, 0.5, 3)
        v_f, a_f = rng.normal(size=6) * 0.01, rng.normal(size=6)
        stage = (rng.uniform(-1, 1) * params.stage.stroke, rng.normal() * 0.05, rng.normal() * 2.0)
        q, v, a = np.zeros(14), np.zeros(14), np.zeros(14)
        q[FLOOR], v[FLOOR], a[FLOOR] = q_f, v_f, a_f
        q[12], v[12], a[12] = stage
        f_pin = model.inverse_dynamics(q, v, a)[BASE]
        assert rel_err(aug.feedforward_forces(params, q_f, v_f, a_f, stage), f_pin) < 1e-9


def test_feedforward_is_affine_and_has_the_thesis_structure(params, rng):
    a, f0 = aug.feedforward_linear_map(params)
    for _ in range(5):
        s = rng.normal(size=24)
        f = aug.feedforward_forces(params, s[0:6], s[6:12], s[12:18], tuple(s[18:21]), tuple(s[21:24]))
        assert rel_err(a @ s + f0, f) < 1e-12
    names = aug.FEEDFORWARD_SIGNALS
    col = {n: i for i, n in enumerate(names)}
    k, c = params.suspension.stiffness, params.suspension.damping
    mm, g = params.stage.body.mass, params.gravity
    hm = params.stage.body.height - params.base.height
    # suspension: -(d s + k) q_f on every axis, nothing from the floor acceleration
    assert np.allclose(a[:, 0:6], -np.diag(k), rtol=1e-12)
    assert np.allclose(a[:, 6:12], -np.diag(c), rtol=1e-12)
    assert np.allclose(a[:, 12:18], 0.0)
    # stage: F_x = m_m dx_m'', T_y = -m_m g dx_m + m_m (h_m - h_i) dx_m'' (right-handed theta_y)
    assert a[0, col["dx_m''"]] == pytest.approx(mm)
    assert a[4, col["dx_m''"]] == pytest.approx(mm * hm)
    assert a[4, col["dx_m"]] == pytest.approx(-mm * g)
    assert f0[2] == pytest.approx((params.base.mass + mm + params.compliant.body.mass) * g)


def test_tilted_gravity_sign_from_first_principles(params):
    """A stage displaced by +dx along x pulls the base nose-down about +y: torque -m g dx about y."""
    dx = 1e-3
    f = aug.feedforward_forces(params, np.zeros(6), np.zeros(6), np.zeros(6), (dx, 0.0, 0.0))
    f0 = aug.feedforward_forces(params, np.zeros(6), np.zeros(6), np.zeros(6), (0.0, 0.0, 0.0))
    # weight at +x, force -z: r x F = (dx, 0, h) x (0, 0, -m g) = (0, m g dx, 0); the actuators cancel it
    assert (f - f0)[4] == pytest.approx(-params.stage.body.mass * params.gravity * dx)
