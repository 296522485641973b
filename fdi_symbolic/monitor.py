"""The monitor: residual evaluation online and offline, flags (paper eq. 10), masking, debounce and decisions.

:class:`ResidualMonitor` evaluates a :class:`~fdi_symbolic.realize.DiscreteResidualFilter` online
(:meth:`~ResidualMonitor.step`, one sample) or offline (:meth:`~ResidualMonitor.run`, a whole record through the
compiled C batch loop), turns residuals into binary flags ``|r_i| > theta_i`` after an initial mask (the
seconds from the first sample during which no flag is raised while the filters settle: given, or the model file's
``[runtime] mask``), optionally debounces them (k of the last n samples), and matches the binary vector to the fault
signature: the isolated fault, ``"no fault"`` or ``"unknown"``.

It reads any plant's data through the record protocol of :func:`~fdi_symbolic.records.filter_input` (a
:class:`~fdi_symbolic.records.Record`, any object with ``t`` and ``z(names)``, or plain data); thresholds, their
calibration and the mask rule come from :mod:`fdi_symbolic.thresholds`, the model-error bands from
:mod:`fdi_symbolic.modelerror`.  It may import every generic module below it (codegen for the compiled loop), never
a plant's own package.

Examples
--------
>>> import numpy as np
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
>>> from fdi_symbolic.monitor import ResidualMonitor
>>> m = TransferMatrixModel.from_file("models/servo.toml")
>>> filt = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
>>> mon = ResidualMonitor(filt, thresholds=[1.0, 1.0, 1.0], mask=0.0)
>>> mon.step([0.0, 5.0], [0.0]).decision        # y2 = 5 with no input: r1 and r3 fire
'f_y2'
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .codegen import CompiledFilter
from .errors import ModelError, SimulationError
from .modelerror import ModelErrorEnvelope
from .modelfile import DEFAULT_SIGNAL_LIMIT, check_parameter_magnitude
from .numerics import schur_stable
from .realize import DiscreteResidualFilter
from .records import FAULT_FREE_LABELS, filter_input, is_record, signal_array
from .signature import NO_FAULT, UNKNOWN, FaultSignature, decision_sets, multiple_faults, smallest_fault_sets
from .thresholds import after_mask, mask_of, response_times, z_offset_of

__all__ = ["FaultEstimate", "ResidualMonitor", "MonitorStep", "MonitorResult", "summarize"]


@dataclass
class MonitorStep:
    """One online sample: residuals, binary flags (eq. 10), the decision, and whether the sample was valid.

    Parameters
    ----------
    residuals : tuple of float
        The residuals ``r_i`` of the sample (NaN for a sample that was not filtered).
    flags : tuple of int
        The binary flags (0 or 1 per residual, after the mask and the debounce).
    decision : str
        The set-valued decision: a fault, faults joined by ``"|"``, ``"more than one fault: {f_a, f_b}"``,
        ``"no fault"`` or ``"unknown"``.
    valid : bool
        Whether the sample was finite, in range and filtered (False: the filter state was left alone).
    estimate : FaultEstimate or None
        A sequential monitor's estimate of the isolated fault's onset and size from the samples so far (see
        :class:`FaultEstimate`; its onset in seconds from the first sample); None while the decision is not a
        single fault, or without a sequential test.

    Examples
    --------
    >>> MonitorStep((0.1, 2.0), (0, 1), "f_y1", True).decision
    'f_y1'
    """

    residuals: tuple[float, ...]
    flags: tuple[int, ...]
    decision: str
    valid: bool
    estimate: FaultEstimate | None = None


@dataclass(frozen=True)
class FaultEstimate:
    """What an isolated fault is: its onset and its size, with an interval.

    Parameters
    ----------
    fault : str
        The fault (the monitor's single verdict).
    onset : float
        The estimated onset, in the record's time: the sample after the first firing residual's sequential
        statistic last stood at 0 before it crossed its threshold.  For a gain fault, whose effect grows with the
        plant's response (so that the statistic leaves 0 late), once a quarter of a span has passed after the
        crossing: the maximum-likelihood change time of the residuals' exact responses to ``(factor - 1) u(t)``
        from each candidate sample, with the size, the model-error bound's fitted terms and the noise level as
        nuisance parameters (:func:`_change_time`), searched over a span before that reset (the slowest fault
        response's 90 % time, 32 to 2048 samples).
    size : float
        The estimated size in the fault's own units (a sensor offset in its signal's unit; an actuator fault as
        the additive input change it makes): the mean of a residual that sees the fault over the samples from the
        onset plus its response time to the end, over that residual's DC gain to the fault; of the residuals that
        see it, the one with the narrowest interval.
    low, high : float
        The interval: the estimate +- (1.96 standard deviations of the mean, from the residual's long-run noise
        variance, plus the largest model-error bound ``J`` over the samples used), over the DC gain.
    unit : str
        The fault's unit (``""`` where the model declares none, and for a gain).
    kind : {"offset", "gain"}
        ``"offset"``: *size* is an additive step.  ``"gain"`` (an actuator fault whose residuals follow the input
        better than a constant): *size* is the factor the applied input is the commanded one times
        (:class:`~fdi_symbolic.injection.ActuatorGain`), from the least-squares fit of the residual to its exact
        response to ``(factor - 1) u(t)`` from the onset; its interval from the long-run noise over the fit's
        energy and ``J`` over the fit.  Under a constant input the two cannot be told apart and the offset is
        stated.

    Examples
    --------
    >>> FaultEstimate("f_y2", 18.0, 5.1, 4.6, 5.6, "rpm").size
    5.1
    >>> str(FaultEstimate("f_u", 15.0, 0.8, 0.78, 0.82, kind="gain"))
    'f_u from t = 15 s, gain 0.8 (95 % interval 0.78 ... 0.82)'
    """

    fault: str
    onset: float
    size: float
    low: float
    high: float
    unit: str = ""
    kind: str = "offset"

    def __str__(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        what = "gain" if self.kind == "gain" else "size"
        return (f"{self.fault} from t = {self.onset:.12g} s, {what} {self.size:.4g}{unit} "
                f"(95 % interval {self.low:.4g} ... {self.high:.4g}{unit})")


@dataclass
class MonitorResult:
    """A whole record through the monitor.

    ``detection_time`` is the delay in seconds from the true fault onset (from the record's labels) to the first
    alarm, or, for a record without a fault, None.  ``first_decision`` is the decision at that first alarm (what a
    supervisor acting at once would act on).  ``isolated`` is the verdict: the decision that the alarmed samples after
    the first detection agree on most (``"no fault"`` when nothing fired), except that when the last alarmed sample is
    undecided between several faults (``"f_y1|f_y2"``), it is that decision (a verdict of more than one fault, ``"more
    than one fault: {f_y1, f_y2}"``, is the decision most alarmed samples agree on).  ``candidates`` is the set of
    faults of the verdict (``{"f_y1", "f_y2"}`` for ``"f_y1|f_y2"`` and for ``"more than one fault: {f_y1, f_y2}"``,
    ``{"f_y1"}`` for ``"f_y1"``, empty for ``"no fault"`` and ``"unknown"``).  ``isolation_time`` is, for a verdict
    that is a single fault, the delay from the onset (from the first alarm, for a record without labels) to the first
    sample whose (debounced) decision named it, never before the detection; None otherwise.  So a fault named
    ``isolated`` is always its own only candidate and has an isolation time.  ``false_alarm_count`` counts alarm
    onsets before the true fault (anywhere, for a
    fault-free record).  Times are the record's own (``t``, ``detected_at``); delays (``detection_time``,
    ``isolation_time``) and the mask count from its first sample, so the same data at any ``t[0]`` give the same
    answer.  ``invalid_signals`` counts the non-finite samples of every signal that has any, and
    ``unbridged_samples`` the samples decided on them because the signals had been invalid for longer than the
    ``max_gap`` seconds the filters bridge (see :class:`ResidualMonitor`).

    Parameters
    ----------
    t : numpy.ndarray
        The record's time stamps (N,), seconds.
    residuals : numpy.ndarray
        The residuals (N x nr).
    flags : numpy.ndarray
        The binary flags (N x nr, int8) after the mask and the debounce.
    decisions : numpy.ndarray
        The decision of every sample (N, object array of str).
    thresholds : numpy.ndarray
        The thresholds ``theta_i`` (nr,).
    detection_time : float or None
        Seconds from the true fault onset to the first alarm; None without a fault onset or without an alarm.
    detected_at : float or None
        Time stamp (the record's own) of the first alarm (after the onset, for a labelled record); None when
        nothing fired.
    isolated : str
        The verdict (see above).
    false_alarm_count : int
        Alarm onsets before the true fault (anywhere, for a fault-free or unlabelled record).
    invalid_samples : int
        Samples whose residuals are not finite.
    record : object, optional
        The record that was run (None for plain data).
    residual_names : tuple of str, optional
        The residuals' names, in order.
    extra : dict, optional
        Further per-sample arrays (``"decision_codes"``, and ``"upper_thresholds"`` and ``"states"`` with robust
        thresholds).
    candidates : frozenset of str, optional
        The faults of the verdict (empty for ``"no fault"`` and ``"unknown"``).
    isolation_time : float or None, optional
        Seconds from the onset (or from the first alarm, without labels) until the decision first named the single
        fault of the verdict; None otherwise.
    first_decision : str or None, optional
        The decision at the first alarm; None when nothing fired.
    labelled : bool, optional
        Whether the data carried fault labels (False: alarm onsets cannot be told false from the fault).
    invalid_signals : dict, optional
        Signal name -> number of its non-finite samples, for the signals that have any.
    unbridged_samples : int, optional
        Samples decided on invalid signals because their gap was longer than *max_gap*.
    max_gap : float or None, optional
        The seconds of non-finite samples the filters bridge (None when not set by a monitor).
    fault_estimate : FaultEstimate or None, optional
        The isolated fault's onset and size with an interval (a sequential monitor with a design, once a single
        fault is isolated; None otherwise).

    Examples
    --------
    >>> from fdi_symbolic.servo import experiment1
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
    candidates: frozenset = frozenset()
    isolation_time: float | None = None
    first_decision: str | None = None
    labelled: bool = True
    invalid_signals: dict = field(default_factory=dict)
    unbridged_samples: int = 0
    max_gap: float | None = None
    fault_estimate: FaultEstimate | None = None

    def _dt(self) -> float:
        """The record's sample interval (seconds; 1 ms where it has fewer than two samples)."""
        return float(self.t[1] - self.t[0]) if len(self.t) > 1 else 1e-3

    def _digits(self) -> int:
        """Decimals that resolve the sample interval: 3 at 1 ms, 0 at 1 s."""
        return max(0, min(6, -math.floor(math.log10(self._dt()) + 1e-9)))

    def summary(self) -> str:
        det = "not detected" if self.detected_at is None else (
            f"detected at t = {self.detected_at:.{self._digits()}f} s"
            + (f" ({_span(self.detection_time, self._dt())} after the onset)" if self.detection_time is not None else ""))
        iso = "" if self.isolation_time is None else f" (named from +{_span(self.isolation_time, self._dt())})"
        first = "" if self.first_decision in (None, self.isolated) else f"; first decision: {self.first_decision}"
        alarms = (f"false alarms: {self.false_alarm_count}" if self.labelled else
                  f"alarm onsets: {self.false_alarm_count} (the data carry no fault labels: false alarms cannot be "
                  "told from the fault)")
        invalid = ""
        if self.invalid_signals:
            invalid = " (non-finite: " + ", ".join(f"{k} {v}" for k, v in self.invalid_signals.items())
            if self.unbridged_samples:
                invalid += (f"; {self.unbridged_samples} samples past the {self.max_gap:.3g} s gap the filters "
                            "bridge, decided on the invalid signals")
            invalid += ")"
        estimate = "" if self.fault_estimate is None else f"; estimate: {self.fault_estimate}"
        return (f"{det}; isolated: {self.isolated}{iso}{first}{estimate}; {alarms}; invalid samples: "
                f"{self.invalid_samples}" + invalid)


def _span(seconds: float, dt: float = 1e-3) -> str:
    """A time after an onset in the unit of its size and of the sample interval *dt*: ``"250 ms"`` below 1 s at a
    sample interval below 0.1 s, else seconds (a 90 s plant sampled every second is not told its detection times in
    thousands of milliseconds).

    Examples
    --------
    >>> _span(0.25), _span(11.5), _span(1087.0), _span(0.0, dt=1.0)
    ('250 ms', '11.5 s', '1087 s', '0 s')
    """
    if seconds < 1.0 and dt < 0.1:
        return f"{seconds * 1e3:.0f} ms"
    return f"{seconds:.3g} s" if seconds < 1000 else f"{seconds:.0f} s"


def _check_labels(labels: Any, faults: Sequence[str]) -> None:
    """Every distinct label of a record is ``"no fault"`` or faults of the design joined by ``"+"`` (the labels as
    :func:`~fdi_symbolic.records.normalize_label` reads them): a label that is neither would silently count every
    sample as faulty."""
    known = set(faults)
    for lab in set(np.asarray(labels, dtype=object).tolist()):
        if lab != NO_FAULT and not all(part in known for part in str(lab).split("+")):
            raise SimulationError(f"record label {lab!r} is neither 'no fault' (or one of "
                                  f"{sorted(FAULT_FREE_LABELS)}) nor faults of the design {list(faults)} joined by '+'")


def _sample_values(x: Any, what: str) -> list[float]:
    """One sample's values of *what* (``y`` or ``u``) as floats: a list, tuple or 1-D array of real numbers, or one
    real number for a single signal.  Text, bytes, sets and mappings are refused (a string ``"12"`` is not the
    two values 1 and 2), and so are None, booleans and complex numbers."""
    def refuse(got: str) -> SimulationError:
        return SimulationError(f"{what} must be a sequence of real numbers (a list, tuple or 1-D array; one number "
                               f"for a single signal), got {got}")
    if x is None or isinstance(x, (str, bytes, bytearray, set, frozenset, Mapping, bool, np.bool_)):
        raise refuse(f"{type(x).__name__} {x!r}"[:120])
    if isinstance(x, numbers.Real):
        return [float(x)]
    if isinstance(x, np.ndarray):
        if x.ndim > 1 or x.dtype.kind not in "iuf":
            raise refuse(f"an array of shape {x.shape} and dtype {x.dtype}")
        return [float(v) for v in x.reshape(-1)]
    if not isinstance(x, Sequence):
        raise refuse(type(x).__name__)
    out = []
    for v in x:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
            raise refuse(f"an element {v!r} ({type(v).__name__})"[:120])
        out.append(float(v))
    return out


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


def _factorize(decisions: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Integer codes of a decision array and the decisions they stand for (hash-based: a record's decisions are a
    handful of strings repeated, and comparing object arrays string by string is slow)."""
    import pandas as pd

    codes, uniques = pd.factorize(np.asarray(decisions, dtype=object))
    return codes.astype(np.intp), [str(u) for u in uniques]


def _gap_lengths(invalid: np.ndarray) -> np.ndarray:
    """For every sample, how many consecutive invalid samples end at it (0 at a valid one)."""
    idx = np.arange(len(invalid))
    return idx - np.maximum.accumulate(np.where(invalid, -1, idx))


def _rising_edges(a: np.ndarray) -> int:
    a = a.astype(np.int8)
    return int(np.sum(np.diff(np.concatenate([[0], a])) == 1))


def _affine_rows(M: np.ndarray, N: np.ndarray) -> list:
    """The rows of ``[M N]`` as (index into ``[x; z]``, coefficient) pairs of the non-zero entries."""
    nx = M.shape[1]
    return [[(j, float(M[i, j])) for j in range(M.shape[1]) if M[i, j] != 0]
            + [(nx + j, float(N[i, j])) for j in range(N.shape[1]) if N[i, j] != 0] for i in range(M.shape[0])]


class ResidualMonitor:
    """Residuals, binary flags and decisions, online and offline.

    Parameters
    ----------
    filter : DiscreteResidualFilter
        A numeric filter (``realize(..., params=...)``), or one with runtime parameters that have nominal values
        (``realize(design)``): :meth:`run` and :meth:`step` then take the parameters per sample (``params=``).
    thresholds : float or sequence of float
        ``theta_i`` of eq. 10 (one per residual, or one for all); see :func:`~fdi_symbolic.thresholds.calibrate_thresholds`.
    mask : float, optional
        Seconds from the first sample during which no flag is raised, so that the filters' start-up transient is
        not taken for a fault (choose it at least the filter's settling time).  Default: the model file's
        ``[runtime] mask``; without one it must be given (the error says how long this filter takes to settle).
    signature : FaultSignature, optional
        Default: the design's signature.
    debounce : (k, n), optional
        A flag is raised when ``|r_i| > theta_i`` in at least k of the last n samples.
    z_offset : sequence of float, optional
        Subtracted from ``z = [y; u]`` before filtering, one number per filter input (an operating-point
        correction: the signals' values at the point the model describes deviations from).  Default: the model
        file's ``[runtime] operating_point`` (0 for the others).
    ranges : mapping name -> (min, max), optional
        Plausible range of each signal of ``z`` in its own units (default: the model's ``signal_ranges``, from the
        model file's ``[signals]`` table, else +-1e12).  A finite sample outside its range is not data but a
        fault: the sample is kept out of the filter (its state is unchanged) and the decision names the sensor
        fault of that signal (``f_<signal>``) when exactly one measured output is out of range and the signature
        has that fault, else ``"unknown"``.  Finite data whose residuals overflow is likewise ``"unknown"``.
    upper : sequence of float, ModelErrorBound, ScheduledModelErrorBound or ModelErrorEnvelope, optional
        Robust thresholds: constant ones (each >= its threshold), a
        :class:`~fdi_symbolic.modelerror.ModelErrorBound` (provable, from the measured ``z``), a
        :class:`~fdi_symbolic.modelerror.ScheduledModelErrorBound` (a filter fed ``params=`` per sample) or a
        :class:`~fdi_symbolic.modelerror.ModelErrorEnvelope` (sampled, from the inputs) whose bound ``J(t)`` is
        added to the thresholds (``thresholds`` is then the noise part).  A residual is 1 above its robust threshold; 0 below its
        threshold only where the robust threshold equals it (no model-error band: a band can hide a fault's effect
        as well as produce one, so a quiet residual with a band rules nothing out); undecided otherwise.
        Undecided residuals are don't-cares of the isolation.  Default: none (every residual 0 or 1).
    response_times : array (residuals x faults), optional
        Seconds a residual that sees a fault may take to respond to it (default: from the design's ``Rf``, see
        :func:`~fdi_symbolic.thresholds.response_times`).
    max_gap : float, optional
        Seconds of consecutive non-finite samples the filters bridge (default: ``filter.settling_time``, at least
        one sample; ``math.inf`` bridges any gap).  A sample with NaN or inf leaves the filter state alone and
        raises no flag; once the gap is longer than *max_gap*, the residuals say nothing about the plant any more
        and the decision is the sensor fault of the invalid signal (``f_<signal>``) when exactly one measured output
        is invalid and the signature has that fault, else ``"unknown"``, until a valid sample ends the gap.  A
        sensor that is NaN throughout is thus never ``"no fault"``.
    hold : float, optional
        Seconds a residual that was not at 0 during an alarm must stay at 0 before its quiet rules out the faults it
        must see, and the shortest gap without a residual at 1 that ends an alarm (default: the largest finite
        response time, at least the debounce window; 0: a residual back at 0 counts as quiet at once, and any gap
        ends an alarm).
    z_of : callable, optional
        Maps a record of the protocol to its (N, nz) filter input, for records whose columns are not the filter's
        inputs by name (a model bank's monitor: one output per mode); default ``record.z(filter.inputs)``.
    practical : array (residuals x faults) of 0/1, optional
        The signature entries a fault must show above the thresholds, so that a quiet residual rules it out (a
        subset of the signature's).  Default: from the design, the entries that persist for a step fault (not
        ``1*``: a transient depends on the fault's size and shape) and that a fault of plausible size moves over
        this monitor's thresholds, as :mod:`fdi_symbolic.gains` judges it (1x its signal's declared range span,
        through the DC gain); every persistent entry without a design or without declared ranges.
    sequential : CusumTest, optional
        A sequential evaluation (:class:`~fdi_symbolic.sequential.CusumTest` of this filter, ``"cusum"``): a residual
        is at 1 while its two-sided CUSUM statistic is at or above its threshold, instead of a sample above
        ``thresholds``; with ``upper`` a model-error bound, the bound is the statistics' dead zone (whitened term
        by term for a :class:`~fdi_symbolic.modelerror.ModelErrorBound`) and a quiet residual with a band is
        undecided, as above.  ``debounce`` does not apply.  The default response times add three mean delays of
        the test's smallest change.

    The mask, the debounce window, the response times and every delay count samples from the record's first one
    (``t - t[0]``), never the absolute time stamps: the same data at ``t0 = 0`` or at epoch seconds give the same
    flags, decisions and delays.

    Decisions are set-valued: the faults whose signature is consistent with the residuals, written in signature
    order and joined by ``"|"``; ``"unknown"`` when no fault is consistent, ``"no fault"`` when no residual is at 1.
    A fault is ruled out only by evidence that holds:

    * a residual at 1 rules out the faults it is blind to, at once (a flag is already the evidence of an alarm, at
      the false-alarm rate its threshold and ``debounce`` were chosen for);
    * a residual at 0 rules out only the faults it must see in practice (``practical``: a residual whose
      threshold a plausible fault stays under, or that sees a step fault only transiently, says nothing by being
      quiet; nor does a residual about a fault that it needs a larger size to show, threshold over steady gain, than
      the smallest size that could have fired the residuals at 1 that see it, threshold over peak gain: a small
      fault fires the sensitive residual alone), and those only once it has been at 0 continuously for its response
      time
      to that fault, counted from the later of the start of the alarm and the last sample it was not at 0; and a
      residual back at 0 after it fired (or was undecided) in this alarm is undecided for ``hold`` seconds: one
      sample under the threshold is no evidence that a fault it has just seen is absent (a threshold bounds the
      noise, not the fault's effect);
    * an alarm (the samples with a residual at 1) goes on through gaps shorter than ``hold``, so that a fault that
      flickers does not restart the response-time clocks;
    * a single fault that a residual still within its response time must yet confirm is not named alone while the
      others were ruled out by quiet residuals only: those stay among the candidates until it has responded.

    A single fault is thus named only when the data rule out every other one.  When the data rule out every single
    fault, the decision is ``"more than one fault: {f_a, f_b}"`` (:func:`~fdi_symbolic.signature.multiple_faults`):
    the smallest sets of faults not ruled out by a quiet residual that together reach every residual at 1 (several
    sets joined by ``" or "``); ``"unknown"`` when no such set exists either (e.g. two faults whose effects cancel
    in a residual that must see both).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> mon = ResidualMonitor(f, thresholds=[1.0, 1.0, 1.0], mask=0.0, debounce=(1, 2))
    >>> mon.step([5.0, 0.0], [0.0]).decision
    'f_y1'
    """

    def __init__(self, filter: DiscreteResidualFilter, thresholds: Any, mask: float | None = None,
                 signature: FaultSignature | None = None, debounce: tuple[int, int] | None = None,
                 z_offset: Sequence[float] | None = None, ranges: Any = None, upper: Any = None,
                 response_times: Any = None, max_gap: float | None = None, hold: float | None = None,
                 z_of: Callable[[Any], Any] | None = None, practical: Any = None, sequential: Any = None) -> None:
        if not isinstance(filter, DiscreteResidualFilter):
            raise SimulationError(f"filter must be a DiscreteResidualFilter, got {type(filter).__name__}")
        if not filter.numeric:      # response times and the mask need values: nominal ones, varied by params=
            raise SimulationError("the filter has runtime parameters without values: pass filter.at(params), or give "
                                  "the parameters nominal values (then run(record, params=) varies them per sample)")
        if z_of is not None and not callable(z_of):
            raise SimulationError(f"z_of must be a callable record -> filter input, got {z_of!r}")
        self.filter = filter
        self.z_of = z_of
        self.nz, self.nr, self.Ts = filter.nz, filter.nr, filter.Ts
        self.thresholds = _as_thresholds(thresholds, self.nr)
        self.mask = mask_of(filter, mask)
        if max_gap is None:
            max_gap = max(filter.settling_time, filter.Ts)
        if isinstance(max_gap, bool) or not isinstance(max_gap, (int, float)) or math.isnan(max_gap) or max_gap < 0:
            raise SimulationError(f"max_gap must be a number of seconds >= 0 (math.inf: bridge any gap), got "
                                  f"{max_gap!r}")
        self.max_gap = float(max_gap)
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
        self.z_offset = z_offset_of(filter, z_offset)
        self.lo, self.hi = self._ranges(filter, ranges)
        self._out_of_range: dict[tuple, str] = {}
        # sparse rows for the online step: plain Python floats are faster than numpy at this size
        rows = _affine_rows
        self._xrows = rows(filter.A, filter.B)
        self._rrows = rows(filter.C, filter.D)
        self._p_key: tuple | None = None                # runtime parameters of the last online sample
        self._p_rows: tuple | None = (self._xrows, self._rrows) if filter.numeric else None
        self._th = [float(v) for v in self.thresholds]
        self._off = [float(v) for v in self.z_offset]
        self._decisions: dict[tuple, str] = {}
        self._zeros = (0,) * self.nr
        self._compiled: CompiledFilter | None = None
        self.upper = self._upper(upper)
        self._bound_filter = None
        self.sequential, self._zone = self._sequential(sequential)
        self.response_times = self._response_times(response_times)
        self._filter_rt = self.response_times          # the filters' own, for the fault estimate's window
        if self.sequential is not None and response_times is None:
            # a quiet test rules a fault out only after three mean delays of the smallest change it was set for
            delay = 3.0 * self.sequential.delay(self.sequential.change) * self.Ts
            self.response_times = self.response_times + np.where(np.isfinite(delay), delay, 0.0)[:, None]
        self._S = self.signature.matrix.astype(bool)
        # the smallest fault each residual shows persistently (threshold over steady gain) and the smallest that
        # could fire it (over peak gain); set by _practical, 0 (not judged) without a design
        self._needed = self._fires = np.zeros(self._S.shape)
        self._P = self._practical(practical)
        self._set_cache: dict[tuple, str] = {}
        self._online_cache: dict[tuple, str] = {}
        self.hold = self._hold(hold)
        # per residual: the distinct response times to the faults it must see (its quiet rules those out in turn)
        self._rt_levels = [sorted({float(v) for v, s in zip(self.response_times[i], self._S[i]) if s})
                           for i in range(self.nr)]
        self._radix = [3 + len(lv) for lv in self._rt_levels]
        self._lo, self._hi = [float(v) for v in self.lo], [float(v) for v in self.hi]
        self.reset()

    def __getstate__(self) -> dict:
        # the compiled filters are ctypes handles, made again on first use (CompiledFilter.shared)
        state = dict(self.__dict__)
        state["_compiled"] = state["_bound_filter"] = None
        return state

    def _ranges(self, filter: DiscreteResidualFilter, ranges: Any) -> tuple[np.ndarray, np.ndarray]:
        declared = dict(getattr(getattr(filter.design, "model", None), "signal_ranges", {}) or {})
        if ranges is not None:
            if not isinstance(ranges, dict):
                raise SimulationError(f"ranges must be a mapping signal name -> (min, max), got {type(ranges).__name__}")
            unknown = set(ranges) - set(filter.inputs)
            if unknown:
                raise SimulationError(f"ranges for unknown signals {sorted(unknown)}; the signals are {list(filter.inputs)}")
            declared.update(ranges)
        lo = np.full(self.nz, -DEFAULT_SIGNAL_LIMIT)
        hi = np.full(self.nz, DEFAULT_SIGNAL_LIMIT)
        for j, name in enumerate(filter.inputs):
            if name in declared:
                try:
                    a, b = (float(v) for v in declared[name])
                except (TypeError, ValueError):
                    raise SimulationError(f"range of {name!r} must be (min, max), got {declared[name]!r}") from None
                if not (math.isfinite(a) and math.isfinite(b) and a < b):
                    raise SimulationError(f"range of {name!r} must be finite with min < max, got {declared[name]!r}")
                lo[j], hi[j] = a, b
        return lo, hi

    def _upper(self, upper: Any) -> Any:
        if upper is None:
            return None
        if getattr(upper, "scheduled", False):
            self._check_bound_signals(upper)
            f = self.filter
            missing = [k for k in upper.names if k not in f.runtime_parameters]
            if missing:
                raise SimulationError(f"the scheduled model-error bound schedules {missing}, which this filter does not "
                                      f"take per sample (its runtime parameters: {list(f.runtime_parameters)})")
            for k, v in upper.params.items():
                if k in f.runtime_parameters and not math.isclose(float(f.params.get(k, math.nan)), v, rel_tol=1e-12):
                    raise SimulationError(f"the scheduled model-error bound holds {k} = {v:g}, the filter's value is "
                                          f"{f.params.get(k)!r}: build both at the same values")
            return upper
        if getattr(upper, "uses_outputs", False):
            self._check_bound_signals(upper)
            return upper
        if isinstance(upper, ModelErrorEnvelope):
            nu = self.nz - (self.filter.design.model.ny if self.filter.design is not None else 0)
            if upper.gain.shape != (self.nr, nu):
                raise SimulationError(f"the envelope bounds {upper.gain.shape[0]} residuals of {upper.gain.shape[1]} "
                                      f"inputs; this filter has {self.nr} residuals and {nu} inputs")
            return upper
        up = _as_thresholds(upper, self.nr)
        if np.any(up < self.thresholds):
            raise SimulationError(f"upper thresholds {up.tolist()} must not be below the thresholds "
                                  f"{self.thresholds.tolist()}")
        return up

    def _sequential(self, test: Any) -> tuple[Any, Any]:
        """``(test, zone)``: the sequential test (a :class:`~fdi_symbolic.sequential.CusumTest` of this filter) and
        the whitened dead zone of the model-error bound (None where ``J`` per sample goes through the l1 norm)."""
        from .sequential import CusumTest

        if test is None:
            return None, None
        if not isinstance(test, CusumTest):
            raise SimulationError(f"sequential must be a CusumTest, got {type(test).__name__}")
        if test.nr != self.nr or abs(test.Ts - self.Ts) > 1e-12 * self.Ts:
            raise SimulationError(f"the sequential test is for {test.nr} residuals at Ts = {test.Ts:g} s; this "
                                  f"filter has {self.nr} at {self.Ts:g} s")
        if getattr(self.upper, "scheduled", False):
            raise SimulationError("a sequential test takes a ModelErrorBound, an envelope or constant robust "
                                  "thresholds, not a scheduled bound")
        return test, test.zone(self.upper)

    def _check_bound_signals(self, upper: Any) -> None:
        if tuple(upper.inputs) != tuple(self.filter.inputs) or len(upper.residuals) != self.nr:
            raise SimulationError(f"the model-error bound is for signals {list(upper.inputs)} and "
                                  f"{len(upper.residuals)} residuals; this filter has {list(self.filter.inputs)} "
                                  f"and {self.nr}")
        if abs(float(upper.Ts) - self.filter.Ts) > 1e-12 * self.filter.Ts:
            raise SimulationError(f"the model-error bound was computed for Ts = {upper.Ts:g} s, the filter has "
                                  f"{self.filter.Ts:g} s")

    def _response_times(self, rt: Any) -> np.ndarray:
        shape = self.signature.matrix.shape
        if rt is None:
            design = self.filter.design
            if design is None or tuple(design.faults) != tuple(self.signature.faults) \
                    or tuple(design.residuals) != tuple(self.signature.residuals):
                return np.zeros(shape)
            key = ("response_times", tuple(sorted(self.filter.params.items())))
            if key not in design._cache:
                design._cache[key] = response_times(design, self.filter.params)
            return design._cache[key]
        arr = np.asarray(rt, dtype=float)
        if arr.shape != shape or np.any(np.isnan(arr)) or np.any(arr < 0):
            raise SimulationError(f"response_times must be a {shape[0]} x {shape[1]} array of seconds >= 0")
        return arr

    def _practical(self, practical: Any) -> np.ndarray:
        """The entries a fault of plausible size must show (see the class), as a boolean residuals x faults array."""
        S = self._S
        if practical is not None:
            P = np.asarray(practical)
            if P.shape != S.shape or not np.all(np.isin(P, (0, 1))) or np.any(P.astype(bool) & ~S):
                raise SimulationError(f"practical must be a 0/1 array of shape {S.shape} whose entries are entries of "
                                      "the signature")
            return P.astype(bool)
        design = self.filter.design
        if design is None or tuple(design.faults) != tuple(self.signature.faults) \
                or tuple(design.residuals) != tuple(self.signature.residuals):
            return S & self.signature.persistent.astype(bool)
        from .gains import _plausible

        key = ("fault_gains", tuple(sorted(self.filter.params.items())))
        if key not in design._cache:
            design._cache[key] = design.fault_gains(self.filter.params)
        dc, peak, _ = design._cache[key]
        plausible = np.array([_plausible(design.model, f) for f in design.fault_columns])
        gain = np.where(dc > 0, dc, peak)
        with np.errstate(divide="ignore"):
            needed = np.where(gain > 0, self.thresholds[:, None] / np.where(gain > 0, gain, 1.0), math.inf)
            fires = np.where(peak > 0, self.thresholds[:, None] / np.where(peak > 0, peak, 1.0), math.inf)
        self._needed, self._fires = needed, np.minimum(fires, needed)
        return S & (needed <= plausible[None, :]) & self.signature.persistent.astype(bool)

    def _hold(self, hold: Any) -> float:
        if hold is None:        # the slowest response of the design, and at least the debounce window
            slowest = [v for v in np.ravel(self.response_times) if math.isfinite(v)]
            window = (self.debounce[1] if self.debounce else 1) * self.Ts
            return float(max(max(slowest, default=0.0), window))
        if isinstance(hold, bool) or not isinstance(hold, (int, float)) or not math.isfinite(hold) or hold < 0:
            raise SimulationError(f"hold must be a finite number of seconds >= 0, got {hold!r}")
        return float(hold)

    def _residual_codes(self, state: Any, quiet: Any, fired: Any) -> list[int]:
        """Per residual: 0 at 1; 1 undecided (or back at 0 for less than ``hold`` after it was not); 2 + how many
        of its response times its quiet has covered, at 0 (online twin of the codes of :meth:`_decision_codes`)."""
        out = []
        for i, s in enumerate(state):
            if s == 1:
                out.append(0)
            elif s != 0 or (fired[i] and quiet[i] < self.hold):
                out.append(1)
            else:
                out.append(2 + sum(1 for v in self._rt_levels[i] if v <= quiet[i]))
        return out

    def _decide_codes(self, codes: Sequence[int]) -> str:
        """The set-valued decision of per-residual codes (see :meth:`_residual_codes` and the class)."""
        nf = self._S.shape[1]
        hard, soft, pending = np.zeros(nf, bool), np.zeros(nf, bool), np.zeros(nf, bool)
        # per fault, the smallest size that could have fired the residuals at 1 that see it (threshold over peak
        # gain): a quiet residual rules the fault out only if that size holds it over its threshold (threshold over
        # steady gain), not a residual less sensitive to it than one that fired (a small fault fires the sensitive
        # residual alone)
        implied = np.full(nf, -math.inf)
        for i, c in enumerate(codes):
            if c == 0:
                implied = np.maximum(implied, np.where(self._S[i], self._fires[i], -math.inf))
        for i, c in enumerate(codes):
            if c == 0:                      # at 1: rules out the faults it is blind to
                hard |= ~self._S[i]
            elif c >= 2:                    # quiet: rules out the faults it must see (in practice, at that size)
                # whose response time it covered
                sees = self._P[i] & (self._needed[i] <= implied * (1 + 1e-9))
                covered = sees & (self.response_times[i] <= (self._rt_levels[i][c - 3] if c > 2 else -math.inf))
                soft |= covered
                pending |= sees & ~covered
        consistent = ~hard & ~soft
        if consistent.sum() == 1 and pending[consistent].any():
            # the one fault left has a residual that is still to respond to it: not isolated until it has, so the
            # faults that only quiet residuals ruled out stay with it
            consistent |= soft & ~hard
        if not consistent.any():            # no single fault fits: the smallest sets that do
            return self._multiple(tuple(c == 0 for c in codes), tuple(bool(v) for v in ~soft))
        return self._set_names(consistent)

    def _set_names(self, consistent: np.ndarray) -> str:
        key = tuple(bool(v) for v in consistent)
        d = self._set_cache.get(key)
        if d is None:
            names = [f for f, c in zip(self.signature.faults, key) if c]
            d = self._set_cache[key] = "|".join(names) if names else UNKNOWN
        return d

    def _multiple(self, fired: tuple, allowed: tuple) -> str:
        """The decision when no single fault fits: the smallest sets of *allowed* faults reaching every *fired*
        residual, or ``"unknown"``."""
        key = ("multiple", fired, allowed)
        d = self._set_cache.get(key)
        if d is None:
            sets = smallest_fault_sets(self._S, fired, allowed)
            d = self._set_cache[key] = multiple_faults([[self.signature.faults[k] for k in c] for c in sets]) \
                if sets else UNKNOWN
        return d

    def set_decisions(self, state: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Set-valued decisions (see the class) of residual states (N x nr: 0, 1, or 2 = undecided) at times t."""
        codes, labels = self._decision_codes(state, t)
        return np.array(labels, dtype=object)[codes]

    def _decision_codes(self, state: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """:meth:`set_decisions` as integer codes into a list of distinct decisions (code 0: ``"no fault"``)."""
        state = np.asarray(state)
        n = state.shape[0]
        codes = np.zeros(n, dtype=np.intp)
        labels = [NO_FAULT]
        alarm = (state == 1).any(axis=1)
        idx = np.flatnonzero(alarm)
        if not idx.size:
            return codes, labels
        t = np.asarray(t, dtype=float)
        ar = np.arange(n)
        # an alarm begins where no residual was at 1 for longer than hold (a shorter gap continues the alarm)
        prev = np.concatenate([[-1], idx[:-1]])
        start = np.zeros(n, dtype=bool)
        start[idx] = (prev < 0) | ((prev < idx - 1) & (t[idx] - t[np.maximum(prev, 0)] > self.hold))
        ep = np.maximum.accumulate(np.where(start, ar, 0))[idx]
        st = state[idx]
        # each residual's quiet clock: since the alarm began, or since it was last not at 0 in this alarm
        last = np.maximum.accumulate(np.where(state != 0, ar[:, None], -1), axis=0)[idx]
        fired = last >= ep[:, None]
        quiet = t[idx][:, None] - t[np.where(fired, last, ep[:, None])]
        # per residual: 0 at 1; 1 undecided, or back at 0 for less than hold; 2 + the number of its response
        # times its quiet has covered, at 0
        rc = np.empty(st.shape, dtype=np.int64)
        for i in range(self.nr):
            lv = np.asarray(self._rt_levels[i], dtype=float)
            passed = np.searchsorted(lv, quiet[:, i], side="right")
            rc[:, i] = np.where(st[:, i] == 1, 0, np.where((st[:, i] == 0) & ~(fired[:, i] & (quiet[:, i] < self.hold)),
                                                          2 + passed, 1))
        # the decision depends on these codes only, which take few distinct values: decide once per distinct row
        radix = np.asarray(self._radix, dtype=np.int64)
        if float(np.sum(np.log2(radix.astype(float)))) < 62:
            weights = np.concatenate([[1], np.cumprod(radix[:-1])]).astype(np.int64)
            keys = rc @ weights
        else:
            keys = np.unique(rc, axis=0, return_inverse=True)[1].reshape(-1)
        uniq, first, inv = np.unique(keys, return_index=True, return_inverse=True)
        index = {NO_FAULT: 0}
        of_key = np.empty(len(first), dtype=np.intp)
        for j, k in enumerate(first):
            name = self._decide_codes(rc[k].tolist())
            if name not in index:
                index[name] = len(labels)
                labels.append(name)
            of_key[j] = index[name]
        codes[idx] = of_key[np.asarray(inv).reshape(-1)]
        return codes, labels

    def upper_thresholds(self, Z: np.ndarray, params: Mapping[str, Any] | None = None) -> np.ndarray | None:
        """Robust thresholds per sample (N x nr) for the filter input ``Z``, or None without ``upper``; *params*:
        the runtime parameters per sample (as for :meth:`run`), needed by a scheduled bound."""
        if self.upper is None:
            return None
        if not getattr(self.upper, "scheduled", False) and not getattr(self.upper, "uses_outputs", False) \
                and not isinstance(self.upper, ModelErrorEnvelope):
            return np.broadcast_to(self.upper, (Z.shape[0], self.nr))
        # the bound's filters take the samples the residual filter takes: a sample with a non-finite signal leaves
        # their state alone (as step does) and holds the last bound
        ok = np.all(np.isfinite(Z), axis=1)
        keep = np.flatnonzero(ok)
        Zk = Z[keep] - self.z_offset
        if getattr(self.upper, "scheduled", False):
            P = self._schedule(params, Z.shape[0])
            if P is None:
                raise SimulationError("the scheduled model-error bound needs the runtime parameters per sample: pass "
                                      "params=")
            cols = [self.filter.runtime_parameters.index(k) for k in self.upper.names]
            Jk = self.upper.bound(Zk, P[keep][:, cols])
        elif getattr(self.upper, "uses_outputs", False):
            if not self.upper.C.shape[0]:
                return self.thresholds[None, :] + np.broadcast_to(self.upper.offset, (Z.shape[0], self.nr))
            if self._bound_filter is None:      # the bound's filters through the compiled C batch loop
                self._bound_filter = CompiledFilter.shared(self.upper.as_filter())
            self._bound_filter.reset()
            phi = self._bound_filter.run(Zk)
            Jk = self.upper.offset[None, :] + np.abs(phi) @ self.upper.weights.T
        else:
            ny = self.nz - self.upper.gain.shape[1]
            Jk = self.upper.bound(Zk[:, ny:])
        if keep.size == Z.shape[0]:
            return self.thresholds[None, :] + Jk
        from .sequential import _held_rows

        # before the first valid sample: the bound at that sample (NaN without any)
        return self.thresholds[None, :] + _held_rows(ok, Jk, Jk[0] if keep.size else np.nan)

    def _absurd(self, bad: tuple) -> str:
        """The decision for a sample whose signals *bad* (a 0/1 tuple over z) are out of range."""
        d = self._out_of_range.get(bad)
        if d is None:
            model = getattr(self.filter.design, "model", None)
            ny = model.ny if model is not None else self.nz
            names = [self.filter.inputs[j] for j, b in enumerate(bad) if b]
            fault = f"f_{names[0]}" if len(names) == 1 else None
            single_output = len(names) == 1 and bad.index(1) < ny
            d = fault if single_output and fault in self.signature.faults else UNKNOWN
            self._out_of_range[bad] = d
        return d

    def screen(self, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows of ``Z`` with a finite value outside its range: a 0/1 matrix (N x nz) of the culprits, and a copy of
        ``Z`` with those rows set to NaN (so that they leave the filter state alone)."""
        finite = np.isfinite(Z)
        bad = finite & ((Z < self.lo) | (Z > self.hi))
        if bad.any():
            Z = Z.copy()
            Z[bad.any(axis=1)] = np.nan
        return bad, Z

    # ------------------------------------------------------------------ online
    def reset(self) -> None:
        """Zero the filter state, the sample counter and the debounce history."""
        self.x = [0.0] * self.filter.nx
        self.k = 0
        self._gap = 0                           # consecutive non-finite samples up to the last one
        self._hist: deque = deque(maxlen=self.debounce[1] if self.debounce else 1)
        self._hist_hi: deque = deque(maxlen=self.debounce[1] if self.debounce else 1)
        self._episode: float | None = None      # time of the first sample of the current alarm
        self._last_active: list = [None] * self.nr   # per residual: the last sample it was not at 0 (time)
        self._last_alarm = -math.inf            # the last sample with a residual at 1 (time)
        self._in_alarm = False                  # whether the previous sample had a residual at 1
        self._env_state = self.upper.online() if hasattr(self.upper, "online") else None
        if self.sequential is not None:
            from .sequential import _GenericZone

            self._seq_state = self.sequential.online()
            self._zone_state = self._zone.online() if self._zone is not None else _GenericZone(self.sequential)
            self._est_state = _EstimateState(self, self._estimate_parts()) if self._estimate_parts() else None

    def _diagnose(self, flags: tuple) -> str:
        d = self._decisions.get(flags)
        if d is None:
            d = self._decisions[flags] = self.signature.diagnose(flags)
        return d

    def _check_bound_unscheduled(self, params: Any = None) -> None:
        """A model-error bound or envelope (``upper=``) built for the filter at fixed parameter values does not bound
        the residuals of the filter scheduled per sample, so the two are not combined (a wrong band is worse than
        none); a :class:`~fdi_symbolic.modelerror.ScheduledModelErrorBound` is, for the parameters it schedules."""
        if getattr(self.upper, "scheduled", False):
            extra = sorted(k for k in (params or {}) if k not in self.upper.names) if isinstance(params, Mapping) \
                else []
            if extra:
                raise SimulationError(f"params= schedules {extra}, which the model-error bound holds at "
                                      f"{ {k: self.upper.params.get(k) for k in extra} }: build the bound with "
                                      f"schedule={[*self.upper.names, *extra]}")
            return
        if self.upper is not None and not isinstance(self.upper, np.ndarray):
            raise SimulationError("upper= is a model-error bound of the filter at fixed parameter values; it does not "
                                  "cover the filter scheduled per sample with params=: leave out one of the two, or "
                                  "use a ScheduledModelErrorBound (constant upper thresholds, a list of numbers, can "
                                  "be combined with params=)")

    def _online_rows(self, params: Any) -> tuple | None:
        """The sparse rows of the filter at this sample's runtime parameters (None: undefined or unstable there)."""
        f = self.filter
        if params is None:
            if getattr(self.upper, "scheduled", False):
                raise SimulationError("the scheduled model-error bound needs this sample's runtime parameters: pass "
                                      "params= to step")
            if self._p_rows is None:
                raise SimulationError(f"the filter's runtime parameters {list(f.runtime_parameters)} have no values: "
                                      "pass params= (name -> value) to step")
            return self._p_rows
        if not f.runtime_parameters:
            raise SimulationError("this filter has its parameters baked in: step takes no params (realize the design "
                                  "with params=None for runtime parameters)")
        self._check_bound_unscheduled(params)
        try:
            key = tuple(f.schedule({k: float(v) for k, v in params.items()}, [0.0])[0]) \
                if isinstance(params, Mapping) else None
        except (TypeError, ValueError) as exc:
            raise SimulationError(f"params: {exc}") from None
        if key is None:
            raise SimulationError(f"params must be a mapping name -> value, got {type(params).__name__}")
        if key != self._p_key:                # new values: within the magnitudes realize and codegen take
            for k, v in params.items():
                try:
                    check_parameter_magnitude(str(k), float(v), "params: ")
                except ModelError as exc:
                    raise SimulationError(str(exc)) from None
            A, B, C, D = f.matrices_at(key)
            ok = all(np.all(np.isfinite(M)) for M in (A, B, C, D)) and schur_stable(A)
            self._p_key = key
            self._p_cur = (_affine_rows(A, B), _affine_rows(C, D)) if ok else None
        return self._p_cur

    def step(self, y: Sequence[float], u: Sequence[float], params: Mapping[str, float] | None = None) -> MonitorStep:
        """One sample of outputs *y* and inputs *u*; returns residuals, flags and the decision.

        A sample holding NaN or inf gives NaN residuals, no new flags and an unchanged filter state; after more than
        ``max_gap`` seconds of such samples the decision names the invalid signal (see the class).  *params*
        (a filter with runtime parameters): this sample's parameter values, name -> value (the others nominal);
        the filter is then linear parameter-varying, as in :meth:`run` with ``params=``.  A sample whose
        parameters make the filter undefined or unstable gives NaN residuals and ``"unknown"``.
        """
        raw_z = [*_sample_values(y, "y"), *_sample_values(u, "u")]
        if len(raw_z) != self.nz:
            raise SimulationError(f"y and u must hold {self.nz} values together ({list(self.filter.inputs)}), "
                                  f"got {len(raw_z)}")
        rows_now = self._online_rows(params)
        t = self.k * self.Ts
        self.k += 1
        z = [v - o for v, o in zip(raw_z, self._off)]
        if not all(math.isfinite(v) for v in z):
            self._gap += 1
            flags = (0,) * self.nr
            bad = tuple(int(math.isfinite(v) and not lo <= v <= hi) for v, lo, hi in zip(raw_z, self.lo, self.hi))
            if any(bad):
                d = self._absurd(bad)
            elif self._gap * self.Ts > self.max_gap:       # longer than the filters bridge: the invalid signals
                d = self._absurd(tuple(int(not math.isfinite(v)) for v in z))
            else:
                d = self._diagnose(flags)
            return MonitorStep((math.nan,) * self.nr, flags, d, False)
        self._gap = 0
        if not all(lo <= v <= hi for v, lo, hi in zip(raw_z, self._lo, self._hi)):
            bad = tuple(int(not lo <= v <= hi) for v, lo, hi in zip(raw_z, self._lo, self._hi))
            return MonitorStep((math.nan,) * self.nr, self._zeros, self._absurd(bad), False)
        if rows_now is None:
            return MonitorStep((math.nan,) * self.nr, self._zeros, UNKNOWN, False)
        v = self.x + z       # [x; z]: one vector, the rows hold (index, coefficient) pairs over it
        r = _sparse_rows(rows_now[1], v)
        x = _sparse_rows(rows_now[0], v)
        if not all(math.isfinite(a) for a in r) or not all(math.isfinite(a) for a in x):
            return MonitorStep((math.nan,) * self.nr, self._zeros, UNKNOWN, False)   # overflow: an alarm, not a gap
        self.x = x
        if t >= self.mask:
            raw = tuple([1 if abs(a) > th else 0 for a, th in zip(r, self._th)])
        else:
            raw = self._zeros
        raw = self._debounced(self._hist, raw)
        state = raw
        up = self._upper_now(z, params)
        if self.sequential is not None:
            if self._zone is not None:
                jw = self._zone_state.update(z)
            else:
                jw = self._zone_state.update([a - b for a, b in zip(up, self._th)]) if up is not None else None
            terms = self._zone_state.terms if self._zone is not None else None
            fired, g = self._seq_state.update(r, jw, active=t >= self.mask, terms=terms)
            band = [False] * self.nr if up is None else [u > th for u, th in zip(up, self._th)]
            state = tuple(1 if f else (2 if b else 0) for f, b in zip(fired, band))
            decision = self._decide(state, t)
            est = None
            if self._est_state is not None:
                J = [0.0] * self.nr if up is None else [u - th for u, th in zip(up, self._th)]
                self._est_state.update(self.k - 1, r, J, self._seq_state.cusum, fired, raw_z, self._seq_state.w,
                                       self._zone_state.terms if self._zone is not None else None)
                est = self._est_state.estimate(decision)
            return MonitorStep(tuple(r), fired, decision, True, est)
        if up is not None:
            hi = tuple([1 if abs(a) > th else 0 for a, th in zip(r, up)]) if t >= self.mask else self._zeros
            hi = self._debounced(self._hist_hi, hi)
            state = tuple(1 if h else (0 if not lo and u <= th else 2)
                          for h, lo, u, th in zip(hi, raw, up, self._th))
        return MonitorStep(tuple(r), raw, self._decide(state, t), True)

    def _debounced(self, hist: deque, raw: tuple) -> tuple:
        if self.debounce is None:
            return raw
        hist.append(raw)
        k = self.debounce[0]
        return tuple(int(sum(col) >= k) for col in zip(*hist))

    def _upper_now(self, z: list[float], params: Mapping[str, float] | None = None) -> list[float] | None:
        """The robust thresholds for this sample (online twin of :meth:`upper_thresholds`)."""
        if self.upper is None:
            return None
        if self._env_state is None:
            return list(self.upper)
        if getattr(self.upper, "scheduled", False):
            f = self.filter
            J = self._env_state.update(z, [float(params.get(k, f.params.get(k))) for k in self.upper.names])
        elif getattr(self.upper, "uses_outputs", False):
            J = self._env_state.update(z)
        else:
            J = self._env_state.update(z[self.nz - self.upper.gain.shape[1]:])
        return [float(a + b) for a, b in zip(self._th, J)]

    def _decide(self, state: tuple, t: float) -> str:
        """The set-valued decision of one sample (online twin of :meth:`set_decisions`)."""
        last = self._last_active
        if 1 not in state:
            self._in_alarm = False
            self._last_active = [v if s == 0 else t for v, s in zip(last, state)]
            return NO_FAULT
        if self._episode is None or (not self._in_alarm and t - self._last_alarm > self.hold):
            self._episode = t
        self._in_alarm, self._last_alarm = True, t
        ep = self._episode
        fired = [v is not None and v >= ep for v in last]
        quiet = [t - (v if f else ep) for v, f in zip(last, fired)]
        key = tuple(self._residual_codes(state, quiet, fired))
        self._last_active = [v if s == 0 else t for v, s in zip(last, state)]
        d = self._online_cache.get(key)
        if d is None:
            d = self._online_cache[key] = self._decide_codes(key)
        return d

    # ------------------------------------------------------------------ offline
    def residuals(self, Z: np.ndarray, params: Mapping[str, Any] | None = None) -> np.ndarray:
        """Residuals of a record ``Z`` (N x nz) from a zero state, through the compiled C batch loop; *params*
        (runtime parameters per sample, see :meth:`run`) through the C ``_step`` with each sample's parameters."""
        Z = signal_array(Z, self.nz, list(self.filter.inputs))
        P = self._schedule(params, Z.shape[0])
        if self._compiled is None:
            self._compiled = CompiledFilter.shared(self.filter)
        self._compiled.reset()
        return self._compiled.run(Z - self.z_offset, P)

    def _schedule(self, params: Mapping[str, Any] | None, n: int) -> np.ndarray | None:
        """The runtime parameters of each of *n* samples (None: the filter's own, constant coefficients)."""
        f = self.filter
        if params is None:
            if getattr(self.upper, "scheduled", False):
                raise SimulationError("the scheduled model-error bound needs the runtime parameters per sample: pass "
                                      "params=")
            if not f.numeric:
                raise SimulationError(f"the filter's runtime parameters {list(f.runtime_parameters)} have no values: "
                                      "pass params= (name -> number, array per sample or callable of t)")
            return None
        if not f.runtime_parameters:
            raise SimulationError("this filter has its parameters baked in: it takes no params (realize the design "
                                  "with params=None for runtime parameters)")
        self._check_bound_unscheduled(params)
        try:
            return f.schedule(params, np.arange(n) * self.Ts)
        except (TypeError, ValueError) as exc:
            raise SimulationError(f"params: {exc}") from None

    def _unpack(self, record: Any) -> tuple[np.ndarray, np.ndarray, float | None, Any]:
        """``(Z, t, fault_onset, record)`` through the record protocol (:func:`~fdi_symbolic.records.filter_input`);
        the monitor's ``z_of`` maps every record (not plain arrays or mappings of columns)."""
        z_of = self.z_of if is_record(record) else None
        out = filter_input(record, self.filter.inputs, self.Ts, z_of=z_of)
        labels = getattr(out[3], "fault_labels", None)
        if labels is not None and self.signature is not None:
            _check_labels(labels, self.signature.faults)
        return out

    def flags(self, R: np.ndarray, t: np.ndarray, thresholds: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """Binary flags (eq. 10, mask, debounce) of residuals ``R`` at times ``t``; and which samples were valid.

        The mask counts from the first sample (``t[0]``, samples every ``Ts``: :func:`after_mask`), not from t = 0.
        *thresholds* (per residual, or per sample and residual) defaults to the monitor's."""
        th = self.thresholds if thresholds is None else thresholds
        valid = np.all(np.isfinite(R), axis=1)
        raw = (np.abs(np.nan_to_num(R, nan=0.0)) > th) & valid[:, None] & after_mask(len(R), self.Ts, self.mask)[:, None]
        if self.debounce is None:
            return raw.astype(np.int8), valid
        k, n = self.debounce
        c = np.cumsum(np.vstack([np.zeros((1, self.nr)), raw]), axis=0)
        window = c[1:] - c[np.maximum(np.arange(1, len(raw) + 1) - n, 0)]
        return (window >= k).astype(np.int8), valid

    def decisions(self, flags: np.ndarray) -> np.ndarray:
        """The signature's decision for every row of *flags*."""
        codes = flags.astype(np.int64) @ (1 << np.arange(self.nr))
        uniq, inv = np.unique(codes, return_inverse=True)
        names = np.array([self.signature.diagnose([(int(c) >> i) & 1 for i in range(self.nr)]) for c in uniq],
                         dtype=object)
        return names[np.asarray(inv).reshape(-1)]

    def run(self, record: Any, params: Mapping[str, Any] | None = None) -> MonitorResult:
        """A whole record: a :class:`~fdi_symbolic.records.Record` (any plant; its columns picked by name, its fault
        labels giving the onset), any object with a time vector ``t`` and a method ``z(names)`` (and optionally
        ``fault_onset``), or an ``N x nz`` array of ``z`` or a mapping of named columns (sampled at the filter's Ts
        from t = 0, without labels: every alarm is then counted, none can be called false).

        The record's time stamps must be uniform at the filter's Ts; the mask and every delay count from its first
        sample.  Signals invalid (NaN, inf) for longer than ``max_gap`` are a decision of their own (see the class).

        *params* (a filter with runtime parameters, e.g. ``realize(design)`` with ``params=None``): parameters that
        vary while running, per name a number, an array of one value per sample or a callable of the time from the
        record's first sample; the others nominal.  The filter is then linear parameter-varying: its state carries
        over from sample to sample and its coefficients are those of each sample's values (the generated C's
        ``_step(x, z, p, r)`` per sample; numpy without a compiler).  :meth:`step` with ``params=`` gives the same.
        """
        Z, t, onset, record = self._unpack(record)
        n = len(t)
        clock = np.arange(n) * self.Ts          # seconds from the first sample: mask, response times, delays
        onset_rel = None if onset is None else float(clock[min(int(np.searchsorted(t, onset)), n - 1)])
        bad, Zs = self.screen(Z)
        R = self.residuals(Zs, params)
        flags, valid = self.flags(R, clock)
        up = self.upper_thresholds(Zs, params)
        g = None
        if self.sequential is not None:
            flags, g, gc, fit = self._sequential_flags(Zs, R, up)
            state = flags if up is None else np.where(
                flags == 1, 1, np.where(np.asarray(up) <= self.thresholds[None, :], 0, 2)).astype(np.int8)
        elif up is None:
            state = flags
        else:
            high, _ = self.flags(R, clock, up)
            # below the noise threshold rules a fault out only where the model-error band is empty: otherwise the
            # band can hide the fault's effect as well as produce one
            zero = (flags == 0) & (np.asarray(up) <= self.thresholds[None, :])
            state = np.where(high == 1, 1, np.where(zero, 0, 2)).astype(np.int8)
        codes, labels = self._decision_codes(state, clock)

        def code_of(name: str) -> int:
            if name not in labels:
                labels.append(name)
            return labels.index(name)
        rows = np.flatnonzero(bad.any(axis=1))
        for i in rows:
            codes[i] = code_of(self._absurd(tuple(int(b) for b in bad[i])))
        overflow = np.flatnonzero(~valid & np.all(np.isfinite(Zs), axis=1))   # finite data, non-finite residuals
        if overflow.size:
            codes[overflow] = code_of(UNKNOWN)
        nonfinite = ~np.isfinite(Z)
        invalid = nonfinite.any(axis=1)
        unbridged = invalid & (_gap_lengths(invalid) * self.Ts > self.max_gap) & ~bad.any(axis=1) if invalid.any() \
            else invalid          # the common case, a record without gaps: nothing to measure
        if unbridged.any():          # invalid for longer than the filters bridge: decided on the invalid signals
            which, inv = np.unique(nonfinite[unbridged], axis=0, return_inverse=True)
            names = np.array([code_of(self._absurd(tuple(int(b) for b in row))) for row in which], dtype=np.intp)
            codes[unbridged] = names[np.asarray(inv).reshape(-1)]
        decisions = np.array(labels, dtype=object)[codes]
        res = summarize(clock, R, flags, decisions, valid, onset_rel, self.thresholds, record,
                        tuple(self.signature.residuals), coded=(codes, labels), times=t)
        res.labelled = record is not None
        counts = nonfinite.sum(axis=0)
        res.invalid_signals = {name: int(c) for name, c in zip(self.filter.inputs, counts) if c}
        res.unbridged_samples, res.max_gap = int(unbridged.sum()), self.max_gap
        if up is not None:
            res.extra["upper_thresholds"] = np.asarray(up)
            res.extra["states"] = state
        if g is not None:
            res.extra["cusum"] = g
            ok = np.all(np.isfinite(Zs), axis=1) & np.all(np.isfinite(R), axis=1)
            res.fault_estimate = self._fault_estimate(res, Zs, R, up, gc, t, ok, fit)
        return res

    def _estimate_parts(self) -> dict | None:
        """Per fault (by index): the signed DC gains ``Rf(0)`` of every residual and the samples each residual's
        filter takes to respond to it, and the fault's unit; None without a design (cached)."""
        if getattr(self, "_est_parts", False) is not False:
            return self._est_parts
        design = self.filter.design
        self._est_parts = None
        if design is None:
            return None
        from .design import _float_tf, _numeric_Rf

        Rf = _numeric_Rf(design, design._values(self.filter.params))
        nf = len(design.faults)
        dc = np.zeros((self.nr, nf))
        for i in range(self.nr):
            for f in range(nf):
                tf = _float_tf(Rf[i, f], design.model.s)
                if tf is not None and tf[1][-1] != 0:
                    dc[i, f] = float(tf[0][-1] / tf[1][-1])
        dc[~np.isfinite(dc)] = 0.0
        dc[~self._S] = 0.0
        lag = np.ceil(np.asarray(self._filter_rt) / self.Ts).astype(int)
        units, inputs, resp = [], [], {}
        for f, col in enumerate(design.fault_columns):
            units.append(design.model.units.get(col.signal, "") if getattr(col, "signal", None) else "")
            # an actuator fault: the filter column of its input, and each residual's exact (zero-order-hold)
            # response to it, for a gain fault (f = (factor - 1) u)
            sig = getattr(col, "signal", None) if getattr(col, "kind", "") == "actuator" else None
            inputs.append(list(self.filter.inputs).index(sig) if sig in self.filter.inputs else None)
            if inputs[-1] is None:
                continue
            from scipy.signal import cont2discrete

            for i in range(self.nr):
                tf = _float_tf(Rf[i, f], design.model.s) if dc[i, f] else None
                if tf is not None and len(tf[0]) <= len(tf[1]):
                    bz, az, _ = cont2discrete((tf[0], tf[1]), self.Ts, method="zoh")
                    bz = np.ravel(bz)
                    bz = np.concatenate([np.zeros(max(len(az) - len(bz), 0)), bz])
                    resp[(i, f)] = (bz / az[0], np.asarray(az, float) / az[0])
        span, impulse = self._onset_parts(Rf, dc)
        self._est_parts = {"faults": list(design.faults), "dc": dc, "lag": lag, "units": units, "inputs": inputs,
                           "response": resp, "span": span, "impulse": impulse}
        return self._est_parts

    def _onset_parts(self, Rf: Any, dc: np.ndarray) -> tuple[int, dict]:
        """``(span, impulse)`` of the change-time fit (:func:`_change_time`): the samples searched before the
        CUSUM's last reset (:data:`ONSET_SPAN` of the slowest fault response's 90 % time, within
        :data:`ONSET_SHORTEST` ... :data:`ONSET_LONGEST`), and per ``(residual, fault)`` the residual's exact
        (zero-order-hold) response to a unit impulse of the fault, whitened as the test whitens the residual, over
        :data:`ONSET_HISTORY` spans."""
        from scipy.signal import cont2discrete, lfilter

        from .design import _float_tf

        T = self.sequential
        if T is None:
            return ONSET_SHORTEST, {}
        raw, t90 = {}, 0
        horizon = ONSET_HISTORY * ONSET_LONGEST
        for (i, f), v in np.ndenumerate(dc):
            tf = _float_tf(Rf[i, f], self.filter.design.model.s) if v else None
            if tf is None or len(tf[0]) > len(tf[1]):
                continue
            bz, az, _ = cont2discrete((tf[0], tf[1]), self.Ts, method="zoh")
            bz = np.ravel(bz)
            imp = np.zeros(horizon)
            imp[0] = 1.0
            h = lfilter(bz / az[0], np.asarray(az, float) / az[0], imp)
            if not np.all(np.isfinite(h)):
                continue
            raw[(i, f)] = h
            away = np.flatnonzero(np.abs(np.cumsum(h) - v) > 0.1 * abs(v))
            t90 = max(t90, int(away[-1]) + 1 if away.size else 0)
        span = int(min(max(math.ceil(ONSET_SPAN * t90), ONSET_SHORTEST), ONSET_LONGEST))
        n = ONSET_HISTORY * span
        impulse = {}
        for (i, f), h in raw.items():
            h = np.concatenate([h, np.zeros(max(0, n - h.size))])[:n]
            impulse[(i, f)] = T._whiten_one(i, h)
        return span, impulse

    def _onset(self, f: int, kind: str, ks: np.ndarray, W: np.ndarray, E: Sequence[np.ndarray] | None,
               D: np.ndarray, k0: int, cross: int) -> int | None:
        """The sample of fault *f*'s onset that the change-time fit gives (None: nothing to fit), from the taken
        samples *ks* (absolute indices, the last ``ONSET_HISTORY`` spans up to :func:`_onset_after` samples after
        the crossing), their whitened residuals *W*, the bound's whitened terms per residual *E* (None: none), their
        absolute signals *D*, the CUSUM's last reset *k0* and its crossing *cross* (batch and online alike)."""
        parts = self._est_parts
        span = int(parts["span"])
        col = parts["inputs"][f]
        drive = D[:, col] if kind == "gain" and col is not None else np.ones(len(ks))
        use = ks >= k0 - span
        ks, W, d = ks[use], W[use], drive[use]
        cand = np.flatnonzero(ks <= cross)
        if not cand.size:
            return None
        total = np.zeros(cand.size)
        for i in range(self.nr):            # the residuals that see the fault, as independent evidence
            h = parts["impulse"].get((i, f))
            if h is None:
                continue
            e = np.zeros((len(ks), 0)) if E is None else np.asarray(E[i])[use]
            total += _change_time(W[:, i], e, d, h, int(cand[0]), int(cand[-1]))
        if not np.any(total > 0):
            return None
        return int(ks[cand[0] + int(np.argmax(total))])

    def _interval(self, i: int, f: int, n: int, total: float, jmax: float) -> tuple[float, float]:
        """``(estimate, half width)`` of fault *f*'s size from *n* samples of residual *i* summing to *total* and
        the largest model-error bound *jmax* over them."""
        dc = float(self._est_parts["dc"][i, f])
        half = (1.96 / (abs(float(self.sequential.gain[i])) * math.sqrt(n)) + jmax) / abs(dc)
        return total / n / dc, half

    def _gain_interval(self, i: int, sums: Sequence[float]) -> tuple[float, float, bool]:
        """``(factor, half width, better)`` of a gain fault from residual *i*'s window sums ``(n, sum r, sum r^2,
        sum q^2, sum r q, sum |q|, jmax)`` (``q`` its response to ``u`` from the onset): the least-squares factor,
        its interval, and whether the fit to ``q`` leaves less than the fit to a constant."""
        n, sr, srr, sqq, srq, sabs, jmax = sums
        if not sqq > 0 or n < ESTIMATE_SAMPLES:
            return math.nan, math.inf, False
        gamma = srq / sqq
        half = 1.96 / (abs(float(self.sequential.gain[i])) * math.sqrt(sqq)) + jmax * sabs / sqq
        better = srr - srq * srq / sqq < srr - sr * sr / n
        return 1.0 + gamma, half, bool(better)

    def _fault_estimate(self, res: MonitorResult, Zs: np.ndarray, R: np.ndarray, up: Any, g: np.ndarray,
                        t: np.ndarray, ok: np.ndarray, fit: tuple) -> FaultEstimate | None:
        """The isolated fault's onset and size (see :class:`FaultEstimate`), or None; *ok* marks the samples the
        test took, *fit* is ``(W, terms)`` over them (whitened residuals, the bound's terms or None) (the online
        twin: :class:`_EstimateState`)."""
        parts = self._estimate_parts()
        if parts is None or len(res.candidates) != 1 or res.isolated not in parts["faults"]:
            return None
        f = parts["faults"].index(res.isolated)
        fired = res.flags.astype(bool)
        seen = [i for i in range(self.nr) if self._S[i, f] and fired[:, i].any()]
        if not seen:
            return None
        first = min(seen, key=lambda i: int(np.argmax(fired[:, i])))
        cross = int(np.argmax(fired[:, first]))
        zero = np.flatnonzero((g[:cross, first] <= 0.0) & ok[:cross])
        k0 = int(zero[-1]) + 1 if zero.size else 0
        J = np.zeros_like(R) if up is None else np.asarray(up) - self.thresholds[None, :]
        best, gains = None, []
        col = parts["inputs"][f]
        rows = np.flatnonzero(ok & (np.arange(len(R)) >= k0))       # the samples the test took from the onset
        for i in range(self.nr):
            if not parts["dc"][i, f]:
                continue
            start = k0 + int(parts["lag"][i, f])
            use = ok[start:]
            window = R[start:, i][use]
            if window.size < ESTIMATE_SAMPLES:
                continue
            jmax = float(np.max(J[start:, i][use]))
            est, half = self._interval(i, f, window.size, float(np.sum(window)), jmax)
            if best is None or half < best[1]:
                best = (est, half, i)
            if col is not None and (i, f) in parts["response"]:
                from scipy.signal import lfilter

                b, a = parts["response"][(i, f)]
                q = lfilter(b, a, Zs[rows, col])[rows >= start]
                r = R[rows[rows >= start], i]
                sums = (r.size, float(r.sum()), float(r @ r), float(q @ q), float(r @ q), float(np.abs(q).sum()), jmax)
                gains.append((i, *self._gain_interval(i, sums)))
        if best is None:
            return None
        est = self._estimate_of(res.isolated, f, float(t[min(k0, len(t) - 1)]), best, gains)
        keep = np.flatnonzero(ok)
        span = int(parts["span"])
        end = int(np.searchsorted(keep, cross + _onset_after(span)))
        if est.kind == "gain" and end < keep.size:      # a quarter span after the crossing: the change-time fit
            sl = slice(max(0, end + 1 - ONSET_HISTORY * span), end + 1)
            W, terms = fit
            E = None if terms is None else [E[sl] for E, _ in terms]
            k = self._onset(f, est.kind, keep[sl], W[sl], E, Zs[keep[sl]], k0, cross)
            if k is not None:
                est = dataclasses.replace(est, onset=float(t[k]))
        return est

    def _estimate_of(self, fault: str, f: int, onset: float, best: tuple, gains: list) -> FaultEstimate:
        """The estimate of *fault*: a gain where the residual with the narrowest offset interval follows the input
        better than a constant (from the residual with the narrowest gain interval), else the offset."""
        by = {g[0]: g for g in gains}
        if best[2] in by and by[best[2]][3]:
            _, factor, half, _ = min(gains, key=lambda g: g[2])
            return FaultEstimate(fault, onset, factor, factor - half, factor + half, "", "gain")
        est, half = best[0], best[1]
        return FaultEstimate(fault, onset, est, est - half, est + half, self._est_parts["units"][f])

    def _sequential_flags(self, Zs: np.ndarray, R: np.ndarray, up: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                              tuple]:
        """``(fired, g, g_cusum, fit)`` of the sequential test over a record (:meth:`CusumTest.evaluate`; batch twin
        of the online step): a sample with a non-finite signal or residual changes nothing (as :meth:`step`, which
        skips it), fires nothing and keeps the last ``g``; *fit* is ``(W, terms)`` over the samples taken, the
        whitened residuals and the bound's terms (None without a bound's zone)."""
        from .sequential import _held_rows

        T = self.sequential
        n = len(R)
        after = after_mask(n, self.Ts, self.mask)
        ok = np.all(np.isfinite(Zs), axis=1) & np.all(np.isfinite(R), axis=1)
        keep = np.flatnonzero(ok)
        start = int(np.count_nonzero(ok & ~after))      # the valid samples inside the mask
        terms = None
        if self._zone is not None:
            Jw, terms = self._zone.batch(Zs[keep] - self.z_offset, signed=True)
        elif up is not None:
            Jw = T.dead_zone((np.asarray(up) - self.thresholds[None, :])[keep], keep.size)
        else:
            Jw = np.zeros((keep.size, self.nr))
        W = T.whiten(R[keep])
        gk, ck = T.evaluate(W, Jw, start, terms)
        g, gc = _held_rows(ok, gk, 0.0), _held_rows(ok, ck, 0.0)
        fired = ((g >= 1.0) & ok[:, None]).astype(np.int8)
        return fired, g, gc, (W, terms)


#: the fewest samples of a residual a fault estimate is taken from
ESTIMATE_SAMPLES = 10

#: the change-time fit of a gain fault searches the onset this multiple of the slowest fault response's 90 % time
#: before the CUSUM's last reset (at least ONSET_SHORTEST, at most ONSET_LONGEST samples: the span), over the last
#: ONSET_HISTORY spans of samples up to ONSET_AFTER of a span after the crossing
ONSET_SPAN = 1.0
ONSET_SHORTEST = 32
ONSET_LONGEST = 2048
ONSET_HISTORY = 4
#: the fit takes this fraction of a span after the crossing (at least ONSET_SHORTEST samples): the model error the
#: fit leaves grows with the samples after the change, the evidence of its time does not
ONSET_AFTER = 0.25


def _onset_after(span: int) -> int:
    """The samples after the crossing the change-time fit waits for (and takes)."""
    return max(ONSET_SHORTEST, int(ONSET_AFTER * span))


def _change_time(w: np.ndarray, E: np.ndarray, d: np.ndarray, h: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """The change-time statistic of a fault whose whitened residual response is ``q_c(t) = sum_{c <= s <= t}
    h(t - s) d(s)`` (a change at sample *c*: *h* the whitened impulse response, *d* the fault's drive: 1 for an
    offset, the input for a gain), per candidate ``c`` in ``lo ... hi``, for whitened residual samples *w* (n) with
    the bound's whitened terms *E* (n x k) as nuisance regressors: the profile log-likelihood of the change time
    with the size, the terms' coefficients and the noise level unknown (Basseville and Nikiforov 1993, sec. 2.4 and
    7.2), ``-n log(1 - (q_c' P w)^2 / ((q_c' P q_c) (w' P w)))``, ``P`` the projection off the terms' span.  The
    noise level is fitted because the model error the terms leave adds to it: a residual the fit explains worse
    weighs less."""
    from scipy.signal import fftconvolve

    n = w.size
    cands = np.arange(lo, hi + 1)
    q = fftconvolve(np.where(np.arange(n) > hi, d, 0.0), h[:n])[:n] if hi + 1 < n else np.zeros(n)
    num, den = np.zeros(cands.size), np.zeros(cands.size)
    QE = np.zeros((cands.size, E.shape[1]))
    for j in range(cands.size - 1, -1, -1):       # q_c = q_{c+1} + d(c) h shifted to c: one vector at a time
        c = int(cands[j])
        q[c:] += d[c] * h[:n - c]
        num[j], den[j] = q @ w, q @ q
        QE[j] = q @ E
    base = float(w @ w)
    if E.shape[1]:
        A = E.T @ E
        A = A + (1e-9 * np.trace(A) / A.shape[0] + 1e-300) * np.eye(A.shape[0])
        sol = np.linalg.solve(A, np.column_stack([E.T @ w, QE.T]))
        num = num - QE @ sol[:, 0]
        den = den - np.einsum("ij,ji->i", QE, sol[:, 1:])
        base -= float((E.T @ w) @ sol[:, 0])
    ok = den > 1e-12 * max(float(np.max(den)), 1e-300)
    val = np.where(ok, num * num / np.where(ok, den, 1.0), 0.0)
    if not base > 0:
        return np.zeros(cands.size)
    return -n * np.log(np.maximum(1.0 - val / base, 1e-300))


class _EstimateState:
    """The online twin of :meth:`ResidualMonitor._fault_estimate`: per residual *j*, the sample after its
    statistic last stood at 0 (frozen when it first fires), and from there, per residual *i* that a fault seen by
    both reads, the count, sum and largest ``J`` of *i*'s samples from that onset plus *i*'s response lag on, and
    for an actuator fault *i*'s response ``q`` to the input from the onset with the sums of its fit (a fixed
    number of sums and filter states per residual pair: no history is kept)."""

    def __init__(self, mon: ResidualMonitor, parts: dict) -> None:
        self.mon, self.parts = mon, parts
        S, dc, lag = mon._S, parts["dc"], parts["lag"]
        nr = mon.nr
        self.cross: list[int | None] = [None] * nr
        self.k0 = [0] * nr
        # (j, i, lag) -> [start, n, sum, jmax]; (j, i, f) -> [start, filter state, n, sum r, sum r^2, sum q^2,
        # sum r q, sum |q|, jmax]
        self.acc: dict[tuple[int, int, int], list] = {}
        self.gacc: dict[tuple[int, int, int], list] = {}
        for f in range(S.shape[1]):
            for j in range(nr):
                for i in range(nr):
                    if S[j, f] and dc[i, f]:
                        self.acc.setdefault((j, i, int(lag[i, f])), self._fresh(int(lag[i, f])))
                        if (i, f) in parts["response"]:
                            self.gacc[(j, i, f)] = self._fresh_gain(0, i, f)
        self.by_j = {j: [key for key in self.acc if key[0] == j] for j in range(nr)}
        self.gain_by_j = {j: [key for key in self.gacc if key[0] == j] for j in range(nr)}
        # the change-time fit: the last ONSET_HISTORY spans of taken samples (index, whitened residuals, the bound's
        # terms, absolute signals), and per residual the copy taken a span after its crossing, and the fits made
        span = int(parts["span"])
        self.hist: deque = deque(maxlen=ONSET_HISTORY * span)
        self.snapshot: list[tuple | None] = [None] * nr
        self.onsets: dict[tuple[int, int, str], int | None] = {}

    @staticmethod
    def _fresh(start: int) -> list:
        return [start, 0, 0.0, -math.inf]

    def _fresh_gain(self, k0: int, i: int, f: int) -> list:
        a = self.parts["response"][(i, f)][1]
        return [k0 + int(self.parts["lag"][i, f]), np.zeros(len(a) - 1), 0, 0.0, 0.0, 0.0, 0.0, 0.0, -math.inf]

    def update(self, k: int, r: Sequence[float], J: Sequence[float], g: np.ndarray, fired: Sequence[int],
               raw: Sequence[float], w: Sequence[float], terms: Sequence[tuple] | None = None) -> None:
        """Sample *k* (from the first), taken by the test: residuals, model-error bounds, the CUSUM statistics over
        h, flags, the sample's absolute signals *raw* (the inputs of actuator faults), the whitened residuals *w*
        and the bound's terms per residual ``(e, rest)`` (None: none)."""
        self.hist.append((k, np.array(w, dtype=float), None if terms is None else [e for e, _ in terms],
                          np.array(raw, dtype=float)))
        after = _onset_after(int(self.parts["span"]))
        for j, c in enumerate(self.cross):
            if c is not None and self.snapshot[j] is None and k >= c + after:
                self.snapshot[j] = tuple(self.hist)
        for (_, i, _), a in self.acc.items():
            if k >= a[0]:
                a[1] += 1
                a[2] += float(r[i])
                a[3] = max(a[3], float(J[i]))
        for (_, i, f), a in self.gacc.items():
            b, den = self.parts["response"][(i, f)]
            x = float(raw[self.parts["inputs"][f]])
            z = a[1]
            q = b[0] * x + (z[0] if z.size else 0.0)          # direct form II transposed, as lfilter
            for m in range(z.size - 1):
                z[m] = b[m + 1] * x + z[m + 1] - den[m + 1] * q
            if z.size:
                z[-1] = (b[z.size] if len(b) > z.size else 0.0) * x - den[z.size] * q
            if k >= a[0]:
                v = float(r[i])
                a[2] += 1
                a[3] += v
                a[4] += v * v
                a[5] += q * q
                a[6] += v * q
                a[7] += abs(q)
                a[8] = max(a[8], float(J[i]))
        for j in range(self.mon.nr):
            if self.cross[j] is not None:
                continue
            if fired[j]:
                self.cross[j] = k
            elif g[j] <= 0.0:
                self.k0[j] = k + 1
                for key in self.by_j[j]:
                    self.acc[key] = self._fresh(k + 1 + key[2])
                for key in self.gain_by_j[j]:
                    self.gacc[key] = self._fresh_gain(k + 1, key[1], key[2])

    def estimate(self, decision: str) -> FaultEstimate | None:
        parts = self.parts
        if decision not in parts["faults"]:
            return None
        f = parts["faults"].index(decision)
        seen = [j for j in range(self.mon.nr) if self.mon._S[j, f] and self.cross[j] is not None]
        if not seen:
            return None
        first = min(seen, key=lambda j: self.cross[j])
        best, gains = None, []
        for i in range(self.mon.nr):
            if not parts["dc"][i, f]:
                continue
            _, n, total, jmax = self.acc[(first, i, int(parts["lag"][i, f]))]
            if n < ESTIMATE_SAMPLES:
                continue
            est, half = self.mon._interval(i, f, n, total, jmax)
            if best is None or half < best[1]:
                best = (est, half, i)
            if (first, i, f) in self.gacc:
                gains.append((i, *self.mon._gain_interval(i, self.gacc[(first, i, f)][2:])))
        if best is None:
            return None
        est = self.mon._estimate_of(decision, f, self.k0[first] * self.mon.Ts, best, gains)
        snap = self.snapshot[first]
        if est.kind == "gain" and snap is not None:
            key = (first, f, est.kind)
            if key not in self.onsets:
                ks = np.array([h[0] for h in snap])
                W = np.array([h[1] for h in snap])
                E = None if snap[0][2] is None else [np.array([h[2][i] for h in snap]) for i in range(self.mon.nr)]
                D = np.array([h[3] for h in snap])
                self.onsets[key] = self.mon._onset(f, est.kind, ks, W, E, D, self.k0[first], int(self.cross[first]))
            if self.onsets[key] is not None:
                est = dataclasses.replace(est, onset=self.onsets[key] * self.mon.Ts)
        return est


def summarize(t: np.ndarray, R: np.ndarray, flags: np.ndarray, decisions: np.ndarray, valid: np.ndarray,
              onset: float | None, thresholds: np.ndarray, record: Any = None,
              names: tuple[str, ...] = (), coded: tuple[np.ndarray, list[str]] | None = None,
              times: np.ndarray | None = None) -> MonitorResult:
    """Detection time, isolated fault and false alarms from per-sample decisions (an alarm: not ``"no fault"``).

    Delays are taken on *t* (and *onset* on the same axis); *times*, when given, are the record's own time stamps
    of the same samples, reported as ``res.t`` and ``res.detected_at`` (a monitor passes the time from the first
    sample as *t*, so that the delays do not depend on the magnitude of the stamps).

    Parameters
    ----------
    t : numpy.ndarray
        Sample times (N,), seconds, on which the delays are taken.
    R : numpy.ndarray
        Residuals (N x nr).
    flags : numpy.ndarray
        Binary flags (N x nr).
    decisions : numpy.ndarray
        Decision per sample (N, str); every one but ``"no fault"`` is an alarm.
    valid : numpy.ndarray
        Whether each sample's residuals are finite (N, bool); the others are counted as invalid samples.
    onset : float or None
        The true fault onset on the axis of *t*; None for a record without a fault (every alarm is then counted).
    thresholds : numpy.ndarray
        The thresholds (nr,), copied into the result.
    record : object, optional
        The record, kept in the result.
    names : tuple of str, optional
        The residuals' names.
    coded : (numpy.ndarray, list of str), optional
        *decisions* already as integer codes into a list of distinct decisions (default: computed from
        *decisions*).
    times : numpy.ndarray, optional
        The record's own time stamps of the same samples, reported as ``res.t`` and ``res.detected_at`` (default:
        *t*).

    Returns
    -------
    MonitorResult

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(4) * 1.0
    >>> res = summarize(t, np.zeros((4, 1)), np.zeros((4, 1)), np.array(["no fault", "no fault", "f", "f"], dtype=object),
    ...                 np.ones(4, bool), 2.0, np.ones(1))
    >>> res.detection_time, res.isolated
    (0.0, 'f')
    """
    codes, labels = coded if coded is not None else _factorize(decisions)   # (codes into distinct labels)
    shown = t if times is None else np.asarray(times, dtype=float)
    none = labels.index(NO_FAULT) if NO_FAULT in labels else -1
    alarm = codes != none
    before = alarm if onset is None else alarm & (t < onset)
    false_alarms = _rising_edges(before)
    after = alarm if onset is None else alarm & (t >= onset)
    idx = np.flatnonzero(after)
    candidates: frozenset = frozenset()
    isolation_time = first = None
    if idx.size:
        detected_at = float(shown[idx[0]])
        detection_time = None if onset is None else float(t[idx[0]]) - onset
        first = labels[codes[idx[0]]]
        tail = codes[idx[0]:][alarm[idx[0]:]]
        counts = np.bincount(tail, minlength=len(labels))
        best = counts.max()          # the most frequent decision; ties go to the first in sorted order, as np.unique's
        isolated = min(lab for lab, c in zip(labels, counts) if c == best)
        final = labels[codes[idx[-1]]]
        if "|" in final:
            isolated = final             # the data end undecided between faults: that is the verdict
        # (a last sample that shows more than one fault is not: with model error every residual may fire for a while
        # after a large single fault; "more than one fault" is the verdict where it is the decision most samples agree on)
        candidates = frozenset().union(*decision_sets(isolated))
        if len(candidates) == 1:         # when the (debounced) decision first named it
            k = idx[int(np.argmax(codes[idx] == labels.index(isolated)))]
            isolation_time = float(t[k]) - (onset if onset is not None else float(t[idx[0]]))
    else:
        detected_at, detection_time, isolated = None, None, NO_FAULT
    res = MonitorResult(shown, R, flags, decisions, np.asarray(thresholds).copy(), detection_time, detected_at, isolated,
                        false_alarms, int(np.sum(~valid)), record, names, candidates=candidates,
                        isolation_time=isolation_time, first_decision=first)
    res.extra["decision_codes"] = (codes, labels)
    return res
