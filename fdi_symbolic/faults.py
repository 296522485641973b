"""Additive faults of a transfer-matrix model (how each fault enters ``y``).

* sensor fault on output *i*: the unit column ``e_i`` (named ``f_<output>``),
* actuator fault on input *j*: the column ``G[:, j]`` (named ``f_<input>``),
* process fault: any given ``ny x 1`` column.

Examples
--------
>>> from fdi_symbolic import TransferMatrixModel
>>> from fdi_symbolic.faults import make_faults
>>> m = TransferMatrixModel.from_strings([["K1/(T1*s + 1)"], ["K2/(T2*s + 1)"]])
>>> [f.name for f in make_faults(m)]
['f_y1', 'f_y2', 'f_u']
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import sympy as sp

from .errors import DesignError, ModelError
from .model import TransferMatrixModel
from .parsing import exact_floats, is_identifier, parse_rational

__all__ = ["Fault", "default_faults", "make_faults"]


@dataclass(frozen=True)
class Fault:
    """One additive fault: its name, kind and the ``ny x 1`` column it enters ``y`` through.

    Parameters
    ----------
    name : str
        The fault's name (``f_y1``, ``f_u``, ``leak``).
    kind : str
        ``"sensor"``, ``"actuator"`` or ``"process"``.
    column : sympy.ImmutableMatrix
        The ``ny x 1`` transfer column from the fault to the outputs.
    signal : str or None
        The output (sensor fault) or input (actuator fault) it acts on; None for a process fault.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> f = default_faults(TransferMatrixModel.from_strings([["1/(s+1)"]]))[0]
    >>> f.name, f.kind
    ('f_y1', 'sensor')
    """

    name: str
    kind: str  # "sensor", "actuator" or "process"
    column: sp.ImmutableMatrix
    signal: str | None = None


def default_faults(model: TransferMatrixModel) -> list[Fault]:
    """A sensor fault on every output, then an actuator fault on every input.

    Parameters
    ----------
    model : TransferMatrixModel
        The plant model (its outputs and inputs name the faults).

    Returns
    -------
    list of Fault
        ``f_<output>`` for every output, then ``f_<input>`` for every input.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> [f.name for f in default_faults(TransferMatrixModel.from_strings([["1/(s+1)", "1/(s+2)"]]))]
    ['f_y1', 'f_u1', 'f_u2']
    """
    ny = model.ny
    out = [Fault(f"f_{y}", "sensor", sp.ImmutableMatrix([[1 if k == i else 0] for k in range(ny)]), y)
           for i, y in enumerate(model.outputs)]
    out += [Fault(f"f_{u}", "actuator", sp.ImmutableMatrix(model.G[:, j]), u) for j, u in enumerate(model.inputs)]
    return out


def _column(model: TransferMatrixModel, name: str, spec: Any) -> sp.ImmutableMatrix:
    if isinstance(spec, sp.MatrixBase):
        entries = list(spec)
        if spec.shape not in ((model.ny, 1), (1, model.ny)):
            raise DesignError(f"fault {name!r}: column has shape {spec.shape}, expected ({model.ny}, 1)")
    elif isinstance(spec, (list, tuple)):
        entries = [e[0] if isinstance(e, (list, tuple)) and len(e) == 1 else e for e in spec]
        if len(entries) != model.ny:
            raise DesignError(f"fault {name!r}: column has {len(entries)} entries, expected {model.ny} (one per output)")
    else:
        raise DesignError(f"fault {name!r}: expected a column of {model.ny} entries, got {type(spec).__name__}")
    table = {model.s.name: model.s, **{p.name: p for p in model.parameters}}
    parsed = []
    for i, e in enumerate(entries):
        if isinstance(e, str):
            try:
                e = parse_rational(e, model.s.name, dict(table), allow_new=False, where=f"fault {name!r}[{i}]")
            except ModelError as exc:
                raise DesignError(str(exc)) from None
        parsed.append([e])
    if all(sp.sympify(row[0]) == 0 for row in parsed):
        raise DesignError(f"fault {name!r}: the column is zero, so the fault never reaches an output")
    # a fault column may be improper (a fault entering through s): the design then filters it into a proper
    # response; the entries are validated (rational, real) over (s + 1)^excess and multiplied back
    s = model.s
    excess = 0
    for row in parsed:
        e = sp.sympify(row[0])
        if isinstance(e, sp.Expr) and e.is_rational_function(*sorted(e.free_symbols, key=str)) and e != 0:
            num, den = sp.fraction(sp.cancel(sp.together(e)))
            if num.has(s) or den.has(s):
                excess = max(excess, sp.Poly(num, s).degree() - sp.Poly(den, s).degree())
    scale = (s + 1) ** excess if excess > 0 else sp.Integer(1)
    try:
        # reuse the model's entry validation (rational, real)
        probe = TransferMatrixModel([[sp.sympify(r[0]) / scale if not isinstance(r[0], (int, float)) else
                                      exact_floats(r[0]) / scale] for r in parsed],
                                    s=s, outputs=model.outputs, inputs=["fault_input"])
    except ModelError as exc:
        msg = str(exc)
        for i in range(model.ny):
            msg = msg.replace(f"G[{i},0]", f"entry {i} ({model.outputs[i]})")
        raise DesignError(f"fault {name!r}: {msg}") from None
    extra = set(probe.parameters) - set(model.parameters)
    if extra:
        raise DesignError(f"fault {name!r}: unknown names {sorted(map(str, extra))}; the model's parameters are "
                          f"{[p.name for p in model.parameters]}")
    return sp.ImmutableMatrix(probe.G.applyfunc(lambda e: sp.cancel(e * scale)))


def make_faults(model: TransferMatrixModel, faults: Any = None, extra: Mapping[str, Any] | None = None) -> list[Fault]:
    """Resolve the *faults* argument of the design.

    Parameters
    ----------
    model : TransferMatrixModel
        The plant model (fault columns are parsed against its Laplace variable and parameters).
    faults : None, sequence of str, or mapping
        ``None``: :func:`default_faults`.  A sequence of names selects default faults
        (``["f_y2", "f_u"]``).  A mapping ``name -> column`` defines *the* faults (it replaces
        the defaults); a value may also be the name of a default fault.
    extra : mapping, optional
        Process faults ``name -> column`` added to the faults above (to the defaults when
        *faults* is None): the one call that keeps the sensor and actuator faults.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> m = TransferMatrixModel.from_strings([["1/(s+1)"], ["1/(s+2)"]])
    >>> [f.kind for f in make_faults(m, {"leak": ["1", "0"], "f_u": "f_u"})]
    ['process', 'actuator']
    >>> [f.name for f in make_faults(m, extra={"leak": ["1", "0"]})]
    ['f_y1', 'f_y2', 'f_u', 'leak']
    """
    defaults = {f.name: f for f in default_faults(model)}
    if faults is None:
        faults = list(defaults)
    if isinstance(faults, str):
        faults = [faults]
    out: list[Fault] = []
    if isinstance(faults, Mapping):
        items = list(faults.items())
    elif isinstance(faults, Sequence):
        items = [(n, None) for n in faults]
    else:
        raise DesignError(f"faults must be None, a list of fault names or a mapping name -> column, got {type(faults).__name__}")
    if not items:
        raise DesignError("faults is empty: expected at least one fault")
    for name, spec in items:
        if not (isinstance(name, str) and is_identifier(name)):
            raise DesignError(f"fault name {name!r} is not an identifier")
        if spec is None or isinstance(spec, str) and spec in defaults:
            key = name if spec is None else spec
            if key not in defaults:
                raise DesignError(f"unknown fault {key!r}; default faults are {list(defaults)} "
                                  "(or give a mapping name -> column for process faults)")
            f = defaults[key]
            out.append(Fault(name, f.kind, f.column, f.signal))
        else:
            out.append(Fault(name, "process", _column(model, name, spec)))
    if extra is not None:
        if not isinstance(extra, Mapping) or not extra:
            raise DesignError("extra faults must be a non-empty mapping name -> column")
        for name, spec in extra.items():
            if not (isinstance(name, str) and is_identifier(name)):
                raise DesignError(f"fault name {name!r} is not an identifier")
            out.append(Fault(name, "process", _column(model, name, spec)))
    names = [f.name for f in out]
    if len(set(names)) != len(names):
        raise DesignError(f"fault names {names} are not unique")
    return out
