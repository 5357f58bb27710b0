"""The three base feedforward forms, their regressors and the stage feedforward."""

import numpy as np
import pytest

from avis_mb.derivation import augmented as aug
from avis_mb.derivation.check import rel_err
from avis_mb.model.coordinates import BASE, FLOOR
from controllers.feedforward import (ExtendedFeedforward, LinearFeedforward, NonlinearFeedforward,
                                     StageFeedforward, disturbance, psi, thesis_W)


@pytest.fixture(scope="module")
def forms(model):
    return LinearFeedforward(model.params), ExtendedFeedforward(model), NonlinearFeedforward(model)


def _random_d(rng, scale=1.0):
    q_f = rng.normal(size=6) * 1e-6 * scale
    v_f = rng.normal(size=6) * 1e-4 * scale
    a_f = rng.normal(size=6) * 1e-2 * scale
    r = np.array([1e-3, 0.03, 1.5, 60.0]) * rng.uniform(-1, 1, 4) * scale
    return disturbance(q_f, v_f, a_f, r)


def _pinocchio_wrench(model, q_b, v_b, d):
    """F(q_b, v_b; d) from the full 14-coordinate inverse dynamics (an independent path)."""
    q, v, a = np.zeros(14), np.zeros(14), np.zeros(14)
    q[BASE], v[BASE] = q_b, v_b
    if d is not None:
        q[FLOOR], v[FLOOR], a[FLOOR] = d[0:6], d[6:12], d[12:18]
        q[12], v[12], a[12] = d[18], d[19], d[20]
    return model.inverse_dynamics(q, v, a)[BASE]


def _vcm(params, force, rate):
    return (params.vcm.resistance * force + params.vcm.inductance * rate) / params.vcm.force_constant


def test_three_forms_identical_at_base_zero_and_equal_the_thesis_layout(model, forms, rng):
    lin, ext, nl = forms
    z = np.zeros(6)
    ext.linearize(z, z)
    W = thesis_W(model.params)
    for _ in range(20):
        d, dd = _random_d(rng)
        f_ref = _pinocchio_wrench(model, z, z, d) - _pinocchio_wrench(model, z, z, None)
        assert rel_err(lin.force(d), f_ref) < 1e-12
        assert rel_err(ext.force(d), f_ref) < 1e-12
        assert rel_err(nl.force(d, z, z), f_ref) < 1e-12
        v_lin = lin.voltage(d, dd).copy()
        assert rel_err(v_lin, W @ psi(d, dd)) < 1e-15
        assert rel_err(ext.voltage(d, dd, z, z), v_lin) < 1e-12
        assert rel_err(nl.voltage(d, dd, z, z, z), v_lin) < 1e-12


def test_linear_form_is_the_augmented_feedforward_through_the_vcm(model, rng):
    """W psi equals (3.11) derived from the augmented form, pushed through V = k_f^-1 (L s + R) F."""
    p = model.params
    lin = LinearFeedforward(p)
    a_map, _ = aug.feedforward_linear_map(p)
    cols = np.r_[0:18, 18, 19, 20]  # q_f, v_f, a_f, dx_m, dx_m', dx_m'' (dz_c at zero)
    for _ in range(10):
        d, dd = _random_d(rng)
        force = a_map[:, cols] @ d
        rate = a_map[:, cols] @ dd
        assert rel_err(lin.voltage(d, dd), _vcm(p, force, rate)) < 1e-12


def test_wrong_parameter_set_can_be_dropped_in(params, rng):
    heavy = params.with_values({"stage.mass": params.stage.body.mass * 1.1})
    d, dd = _random_d(rng)
    w_nom, w_heavy = thesis_W(params), thesis_W(heavy)
    assert np.allclose(w_heavy[:, 18:], 1.1 * w_nom[:, 18:]) and np.array_equal(w_heavy[:, :18], w_nom[:, :18])
    assert not np.allclose(LinearFeedforward(heavy).voltage(d, dd), LinearFeedforward(params).voltage(d, dd))


def test_nonlinear_force_equals_full_inverse_dynamics_at_tilted_states(model, forms, rng):
    _, _, nl = forms
    for _ in range(20):
        q_b = rng.uniform(-1, 1, 6) * np.r_[1e-3, 1e-3, 1e-3, 0.05, 0.05, 0.05]
        v_b = rng.normal(size=6) * np.r_[1e-3, 1e-3, 1e-3, 0.1, 0.1, 0.1]
        d, _ = _random_d(rng)
        f_ref = _pinocchio_wrench(model, q_b, v_b, d) - _pinocchio_wrench(model, q_b, v_b, None)
        assert rel_err(nl.force(d, q_b, v_b), f_ref) < 1e-12


def test_nonlinear_force_rate_matches_a_time_derivative_along_the_motion(model, forms, rng):
    """dF/dt from RNEA derivatives against a central difference of F along a polynomial trajectory."""
    _, _, nl = forms
    q_b, v_b, a_b = rng.normal(size=6) * 0.01, rng.normal(size=6) * 0.1, rng.normal(size=6)
    d, dd = _random_d(rng, scale=10.0)
    jerk_f = rng.normal(size=6)  # the floor jerk: must not matter
    h = 1e-6

    def at(t):
        dt = d.copy()
        dt[0:6] = d[0:6] + d[6:12] * t + d[12:18] * t**2 / 2
        dt[6:12] = d[6:12] + d[12:18] * t + jerk_f * t**2 / 2
        dt[12:18] = d[12:18] + jerk_f * t
        dt[18] = d[18] + d[19] * t + d[20] * t**2 / 2 + dd[20] * t**3 / 6
        dt[19] = d[19] + d[20] * t + dd[20] * t**2 / 2
        dt[20] = d[20] + dd[20] * t
        return nl.force(dt, q_b + v_b * t + a_b * t**2 / 2, v_b + a_b * t)

    fd = (at(h) - at(-h)) / (2 * h)
    assert rel_err(nl.force_rate(d, dd, q_b, v_b, a_b), fd) < 1e-6


def test_held_base_nonlinear_form_cancels_disturbances_on_the_augmented_plant(model, params, forms, rng):
    """Base held (zero acceleration) at a tilt/offset and velocity; disturbances enter; the
    nonlinear feedforward, applied to the independent augmented-form plant (3.4), restores zero
    base acceleration, while the linear one leaves a residual."""
    lin, _, nl = forms
    for _ in range(5):
        q_b = np.r_[rng.uniform(-1, 1, 3) * 1e-4, rng.uniform(-1, 1, 3) * 2e-3]
        v_b = np.r_[rng.normal(size=3) * 1e-4, rng.normal(size=3) * 1e-3]
        d, _ = _random_d(rng, scale=10.0)
        q, v = np.zeros(14), np.zeros(14)
        q[BASE], v[BASE] = q_b, v_b
        q[FLOOR], v[FLOOR] = d[0:6], d[6:12]
        q[12], v[12] = d[18], d[19]
        a = np.zeros(14)
        a[FLOOR], a[12] = d[12:18], d[20]
        full = model.inverse_dynamics(q, v, a)  # stage force and the compliant-mode hold
        hold = _pinocchio_wrench(model, q_b, v_b, None)  # keeps the undisturbed base at rest

        def base_acc(ff):
            tau = np.r_[hold + ff, full[12], full[13]]
            return aug.kkt_forward_dynamics(params, q, v, tau, d[12:18])[:6]

        a_none = base_acc(np.zeros(6))
        a_nl = base_acc(nl.force(d, q_b, v_b))
        a_lin = base_acc(lin.force(d))
        assert np.max(np.abs(a_nl)) < 1e-9 * np.max(np.abs(a_none))
        assert np.max(np.abs(a_lin)) > 1e3 * np.max(np.abs(a_nl))


def _slope(xs, errs):
    return np.polyfit(np.log10(xs), np.log10(errs), 1)[0]


def test_linear_error_grows_with_the_first_power_of_the_tilt(forms, rng):
    lin, _, nl = forms
    d, _ = _random_d(rng)
    direction = np.r_[0.3, -0.2, 0.5, 1.0, -0.7, 0.4]
    tilts = np.array([1e-5, 1e-4])
    errs = [np.max(np.abs(lin.force(d) - nl.force(d, t * direction, np.zeros(6)))) for t in tilts]
    assert _slope(tilts, errs) == pytest.approx(1.0, abs=0.02)


def test_extended_error_grows_with_the_second_power_of_the_disturbance(forms, rng):
    _, ext, nl = forms
    q_b, v_b = np.r_[1e-4, -1e-4, 2e-4, 2e-3, -1e-3, 1e-3], np.r_[1e-4, 0, 0, 1e-3, 1e-3, 0]
    ext.linearize(q_b, v_b)
    d, _ = _random_d(rng)
    scales = np.array([10.0, 100.0])
    errs = [np.max(np.abs(ext.force(s * d) - nl.force(s * d, q_b, v_b))) for s in scales]
    assert _slope(scales, errs) == pytest.approx(2.0, abs=0.02)
    # and the extended form is far closer than the linear one at a tilted base
    lin = LinearFeedforward(nl.params)
    assert errs[0] < 1e-2 * np.max(np.abs(lin.force(10 * d) - nl.force(10 * d, q_b, v_b)))


def test_regressors_times_true_parameters_reproduce_each_form(model, forms, rng):
    lin, ext, nl = forms
    q_b, v_b = rng.normal(size=6) * 1e-3, rng.normal(size=6) * 1e-2
    ext.linearize(q_b, v_b)
    for _ in range(10):
        d, dd = _random_d(rng)
        v_lin = lin.voltage(d, dd).copy()
        assert rel_err(lin.regressor_matrix(d, dd) @ lin.theta, v_lin) < 1e-12
        assert rel_err(lin.W @ lin.regressor(d, dd), v_lin) < 1e-15
        assert np.array_equal(lin.last_psi, lin.regressor(d, dd))
        assert rel_err(ext.force_regressor(d) @ ext.theta, ext.force(d)) < 1e-12
        v_ext = (ext._r_kf * ext.force(d) + ext._l_kf * ext.force(dd))
        assert rel_err(ext.regressor(d, dd) @ ext.voltage_theta, v_ext) < 1e-12
        assert rel_err(nl.regressor(d, q_b, v_b) @ nl.theta, nl.force(d, q_b, v_b)) < 1e-12


def test_nonlinear_regressor_parameters_are_the_stage_inertia_and_suspension(model, forms):
    _, _, nl = forms
    st = model.params.stage.body
    assert nl.theta[0] == pytest.approx(st.mass)
    assert np.allclose(nl.theta[1:4], 0.0)  # centre of mass at the joint frame
    assert np.array_equal(nl.theta[10:16], model.params.suspension.stiffness)


def test_extended_form_relinearises_at_its_rate(model):
    ext = ExtendedFeedforward(model, relinearize_every=90)
    start = ext.relinearizations
    z = np.zeros(6)
    d, dd = disturbance(z, z, z, np.zeros(4))
    for _ in range(900):
        ext.voltage(d, dd, z, z)
    assert ext.relinearizations - start == 10


def test_nan_in_floor_acceleration_holds_the_last_output(model, rng):
    d, dd = _random_d(rng)
    z = np.zeros(6)
    for ff, call in ((LinearFeedforward(model.params), lambda f, x, y: f.voltage(x, y)),
                     (ExtendedFeedforward(model), lambda f, x, y: f.voltage(x, y, z, z)),
                     (NonlinearFeedforward(model), lambda f, x, y: f.voltage(x, y, z, z, z))):
        good = call(ff, d, dd).copy()
        bad = d.copy()
        bad[14] = np.nan
        held = call(ff, bad, dd)
        assert np.array_equal(held, good) and np.isfinite(held).all()
        assert ff.bad_samples == 1


def test_stage_feedforward_inverts_the_nominal_stage(params):
    """I_FF = m_eq (r'' + d/m r' + k/m r) makes k_f I = m r'' + d r' + k r (3.20)-(3.21)."""
    st = params.stage
    ff = StageFeedforward(params)
    r = np.array([1e-3, 0.02, 1.0, 50.0])
    force = st.force_constant * ff.current(r)
    assert force == pytest.approx(st.body.mass * r[2] + st.damping * r[1] + st.stiffness * r[0], rel=1e-14)
    m_eq = st.body.mass / st.force_constant
    assert np.allclose(ff.theta, m_eq * np.array([1.0, st.damping / st.body.mass, st.stiffness / st.body.mass]))


def test_controller_fast_path_equals_the_general_linear_form(model, rng):
    """The controller assembles psi itself for the linear form; it must equal voltage(d, dd) (thesis psi: no lead)."""
    from avis_mb.io.interface import Measurement
    from controllers.avis_controller import AvisController

    a = AvisController(model, skyhook=False, base_ff="linear", floor_lead_s=0.0)
    ff = LinearFeedforward(model.params)
    from controllers.filters import weak_integrator
    wi = weak_integrator()
    for k in range(200):
        meas = Measurement(floor_acc=rng.normal(size=6) * 1e-3, base_acc=np.zeros(6), stage_position=0.0,
                           sample=k, time=k / 9000)
        r = rng.normal(size=4)
        v = a.step(meas, r).base_voltage.copy()
        fl = wi.step(meas.floor_acc)
        d, dd = disturbance(fl[1], fl[0], meas.floor_acc, r)
        assert np.allclose(v, ff.voltage(d, dd), rtol=1e-13, atol=0)


def test_compiled_forms_equal_pinocchio_rnea_and_its_derivatives(model, rng):
    """Closed-form subtree dynamics with complex-step rates against Pinocchio's RNEA derivatives."""
    nl_c, nl_p = NonlinearFeedforward(model), NonlinearFeedforward(model, backend="pinocchio")
    ex_c, ex_p = ExtendedFeedforward(model), ExtendedFeedforward(model, backend="pinocchio")
    for _ in range(20):
        d, dd = _random_d(rng)
        q_b, v_b, a_b = rng.normal(size=6) * 1e-2, rng.normal(size=6) * 1e-2, rng.normal(size=6)
        assert rel_err(nl_c.voltage(d, dd, q_b, v_b, a_b), nl_p.voltage(d, dd, q_b, v_b, a_b)) < 1e-11
        ex_c.linearize(q_b, v_b)
        ex_p.linearize(q_b, v_b)
        assert rel_err(ex_c.J, ex_p.J) < 1e-12
        # the extended form as gains on psi, as the controller runs it
        assert rel_err(ex_c.W_psi @ psi(d, dd), ex_c.voltage(d, dd, q_b, v_b)) < 1e-12
    with pytest.raises(ValueError, match="unknown feedforward backend 'mujoco'"):
        NonlinearFeedforward(model, backend="mujoco")


def test_extended_regressor_follows_adapted_inertial_parameters(model, rng):
    """With theta away from nominal, J is rebuilt from the G_j (computed on demand) and still equals Phi theta."""
    ext = ExtendedFeedforward(model)
    ext.linearize(rng.normal(size=6) * 1e-2, rng.normal(size=6) * 1e-2)
    ext.theta[:10] *= 1.3
    ext._update_J()
    d, _ = _random_d(rng)
    assert rel_err(ext.force(d), ext.force_regressor(d) @ ext.theta) < 1e-12
    nominal = ExtendedFeedforward(model)
    nominal.linearize(*ext._at)
    assert rel_err(ext.J[:, 18:21], 1.3 * nominal.J[:, 18:21]) < 1e-12  # linear in the stage inertia
