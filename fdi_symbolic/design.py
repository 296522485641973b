"""Exact symbolic design of structured residuals (paper eqs. 11, 16-23).

For every residual a set ``B`` of faults it must be blind to is chosen (plus all
disturbances).  Its row ``w`` on the primary residual ``e = y - G u`` lies in the
left null space of ``N_B = [Gd, g_k for k in B]`` over the field of rational
functions in ``s`` and the parameters.  The null space is computed exactly as a
minimal-degree polynomial basis (:meth:`RationalAlgebra.left_minimal_basis`), a
combination of basis rows sensitive to every other fault is chosen (weighted so that the smallest fault-to-noise
ratio is largest, see :func:`_weighted_combine`), and the row
``[w, -w G]`` on ``[y; u]`` is divided by a stable polynomial so that the filter
is proper and stable, also for unstable plants.

Examples
--------
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
>>> m = TransferMatrixModel.from_strings([["K1/(T1*s + 1)"], ["K2/(T2*s + 1)"]],
...                                      inputs=["u"], outputs=["y1", "y2"],
...                                      positive=["K1", "K2", "T1", "T2"])
>>> d = design_structured_residuals(m, normalize="paper")
>>> d.W
Matrix([
[          0,            1],
[          1,            0],
[K2/(T2*s + 1), -K1/(T1*s + 1)]])
>>> print(d.signature.table())
    no fault  f_y1  f_y2  f_u
r1         0     0     1    1
r2         0     1     0    1
r3         0     1     1    0
"""

from __future__ import annotations

import cmath
import enum
import functools
import html
import math
import os
import random
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import reduce
from itertools import combinations
from numbers import Number
from typing import Any

import numpy as np
import sympy as sp
from sympy.polys.matrices import DomainMatrix
from sympy.polys.polyerrors import ExactQuotientFailed

from .errors import DesignError, InternalError, StabilityWarning, StructureWarning, TimeScaleWarning
from .faults import Fault, make_faults
from .intervals import interval_range
from .model import TransferMatrixModel
from .parsing import exact_floats, exact_number, is_identifier
from .polyalg import RationalAlgebra
from .progress import _duration
from .progress import note as _note
from .progress import progress as _progress
from .roundoff import simplest_rational
from .signature import FaultSignature
from .structures import _least_order, _row_response, choose_structure

__all__ = ["design_structured_residuals", "ResidualDesign", "ResidualSpec", "PoleRule", "Condition", "MAX_OUTPUTS",
           "MAX_INPUTS", "MAX_FAULTS", "MAX_RESIDUALS", "PROGRESS_DELAY_S", "ESTIMATE_NOTE_S", "estimate_design_seconds",
           "check_design"]

#: sizes beyond which a design is refused at once: its cost grows like the fourth to fifth power of the outputs
#: (one residual per fault, 2-core machine: 32 outputs 10 s, 40 outputs 39 s, 48 outputs 65 s) and linearly in the
#: residuals (the servo: 0.07 s each; 400 rows take 29 s); symbolic parameters cost far more (a bar shows the rest)
MAX_OUTPUTS = 48
MAX_INPUTS = 32
MAX_FAULTS = 64
MAX_RESIDUALS = 64
#: the progress bar (where someone watches, progress=None) appears once a design has run this long (seconds)
PROGRESS_DELAY_S = 2.0
#: a design estimated (:func:`estimate_design_seconds`) to take longer than this prints a one-line estimate first
ESTIMATE_NOTE_S = 60.0
#: the estimate's calibration (2-core machine, bench/run.py's builders; see estimate_design_seconds)
_COST_BASE, _COST_SCALE = 0.001, 0.0014
_COST_OUTPUTS, _COST_INPUTS, _COST_DEGREE = 1.32, 0.92, 0.74
_COST_PER_PARAMETER, _COST_FREE_PARAMETERS = 0.12, 0.0
#: residual equations longer than this are summarized in the text form of a design
_MAX_EQUATION_CHARS = 2000
#: the default filter poles settle to 1 % of their initial transient (4.6 time constants of the slowest pole, as
#: ResidualFilter.settling_time) within the detection time the model asks, and are never faster than this fraction
#: of the Nyquist frequency pi / Ts (Tustin's frequency warping, and a filter as fast as the samples reads noise)
_SETTLE_TIME_CONSTANTS = math.log(100.0)
_FASTEST_POLE_NYQUIST = 0.1
#: the text forms of a design (its str, the CLI's equations and W) print numbers of more than this many significant
#: digits, or of a million or more, as floats of this many digits; the design itself stays exact
_DISPLAY_DIGITS = 4


@dataclass(frozen=True)
class ResidualSpec:
    """What one residual must do: faults it is blind to and faults it must see (None: all it can).

    Parameters
    ----------
    name : str
        The residual's name (``r1``).
    blind : frozenset of str
        The faults it must not respond to.
    required : frozenset of str or None
        The faults it must respond to; None (default): every fault it can see.

    Examples
    --------
    >>> ResidualSpec("r1", frozenset({"f_y1"})).blind
    frozenset({'f_y1'})
    """

    name: str
    blind: frozenset[str]
    required: frozenset[str] | None = None


def _check_size(what: str, n: int, limit: int, name: str) -> None:
    if n > limit:
        raise DesignError(f"{n} {what}: at most {limit} are designed ({name}), because the exact design's time grows "
                          "steeply with them (32 outputs take about 10 s, 48 about a minute); split the model, or "
                          "choose the faults and residuals to design")


def _parse_structure(structure: Any, faults: list[str]) -> list[ResidualSpec]:
    if isinstance(structure, (list, tuple, np.ndarray)):
        _check_size("residuals in the structure", len(structure), MAX_RESIDUALS, "design.MAX_RESIDUALS")
    if structure is None:
        return [ResidualSpec(f"r{i + 1}", frozenset({f})) for i, f in enumerate(faults)]
    if isinstance(structure, np.ndarray):
        structure = structure.tolist()
    if isinstance(structure, (str, bytes)) or not isinstance(structure, Sequence) or len(structure) == 0:
        raise DesignError("structure must be None, a 0/1 matrix (residuals x faults) or a list of fault-name sets")
    first = structure[0]
    if isinstance(first, (set, frozenset)) or (isinstance(first, (list, tuple)) and
                                              (len(first) == 0 or all(isinstance(x, str) for x in first))):
        specs = []
        for i, blind in enumerate(structure):
            if isinstance(blind, str) or not isinstance(blind, (set, frozenset, list, tuple)):
                raise DesignError(f"structure[{i}] must be a set of fault names, got {blind!r}")
            unknown = [b for b in blind if b not in faults]
            if unknown:
                raise DesignError(f"structure[{i}] names unknown faults {unknown}; the faults are {faults}")
            specs.append(ResidualSpec(f"r{i + 1}", frozenset(blind)))
        return specs
    specs = []
    for i, row in enumerate(structure):
        if not isinstance(row, (list, tuple)) or len(row) != len(faults):
            raise DesignError(f"structure row {i} must have {len(faults)} entries (one per fault {faults}), got {row!r}")
        bits = []
        for v in row:
            if isinstance(v, (bool, np.bool_)) or (isinstance(v, (int, np.integer)) and v in (0, 1)):
                bits.append(int(v))
            else:
                raise DesignError(f"structure row {i} entries must be 0 or 1, got {v!r}")
        sens = frozenset(f for f, b in zip(faults, bits) if b)
        if not sens:
            raise DesignError(f"structure row {i} is all zeros: residual r{i + 1} would see no fault")
        specs.append(ResidualSpec(f"r{i + 1}", frozenset(faults) - sens, sens))
    return specs


#: prefixes tried in turn for the residual names (r1, r2, ...): the first whose names are no signal or parameter
RESIDUAL_PREFIXES = ("r", "res", "res_", "resid_")


def _name_residuals(model: TransferMatrixModel, specs: list[ResidualSpec], names: Any) -> list[ResidualSpec]:
    """The specs renamed: *names* when given (checked), else ``r1 ... rN``, or ``res1 ...`` where a signal or
    parameter of the model is called like a residual (an output ``r2`` would make ``r2 = ... r2 ...`` ambiguous)."""
    taken = {*model.outputs, *model.inputs, *model.disturbances, str(model.s), *(p.name for p in model.parameters)}
    if names is None:
        for prefix in RESIDUAL_PREFIXES:
            if not any(f"{prefix}{i + 1}" in taken for i in range(len(specs))):
                break
        else:
            raise DesignError(f"no free residual names: the model's signals and parameters use "
                              f"{', '.join(p + '1' for p in RESIDUAL_PREFIXES)} ...; give residual_names=")
        return [replace(sp_, name=f"{prefix}{i + 1}") for i, sp_ in enumerate(specs)]
    if isinstance(names, (str, bytes)) or not isinstance(names, Sequence):
        raise DesignError(f"residual_names must be a list of {len(specs)} names, got {names!r}")
    names = list(names)
    if len(names) != len(specs):
        raise DesignError(f"residual_names has {len(names)} names for {len(specs)} residuals")
    bad = [n for n in names if not isinstance(n, str) or not is_identifier(n)]
    if bad:
        raise DesignError(f"residual_names must be identifiers, got {bad}")
    if len(set(names)) != len(names):
        raise DesignError(f"residual_names must be distinct, got {names}")
    clash = [n for n in names if n in taken]
    if clash:
        raise DesignError(f"residual_names {clash} are names of the model's signals or parameters: the equations "
                          "would read ambiguously; choose other names")
    return [replace(sp_, name=n) for sp_, n in zip(specs, names)]


def _rational(x: Any, what: str) -> sp.Expr:
    return exact_number(x, what, DesignError)


#: filter poles are accepted with magnitudes in this range (rad/s)
POLE_RANGE = (1e-6, 1e8)
#: a pole given as a float is the shortest rational within this relative tolerance (-0.011111111111111112 is -1/90,
#: not a 17-digit decimal; exact values, ints and sympy numbers are taken as they are)
POLE_TOLERANCE = 1e-9


def _pole_rational(p: Any) -> sp.Expr:
    """A pole's exact value: a float is the shortest rational within POLE_TOLERANCE (the value it was written
    from), anything else exactly."""
    r = _rational(p, "pole")                     # validates (finite, a number)
    if isinstance(p, float) and r != 0:
        q = simplest_rational(p, POLE_TOLERANCE)
        return sp.Rational(q.numerator, q.denominator)
    return r


def _check_pole_size(p: Any, mag: float) -> None:
    if not POLE_RANGE[0] <= mag <= POLE_RANGE[1]:
        raise DesignError(f"pole {p!r} has magnitude {mag:.3g} rad/s, outside {POLE_RANGE[0]:g} ... {POLE_RANGE[1]:g} "
                          "rad/s: scale the model's time unit instead")


def _pole_factors(poles: Any, s: sp.Symbol) -> tuple[list[sp.Expr], bool]:
    """Monic real factors (degree 1 or 2) of the requested poles, in order, and whether to repeat them."""
    if isinstance(poles, (Number, sp.Number)) and not isinstance(poles, bool):
        if isinstance(poles, complex) and poles.imag != 0:
            raise DesignError(f"a single pole {poles!r} must be real (complex poles come in conjugate pairs)")
        return _list_factors([poles.real if isinstance(poles, complex) else poles], s), True
    if isinstance(poles, (str, bytes)) or not isinstance(poles, Sequence) or len(poles) == 0:
        raise DesignError(f"poles must be None, 'plant', a number or a list of numbers, got {poles!r}")
    if len(poles) == 1 and not (isinstance(poles[0], complex) and poles[0].imag):
        return _pole_factors(poles[0], s)       # one rule: a single pole, bare or in a list, is repeated
    return _list_factors(poles, s), False


def _list_factors(poles: Sequence, s: sp.Symbol) -> list[sp.Expr]:
    """Monic real factors of a list of poles, conjugate pairs joined into quadratics."""
    pending = list(poles)
    factors = []
    while pending:
        p = pending.pop(0)
        if isinstance(p, complex) or isinstance(p, sp.Expr) and not p.is_real:
            pc = complex(p)
            if not (math.isfinite(pc.real) and math.isfinite(pc.imag)):
                raise DesignError(f"pole {p!r} is not finite")
            if pc.imag == 0:
                p = pc.real
            else:
                match = next((q for q in pending if isinstance(q, (complex, sp.Expr, Number)) and
                              cmath.isclose(complex(q), pc.conjugate())), None)
                if match is None:
                    raise DesignError(f"complex pole {p!r} needs its conjugate {pc.conjugate()!r} in poles")
                pending.remove(match)
                if pc.real >= 0:
                    raise DesignError(f"pole {p!r} is not stable: expected Re(p) < 0")
                _check_pole_size(p, abs(pc))
                re, mod2 = _pole_rational(pc.real), _pole_rational(abs(pc) ** 2)
                factors.append(s**2 - 2 * re * s + mod2)
                continue
        r = _pole_rational(p)
        if not r < 0:
            raise DesignError(f"pole {p!r} is not stable: expected a negative real part")
        _check_pole_size(p, abs(float(r)))
        factors.append(s - r)
    return factors


#: W is drawn as a matrix up to this many entries; larger ones are summarized
_MAX_PRETTY_ENTRIES = 64
#: entries are shown factored up to this degree (factoring a degree-40 entry takes seconds)
_MAX_FACTOR_DEGREE = 12
#: and up to this many terms of numerator and denominator together (a 192-term entry of 21 parameters takes 4 s):
#: larger ones are shown with their common factors pulled out (``sympy.factor_terms``, linear in their size)
_MAX_FACTOR_TERMS = 48


def _bounded_digits(e: sp.Expr, digits: int = _DISPLAY_DIGITS) -> sp.Expr:
    """*e* for display: its numbers of more than *digits* significant digits (a rational's numerator or denominator
    of more), or of magnitude 1e6 or more, as floats of *digits* significant digits; exponents stay integers."""
    def long(n: int) -> bool:
        n = abs(n)
        return n >= 10**6 or len(str(n).rstrip("0")) > digits

    def visit(x: sp.Expr) -> sp.Expr:
        if x.is_Rational:
            return sp.Float(x, digits) if long(x.p) or long(x.q) else x
        if x.is_Pow:
            return sp.Pow(visit(x.base), x.exp)
        if x.is_Atom:
            return x
        return x.func(*(visit(a) for a in x.args))
    return visit(sp.sympify(e))


def _factor_small(q: sp.Expr) -> sp.Expr:
    """*q* factored where that is cheap (bounded degree and size), else with its common factors pulled out."""
    num, den = sp.fraction(q)
    syms = q.free_symbols
    if sum(len(sp.Add.make_args(e)) for e in (num, den)) > _MAX_FACTOR_TERMS:
        return sp.factor_terms(q)
    deg = max((sp.Poly(e, *syms).total_degree() for e in (num, den) if syms), default=0)
    return sp.factor(q) if deg <= _MAX_FACTOR_DEGREE else sp.factor_terms(q)


@dataclass
class _Row:
    spec: ResidualSpec
    basis_degrees: list[int]
    w: list  # ring elements
    Q: list  # field elements on [y; u]
    order: int
    sensitive: frozenset[str]
    generator_degrees: list[int]
    least: int | None        # the least degree of a generator row that sees the targets
    realizable: int | None   # the least order of a residual with a stable, proper Rf


class ResidualDesign:
    """The result of :func:`design_structured_residuals`.

    The design is held exactly as elements of the field ``ZZ(s, params)``; the sympy
    matrices below are built from them on first access.

    Parameters
    ----------
    model : TransferMatrixModel
        The model designed for.
    faults : sequence of str
        The fault names, in column order.
    fault_columns : sequence of Fault
        The faults, in the same order.
    residuals : sequence of str
        The residual names, in row order.
    specs : sequence of ResidualSpec
        What each residual is blind to and must see.
    minimal_indices : sequence of tuple of int
        Per residual, the left minimal indices of ``N_B`` (see ``minimal_indices`` below).
    orders : sequence of int
        Per residual, the McMillan degree of its filter row.
    normalize : None or "paper"
        The row normalization used (as :func:`design_structured_residuals`'s).
    poles : None, "plant", number or list of numbers
        The *poles* argument the design was made with.
    algebra : RationalAlgebra
        The field ``ZZ(s, params)`` the rows are elements of.
    Q_rows, Rf_rows, Rd_rows : list of list of field elements
        Per residual, the rows of ``Q``, ``Rf`` and ``Rd`` as elements of *algebra*'s field.
    generator_indices : sequence of tuple of int
        Per residual, the left minimal indices of Varga's generator basis (default empty).
    least_orders : sequence of int
        Per residual, the least order of a realizable residual meeting its structure (default empty; see
        ``least_orders`` below).
    pole_note : str or None
        With the default poles: where they are and why (default None).
    scaling : None, "dc" or mapping residual -> fault name
        The resolved *scaling* the rows were scaled with (default None: unscaled).
    scaled_to : sequence of str or None, optional
        Per residual, the fault whose units it reads (default: None for every residual).
    pole_rule : PoleRule or None
        Where the filter poles come from (default None).
    generator_orders : sequence of int, optional
        Per residual, the least degree of a generator row that sees its faults (default: *least_orders*).

    Attributes
    ----------
    model : TransferMatrixModel
    faults : tuple of str
    fault_columns : tuple of Fault
    residuals : tuple of str
    W : sympy.ImmutableMatrix
        ``nr x ny``: acts on the primary residual ``y - G u`` (paper eq. 11).
    Q : sympy.ImmutableMatrix
        ``nr x (ny + nu)``: the residual filter on ``[y; u]``; ``Q = [W, -W G]``.
    Rf : sympy.ImmutableMatrix
        ``nr x nf``: fault-to-residual transfer matrix ``W [g_1 ... g_nf]``.
    Rd : sympy.ImmutableMatrix
        ``nr x nd``: disturbance-to-residual matrix (identically zero).
    specs : tuple of ResidualSpec
        What each residual is blind to and must see.
    minimal_indices : tuple of tuple of int
        Per residual, the left minimal indices of ``N_B = [Gd, g_k (k blind)]``: the row degrees of the minimal
        polynomial basis of the rows ``w`` on the primary residual ``y - G u`` (the paper's eqs. 16-20).
    generator_indices : tuple of tuple of int
        Per residual, the left minimal indices of ``[[G, Gd, G_B], [I, 0, 0]]`` (Varga's formulation): the row
        degrees of a minimal polynomial basis of every residual generator ``[Q_y, Q_u]`` on ``[y; u]`` blind to
        the disturbances and to ``B``.  Each is the McMillan order of that basis row as a filter.  The rows up to
        the residual's ``generator_orders`` are computed exactly (the ones the design combines); the indices above
        it come from the same systems at a random integer point of the parameters (exact for a numeric model; for
        a symbolic one the generic values, except on a set of parameter values of measure zero).
    orders : tuple of int
        Degree of each residual filter row (its McMillan degree as a 1-row system).  With ``normalize=None`` it
        is the least order, ``least_orders``; ``normalize="paper"`` keeps the paper's rows, which can be higher.
    scaled_to : tuple of str or None
        With ``scaling``: the fault whose units each residual reads (unit DC gain from it); None where unscaled.
    least_orders : tuple of int
        The least McMillan order of a **realizable** residual that meets each specification's structure: a filter
        ``Q = q / e`` (``e`` stable, ``Q`` proper) whose fault responses ``Rf`` are stable and proper too, as
        ``normalize=None`` builds it (its ``orders`` equal these).  It is at least ``generator_orders``; a process
        fault with unstable poles (which the row must cancel) or an improper column can need more, found exactly:
        per degree ``k`` from ``generator_orders`` up, the generator rows of degree ``k`` with a stable, proper
        ``Rf`` are the null space of one linear system in the coefficients of the minimal basis's combination.
        With ``normalize="paper"`` the paper's rows are kept and ``orders`` can exceed it.
    generator_orders : tuple of int
        The least degree of a polynomial residual generator row ``[Q_y, Q_u]`` that sees every fault the residual
        must see (the smallest minimal-basis degree at which generator rows do), ignoring the stability and
        properness of ``Rf``: equal to ``least_orders`` except for such process faults.  Example: no inputs and a
        fault ``[1/(s^2+1), 1/s]``: ``generator_orders`` 0 (the row ``[1, 0]``), ``least_orders`` 1
        (``s y2 / (s + p)``, ``Rf = 1 / (s + p)``).
    pole_note : str or None
        With the default poles: where they are and why (the plant's slowest stable pole, ``s = -1``, or faster to
        settle within the model's detection time).
    pole_rule : PoleRule
        Where the filter poles come from, as a flag (given, per residual, the plant's, the paper's, the default at
        the plant's slowest stable pole, raised to the detection time, or the ``s = -1`` fallback).
    blocks : tuple of tuple of str
        The plant's independent parts, as groups of outputs (one group for a plant whose outputs are all tied).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> d = design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"), normalize="paper")
    >>> d.residuals, d.orders, d.signature.isolability()
    (('r1', 'r2', 'r3'), (1, 1, 2), 'strong')
    >>> d.least_orders, d.generator_orders          # the paper's r3 is of order 2 where order 1 suffices
    ((1, 1, 1), (1, 1, 1))
    """

    def __init__(self, model, faults, fault_columns, residuals, specs, minimal_indices, orders,
                 normalize, poles, algebra, Q_rows, Rf_rows, Rd_rows, generator_indices=(), least_orders=(),
                 pole_note=None, scaling=None, scaled_to=None, pole_rule=None, generator_orders=None) -> None:
        self.model: TransferMatrixModel = model
        self.faults: tuple[str, ...] = tuple(faults)
        self.fault_columns: tuple[Fault, ...] = tuple(fault_columns)
        self.residuals: tuple[str, ...] = tuple(residuals)
        self.specs: tuple[ResidualSpec, ...] = tuple(specs)
        self.minimal_indices: tuple[tuple[int, ...], ...] = tuple(minimal_indices)
        self.orders: tuple[int, ...] = tuple(orders)
        self.generator_indices: tuple[tuple[int, ...], ...] = tuple(generator_indices)
        self.least_orders: tuple[int, ...] = tuple(least_orders)
        self.generator_orders: tuple[int, ...] = tuple(least_orders if generator_orders is None else generator_orders)
        self.pole_note: str | None = pole_note
        self.pole_rule: PoleRule | None = pole_rule
        self.scaling = scaling
        self.scaled_to: tuple[str | None, ...] = tuple(scaled_to or (None,) * len(residuals))
        self.normalize = normalize
        self.poles = poles
        self.algebra: RationalAlgebra = algebra
        self.Q_rows = Q_rows      # field elements, one list per residual
        self.Rf_rows = Rf_rows
        self.Rd_rows = Rd_rows
        self._cache: dict[str, Any] = {}
        #: where the symbolic design does not hold as its signature says (:class:`Condition`), empty for a numeric one
        self.conditions: tuple[Condition, ...] = ()
        #: the plant's independent parts (groups of outputs)
        self.blocks: tuple[tuple[str, ...], ...] = (tuple(model.outputs),)

    def conditions_at(self, values: Mapping[str, float]) -> list[Condition]:
        """The :attr:`conditions` that hold at parameter *values* (name -> value; others nominal): where the design
        loses a fault or is undefined.

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml")).conditions_at({})
        []
        """
        full = {**self.model.nominal, **dict(values)}
        return [c for c in self.conditions if c.holds_at(full)]

    #: the attributes that hold elements of the algebra's field (sympy's rings do not pickle)
    _FIELD_ROWS = ("Q_rows", "Rf_rows", "Rd_rows")

    def __getstate__(self) -> dict:
        """Plain data for pickle and ``copy.deepcopy``: the field elements as integer coefficient dicts
        (:meth:`RationalAlgebra.dump`), the algebra as its generators; both are rebuilt exactly on load."""
        state = dict(self.__dict__)
        alg = self.algebra
        for key in self._FIELD_ROWS:
            state[key] = [[alg.dump(x) for x in row] for row in state[key]]
        state["algebra"] = (alg.s, alg.params)
        state["_cache"] = dict(self._cache)
        return state

    def __setstate__(self, state: dict) -> None:
        state = dict(state)
        state.setdefault("conditions", ())
        state.setdefault("blocks", (tuple(state["model"].outputs),))
        alg = RationalAlgebra(*state["algebra"])
        state["algebra"] = alg
        for key in self._FIELD_ROWS:
            state[key] = [[alg.load(x) for x in row] for row in state[key]]
        self.__dict__.update(state)

    def _matrix(self, key: str, rows: list, ncols: int) -> sp.ImmutableMatrix:
        if key not in self._cache:
            to = self.algebra.to_sympy
            self._cache[key] = sp.ImmutableMatrix(len(rows), ncols, [to(x) for row in rows for x in row])
        return self._cache[key]

    @property
    def Q(self) -> sp.ImmutableMatrix:
        return self._matrix("Q", self.Q_rows, self.model.ny + self.model.nu)

    @property
    def W(self) -> sp.ImmutableMatrix:
        return self._matrix("W", [r[: self.model.ny] for r in self.Q_rows], self.model.ny)

    @property
    def Rf(self) -> sp.ImmutableMatrix:
        return self._matrix("Rf", self.Rf_rows, len(self.faults))

    @property
    def Rd(self) -> sp.ImmutableMatrix:
        return self._matrix("Rd", self.Rd_rows, self.model.nd)

    @property
    def signature(self) -> FaultSignature:
        """The exact structural fault signature: ``S[i, k] = 1`` iff ``Rf[i, k]`` is not identically 0."""
        if "signature" not in self._cache:
            M = [[1 if x else 0 for x in row] for row in self.Rf_rows]
            P = self._nonzero_at(sp.Integer(0))
            self._cache["signature"] = FaultSignature(M, self.faults, self.residuals, persistent=P,
                                                      conditions=self._signature_conditions())
        return self._cache["signature"]

    def _signature_conditions(self) -> dict[tuple[str, str | None], str]:
        """The :attr:`conditions` as the signature marks them: (residual, fault) -> where (several joined by "or")."""
        out: dict[tuple[str, str | None], list[str]] = {}
        for c in self.conditions:
            where = f"{_bounded_digits(c.factor)} = 0" + (" (at the nominal values)" if c.at_nominal else
                                         " (possibly in the declared box)" if c.in_box else "")
            out.setdefault((c.residual, c.fault), []).append(where)
        return {k: " or ".join(v) for k, v in out.items()}

    def _nonzero_at(self, s0: sp.Expr) -> list[list[int]]:
        """0/1: ``Rf(s0) != 0`` identically in the parameters (a pole at s0 counts as seen)."""
        out = []
        for row in self.Rf_rows:
            vals = []
            for x in row:
                if not x:
                    vals.append(0)
                    continue
                if s0 == 0:             # in the exact algebra: the terms free of s (numerator and denominator coprime)
                    at0 = [any(m[0] == 0 for m in p.monoms()) for p in (x.numer, x.denom)]
                    vals.append(1 if not at0[1] or at0[0] else 0)
                    continue
                e = sp.cancel(self.algebra.to_sympy(x))
                num, den = sp.fraction(e)
                vals.append(1 if sp.expand(den.subs(self.model.s, s0)) == 0
                            or sp.expand(num.subs(self.model.s, s0)) != 0 else 0)
            out.append(vals)
        return out

    def _values(self, params: Any = None) -> dict[str, float]:
        """The nominal parameter values updated by *params*; DesignError when one has no value."""
        values, missing = self.model.parameter_values(params or None)
        if missing:
            raise DesignError(f"parameters {missing} have no value: give them (params=, or value = in the model file)")
        return values

    def to_control(self, params: Any = None) -> Any:
        """The residual generator ``Q(s)`` as a python-control ``TransferFunction`` on ``[y; u]`` (continuous time),
        at the nominal parameter values updated by *params*: for ``bode``, ``step_response``, ``forced_response``.

        Examples
        --------
        >>> import control
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> d = design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"), normalize="paper")
        >>> Q = d.to_control()
        >>> Q.noutputs, Q.ninputs, round(float(control.dcgain(Q)[0, 2]), 1)     # r1 = y2 - K2/(T2 s+1) u
        (3, 3, -3209.7)
        """
        import control

        values = self._values(params)
        sub = {self.model.parameter(k): sp.Rational(repr(float(v))) for k, v in values.items()}
        s = self.model.s
        nums, dens = [], []
        for i in range(self.Q.rows):
            nrow, drow = [], []
            for j in range(self.Q.cols):
                num, den = sp.fraction(sp.cancel(sp.sympify(self.Q[i, j]).subs(sub)))
                nrow.append([float(c) for c in sp.Poly(num, s).all_coeffs()])
                drow.append([float(c) for c in sp.Poly(den, s).all_coeffs()])
            nums.append(nrow)
            dens.append(drow)
        return control.tf(nums, dens, inputs=[str(x) for x in self.signals], outputs=list(self.residuals),
                          name=f"{self.model.name}_residuals")

    def signature_at(self, s0: Any) -> FaultSignature:
        """The signature of faults at the complex frequency *s0* (``Rf(s0) != 0``): ``0`` for steps, ``sp.I * w``
        for a sinusoid of ``w`` rad/s.  Strong detectability in Varga's sense at that frequency.

        Examples
        --------
        >>> import sympy as sp
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> s = sp.Symbol("s")
        >>> m = TransferMatrixModel(sp.Matrix([[1/(s + 1)], [1/(s + 2)]]))
        >>> d = design_structured_residuals(m, faults={"rate": [s/(s + 3), 0]}, structure=[[1]])
        >>> d.signature_at(0).matrix.tolist(), d.signature_at(sp.I).matrix.tolist()    # a rate fault: no steps
        ([[0]], [[1]])
        """
        try:
            s0 = exact_floats(s0)
        except (sp.SympifyError, TypeError, ValueError):
            raise DesignError(f"s0 must be a number (0, or I*w for a sinusoid), got {s0!r}") from None
        if not s0.is_number or s0.has(sp.zoo, sp.oo, sp.nan):
            raise DesignError(f"s0 must be a finite number, got {s0!r}")
        P = self._nonzero_at(s0)
        return FaultSignature(P, self.faults, self.residuals, persistent=P)

    def __repr__(self) -> str:
        return (f"ResidualDesign(model={self.model.name!r}, residuals={list(self.residuals)}, "
                f"faults={list(self.faults)}, orders={list(self.orders)}, isolability={self.signature.isolability()!r})")

    @property
    def signals(self) -> tuple[sp.Symbol, ...]:
        """Symbols of ``z = [y; u]`` named after the model's signals."""
        return tuple(sp.Symbol(n) for n in (*self.model.outputs, *self.model.inputs))

    def residual_equations(self, factor: bool = True, digits: int | None = None) -> list[sp.Eq]:
        """``r_i = Q_i [y; u]`` as sympy equations (paper eqs. 21-23).

        Parameters
        ----------
        factor : bool
            Each entry with its small factors drawn out (default True).
        digits : int, optional
            For display: numbers of more than *digits* significant digits, or of a million or more, become floats
            of *digits* digits (``2.125e+19`` for ``21252100000000000000``).  Default None: exact.

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> m = TransferMatrixModel.from_file("models/servo.toml")
        >>> design_structured_residuals(m, normalize="paper").residual_equations()[0]
        Eq(r1, -K2*u/(T2*s + 1) + y2)
        >>> m = TransferMatrixModel.from_strings([["1/(s + 1)"], ["1234567/(s + 2)"]])
        >>> d = design_structured_residuals(m, poles=-3, scaling=None)
        >>> d.residual_equations()[2], d.residual_equations(digits=3)[2]
        (Eq(r3, 1234567*y1*(s + 1)/(s + 3) - y2*(s + 2)/(s + 3)), Eq(r3, 1.23e+6*y1*(s + 1)/(s + 3) - y2*(s + 2)/(s + 3)))
        """
        if digits is not None and (isinstance(digits, bool) or not isinstance(digits, int) or digits < 1):
            raise DesignError(f"digits must be None or a positive integer, got {digits!r}")
        key = ("residual_equations", bool(factor))
        if key not in self._cache:           # the CLI, JSON, LaTeX and the manifest all print them: factored once
            z = self.signals
            out = []
            for i, r in enumerate(self.residuals):
                terms = [(_factor_small(q) if factor else q) * zj for q, zj in zip(self.Q.row(i), z) if q != 0]
                out.append(sp.Eq(sp.Symbol(r), sp.Add(*terms)))
            self._cache[key] = out
        eqs = list(self._cache[key])
        return eqs if digits is None else [sp.Eq(e.lhs, _bounded_digits(e.rhs, digits)) for e in eqs]

    def check(self) -> bool:
        """The check every design runs before it is returned, again (cheap: exact products and two random points):
        ``realize`` (and so code generation) calls it, so a design changed or loaded since is refused.

        Raises :class:`~fdi_symbolic.errors.InternalError` naming the residual and what failed; returns True.

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml")).check()
        True
        """
        m, alg = self.model, self.algebra
        G = [[alg.to_field(x) for x in m.G.row(i)] for i in range(m.ny)]
        gcols = {f.name: [alg.to_field(f.column[i]) for i in range(m.ny)] for f in self.fault_columns}
        _prove_rows(m, alg, G, self.specs, self.faults, gcols, self.Q_rows, self.Rf_rows, self.Rd_rows)
        return True

    def verify(self) -> bool:
        """Re-check the design exactly; raise :class:`DesignError` on any violation.

        Checks ``Q [G; I] = 0``, ``Q [Gd; 0] = 0``, ``Rf = W [g_k]``, zero entries for
        blind faults, non-zero entries for required faults, properness and stability of ``Q`` and of ``Rf``.
        """
        m = self.model
        alg = RationalAlgebra(m.s, m.parameters)
        ny, nu = m.ny, m.nu
        Q = [[alg.to_field(x) for x in self.Q.row(i)] for i in range(len(self.residuals))]
        G = [[alg.to_field(x) for x in m.G.row(i)] for i in range(ny)]
        Gd = [[alg.to_field(x) for x in m.Gd.row(i)] for i in range(ny)]
        problems = []
        for i, r in enumerate(self.residuals):
            qy, qu = Q[i][:ny], Q[i][ny:]
            for j in range(nu):
                if alg.dot(qy, [G[k][j] for k in range(ny)]) + qu[j]:
                    problems.append(f"{r} is not blind to input {m.inputs[j]}")
            for j in range(m.nd):
                if alg.dot(qy, [Gd[k][j] for k in range(ny)]):
                    problems.append(f"{r} is not blind to disturbance {m.disturbances[j]}")
            for k, f in enumerate(self.fault_columns):
                rf = alg.dot(qy, [alg.to_field(f.column[a]) for a in range(ny)])
                if rf != alg.to_field(self.Rf[i, k]):
                    problems.append(f"Rf[{r},{f.name}] differs from W g")
                spec = self.specs[i]
                if f.name in spec.blind and rf:
                    problems.append(f"{r} must be blind to {f.name} but is not")
                if spec.required is not None and f.name in spec.required and not rf:
                    problems.append(f"{r} must see {f.name} but does not")
                if rf and alg.s_degree(rf.numer) > alg.s_degree(rf.denom):
                    problems.append(f"Rf[{r},{f.name}] is improper")
                if rf and alg.is_hurwitz(rf.denom) is False:
                    problems.append(f"Rf[{r},{f.name}] has an unstable pole")
            for j, q in enumerate(Q[i]):
                if alg.s_degree(q.numer) > alg.s_degree(q.denom):
                    problems.append(f"{r} entry {j} is improper")
                if q and alg.is_hurwitz(q.denom) is False:
                    problems.append(f"{r} entry {j} has an unstable pole")
        if problems:
            raise DesignError("design verification failed: " + "; ".join(problems))
        return True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (strings for expressions)."""
        return {
            "model": self.model.name,
            "inputs": list(self.model.inputs), "outputs": list(self.model.outputs),
            "faults": list(self.faults), "residuals": list(self.residuals),
            "W": [[str(x) for x in self.W.row(i)] for i in range(self.W.rows)],
            "Q": [[str(x) for x in self.Q.row(i)] for i in range(self.Q.rows)],
            "Rf": [[str(x) for x in self.Rf.row(i)] for i in range(self.Rf.rows)],
            "equations": [f"{e.lhs} = {e.rhs}" for e in self.residual_equations()],
            "blind_to": {sp_.name: sorted(sp_.blind) for sp_ in self.specs},
            "signature": self.signature.to_dict(),
            "orders": list(self.orders),
            "normalize": self.normalize,
            "scaled_to": {r: f for r, f in zip(self.residuals, self.scaled_to) if f},
        }

    def latex(self) -> str:
        """LaTeX of W and the residual equations."""
        eqs = r" \\ ".join(f"{sp.latex(e.lhs)}^*(s) &= {sp.latex(e.rhs)}" for e in self.residual_equations())
        return f"W = {sp.latex(sp.Matrix(self.W))}\n\\begin{{aligned}}{eqs}\\end{{aligned}}"

    def signature_latex(self) -> str:
        """The fault-signature table as a LaTeX ``tabular`` (with the "no fault" column, transient entries 1*).

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> d = design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"), normalize="paper")
        >>> print(d.signature_latex().splitlines()[2])
        & no fault & $f_{y1}$ & $f_{y2}$ & $f_{u}$ \\\\
        """
        sig = self.signature

        def name(f: str) -> str:
            head, _, tail = f.partition("_")
            return f"${head}_{{{tail}}}$" if tail else f"${f}$"
        lines = [r"\begin{tabular}{l" + "c" * (len(sig.faults) + 1) + "}", r"\hline",
                 "& no fault & " + " & ".join(name(f) for f in sig.faults) + r" \\", r"\hline"]
        for i, r in enumerate(sig.residuals):
            cells = [sig._cell(i, k).replace("1c", r"1$^c$") for k in range(len(sig.faults))]
            lines.append(f"${r[0]}_{{{r[1:]}}}$ & 0 & " + " & ".join(cells) + r" \\")
        lines += [r"\hline", r"\end{tabular}"]
        lines += [f"% {x}" for x in sig.legend()]
        return "\n".join(lines)

    def _repr_latex_(self) -> str:
        return f"$$\\displaystyle {self.latex()}$$"

    def _repr_html_(self) -> str:
        eqs = "".join(f"<li>$${sp.latex(e.lhs)}^*(s) = {sp.latex(e.rhs)}$$</li>" for e in self.residual_equations())
        return (f"<p><b>Structured residuals</b> for model <code>{self.model.name}</code>: "
                f"$$W = {sp.latex(sp.Matrix(self.W))}$$</p><ul>{eqs}</ul>{self.signature._repr_html_()}"
                + "<pre>" + html.escape("\n".join(self.summary_lines() + [""] + self.fault_gain_lines())) + "</pre>")

    def __str__(self) -> str:
        lines = [f"Structured residuals for model {self.model.name!r} ({len(self.residuals)} residuals)"]
        W = sp.Matrix(self.W)
        if W.rows * W.cols <= _MAX_PRETTY_ENTRIES:
            lines.append("W =")
            lines.append(sp.pretty(W.applyfunc(_bounded_digits), use_unicode=False))
        else:
            lines.append(f"W = ({W.rows} x {W.cols} matrix, too large to display: see design.W or --json)")
        for e in self.residual_equations(digits=_DISPLAY_DIGITS):
            text = f"{e.lhs} = {e.rhs}"
            lines.append(text if len(text) <= _MAX_EQUATION_CHARS else
                         f"{e.lhs} = (an expression of {len(text)} characters: see design.residual_equations(), "
                         "--latex or --json)")
        lines.append(str(self.signature))
        lines += self.summary_lines()
        gains = self.fault_gain_lines()
        return "\n".join(lines + ([""] + gains if gains else []))

    def fault_gains(self, params: Mapping[str, float] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(dc, peak, peak_frequency)``: per residual and fault, ``|Rf(0)|``, ``max_w |Rf(jw)|`` and the frequency
        of that peak in rad/s (0: at DC, ``inf``: at high frequency), at the nominal parameters updated by *params*.

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> d = design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"), normalize="paper")
        >>> dc, peak, w = d.fault_gains()
        >>> float(dc[0, 1]), float(peak[0, 1]), float(w[0, 1])      # r1 = y2 - G2 u reads the tacho offset 1:1
        (1.0, 1.0, 0.0)
        """
        values = self._values(params)
        Rf = _numeric_Rf(self, values)
        nr, nf = Rf.shape
        dc, peak, wpk = np.zeros((nr, nf)), np.zeros((nr, nf)), np.zeros((nr, nf))
        for i in range(nr):
            for j in range(nf):
                tf = _float_tf(Rf[i, j], self.model.s)
                if tf is None:
                    continue
                b, a = tf
                dc[i, j] = abs(b[-1] / a[-1]) if a[-1] != 0 else math.inf
                peak[i, j], wpk[i, j] = _peak(b, a)
        return dc, peak, wpk

    def fault_gain_lines(self, params: Mapping[str, float] | None = None) -> list[str]:
        """The table of fault gains ``|Rf|`` (DC / peak at rad/s) at the nominal parameters updated by *params*, as
        text lines (empty when a parameter has no value).

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> d = design_structured_residuals(TransferMatrixModel.from_file("models/servo.toml"), normalize="paper")
        >>> print(d.fault_gain_lines()[0])
        fault gains |Rf| (DC / peak at rad/s):
        """
        try:
            dc, peak, wpk = self.fault_gains(params)
        except DesignError:
            return []
        return _gain_table(self.residuals, self.faults, dc, peak, wpk)

    def duplicates(self) -> list[tuple[str, str]]:
        """Pairs of residuals whose filters are proportional (the same residual twice, up to a filter factor).

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
        >>> m = TransferMatrixModel.from_strings([["1/(s+1)"], ["1/(s+2)"], ["1/(s+3)"]])
        >>> d = design_structured_residuals(m, extra_faults={"leak": ["1/(s+1)", "0", "0"]}, poles=-2)
        >>> d.duplicates()                  # blind to the leak, which enters like f_y1: r5 is r1 again
        [('r1', 'r5')]
        """
        out = []
        for i in range(len(self.residuals)):
            a = self.Q_rows[i]
            k = next((n for n, x in enumerate(a) if x), None)
            if k is None:
                continue
            for j in range(i + 1, len(self.residuals)):
                b = self.Q_rows[j]
                c = b[k] / a[k]
                if c and all(y == c * x for x, y in zip(a, b)):
                    out.append((self.residuals[i], self.residuals[j]))
        return out

    def summary_lines(self) -> list[str]:
        """What each residual is blind to and its order, the duplicate residuals, and the fault pairs the
        signature cannot tell apart (when isolability is not strong)."""
        lines = [self.pole_note] if self.pole_note and any(self.orders) else []
        least = self.least_orders or (None,) * len(self.residuals)
        for r, spec, order, lo in zip(self.residuals, self.specs, self.orders, least):
            blind = ", ".join(f for f in self.faults if f in spec.blind) or "no fault"
            extra = "" if lo is None or lo == order else f" (least order {lo})"
            lines.append(f"{r}: blind to {blind}{' and the disturbances' if self.model.nd else ''}; order {order}{extra}")
        if self.scaling is not None:
            units = self.model.units
            read = []
            for r, f in zip(self.residuals, self.scaled_to):
                col = next((c for c in self.fault_columns if c.name == f), None)
                unit = units.get(col.signal, "") if col is not None and col.signal else ""
                read.append(f"{r} in {f}" + (f" [{unit}]" if unit else "") if f else f"{r} unscaled (no steady effect)")
            lines.append("scaled to unit DC gain: " + ", ".join(read))
        for c in self.conditions:
            where = (" -- which holds at the nominal values" if c.at_nominal else
                     " -- possibly inside the declared parameter box" if c.in_box else "")
            lines.append(f"condition: {c.sentence()}{where}")
        dup = self.duplicates()
        if dup:
            lines.append("duplicate residuals: " + ", ".join(f"{a} = {b}" for a, b in dup))
        if self.signature.isolability() != "strong":
            dist = [(a[0], b[0], sum(x != y for x, y in zip(a[1], b[1])))
                    for a, b in combinations(self.signature._columns(), 2)]
            same = [(a, b) for a, b, n in dist if n == 0]
            if same:
                lines.append("indistinguishable: " + ", ".join(f"{a} / {b}" for a, b in same))
            weak = [(a, b) for a, b, n in dist if n == 1]
            if weak:
                lines.append("told apart by one residual only: " + ", ".join(f"{a} / {b}" for a, b in weak))
        return lines


def check_design(design: Any, error: type[Exception] = DesignError) -> ResidualDesign:
    """*design* if it is a :class:`ResidualDesign`, else an *error* naming what was given instead.

    Parameters
    ----------
    design : Any
        What a function that takes a design was given.
    error : type of Exception
        The error class raised (the caller's layer: ``DesignError``, or ``RealizationError`` in ``realize``).

    Returns
    -------
    ResidualDesign

    Examples
    --------
    >>> try:
    ...     check_design("servo.toml")
    ... except DesignError as exc:
    ...     print(exc)
    design must be a ResidualDesign, got str
    """
    if not isinstance(design, ResidualDesign):
        raise error(f"design must be a ResidualDesign, got {type(design).__name__}")
    return design


def design_structured_residuals(
    model: TransferMatrixModel,
    faults: Any = None,
    structure: Any = None,
    normalize: str | None = None,
    poles: Any = None,
    extra_faults: Any = None,
    scaling: Any = "auto",
    progress: bool | None = None,
    residual_names: Sequence[str] | None = None,
) -> ResidualDesign:
    """Design structured residuals ``r = Q [y; u] = W (y - G u)`` exactly.

    Parameters
    ----------
    model : TransferMatrixModel
        The plant model (``y = G u + Gd d``; its outputs, inputs and parameters).
    faults : None, list of names, or mapping name -> column
        Default: a sensor fault on every output (``f_y1`` ...) and an actuator fault
        on every input (``f_u`` ...).  A list selects some of those; a mapping defines the
        faults and **replaces** the defaults (a value may name a default fault: ``{"f_u": "f_u",
        "leak": [...]}``).
    structure : None, "strong", "weak", 0/1 matrix, or list of fault-name sets
        ``None``: one residual per fault, each blind to exactly that fault (paper
        Tables 4/5); where the plant falls into independent parts (outputs that no input, disturbance or process
        fault ties together: a pitch loop beside a drive train), each residual is blind to the faults of the other
        parts as well, so that it reads one part only (``design.blocks``).  ``"strong"`` / ``"weak"``: the smallest
        set of achievable rows with that isolability and least total order (:func:`~fdi_symbolic.structures.choose_structure`).
        A 0/1 matrix (residuals x faults, 1 = must be sensitive,
        0 = must be blind).  A list of sets: faults each residual must be blind to
        (it is made sensitive to every other fault it can see).
    normalize : None or "paper"
        ``None``: each filter row is its primitive polynomial row over a monic
        stable denominator of the same degree, signed so that the first non-zero
        entry has a positive leading coefficient.  ``"paper"``: ``W`` rows are the
        minimal polynomial null vectors divided by the plant denominators of the
        decoupled columns, which reproduces the paper's eqs. 18-23 (stable plants only).
    poles : None, "plant", number, list of numbers, or mapping residual name -> number or list
        Filter poles for ``normalize=None``.  ``None``: all at the plant's slowest stable pole (at the nominal
        values; ``s = -1`` without them), raised where the model asks for a detection time (its ``[design] settle``,
        else its ``[runtime] mask``, seconds ``T``) to ``s = -4.61 / T`` (rounded up to 3 digits), so that the
        filters settle to 1 % (4.6 time constants) within ``T``, but never beyond a tenth of the Nyquist frequency,
        ``0.1 pi / Ts`` at the model's sample time; said in ``design.pole_note``.  Given poles more than 100 times
        below the plant's slowest stable pole or above its fastest give a ``TimeScaleWarning``.  ``"plant"``: the
        plant's own (stable) denominators.  Numbers: those poles, the first ``order`` of them per residual; a single
        pole (a number or a one-element list) is repeated, several must cover each order.  A mapping gives the
        poles of the residuals it names (``{"r1": -2, "r3": [-1, -3]}``), the default rule for the others.  Over chosen poles (not
        ``"plant"``, not ``normalize="paper"``), residual filters that settle to 1 % slower than the model's
        ``[runtime] mask`` (else its ``[design] settle``) give one ``TimeScaleWarning`` naming them.

    extra_faults : mapping name -> column, optional
        Process faults **added** to *faults* (to the defaults when *faults* is None): one call keeps
        every sensor and actuator fault and adds, say, a leak.
    scaling : "auto", None, "dc" or mapping residual -> fault name
        ``"auto"`` (the default, as the CLI's): ``"dc"``, except with ``normalize="paper"`` (the paper's rows, as
        published), where it is ``None``.  ``None`` (or ``"none"``): the rows as normalized.  ``"dc"``: each residual
        is divided by the DC gain of ``Rf`` from the first fault it must see whose DC gain is not zero, so that it
        reads that fault in its own units (a sensor offset of 1 m moves it by 1 m at steady state); the factor is
        exact (a rational function of the parameters), so ``W``, ``Q`` and ``Rf`` stay exact and the signature does
        not change.  A mapping names the fault per residual (``{"r1": "f_y2"}``; the others as for ``"dc"``).
        ``design.scaled_to`` says which fault each residual reads.
    progress : bool or None
        Progress on stderr, one step per residual with the time left (estimated from the residuals done), and a
        one-line estimate from the model's size (:func:`estimate_design_seconds`) before a design that will take
        more than ``ESTIMATE_NOTE_S`` (a minute): ``None`` in a terminal or a notebook, the bar once the design has
        run ``PROGRESS_DELAY_S`` (2 s), nothing in a log or a pipe; ``True`` always and from the start (plain lines
        in a log or a pipe); ``False`` never.
    residual_names : list of str, optional
        Names of the residuals, in order.  Default ``r1 ... rN``, or ``res1 ... resN`` where the model has a signal or
        parameter called like one of those (an output ``r2``).

    Returns
    -------
    ResidualDesign

    Raises
    ------
    DesignError
        Infeasible structures (no residual exists, a required fault cannot be seen, a
        fault no residual sees; with ``structure=None`` a residual that would see no fault, its fault's column
        taking the others' along), unknown fault names, bad or unstable poles; models or structures beyond
        ``MAX_OUTPUTS``, ``MAX_INPUTS``, ``MAX_FAULTS``, ``MAX_RESIDUALS`` (refused before any work).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_strings([["2/(s - 1)"], ["1/(s + 2)"]])
    >>> d = design_structured_residuals(m, poles=[-3])
    >>> d.Q.row(2)                  # scaled (the default): reads f_y1 with unit DC gain
    Matrix([[(3 - 3*s)/(s + 3), (6*s + 12)/(s + 3), 0]])
    >>> design_structured_residuals(m, poles=[-3], scaling=None).Q.row(2)
    Matrix([[(s - 1)/(s + 3), (-2*s - 4)/(s + 3), 0]])
    """
    scaling = _validate_options(model, normalize, poles, scaling, progress)
    fault_list, specs = _residual_specs(model, faults, structure, extra_faults, residual_names)
    blocks = _blocks(model, fault_list)
    plant_wide = {sp_.name: sp_ for sp_ in specs}
    if structure is None and len(blocks) > 1:
        specs = _block_specs(specs, fault_list, blocks)
    pole_choice = _resolve_poles(model, normalize, poles, [sp_.name for sp_ in specs])
    if pole_choice.far:
        warnings.warn(f"filter poles of magnitude {', '.join(f'{g:g}' for g in pole_choice.far)} rad/s are more than "
                      f"100 times away from the plant's stable poles ({float(pole_choice.default.value):g} to "
                      f"{_fastest_pole(model):.3g} rad/s): faults may hide in the filter's time scale", TimeScaleWarning,
                      stacklevel=2)
    P = _problem(model, fault_list)
    rows: list[_Row] = []
    undecided: set[str] = set()
    cache: dict[str, Any] = {}
    # where someone watches (a terminal, a notebook): a bar per residual with the time left once the design has run
    # PROGRESS_DELAY_S, and a one-line estimate first when it will take minutes; in a log only when asked (plain lines)
    if progress is not False:
        seconds, basis = _estimate(model, len(specs), P.G)
        if seconds >= ESTIMATE_NOTE_S:
            _note(f"design: {len(specs)} residuals, estimated about {_duration(seconds)} (from the model's size: "
                  f"{basis})", show=progress)
    for spec in _progress(specs, len(specs), "design", "residual", show=progress, delay=PROGRESS_DELAY_S, every=1):
        try:
            try:
                row, unsure = _design_row(P, spec, pole_choice.for_residual(spec.name), cache)
            except DesignError:
                if spec == plant_wide[spec.name]:
                    raise
                row = None
            if spec != plant_wide[spec.name] and (row is None or not row.sensitive):
                # its part of the plant leaves it nothing to see: the plant-wide residual
                spec = plant_wide[spec.name]
                row, unsure = _design_row(P, spec, pole_choice.for_residual(spec.name), cache)
        except InternalError as exc:
            raise _internal(model, f"residual {spec.name}", exc) from (exc if os.environ.get("FDI_SYMBOLIC_DEBUG") else None)
        rows.append(row)
        undecided |= unsure
    for row in rows if structure is None else ():
        if not row.sensitive:
            _refuse_blind_residual(P, row.spec)
    _warn_rows(P, rows, undecided)
    if pole_choice.mode == "poles":
        _warn_settling(P, rows)
    Rf, Rd = _responses(P, rows, pole_choice.mode)
    scaled_to = _scale_rows(P.alg, rows, Rf, Rd, P.fault_names, scaling) if scaling is not None else [None] * len(rows)
    _prove(P, rows, Rf, Rd)
    conditions = _conditions(P, rows, Rf)
    _warn_conditions(model, conditions)
    design = ResidualDesign(
        model=model, faults=P.fault_names, fault_columns=fault_list, residuals=[r.spec.name for r in rows],
        specs=[r.spec for r in rows], minimal_indices=[tuple(r.basis_degrees) for r in rows],
        orders=[r.order for r in rows], normalize=normalize, poles=poles,
        generator_indices=[tuple(r.generator_degrees) for r in rows], least_orders=[r.realizable for r in rows],
        generator_orders=[r.least for r in rows],
        pole_note=pole_choice.note, scaling=scaling, scaled_to=scaled_to,
        algebra=P.alg, Q_rows=[r.Q for r in rows], Rf_rows=Rf, Rd_rows=Rd, pole_rule=pole_choice.rule,
    )
    design.conditions = tuple(conditions)
    design.blocks = tuple(tuple(model.outputs[i] for i in b) for b in blocks)
    return design


def _internal(model: TransferMatrixModel, step: str, exc: Exception | str) -> InternalError:
    """:meth:`InternalError.at` for *model*."""
    return InternalError.at(model.name, step, exc)


def estimate_design_seconds(model: TransferMatrixModel, residuals: int | None = None) -> tuple[float, str]:
    """A rough estimate of a design's time from the model's size, and what it is based on.

    The time of one residual is modelled as ``(b + c * ny**1.32 * nu**0.92 * d**0.74) * exp(0.12 * p)`` (outputs
    ``ny``, inputs ``nu``, the largest entry degree ``d`` of ``G``, ``p`` symbolic parameters), times the residuals.
    Fitted on this project's 2-core machine to bench/run.py's builders
    (``numeric_model`` 2x1 to 10x5 and 40x1: 10x5 2.0 s, 40x1 11 s; ``symbolic_model``, ``K, T`` per entry, 2x1
    to 6x3: 3x2 0.31 s, 5x2 1.5 s, 6x3 22 s), 2 outputs x 10 inputs (0.43 s) and a 6x3 model with second-order
    entries (1.7 times its first-order twin).  It is meant to tell seconds from minutes from hours (a factor of
    two or three either way on those models), not to time a design; a faster design algorithm needs the constants
    (``design._COST_*``) refitted.

    Parameters
    ----------
    model : TransferMatrixModel
        The plant model.
    residuals : int, optional
        How many residuals are designed (default: one per default fault, ``ny + nu``).

    Returns
    -------
    seconds : float
        The estimated time of the design.
    basis : str
        What the estimate is based on, for the line printed before a long design.

    Raises
    ------
    DesignError
        *model* not a TransferMatrixModel, *residuals* not a positive integer.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> m = TransferMatrixModel.from_strings([["2/(s - 1)"], ["1/(s + 2)"]])
    >>> seconds, basis = estimate_design_seconds(m)
    >>> seconds < 1, basis
    (True, '2 outputs, 1 input, 3 residuals, 0 symbolic parameters, entry degree 1')
    """
    if not isinstance(model, TransferMatrixModel):
        raise DesignError(f"model must be a TransferMatrixModel, got {type(model).__name__}")
    if residuals is not None and (isinstance(residuals, bool) or not isinstance(residuals, int) or residuals < 1):
        raise DesignError(f"residuals must be a positive integer (how many residuals are designed), got {residuals!r}")
    n = model.ny + model.nu if residuals is None else residuals
    alg = RationalAlgebra(model.s, model.parameters)
    return _estimate(model, n, [[alg.to_field(x) for x in model.G.row(i)] for i in range(model.ny)])


def _estimate(model: TransferMatrixModel, n: int, G: list) -> tuple[float, str]:
    """:func:`estimate_design_seconds` for *n* residuals, with *G* already in the exact field (the design's)."""
    ny, nu = model.ny, model.nu
    degree = max((max(m[0] for m in x.denom.monoms()) for row in G for x in row), default=0)
    p = len(model.parameters)
    symbolic = math.exp(min(_COST_PER_PARAMETER * max(p - _COST_FREE_PARAMETERS, 0.0), 300.0))
    per = (_COST_BASE + _COST_SCALE * ny ** _COST_OUTPUTS * nu ** _COST_INPUTS * max(degree, 1) ** _COST_DEGREE) * symbolic
    basis = (f"{ny} output{'s' * (ny != 1)}, {nu} input{'s' * (nu != 1)}, {n} residual{'s' * (n != 1)}, "
             f"{p} symbolic parameter{'s' * (p != 1)}, entry degree {degree}")
    return float(n * per), basis


# ------------------------------------------------------------------------------------------- the design's steps
def _validate_options(model: Any, normalize: Any, poles: Any, scaling: Any, progress: Any) -> Any:
    """Step 1: the model and the options checked; returns *scaling* resolved ("auto", "none" become "dc" or None)."""
    if not isinstance(model, TransferMatrixModel):
        raise DesignError(f"model must be a TransferMatrixModel, got {type(model).__name__}")
    if normalize not in (None, "paper"):
        raise DesignError(f"normalize must be None or 'paper', got {normalize!r}")
    if normalize == "paper" and poles not in (None, "plant"):
        raise DesignError("normalize='paper' uses the plant's own denominators: leave poles=None (or 'plant')")
    if not (scaling is None or (isinstance(scaling, str) and scaling in ("auto", "dc", "none"))
            or isinstance(scaling, Mapping)):
        raise DesignError(f"scaling must be 'auto', None, 'dc' or a mapping residual -> fault name, got {scaling!r}")
    if isinstance(scaling, str) and scaling != "dc":
        scaling = None if scaling == "none" or normalize == "paper" else "dc"
    if progress is not None and not isinstance(progress, bool):
        raise DesignError(f"progress must be True, False or None, got {progress!r}")
    _check_size("outputs", model.ny, MAX_OUTPUTS, "design.MAX_OUTPUTS")
    _check_size("inputs", model.nu, MAX_INPUTS, "design.MAX_INPUTS")
    return scaling


def _residual_specs(model: TransferMatrixModel, faults: Any, structure: Any, extra_faults: Any,
                    residual_names: Any) -> tuple[list[Fault], list[ResidualSpec]]:
    """Step 2: the faults, and one specification (blind set, required faults, name) per residual."""
    fault_list = make_faults(model, faults, extra_faults)
    fault_names = [f.name for f in fault_list]
    _check_size("faults", len(fault_names), MAX_FAULTS, "design.MAX_FAULTS")
    if structure is None:
        _check_size("residuals (one per fault)", len(fault_names), MAX_RESIDUALS, "design.MAX_RESIDUALS")
    if isinstance(structure, str):
        if structure not in ("strong", "weak"):
            raise DesignError(f"structure must be 'strong', 'weak', None, a 0/1 matrix (residuals x faults) or a list "
                              f"of fault-name sets, got {structure!r}")
        structure = choose_structure(model, structure, faults, extra_faults=extra_faults)
    return fault_list, _name_residuals(model, _parse_structure(structure, fault_names), residual_names)


class PoleRule(enum.Enum):
    """Where a design's filter poles come from (``design.pole_rule``).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    >>> m = TransferMatrixModel.from_strings([["2/(s + 4)"], ["1/(s + 2)"]])
    >>> design_structured_residuals(m).pole_rule, design_structured_residuals(m, poles=[-3]).pole_rule
    (<PoleRule.SLOWEST_STABLE: 'slowest stable pole'>, <PoleRule.GIVEN: 'given'>)
    """

    #: ``poles=`` numbers
    GIVEN = "given"
    #: ``poles="plant"``: the plant's own stable denominators
    PLANT = "plant"
    #: ``normalize="paper"``: the plant denominators of the decoupled columns
    PAPER = "paper"
    #: the default: every pole at the plant's slowest stable pole (at the nominal values)
    SLOWEST_STABLE = "slowest stable pole"
    #: the default where the plant has no stable pole, or parameters without nominal values: ``s = -1``
    UNIT = "s = -1"
    #: the default raised so that the filters settle within the model's ``[design] settle`` or ``[runtime] mask``
    DETECTION_TIME = "detection time"
    #: ``poles=`` a mapping: given for the residuals it names, the default rule for the others
    PER_RESIDUAL = "per residual"


@dataclass(frozen=True)
class DefaultPole:
    """The filter pole that follows the plant, ``s = -value``.

    Parameters
    ----------
    value : sympy.Rational
        The pole's magnitude, rad/s.
    follows_plant : bool
        True: the plant's slowest stable pole (exact where rational, else rounded to 3 digits); False: the fallback
        ``s = -1``.
    note : str
        What a design says about it (``design.pole_note``).
    """

    value: sp.Rational
    follows_plant: bool
    note: str


@dataclass(frozen=True)
class PoleResolution:
    """Step 3, the filter poles: how the rows are normalized and where their poles come from.

    Parameters
    ----------
    mode : {"paper", "plant", "poles"}
        The normalization: the paper's, the plant's own denominators, or monic rows over chosen poles.
    rule : PoleRule
        Where the poles come from.
    factors : (list of factors, repeat) or None
        The filter's pole factors (mode "poles"); ``repeat``: a single pole, repeated to each order.
    proxy : (list of factors, repeat)
        The pole factors the combination weights are judged with (the default pole where *factors* is None).
    default : DefaultPole
        The plant's default pole.
    note : str or None
        ``design.pole_note`` (the default rule only).
    far : list of float
        Given pole magnitudes more than 100 times below the plant's slowest stable pole or above its fastest (a
        warning).
    per_residual : mapping residual name -> (list of factors, repeat)
        The pole factors of the residuals ``poles=`` names (a mapping); the others take *factors*.
    """

    mode: str
    rule: PoleRule
    factors: tuple[list[sp.Expr], bool] | None
    proxy: tuple[list[sp.Expr], bool]
    default: DefaultPole
    note: str | None = None
    far: tuple[float, ...] = ()
    per_residual: Mapping[str, tuple[list[sp.Expr], bool]] = field(default_factory=dict)

    def for_residual(self, name: str) -> PoleResolution:
        """The resolution one residual is designed with (its own poles where ``poles=`` names it)."""
        if name not in self.per_residual:
            return self
        own = self.per_residual[name]
        return replace(self, factors=own, proxy=own)


def _resolve_poles(model: TransferMatrixModel, normalize: str | None, poles: Any,
                   residuals: Sequence[str] = ()) -> PoleResolution:
    """Step 3: the filter poles of the design (given, per residual, the plant's, the paper's, or the default that
    follows the plant and the detection time the model asks), with the rule they follow as a flag."""
    s = model.s
    per: dict[str, tuple[list[sp.Expr], bool]] = {}
    if isinstance(poles, Mapping):
        unknown = [k for k in poles if k not in residuals]
        if unknown:
            raise DesignError(f"poles names {unknown}, which are not residuals of this design; its residuals are "
                              f"{list(residuals)}")
        for k, v in poles.items():
            if v is None or isinstance(v, (str, bytes, Mapping)):
                raise DesignError(f"poles[{k!r}] must be a number or a list of numbers (the poles of residual {k}), "
                                  f"got {v!r}")
            per[k] = _pole_factors(v, s)
        factors = None
    else:
        factors = _pole_factors(poles, s) if poles is not None and poles != "plant" else None
    # the paper's normalization reads no default pole (its rows keep the plant's denominators and its weights)
    default = (DefaultPole(sp.Integer(1), False, "") if normalize == "paper" and poles != "plant"
               else _default_pole(model))
    if normalize == "paper" or poles == "plant":
        mode = "paper" if normalize == "paper" else "plant"
        rule = PoleRule.PAPER if mode == "paper" else PoleRule.PLANT
        return PoleResolution(mode, rule, None, ([s + default.value], True), default)
    far: tuple[float, ...] = ()
    if default.follows_plant:
        given = [abs(complex(r)) for fs in ([factors] if factors else []) + list(per.values())
                 for f in fs[0] for r in sp.Poly(f, s).all_roots()]
        fastest = _fastest_pole(model)
        far = tuple(g for g in given if g > 100 * fastest or g < float(default.value) / 100)
    if factors is None:
        chosen, rule = _default_filter_pole(model, default)
        factors = ([s + chosen.value], True)
        everyone = bool(per) and all(r in per for r in residuals)
        note = None if everyone else chosen.note
        if per:
            rule = PoleRule.GIVEN if everyone else PoleRule.PER_RESIDUAL
            note = None if everyone else f"{chosen.note}, except {', '.join(per)} (poles= given)"
        return PoleResolution("poles", rule, factors, factors, default, note=note, far=far, per_residual=per)
    return PoleResolution("poles", PoleRule.GIVEN, factors, factors, default, far=far)


def _detection_time(model: TransferMatrixModel) -> tuple[float, str] | None:
    """The seconds within which the model asks its filters to settle, and where it says so: ``[design] settle``,
    else a non-zero ``[runtime] mask``; None without either."""
    settle = model.options.design.settle
    if settle is not None:
        return float(settle), "[design] settle"
    mask = model.options.runtime.mask
    if mask:
        return float(mask), "[runtime] mask"
    return None


def _default_filter_pole(model: TransferMatrixModel, plant: DefaultPole) -> tuple[DefaultPole, PoleRule]:
    """The default filter pole: the plant's (:func:`_default_pole`), raised where the model asks for a detection
    time ``T`` (:func:`_detection_time`) to ``4.61 / T`` (rounded up to 3 significant digits: 1 % in ``T``), but
    not beyond ``0.1 pi / Ts`` (a tenth of the Nyquist frequency at the model's sample time); the plant's pole
    where it is already as fast (or faster than the sample time allows)."""
    base_rule = PoleRule.SLOWEST_STABLE if plant.follows_plant else PoleRule.UNIT
    asked = _detection_time(model)
    if asked is None:
        return plant, base_rule
    T, where = asked
    need = _SETTLE_TIME_CONSTANTS / T
    Ts = model.sample_time
    cap = _FASTEST_POLE_NYQUIST * math.pi / Ts if Ts else math.inf
    base = float(plant.value)
    if base >= min(need, cap):
        return plant, base_rule
    if need <= cap:
        value = _round_up(need)
        why = (f"so that they settle to 1 % (4.6 time constants) in {_SETTLE_TIME_CONSTANTS / float(value):.3g} s, "
               f"within the {where} of {T:g} s")
    else:
        value = sp.Rational(f"{cap:.3g}")
        value = value if float(value) <= cap else value - sp.Rational(1, 10 ** max(0, 2 - math.floor(math.log10(cap))))
        why = (f"a tenth of the Nyquist frequency at Ts = {Ts:g} s, the fastest this rule takes: they settle to 1 % "
               f"in {_SETTLE_TIME_CONSTANTS / float(value):.3g} s, longer than the {where} of {T:g} s")
    slowest = (f"the plant's slowest stable pole, s = -{base:g}, would take {_SETTLE_TIME_CONSTANTS / base:.3g} s"
               if plant.follows_plant else "the plant has no numeric stable pole to follow")
    return DefaultPole(value, False, f"filter poles at s = -{float(value):g} ({why}; {slowest}; pass poles= or "
                                     "[design] settle to choose)"), PoleRule.DETECTION_TIME


def _round_up(x: float) -> sp.Rational:
    """*x* > 0 rounded up to 3 significant digits, as an exact rational."""
    e = math.floor(math.log10(x)) - 2
    return sp.Rational(math.ceil(round(x / 10.0 ** e, 9)), 1) * sp.Rational(10) ** e


def _blocks(model: TransferMatrixModel, fault_list: Sequence[Fault]) -> list[list[int]]:
    """The plant's independent parts: groups of output indices that no column of ``G``, ``Gd`` or a process fault
    ties to another group (connected components), in the order of their first output; outputs no column reaches
    join the first group."""
    ny = model.ny
    parent = list(range(ny))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i
    cols = [list(model.G.col(j)) for j in range(model.nu)] + [list(model.Gd.col(j)) for j in range(model.nd)]
    cols += [list(f.column) for f in fault_list if f.kind not in ("sensor", "actuator")]
    touched: set[int] = set()
    for col in cols:
        rows = [i for i, x in enumerate(col) if x != 0]
        touched.update(rows)
        for i in rows[1:]:
            parent[root(i)] = root(rows[0])
    groups: dict[int, list[int]] = {}
    for i in range(ny):
        groups.setdefault(root(i), []).append(i)
    out = list(groups.values())
    lone = [g for g in out if not touched & set(g)]
    if lone and len(out) > len(lone):
        out = [g for g in out if touched & set(g)]
        out[0] = sorted(out[0] + [i for g in lone for i in g])
    return out


def _block_specs(specs: list[ResidualSpec], fault_list: Sequence[Fault], blocks: list[list[int]]) -> list[ResidualSpec]:
    """One residual per fault on a plant of independent parts: each blind to the faults of the other parts too,
    where its part has another fault for it to see (else it keeps the plant-wide specification)."""
    part = {f.name: _fault_block(f, blocks) for f in fault_list}
    out = []
    for spec in specs:
        own = list(spec.blind)
        k = part[own[0]] if len(own) == 1 and spec.required is None else None
        if k is None or not any(b == k and n != own[0] for n, b in part.items()):
            out.append(spec)
            continue
        out.append(replace(spec, blind=frozenset(n for n, b in part.items() if b != k) | spec.blind))
    return out


def _fault_block(fault: Fault, blocks: list[list[int]]) -> int | None:
    """The part of the plant (index into *blocks*) a fault acts on; None when its column is zero."""
    rows = {i for i, x in enumerate(fault.column) if x != 0}
    for k, b in enumerate(blocks):
        if rows & set(b):
            return k
    return None


@dataclass(frozen=True)
class _Problem:
    """Step 4's input: the plant and the fault columns in the exact algebra."""

    model: TransferMatrixModel
    alg: RationalAlgebra
    fault_list: list[Fault]
    fault_names: list[str]
    G: list
    Gd_cols: list
    gcols: dict
    poly_gd: list
    poly_g: dict
    col_dens: dict
    gd_dens: list

    @functools.cached_property
    def constraining(self) -> list:
        """The process faults that constrain a realizable row (:func:`_constraining_faults`)."""
        return _constraining_faults(self)


def _problem(model: TransferMatrixModel, fault_list: list[Fault]) -> _Problem:
    s, ny, nd = model.s, model.ny, model.nd
    alg = RationalAlgebra(s, model.parameters)
    G = [[alg.to_field(x) for x in model.G.row(i)] for i in range(ny)]
    Gd_cols = [[alg.to_field(model.Gd[i, j]) for i in range(ny)] for j in range(nd)]
    gcols = {f.name: [alg.to_field(f.column[i]) for i in range(ny)] for f in fault_list}
    poly_gd = [alg.clear_column(c) for c in Gd_cols if any(c)]
    poly_g = {k: alg.clear_column(c) for k, c in gcols.items()}
    col_dens = {k: alg.lcm_all(e.denom for e in c) for k, c in gcols.items()}
    gd_dens = [alg.lcm_all(e.denom for e in c) for c in Gd_cols]
    return _Problem(model, alg, fault_list, [f.name for f in fault_list], G, Gd_cols, gcols, poly_gd, poly_g,
                    col_dens, gd_dens)


@dataclass(frozen=True)
class _Primary:
    """A residual's primary basis: the minimal basis of the rows blind to its faults (and the disturbances), the
    faults it must see, and the primary residual row ``w`` that sees them."""

    blind: list[str]
    others: list[str]
    basis: list
    blind_cols: list
    sens: dict
    target: list[str]
    alpha: list[int]
    w: list


def _primary_residual(P: _Problem, spec: ResidualSpec) -> _Primary:
    """Step 4: the minimal basis of the rows blind to *spec*'s faults and the disturbances, and the primary row."""
    alg, fault_names, ny, nd = P.alg, P.fault_names, P.model.ny, P.model.nd
    blind_sorted = [f for f in fault_names if f in spec.blind]
    cols = P.poly_gd + [P.poly_g[f] for f in blind_sorted]
    basis = alg.left_minimal_basis(cols, ny)
    if not basis:
        what = ", ".join(blind_sorted) or "nothing"
        extra = f" and the {nd} disturbance(s)" if nd else ""
        raise DesignError(
            f"residual {spec.name} cannot be blind to {what}{extra}: those columns have rank "
            f"{alg.rank(cols)} = number of outputs {ny}, so no residual exists (it needs rank < {ny})")
    bF = [[alg.poly(x) if x else alg.zero for x in vec] for _, vec in basis]
    others = [f for f in fault_names if f not in spec.blind]
    kinds = {f.name: f for f in P.fault_list}

    def response(b: list, f: str):        # a sensor fault's column is a unit vector: no product needed
        fault = kinds[f]
        if fault.kind == "sensor":
            return b[P.model.outputs.index(fault.signal)]
        return alg.dot(b, P.gcols[f])
    sens = {f: [response(b, f) for b in bF] for f in others}
    seeable = {f for f in others if any(sens[f])}
    if spec.required is not None:
        missing = sorted(spec.required - seeable, key=fault_names.index)
        if missing:
            raise DesignError(
                f"residual {spec.name} cannot see {', '.join(missing)} while blind to "
                f"{', '.join(blind_sorted) or 'nothing'}{' and the disturbances' if nd else ''}: "
                "every residual blind to those is blind to these as well")
        target = [f for f in fault_names if f in spec.required]
    else:
        target = [f for f in fault_names if f in seeable]
    # the residual-generator space: its minimal basis, and the least order this specification admits
    alpha = _combine(sens, target, len(bF), spec.name, alg)
    w = _combination(alg, alpha, [vec for _, vec in basis], ny)
    return _Primary(blind_sorted, others, basis, cols, sens, target, alpha, alg.primitive(w))


def _combination(alg: RationalAlgebra, weights: Sequence, rows: Sequence[Sequence], n: int) -> list:
    """``sum_k weights[k] * rows[k]`` (ring rows of length *n*), over the non-zero products only."""
    out = [alg.ring.zero] * n
    for a, vec in zip(weights, rows):
        if a:
            for i, x in enumerate(vec):
                if x:
                    out[i] = out[i] + a * x
    return out


def _generator_basis(P: _Problem, prim: _Primary) -> tuple[list, dict, int, list[int]]:
    """Step 5: the minimal basis of the residual generators on ``[y; u]`` blind to the residual's faults (from the
    primary basis: :meth:`~fdi_symbolic.polyalg.RationalAlgebra.generator_minimal_basis`), the fault responses of
    its rows and the least order that sees the targets."""
    alg, model = P.alg, P.model
    faults = {f.name: f for f in P.fault_list}
    seen: set[str] = set()

    def enough(rows: list) -> bool:         # every target seen by a row found: the least order is reached
        for _, vec in rows[len(enough.done):]:
            seen.update(f for f in prim.target if f not in seen
                        and _row_response(alg, model, vec, faults[f], P.gcols[f]))
        enough.done = list(rows)
        return seen >= set(prim.target)
    enough.done = []
    # a process fault with unstable poles or an improper column may need rows above the least order (see
    # _realizable_row): then the whole basis
    gen, indices = alg.generator_basis_and_indices(prim.basis, P.G, None if P.constraining else enough,
                                                   prim.blind_cols)
    gsens = {f.name: [_row_response(alg, model, vec, f, P.gcols[f.name]) for _, vec in gen]
             for f in P.fault_list if f.name in prim.others}
    return gen, gsens, _least_order(gen, gsens, prim.target), indices


def _design_row(P: _Problem, spec: ResidualSpec, poles: PoleResolution, cache: dict) -> tuple[_Row, set[str]]:
    """Steps 4-6 for one residual: the primary basis, the generator basis, and the row normalized over its poles;
    with the plant denominators whose stability could not be decided."""
    alg, model, ny, nu = P.alg, P.model, P.model.ny, P.model.nu
    prim = _primary_residual(P, spec)
    gen, gsens, least, indices = _generator_basis(P, prim)
    wF = [alg.poly(x) for x in prim.w]
    # w G (the primary row's input part): only the paper's normalization and the plant's poles read it
    wG = ([alg.dot(wF, [P.G[i][j] for i in range(ny)]) for j in range(nu)] if poles.mode in ("paper", "plant")
          else None)
    if poles.mode == "paper":
        w = prim.w
        den = reduce(lambda a, b: a * b, [P.col_dens[f] for f in prim.blind] + P.gd_dens, alg.ring.one)
        denF = alg.poly(den)
        Qrow = [x / denF for x in wF] + [-(x / denF) for x in wG]
        order = alg.s_degree(alg.lcm_all(q.denom for q in Qrow))
        weights, responses = prim.alpha, prim.sens
    else:
        # least order: combine the generator basis rows of lowest degree that see every target fault
        weights = _weighted_combine(alg, model, gen, gsens, prim.target, spec.name, poles.proxy)
        v = _combination(alg, weights, [vec for _, vec in gen], ny + nu)
        cols = [(f, P.gcols[f.name]) for f in P.fault_list]
        q, order = _stable_internal_form(alg, model, alg.primitive(v), cols)
        constraining = P.constraining if order > least else []
        better = _realizable_row(P, gen, prim.target, least, order, constraining, spec.name) if constraining else None
        if better is not None:      # a row of higher degree that cancels the unstable fault poles itself
            q, order = _stable_internal_form(alg, model, better[1], cols)
            weights = None
        w = q[:ny]
        mden = _row_denominator(P, poles, wG, order, spec.name, cache)
        Qrow = [alg.poly(x) / mden if x else alg.zero for x in q]
        responses = gsens
    undecided = _check_stable(alg, [x.denom for x in Qrow], spec.name) if poles.mode in ("paper", "plant") else set()
    if weights is None:
        sensitive = frozenset(f.name for f in P.fault_list if f.name in prim.others
                              and _row_response(alg, model, q, f, P.gcols[f.name]))
    else:
        sensitive = frozenset(f for f in prim.others
                              if sum((a * v for a, v in zip(weights, responses[f]) if a and v), alg.zero))
    if poles.mode == "paper":
        realizable = _paper_least(P, gen, gsens, prim, least, spec.name)
    else:                           # the row built is of least order unless chosen weights raised it
        realizable = order if order > least and constraining else least
    row = _Row(spec, [d for d, _ in prim.basis], w, Qrow, order, sensitive, indices, least, realizable)
    return row, undecided


def _paper_least(P: _Problem, gen: list, gsens: dict, prim: _Primary, least: int, rname: str) -> int:
    """With ``normalize="paper"``: the least order of a realizable residual (what ``normalize=None`` would build)."""
    alg, model = P.alg, P.model
    constraining = P.constraining
    if not constraining:
        return least
    alpha = _combine(gsens, prim.target, len(gen), rname, alg)
    v = [sum((a * vec[i] for a, (_, vec) in zip(alpha, gen) if a), alg.ring.zero) for i in range(model.ny + model.nu)]
    _, order = _stable_internal_form(alg, model, alg.primitive(v), [(f, P.gcols[f.name]) for f in P.fault_list])
    better = _realizable_row(P, gen, prim.target, least, order, constraining, rname) if order > least else None
    return order if better is None else better[0]


def _row_denominator(P: _Problem, poles: PoleResolution, wG: list, order: int, rname: str, cache: dict):
    """Step 6: the monic stable denominator of a row of *order*: from the plant's factors (the poles this residual
    decouples first, topped up at the plant's slowest stable pole) or from the chosen poles."""
    alg = P.alg
    if poles.mode != "plant":
        return _poles_denominator(alg, poles.factors, order, rname)
    if "plant_factors" not in cache:
        cache["plant_factors"] = _plant_factors(alg, P.model)
    # the plant poles this residual decouples (from the primary-residual row w) come first
    rowden = alg.lcm_all(x.denom for x in wG)
    fill = poles.default.value if poles.default.follows_plant else None
    return _choose_plant_factors(alg, rowden, cache["plant_factors"], order, rname, fill)


def _refuse_blind_residual(P: _Problem, spec: ResidualSpec) -> None:
    """``structure=None``: a residual blind to its fault that sees no other fault either is refused (it would detect
    nothing); the error names it and the faults whose columns its blindness takes along.  Where those are
    undetectable altogether, :func:`_warn_rows` says so instead."""
    alg = P.alg
    gd_rank = alg.rank(P.poly_gd)
    blind = [f for f in P.fault_names if f in spec.blind]
    others = [f for f in P.fault_names if f not in spec.blind]
    if others and all(alg.rank(P.poly_gd + [P.poly_g[f]]) == gd_rank for f in others):
        return
    dist = " and the disturbances" if P.model.nd else ""
    why = (f"every residual blind to {', '.join(blind)}{dist} is blind to {', '.join(others)} as well"
           if others else f"{', '.join(blind)} is the only fault")
    raise DesignError(f"residual {spec.name} (one per fault, blind to {', '.join(blind)}) would see no fault: {why}; "
                      "remove the faults that enter alike, or give a structure")


def _warn_settling(P: _Problem, rows: list[_Row]) -> None:
    """One ``TimeScaleWarning`` naming the residuals whose filters settle to 1 % (4.6 time constants of the
    slowest pole, at the nominal values) slower than the model's ``[runtime] mask`` (else its ``[design] settle``)."""
    model, alg = P.model, P.alg
    mask = model.options.runtime.mask
    T, where = ((float(mask), "[runtime] mask") if mask else
                (float(model.options.design.settle), "[design] settle") if model.options.design.settle else (None, ""))
    values, missing = model.parameter_values(None)
    if T is None or missing:
        return
    vals = [float(values[p.name]) for p in alg.params]
    slow = []
    for r in rows:
        if not r.order:
            continue
        den = alg.lcm_all(x.denom for x in r.Q if x)
        try:
            with np.errstate(all="ignore"):
                roots = np.roots(_numeric_poly(alg, den, vals)[::-1])
        except (OverflowError, ZeroDivisionError, ValueError, FloatingPointError, np.linalg.LinAlgError):
            continue
        decay = [-z.real for z in roots if z.real < 0]
        if decay and _SETTLE_TIME_CONSTANTS / min(decay) > T * (1 + 1e-9):
            slow.append((r.spec.name, _SETTLE_TIME_CONSTANTS / min(decay), min(decay)))
    if slow:
        worst = max(slow, key=lambda x: x[1])
        warnings.warn(f"residual{'s' * (len(slow) > 1)} {', '.join(n for n, _, _ in slow)} settle{'s' * (len(slow) == 1)} "
                      f"to 1 % slower than the {where} of {T:g} s (up to {worst[1]:.3g} s, {worst[0]}: its slowest "
                      f"filter pole is s = -{worst[2]:.3g}): a fault within the first {worst[1]:.3g} s may be taken "
                      "for the start-up transient, or the transient for a fault; give faster poles= or a longer mask",
                      TimeScaleWarning, stacklevel=3)


def _warn_rows(P: _Problem, rows: list[_Row], undecided: set[str]) -> None:
    """Step 7: warn about the rows (order above the plant's, undecided stability, faults no residual sees), at the
    caller of design_structured_residuals; a fault no residual can see at all is refused."""
    order_bound = P.model.options.mcmillan_degree
    high = [f"{r.spec.name} ({r.order})" for r in rows if order_bound is not None and r.order > order_bound]
    if high and all(f.kind != "process" for f in P.fault_list):
        warnings.warn(f"residual order above the plant's McMillan degree {order_bound}: {', '.join(high)}; round-off "
                      "in the model's coefficients may have become structure (convert a state space exactly with "
                      "from_statespace, or clean a transfer function with from_control(..., tol=...))",
                      StructureWarning, stacklevel=3)
    if undecided:
        warnings.warn(f"cannot prove the plant denominators {', '.join(sorted(undecided))} stable for all parameter "
                      "values (declare the parameters positive); assuming they are", StabilityWarning, stacklevel=3)
    seen = set().union(*(r.sensitive for r in rows))
    unseen = [f for f in P.fault_names if f not in seen]
    if unseen:
        alg = P.alg
        gd_rank = alg.rank(P.poly_gd)
        truly = [f for f in unseen if alg.rank(P.poly_gd + [P.poly_g[f]]) == gd_rank]
        if truly:
            raise DesignError(
                f"fault(s) {', '.join(truly)} undetectable: no residual can see them "
                "(they act like a decoupled disturbance or input); remove them or change the structure")
        warnings.warn(f"fault(s) {', '.join(unseen)} are seen by no residual of this structure, although they are "
                      "detectable (a residual blind only to the disturbances sees them): the signature cannot "
                      "detect them", StructureWarning, stacklevel=3)


def _responses(P: _Problem, rows: list[_Row], mode: str) -> tuple[list, list]:
    """Step 8: each row's responses to the faults (Rf) and the disturbances (Rd); with the paper's normalization a
    fault response that is unstable or improper is refused."""
    alg, model, ny = P.alg, P.model, P.model.ny
    Rf, Rd = [], []
    for r in rows:
        qy = r.Q[:ny]
        Rf.append([_fault_response(alg, model, r.Q, f, P.gcols[f.name]) for f in P.fault_list])
        Rd.append([alg.dot(qy, c) for c in P.Gd_cols])
        if mode == "paper":
            for f, rf in zip(P.fault_names, Rf[-1]):
                if rf and alg.is_hurwitz(rf.denom) is False:
                    raise DesignError(f"residual {r.spec.name}: its response to {f} is unstable with the paper's "
                                      "normalization (the fault column has poles the row does not cancel); use "
                                      "normalize=None (--normalize none), which stabilises [Q, Rf] jointly")
                if rf and alg.s_degree(rf.numer) > alg.s_degree(rf.denom):
                    raise DesignError(f"residual {r.spec.name}: its response to {f} is improper with the paper's "
                                      "normalization (the fault enters through s); use normalize=None (--normalize none), which "
                                      "raises the filter's order until it is proper")
    return Rf, Rd


#: the seeds of the random points at which every design is checked (:func:`_prove`)
PROOF_SEEDS = (20261223, 977)


def _prove(P: _Problem, rows: list[_Row], Rf: list, Rd: list) -> None:
    """The design's own check of its rows (:func:`_prove_rows`), run on every design whatever the interpreter's
    flags."""
    _prove_rows(P.model, P.alg, P.G, [r.spec for r in rows], P.fault_names, P.gcols, [r.Q for r in rows], Rf, Rd)


def _prove_rows(model: TransferMatrixModel, alg: RationalAlgebra, G: list, specs: Sequence[ResidualSpec],
                fault_names: Sequence[str], gcols: Mapping[str, list], Q: list, Rf: list, Rd: list) -> None:
    """Each row is blind to the disturbances and to the faults its specification names (exactly: ``Rd`` and those
    ``Rf`` entries are the exact products), sees the faults it must, and ``Q_y G + Q_u`` and ``Rf - Q_y g`` vanish at
    random integer points of s and the parameters (a non-zero value there proves a wrong row; a wrong row that
    vanishes at both points lies on a set of measure zero).  Raises :class:`InternalError`."""
    ny, nu = model.ny, model.nu
    for spec, rf, rd in zip(specs, Rf, Rd):
        name = spec.name
        if any(rd):
            raise _internal(model, f"check of residual {name}", "it is not blind to the disturbances")
        for f, x in zip(fault_names, rf):
            if f in spec.blind and x:
                raise _internal(model, f"check of residual {name}", f"it must be blind to {f} but is not")
            if spec.required is not None and f in spec.required and not x:
                raise _internal(model, f"check of residual {name}", f"it must see {f} but does not")
    for seed in PROOF_SEEDS:
        value = alg.value_at(seed)
        Gv = [[value(x) for x in row] for row in G]
        cols = {f: [value(x) for x in c] for f, c in gcols.items()}
        for spec, q_row, rf in zip(specs, Q, Rf):
            q = [value(x) for x in q_row]
            if any(v is None for v in q) or any(v is None for row in Gv for v in row):
                break                                # a pole at this point: the next seed
            for j in range(nu):
                if sum(q[i] * Gv[i][j] for i in range(ny)) + q[ny + j] != 0:
                    raise _internal(model, f"check of residual {spec.name}",
                                    f"Q_y G + Q_u is not zero for input {model.inputs[j]}")
            for f, x in zip(fault_names, rf):
                if any(v is None for v in cols[f]):
                    continue
                v = value(x)
                if v is not None and v != sum(q[i] * cols[f][i] for i in range(ny)):
                    raise _internal(model, f"check of residual {spec.name}", f"its response to {f} differs from W g")


@dataclass(frozen=True)
class Condition:
    """Where a symbolic design does not hold as its signature says: residual *residual* loses *fault* (or, with
    *fault* None, is undefined: a denominator of its filter vanishes) wherever the polynomial *factor* of the
    parameters is 0.  :attr:`ResidualDesign.conditions` lists them; ``at_nominal`` is True where the model's nominal
    values make *factor* 0.

    Parameters
    ----------
    residual : str
        The residual's name.
    fault : str or None
        The fault it loses where *factor* vanishes; None: its filter is undefined there.
    factor : sympy.Expr
        A polynomial of the parameters.
    at_nominal : bool
        Whether *factor* is 0 at the model's nominal values.
    in_box : bool or None
        Whether *factor* may vanish in the declared parameter box (None: no box for its parameters).

    Examples
    --------
    >>> import sympy as sp
    >>> T1, T2 = sp.symbols("T1 T2")
    >>> Condition("r4", "f_y3", T1 - T2, False).sentence()
    'r4 loses f_y3 where T1 - T2 = 0'
    """

    residual: str
    fault: str | None
    factor: sp.Expr
    at_nominal: bool
    #: whether *factor* may vanish in the model's declared parameter box (an interval enclosure holds 0; False:
    #: proven not to; None: no box declared for its parameters)
    in_box: bool | None = None

    def sentence(self) -> str:
        what = f"loses {self.fault}" if self.fault else "is undefined (a denominator of its filter vanishes)"
        return f"{self.residual} {what} where {_bounded_digits(self.factor)} = 0"

    def holds_at(self, values: Mapping[str, float]) -> bool:
        """Whether *factor* is 0 at *values* (name -> value; exactly for rational values, else to 1e-12 relative)."""
        syms = {x: values[str(x)] for x in self.factor.free_symbols if str(x) in values}
        if len(syms) < len(self.factor.free_symbols):
            return False
        v = self.factor.xreplace({x: sp.nsimplify(val, rational=True) for x, val in syms.items()})
        return bool(v == 0)


def _content_factors(alg: RationalAlgebra, p, memo: dict | None = None) -> list:
    """The irreducible factors, of positive degree in the parameters, of the content of *p* in s (the gcd of its
    coefficients of each power of s): where one of them is 0, *p* is 0 for every s.  *memo* (a dict) keeps the
    answers of one design (its filters share denominators)."""
    if not alg.params or not p:
        return []
    key = frozenset(p.terms())
    if memo is not None and key in memo:
        return memo[key]
    out = _content_factors_of(alg, p)
    if memo is not None:
        memo[key] = out
    return out


def _content_factors_of(alg: RationalAlgebra, p) -> list:
    coeffs = sorted((c for c in alg.s_coeffs(p).values() if c), key=len)      # over ZZ[params]
    lift = lambda c: alg.from_s_coeffs({0: c})                                   # noqa: E731 (into ZZ[s, params])
    if any(len(c) == 1 for c in coeffs):
        # a coefficient that is one term: the content divides it, so it is the monomial of the smallest exponent of
        # each parameter over every term (no polynomial gcd needed)
        monom = tuple(min(e) for e in zip(*(m for c in coeffs for m in c.monoms())))
        return [lift(x) for x, e in zip(alg.pring.gens, monom) if e]
    g = coeffs[0]
    if len(coeffs) > 1:
        # the gcd of the first coefficient and a combination of the others is a multiple of the content; where it
        # divides every coefficient it is the content (one gcd, not one per power of s), else the gcds one by one
        mix = sum((c * (k + 2) for k, c in enumerate(coeffs[2:])), coeffs[1])
        g = g.gcd(mix).primitive()[1]
        try:
            for c in coeffs[1:]:
                c.exquo(g)
        except ExactQuotientFailed:
            g = coeffs[0]
            for c in coeffs[1:]:
                g = g.gcd(c)
                if g.is_ground:
                    break
    if g.is_ground:
        return []
    # a product of parameters: its factors without a dense factorization (slow with tens of parameters)
    monom = tuple(min(e) for e in zip(*g.monoms()))
    h = g.ring.from_dict({tuple(a - b for a, b in zip(m, monom)): c for m, c in g.terms()})
    out = [lift(x) for x, e in zip(alg.pring.gens, monom) if e]
    if h.is_ground:
        return out
    if len(h) > _MAX_CONTENT_TERMS:          # sympy's dense factorization takes seconds there: the product as one
        return out + [lift(h)]
    return out + [lift(f) for f, _ in h.factor_list()[1] if not f.is_ground]


#: a content of more terms is reported as one condition, not factored
_MAX_CONTENT_TERMS = 12


def _conditions(P: _Problem, rows: list[_Row], Rf: list) -> list[Condition]:
    """The conditions of a symbolic design (:class:`Condition`): the content factors of each non-zero ``Rf`` entry's
    numerator (the residual loses that fault where one vanishes) and of each filter denominator (undefined there),
    each checked at the model's nominal values."""
    alg, model = P.alg, P.model
    if not model.parameters:
        return []
    nominal = {k: v for k, v in model.nominal.items()}
    out: list[Condition] = []
    seen: set = set()
    memo: dict = {}

    bounds = dict(model.parameter_bounds)

    def add(r: str, f: str | None, fac) -> None:
        e = alg.to_sympy(fac)                # an irreducible factor already (or a large content, kept whole)
        if (r, f, e) in seen or e.is_positive or e.is_negative:    # a positive parameter (or sum) never vanishes
            return
        seen.add((r, f, e))
        in_box = None
        if all(str(x) in bounds for x in e.free_symbols):
            lo, hi = interval_range(e, {x: bounds[str(x)] for x in e.free_symbols})
            in_box = bool(lo <= 0.0 <= hi)
        out.append(Condition(r, f, e, Condition(r, f, e, False).holds_at(nominal), in_box))
    for r, rf in zip(rows, Rf):
        for f, x in zip(P.fault_names, rf):
            if x:
                for fac in _content_factors(alg, x.numer, memo):
                    add(r.spec.name, f, fac)
        for q in r.Q:
            if q:
                for fac in _content_factors(alg, q.denom, memo):
                    add(r.spec.name, None, fac)
    return out


def _warn_conditions(model: TransferMatrixModel, conditions: list[Condition]) -> None:
    at = [c for c in conditions if c.at_nominal]
    if at:
        values = ", ".join(f"{k} = {v:g}" for k, v in sorted(model.nominal.items())
                           if any(str(x) == k for c in at for x in c.factor.free_symbols))
        warnings.warn("the symbolic design does not hold at the model's nominal values (" + values + "): "
                      + "; ".join(c.sentence() for c in at) + ". Realizing or generating code there is refused; "
                      "design the model with those values substituted (model.substitute) for residuals that hold there",
                      StructureWarning, stacklevel=3)


def _dc_value(alg: RationalAlgebra, x):
    """``x(0)`` of a field element as a field element, or None when it is 0 or infinite (a pole at s = 0)."""
    if not x:
        return None
    n0 = alg.s_coeffs(x.numer).get(0)
    d0 = alg.s_coeffs(x.denom).get(0)
    if not n0 or not d0:
        return None
    return alg.frac(alg.from_s_coeffs({0: n0}), alg.from_s_coeffs({0: d0}))


def _scale_rows(alg: RationalAlgebra, rows: list, Rf: list, Rd: list, fault_names: list, scaling: Any) -> list:
    """Divide each residual (in place) by the DC gain of ``Rf`` from the fault it is to read; return those faults."""
    names = [r.spec.name for r in rows]
    chosen = dict(scaling) if isinstance(scaling, Mapping) else {}
    unknown = [k for k in chosen if k not in names]
    if unknown:
        raise DesignError(f"scaling names unknown residuals {unknown}; the residuals are {names}")
    out = []
    for i, r in enumerate(rows):
        if r.spec.name in chosen:
            f = chosen[r.spec.name]
            if f not in fault_names:
                raise DesignError(f"scaling: {r.spec.name} is to read {f!r}, which is not a fault; the faults are "
                                  f"{fault_names}")
            gain = _dc_value(alg, Rf[i][fault_names.index(f)])
            if gain is None:
                raise DesignError(f"scaling: {r.spec.name} cannot read {f} in its units: the DC gain of Rf from it "
                                  "is zero (the residual is blind to it, or sees only its changes)")
            order = [f]
        else:
            must = r.spec.required if r.spec.required is not None else r.sensitive
            order = [f for f in fault_names if f in must] + [f for f in fault_names if f in r.sensitive]
            gain = None
        for f in order:
            gain = _dc_value(alg, Rf[i][fault_names.index(f)])
            if gain is not None:
                break
        if gain is None:                 # no fault with a steady effect: left as normalized
            out.append(None)
            continue
        c = alg.one / gain
        r.Q = [_times(c, x) for x in r.Q]
        Rf[i] = [_times(c, x) for x in Rf[i]]
        Rd[i] = [_times(c, x) for x in Rd[i]]
        out.append(f)
    return out


def _times(c, x):
    """``c * x`` for field elements; an integer ratio *c* (a numeric plant's DC gain) without the polynomial gcd of
    the general product: numerator and denominator of *x* are coprime, so only integer contents can cancel (the
    same canonical result, the design of 40 outputs a third faster)."""
    if not x or not (c.numer.is_ground and c.denom.is_ground):
        return c * x
    num, den = x.numer * c.numer.LC, x.denom * c.denom.LC
    g = math.gcd(int(num.content()), int(den.content()))
    if g != 1:
        num, den = num.quo_ground(g), den.quo_ground(g)
    if den.LC < 0:
        num, den = -num, -den
    return x.raw_new(num, den)


def _float_tf(e: sp.Expr, s: sp.Symbol) -> tuple[np.ndarray, np.ndarray] | None:
    """A numeric rational entry as float (numerator, denominator) coefficients, highest power first; None for 0."""
    e = sp.cancel(e)
    if e == 0:
        return None
    num, den = sp.fraction(e)
    return (np.array([float(c) for c in sp.Poly(num, s).all_coeffs()]),
            np.array([float(c) for c in sp.Poly(den, s).all_coeffs()]))


def _numeric_Rf(design: ResidualDesign, params: Mapping[str, float] | None) -> sp.Matrix:
    """Rf at the nominal parameter values (updated by *params*)."""
    model = design.model
    values = dict(model.nominal)
    if params:
        values.update(model.validate_params(params))
    return sp.Matrix(design.Rf).subs({model.parameter(k): v for k, v in values.items()})


def _peak(num: np.ndarray, den: np.ndarray) -> tuple[float, float]:
    """``max_w |num/den (jw)|`` and its frequency (``inf`` for the gain at infinity, 0 for DC) over a log grid
    three decades beyond the poles and zeros."""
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


def _gain_table(residuals: Sequence[str], faults: Sequence[str], dc: np.ndarray, peak: np.ndarray,
                wpk: np.ndarray) -> list[str]:
    """Text lines of the fault-gain table (DC / peak at rad/s per residual and fault)."""
    cells = [[(f"{dc[i, j]:.4g} / {peak[i, j]:.4g} @ {wpk[i, j]:.3g}" if peak[i, j] else "-")
              for j in range(len(faults))] for i in range(len(residuals))]
    cw = max(10, *(len(f) + 2 for f in faults), *(len(c) + 2 for row in cells for c in row))
    lines = ["fault gains |Rf| (DC / peak at rad/s):", f"{'':<10}" + "".join(f"{f:>{cw}}" for f in faults)]
    for r, row in zip(residuals, cells):
        lines.append(f"{r:<10}" + "".join(c.rjust(cw) for c in row))
    return lines


def _fault_response(alg: RationalAlgebra, model: TransferMatrixModel, Qrow: list, fault: Fault, col: list):
    """``W g`` for one fault: a sensor fault reads ``Q_y[i]``, an actuator fault ``-Q_u[j]`` (as ``Q_u = -W G``)."""
    if fault.kind == "sensor":
        return Qrow[model.outputs.index(fault.signal)]
    if fault.kind == "actuator":
        return -Qrow[model.ny + model.inputs.index(fault.signal)]
    return alg.dot(Qrow[: model.ny], col)


def _stable_internal_form(alg: RationalAlgebra, model: TransferMatrixModel, q: list,
                          faults: list) -> tuple[list, int]:
    """The polynomial generator row *q* and the order of its filter, so that ``[Q, Rf] = [q, q_y g_f] / e`` is
    proper and stable for a stable ``e`` of that order.

    ``q`` is polynomial, so ``Q = q / e`` is stable for any stable ``e``; the fault responses ``q_y g_f / e``
    keep the poles of ``g_f`` that ``q_y`` does not cancel.  Their unstable factors multiply ``q`` (the
    internal form ``[Q, Rf]`` is then stabilised jointly), and the order is raised to the largest excess
    of numerator over denominator degree of the fault responses (an improper fault column, a fault entering
    through ``s``, is then seen through a proper filter).
    """
    unstable = alg.ring.one
    process = [(f, col) for f, col in faults if f.kind not in ("sensor", "actuator")]   # the others read q itself
    for f, col in process:
        rf = _row_response(alg, model, q, f, col)
        if not rf or alg.s_degree(rf.denom) <= 0:
            continue
        for fac, mult in rf.denom.factor_list()[1]:
            if alg.s_degree(fac) >= 1 and alg.is_hurwitz(fac) is False:
                unstable = unstable * fac ** mult
    if unstable != alg.ring.one:
        q = [x * unstable for x in q]       # a common factor on purpose: its zeros cancel the poles of Rf
    order = max(alg.s_degree(x) for x in q)
    for f, col in process:
        rf = _row_response(alg, model, q, f, col)
        if rf:
            order = max(order, alg.s_degree(rf.numer) - alg.s_degree(rf.denom))
    return q, order


def _constraining_faults(P: _Problem) -> list[tuple[Fault, sp.Poly, list, sp.Poly]]:
    """The process faults whose columns constrain a realizable filter beyond the generator row's degree: those with
    unstable poles (the row must cancel them) or improper entries; per fault ``(fault, d, n, u)`` with ``g = n / d``
    over ``K[s]`` (``K`` the parameters' rational field) and ``u`` the unstable factor of ``d``."""
    alg, s = P.alg, P.alg.s
    K = sp.QQ.frac_field(*alg.params) if alg.params else sp.QQ
    out = []
    for f in P.fault_list:
        col = P.gcols[f.name]
        if f.kind in ("sensor", "actuator") or not any(col):
            continue
        den = P.col_dens[f.name]
        unstable = alg.ring.one
        for fac, mult in den.factor_list()[1]:
            if alg.s_degree(fac) >= 1 and alg.is_hurwitz(fac) is False:
                unstable = unstable * fac ** mult
        D = sp.Poly(alg.to_sympy(den), s, domain=K)
        n = [sp.Poly(sp.cancel(alg.to_sympy(x) * D.as_expr()), s, domain=K) for x in col]
        if unstable != alg.ring.one or max(x.degree() for x in n) > D.degree():
            out.append((f, D, n, sp.Poly(alg.to_sympy(unstable), s, domain=K)))
    return out


def _realizable_row(P: _Problem, gen: list, target: list[str], start: int, stop: int, constraining: list,
                    rname: str):
    """The least order ``k`` in ``start ... stop - 1`` of a residual ``q / e`` (``e`` stable of degree ``k``) with a
    stable, proper ``Rf`` that sees every *target* fault, and its polynomial row ``q``; None when there is none
    below *stop*.

    Every generator row of degree at most ``k`` is ``q = sum a_i v_i`` over the minimal basis rows ``v_i`` with
    ``deg a_i <= k - deg v_i`` (predictable degree), so the rows of degree ``k`` whose fault responses
    ``q_y n_f / d_f`` keep no unstable pole (``u_f`` divides ``q_y n_f``) and are proper over ``e``
    (``deg q_y n_f <= k + deg d_f``) are the null space of one exact linear system in the coefficients of the
    ``a_i``; a generic element of it sees a fault as soon as one of its basis vectors does.
    """
    alg, model, s, ny = P.alg, P.model, P.alg.s, P.model.ny
    K = sp.QQ.frac_field(*alg.params) if alg.params else sp.QQ
    V = [[sp.Poly(alg.to_sympy(x), s, domain=K) for x in vec] for _, vec in gen]
    zero = sp.Poly(0, s, domain=K)
    prods = [[sum((v[r] * n[r] for r in range(ny)), zero) for v in V] for _, _, n, _ in constraining]

    def numerators(f):          # n = d g, a polynomial column
        D = sp.Poly(alg.to_sympy(P.col_dens[f.name]), s, domain=K)
        return [sp.Poly(sp.cancel(alg.to_sympy(x) * D.as_expr()), s, domain=K) for x in P.gcols[f.name]]
    proc = {f.name: numerators(f) for f in P.fault_list if f.kind not in ("sensor", "actuator")}

    def response(q, f):         # the fault response's numerator (zero exactly when the residual is blind to f)
        if f.kind == "sensor":
            return q[model.outputs.index(f.signal)]
        if f.kind == "actuator":
            return q[ny + model.inputs.index(f.signal)]
        return sum((q[r] * proc[f.name][r] for r in range(ny)), zero)
    faults = {f.name: f for f in P.fault_list}
    for k in range(start, stop):
        unknowns = [(i, j) for i, (d, _) in enumerate(gen) for j in range(k - d + 1)]
        if not unknowns:
            continue
        rows = []
        for (_f, D, _n, u), pr in zip(constraining, prods):
            cols = []
            for i, j in unknowns:
                p = pr[i] * sp.Poly(s ** j, s, domain=K)
                if p.is_zero:
                    cols.append([])
                    continue
                rem = p.rem(u) if u.degree() > 0 else zero
                stab = [rem.coeff_monomial(s ** m) for m in range(u.degree())]
                high = [p.coeff_monomial(s ** m) for m in range(k + D.degree() + 1, p.degree() + 1)]
                cols.append(stab + high)
            for m in range(max(len(c) for c in cols)):  # one equation per coefficient (the high ones align by degree)
                rows.append([c[m] if m < len(c) else sp.S.Zero for c in cols])
        rows = [r for r in rows if any(r)]
        if rows:
            null = DomainMatrix([[K.from_sympy(sp.sympify(x)) for x in r] for r in rows], (len(rows), len(unknowns)), K)
            basis = null.nullspace().to_list()
        else:
            basis = [[K.one if a == b else K.zero for a in range(len(unknowns))] for b in range(len(unknowns))]
        if not basis:
            continue
        qs = [[sum((sp.Poly(s ** j, s, domain=K) * V[i][c] * x[t] for t, (i, j) in enumerate(unknowns) if x[t]),
                   zero) for c in range(len(V[0]))] for x in basis]
        sees = {f: [not response(q, faults[f]).is_zero for q in qs] for f in target}
        if not all(any(v) for v in sees.values()):
            continue
        alpha = _combine(sees, target, len(qs), rname)
        q = [sum((a * qq[c] for a, qq in zip(alpha, qs) if a), zero) for c in range(len(V[0]))]
        return k, alg.clear_row([alg.to_field(x.as_expr()) for x in q])
    return None


def _point_values(alg: RationalAlgebra, sens: dict[str, list], target: list[str]) -> dict[str, list]:
    """The fault responses of basis rows at a random point (``RationalAlgebra.value_at``), per target fault."""
    value = alg.value_at()
    return {f: [value(v) if v else 0 for v in sens[f]] for f in target}


def _sees_all(alg: RationalAlgebra | None, alpha: list[int], sens: dict[str, list], target: list[str],
              vals: dict[str, list] | None = None) -> bool:
    """Whether the combination *alpha* of basis rows sees every target fault: non-zero at a random point proves it
    (no arithmetic on the responses), else the exact sum decides."""
    if vals is None and alg is not None:
        vals = _point_values(alg, sens, target)
    for f in target:
        v = (vals or {}).get(f)
        if v is not None and all(x is not None for x in v) and sum(a * x for a, x in zip(alpha, v) if a):
            continue
        if not sum((a * x for a, x in zip(alpha, sens[f]) if a), sens[f][0] * 0):
            return False
    return True


def _combine(sens: dict[str, list], target: list[str], nb: int, rname: str,
             alg: RationalAlgebra | None = None) -> list[int]:
    """Small integer coefficients of basis rows whose combination sees every target fault (with *alg*, the
    responses are field elements, tried at a random point first)."""
    chosen = []
    covered: set[str] = set()
    for j in range(nb):
        new = {f for f in target if sens[f][j]} - covered
        if new or (not target and not chosen):
            chosen.append(j)
            covered |= new
    rng = random.Random(1234)
    vals = _point_values(alg, sens, target) if alg is not None else {}
    for attempt in range(200):
        if attempt == 0:
            alpha = [1 if j in chosen else 0 for j in range(nb)]
        else:
            alpha = [rng.choice([1, 2, 3, -1, -2]) if j in chosen else 0 for j in range(nb)]
        if _sees_all(alg, alpha, sens, target, vals):
            return alpha
    raise DesignError(f"residual {rname}: no small-integer combination of null-space rows sees {target}")  # pragma: no cover


def _nominal_denominators(model: TransferMatrixModel) -> Any:
    """The denominator of every entry of ``G`` and ``Gd`` at the nominal values, as a polynomial in s, or None for
    an entry with parameters left without a value."""
    s = model.s
    values = {model.parameter(k): sp.Rational(repr(float(v))) for k, v in model.nominal.items()}
    for e in list(model.G) + list(model.Gd):
        den = sp.fraction(sp.cancel(sp.sympify(e).subs(values)))[1]
        yield None if den.free_symbols - {s} else sp.Poly(den, s)


def _fastest_pole(model: TransferMatrixModel) -> float:
    """The largest magnitude of the plant's stable poles at the nominal values (0 without one): with the slowest
    (:func:`_default_pole`), the time scales a given filter pole is judged against."""
    best = 0.0
    for poly in _nominal_denominators(model):
        if poly is None or poly.degree() < 1:
            continue
        roots = np.roots([float(c) for c in poly.all_coeffs()])
        best = max([best] + [float(abs(r)) for r in roots if r.real < -1e-12])
    return best


def _default_pole(model: TransferMatrixModel) -> DefaultPole:
    """The filter pole that follows the plant: at the plant's slowest stable pole (at the nominal parameter values),
    so that a filter is as fast as the plant and no faster; ``s = -1`` when the plant has no stable pole or
    parameters without values (``follows_plant`` False).

    A real pole of a rational linear factor is taken exactly (``-1/90`` for ``90 s + 1``): a residual whose numerator
    carries that factor then cancels it exactly, and its realization loses the state, instead of keeping a pole that
    nearly cancels a zero (a realization that amplifies a state by 1e13 and reads it back by 1e-6).  A pole that is
    not rational (a root of an irreducible quadratic or cubic) cannot be matched exactly: it is rounded to 3
    significant digits, and the realization is balanced where that leaves it ill-conditioned
    (:func:`fdi_symbolic.realize.balanced_realization`)."""
    best: tuple[float, sp.Rational | None] | None = None
    for poly in _nominal_denominators(model):
        if poly is None:
            return DefaultPole(sp.Integer(1), False,
                               "filter poles at s = -1 (the plant has parameters without nominal values)")
        if poly.degree() < 1:
            continue
        for f, _ in poly.factor_list()[1]:
            if f.degree() == 1:
                a, b = f.all_coeffs()
                root = -sp.Rational(b) / sp.Rational(a)
                if root < 0 and (best is None or -root < best[0]):
                    best = (float(-root), -root)
                continue
            for r in np.roots([float(c) for c in f.all_coeffs()]):
                if r.real < -1e-12 and (best is None or abs(r) < best[0]):
                    best = (float(abs(r)), None)
    if best is None:
        return DefaultPole(sp.Integer(1), False, "filter poles at s = -1 (the plant has no stable pole to follow)")
    exact = best[1] is not None
    a = best[1] if exact else sp.Rational(f"{best[0]:.3g}")
    how = "exactly" if exact else "to 3 digits"
    return DefaultPole(a, True, f"filter poles at s = -{float(a):g} (the plant's slowest stable pole, {how}; pass "
                                "poles= to choose)")


def _poles_denominator(alg: RationalAlgebra, factors: tuple[list[sp.Expr], bool] | None, order: int, rname: str):
    """Monic stable polynomial of degree *order*: (s+1)^order by default, else from the given poles.

    Given poles are used in order; a complex pair that does not fit the remaining degree is skipped.
    """
    s = alg.s
    if order == 0:
        return alg.one
    if factors is None:
        return alg.to_field(sp.expand((s + 1) ** order))
    pool, repeat = factors
    if repeat:
        chosen = pool * order
    else:
        chosen, deg = [], 0
        for f in pool:
            fd = sp.Poly(f, s).degree()
            if deg + fd <= order:
                chosen.append(f)
                deg += fd
        if deg < order:
            raise DesignError(f"residual {rname} has order {order} but only {deg} pole(s) of the {len(pool)} "
                              f"given fit: give at least {order} poles (or a single pole, which is repeated)")
    return alg.to_field(sp.expand(sp.Mul(*chosen)))


def _plant_factors(alg: RationalAlgebra, model: TransferMatrixModel) -> list:
    seen = []
    for M in (model.G, model.Gd):
        for e in M:
            d = alg.to_field(e).denom
            for f, mult in d.factor_list()[1]:
                if alg.s_degree(f) >= 1:
                    for _ in range(mult):
                        seen.append(f)
    uniq = []
    for f in seen:
        if f not in uniq and -f not in uniq:
            uniq.append(f)
    return uniq


def _choose_plant_factors(alg: RationalAlgebra, rowden, pool: list, order: int, rname: str, fill: Any = None):
    """Monic product of plant denominator factors of degree *order* (the row's own first)."""
    if order == 0:
        return alg.one
    chosen = []
    deg = 0
    for f, mult in rowden.factor_list()[1] if rowden != alg.ring.one else []:
        if alg.s_degree(f) >= 1:
            for _ in range(mult):
                if deg + alg.s_degree(f) <= order:        # a factor of higher degree than the row cannot be used
                    chosen.append(f)
                    deg += alg.s_degree(f)
    for f in pool:
        if deg >= order:
            break
        if deg + alg.s_degree(f) <= order:
            chosen.append(f)
            deg += alg.s_degree(f)
    m = alg.one
    for f in chosen:
        lc = alg.s_coeffs(f)[alg.s_degree(f)]
        m = m * alg.poly(f) / alg.poly(alg.from_s_coeffs({0: lc}))
    if deg < order:
        # the plant's factors do not fill the order (an irreducible cubic for a second-order row): the rest of the
        # poles at the plant's slowest stable pole
        if fill is None:
            raise DesignError(
                f"residual {rname} has order {order} but the plant's denominators give {deg} suitable pole(s) and "
                "the plant has no numeric stable pole to repeat: give poles explicitly")
        m = m * alg.to_field(sp.expand((alg.s + fill) ** (order - deg)))
    return m


def _check_stable(alg: RationalAlgebra, dens: list, rname: str) -> set[str]:
    """Raise on a provably unstable denominator; return those that cannot be decided."""
    undecided = set()
    for d in dens:
        if alg.s_degree(d) <= 0:
            continue
        verdict = alg.is_hurwitz(d)
        if verdict is False:
            raise DesignError(
                f"residual {rname}: the plant denominator {alg.to_sympy(d)} is not stable, so the plant's "
                "own poles cannot be the filter's; use normalize=None (--normalize none) with stable poles")
        if verdict is None:
            undecided.add(str(alg.to_sympy(d)))
    return undecided




#: above this many faults in a residual's objective, the sign patterns of the fault gains are not all tried
_MAX_WEIGHT_FAULTS = 12


def _numeric_coeff(alg: RationalAlgebra, c: Any, values: Sequence[float]) -> float:
    """A coefficient of ``ZZ[params]`` (or an integer) as a float at the parameter *values* (in ``alg.params``)."""
    if alg.pring is None:
        return float(c)
    total = 0.0
    for monom, k in c.terms():
        term = float(k)
        for v, e in zip(values, monom):
            term *= v ** e
        total += term
    return total


def _numeric_poly(alg: RationalAlgebra, p: Any, values: Sequence[float]) -> np.ndarray:
    """A ring element as float coefficients in s at the parameter *values*, lowest power first."""
    coeffs = alg.s_coeffs(p) if p else {}
    out = np.zeros(max(coeffs, default=0) + 1)
    for k, c in coeffs.items():
        out[k] = _numeric_coeff(alg, c, values)
    return out


def _numeric_dc(alg: RationalAlgebra, x: Any, values: Sequence[float]) -> float | None:
    """``x(0)`` of a field element as a float at the parameter *values*; None for a pole at 0 or a non-number."""
    if not x:
        return 0.0
    n0 = _numeric_poly(alg, x.numer, values)[0]
    d0 = _numeric_poly(alg, x.denom, values)[0]
    if d0 == 0 or not math.isfinite(n0 / d0):
        return None
    return float(n0 / d0)


def _noise_gram(rows: list[np.ndarray], den: np.ndarray, sigma: np.ndarray, Ts: float) -> np.ndarray:
    """``N[k, l] = sum_y sigma_y^2 <F_ky, F_lk>``: the H2 inner products of the Tustin-discretized filters
    ``v_ky(s) / den(s)`` from each output ``y`` (white noise of std ``sigma_y``) to the combination's residual.

    *rows*: per basis row, an ``ny x (L+1)`` array of numerator coefficients (lowest power first); *den*: monic,
    degree ``L``, lowest power first."""
    from scipy.linalg import solve_discrete_lyapunov
    from scipy.signal import cont2discrete

    L = den.size - 1
    nb = len(rows)
    N = np.zeros((nb, nb))
    for y, sig in enumerate(sigma):
        if sig == 0:
            continue
        nums = np.array([np.pad(r[y], (0, L + 1 - r[y].size)) for r in rows])      # nb x (L+1)
        D = nums[:, L:L + 1].copy()                       # the feedthrough (den is monic)
        if L == 0:
            N += sig**2 * (D @ D.T)
            continue
        rest = nums[:, :L] - D * den[:L]                 # n - d den: degree < L
        A = np.zeros((L, L))                              # companion form of 1/den: x_k' = x_{k+1}, ...
        A[:-1, 1:] = np.eye(L - 1)
        A[-1, :] = -den[:L]
        B = np.zeros((L, 1))
        B[-1, 0] = 1.0
        Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, rest, D), Ts, method="bilinear")
        P = solve_discrete_lyapunov(Ad, Bd @ Bd.T)
        N += sig**2 * (Cd @ P @ Cd.T + Dd @ Dd.T)
    return (N + N.T) / 2


#: iterations of the non-negative least squares per unknown (scipy's default is 3)
NNLS_ITERATIONS = 30


def _max_min_ratio(c: np.ndarray, N: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Coefficients ``a`` maximising ``min_f |c_f . a| / sqrt(a' N a)`` (*c*: faults x rows) and that ratio.

    With ``N = R' R`` and ``b = R a`` the ratio is ``min_f |d_f . b| / |b|`` for ``d_f = R^-T c_f``; for one sign
    pattern ``sigma`` of the gains its maximum is the distance from 0 to the convex hull of ``sigma_f d_f`` (the
    minimum-norm point ``p`` there, found by non-negative least squares; then ``b = p``).  Every pattern is tried
    (the first sign fixed)."""
    from scipy.optimize import nnls

    diag = np.sqrt(np.diag(N))
    if not np.all(diag > 0):
        return None
    N = N / np.outer(diag, diag)                      # rows of unit noise (their scales differ by decades)
    c = c / diag
    try:
        R = np.linalg.cholesky(N + 1e-12 * np.eye(N.shape[0])).T
    except np.linalg.LinAlgError:
        return None
    d = np.linalg.solve(R.T, c.T)                     # rows x faults
    best_each = np.linalg.norm(d, axis=0)             # the best ratio of each fault alone (a = N^-1 c_f)
    if not (np.all(best_each > 0) and np.all(np.isfinite(best_each))):
        return None
    d = d / best_each                                 # each fault relative to what the noise lets it see
    m = d.shape[1]
    best: tuple[float, np.ndarray] | None = None
    for signs in range(2 ** (m - 1)):
        sg = np.array([1.0] + [(-1.0 if signs >> k & 1 else 1.0) for k in range(m - 1)])
        M = d * sg
        big = 1e3
        try:
            theta, _ = nnls(np.vstack([M, big * np.ones((1, m))]), np.concatenate([np.zeros(M.shape[0]), [big]]),
                            maxiter=NNLS_ITERATIONS * (M.shape[0] + m))
        except RuntimeError:        # scipy's active-set loop did not converge: that pattern is not the answer
            continue
        p = M @ theta
        val = float(np.min(np.abs(d.T @ p)) / np.linalg.norm(p)) if np.linalg.norm(p) > 0 else 0.0
        if best is None or val > best[0] * (1 + 1e-9):
            best = (val, p)
    if best is None or best[0] <= 0:
        return None
    a = np.linalg.solve(R, best[1]) / diag
    return a, best[0]


def _round_weights(a: np.ndarray, digits: int) -> list[int]:
    """Integers proportional to *a* rounded to *digits* significant digits (the largest entry first)."""
    a = a / a[np.argmax(np.abs(a))]                   # the largest weight becomes +1
    q = [sp.Rational(f"{x:.{digits}g}") if abs(x) > 0 else sp.Integer(0) for x in a]
    den = reduce(sp.ilcm, (x.q for x in q), 1)
    return [int(x * den) for x in q]


def _weighted_combine(alg: RationalAlgebra, model: TransferMatrixModel, gen: list, gsens: dict[str, list],
                      target: list[str], rname: str, den_factors: tuple[list[sp.Expr], bool]) -> list[int]:
    """Integer coefficients of the generator basis rows *gen* (on ``[y; u]``) whose combination sees every target
    fault with the largest smallest fault-to-noise ratio.

    The rows of degree up to the least order that sees every target fault (the ones :func:`_combine` picks) are
    combined with constant weights; the ratio of a fault is its DC gain over the residual's noise std, both at the
    nominal parameter values, the noise from the declared sensor noise (unit noise on every output without it)
    through the Tustin-discretized filter ``row / (s + a)^order`` at the model's sample time (or a tenth of the
    filter's time constant).  The weights are rounded to 3 significant digits (exact integers after scaling); a
    model without nominal values, a single row, or no fault with a steady effect keeps :func:`_combine`'s."""
    alpha0 = _combine(gsens, target, len(gen), rname, alg)
    chosen = [j for j, a in enumerate(alpha0) if a]
    order = max((gen[j][0] for j in chosen), default=0)
    cand = [j for j, (deg, _) in enumerate(gen) if deg <= order]
    values, missing = model.parameter_values(None)
    if len(cand) < 2 or missing:
        return alpha0
    try:
        with np.errstate(all="ignore"):
            best = _optimal_weights(alg, model, gen, gsens, target, cand, order, den_factors, rname,
                                    [float(values[p.name]) for p in alg.params])
    except (OverflowError, ZeroDivisionError, ValueError, FloatingPointError, np.linalg.LinAlgError):
        best = None          # values out of double range: the unit weights
    if best is None or not np.all(np.isfinite(best[0])):
        return alpha0
    a = best[0]
    for digits in (3, 6, 12):
        w = _round_weights(a, digits)
        alpha = [0] * len(gen)
        for j, x in zip(cand, w):
            alpha[j] = x
        if _sees_all(alg, alpha, gsens, target):
            return alpha
    return alpha0


def _optimal_weights(alg: RationalAlgebra, model: TransferMatrixModel, gen: list, gsens: dict[str, list],
                     target: list[str], cand: list[int], order: int, den_factors: tuple[list[sp.Expr], bool],
                     rname: str, vals: list[float]) -> tuple[np.ndarray, float] | None:
    """The float weights of :func:`_weighted_combine` on the rows *cand* and the ratio they reach (None: none)."""
    den = _poles_denominator(alg, den_factors, order, rname)
    den_c = _numeric_poly(alg, den.numer, vals)
    den_c = den_c / den_c[-1]
    ny = model.ny
    c = []
    for f in target:
        g = [_numeric_dc(alg, gsens[f][j], vals) for j in cand]
        if any(x is None for x in g) or not any(g):
            continue          # a pole at s = 0 (seen anyway) or no steady effect: left to the structural check
        c.append(np.array(g, dtype=float) / den_c[0])
        if len(c) > _MAX_WEIGHT_FAULTS:
            return None
    if not c:
        return None
    rows = [np.array([np.pad(r, (0, order + 1 - r.size)) for r in
                      (_numeric_poly(alg, gen[j][1][y], vals) for y in range(ny))], dtype=float) for j in cand]
    noise = model.noise
    sigma = np.array([noise[y] for y in model.outputs] if all(y in noise for y in model.outputs) else [1.0] * ny)
    Ts = model.sample_time
    if Ts is None:
        roots = np.roots(den_c[::-1]) if order else np.array([1.0])
        Ts = 0.1 / max(float(np.max(np.abs(roots))), 1e-12)
    N = _noise_gram(rows, den_c, sigma, float(Ts))
    if not np.all(np.isfinite(N)) or not np.all(np.isfinite(c)):
        return None
    return _max_min_ratio(np.array(c), N)
