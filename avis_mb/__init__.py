"""avis_mb: the multibody core of avis.

Parameters, the URDF -> Pinocchio model of floor, base, stage and compliant
mode, and the thesis's augmented-form derivation held against it.
"""

from .coordinates import Q_NAMES
from .model import DEFAULT_URDF, AvisModel, Linearization
from .parameters import AvisParameters, ParameterError, load_parameters, nominal_parameters
from .urdf import UrdfError, urdf_from_parameters, validate_urdf

__all__ = [
    "AvisModel",
    "AvisParameters",
    "DEFAULT_URDF",
    "Linearization",
    "ParameterError",
    "Q_NAMES",
    "UrdfError",
    "load_parameters",
    "nominal_parameters",
    "urdf_from_parameters",
    "validate_urdf",
]
