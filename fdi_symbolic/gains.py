"""The gains report of a design: how strongly each residual sees each fault and each sensor's noise.

For every residual ``i`` and fault ``j``: the DC gain ``|Rf_ij(0)|`` (a step fault's steady effect) and the peak
gain ``max_w |Rf_ij(jw)|`` with its frequency; for every sensor ``k``: the noise gain, the H2 norm of the realized
discrete filter from ``y_k`` to ``r_i`` (``std(r_i)`` for unit white noise on ``y_k``); and, at the sensor noise
``sigma`` and a stated false-alarm rate, the smallest step fault each residual sees for certain at steady state
(its noise threshold over the DC gain).

Examples
--------
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
>>> m = TransferMatrixModel.from_file("models/servo.toml")
>>> g = gains_report(design_structured_residuals(m, normalize="paper"), Ts=0.001, sigma={"y1": 0.21, "y2": 0.2})
>>> round(float(g.dc[0, 1]), 3), round(float(g.smallest[0, 1]), 2)     # r1 reads the tacho offset 1:1
(1.0, 1.15)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .design import ResidualDesign, _gain_table
from .errors import DesignError
from .realize import realize
from .thresholds import noise_gains, noise_thresholds

__all__ = ["gains_report", "GainsReport"]


@dataclass(frozen=True)
class GainsReport:
    """DC and peak fault gains, sensor noise gains and the smallest faults seen (see the module).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> print(gains_report(design_structured_residuals(m, normalize="paper"), Ts=0.001).table().splitlines()[0])
    fault gains |Rf| (DC / peak at rad/s):
    """

    residuals: tuple[str, ...]
    faults: tuple[str, ...]
    outputs: tuple[str, ...]
    dc: np.ndarray
    peak: np.ndarray
    peak_frequency: np.ndarray
    noise: np.ndarray
    smallest: np.ndarray | None
    Ts: float
    false_alarms_per_hour: float

    def table(self) -> str:
        """Plain-text tables: fault gains, noise gains, smallest faults seen."""
        w = max(10, *(len(f) + 2 for f in self.faults))
        lines = _gain_table(self.residuals, self.faults, self.dc, self.peak, self.peak_frequency)
        lines += ["", f"noise gains (H2 norm of the filter from each sensor, Ts = {self.Ts:g} s):",
                  f"{'':<10}" + "".join(f"{y:>12}" for y in self.outputs)]
        for i, r in enumerate(self.residuals):
            lines.append(f"{r:<10}" + "".join(f"{self.noise[i, k]:>12.4g}" for k in range(len(self.outputs))))
        if self.smallest is not None:
            lines += ["", f"smallest step fault each residual sees for certain ({self.false_alarms_per_hour:g} false "
                          "alarms per hour from the sensor noise):",
                      f"{'':<10}" + "".join(f"{f:>{w}}" for f in self.faults)]
            for i, r in enumerate(self.residuals):
                lines.append(f"{r:<10}" + "".join(f"{v:>{w}.4g}" if math.isfinite(v) else f"{'-':>{w}}"
                                                  for v in self.smallest[i]))
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.table()


def gains_report(design: ResidualDesign, Ts: float, sigma: Any = None, false_alarms_per_hour: float = 0.1,
                 params: Mapping[str, float] | None = None) -> GainsReport:
    """The gains report of *design* realized at *Ts* (see the module).

    Parameters
    ----------
    design : ResidualDesign
    Ts : float
        Sample time of the realized filter (noise gains are those of the discrete filter).
    sigma : mapping or sequence, optional
        Sensor noise standard deviations (default: the model's declared ``[signals.NAME] noise``); without any, the
        smallest-fault table is left out.
    false_alarms_per_hour : float
    params : mapping, optional
        Parameter values (default: the model's nominal ones).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> g = gains_report(design_structured_residuals(m, normalize="paper"), Ts=0.001)
    >>> g.noise.round(2)[2]                          # r3 compares the sensors through first-order filters
    array([80.83, 80.83])
    """
    if not isinstance(design, ResidualDesign):
        raise DesignError(f"design must be a ResidualDesign, got {type(design).__name__}")
    if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not (math.isfinite(Ts) and Ts > 0):
        raise DesignError(f"Ts must be a positive number of seconds, got {Ts!r}")
    model = design.model
    values = design._values(params)
    dc, peak, wpk = design.fault_gains(values)
    filt = realize(design, params=values, Ts=float(Ts))
    noise = noise_gains(filt)
    sig = model.noise if sigma is None else sigma
    smallest = None
    if sig and (not isinstance(sig, Mapping) or all(y in sig for y in model.outputs)):
        th = noise_thresholds(filt, sig, false_alarms_per_hour)
        with np.errstate(divide="ignore"):
            smallest = np.where(dc > 0, th[:, None] / np.where(dc > 0, dc, 1.0), math.inf)
    return GainsReport(tuple(design.residuals), tuple(design.faults), tuple(model.outputs), dc, peak, wpk, noise,
                       smallest, float(Ts), float(false_alarms_per_hour))
