"""`AvisModel`: the URDF loaded into Pinocchio, with the parameter set's force elements.

Equations of motion in the 14 independent coordinates (thesis order, (3.5))::

    M(q) qdd + h(q, qd) + K q + D qd = tau

with ``M`` the mass matrix, ``h`` the velocity and gravity terms
(:meth:`AvisModel.bias_forces`), ``K q + D qd`` the suspension, stage and
compliant-mode springs and dampers (:meth:`AvisModel.spring_damper_forces`,
K^ii and D^ii of (3.9)) and ``tau`` the generalised actuator forces.  The floor
rows are prescribed (rheonomic floor); the dynamics solve for the last eight.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from importlib import resources
from numpy.typing import NDArray

from avis_mb.model.coordinates import BASE, DYNAMIC, FLOOR, Q_NAMES, STAGE, COMPLIANT
from avis_mb.model.parameters import AvisParameters, nominal_parameters
from avis_mb.model.urdf import UrdfError, check_consistency, urdf_from_parameters, validate_urdf

__all__ = ["AvisModel", "Linearization", "DEFAULT_URDF", "stiffness_damping_matrices"]

DEFAULT_URDF = Path(str(resources.files("avis_mb.model") / "data" / "avis.urdf"))
"""The shipped URDF (package data, kept identical to the repository's ``urdf/avis.urdf`` by a test)."""

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Linearization:
    """Continuous-time linear model of the 8 dynamic coordinates.

    State ``x = [q_d, qd_d]`` (16) with ``q_d`` = base 6, dx_m, dz_c; input ``u`` =
    generalised forces on those coordinates (8); floor input ``w = [q_f, qd_f]``
    (12).  ``dx/dt = A x + B u + E w`` about the linearisation point.

    Attributes
    ----------
    A : ndarray, shape (16, 16)
        State matrix: ``[[0, I], [da/dq_d, da/dqd_d]]``, SI units ([1/s^2] and [1/s] between
        coordinates of one kind, [m/rad] factors between translations and rotations).
    B : ndarray, shape (16, 8)
        Input matrix: ``[[0], [M_dd^-1]]`` with M_dd the dynamic block of the inverse mass
        matrix [1/kg, 1/(kg m^2)].
    E : ndarray, shape (16, 12)
        Floor input matrix: ``[[0, 0], [da/dq_f, da/dqd_f]]``, columns floor pose (6) then floor
        velocity (6).
    """

    A: Array
    B: Array
    E: Array


def stiffness_damping_matrices(params: AvisParameters) -> tuple[Array, Array]:
    """K^ii and D^ii of (3.9): 14x14 stiffness and damping in the independent coordinates.

    The suspension acts on ``q_i - q_f`` per axis; the stage spring on ``dx_m``,
    the compliant-mode spring on ``dz_c``.

    Parameters
    ----------
    params : AvisParameters
        Parameter set: ``suspension.stiffness`` / ``suspension.damping`` (6 axes), ``stage`` and
        ``compliant`` stiffness and damping are used.

    Returns
    -------
    K : ndarray, shape (14, 14)
        [N/m, N m/rad]; read-only.
    D : ndarray, shape (14, 14)
        [N s/m, N m s/rad]; read-only.
    """
    out = []
    for sus, m, c in ((params.suspension.stiffness, params.stage.stiffness, params.compliant.stiffness),
                      (params.suspension.damping, params.stage.damping, params.compliant.damping)):
        mat = np.zeros((14, 14))
        k = np.diag(sus)
        mat[np.ix_(FLOOR, FLOOR)] = k
        mat[np.ix_(BASE, BASE)] = k
        mat[np.ix_(FLOOR, BASE)] = -k
        mat[np.ix_(BASE, FLOOR)] = -k
        mat[STAGE, STAGE] = m
        mat[COMPLIANT, COMPLIANT] = c
        mat.setflags(write=False)
        out.append(mat)
    return out[0], out[1]


class AvisModel:
    """The AVIS multibody model: Pinocchio dynamics in the thesis's coordinates.

    Parameters
    ----------
    params : AvisParameters
        Parameter set; inertias and heights must match the URDF's.
    urdf : str or Path, optional
        URDF file.  If omitted, the URDF is written from ``params`` in memory.

    Raises
    ------
    UrdfError
        If the URDF is not the AVIS tree or disagrees with ``params``.

    Notes
    -----
    All vectors are in the order of :attr:`q_names`; Pinocchio's own joint order
    is mapped by joint name, never by position.
    """

    q_names: tuple[str, ...] = Q_NAMES

    def __init__(self, params: AvisParameters, urdf: str | Path | None = None) -> None:
        if urdf is None:
            text, source = urdf_from_parameters(params), "<urdf from parameters>"
        else:
            source = str(urdf)
            try:
                text = Path(urdf).read_text()
            except OSError as exc:
                raise UrdfError(f"{source}: cannot read URDF ({exc.strerror})") from None
        summary = validate_urdf(text, source)
        check_consistency(summary, params, source)
        self.params = params
        self.urdf_source = source
        self.urdf_text = text
        self._attach(pin.buildModelFromXML(text))

    def _attach(self, model: pin.Model) -> None:
        """Use ``model`` (joints named as in ``Q_NAMES``, any order) for the dynamics."""
        params = self.params
        model.gravity.linear = np.array([0.0, 0.0, -params.gravity])
        self.model = model
        self.data = model.createData()
        if model.nq != 14 or model.nv != 14:
            raise UrdfError(f"{self.urdf_source}: Pinocchio built nq={model.nq}, nv={model.nv}; expected 14 coordinates")
        # Pinocchio index of each thesis coordinate, looked up by joint name.
        idx = np.array([model.joints[model.getJointId(name)].idx_q for name in Q_NAMES])
        self._to_pin = idx  # q_pin[idx] = q
        self._ordered = bool(np.all(idx == np.arange(14)))
        self.K, self.D = stiffness_damping_matrices(params)
        # the same matrices in Pinocchio's joint order, for code that works on Pinocchio vectors
        self._Kp, self._Dp = np.zeros((14, 14)), np.zeros((14, 14))
        self._Kp[np.ix_(self._to_pin, self._to_pin)] = self.K
        self._Dp[np.ix_(self._to_pin, self._to_pin)] = self.D
        self._K_dyn = np.ascontiguousarray(self.K[DYNAMIC])
        self._D_dyn = np.ascontiguousarray(self.D[DYNAMIC])
        self._dyn_pin = idx[DYNAMIC]
        self._tau = np.zeros(14)
        self.lower = np.array([model.lowerPositionLimit[i] for i in idx])
        self.upper = np.array([model.upperPositionLimit[i] for i in idx])

    @classmethod
    def default(cls) -> "AvisModel":
        """The shipped URDF (``urdf/avis.urdf``) with the nominal parameters.

        Returns
        -------
        AvisModel
            Model of :data:`DEFAULT_URDF` and :func:`~avis_mb.model.parameters.nominal_parameters`.
        """
        return cls(nominal_parameters(), DEFAULT_URDF)

    # -- order mapping ------------------------------------------------------------------
    @property
    def pinocchio_index(self) -> NDArray[np.int64]:
        """Pinocchio's index of each coordinate in thesis order: ``q_pin[pinocchio_index] = q`` (14, a copy)."""
        return self._to_pin.copy()

    def to_pinocchio(self, x: Array) -> Array:
        """Reorder a 14-vector from thesis order to Pinocchio's joint order.

        Parameters
        ----------
        x : ndarray, shape (14,)
            Vector in thesis order (:attr:`q_names`), e.g. q [m, rad] or v [m/s, rad/s].

        Returns
        -------
        ndarray, shape (14,)
            The same entries in Pinocchio's order (``x`` itself as a float array if the orders agree).
        """
        if self._ordered:
            return np.asarray(x, dtype=float)
        out = np.empty(14)
        out[self._to_pin] = x
        return out

    def from_pinocchio(self, x: Array) -> Array:
        """Reorder a 14-vector from Pinocchio's joint order to thesis order.

        Parameters
        ----------
        x : ndarray, shape (14,)
            Vector in Pinocchio's joint order, e.g. an acceleration or a force from Pinocchio.

        Returns
        -------
        ndarray, shape (14,)
            The same entries in thesis order (``x`` itself, not a copy, if the orders agree).
        """
        return x if self._ordered else x[self._to_pin]

    def _mat_from_pin(self, m: Array) -> Array:
        return m if self._ordered else m[np.ix_(self._to_pin, self._to_pin)]

    # -- dynamics -----------------------------------------------------------------------
    def mass_matrix(self, q: Array) -> Array:
        """Full symmetric 14x14 mass matrix M(q) [kg, kg m, kg m^2] (CRBA).

        Pinocchio fills the upper triangle only; it is mirrored here.

        Parameters
        ----------
        q : ndarray, shape (14,)
            Coordinates in thesis order [m, rad].

        Returns
        -------
        ndarray, shape (14, 14)
            M(q) in thesis order [kg, kg m, kg m^2].
        """
        m = pin.crba(self.model, self.data, self.to_pinocchio(q))
        m = np.triu(m) + np.triu(m, 1).T
        return self._mat_from_pin(m)

    def bias_forces(self, q: Array, v: Array) -> Array:
        """Velocity-dependent plus gravity terms h(q, qd) = C(q, qd) qd + g(q) [N, N m].

        Pinocchio's non-linear effects (``pin.nle``); the springs and dampers are not included.

        Parameters
        ----------
        q : ndarray, shape (14,)
            Coordinates in thesis order [m, rad].
        v : ndarray, shape (14,)
            Velocities qd [m/s, rad/s].

        Returns
        -------
        ndarray, shape (14,)
            h(q, qd) in thesis order [N, N m].
        """
        return self.from_pinocchio(pin.nle(self.model, self.data, self.to_pinocchio(q), self.to_pinocchio(v)))

    def spring_damper_forces(self, q: Array, v: Array) -> Array:
        """Suspension, stage and compliant-mode forces K^ii q + D^ii qd of (3.9) [N, N m].

        Parameters
        ----------
        q : ndarray, shape (14,)
            Coordinates in thesis order [m, rad].
        v : ndarray, shape (14,)
            Velocities qd [m/s, rad/s].

        Returns
        -------
        ndarray, shape (14,)
            K^ii q + D^ii qd, see :func:`stiffness_damping_matrices` [N, N m].
        """
        return self.K @ q + self.D @ v

    def forward_dynamics(self, q: Array, v: Array, tau: Array, floor_acc: Array | None = None) -> Array:
        """Accelerations of the 8 dynamic coordinates with the floor motion prescribed.

        Parameters
        ----------
        q, v : ndarray, shape (14,)
            Coordinates and velocities, floor block included.
        tau : ndarray, shape (8,)
            Generalised actuator forces on base (6), dx_m, dz_c [N, N m].
        floor_acc : ndarray, shape (6,), optional
            Prescribed floor acceleration.  The base chain hangs from the
            inertial frame, not from the floor (validated on load), so the floor
            couples to the base only through the suspension and its
            acceleration does not enter; it is accepted for the rheonomic
            interface and checked for shape.

        Returns
        -------
        ndarray, shape (8,)
            Accelerations [base 6, dx_m, dz_c] [m/s^2, rad/s^2].

        Raises
        ------
        ValueError
            If ``floor_acc`` is given and its shape is not (6,).

        Notes
        -----
        Articulated-body algorithm on the whole tree: the floor branch is
        inertially decoupled, so the dynamic branch's result is exact.
        """
        if floor_acc is not None and np.shape(floor_acc) != (6,):
            raise ValueError(f"floor_acc must have shape (6,), got {np.shape(floor_acc)}")
        tau_full = self._tau
        tau_full[self._dyn_pin] = tau - self._K_dyn @ q - self._D_dyn @ v
        if self._ordered:
            a = pin.aba(self.model, self.data, q, v, tau_full)
            return a[6:]
        a = pin.aba(self.model, self.data, self.to_pinocchio(q), self.to_pinocchio(v), tau_full)
        return a[self._dyn_pin]

    def inverse_dynamics(self, q: Array, v: Array, a: Array) -> Array:
        """Generalised forces for given accelerations, tau = M a + h + K q + D qd [N, N m].

        Parameters
        ----------
        q, v, a : ndarray, shape (14,)
            Coordinates, velocities and accelerations (floor included).

        Returns
        -------
        ndarray, shape (14,)
            Forces on every coordinate; the floor rows are what it takes to
            drive the floor, the base rows the base actuator wrench.
        """
        tau = pin.rnea(self.model, self.data, self.to_pinocchio(q), self.to_pinocchio(v), self.to_pinocchio(a))
        return self.from_pinocchio(tau) + self.K @ q + self.D @ v

    def linearize(self, q: Array, v: Array, tau: Array) -> Linearization:
        """Continuous-time A, B (and floor input E) of the 8 dynamic coordinates.

        From Pinocchio's analytic ABA derivatives plus the spring/damper terms:
        ``da/dq = dABA/dq - M^-1 K``, ``da/dv = dABA/dv - M^-1 D``, ``da/dtau = M^-1``.

        Parameters
        ----------
        q, v : ndarray, shape (14,)
            Linearisation point: coordinates [m, rad] and velocities [m/s, rad/s], thesis order.
        tau : ndarray, shape (8,)
            Generalised forces on the dynamic coordinates at that point [N, N m].

        Returns
        -------
        Linearization
            ``A`` (16, 16), ``B`` (16, 8) and ``E`` (16, 12) of ``dx/dt = A x + B u + E w`` for
            deviations from the point.
        """
        qp, vp = self.to_pinocchio(q), self.to_pinocchio(v)
        tau_full = np.zeros(14)
        tau_full[self._dyn_pin] = tau - self._K_dyn @ q - self._D_dyn @ v
        pin.computeABADerivatives(self.model, self.data, qp, vp, tau_full)
        minv = self.data.Minv.copy()
        minv = np.triu(minv) + np.triu(minv, 1).T
        da_dq = self._mat_from_pin(self.data.ddq_dq.copy())
        da_dv = self._mat_from_pin(self.data.ddq_dv.copy())
        minv = self._mat_from_pin(minv)
        d = DYNAMIC
        minv_dd = minv[np.ix_(d, d)]
        jq = da_dq[d] - minv_dd @ self.K[d]
        jv = da_dv[d] - minv_dd @ self.D[d]
        n = len(d)
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = jq[:, d]
        A[n:, n:] = jv[:, d]
        B = np.zeros((2 * n, n))
        B[n:] = minv_dd
        E = np.zeros((2 * n, 12))
        E[n:, :6] = jq[:, FLOOR]
        E[n:, 6:] = jv[:, FLOOR]
        return Linearization(A=A, B=B, E=E)

    # -- energy -------------------------------------------------------------------------
    def kinetic_energy(self, q: Array, v: Array) -> float:
        """Kinetic energy of all bodies [J].

        Parameters
        ----------
        q : ndarray, shape (14,)
            Coordinates in thesis order [m, rad].
        v : ndarray, shape (14,)
            Velocities [m/s, rad/s], floor block included.

        Returns
        -------
        float
            0.5 qd^T M(q) qd [J].
        """
        return float(pin.computeKineticEnergy(self.model, self.data, self.to_pinocchio(q), self.to_pinocchio(v)))

    def potential_energy(self, q: Array) -> float:
        """Gravity plus spring potential energy [J] (gravity zero at O).

        Parameters
        ----------
        q : ndarray, shape (14,)
            Coordinates in thesis order [m, rad].

        Returns
        -------
        float
            Pinocchio's gravity potential plus 0.5 q^T K^ii q [J].
        """
        grav = float(pin.computePotentialEnergy(self.model, self.data, self.to_pinocchio(q)))
        return grav + 0.5 * float(q @ self.K @ q)

    def natural_frequencies(self) -> Array:
        """Undamped natural frequencies of the 8 dynamic coordinates about q = 0 [Hz].

        The stiffness is ``-M_dd A_qq`` of :meth:`linearize` at rest with gravity compensated, so it
        holds the springs and the gravity stiffness; damping is left out.

        Returns
        -------
        ndarray, shape (8,)
            sqrt(|eig(M_dd^-1 K_dd)|) / (2 pi), ascending [Hz].
        """
        q0 = np.zeros(14)
        m = self.mass_matrix(q0)[np.ix_(DYNAMIC, DYNAMIC)]
        # gravity stiffness from the linearisation, spring stiffness from K
        lin = self.linearize(q0, q0, self.bias_forces(q0, q0)[DYNAMIC])
        kq = -m @ lin.A[8:, :8]
        w2 = np.linalg.eigvals(np.linalg.solve(m, kq)).real
        return np.sort(np.sqrt(np.abs(w2))) / (2 * np.pi)
