"""Moved: the monitor lives in :mod:`fdi_symbolic.monitor` (thresholds calibration and the mask rule in
:mod:`fdi_symbolic.thresholds`).  This module forwards the old names."""
from ._moved import forward

__getattr__ = forward(__name__, {"calibrate_thresholds": "fdi_symbolic.thresholds"}, default="fdi_symbolic.monitor")
