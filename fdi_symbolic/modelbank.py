"""Analytical-only fault diagnosis with a bank of models (paper experiment 2, section VIII, Figs. 9-12).

One measured output (on the paper's servo: the tachogenerator) is compared with the outputs of several models of
the plant, each under one predetermined operating mode: ``r_i = y - y_hat_i``.  The mode whose residual stays below
its threshold while all others exceed theirs is the diagnosis; no single such mode is ``"unknown"`` (a fault outside
the bank).  The bank is generic (any single-input model, any output, any record with ``z(names)``).

The bank is built through the same path as experiment 1: the modes become the outputs of one transfer-matrix model
``y_hat_i = g_i G(s) (a_i u + b_i) + c_i`` on the inputs ``[u, 1]`` (gain and offset of the sensor and of the
actuator), :func:`~fdi_symbolic.design.design_structured_residuals` designs one residual per mode (``W = I`` with
``normalize="paper"``, i.e. exactly ``y - y_hat_i``), :func:`~fdi_symbolic.realize.realize` realizes them and the
monitor runs them through the generated C.

Examples
--------
>>> from fdi_symbolic.modelbank import ModelBank
>>> from fdi_symbolic.servo import SensorOffset, servo_model
>>> bank = ModelBank(servo_model(), {"nominal": None, "tacho_offset_5rpm": SensorOffset("tacho", 5.0, 0.0)},
...                  params={"K1": 3200.0, "T1": 0.79, "K2": 3200.0, "T2": 0.79})
>>> bank.design.W
Matrix([
[1, 0],
[0, 1]])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import sympy as sp

from .design import ResidualDesign, design_structured_residuals
from .errors import DesignError, SimulationError
from .injection import ActuatorGain, ActuatorOffset, SensorGain, SensorOffset, resolve_sensor
from .model import TransferMatrixModel
from .monitor import (
    MonitorResult,
    ResidualMonitor,
    _factorize,
    _gap_lengths,
    after_mask,
    summarize,
)
from .parsing import exact_number, is_identifier
from .realize import DiscreteResidualFilter, realize
from .records import check_sample_rate
from .signature import NO_FAULT, FaultSignature
from .thresholds import calibrate_thresholds

__all__ = ["ModelBank"]

_SUPPORTED = (SensorOffset, SensorGain, ActuatorGain, ActuatorOffset)


class ModelBank:
    """A bank of mode models on one measured output.

    Parameters
    ----------
    model : TransferMatrixModel
        The plant (e.g. the paper's SITO servo model).
    modes : mapping name -> fault or None
        ``None`` is the fault-free mode; faults are ``SensorOffset``/``SensorGain`` on the measured sensor,
        ``ActuatorGain`` or ``ActuatorOffset`` (predetermined faults; their onset time is ignored).
    output : str
        The measured output (default ``"y2"``).
    params : mapping, optional
        Parameter values (default: the model's nominal values).
    Ts : float
        Sample time of the bank's discrete filter, in seconds (default 0.001).
    thresholds : sequence of float, optional
        Per mode; else call :meth:`calibrate`.
    mask : float
        Initial masking in seconds (the paper: 3 s).
    u_offset : float
        Subtracted from ``u`` (e.g. the identified friction PWM).

    Examples
    --------
    >>> from fdi_symbolic.servo import SensorOffset, servo_model
    >>> bank = ModelBank(servo_model(), {"nominal": None, "offset": SensorOffset("tacho", 5.0, 0.0)})
    >>> bank.modes, bank.filter.nz
    (('nominal', 'offset'), 4)
    """

    def __init__(self, model: TransferMatrixModel, modes: Mapping[str, Any], output: str = "y2",
                 params: Mapping[str, float] | None = None, Ts: float = 0.001, thresholds: Any = None,
                 mask: float = 3.0, u_offset: float = 0.0) -> None:
        if not isinstance(model, TransferMatrixModel):
            raise DesignError(f"model must be a TransferMatrixModel, got {type(model).__name__}")
        if model.nu != 1:
            raise DesignError(f"the model bank needs a single-input model, got {model.nu} inputs")
        if output not in model.outputs:
            raise DesignError(f"unknown output {output!r}; the model's outputs are {list(model.outputs)}")
        if not isinstance(modes, Mapping) or len(modes) < 2:
            raise DesignError("modes must map at least two mode names to a fault (or None for fault-free)")
        # the measured output's sensor name: its alias on the plant, if the model declares one (else the output)
        self.sensor = next((a for a, o in model.sensor_aliases.items() if o == output), output)
        G = model.G[model.outputs.index(output), 0]
        K = sp.limit(G, model.s, 0) if G.has(model.s) else G
        rows, self.mode_faults = [], {}
        for name, spec in modes.items():
            if not (isinstance(name, str) and is_identifier(name)):
                raise DesignError(f"mode name {name!r} is not an identifier")
            g, a, b, c = sp.Integer(1), sp.Integer(1), sp.Integer(0), sp.Integer(0)
            if spec is None:
                self.mode_faults[name] = NO_FAULT
            elif not isinstance(spec, _SUPPORTED):
                raise DesignError(f"mode {name!r}: {type(spec).__name__} is not a predetermined mode the bank can model; "
                                  f"use one of {[c.__name__ for c in _SUPPORTED]}")
            else:
                if isinstance(spec, (SensorOffset, SensorGain)):
                    try:
                        seen = resolve_sensor(spec, model.outputs, model.sensor_aliases, f"model {model.name!r}")
                    except SimulationError as exc:
                        raise DesignError(f"mode {name!r}: {exc}") from None
                    if seen.sensor != output:
                        raise DesignError(f"mode {name!r}: a {spec.sensor} fault is invisible on output {output!r}")
                    spec = seen                       # named by the output: its fault is the output's
                if isinstance(spec, SensorOffset):
                    c = exact_number(spec.size, f"mode {name!r}", DesignError)
                elif isinstance(spec, SensorGain):
                    g = exact_number(spec.factor, f"mode {name!r}", DesignError)
                elif isinstance(spec, ActuatorGain):
                    a = exact_number(spec.factor, f"mode {name!r}", DesignError)
                else:
                    b = exact_number(spec.size, f"mode {name!r}", DesignError) / K
                self.mode_faults[name] = spec.fault
            rows.append([g * a * G, sp.cancel(g * G * b + c)])
        self.modes = tuple(modes)
        self.output = output
        self.input = model.inputs[0]
        self.bank_model = TransferMatrixModel(rows, inputs=[model.inputs[0], "one"],
                                              outputs=[f"y_{m}" for m in self.modes], s=model.s,
                                              params={k: v for k, v in model.nominal.items()
                                                      if k in {p.name for p in sp.Matrix(rows).free_symbols}},
                                              name=f"{model.name}_bank")
        faults = [f"f_y_{m}" for m in self.modes]
        n = len(self.modes)
        self.design: ResidualDesign = design_structured_residuals(
            self.bank_model, faults=faults, structure=np.eye(n, dtype=int).tolist(), normalize="paper")
        values = dict(model.nominal)
        values.update(params or {})
        values = {k: v for k, v in values.items() if k in {p.name for p in self.bank_model.parameters}}
        self.filter: DiscreteResidualFilter = realize(self.design, params=values, Ts=Ts)
        # mode i is the diagnosis when residual i is silent and all the others fire
        self.signature = FaultSignature([[0 if i == k else 1 for k in range(n)] for i in range(n)], list(self.modes),
                                        list(self.design.residuals))
        self.mask = mask
        self.u_offset = float(u_offset)
        self.thresholds = None if thresholds is None else np.asarray(thresholds, dtype=float)

    def z_of(self, record: Any) -> np.ndarray:
        """``[y, y, ..., u - u_offset, 1]``: the measured output once per mode, the input, the constant (from any
        record with ``z(names)``, by the model's signal names)."""
        y, u = np.asarray(record.z([self.output, self.input]), dtype=float).T
        n = len(self.modes)
        return np.column_stack([*([y] * n), u - self.u_offset, np.ones(len(y))])

    def calibrate(self, records: Sequence[Any], margin: float = 1.5) -> np.ndarray:
        """Thresholds from fault-free records: ``margin * max |y - y_hat_nominal|`` for every mode."""
        nominal = [m for m, f in self.mode_faults.items() if f == NO_FAULT]
        if not nominal:
            raise SimulationError("calibration needs a fault-free mode (None) in the bank")
        th = calibrate_thresholds(self.filter, records, margin=margin, mask=self.mask, z_of=self.z_of)
        # every mode residual differs from the nominal one by a known signal only: use the nominal spread for all
        self.thresholds = np.full(len(self.modes), th[self.modes.index(nominal[0])])
        return self.thresholds

    def monitor(self) -> ResidualMonitor:
        if self.thresholds is None:
            raise SimulationError("no thresholds: pass thresholds= or call calibrate(records)")
        return ResidualMonitor(self.filter, self.thresholds, mask=self.mask, signature=self.signature, z_of=self.z_of)

    def run(self, record: Any) -> MonitorResult:
        """Residuals, flags and the diagnosis over a record (decisions are fault names: ``"no fault"``, ``"f_y2"``...).

        Before the mask and whenever no single mode is consistent, the decision is ``"unknown"`` after the mask
        (``"no fault"`` before it); so is every sample of a gap of non-finite data longer than the monitor's
        ``max_gap``.  The mask and the delays count from the record's first sample.
        """
        mon = self.monitor()
        check_sample_rate(record, self.filter.Ts)
        Z = self.z_of(record)
        t = np.asarray(record.t, dtype=float)
        clock = np.arange(len(t)) * self.filter.Ts       # from the first sample: the mask and the delays
        onset = record.fault_onset
        onset = None if onset is None else float(clock[min(int(np.searchsorted(t, onset)), len(t) - 1)])
        R = mon.residuals(Z)
        flags, valid = mon.flags(R, clock)
        modes = mon.decisions(flags)
        codes, names = _factorize(modes)
        mapped = np.array([self.mode_faults.get(m, "unknown") if m != NO_FAULT else "unknown" for m in names],
                          dtype=object)[codes]
        mapped[~after_mask(len(t), self.filter.Ts, self.mask)] = NO_FAULT
        invalid = ~np.all(np.isfinite(Z), axis=1)    # invalid for longer than the filters bridge: no mode is known
        mapped[invalid & (_gap_lengths(invalid) * self.filter.Ts > mon.max_gap)] = "unknown"
        res = summarize(clock, R, flags, mapped, valid, onset, self.thresholds, record,
                        tuple(self.design.residuals), times=t)
        res.extra["modes"] = modes
        return res
