"""fdi-symbolic: exact symbolic design of structured residuals for fault detection and isolation.

The names users need are here: the model and its options, the design, realization and code generation, the
monitor, thresholds and the model-error bound, the simulator, and the paper's experiments.  Those of the
heavier run-time modules (``ResidualMonitor``, ``simulate_model``, ``noise_thresholds``, ``ModelErrorBound``,
``emit``) are imported on first use, so that ``import fdi_symbolic`` stays quick.
"""

from importlib import import_module
from typing import Any

from .design import ResidualDesign, design_structured_residuals
from .errors import DesignError, FDIError, ModelError, ParseError, RealizationError, SignatureError, StabilityWarning
from .model import TransferMatrixModel
from .modelfile import ModelOptions
from .realize import DiscreteResidualFilter, realize
from .signature import FaultSignature

#: names imported on first use: name -> the module that owns it
_LAZY = {
    "ResidualMonitor": ".monitor",
    "simulate_model": ".plant",
    "noise_thresholds": ".thresholds",
    "ModelErrorBound": ".modelerror",
    "emit": ".codegen",
    "experiment1": ".servo",        # the paper's rig: importing the package does not import it
    "experiment2": ".servo",
}

__all__ = [
    "TransferMatrixModel",
    "ModelOptions",
    "design_structured_residuals",
    "ResidualDesign",
    "FaultSignature",
    "realize",
    "emit",
    "ResidualMonitor",
    "noise_thresholds",
    "ModelErrorBound",
    "simulate_model",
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


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'fdi_symbolic' has no attribute {name!r}")
    value = getattr(import_module(_LAZY[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
