"""Running residual filters on data: thresholds (paper eq. 10), masking, debounce and decisions.

:class:`ResidualMonitor` evaluates a :class:`~fdi_symbolic.realize.DiscreteResidualFilter` online
(:meth:`~ResidualMonitor.step`, one sample) or offline (:meth:`~ResidualMonitor.run`, a whole record through the
compiled C batch loop), turns residuals into binary flags ``|r_i| > theta_i`` after an initial mask (the paper
masks 3 s), optionally debounces them (k of the last n samples), and matches the binary vector to the fault
signature: the isolated fault, ``"no fault"`` or ``"unknown"``.

Examples
--------
>>> import numpy as np
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
>>> from fdi_symbolic.runtime import ResidualMonitor
>>> m = TransferMatrixModel.from_file("models/servo.toml")
>>> filt = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
>>> mon = ResidualMonitor(filt, thresholds=[1.0, 1.0, 1.0], mask=0.0)
>>> mon.step([0.0, 5.0], [0.0]).decision        # a 5 rpm tacho reading with no input: r1, r3 fire
'f_y2'
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .codegen import CompiledFilter
from .errors import SimulationError
from .realize import DiscreteResidualFilter
from .signature import NO_FAULT, FaultSignature

__all__ = ["ResidualMonitor", "MonitorStep", "MonitorResult", "calibrate_thresholds", "summarize"]


@dataclass
class MonitorStep:
    """One online sample: residuals, binary flags (eq. 10), the decision, and whether the sample was valid.

    Examples
    --------
    >>> MonitorStep((0.1, 2.0), (0, 1), "f_y1", True).decision
    'f_y1'
    """

    residuals: tuple[float, ...]
    flags: tuple[int, ...]
    decision: str
    valid: bool


@dataclass
class MonitorResult:
    """A whole record through the monitor.

    ``detection_time`` is the delay in seconds from the true fault onset (from the record's labels) to the first
    alarm, or, for a record without a fault, None.  ``isolated`` is the decision that the alarmed samples after
    the first detection agree on most (``"no fault"`` when nothing fired).  ``false_alarm_count`` counts alarm
    onsets before the true fault (anywhere, for a fault-free record).

    Examples
    --------
    >>> from fdi_symbolic import experiment1
    >>> experiment1(duration=5.0).isolated
    'no fault'
    """

    t: np.ndarray
    residuals: np.ndarray
    flags: np.ndarray
    decisions: np.ndarray
    thresholds: np.ndarray
    detection_time: float | None
    detected_at: float | None
    isolated: str
    false_alarm_count: int
    invalid_samples: int
    record: Any = None
    residual_names: tuple[str, ...] = ()
    extra: dict = field(default_factory=dict)

    def summary(self) -> str:
        det = "not detected" if self.detected_at is None else (
            f"detected at t = {self.detected_at:.3f} s" + (f" ({self.detection_time * 1e3:.0f} ms after the onset)"
                                                           if self.detection_time is not None else ""))
        return (f"{det}; isolated: {self.isolated}; false alarms: {self.false_alarm_count}; "
                f"invalid samples: {self.invalid_samples}")


def _as_thresholds(thresholds: Any, nr: int) -> np.ndarray:
    th = np.asarray(thresholds, dtype=float).reshape(-1)
    if th.size == 1:
        th = np.full(nr, float(th[0]))
    if th.size != nr:
        raise SimulationError(f"{th.size} thresholds for {nr} residuals: expected {nr} (or one for all)")
    if not np.all(np.isfinite(th)) or np.any(th <= 0):
        raise SimulationError(f"thresholds must be positive finite numbers, got {th.tolist()}")
    return th


def _sparse_rows(rows: list, v: list) -> list[float]:
    out = []
    for row in rows:
        acc = 0.0
        for j, c in row:
            acc += c * v[j]
        out.append(acc)
    return out


def _rising_edges(a: np.ndarray) -> int:
    a = a.astype(np.int8)
    return int(np.sum(np.diff(np.concatenate([[0], a])) == 1))


class ResidualMonitor:
    """Residuals, binary flags and decisions, online and offline.

    Parameters
    ----------
    filter : DiscreteResidualFilter
        A numeric filter (``realize(..., params=...)``).
    thresholds : float or sequence of float
        ``theta_i`` of eq. 10 (one per residual, or one for all); see :func:`calibrate_thresholds`.
    mask : float
        Seconds from the start during which no flag is raised (the paper: 3 s).
    signature : FaultSignature, optional
        Default: the design's signature.
    debounce : (k, n), optional
        A flag is raised when ``|r_i| > theta_i`` in at least k of the last n samples.
    z_offset : sequence of float, optional
        Subtracted from ``z = [y; u]`` before filtering (an operating-point correction, e.g. the PWM that
        balances Coulomb friction).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> mon = ResidualMonitor(f, thresholds=[1.0, 1.0, 1.0], mask=0.0, debounce=(1, 2))
    >>> mon.step([5.0, 0.0], [0.0]).decision
    'f_y1'
    """

    def __init__(self, filter: DiscreteResidualFilter, thresholds: Any, mask: float = 3.0,
                 signature: FaultSignature | None = None, debounce: tuple[int, int] | None = None,
                 z_offset: Sequence[float] | None = None) -> None:
        if not isinstance(filter, DiscreteResidualFilter):
            raise SimulationError(f"filter must be a DiscreteResidualFilter, got {type(filter).__name__}")
        if not filter.numeric:
            raise SimulationError("the filter has runtime parameters without values: pass filter.at(params)")
        self.filter = filter
        self.nz, self.nr, self.Ts = filter.nz, filter.nr, filter.Ts
        self.thresholds = _as_thresholds(thresholds, self.nr)
        if isinstance(mask, bool) or not isinstance(mask, (int, float)) or not math.isfinite(mask) or mask < 0:
            raise SimulationError(f"mask must be a finite number of seconds >= 0, got {mask!r}")
        self.mask = float(mask)
        if signature is None:
            if filter.design is None:
                raise SimulationError("no signature: pass signature= (the filter has no design)")
            signature = filter.design.signature
        if not isinstance(signature, FaultSignature) or len(signature.residuals) != self.nr:
            raise SimulationError(f"signature must be a FaultSignature with {self.nr} residuals")
        self.signature = signature
        if debounce is not None:
            ok = (isinstance(debounce, (tuple, list)) and len(debounce) == 2
                  and all(isinstance(v, int) and not isinstance(v, bool) for v in debounce)
                  and 1 <= debounce[0] <= debounce[1])
            if not ok:
                raise SimulationError(f"debounce must be (k, n) with 1 <= k <= n, got {debounce!r}")
            debounce = (int(debounce[0]), int(debounce[1]))
        self.debounce = debounce
        off = np.zeros(self.nz) if z_offset is None else np.asarray(z_offset, dtype=float).reshape(-1)
        if off.shape != (self.nz,) or not np.all(np.isfinite(off)):
            raise SimulationError(f"z_offset must be {self.nz} finite numbers")
        self.z_offset = off
        # sparse rows for the online step: plain Python floats are faster than numpy at this size
        nx = filter.nx

        def rows(M, N):
            return [[(j, float(M[i, j])) for j in range(M.shape[1]) if M[i, j] != 0]
                    + [(nx + j, float(N[i, j])) for j in range(N.shape[1]) if N[i, j] != 0] for i in range(M.shape[0])]
        self._xrows = rows(filter.A, filter.B)
        self._rrows = rows(filter.C, filter.D)
        self._th = [float(v) for v in self.thresholds]
        self._off = [float(v) for v in self.z_offset]
        self._decisions: dict[tuple, str] = {}
        self._zeros = (0,) * self.nr
        self._compiled: CompiledFilter | None = None
        self.reset()

    # ------------------------------------------------------------------ online
    def reset(self) -> None:
        """Zero the filter state, the sample counter and the debounce history."""
        self.x = [0.0] * self.filter.nx
        self.k = 0
        self._hist: deque = deque(maxlen=self.debounce[1] if self.debounce else 1)

    def _diagnose(self, flags: tuple) -> str:
        d = self._decisions.get(flags)
        if d is None:
            d = self._decisions[flags] = self.signature.diagnose(flags)
        return d

    def step(self, y: Sequence[float], u: Sequence[float]) -> MonitorStep:
        """One sample of outputs *y* and inputs *u*; returns residuals, flags and the decision.

        A sample holding NaN or inf gives NaN residuals, no new flags and an unchanged filter state.
        """
        z = [*y, *u]
        if len(z) != self.nz:
            raise SimulationError(f"y and u must hold {self.nz} values together ({list(self.filter.inputs)}), "
                                  f"got {len(z)}")
        t = self.k * self.Ts
        self.k += 1
        try:
            z = [float(v) - o for v, o in zip(z, self._off)]
        except (TypeError, ValueError):
            raise SimulationError(f"y and u must be numbers, got {list(y)!r}, {list(u)!r}") from None
        if not all(math.isfinite(v) for v in z):
            flags = (0,) * self.nr
            return MonitorStep((math.nan,) * self.nr, flags, self._diagnose(flags), False)
        v = self.x + z       # [x; z]: one vector, the rows hold (index, coefficient) pairs over it
        r = _sparse_rows(self._rrows, v)
        self.x = _sparse_rows(self._xrows, v)
        if t >= self.mask:
            raw = tuple([1 if abs(a) > th else 0 for a, th in zip(r, self._th)])
        else:
            raw = self._zeros
        if self.debounce is not None:
            self._hist.append(raw)
            k = self.debounce[0]
            raw = tuple(int(sum(col) >= k) for col in zip(*self._hist))
        return MonitorStep(tuple(r), raw, self._diagnose(raw), True)

    # ------------------------------------------------------------------ offline
    def residuals(self, Z: np.ndarray) -> np.ndarray:
        """Residuals of a record ``Z`` (N x nz) from a zero state, through the compiled C batch loop."""
        if self._compiled is None:
            self._compiled = CompiledFilter(self.filter)
        self._compiled.reset()
        return self._compiled.run(np.asarray(Z, dtype=float) - self.z_offset)

    def _unpack(self, record: Any) -> tuple[np.ndarray, np.ndarray, float | None, Any]:
        if hasattr(record, "y_encoder") and hasattr(record, "t"):
            return self.z_of(record), np.asarray(record.t, dtype=float), record.fault_onset, record
        Z = np.asarray(record, dtype=float)
        if Z.ndim != 2 or Z.shape[1] != self.nz:
            raise SimulationError(f"record must be a Record or an (N, {self.nz}) array, got shape {Z.shape}")
        return Z, np.arange(Z.shape[0]) * self.Ts, None, None

    def z_of(self, record: Any) -> np.ndarray:
        """The filter input ``z`` of a servo record (``[y1, y2, u]``); subclasses map other layouts."""
        return record.z()

    def flags(self, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Binary flags (eq. 10, mask, debounce) of residuals ``R`` at times ``t``; and which samples were valid."""
        valid = np.all(np.isfinite(R), axis=1)
        raw = (np.abs(np.nan_to_num(R, nan=0.0)) > self.thresholds) & valid[:, None] & (t >= self.mask)[:, None]
        if self.debounce is None:
            return raw.astype(np.int8), valid
        k, n = self.debounce
        c = np.cumsum(np.vstack([np.zeros((1, self.nr)), raw]), axis=0)
        window = c[1:] - c[np.maximum(np.arange(1, len(raw) + 1) - n, 0)]
        return (window >= k).astype(np.int8), valid

    def decisions(self, flags: np.ndarray) -> np.ndarray:
        """The signature's decision for every row of *flags*."""
        codes = flags.astype(np.int64) @ (1 << np.arange(self.nr))
        table = {int(c): self.signature.diagnose([(int(c) >> i) & 1 for i in range(self.nr)]) for c in np.unique(codes)}
        return np.array([table[int(c)] for c in codes], dtype=object)

    def run(self, record: Any) -> MonitorResult:
        """A whole record: a :class:`~fdi_symbolic.servo.Record` or an ``N x nz`` array of ``z``."""
        Z, t, onset, record = self._unpack(record)
        R = self.residuals(Z)
        flags, valid = self.flags(R, t)
        decisions = self.decisions(flags)
        return summarize(t, R, flags, decisions, valid, onset, self.thresholds, record, tuple(self.signature.residuals))


def summarize(t: np.ndarray, R: np.ndarray, flags: np.ndarray, decisions: np.ndarray, valid: np.ndarray,
              onset: float | None, thresholds: np.ndarray, record: Any = None,
              names: tuple[str, ...] = ()) -> MonitorResult:
    """Detection time, isolated fault and false alarms from per-sample decisions (an alarm: not ``"no fault"``).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(4) * 1.0
    >>> res = summarize(t, np.zeros((4, 1)), np.zeros((4, 1)), np.array(["no fault", "no fault", "f", "f"], dtype=object),
    ...                 np.ones(4, bool), 2.0, np.ones(1))
    >>> res.detection_time, res.isolated
    (0.0, 'f')
    """
    alarm = decisions != NO_FAULT
    before = alarm if onset is None else alarm & (t < onset)
    false_alarms = _rising_edges(before)
    after = alarm if onset is None else alarm & (t >= onset)
    idx = np.flatnonzero(after)
    if idx.size:
        detected_at = float(t[idx[0]])
        detection_time = None if onset is None else detected_at - onset
        labels, counts = np.unique(decisions[idx[0]:][alarm[idx[0]:]].astype(str), return_counts=True)
        isolated = str(labels[np.argmax(counts)])
    else:
        detected_at, detection_time, isolated = None, None, NO_FAULT
    return MonitorResult(t, R, flags, decisions, np.asarray(thresholds).copy(), detection_time, detected_at, isolated,
                         false_alarms, int(np.sum(~valid)), record, names)


def calibrate_thresholds(filter: DiscreteResidualFilter, records: Sequence[Any], margin: float = 1.5,
                         quantile: float | None = None, mask: float = 3.0, z_offset: Sequence[float] | None = None,
                         floor: float = 0.0, z_of: Any = None) -> np.ndarray:
    """Thresholds from fault-free records: ``margin * max |r_i|`` (or the given quantile) after the mask.

    Parameters
    ----------
    filter : DiscreteResidualFilter
    records : sequence of Record (fault-free)
    margin : float
        Multiplies the statistic (>= 1 keeps the calibration records below threshold).
    quantile : float in (0, 1], optional
        Use this quantile of ``|r_i|`` instead of the maximum.
    mask, z_offset
        As for :class:`ResidualMonitor`.
    floor : float
        Smallest threshold.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> from fdi_symbolic.servo import simulate
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> calibrate_thresholds(f, [simulate(duration=4.0)], mask=3.0).shape
    (3,)
    """
    if not records:
        raise SimulationError("calibrate_thresholds needs at least one fault-free record")
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not math.isfinite(margin) or margin <= 0:
        raise SimulationError(f"margin must be a positive number, got {margin!r}")
    if quantile is not None and not (0 < quantile <= 1):
        raise SimulationError(f"quantile must be in (0, 1], got {quantile!r}")
    mon = ResidualMonitor(filter, thresholds=1.0, mask=mask, signature=FaultSignature(
        np.ones((filter.nr, 1), dtype=int), ["any"], list(filter.residuals)), z_offset=z_offset)
    samples = []
    for rec in records:
        if np.any(np.asarray(rec.fault_labels) != NO_FAULT):
            raise SimulationError("calibration records must be fault-free")
        R = mon.residuals(z_of(rec) if z_of is not None else rec.z())
        keep = (np.asarray(rec.t) >= mask) & np.all(np.isfinite(R), axis=1)
        samples.append(np.abs(R[keep]))
    A = np.vstack(samples)
    if A.size == 0:
        raise SimulationError("no calibration samples after the mask")
    stat = A.max(axis=0) if quantile is None else np.quantile(A, quantile, axis=0)
    return np.maximum(stat * margin, max(floor, 1e-12))
