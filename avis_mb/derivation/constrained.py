"""The augmented form with Pinocchio's own constraint machinery.

The thesis's construction (3.1)-(3.4) rebuilt in Pinocchio: stage and compliant
mode are *free bodies* (each on its own 6-joint chain x, y, z, theta_x,
theta_y, theta_z from the inertial frame, i.e. their absolute coordinates
x_m, x_c of (3.1)), and the augmented coordinates dx_m, dz_c are massless
prismatic links on the base.  Two 6D rigid constraints weld each free body to
its link, which is the constraint set (3.3).  ``pin.constraintDynamics`` then
solves the constrained dynamics (26 coordinates plus 12 multipliers).

Pinocchio's constrained Cholesky factorises the joint-space inertia first,
which is singular here (the massless links); a small armature ``eps`` on the
two massless coordinates, with ``eps * qdd`` fed back and the solve repeated,
is a proximal iteration that converges to the exact solution (error ~ (eps
/ m)^k after k solves).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from avis_mb.derivation.augmented import absolute_coordinates
from avis_mb.model.coordinates import DYNAMIC
from avis_mb.model.multibody import stiffness_damping_matrices
from avis_mb.model.parameters import AvisParameters, Body

__all__ = ["ConstrainedAvis"]

Array = NDArray[np.float64]
_CHAIN = (pin.JointModelPX, pin.JointModelPY, pin.JointModelPZ,
          pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)


def _inertia(body: Body) -> pin.Inertia:
    return pin.Inertia(body.mass, np.zeros(3), np.asarray(body.inertia))


class ConstrainedAvis:
    """Forward dynamics of the AVIS through Pinocchio's rigid-constraint solver.

    Parameters
    ----------
    params : AvisParameters
    eps : float
        Armature on the massless augmented coordinates [kg].
    iterations : int
        Proximal refinements of that regularisation.

    Notes
    -----
    Pinocchio coordinates: floor 6, base 6, dx_m, dz_c, stage 6, compliant 6
    (26, in the layout of (3.1) up to block order).
    """

    def __init__(self, params: AvisParameters, eps: float = 1e-4, iterations: int = 5) -> None:
        self.params = params
        model = pin.Model()
        model.gravity.linear = np.array([0.0, 0.0, -params.gravity])

        def chain(height: float, prefix: str, body: Body) -> int:
            j = 0
            for k, joint in enumerate(_CHAIN):
                placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, height])) if k == 0 else pin.SE3.Identity()
                j = model.addJoint(j, joint(), placement, f"{prefix}_{k}")
            model.appendBodyToJoint(j, _inertia(body), pin.SE3.Identity())
            return j

        chain(params.floor.height, "floor", params.floor)
        j_base = chain(params.base.height, "base", params.base)
        hm = params.stage.body.height - params.base.height
        hc = params.compliant.body.height - params.base.height
        j_dx = model.addJoint(j_base, pin.JointModelPX(), pin.SE3(np.eye(3), np.array([0, 0, hm])), "dx_m")
        j_dz = model.addJoint(j_base, pin.JointModelPZ(), pin.SE3(np.eye(3), np.array([0, 0, hc])), "dz_c")
        j_m = chain(0.0, "stage", params.stage.body)
        j_c = chain(0.0, "compliant", params.compliant.body)

        self._massless = np.array([model.joints[j_dx].idx_v, model.joints[j_dz].idx_v])
        armature = model.armature.copy()
        armature[self._massless] = eps
        model.armature = armature
        self.model, self.eps, self.iterations = model, eps, iterations
        self.data = model.createData()
        self.constraint_models = pin.StdVec_RigidConstraintModel()
        for j_link, j_body in ((j_dx, j_m), (j_dz, j_c)):
            self.constraint_models.append(pin.RigidConstraintModel(
                pin.ContactType.CONTACT_6D, model, j_link, pin.SE3.Identity(), j_body, pin.SE3.Identity(),
                pin.ReferenceFrame.LOCAL))
        self.constraint_datas = pin.StdVec_RigidConstraintData()
        for cm in self.constraint_models:
            self.constraint_datas.append(cm.createData())
        pin.initConstraintDynamics(model, self.data, self.constraint_models, self.constraint_datas)
        self.settings = pin.ProximalSettings(1e-12, 1e-12, 0.0, 1)
        self.K, self.D = stiffness_damping_matrices(params)

    def state(self, q: Array, v: Array) -> tuple[Array, Array]:
        """26 Pinocchio coordinates/velocities consistent with the 14 independent ones.

        Parameters
        ----------
        q : ndarray, shape (14,)
            Independent coordinates (3.5) [m, rad].
        v : ndarray, shape (14,)
            Independent velocities [m/s, rad/s].

        Returns
        -------
        q26 : ndarray, shape (26,)
            Pinocchio coordinates (floor 6, base 6, dx_m, dz_c, stage 6, compliant 6) [m, rad];
            floor and base heights relative to their rest heights, stage and compliant mode absolute in O.
        v26 : ndarray, shape (26,)
            Velocities in the same order [m/s, rad/s].
        """
        qa, va = absolute_coordinates(self.params, q, v)
        qa[2] -= self.params.floor.height
        qa[8] -= self.params.base.height
        order = np.r_[0:12, 24, 25, 12:24]
        return qa[order], va[order]

    def constraint_residual(self, q26: Array) -> float:
        """Largest placement error of the two welds [m, rad].

        Parameters
        ----------
        q26 : ndarray, shape (26,)
            Pinocchio coordinates, as returned by :meth:`state` [m, rad].

        Returns
        -------
        float
            Largest entry of |log6| of the relative placement of the two welded frames [m, rad].
        """
        pin.forwardKinematics(self.model, self.data, q26)
        err = 0.0
        for cm in self.constraint_models:
            m1 = self.data.oMi[cm.joint1_id]
            m2 = self.data.oMi[cm.joint2_id]
            err = max(err, float(np.max(np.abs(pin.log6(m1.actInv(m2)).vector))))
        return err

    def forward_dynamics(self, q: Array, v: Array, tau: Array) -> Array:
        """Accelerations of the 8 dynamic coordinates [base 6, dx_m, dz_c].

        Parameters
        ----------
        q, v : ndarray, shape (14,)
            Independent coordinates and velocities (thesis order).
        tau : ndarray, shape (8,)
            Generalised actuator forces on the dynamic coordinates [N, N m].

        Returns
        -------
        ndarray, shape (8,)
            Accelerations [base 6, dx_m, dz_c] [m/s^2, rad/s^2], after ``iterations`` proximal solves.
        """
        q26, v26 = self.state(q, v)
        tau26 = np.zeros(26)
        tau26[6:14] = tau - (self.K @ q + self.D @ v)[DYNAMIC]
        a = np.zeros(26)
        for _ in range(self.iterations):
            t = tau26.copy()
            t[self._massless] += self.eps * a[self._massless]
            a = pin.constraintDynamics(self.model, self.data, q26, v26, t, self.constraint_models,
                                       self.constraint_datas, self.settings)
        return a[6:14]
