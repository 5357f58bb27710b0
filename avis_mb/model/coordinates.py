"""Names and index sets of the independent coordinates, thesis order (3.5).

``q = [x_f y_f z_f theta_fx theta_fy theta_fz | x_i y_i z_i theta_ix theta_iy theta_iz | dx_m | dz_c]``

Floor and base poses are expressed in the inertial frame O; angles are Cardan
XYZ (R = Rx(theta_x) Ry(theta_y) Rz(theta_z)).  The floor block is prescribed
(rheonomic); the last eight coordinates are the dynamic unknowns.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "AXES",
    "Q_NAMES",
    "FLOOR",
    "BASE",
    "STAGE",
    "COMPLIANT",
    "DYNAMIC",
    "BODY_LINKS",
    "JOINT_AXES",
]

AXES: tuple[str, ...] = ("x", "y", "z", "theta_x", "theta_y", "theta_z")
"""Names of the six axes of a pose (floor, base), in the order of every 6-vector of the package:
accelerometers, VCM voltages, suspension stiffness and damping, the rows of W."""

Q_NAMES: tuple[str, ...] = (
    "x_f", "y_f", "z_f", "theta_fx", "theta_fy", "theta_fz",
    "x_i", "y_i", "z_i", "theta_ix", "theta_iy", "theta_iz",
    "dx_m", "dz_c",
)
"""The 14 independent coordinates in the thesis order (3.5)."""

FLOOR = np.arange(0, 6)
BASE = np.arange(6, 12)
STAGE = 12
COMPLIANT = 13
DYNAMIC = np.arange(6, 14)
"""Indices of the 8 dynamic coordinates (base 6, dx_m, dz_c) in ``Q_NAMES``."""

BODY_LINKS: tuple[str, ...] = ("floor", "base", "stage", "compliant")
"""URDF link names of the four bodies."""

_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
JOINT_AXES: dict[str, tuple[str, tuple[float, float, float]]] = {
    **{f"{c}_{b}": ("prismatic", ax) for b in "fi" for c, ax in zip("xyz", (_X, _Y, _Z))},
    **{f"theta_{b}{c}": ("revolute", ax) for b in "fi" for c, ax in zip("xyz", (_X, _Y, _Z))},
    "dx_m": ("prismatic", _X),
    "dz_c": ("prismatic", _Z),
}
"""Expected URDF joint type and axis (in the joint frame) per coordinate."""
