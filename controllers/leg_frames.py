"""A controller designed in the base's axes, run on a plant that is measured and actuated per leg (thesis 5.1).

The experiment's setup has six base and six floor accelerometers in line with the six legs
and one VCM per leg.  The controller of chapter 3 works in the axes x ... theta_z at the base
frame's origin; :class:`LegFrames` converts around it with the matrices of its *nominal*
geometry (:mod:`avis_mb.model.legs`), as a real-time controller would:

- floor and base accelerations a = T_s^-1 s from the six readings s along the legs (small
  motion: s_i = [u_i; p_i x u_i]^T [a_o; alpha], the centripetal terms left out);
- leg voltages V_legs = J^-T V_axes, so that the legs' forces f = k_f / (L s + R) V_legs make the
  wrench J^T f = k_f / (L s + R) V_axes the controller meant (J the leg Jacobian).

The plant's true geometry (its mounting errors) never enters here.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from avis_mb.io.interface import Command, Measurement
from avis_mb.model.jit import kernel
from avis_mb.model.legs import LegGeometry, actuator_transform, sensor_transform

__all__ = ["LegFrames", "transform_into"]

Array = NDArray[np.float64]


class LegFrames:
    """Wrap a controller in the sensor and actuator transformations of a nominal leg geometry.

    Parameters
    ----------
    inner : controller
        A controller with ``step(meas, r) -> Command`` working in the base's axes (e.g.
        :class:`controllers.avis_controller.AvisController`); its other attributes are reachable
        through the wrapper.
    geometry : LegGeometry
        The nominal geometry (the controller's knowledge, not the plant's truth).

    Attributes
    ----------
    floor_to_axes, base_to_axes : ndarray, shape (6, 6)
        Readings along the legs -> accelerations in the axes [m/s^2, rad/s^2 per m/s^2].
    axes_to_legs : ndarray, shape (6, 6)
        Voltages per axis -> voltages per leg (J^-T) [V/V].
    """

    def __init__(self, inner: Any, geometry: LegGeometry) -> None:
        self.inner = inner
        self.geometry = geometry
        self.floor_to_axes = np.ascontiguousarray(sensor_transform(geometry, "floor").to_body)
        self.base_to_axes = np.ascontiguousarray(sensor_transform(geometry, "base").to_body)
        self.axes_to_legs = np.ascontiguousarray(actuator_transform(geometry).to_legs)
        self._meas = Measurement()
        self.command = Command()

    def __getattr__(self, name: str) -> Any:
        # everything but the conversion belongs to the wrapped controller (gains, adaptations, counters)
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def step(self, meas: Measurement, r: Array) -> Command:
        """One sample: readings to axes, the inner controller, axis voltages to leg voltages.

        Parameters
        ----------
        meas : Measurement
            ``floor_acc`` and ``base_acc`` hold the six readings along the legs each (floor rows,
            base rows, in the order of ``geometry.names``) [m/s^2]; the encoder and time as usual.
        r : ndarray, shape (4,)
            Stage reference, passed on.

        Returns
        -------
        Command
            ``base_voltage`` per leg [V] and the stage current [A] (a buffer reused every call).
        """
        m = self._meas
        transform_into(self.floor_to_axes, meas.floor_acc, m.floor_acc)
        transform_into(self.base_to_axes, meas.base_acc, m.base_acc)
        m.stage_position, m.sample, m.time = meas.stage_position, meas.sample, meas.time
        cmd = self.inner.step(m, r)
        transform_into(self.axes_to_legs, cmd.base_voltage, self.command.base_voltage)
        self.command.stage_current = cmd.stage_current
        return self.command

    def block_view(self) -> tuple[Array, Array, Array, Array, Array, Array]:
        """The transformations and buffers of :meth:`step`, for a compiled loop that runs it (then :meth:`block_done`).

        Returns
        -------
        tuple
            (floor readings -> axes, base readings -> axes, axis voltages -> leg voltages, the inner
            controller's floor and base accelerations, the leg voltages).
        """
        return (self.floor_to_axes, self.base_to_axes, self.axes_to_legs, self._meas.floor_acc, self._meas.base_acc,
                self.command.base_voltage)

    def block_done(self, n: int) -> None:
        """Take back ``n`` good samples a compiled loop ran (the inner controller's first, then the stage current).

        Parameters
        ----------
        n : int
            Samples.
        """
        self.inner.block_done(n)
        if n > 0:
            self.command.stage_current = self.inner.command.stage_current


@kernel(fastmath=False)
def transform_into(A, x, out):  # pragma: no cover - compiled
    """out = A x for a 6 x 6 frame transformation, each row summed in order (the same bits in every loop).

    Parameters
    ----------
    A : ndarray, shape (6, 6)
        The transformation.
    x : ndarray, shape (6,)
        Readings or voltages.
    out : ndarray, shape (6,)
        Out: the transformed vector (not ``x``).
    """
    for i in range(A.shape[0]):
        t = 0.0
        for k in range(A.shape[1]):
            t += A[i, k] * x[k]
        out[i] = t
