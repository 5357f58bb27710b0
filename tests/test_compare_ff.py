"""End to end: the linear vs nonlinear feedforward study on a few cases."""

import csv

import numpy as np
import pytest

from controllers.feedforward import LinearFeedforward, NonlinearFeedforward, disturbance


@pytest.mark.slow
def test_quick_study_runs_and_orders_the_forms(tmp_path, run_script):
    out = tmp_path / "cff"
    res = run_script("scripts/compare_ff.py", "--quick", "--duration", "0.3", "--settle", "0.16", "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert "Summary:" in res.stdout
    assert (out / "compare_ff.png").stat().st_size > 20000
    rows = list(csv.DictReader(open(out / "results.csv")))
    axes = ("x", "y", "z", "theta_x", "theta_y", "theta_z")

    def diff(sweep, value, form):
        row = next(r for r in rows if r["sweep"] == sweep and float(r["value"]) == value and r["form"] == form)
        v = np.array([float(row[f"diff_rms_{a}"]) for a in axes])
        return np.sqrt(np.sum(v[:3] ** 2) + 0.09 * np.sum(v[3:] ** 2))

    # the linear form's error against the nonlinear one is first order in the tilt ...
    ratio = diff("tilt", 1e-3, "linear") / diff("tilt", 1e-6, "linear")
    assert 100 < ratio < 1e4
    # ... and the extended form removes most of it
    assert diff("tilt", 1e-3, "extended") < 0.1 * diff("tilt", 1e-3, "linear")


def _closed_form_wrench(params, axis, angle, r, r_dd):
    """F(q_b; d) - F(q_b; 0) of the study's nonlinear form for a base held still at one rotation,
    written out by hand (no Pinocchio, no package dynamics), the stage at r along the base's x
    with acceleration r'' (r' does not enter with the base at rest: no Coriolis term).

    The stage of mass m sits at p = R (r, 0, h) from the base origin, h = h_m - h_i; holding the
    subtree takes the force m (a - g) and the moment p x m (a - g) about the base origin, with
    a = R (r'', 0, 0) and g = (0, 0, -g0); the undisturbed case (r = r'' = 0) is subtracted.
    Cardan XYZ (R = Rx Ry Rz): the generalised torques are E^T M with the columns of E the
    axes e_x, Rx e_y, Rx Ry e_z.
    """
    m, g0 = params.stage.body.mass, params.gravity
    h = params.stage.body.height - params.base.height
    c, s = np.cos(angle), np.sin(angle)
    if axis == "z":
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        e = np.eye(3)  # theta_x = theta_y = 0
    else:  # about x
        rot = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
        e = np.column_stack([[1.0, 0, 0], rot @ [0, 1.0, 0], rot @ [0, 0, 1.0]])
    g = np.array([0, 0, -g0])

    def wrench(r_, a_):
        p = rot @ np.array([r_, 0.0, h])
        f = m * (rot @ np.array([a_, 0.0, 0.0]) - g)
        return np.concatenate([f, e.T @ np.cross(p, f)])

    return wrench(r, r_dd) - wrench(0.0, 0.0)


@pytest.mark.parametrize("axis", ["z", "x"])
def test_nonlinear_form_against_the_closed_form_and_its_first_order_gap_to_the_linear_form(model, axis):
    """The nonlinear form at a held base rotation equals the hand-derived wrench (every angle, 1e-10);
    the linear form misses a part first order in the angle: about z the y force m r'' psi and the
    theta_x torque m psi (g r - h r''); about x the theta_z torque m g r phi (signs as written out)."""
    params = model.params
    nl, lin = NonlinearFeedforward(model), LinearFeedforward(params)
    m, g0 = params.stage.body.mass, params.gravity
    h = params.stage.body.height - params.base.height
    r, r_d, r_dd = 8e-4, 0.02, 1.2
    d, _ = disturbance(np.zeros(6), np.zeros(6), np.zeros(6), np.array([r, r_d, r_dd, 0.0]))
    j = 5 if axis == "z" else 3
    for angle in (1e-4, 1e-2, 0.3):
        q_b = np.zeros(6)
        q_b[j] = angle
        f_nl = nl.force(d, q_b, np.zeros(6))
        ref = _closed_form_wrench(params, axis, angle, r, r_dd)
        np.testing.assert_allclose(f_nl, ref, rtol=0, atol=1e-10 * np.max(np.abs(ref)))
        gap = f_nl - lin.force(d)
        if axis == "z":
            first = np.array([0, m * r_dd, 0, m * (g0 * r - h * r_dd), 0, 0]) * angle
        else:
            first = np.array([0, 0, 0, 0, 0, m * g0 * r]) * angle
        # the rest of the gap is second order: |gap - first| <= (angle^2 / 2) m (|r''| + g r + h |r''|) + rounding
        assert np.max(np.abs(gap - first)) <= angle**2 / 2 * m * (abs(r_dd) + g0 * r + h * abs(r_dd)) * 1.01 + 1e-12
        assert np.max(np.abs(first)) > 10 * np.max(np.abs(gap - first)) or angle == 0.3
