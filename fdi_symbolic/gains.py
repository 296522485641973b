"""The gains report of a design: how strongly each residual sees each fault and each sensor's noise.

For every residual ``i`` and fault ``j``: the DC gain ``|Rf_ij(0)|`` (a step fault's steady effect) and the peak
gain ``max_w |Rf_ij(jw)|`` with its frequency; for every sensor ``k``: the noise gain, the H2 norm of the realized
discrete filter from ``y_k`` to ``r_i`` (``std(r_i)`` for unit white noise on ``y_k``); and, at the sensor noise
``sigma`` and a stated false-alarm rate, the smallest step fault each residual sees for certain at steady state
(its noise threshold over the DC gain).

**Practical detectability.**  A signature entry is *practically detectable* when a fault of plausible size moves
that residual over its noise threshold: ``PLAUSIBLE_MULTIPLE`` (1) times the full range span ``max - min`` of the
faulty signal (``[signals.NAME] min/max``, of the sensor for a sensor fault, of the actuator for an actuator fault)
is at least the smallest fault the residual sees (threshold over the DC gain; for an entry seen only transiently,
over the peak gain).  Entries of signals without a declared range, of process faults, or without declared sensor
noise are not judged (they count as detectable).  :meth:`GainsReport.practical_signature` is the signature of the
practically detectable entries and :meth:`GainsReport.isolability_report` the verdict on both, e.g.
``"structurally strong, practically weak: f_r2 needs 21,600 rad/s in r2"``.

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

from .design import ResidualDesign, _gain_table, check_design
from .errors import DesignError
from .modelfile import DEFAULT_SIGNAL_LIMIT
from .numerics import check_sample_time
from .realize import realize
from .signature import FaultSignature
from .thresholds import noise_gains, noise_thresholds

__all__ = ["gains_report", "GainsReport", "practical_signature", "isolability_report", "PLAUSIBLE_MULTIPLE"]

#: a fault of plausible size: this multiple of the full range span (max - min) of its signal
PLAUSIBLE_MULTIPLE = 1.0


@dataclass(frozen=True)
class GainsReport:
    """DC and peak fault gains, sensor noise gains and the smallest faults seen (see the module).

    Parameters
    ----------
    residuals, faults, outputs : tuple of str
        The names of the residuals, the faults and the sensors (outputs).
    dc : ndarray (nr, nf)
        DC gains ``|Rf_ij(0)|``.
    peak : ndarray (nr, nf)
        Peak gains ``max_w |Rf_ij(jw)|``.
    peak_frequency : ndarray (nr, nf)
        Where each peak is, in rad/s.
    noise : ndarray (nr, ny)
        Noise gains: the H2 norm of the discrete filter from each sensor to each residual.
    smallest : ndarray (nr, nf) or None
        The smallest step fault each residual sees at steady state (inf: never); None without sensor noise.
    Ts : float
        Sample time of the realized filter, in seconds.
    false_alarms_per_hour : float
        The false-alarm rate the thresholds behind *smallest* are set for.
    plausible : ndarray (nf,) or None
        Per fault, the largest plausible fault (inf: not judged).
    needed : ndarray (nr, nf) or None
        The smallest fault seen (*smallest*, or threshold over peak gain where the DC gain is 0).
    signature : FaultSignature or None
        The exact structural signature of the design.
    units : tuple of str
        Per fault, the unit of its signal (``""`` without one).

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
    #: per fault, the largest plausible fault (``PLAUSIBLE_MULTIPLE`` times its signal's range span; inf: not judged)
    plausible: np.ndarray | None = None
    #: per residual and fault, the smallest fault seen (``smallest``, or threshold / peak gain where the DC gain is 0)
    needed: np.ndarray | None = None
    #: the exact structural signature of the design
    signature: FaultSignature | None = None
    #: per fault, the unit of its signal ("" without one)
    units: tuple[str, ...] = ()

    def practical(self) -> np.ndarray:
        """0/1 (residuals x faults): the signature entries that a fault of plausible size moves over the threshold
        (entries not judged, see the module, stay as in the signature)."""
        S = self.signature.matrix.copy() if self.signature is not None else (self.peak > 0).astype(np.int8)
        if self.needed is None or self.plausible is None:
            return S
        weak = (S > 0) & ~(self.needed <= self.plausible[None, :])
        S[weak] = 0
        return S

    def practical_signature(self) -> FaultSignature:
        """The signature of the practically detectable entries (see the module).

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> m = TransferMatrixModel.from_file("models/servo.toml")
        >>> gains_report(design_structured_residuals(m), Ts=0.001).practical_signature().isolability()
        'strong'
        """
        P = self.practical()
        persistent = self.signature.persistent & P if self.signature is not None else P
        return FaultSignature(P, self.faults, self.residuals, persistent=persistent)

    def weak_entries(self) -> list[tuple[str, str, float]]:
        """``(residual, fault, smallest fault seen)`` of the signature entries that are not practically detectable."""
        if self.signature is None:
            return []
        P = self.practical()
        return [(r, f, float(self.needed[i, j])) for i, r in enumerate(self.residuals)
                for j, f in enumerate(self.faults) if self.signature.matrix[i, j] and not P[i, j]]

    def isolability_report(self) -> str:
        """The structural and the practical isolability in one line, naming the entries too weak to count.

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> m = TransferMatrixModel.from_file("models/servo.toml")
        >>> print(gains_report(design_structured_residuals(m), Ts=0.001).isolability_report())
        strong (min distance 2), also in practice: every entry sees a fault of 1x its signal's range span
        """
        sig = self.signature
        if sig is None:
            return "isolability: no signature"
        structural = sig.verdict()
        if self.needed is None or self.plausible is None:
            return f"{structural}; practical detectability not judged (no sensor noise declared)"
        weak = self.weak_entries()
        if not weak:
            return (f"{structural}, also in practice: every entry sees a fault of {PLAUSIBLE_MULTIPLE:g}x its "
                    "signal's range span")
        prac = self.practical_signature()
        units = dict(zip(self.faults, self.units or ("",) * len(self.faults)))
        needs = "; ".join(f"{f} needs {_size(v)}{(' ' + units[f]) if units[f] else ''} in {r}" for r, f, v in weak)
        lost = [f for f in self.faults if sig.is_detectable(f) and not prac.is_detectable(f)]
        tail = f" ({', '.join(lost)} undetectable in practice)" if lost else ""
        return (f"structurally {structural}, practically {prac.isolability()} (min distance "
                f"{prac.min_distance()}){tail}: {needs} (plausible: {PLAUSIBLE_MULTIPLE:g}x the range span)")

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
        if self.signature is not None:
            lines += ["", self.practical_table()]
        return "\n".join(lines)

    def practical_table(self) -> str:
        """The signature with the entries too weak for a fault of plausible size marked ``x``, and the verdict."""
        head = ("practical detectability (x: seen, but a fault of "
                f"{PLAUSIBLE_MULTIPLE:g}x its signal's range span stays under the threshold):")
        return "\n".join([head, *self._practical_lines(), "isolability: " + self.isolability_report()])

    def _practical_lines(self) -> list[str]:
        S, P = self.signature.matrix, self.practical()
        cells = [["", *self.faults]] + [[r, *("x" if S[i, j] and not P[i, j] else str(int(S[i, j]))
                                              for j in range(len(self.faults)))] for i, r in enumerate(self.residuals)]
        w = [max(len(row[c]) for row in cells) for c in range(len(cells[0]))]
        return ["  ".join(c.rjust(k) if n else c.ljust(k) for n, (c, k) in enumerate(zip(row, w))) for row in cells]

    def __str__(self) -> str:
        return self.table()


def gains_report(design: ResidualDesign, Ts: float, sigma: Any = None, false_alarms_per_hour: float = 0.1,
                 params: Mapping[str, float] | None = None) -> GainsReport:
    """The gains report of *design* realized at *Ts* (see the module).

    Parameters
    ----------
    design : ResidualDesign
        The design whose gains are reported.
    Ts : float
        Sample time of the realized filter (noise gains are those of the discrete filter).
    sigma : mapping or sequence, optional
        Sensor noise standard deviations (default: the model's declared ``[signals.NAME] noise``); without any, the
        smallest-fault table is left out.
    false_alarms_per_hour : float
        The false-alarm rate the noise thresholds are set for (default 0.1 per hour).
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
    check_design(design)
    check_sample_time(Ts, error=DesignError)
    model = design.model
    values = design._values(params)
    dc, peak, wpk = design.fault_gains(values)
    filt = realize(design, params=values, Ts=float(Ts))
    noise = noise_gains(filt)
    sig = model.noise if sigma is None else sigma
    smallest = needed = None
    if sig and (not isinstance(sig, Mapping) or all(y in sig for y in model.outputs)):
        th = noise_thresholds(filt, sig, false_alarms_per_hour)
        with np.errstate(divide="ignore"):
            smallest = np.where(dc > 0, th[:, None] / np.where(dc > 0, dc, 1.0), math.inf)
            gain = np.where(dc > 0, dc, peak)
            needed = np.where(gain > 0, th[:, None] / np.where(gain > 0, gain, 1.0), math.inf)
    plausible = np.array([_plausible(model, f) for f in design.fault_columns])
    units = tuple(model.units.get(f.signal, "") if f.signal else "" for f in design.fault_columns)
    return GainsReport(tuple(design.residuals), tuple(design.faults), tuple(model.outputs), dc, peak, wpk, noise,
                       smallest, float(Ts), float(false_alarms_per_hour), plausible, needed, design.signature, units)


def _plausible(model: Any, fault: Any) -> float:
    """The largest plausible size of *fault*: ``PLAUSIBLE_MULTIPLE`` times its signal's declared range span."""
    if fault.kind not in ("sensor", "actuator") or not fault.signal:
        return math.inf
    lo, hi = model.signal_ranges.get(fault.signal, (-DEFAULT_SIGNAL_LIMIT, DEFAULT_SIGNAL_LIMIT))
    if hi >= DEFAULT_SIGNAL_LIMIT or lo <= -DEFAULT_SIGNAL_LIMIT:
        return math.inf                                   # no declared range: not judged
    return PLAUSIBLE_MULTIPLE * (hi - lo)


def _size(v: float) -> str:
    """A fault size for a sentence: ``21,600``, ``3.2``, ``0.0141``."""
    if not math.isfinite(v):
        return "an infinite fault"
    return f"{v:,.0f}" if abs(v) >= 1000 else f"{v:.3g}"


def practical_signature(design: ResidualDesign, Ts: float | None = None, sigma: Any = None,
                        false_alarms_per_hour: float = 0.1, params: Mapping[str, float] | None = None
                        ) -> FaultSignature:
    """The signature of the entries of *design* that a fault of plausible size moves over the noise threshold (see
    the module): :meth:`GainsReport.practical_signature` of :func:`gains_report` at *Ts* (default: the model's
    sample time).

    Parameters
    ----------
    design : ResidualDesign
        The design judged.
    Ts : float, optional
        Sample time of the realized filter (default: the model's sample time).
    sigma : mapping or sequence, optional
        Sensor noise standard deviations (default: the model's declared noise).
    false_alarms_per_hour : float
        The false-alarm rate the noise thresholds are set for (default 0.1 per hour).
    params : mapping, optional
        Parameter values (default: the model's nominal ones).

    Returns
    -------
    FaultSignature
        The practically detectable entries.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> practical_signature(design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"))).matrix.tolist()
    [[0, 1, 1], [1, 0, 1], [1, 1, 0]]
    """
    return gains_report(design, _sample_time(design, Ts), sigma, false_alarms_per_hour, params).practical_signature()


def isolability_report(design: ResidualDesign, Ts: float | None = None, sigma: Any = None,
                       false_alarms_per_hour: float = 0.1, params: Mapping[str, float] | None = None) -> str:
    """The structural and practical isolability of *design* in one line (:meth:`GainsReport.isolability_report`),
    at *Ts* (default: the model's sample time).

    Parameters
    ----------
    design : ResidualDesign
        The design judged.
    Ts : float, optional
        Sample time of the realized filter (default: the model's sample time).
    sigma : mapping or sequence, optional
        Sensor noise standard deviations (default: the model's declared noise).
    false_alarms_per_hour : float
        The false-alarm rate the noise thresholds are set for (default 0.1 per hour).
    params : mapping, optional
        Parameter values (default: the model's nominal ones).

    Returns
    -------
    str
        The verdict, one line.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> isolability_report(design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml")))[:26]
    'strong (min distance 2), a'
    """
    return gains_report(design, _sample_time(design, Ts), sigma, false_alarms_per_hour, params).isolability_report()


def _sample_time(design: Any, Ts: float | None) -> float:
    check_design(design)
    if Ts is None:
        Ts = design.model.sample_time
        if Ts is None:
            raise DesignError("no sample time for the noise thresholds: give Ts= (or [runtime] Ts in the model file)")
    return Ts
