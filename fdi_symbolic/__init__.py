"""fdi-symbolic: exact symbolic design of structured residuals for fault detection and isolation."""

from .design import ResidualDesign, design_structured_residuals
from .errors import DesignError, FDIError, ModelError, ParseError, RealizationError, SignatureError, StabilityWarning
from .model import TransferMatrixModel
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
    "RealizationError",
    "FDIError",
    "ModelError",
    "ParseError",
    "DesignError",
    "SignatureError",
    "StabilityWarning",
]
__version__ = "0.1.0"


def __getattr__(name: str):
    """The paper's experiments (:mod:`fdi_symbolic.servo`), imported on first use: importing the package does not
    import the servo rig."""
    if name in ("experiment1", "experiment2"):
        from . import servo

        return getattr(servo, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
