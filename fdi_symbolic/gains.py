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

from .design import ResidualDesign
from .errors import DesignError
from .realize import realize
from .thresholds import _float_tf, _numeric_Rf, noise_gains, noise_thresholds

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
        cells = [[(f"{self.dc[i, j]:.4g} / {self.peak[i, j]:.4g} @ {self.peak_frequency[i, j]:.3g}"
                   if self.peak[i, j] else "-") for j in range(len(self.faults))] for i in range(len(self.residuals))]
        cw = max(w, *(len(c) + 2 for row in cells for c in row))
        lines = ["fault gains |Rf| (DC / peak at rad/s):", f"{'':<10}" + "".join(f"{f:>{cw}}" for f in self.faults)]
        for r, row in zip(self.residuals, cells):
            lines.append(f"{r:<10}" + "".join(c.rjust(cw) for c in row))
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


def _peak(num: np.ndarray, den: np.ndarray) -> tuple[float, float]:
    from scipy.signal import freqs

    roots = np.concatenate([np.roots(num) if num.size > 1 else [], np.roots(den) if den.size > 1 else []])
    mags = np.abs(roots[np.abs(roots) > 0]) if roots.size else np.array([1.0])
    lo, hi = (mags.min() / 1e3, mags.max() * 1e3) if mags.size else (1e-3, 1e3)
    w = np.logspace(np.log10(lo), np.log10(hi), 4000)
    _, h = freqs(num, den, worN=w)
    k = int(np.argmax(np.abs(h)))
    dc = abs(num[-1] / den[-1]) if den[-1] != 0 else math.inf
    inf_gain = abs(num[0] / den[0]) if num.size == den.size else 0.0
    best = (dc, 0.0)                                  # ties go to the lowest frequency
    for cand in ((abs(h[k]), float(w[k])), (inf_gain, math.inf)):
        if cand[0] > best[0] * (1 + 1e-9):
            best = cand
    return float(best[0]), float(best[1])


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
    values = dict(model.nominal)
    if params:
        values.update(model.validate_params(params))
    missing = [p.name for p in model.parameters if p.name not in values]
    if missing:
        raise DesignError(f"parameters {missing} have no value: give them in params or in the model file")
    Rf = _numeric_Rf(design, values)
    s = model.s
    nr, nf = Rf.shape
    dc, peak, wpk = np.zeros((nr, nf)), np.zeros((nr, nf)), np.zeros((nr, nf))
    for i in range(nr):
        for j in range(nf):
            tf = _float_tf(Rf[i, j], s)
            if tf is None:
                continue
            b, a = tf
            dc[i, j] = abs(b[-1] / a[-1]) if a[-1] != 0 else math.inf
            peak[i, j], wpk[i, j] = _peak(b, a)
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
