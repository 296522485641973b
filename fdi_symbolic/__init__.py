"""fdi-symbolic: exact symbolic design of structured residuals for fault detection and isolation."""

from .design import ResidualDesign, design_structured_residuals
from .errors import DesignError, FDIError, ModelError, ParseError, RealizationError, SignatureError, StabilityWarning
from .experiments import experiment1, experiment2
from .model import TransferMatrixModel
from .monitor import ResidualMonitor
from .realize import DiscreteResidualFilter, realize
from .signature import FaultSignature

__all__ = [
    "TransferMatrixModel",
    "design_structured_residuals",
    "ResidualDesign",
    "FaultSignature",
    "realize",
    "experiment1",
    "experiment2",
    "DiscreteResidualFilter",
    "ResidualMonitor",
    "RealizationError",
    "FDIError",
    "ModelError",
    "ParseError",
    "DesignError",
    "SignatureError",
    "StabilityWarning",
]
__version__ = "0.1.0"
