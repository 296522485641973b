"""fdi-symbolic: exact symbolic design of structured residuals for fault detection and isolation.

A plant described as a rational transfer matrix (a model file, :class:`TransferMatrixModel`) gives structured
residuals (:func:`design_structured_residuals`, their :class:`FaultSignature`), realized as discrete filters
(:func:`realize`) and written as C and Python (:func:`emit`); on records (:class:`Record`, from
:func:`simulate_model` with the faults of :mod:`fdi_symbolic.injection`, or from the plant) a
:class:`ResidualMonitor` turns them into decisions, with thresholds from the sensor noise
(:func:`noise_thresholds`), from fault-free records (:func:`calibrate_thresholds`) or robust to the declared
model error (:class:`ModelErrorBound`, :func:`model_monitors`), and a Monte-Carlo campaign
(:func:`run_model_campaign` over :class:`Scenario`) measures them.  The errors and warnings are those of
:mod:`fdi_symbolic.errors`.  The run-time names are imported on first use, so that ``import fdi_symbolic`` stays
quick; the paper's servo rig and experiments are in :mod:`fdi_symbolic.servo`.

Examples
--------
>>> import numpy as np
>>> import fdi_symbolic as fdi
>>> m = fdi.TransferMatrixModel.from_file("models/three_tank.toml")
>>> filt = fdi.realize(fdi.design_structured_residuals(m), Ts=0.5)
>>> u = np.tile([0.02, 0.01], (2400, 1))
>>> rec = fdi.simulate_model(m, u, faults=[fdi.SensorOffset("h3", 0.01, t0=600.0)], seed=1)
>>> mon = fdi.ResidualMonitor(filt, fdi.noise_thresholds(filt, m.noise, 0.01), mask=100.0)
>>> mon.run(rec).isolated
'f_h3'
"""

from importlib import import_module
from typing import Any

from .design import ResidualDesign, design_structured_residuals
from .errors import (
    CampaignWarning,
    CodegenError,
    DesignError,
    FDIError,
    InternalError,
    ModelError,
    NumericsWarning,
    ParseError,
    RealizationError,
    SignatureError,
    SimulationError,
    StabilityWarning,
    StructureWarning,
    TimeScaleWarning,
)
from .model import TransferMatrixModel
from .modelfile import ModelOptions
from .realize import DiscreteResidualFilter, realize
from .signature import FaultSignature

#: names imported on first use: name -> the module that owns it
_LAZY = {
    "emit": ".codegen",
    "Record": ".records",
    **dict.fromkeys(("SensorOffset", "SensorDrift", "SensorGain", "SensorStuck", "SensorDropout", "ActuatorGain",
                     "ActuatorOffset", "ProcessFault", "ParameterChange"), ".injection"),
    "simulate_model": ".plant",
    "calibrate_thresholds": ".thresholds",
    "noise_thresholds": ".thresholds",
    "ModelErrorBound": ".modelerror",
    "ResidualMonitor": ".monitor",
    "model_monitors": ".robust",
    "Scenario": ".campaign",
    "run_model_campaign": ".campaign",
}

__all__ = [
    "TransferMatrixModel",
    "ModelOptions",
    "design_structured_residuals",
    "ResidualDesign",
    "FaultSignature",
    "realize",
    "DiscreteResidualFilter",
    "emit",
    "Record",
    "SensorOffset",
    "SensorDrift",
    "SensorGain",
    "SensorStuck",
    "SensorDropout",
    "ActuatorGain",
    "ActuatorOffset",
    "ProcessFault",
    "ParameterChange",
    "simulate_model",
    "calibrate_thresholds",
    "noise_thresholds",
    "ModelErrorBound",
    "ResidualMonitor",
    "model_monitors",
    "Scenario",
    "run_model_campaign",
    "FDIError",
    "ModelError",
    "ParseError",
    "DesignError",
    "SignatureError",
    "RealizationError",
    "CodegenError",
    "SimulationError",
    "InternalError",
    "StabilityWarning",
    "StructureWarning",
    "TimeScaleWarning",
    "NumericsWarning",
    "CampaignWarning",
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
