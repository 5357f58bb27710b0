"""The model layer: parameters, URDF, the Pinocchio model and the compiled twin of its equations.

It imports nothing of the package above it; every other layer builds on it.
"""

from avis_mb.model.coordinates import Q_NAMES
from avis_mb.model.errors import AvisError, ConfigError
from avis_mb.model.multibody import DEFAULT_URDF, AvisModel, Linearization
from avis_mb.model.parameters import AvisParameters, ParameterError, load_parameters, nominal_parameters
from avis_mb.model.urdf import UrdfError, urdf_from_parameters, validate_urdf

__all__ = [
    "AvisError",
    "AvisModel",
    "AvisParameters",
    "ConfigError",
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
