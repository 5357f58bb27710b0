"""The simulated plant: the nonlinear Pinocchio model with base VCMs and a current-driven stage.

State: the 8 dynamic coordinates, their velocities and the six base VCM
currents, ``x = [q_d (8), v_d (8), i (6)]``.  Per controller sample the command
(base VCM voltages, stage current) is held (zero-order hold).  The VCM currents
obey the linear ``L di/dt + R i = V``, so under the held voltage they are
integrated exactly, ``i(s) = V/R + (i_0 - V/R) exp(-s R / L)``; the mechanics
are integrated with ``substeps`` classical RK4 steps per sample (default 1,
dt = 1/fs) that see these currents at their stage times.  Fixed step
(repeatable, real-time-like cost), fourth order, and with the fastest pole, the
VCM's R / (2 pi L) = 318 Hz, taken exactly, the fastest dynamics RK4 sees is the
156 Hz compliant mode (omega dt = 0.11, far inside RK4's stability region).
Against 32 substeps, one step per sample is within 2e-7 (positions) and 5e-7
(velocities) relative over 0.2 s of white-noise voltages (``scripts/bench_sim.py``
prints the comparison; the tests bound it).  By default a sample is one
compiled call (``backend``).

Base VCMs are voltage-driven: ``L di/dt + R i = V`` and ``F = k_f i`` (3.26); the
stage VCM is current-driven, ``F = k_f,m I``.  Voltages and currents are
clipped at the parameter set's limits (``vcm.voltage_limit``,
``stage.current_limit``) and the clipped samples counted.  The floor is
prescribed per sample (pose, velocity, acceleration; a second-order Taylor
expansion inside the sample).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from avis_mb.model.coordinates import DYNAMIC, FLOOR
from avis_mb.model.errors import ConfigError
from avis_mb.model.integrators import rk4_held_voltage
from avis_mb.model import kernel as model_kernel
from avis_mb.sim import kernel
from avis_mb.sim.kernel import actuate_sample, sense_sample
from avis_mb.model.multibody import AvisModel

__all__ = ["Plant"]

Array = NDArray[np.float64]


class Plant:
    """Fixed-step simulation of the AVIS at the controller rate.

    Parameters
    ----------
    model : AvisModel
        The plant's model (its parameter set is the "true" one).
    fs_hz : float
        Controller sample rate [Hz].
    substeps : int
        RK4 steps per sample (default 1, i.e. dt = 1 / fs).
    backend : str
        "compiled" (default): the closed-form equations of motion of
        :mod:`avis_mb.model.kernel`, one compiled call per sample (they equal
        Pinocchio's to 1e-15, see the tests); "pinocchio": Pinocchio's ABA
        from Python at every RK4 stage (the reference, about 20x slower).

    Raises
    ------
    ConfigError
        If ``backend`` is neither "compiled" nor "pinocchio".
    """

    def __init__(self, model: AvisModel, fs_hz: float | None = None, substeps: int = 1, backend: str = "compiled") -> None:
        if fs_hz is None:
            fs_hz = float(model.params.io.fs_hz)
        if backend not in ("compiled", "pinocchio"):
            raise ConfigError(f"unknown plant backend '{backend}'; choose 'compiled' or 'pinocchio'")
        self.backend = backend
        self.model = model
        p = model.params
        self.fs_hz, self.substeps = fs_hz, substeps
        self.dt = 1.0 / (fs_hz * substeps)
        self.t = 0.0
        self._kf, self._R, self._L = p.vcm.force_constant, p.vcm.resistance, p.vcm.inductance
        self._kf_m = p.stage.force_constant
        self._v_lim, self._i_lim = p.vcm.voltage_limit, p.stage.current_limit
        self.clipped_samples = 0
        # state, floor, held command and work in one buffer, parameters in another (see avis_mb.sim.kernel)
        self._S = np.zeros(kernel.S_SIZE)
        self._P = model_kernel.pack_parameters(model, fs_hz, substeps)
        S = self._S
        self.x = S[kernel.S_X:kernel.S_X + 22]
        """State [q_d (8), v_d (8), VCM currents (6)] [m, rad; m/s, rad/s; A]."""
        self.wrench = S[kernel.S_WRENCH:kernel.S_WRENCH + 6]
        """Direct disturbance wrench on the base [N, N m], held like the command."""
        self.floor_state = S[kernel.S_FLOOR:kernel.S_FLOOR + 18].reshape(3, 6)
        """Floor pose, velocity and acceleration at the current sample (rows) [m, rad; /s; /s^2]."""
        self._v_cmd = S[kernel.S_VCMD:kernel.S_VCMD + 6]  # held (clipped) VCM voltages
        self._gen = S[kernel.S_GEN:kernel.S_GEN + 8]  # held generalised forces: wrench (6), stage force, 0
        self._f = S[kernel.S_F:kernel.S_F + 24].reshape(3, 8)  # floor forces over the sample, f0 + s (f1 + s f2)
        self._acc = S[kernel.S_ACC:kernel.S_ACC + 8]
        self._K_dd = np.ascontiguousarray(model.K[np.ix_(DYNAMIC, DYNAMIC)])
        self._D_dd = np.ascontiguousarray(model.D[np.ix_(DYNAMIC, DYNAMIC)])
        self._K_df = np.ascontiguousarray(model.K[np.ix_(DYNAMIC, FLOOR)])
        self._D_df = np.ascontiguousarray(model.D[np.ix_(DYNAMIC, FLOOR)])
        self._kernel = kernel
        if backend == "pinocchio":  # Pinocchio's joint order, mapped by name
            self._pm, self._pd = model.model, model.model.createData()
            self._dp = model.pinocchio_index[DYNAMIC]
            if np.all(np.diff(self._dp) == 1):
                self._dp = slice(int(self._dp[0]), int(self._dp[0]) + 8)
            self._qp, self._vp, self._tau_full = np.zeros(14), np.zeros(14), np.zeros(14)
            self._g, self._dx = np.zeros(8), np.zeros(16)

    # -- state access -------------------------------------------------------------------
    @property
    def q(self) -> Array:
        """14 coordinates (floor at the current sample)."""
        q = np.zeros(14)
        q[FLOOR] = self.floor_state[0]
        q[DYNAMIC] = self.x[:8]
        return q

    def q_into(self, out: Array) -> Array:
        """The 14 coordinates (floor at the current sample) into ``out`` (14,), without allocating.

        Parameters
        ----------
        out : ndarray, shape (14,)

        Returns
        -------
        ndarray
            ``out`` [m, rad].
        """
        out[FLOOR] = self.floor_state[0]
        out[DYNAMIC] = self.x[:8]
        return out

    @property
    def v(self) -> Array:
        """14 velocities (floor at the current sample)."""
        v = np.zeros(14)
        v[FLOOR] = self.floor_state[1]
        v[DYNAMIC] = self.x[8:16]
        return v

    @property
    def stage_force(self) -> float:
        """The held stage VCM force [N] (after the current limit)."""
        return float(self._gen[6])

    def acceleration_into(self, out: Array) -> Array:
        """Accelerations of the 8 dynamic coordinates at the current state and command, into ``out`` (8,).

        The instantaneous accelerations at the start of the sample (floor forces at s = 0), with the
        held command and wrench and the present VCM currents.

        Parameters
        ----------
        out : ndarray, shape (8,)
            Filled in place.

        Returns
        -------
        ndarray, shape (8,)
            ``out``: accelerations [base 6, dx_m, dz_c] [m/s^2, rad/s^2].
        """
        if self.backend == "compiled":
            out[:] = self._kernel.acceleration(self._S, self._P)
        else:
            self._prepare_floor()
            out[:] = self._rhs(0.0, self.x, self.x[16:])[8:16]
        return out

    def acceleration(self) -> Array:
        """Accelerations of the 8 dynamic coordinates at the current state and command [m/s^2, rad/s^2].

        Returns
        -------
        ndarray, shape (8,)
            A new array, see :meth:`acceleration_into` [base 6, dx_m, dz_c] [m/s^2, rad/s^2].
        """
        return self.acceleration_into(np.zeros(8))

    def set_floor(self, q_f: Array, v_f: Array, a_f: Array) -> None:
        """Set the floor state of the current sample.

        Parameters
        ----------
        q_f : ndarray, shape (6,)
            Floor pose x y z theta_x theta_y theta_z [m, rad].
        v_f : ndarray, shape (6,)
            Floor velocity [m/s, rad/s].
        a_f : ndarray, shape (6,)
            Floor acceleration [m/s^2, rad/s^2].
        """
        fs = self.floor_state
        fs[0], fs[1], fs[2] = q_f, v_f, a_f

    def set_resistance(self, resistance: float) -> None:
        """Change the base VCMs' armature resistance [Ohm] (e.g. a temperature drift), from the next sample.

        The plant's R of (3.26) changes; the controller's model keeps its own value.

        Parameters
        ----------
        resistance : float
            New resistance R_i of all six base VCMs [Ohm].

        Raises
        ------
        ConfigError
            If ``resistance`` is not > 0.
        """
        if not resistance > 0:
            raise ConfigError(f"VCM resistance must be > 0 Ohm, got {resistance}")
        self._R = float(resistance)
        self._P[model_kernel.P_RESISTANCE] = self._R

    @property
    def resistance(self) -> float:
        """The base VCMs' armature resistance in use [Ohm]."""
        return self._R

    def set_state(self, q_d: Array, v_d: Array | None = None, currents: Array | None = None) -> None:
        """Set the dynamic coordinates, velocities and VCM currents.

        The next sensed base acceleration is then the instantaneous one (there is no previous
        velocity to difference against).

        Parameters
        ----------
        q_d : ndarray, shape (8,)
            Base pose (6), dx_m, dz_c [m, rad].
        v_d : ndarray, shape (8,), optional
            Their velocities [m/s, rad/s]; default zero.
        currents : ndarray, shape (6,), optional
            Base VCM currents [A]; default zero.
        """
        self.x[:8] = q_d
        self.x[8:16] = 0.0 if v_d is None else v_d
        self.x[16:] = 0.0 if currents is None else currents
        self._S[kernel.S_HAVE_PREV] = 0.0

    def static_equilibrium(self, voltages: Array | None = None, stage_current: float = 0.0,
                           iterations: int = 20) -> Array:
        """Move to rest at the static equilibrium under gravity, the held wrench and command.

        Newton iteration on the accelerations with the linearised model; the
        VCM currents are set to their steady state V / R.  Returns q_d.

        The velocities are set to zero and the command is held (clipped at the limits, as in
        :meth:`step`); the iteration stops when every acceleration is below 1e-12 in SI units.

        Parameters
        ----------
        voltages : ndarray, shape (6,), optional
            Held base VCM voltages [V]; default zero.
        stage_current : float, optional
            Held stage VCM current [A].
        iterations : int, optional
            Most Newton steps.

        Returns
        -------
        ndarray, shape (8,)
            The equilibrium q_d, base pose (6), dx_m, dz_c [m, rad] (a copy; the plant is left there).
        """
        v_cmd = np.zeros(6) if voltages is None else np.asarray(voltages, dtype=float)
        self.x[8:16] = 0.0
        self.x[16:] = v_cmd / self._R
        self._S[kernel.S_HAVE_PREV] = 0.0
        self._hold(v_cmd, stage_current)
        acc = np.zeros(8)
        for _ in range(iterations):
            self.acceleration_into(acc)
            if np.max(np.abs(acc)) < 1e-12:
                break
            tau = np.r_[self._kf * self.x[16:] + self.wrench, self._gen[6], 0.0]
            lin = self.model.linearize(self.q, self.v, tau)
            self.x[:8] -= np.linalg.solve(lin.A[8:, :8], acc)
        return self.x[:8].copy()

    # -- integration --------------------------------------------------------------------
    def _hold(self, voltages: Array, stage_current: float) -> None:
        """Zero-order hold of the command with the voltage and current limits (the Python path)."""
        v_cmd, lim = self._v_cmd, self._v_lim
        clipped = max(voltages.max(), -voltages.min()) > lim
        np.clip(voltages, -lim, lim, out=v_cmd)
        i_cmd = min(max(stage_current, -self._i_lim), self._i_lim)
        if clipped or i_cmd != stage_current:
            self.clipped_samples += 1
        self._gen[:6] = self.wrench
        self._gen[6], self._gen[7] = self._kf_m * i_cmd, 0.0

    def _prepare_floor(self) -> None:
        """Floor forces on the dynamic coordinates over the sample: f(s) = f0 + s (f1 + s f2)."""
        qf, vf, af = self.floor_state
        kdf, ddf = self._K_df, self._D_df
        self._f[0] = -(kdf @ qf + ddf @ vf)
        self._f[1] = -(kdf @ vf + ddf @ af)
        self._f[2] = -0.5 * (kdf @ af)

    def _rhs(self, tau_s: float, x: Array, currents: Array) -> Array:
        """d[q_d, v_d]/dt at time ``tau_s`` into the sample (Pinocchio's ABA); the floor enters through the suspension."""
        q, v, g = self._qp, self._vp, self._g
        q[self._dp] = x[:8]
        v[self._dp] = x[8:16]
        np.multiply(self._kf, currents, out=g[:6])
        g[:6] += self.wrench
        g[6] = self._gen[6]
        g[7] = 0.0
        f = self._f
        g += f[0] + tau_s * (f[1] + tau_s * f[2])
        g -= self._K_dd @ x[:8]
        g -= self._D_dd @ x[8:16]
        tf = self._tau_full
        tf[self._dp] = g
        a = pin.aba(self._pm, self._pd, q, v, tf)
        dx = self._dx
        dx[:8] = x[8:16]
        dx[8:16] = a[self._dp]
        return dx

    def step(self, voltages: Array, stage_current: float,
             floor: tuple[Array, Array, Array] | None = None) -> None:
        """Advance one controller sample with the command held.

        Parameters
        ----------
        voltages : ndarray, shape (6,)
            Base VCM voltages [V].
        stage_current : float
            Stage VCM current [A].
        floor : (q_f, v_f, a_f), optional
            Floor state at the start of the sample; if omitted, the last floor
            state continues (extrapolated at constant acceleration).
        """
        if floor is not None:
            self.set_floor(*floor)
        if self.backend == "compiled":
            if self._kernel.plant_sample(self._S, self._P, voltages, stage_current):
                self.clipped_samples += 1
            self.t += 1.0 / self.fs_hz
            return
        self._hold(voltages, stage_current)
        self._prepare_floor()
        self._S[kernel.S_VPREV:kernel.S_VPREV + 6] = self.x[8:14]
        self._S[kernel.S_HAVE_PREV] = 1.0
        self.x[:16], self.x[16:] = rk4_held_voltage(self._rhs, self.x[:16], self.x[16:], self._v_cmd, self._R, self._L,
                                                    self.dt, self.substeps)
        self._advance_floor()

    @property
    def kernel_buffers(self) -> tuple[Array, Array]:
        """(S, P): the compiled backend's state and parameter buffers (:mod:`avis_mb.sim.kernel`), advanced in place."""
        return self._S, self._P

    def sense_into(self, floor_rows: Array, k: int, adc: Array, noise: Array, resolution: float, truth: Array,
                   out: Array) -> None:
        """Sample k of the sensors through an ADC ring, in one compiled call (compiled backend's state).

        Loads the prescribed floor of sample k, senses floor and base accelerations (the base's as
        the mean over the sample just ended) and the quantised encoder, queues them in ``adc`` and
        reads the delayed row; see :func:`avis_mb.sim.kernel.sense_sample`.

        Parameters
        ----------
        floor_rows : ndarray, shape (N, 3, 6)
            Prescribed floor pose, velocity, acceleration per sample (empty: keep the floor state).
        k : int
            Sample number.
        adc : ndarray, shape (n, 13)
            ADC ring, n = ADC delay + 1 samples.
        noise : ndarray, shape (12,)
            Accelerometer noise of this sample (floor 6, base 6) [m/s^2, rad/s^2].
        resolution : float
            Encoder resolution [m]; 0: not quantised.
        truth : ndarray, shape (19,)
            Filled with the true a_i, a_f, q_i, dx_m of this sample.
        out : ndarray, shape (13,)
            Filled with the delayed ADC row [floor acc 6, base acc 6, encoder].
        """
        sense_sample(self._S, self._P, floor_rows, k, adc, noise, resolution, truth, out)

    def actuate(self, dac: Array, k: int, voltages: Array, stage_current: float) -> None:
        """Queue the command of sample k in the DAC ring and advance one sample with the delayed command.

        Parameters
        ----------
        dac : ndarray, shape (n, 7)
            DAC ring, n = DAC delay + 1 samples: [voltages 6, stage current].
        k : int
            Sample number.
        voltages : ndarray, shape (6,)
            Base VCM voltages of sample k [V].
        stage_current : float
            Stage current of sample k [A].
        """
        if self.backend == "compiled":
            if actuate_sample(self._S, self._P, dac, k, voltages, stage_current):
                self.clipped_samples += 1
            self.t += 1.0 / self.fs_hz
            return
        n = dac.shape[0]
        dac[k % n, :6], dac[k % n, 6] = voltages, stage_current
        applied = dac[(k + 1) % n]
        self.step(applied[:6], float(applied[6]))

    def _advance_floor(self) -> None:
        qf, vf, af = self.floor_state
        ts = 1.0 / self.fs_hz
        qf += vf * ts + 0.5 * af * ts**2
        vf += af * ts
        self.t += ts
