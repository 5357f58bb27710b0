"""Wire legs as force elements between frames (avis_mb/model/wires.py), held against independent paths.

The geometry is this file's own exact-constraint layout: three vertical and three tangential
legs on a 0.25 m radius, 0.1 m long.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from avis_mb.model import AvisModel
from avis_mb.model.coordinates import BASE, FLOOR
from avis_mb.model.wires import WireLegs

RADIUS, LENGTH = 0.25, 0.1
K_AXIAL = np.array([1.0e5, 1.2e5, 0.9e5, 0.8e5, 1.1e5, 1.0e5])  # N/m, unequal on purpose
D_AXIAL = np.array([40.0, 60.0, 50.0, 30.0, 70.0, 45.0])  # N s/m
K_LATERAL = np.array([300.0, 200.0, 250.0, 150.0, 350.0, 400.0])  # N/m


def layout() -> tuple[np.ndarray, np.ndarray]:
    """Floor and base points (6, 3): legs 0-2 vertical, 3-5 tangential, at 90, 210, 330 degrees."""
    floor, base = [], []
    for vertical in (True, False):
        for a in np.deg2rad([90.0, 210.0, 330.0]):
            p = np.array([RADIUS * np.cos(a), RADIUS * np.sin(a), -0.02])
            tangent = np.array([-np.sin(a), np.cos(a), 0.0])
            base.append(p)
            floor.append(p - LENGTH * (np.array([0.0, 0.0, 1.0]) if vertical else tangent))
    return np.array(floor), np.array(base)


@pytest.fixture(scope="module")
def avis() -> AvisModel:
    return AvisModel.default()


def legs(avis: AvisModel, damping: bool = True, lateral: bool = True) -> WireLegs:
    floor, base = layout()
    return WireLegs.from_avis(avis, floor, base, K_AXIAL, D_AXIAL if damping else np.zeros(6),
                              K_LATERAL if lateral else None)


def generic_pose() -> np.ndarray:
    """Floor and base displaced by mm and rotated by 0.05-0.2 rad, stage and compliant off zero."""
    q = np.zeros(14)
    q[FLOOR] = [1.5e-3, -2.0e-3, 1.0e-3, 0.08, -0.05, 0.12]
    q[BASE] = [-2.5e-3, 1.0e-3, 3.0e-3, 0.15, 0.1, -0.2]
    q[12:] = [1e-3, -5e-4]
    return q


def rot(theta: np.ndarray) -> np.ndarray:
    """Cardan XYZ as coordinates.py defines it: R = Rx(theta_x) Ry(theta_y) Rz(theta_z)."""
    cx, cy, cz = np.cos(theta)
    sx, sy, sz = np.sin(theta)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rx @ ry @ rz


def leg_vectors_by_hand(q: np.ndarray) -> np.ndarray:
    """p_b - p_f from the poses alone; the joints' common origin offset cancels."""
    floor, base = layout()
    rf, rb = rot(q[FLOOR][3:]), rot(q[BASE][3:])
    return (q[BASE][:3] + base @ rb.T) - (q[FLOOR][:3] + floor @ rf.T)


# -- construction ------------------------------------------------------------------------------
def test_frames_go_to_a_copy_and_the_rest_geometry_is_the_layouts(avis):
    nframes = avis.model.nframes
    w = legs(avis)
    assert avis.model.nframes == nframes, "the caller's model was changed"
    assert w.model.nframes == nframes + 12
    floor, base = layout()
    np.testing.assert_allclose(w.rest_lengths, LENGTH, rtol=1e-12)
    np.testing.assert_allclose(w.rest_directions, (base - floor) / LENGTH, atol=1e-12)
    assert [w.model.frames[i].name for i in w.base_frame_ids] == [f"base_wire_{i}" for i in range(6)]


@pytest.mark.parametrize("change", ["points", "stiffness", "negative", "zero_length", "body"])
def test_bad_geometry_is_refused(avis, change):
    floor, base = layout()
    args = dict(floor_points=floor, base_points=base, axial_stiffness=K_AXIAL, axial_damping=D_AXIAL)
    if change == "points":
        args["base_points"] = base[:5]
    elif change == "stiffness":
        args["axial_stiffness"] = K_AXIAL[:5]
    elif change == "negative":
        args["axial_damping"] = -D_AXIAL
    elif change == "zero_length":
        args["floor_points"] = base.copy()
    if change == "body":
        with pytest.raises(ValueError, match="no frame"):
            WireLegs(avis.model, **args, floor_body="ground")
    else:
        with pytest.raises(ValueError):
            WireLegs.from_avis(avis, **args)


# -- geometry --------------------------------------------------------------------------------
def test_elongations_match_the_distance_computed_from_the_poses(avis):
    w = legs(avis)
    q = generic_pose()
    _, elongation, _ = w.forces(q, np.zeros(14))
    d = leg_vectors_by_hand(q)
    np.testing.assert_allclose(elongation, np.linalg.norm(d, axis=1) - LENGTH, rtol=0, atol=1e-13)
    np.testing.assert_allclose(w.leg_vectors, d, rtol=0, atol=1e-13)
    assert np.ptp(elongation) > 1e-2, "the pose should stretch the legs unequally"
    # the attachment positions equal the added frames' placements in Pinocchio
    data = w.model.createData()
    pin.framesForwardKinematics(w.model, data, avis.to_pinocchio(q))
    np.testing.assert_allclose(w.base_positions, [data.oMf[i].translation for i in w.base_frame_ids], atol=1e-14)
    np.testing.assert_allclose(w.floor_positions, [data.oMf[i].translation for i in w.floor_frame_ids], atol=1e-14)


def test_a_common_rigid_motion_of_floor_and_base_loads_nothing(avis):
    w = legs(avis)
    q = np.zeros(14)
    q[FLOOR] = q[BASE] = [2e-3, -1e-3, 3e-3, 0.1, -0.15, 0.2]
    tension, elongation, tau = w.forces(q, np.zeros(14))
    assert np.max(np.abs(elongation)) < 1e-15
    assert np.max(np.abs(tension)) < 1e-9
    assert np.max(np.abs(tau)) < 1e-9  # the lateral springs too: they rotate with the floor


# -- forces against the energy -----------------------------------------------------------------
def test_generalised_forces_are_the_negative_gradient_of_the_spring_energy(avis):
    w = legs(avis, damping=False)
    q = generic_pose()
    _, _, tau = w.forces(q, np.zeros(14))
    h = 1e-6
    grad = np.zeros(14)
    for j in range(14):
        dq = np.zeros(14)
        dq[j] = h
        grad[j] = (w.potential_energy(q + dq) - w.potential_energy(q - dq)) / (2 * h)
    err = np.max(np.abs(tau + grad)) / np.max(np.abs(tau))
    assert err < 1e-8, f"max |tau + dV/dq| / max |tau| = {err:.2e}"
    assert np.all(tau[12:] == 0.0)  # stage and compliant: no wire acts on them
    # force and reaction: the translation rows (world-axis forces) of floor and base cancel
    np.testing.assert_allclose(tau[FLOOR][:3], -tau[BASE][:3], rtol=1e-12, atol=1e-9)


def test_damping_forces_are_axial_and_proportional_to_the_elongation_rate(avis):
    w_spring = legs(avis, damping=False)
    w = legs(avis)
    q = generic_pose()
    v = np.random.default_rng(1).normal(scale=[1e-2] * 6 + [1e-2] * 6 + [1e-2] * 2)
    tension, _, tau = w.forces(q, v)
    tension0, _, tau0 = w_spring.forces(q, v)
    # l_dot by finite differences of the lengths along v
    h = 1e-4  # q moves by about 1e-6
    l_plus = w_spring.forces(q + h * v, v)[1]
    l_minus = w_spring.forces(q - h * v, v)[1]
    ldot = (l_plus - l_minus) / (2 * h)
    np.testing.assert_allclose(tension - tension0, D_AXIAL * ldot, rtol=1e-6, atol=1e-9)
    # the damping part of tau is the actuator map of the damping tensions with the sign of a pull
    np.testing.assert_allclose(tau - tau0, -w.actuator_forces(q, D_AXIAL * ldot), rtol=1e-6, atol=1e-8)


def test_actuator_forces_do_the_work_of_the_leg_forces(avis):
    """tau_act . v = sum F_i l_dot_i for any v: tau_act = (dl/dq)^T F, dl/dq by finite differences."""
    w = legs(avis)
    q = generic_pose()
    force = np.array([3.0, -2.0, 1.0, 4.0, -5.0, 0.5])
    tau = w.actuator_forces(q, force)
    h = 1e-7
    dl_dq = np.zeros((6, 14))
    for j in range(14):
        dq = np.zeros(14)
        dq[j] = h
        dl_dq[:, j] = (w.forces(q + dq, np.zeros(14))[1] - w.forces(q - dq, np.zeros(14))[1]) / (2 * h)
    np.testing.assert_allclose(tau, dl_dq.T @ force, rtol=0, atol=1e-6 * np.max(np.abs(tau)))
    np.testing.assert_allclose(w.leg_jacobian(q), dl_dq, rtol=0, atol=1e-7)


# -- small-motion stiffness -------------------------------------------------------------------
def hand_leg_jacobian() -> np.ndarray:
    """Rows [u^T, (p x u)^T] on the base's translations and rotations, at q = 0."""
    floor, base = layout()
    u = (base - floor) / LENGTH
    return np.hstack([u, np.cross(base, u)])


def test_stiffness_and_damping_at_rest_are_the_leg_jacobians_congruence(avis):
    w = legs(avis, lateral=False)
    j = hand_leg_jacobian()
    h = 1e-7
    q0 = np.zeros(14)
    k_fd = np.zeros((6, 6))
    d_fd = np.zeros((6, 6))
    for c, col in enumerate(BASE):
        dq = np.zeros(14)
        dq[col] = h
        k_fd[:, c] = (w.forces(q0 + dq, q0)[2][BASE] - w.forces(q0 - dq, q0)[2][BASE]) / (2 * h)
        d_fd[:, c] = w.forces(q0, dq / h)[2][BASE]
    k_hand = -j.T @ np.diag(K_AXIAL) @ j
    np.testing.assert_allclose(k_fd, k_hand, rtol=0, atol=1e-6 * np.max(np.abs(k_hand)))
    np.testing.assert_allclose(d_fd, -j.T @ np.diag(D_AXIAL) @ j, rtol=0, atol=1e-9 * np.max(D_AXIAL))
    assert np.linalg.matrix_rank(j) == 6  # the layout is an exact constraint
    np.testing.assert_allclose(w.leg_jacobian(q0)[:, BASE], j, atol=1e-14)
    np.testing.assert_allclose(w.actuator_forces(q0, K_AXIAL)[BASE], j.T @ K_AXIAL, rtol=1e-12)


# -- energy balance of the free base ----------------------------------------------------------
def integrate(avis: AvisModel, damping: bool, duration: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """RK4 of the base, stage and compliant mode under the wires alone, gravity off, floor held.

    Returns the energy (kinetic + spring) and the damper dissipation integral at every step.
    """
    w = legs(avis, damping=damping)
    c = D_AXIAL if damping else np.zeros(6)
    model = pin.Model(avis.model)
    model.gravity.linear = np.zeros(3)
    data = model.createData()
    q = generic_pose() * 0.05
    q[FLOOR] = [1e-3, 0.0, -1e-3, 0.02, -0.01, 0.015]  # held, not at zero
    q[BASE] = [2e-4, -3e-4, 5e-4, 5e-3, -8e-3, 6e-3]
    v = np.zeros(14)
    v[BASE] = [2e-3, -1e-3, 3e-3, 0.02, 0.01, -0.03]
    v[12:] = [1e-3, 0.0]

    def rate(x: np.ndarray) -> np.ndarray:
        qq, vv = x[:14], x[14:28]
        _, _, tau = w.forces(qq, vv)
        a = avis.from_pinocchio(pin.aba(model, data, avis.to_pinocchio(qq), avis.to_pinocchio(vv),
                                        avis.to_pinocchio(tau)))
        out = np.zeros_like(x)
        out[6:14] = vv[6:]
        out[20:28] = a[6:]  # the floor stays where it is
        out[28] = float(c @ w.elongation_rates ** 2)  # damper power
        return out

    x = np.concatenate([q, v, [0.0]])
    steps = int(round(duration / dt))
    energy, dissipated = np.zeros(steps + 1), np.zeros(steps + 1)

    def total(x: np.ndarray) -> float:
        qq, vv = x[:14], x[14:28]
        return avis.kinetic_energy(qq, vv) + w.potential_energy(qq)

    energy[0] = total(x)
    for i in range(steps):
        k1 = rate(x)
        k2 = rate(x + 0.5 * dt * k1)
        k3 = rate(x + 0.5 * dt * k2)
        k4 = rate(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        energy[i + 1], dissipated[i + 1] = total(x), x[28]
    return energy, dissipated


@pytest.mark.slow
def test_energy_is_conserved_without_dampers(avis):
    energy, _ = integrate(avis, False, duration=0.05, dt=2e-5)
    drift = np.max(np.abs(energy - energy[0])) / energy[0]
    assert drift < 1e-11, f"relative energy drift {drift:.2e}"


@pytest.mark.slow
def test_energy_lost_is_the_damper_dissipation(avis):
    energy, dissipated = integrate(avis, True, duration=0.2, dt=4e-5)
    assert energy[-1] < 0.5 * energy[0], "the dampers should take a good part of the energy"
    balance = np.max(np.abs(energy + dissipated - energy[0])) / energy[0]
    assert balance < 1e-10, f"relative error of the energy balance {balance:.2e}"


def test_a_coordinate_order_other_than_pinocchios_is_mapped_both_ways(avis):
    """With q_pin[index] = q the results are Pinocchio's, reordered: tau = tau_pin[index]."""
    floor, base = layout()
    index = np.random.default_rng(3).permutation(14)
    plain = WireLegs(avis.model, floor, base, K_AXIAL, D_AXIAL, K_LATERAL)
    mapped = WireLegs(avis.model, floor, base, K_AXIAL, D_AXIAL, K_LATERAL, coordinate_index=index)
    q_pin = generic_pose()
    v_pin = np.linspace(-1e-2, 1e-2, 14)
    tension, elongation, tau = plain.forces(q_pin, v_pin)
    tension_m, elongation_m, tau_m = mapped.forces(q_pin[index], v_pin[index])
    np.testing.assert_array_equal(tension_m, tension)
    np.testing.assert_array_equal(elongation_m, elongation)
    np.testing.assert_array_equal(tau_m, tau[index])
    force = np.arange(1.0, 7.0)
    np.testing.assert_array_equal(mapped.actuator_forces(q_pin[index], force), plain.actuator_forces(q_pin, force)[index])
    np.testing.assert_array_equal(mapped.leg_jacobian(q_pin[index]), plain.leg_jacobian(q_pin)[:, index])
    assert mapped.potential_energy(q_pin[index]) == plain.potential_energy(q_pin)
