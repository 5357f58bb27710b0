"""The loops as python-control systems (avis_mb.model.lti, controllers.lti, avis_mb.app.loops).

Cross-checks: the state-space plant against the linearisation evaluated here on its own; its
named signals; the discrete controllers against their continuous designs and the package's own
blocks; the closed loop's poles against controllers.skyhook.closed_loop_damping; the Pade loop
against base_responses' exact delays; the stage margins against test_loop_analysis's
python-control loops; the exact discrete closed loop against a sample-by-sample run of the
package's blocks and against the simulated plant; the .mat export.
"""

from __future__ import annotations

import argparse
import dataclasses

import control as ct
import numpy as np
import pytest
import scipy.io

from avis_mb import AvisModel
from avis_mb.app.loops import (base_loop, base_loop_gain, export_lti, add_commands, loop_margins, lti_systems,
                               stage_loop)
from avis_mb.model.coordinates import AXES, DYNAMIC
from avis_mb.model.delays import zoh
from avis_mb.model.errors import ConfigError
from avis_mb.model.lti import (boxcar_lti, frequency_response, plant_lti, sampled_plant_lti, transport_lti)
from controllers.filters import weak_integrator
from controllers.loop_analysis import base_responses, stage_margins
from controllers.lti import noise_shaping_lti, pid_plus_lti, skyhook_lti, weak_integrator_lti
from controllers.pid_plus import pid_plus
from controllers.skyhook import Skyhook, closed_loop_damping, skyhook_gains
from controllers.stage_adaptation import noise_shaping_tf
from controllers.tuning import SKYHOOK, Tunings

FS = 9000.0
F = np.array([0.05, 0.5, 5.0, 20.0, 35.0, 80.0, 155.0, 400.0, 1500.0, 4000.0])


def _reference_plant(model, f):
    """[a_i (6), x_m] per [u_v (6), i_m, a_f (6)] from AvisModel.linearize, written out here.

    x = [q_d, v_d], dx/dt = A x + B tau + E [q_f, v_f]; base force k_f / (L s + R) V, stage force
    k_f,m i_m, q_f = a_f / s^2, v_f = a_f / s; a_i = s v_b.
    """
    q0 = np.zeros(14)
    lin = model.linearize(q0, q0, model.bias_forces(q0, q0)[DYNAMIC])
    p = model.params
    out = np.zeros((len(f), 7, 13), dtype=complex)
    for i, fi in enumerate(f):
        s = 2j * np.pi * fi
        u = np.hstack([p.vcm.force_constant / (p.vcm.inductance * s + p.vcm.resistance) * lin.B[:, :6],
                       p.stage.force_constant * lin.B[:, 6:7], lin.E @ np.vstack([np.eye(6) / s**2, np.eye(6) / s])])
        x = np.linalg.solve(s * np.eye(16) - lin.A, u)
        out[i, :6], out[i, 6] = s * x[8:14], x[6]
    return out


def _rel(a, b, axis=0):
    """Largest |a - b| over the largest |b| along ``axis``."""
    scale = np.max(np.abs(b), axis=axis, keepdims=True)
    return float(np.max(np.abs(a - b) / np.where(scale > 0, scale, 1.0)))


def _rel_plant(a, b):
    """:func:`_rel` per input column, the base's six accelerations together and the encoder on its own.

    (A cross-axis entry that is zero but for rounding, 1e-19 of its column, has no relative error of
    its own.)
    """
    return max(_rel(a[:, :6], b[:, :6], axis=(0, 1)), _rel(a[:, 6:], b[:, 6:], axis=(0, 1)))


def test_the_plant_is_the_linearisation(model):
    """plant_lti's response equals the linearisation's with the VCMs and the floor's 1/s^2, 1/s (to 1e-9)."""
    ref = _reference_plant(model, F)
    sys = plant_lti(model)
    by_python_control = np.moveaxis(sys(2j * np.pi * F), -1, 0)
    assert _rel_plant(by_python_control, ref) < 1e-9
    assert _rel_plant(frequency_response(sys, F), ref) < 1e-9
    vel = np.moveaxis(plant_lti(model, base_output="velocity")(2j * np.pi * F), -1, 0)
    vel[:, :6] *= 2j * np.pi * F[:, None, None]
    assert _rel(vel[:, :6], ref[:, :6], axis=(0, 1)) < 1e-12  # s v_i: no cancellation at low frequency
    # E's own inputs: the floor pose and velocity, columns [q_f, qd_f]
    s = 2j * np.pi * F
    st = frequency_response(plant_lti(model, floor="state"), F)
    assert _rel_plant(st[:, :, 7:13] / s[:, None, None] ** 2 + st[:, :, 13:19] / s[:, None, None], ref[:, :, 7:]) < 1e-9


def test_the_signals_are_named_for_their_axes(model):
    """A unit voltage on x moves the base in x (not y); the floor's x moves it in x; the stage pushes back along x."""
    sys = plant_lti(model)
    G = frequency_response(sys, [10.0, 0.5, 2000.0])
    i_in, i_out = sys.input_labels.index, sys.output_labels.index
    assert sys.input_labels[:7] == [f"u_v[{a}]" for a in AXES] + ["i_m"]
    assert sys.input_labels[7:] == [f"a_f[{a}]" for a in AXES]
    assert sys.output_labels == [f"a_i[{a}]" for a in AXES] + ["x_m"]
    for ax, other in (("x", "y"), ("y", "x"), ("z", "x"), ("theta_z", "theta_x")):
        g = G[0, i_out(f"a_i[{ax}]"), i_in(f"u_v[{ax}]")]
        assert abs(g) > 1e-3 and abs(G[0, i_out(f"a_i[{other}]"), i_in(f"u_v[{ax}]")]) < 1e-3 * abs(g)
        # below the suspension's modes the base follows the floor, axis by axis
        assert abs(G[1, i_out(f"a_i[{ax}]"), i_in(f"a_f[{ax}]")] - 1) < 0.05
        assert abs(G[1, i_out(f"a_i[{other}]"), i_in(f"a_f[{ax}]")]) < 0.05
    # far above the modes the base takes the stage force's reaction, -k_f,m i_m along x over its mass
    push = G[2, i_out("a_i[x]"), i_in("i_m")]
    assert abs(push.imag) < 0.05 * abs(push) and push.real < 0
    assert abs(G[2, i_out("a_i[y]"), i_in("i_m")]) < 1e-6 * abs(push)


def test_the_discrete_controllers_are_the_blocks_and_their_designs(model):
    """Discrete systems hold the blocks' matrices, and equal the bilinear images of the continuous ones."""
    dt, p = 1 / FS, model.params
    ref = Skyhook(skyhook_gains(model), p.vcm.force_constant, p.vcm.resistance, FS)
    sky = skyhook_lti(model, dt=dt)
    assert sky.input_labels == [f"a_i[{a}]" for a in AXES] and sky.output_labels == [f"u_v[{a}]" for a in AXES]
    np.testing.assert_array_equal(sky.A, np.kron(np.eye(6), ref.velocity.A))
    np.testing.assert_array_equal(np.diag(sky.C), ref.gain_v * ref.velocity.C[0, 0])
    st = p.stage
    blk = pid_plus(st.body.mass / st.force_constant, FS)
    pid = pid_plus_lti(p, dt=dt)
    np.testing.assert_array_equal(pid.A, blk.A)
    np.testing.assert_array_equal(pid.D, blk.D)
    wi = weak_integrator_lti("a_f", axes=("z",), dt=dt)
    np.testing.assert_array_equal(wi.A, weak_integrator(fs_hz=FS, channels=1).A)
    assert wi.output_labels == ["v_f_hat[z]", "q_f_hat[z]"]
    z = np.exp(2j * np.pi * F[:-1] / FS)
    for cont, disc in ((skyhook_lti(model), sky), (pid_plus_lti(p), pid), (weak_integrator_lti("a_f"),
                                                                           weak_integrator_lti("a_f", dt=dt)),
                       (noise_shaping_lti("base"), noise_shaping_lti("base", dt=dt)),
                       (noise_shaping_lti("stage"), noise_shaping_lti("stage", dt=dt))):
        # the bilinear map s = 2 fs (z - 1) / (z + 1) of the continuous design
        a = np.moveaxis(cont(2 * FS * (z - 1) / (z + 1), squeeze=False), -1, 0)
        b = frequency_response(disc, F[:-1])
        assert _rel(b, a) < 1e-9, cont.name
    # the continuous designs: H = 1 / (s + 1) in the skyhook, N's band-pass
    s = 2j * np.pi * 35.0
    c = skyhook_gains(model)
    assert sky.dt == dt and np.allclose(skyhook_lti(model)(s)[2, 2], -c[2] * p.vcm.resistance / p.vcm.force_constant
                                        / (s + 1), rtol=1e-12)
    num, den = noise_shaping_tf(low_order=6)
    assert noise_shaping_lti("base")(s)[0, 0] == pytest.approx(np.polyval(num, s) / np.polyval(den, s), rel=1e-12)


def test_a_runs_tunings_reach_the_objects(model):
    """A changed tuning (skyhook zeta and order, PID+ crossover) gives the blocks the controller would build with it,
    and base_responses and the stage loop follow it."""
    t = Tunings().with_values({"skyhook.zeta": 0.5, "skyhook.integrator_order": 2, "pid_plus.crossover_hz": 80.0})
    p = model.params
    ref = Skyhook(skyhook_gains(model, 0.5), p.vcm.force_constant, p.vcm.resistance, FS, order=2)
    sky = skyhook_lti(model, t.skyhook, dt=1 / FS)
    np.testing.assert_array_equal(sky.A, np.kron(np.eye(6), ref.velocity.A))
    np.testing.assert_array_equal(sky.C[0, :2], ref.gain_v[0] * ref.velocity.C[0])
    blk = pid_plus(p.stage.body.mass / p.stage.force_constant, FS, crossover_hz=80.0)
    np.testing.assert_array_equal(pid_plus_lti(p, t.pid_plus, dt=1 / FS).A, blk.A)
    f = np.array([10.0, 40.0])
    a = base_responses(model, f, skyhook=True, tunings=t).transmissibility
    b = base_responses(model, f, skyhook=True, tunings=t.with_values({"skyhook.zeta": 0.7}), skyhook_zeta=0.5)
    np.testing.assert_array_equal(a, b.transmissibility)
    assert _rel(a, base_responses(model, f, skyhook=True).transmissibility, axis=(0, 1, 2)) > 0.01
    m = loop_margins(stage_loop(p, delay="pade", holds=0, tunings=t)[0])
    assert 75 < m.gain_crossover_hz[0] < 85  # the PID+ tuned for 80 Hz


def test_the_pade_delays_approach_the_exact_ones():
    """e^{-sT} and the boxcar (1 - e^{-sT}) / (sT) by Pade order 3: within about 1e-6 of the exact response per
    sample and per boxcar up to 1 kHz (two of each here)."""
    dt, f = 1 / FS, np.array([1.0, 100.0, 1000.0])
    w = 2j * np.pi * f
    tr = frequency_response(transport_lti(2, dt, ["u"], ["y"], pade_order=3), f)[:, 0, 0]
    assert np.max(np.abs(tr - np.exp(-2 * w * dt))) < 3e-6
    box = frequency_response(boxcar_lti(dt, ["u"], ["y"], pade_order=3, holds=2), f)[:, 0, 0]
    assert np.max(np.abs(box - zoh(f, FS) ** 2)) < 3e-6
    exact = frequency_response(transport_lti(2, dt, ["u"], ["y"]), f)[:, 0, 0]
    assert np.max(np.abs(exact - np.exp(-2 * w * dt))) < 1e-12


def test_the_closed_loop_poles_are_closed_loop_damping(model):
    """Skyhook on the plant with a vanishing VCM inductance (1 nH: the coil's pole at 4e9 rad/s), a vanishing
    weak-integrator cut-off (1e-9 rad/s) and no delay: its modes are closed_loop_damping's (ideal F = -c v_b)
    to 1e-6; the exact discrete loop is stable."""
    ideal = AvisModel(model.params.with_values({"vcm.inductance": 1e-9}))
    plant = plant_lti(ideal, floor="none")
    sky = skyhook_lti(ideal, dataclasses.replace(SKYHOOK, integrator_cutoff_rad_s=1e-9))
    cl = ct.interconnect([plant, sky], inplist=[f"plant.u_v[{a}]" for a in AXES] + ["plant.i_m"], outlist=["plant.x_m"])
    lam = cl.poles()
    lam = lam[(lam.imag > 0) & (np.abs(lam) > 1.0)]
    order = np.argsort(np.abs(lam))
    f_n, zeta = np.abs(lam[order]) / (2 * np.pi), (-lam.real / np.abs(lam))[order]
    f_ref, zeta_ref = closed_loop_damping(ideal, skyhook_gains(ideal))
    assert len(f_n) == len(f_ref) == 8
    np.testing.assert_allclose(f_n, f_ref, rtol=1e-6)
    np.testing.assert_allclose(zeta, zeta_ref, rtol=1e-6)
    assert np.max(zeta_ref[:6]) > 0.5  # the skyhook damps the base's modes
    # the loop as the controller runs it: every pole inside the unit circle, none of the floor's
    ex = base_loop(model, delay="exact", floor=False)
    assert ex.dt == 1 / FS and np.max(np.abs(ex.poles())) < 1.0


def test_the_skyhook_loop_gain_is_the_closed_loops_sensitivity(model):
    """Broken at one axis's command, every other loop closed: 1 / (1 + L) is the closed loop's sensitivity there,
    (u_sky + d_v) / d_v on that axis (to 1e-9, measured 1e-14); its margins are positive at the upper crossover."""
    z = np.exp(2j * np.pi * np.array([5.0, 35.0, 80.0, 300.0, 1000.0]) / FS)
    cl = base_loop(model, delay="exact", floor=False)
    G = np.moveaxis(cl(z), -1, 0)
    for ax in ("x", "theta_y"):
        L = base_loop_gain(model, ax)(z)
        S = 1 + G[:, cl.output_labels.index(f"u_sky[{ax}]"), cl.input_labels.index(f"d_v[{ax}]")]
        assert np.max(np.abs(S * (1 + L) - 1)) < 1e-9
    m = loop_margins(base_loop_gain(model, "z"))
    assert 30 < m.phase_margins_deg[-1] < 90 and m.gain_margins_db[0] > 6


def test_the_pade_loop_is_base_responses(model):
    """The continuous closed loop (Pade delays, interconnected) against base_responses (exact delays, on the grid):
    transmissibility a_f -> a_i and secondary path d_v -> a_i_meas within 1e-9 of the largest entry with Pade
    order 5 from 0.5 Hz to 1 kHz (measured 3e-12 at 0.5 Hz, 8e-12 at 1 kHz), 1e-5 with order 3 (3e-6 at 1 kHz)."""
    f = np.array([0.5, 5.0, 35.0, 155.0, 400.0, 1000.0])
    ref = base_responses(model, f, skyhook=True)
    for order, pick, tol in ((5, slice(None), 1e-9), (3, [2, 5], 1e-5)):
        cl = base_loop(model, delay="pade", pade_order=order)
        G = np.moveaxis(cl(2j * np.pi * f[pick], squeeze=False), -1, 0)  # a solve per frequency
        i_in, i_out = cl.input_labels.index, cl.output_labels.index
        a_f, d_v = [i_in(f"a_f[{a}]") for a in AXES], [i_in(f"d_v[{a}]") for a in AXES]
        a_i, a_m = [i_out(f"a_i[{a}]") for a in AXES], [i_out(f"a_i_meas[{a}]") for a in AXES]
        T, Tv = G[:, a_i][:, :, a_f], G[:, a_m][:, :, d_v]
        assert _rel(T, ref.transmissibility[pick], axis=(1, 2)) < tol
        assert _rel(Tv, ref.voltage[pick], axis=(1, 2)) < tol
    # with one sample less on every path the two disagree: the test tells the delays apart
    assert _rel(T, base_responses(model, f[pick], skyhook=True, delay_samples=1.0).transmissibility,
                axis=(1, 2)) > 1e-3


def test_the_stage_margins_are_python_controls(params):
    """The stage loop from the objects.  In the thesis's sampled form (ZOH K and P, one sample) its margins are
    those of test_loop_analysis's python-control loop; in the continuous form with the exact two-sample delay
    (here Pade order 5) those of stage_margins (which test_loop_analysis holds against python-control's
    frequency-response margins of that loop) and of python-control's on this loop's own response."""
    import warnings

    from test_loop_analysis import _python_control_margins

    L, _ = stage_loop(params, delay="exact", transport_samples=1, pid_method="zoh")
    m, ref = loop_margins(L), _python_control_margins(params, "thesis")
    assert m.phase_margins_deg[0] == pytest.approx(ref["pm"], abs=1e-5)
    assert m.gain_crossover_hz[0] == pytest.approx(ref["f_pm"], rel=1e-6)
    low = [(g, f) for g, f in zip(m.gain_margins_db, m.phase_crossover_hz) if f < 1000]
    assert len(low) == len(ref["gm"]) == 3
    for (g, f), g_ref, f_ref in zip(low, ref["gm"], ref["f_gm"]):
        assert g == pytest.approx(g_ref, abs=1e-3) and f == pytest.approx(f_ref, rel=1e-5)
    L, _ = stage_loop(params, delay="pade", pade_order=5, holds=0)
    m, pkg = loop_margins(L), stage_margins(params)
    assert m.phase_margins_deg[0] == pytest.approx(pkg.phase_margin_deg, abs=1e-4)
    assert m.gain_crossover_hz[0] == pytest.approx(pkg.crossover_hz, rel=1e-4)
    for g, f, g_pkg, f_pkg in zip(m.gain_margins_db, m.phase_crossover_hz, pkg.gain_margins_db, pkg.gain_margin_hz):
        assert g == pytest.approx(g_pkg, abs=0.005) and f == pytest.approx(f_pkg, rel=1e-4)
    w = 2 * np.pi * np.geomspace(1.0, 1000.0, 3000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        gm, pm, _, w_pc, w_gc, _ = ct.stability_margins(ct.frd(L(1j * w), w), returnall=True)
    assert float(np.ravel(pm)[0]) == pytest.approx(m.phase_margins_deg[0], abs=0.01)
    for g, f in zip(20 * np.log10(gm), np.asarray(w_pc) / (2 * np.pi)):
        assert min(abs(f - x) / f for x in m.phase_crossover_hz) < 1e-3
        assert min(abs(g - x) for x in m.gain_margins_db) < 0.01


def _run_blocks(model, u, n_adc, n_dac):
    """The loop stepped here sample by sample with the package's own discrete blocks.

    Sampled plant (its matrices), Skyhook and PID+ blocks (controllers.skyhook, controllers.pid_plus),
    ring buffers for the ADC and the DAC; ``u`` rows [a_f (6), d_v (6), r, d_i].  Returns rows
    [a_i (6), a_i_meas (6), x_m, u_sky (6), i_pid].
    """
    p = model.params
    pl = sampled_plant_lti(model)
    sky = Skyhook(skyhook_gains(model), p.vcm.force_constant, p.vcm.resistance, FS)
    pid = pid_plus(p.stage.body.mass / p.stage.force_constant, FS)
    x = np.zeros(pl.nstates)
    meas = [np.zeros(8)] * n_adc  # [a_i (6), x_m, r] as read n_adc samples later
    cmds = [np.zeros(7)] * n_dac  # [voltages, current] applied n_dac samples later
    out = np.zeros((len(u), 20))
    for k, row in enumerate(u):
        y = pl.C @ x
        meas.append(np.r_[y, row[12]])
        m = meas.pop(0)
        v = sky.step(m[:6]).copy()
        i = pid.step(np.array([m[7] - m[6]]))[0, 0]
        cmds.append(np.r_[v + row[6:12], i + row[13]])
        c = cmds.pop(0)
        out[k] = np.r_[y[:6], m[:6], y[6], v, i]
        x = pl.A @ x + pl.B @ np.r_[c, row[:6]]
    return out


def test_the_exact_loop_is_the_blocks_sample_by_sample(model):
    """base_loop(delay="exact") equals the package's blocks run sample by sample, to 1e-9 of each signal's peak."""
    n = 1200
    rng = np.random.default_rng(3)
    u = np.zeros((n, 14))
    u[:, 0:6] = 1e-3 * rng.standard_normal((n, 6))  # floor
    u[20, 8] = 1.0  # a voltage pulse on z
    u[:, 6] = 0.1 * (np.arange(n) >= 50)  # a voltage step on x
    u[:, 12] = 1e-6 * (np.arange(n) >= 100)  # a reference step
    u[300, 13] = 0.01  # a current pulse
    cl = base_loop(model, delay="exact")
    io = model.params.io
    ref = _run_blocks(model, u, io.adc_delay_samples, io.dac_delay_samples)
    names = ([f"a_f[{a}]" for a in AXES] + [f"d_v[{a}]" for a in AXES] + ["r", "d_i"])
    order = [cl.input_labels.index(s) for s in names]
    U = np.zeros((cl.ninputs, n))
    U[order] = u.T
    y = ct.forced_response(cl, T=np.arange(n) / FS, U=U).outputs
    outs = ([f"a_i[{a}]" for a in AXES] + [f"a_i_meas[{a}]" for a in AXES] + ["x_m"] + [f"u_sky[{a}]" for a in AXES]
            + ["i_pid"])
    got = y[[cl.output_labels.index(s) for s in outs]].T
    err = np.max(np.abs(got - ref), axis=0) / np.max(np.abs(ref), axis=0)
    assert np.max(err) < 1e-9, dict(zip(outs, err))


def test_the_exact_loop_is_the_simulated_loop(tmp_path, model):
    """The exact discrete loop against the simulated plant (RK4, nonlinear, at its static equilibrium) with the
    package's controller, skyhook and PID+ on, feedforwards off, a reference step of 1 um: the encoder and the
    stage current within 1e-6 of their peaks, the measured base acceleration within 1e-5 (x) and 1e-4 (theta_y)."""
    from avis_mb.io.loop import run_loop
    from avis_mb.io.runlog import RunLog, read_log
    from avis_mb.io.sim_io import SimulatedIO
    from avis_mb.sim.plant import Plant
    from controllers.avis_controller import AvisController

    class Step:
        """r = 1 um from t = 0; the controller reads it at t - adc T for the PID+, as a reference generator."""

        k = 0

        def at(self, t):
            return np.array([1e-6 if t >= -1e-12 else 0.0, 0.0, 0.0, 0.0])

        def step(self):
            self.k += 1
            return self.at((self.k - 1) / FS)

    n = 900
    plant = Plant(model, FS)
    plant.static_equilibrium()
    ctrl = AvisController(model, skyhook=True, base_ff=None, stage_ff=False, reference=Step())
    run_loop(SimulatedIO(plant, None, noise=False), ctrl, Step(), n, RunLog(tmp_path / "s.h5", {"fs_hz": FS}))
    data = read_log(tmp_path / "s.h5")
    cl = base_loop(model, delay="exact", floor=False)
    U = np.zeros((cl.ninputs, n))
    U[cl.input_labels.index("r")] = 1e-6
    y = ct.forced_response(cl, T=np.arange(n) / FS, U=U).outputs
    adc = model.params.io.adc_delay_samples
    x_meas = np.r_[np.zeros(adc), y[cl.output_labels.index("x_m")][:n - adc]]
    a_meas = y[[cl.output_labels.index(f"a_i_meas[{a}]") for a in AXES]].T
    assert np.max(np.abs(data["x_m_meas"] - x_meas)) < 1e-6 * np.max(np.abs(x_meas))  # measured 2e-8
    assert np.max(np.abs(data["u_stage"] - y[cl.output_labels.index("i_pid")])) < 1e-6 * np.max(np.abs(data["u_stage"]))
    for j, tol in ((0, 1e-5), (4, 1e-4)):  # the stage's reaction in x and theta_y (measured 1.2e-6, 3.1e-5)
        assert np.max(np.abs(a_meas[:, j])) > 1e-4  # a real signal
        assert np.max(np.abs(data["a_i_meas"][:, j] - a_meas[:, j])) < tol * np.max(np.abs(a_meas[:, j]))


def test_the_export_round_trips(tmp_path, model):
    """export_lti's .mat holds every system's matrices, sample time and signal names (scipy.io.loadmat)."""
    path = export_lti(tmp_path / "lti.mat", model=model)
    mat = scipy.io.loadmat(path, simplify_cells=True)
    systems = lti_systems(model)
    assert sorted(mat["info"]["systems"]) == sorted(systems)
    for name in ("plant", "plant_sampled", "skyhook_d", "pid_plus", "base_loop", "stage_loop"):
        sys, got = systems[name], mat[name]
        for k in "ABCD":
            np.testing.assert_array_equal(np.atleast_2d(got[k]).reshape(getattr(sys, k).shape), getattr(sys, k))
        assert got["dt"] == (sys.dt if sys.isdtime(strict=True) else 0.0)
        assert list(np.atleast_1d(got["InputName"])) == sys.input_labels
        assert list(np.atleast_1d(got["OutputName"])) == sys.output_labels
    assert mat["base_loop"]["dt"] == 1 / FS and mat["plant"]["dt"] == 0.0
    assert mat["info"]["delay"] == "exact" and mat["info"]["fs_hz"] == FS


def test_export_lti_refuses_an_existing_file(tmp_path):
    """avis export-lti: an existing --out is refused and left as it was; an unknown --delay is argparse's error."""
    parser = argparse.ArgumentParser(prog="avis")
    add_commands(parser.add_subparsers(dest="command", required=True))
    out = tmp_path / "old.mat"
    out.write_bytes(b"keep")
    args = parser.parse_args(["export-lti", "--out", str(out)])
    with pytest.raises(ConfigError, match="exists"):
        args.func(args)
    assert out.read_bytes() == b"keep" and sorted(p.name for p in tmp_path.iterdir()) == ["old.mat"]
    with pytest.raises(ConfigError, match="folder"):
        export_lti(tmp_path / "missing" / "x.mat")
    with pytest.raises(SystemExit):
        parser.parse_args(["export-lti", "--out", str(tmp_path / "n.mat"), "--delay", "soon"])
