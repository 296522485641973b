"""fdi-symbolic: exact symbolic design of structured residuals for fault detection and isolation."""

from .errors import DesignError, FDIError, ModelError, ParseError, SignatureError, StabilityWarning
from .model import TransferMatrixModel

__all__ = [
    "TransferMatrixModel",
    "FDIError",
    "ModelError",
    "ParseError",
    "DesignError",
    "SignatureError",
    "StabilityWarning",
]
__version__ = "0.1.0"
