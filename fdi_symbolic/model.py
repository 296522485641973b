"""Rational transfer-matrix plant models: parsing and validation.

A :class:`TransferMatrixModel` holds ``y(s) = G(s) u(s) + Gd(s) d(s)`` with every
entry a proper rational function of the Laplace variable ``s`` and of real
parameters (gains, time constants).  Models come from sympy matrices, from strings
(parsed by the whitelist parser of :mod:`fdi_symbolic.parsing`), from
python-control systems, or from TOML model files (``models/*.toml``, whose schema and typed options
:class:`~fdi_symbolic.modelfile.ModelOptions` live in :mod:`fdi_symbolic.modelfile`).

Examples
--------
>>> from fdi_symbolic import TransferMatrixModel
>>> m = TransferMatrixModel.from_strings([["K1/(T1*s + 1)"], ["K2/(T2*s + 1)"]],
...                                      inputs=["u"], outputs=["y1", "y2"])
>>> m.shape, [str(p) for p in m.parameters]
((2, 1), ['K1', 'K2', 'T1', 'T2'])
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import sympy as sp

from .errors import ModelError, ParseError
from .modelfile import (
    DEFAULT_SIGNAL_LIMIT,
    CodegenOptions,
    ModelFileContents,
    ModelOptions,
    check_parameter_magnitude,
    file_number,
    parameter_interval,
    read_model_data,
    read_model_file,
)
from .parsing import RESERVED_NAMES, exact_number, is_identifier, parse_rational
from .roundoff import DEFAULT_TOL, clean_transfer_matrix, mcmillan_degree

__all__ = ["TransferMatrixModel"]

def _options(meta: Mapping[str, Any] | None, options: ModelOptions | None) -> ModelOptions:
    if options is None:
        return ModelOptions.from_meta(meta)
    if meta is not None:
        raise ModelError("give either options= or meta= (its older dict form), not both")
    if not isinstance(options, ModelOptions):
        raise ModelError(f"options must be a ModelOptions, got {type(options).__name__}")
    return options


def _default_names(prefix: str, n: int) -> list[str]:
    return [prefix] if n == 1 and prefix == "u" else [f"{prefix}{i + 1}" for i in range(n)]


def _to_rational_number(x: Any, where: str) -> sp.Expr:
    return exact_number(x, where, ModelError)


def _exact_poly(coeffs: Sequence[Any], s: sp.Symbol) -> sp.Expr:
    """The polynomial with these fraction coefficients (highest power first)."""
    return sum((sp.Rational(c.numerator, c.denominator) * s**k for k, c in enumerate(coeffs[::-1])), sp.Integer(0))


def _tf_coefficients(sys: Any) -> list[list[tuple[Any, Any]]]:
    """The (numerator, denominator) float coefficient arrays of a python-control transfer function, checked finite,
    non-zero and proper."""
    import numpy as np

    entries = []
    for i in range(sys.noutputs):
        row = []
        for j in range(sys.ninputs):
            num = np.atleast_1d(np.asarray(sys.num[i][j], dtype=float))
            den = np.atleast_1d(np.asarray(sys.den[i][j], dtype=float))
            if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
                raise ModelError(f"G[{i},{j}] has non-finite coefficients")
            if not np.any(den):
                raise ModelError(f"G[{i},{j}] has a zero denominator")
            if np.any(num) and np.trim_zeros(num, "f").size > np.trim_zeros(den, "f").size:
                raise ModelError(f"G[{i},{j}] is improper: numerator degree above denominator degree")
            row.append((num, den))
        entries.append(row)
    return entries


def _exact_entries(entries: list[list[tuple[Any, Any]]], tol: float | None, s: sp.Symbol) -> list[list[sp.Expr]]:
    """The exact rational entries of float coefficient arrays: cleaned of round-off with *tol* first (None: the
    decimal values as they are)."""
    cleaned = clean_transfer_matrix(entries, tol) if tol is not None else None
    rows = []
    for i, row in enumerate(entries):
        out_row = []
        for j, (num, den) in enumerate(row):
            where = f"G[{i},{j}]"
            if cleaned is not None:
                e = cleaned[i][j]
                out_row.append(sp.Integer(0) if e is None else _exact_poly(e[0], s) / _exact_poly(e[1], s))
                continue
            n = sum(_to_rational_number(float(c), where) * s ** k for k, c in enumerate(num[::-1]))
            d = sum(_to_rational_number(float(c), where) * s ** k for k, c in enumerate(den[::-1]))
            out_row.append(n / d)
        rows.append(out_row)
    return rows


def _as_matrix(G: Any, what: str) -> sp.Matrix:
    if isinstance(G, sp.MatrixBase):
        return sp.Matrix(G)
    if isinstance(G, (list, tuple)):
        if len(G) == 0:
            raise ModelError(f"{what} is empty: expected at least one row")
        rows = []
        for i, row in enumerate(G):
            if isinstance(row, (str, bytes)) or not isinstance(row, (list, tuple)):
                raise ModelError(
                    f"{what} row {i} is {type(row).__name__}: expected a list of entries "
                    "(a list of rows, e.g. [['1/(s+1)'], ['2/(s+3)']])"
                )
            rows.append(list(row))
        widths = {len(r) for r in rows}
        if len(widths) != 1:
            raise ModelError(f"{what} rows have different lengths {sorted(widths)}: expected a rectangular matrix")
        if widths == {0}:
            if what == "G":                   # a model without control inputs: G is ny x 0
                return sp.zeros(len(rows), 0)
            raise ModelError(f"{what} has empty rows: expected at least one column")
        return rows  # type: ignore[return-value]
    raise ModelError(f"{what} must be a sympy Matrix or a list of rows, got {type(G).__name__}")


def _nonnegative_by_name(old: Mapping[str, float], new: Mapping[str, Any] | None, allowed: Sequence[str],
                         what: str, kind: str) -> dict[str, float]:
    """*old* updated with the values of *new*, each a finite number >= 0 named after one of *allowed*."""
    out = dict(old)
    for name, value in (new or {}).items():
        if name not in allowed:
            raise ModelError(f"{what} for {name!r}: expected one of the {kind} {list(allowed)}")
        v = file_number(value, f"{what} of {name!r}")
        if v < 0:
            raise ModelError(f"{what} of {name!r} = {v!r} must be >= 0")
        out[name] = v
    return out


def _exact_matrix(M: Any, what: str) -> sp.Matrix:
    """A state-space matrix with exact entries (numbers as rationals, sympy expressions kept), validated."""
    try:
        import numpy as np

        if isinstance(M, np.ndarray):
            M = M.tolist()
        rows = M.tolist() if isinstance(M, sp.MatrixBase) else [list(r) for r in M]
    except TypeError:
        raise ModelError(f"{what} must be a matrix (a list of rows), got {type(M).__name__}") from None
    if not rows or not all(isinstance(r, list) for r in rows) or len({len(r) for r in rows}) != 1:
        raise ModelError(f"{what} must be a non-empty rectangular matrix (a list of equal-length rows)")
    out = []
    for i, r in enumerate(rows):
        row = []
        for j, e in enumerate(r):
            where = f"{what}[{i},{j}]"
            if isinstance(e, bool) or isinstance(e, (str, bytes)) or e is None:
                raise ModelError(f"{where}: expected a number or a sympy expression, got {e!r}")
            if isinstance(e, (int, float)) or type(e).__module__ == "numpy":
                row.append(_to_rational_number(float(e) if not isinstance(e, int) else e, where))
            elif isinstance(e, sp.Expr):
                if e.has(sp.zoo, sp.oo, -sp.oo, sp.nan) or e.has(sp.I):
                    raise ModelError(f"{where} = {e}: expected a finite real number or expression")
                row.append(sp.nsimplify(e, rational=True) if e.has(sp.Float) else e)
            else:
                raise ModelError(f"{where}: expected a number or a sympy expression, got {type(e).__name__}")
        out.append(row)
    return sp.Matrix(out)


class TransferMatrixModel:
    """A plant ``y = G(s) u + Gd(s) d`` of proper rational transfer functions.

    Parameters
    ----------
    G : sympy.Matrix or list of rows
        ``ny x nu`` transfer matrix from the inputs to the outputs.  Entries are sympy
        expressions or numbers (use :meth:`from_strings` for text).
    inputs, outputs : sequence of str, optional
        Signal names (default ``u`` / ``u1, u2, ...`` and ``y1, y2, ...``).
    s : sympy.Symbol, optional
        The Laplace variable (default: the free symbol named ``s``).
    Gd : sympy.Matrix or list of rows, optional
        ``ny x nd`` transfer matrix from the disturbances (always decoupled by the design).
    disturbances : sequence of str, optional
        Disturbance names (default ``d1, d2, ...``).
    params : mapping, optional
        Nominal parameter values ``{"K1": 336.0, ...}``.
    name : str
        Model name (an identifier; used for generated code).
    description : str
        Free text.
    meta : mapping, optional
        The older form of *options*: ``{"codegen": {"Ts": 0.001}, "runtime": {...}, "design": {...},
        "mcmillan_degree": 3, ...}``, its tables checked as a model file's (:meth:`ModelOptions.from_meta`).
    options : ModelOptions, optional
        The model file's option tables and what the constructors learn (``model.options``); not with *meta*.

    Raises
    ------
    ModelError
        Non-rational or improper entries, bad names, shape mismatches, empty or zero ``G``.

    Examples
    --------
    >>> import sympy as sp
    >>> s = sp.Symbol("s")
    >>> TransferMatrixModel(sp.Matrix([[1/(s + 1)], [2/(s + 3)]])).outputs
    ('y1', 'y2')
    """

    def __init__(
        self,
        G: Any,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        s: sp.Symbol | None = None,
        Gd: Any = None,
        disturbances: Sequence[str] | None = None,
        params: Mapping[str, float] | None = None,
        name: str = "model",
        description: str = "",
        meta: Mapping[str, Any] | None = None,
        options: ModelOptions | None = None,
    ) -> None:
        rows = _as_matrix(G, "G")
        s = self._find_laplace(rows, Gd, s)
        self.s: sp.Symbol = s
        self.G: sp.ImmutableMatrix = self._validate_matrix(rows, "G")
        ny, nu = self.G.shape
        if Gd is None:
            self.Gd: sp.ImmutableMatrix = sp.ImmutableMatrix.zeros(ny, 0)
        else:
            self.Gd = self._validate_matrix(_as_matrix(Gd, "Gd"), "Gd")
            if self.Gd.shape[0] != ny:
                raise ModelError(f"Gd has {self.Gd.shape[0]} rows but G has {ny}: expected one row per output")
        if nu == 0 and inputs is None:
            raise ModelError("G has empty rows (no control inputs): a model without inputs must say so with "
                             "inputs=[] (or inputs = [] in the model file)")
        if nu and self.G.is_zero_matrix:
            raise ModelError("G is identically zero: no input reaches any output, nothing to monitor")
        nd = self.Gd.shape[1]
        self.inputs = self._names(inputs, nu, "inputs", "u")
        self.outputs = self._names(outputs, ny, "outputs", "y")
        self.disturbances = self._names(disturbances, nd, "disturbances", "d")
        if not (isinstance(name, str) and is_identifier(name)):
            raise ModelError(f"model name {name!r} is not an identifier (letters, digits, '_', starting with a letter)")
        self.name = name
        self.description = str(description)
        syms = (self.G.free_symbols | self.Gd.free_symbols) - {s}
        self.parameters: tuple[sp.Symbol, ...] = tuple(sorted(syms, key=lambda x: x.name))
        for p in self.parameters:
            if not is_identifier(p.name):
                raise ModelError(f"parameter name {p.name!r} is not an identifier")
        seen: dict[str, str] = {}
        for kind, names in (("input", self.inputs), ("output", self.outputs), ("disturbance", self.disturbances),
                            ("parameter", [p.name for p in self.parameters])):
            for n in names:
                if n == s.name:
                    raise ModelError(f"{kind} name {n!r} clashes with the Laplace variable {s.name!r}")
                if n in seen:
                    raise ModelError(f"{kind} name {n!r} is already used as {seen[n]} name: names must be unique")
                seen[n] = kind
        self.nominal: dict[str, float] = self.validate_params(params or {})
        self.options: ModelOptions = _options(meta, options)
        self.signal_ranges: dict[str, tuple[float, float]] = {
            n: (-DEFAULT_SIGNAL_LIMIT, DEFAULT_SIGNAL_LIMIT) for n in (*self.outputs, *self.inputs)}
        self.parameter_bounds: dict[str, tuple[float, float]] = {}
        self.noise: dict[str, float] = {}
        self.input_offsets: dict[str, float] = {}
        #: other names of outputs (alias -> output) that faults may use on this plant (``[signals.NAME] alias``)
        self.sensor_aliases: dict[str, str] = {}

    # ----------------------------------------------------------------- validation
    @staticmethod
    def _find_laplace(rows: Any, Gd: Any, s: sp.Symbol | None) -> sp.Symbol:
        if s is not None:
            if not isinstance(s, sp.Symbol):
                raise ModelError(f"s must be a sympy Symbol, got {type(s).__name__}")
            return s
        found: set[sp.Symbol] = set()
        for M in (rows, Gd):
            if M is None:
                continue
            entries = M if isinstance(M, sp.MatrixBase) else [e for r in M for e in (r if isinstance(r, (list, tuple)) else [r])]
            for e in entries:
                if isinstance(e, sp.Basic):
                    found |= {x for x in e.free_symbols if isinstance(x, sp.Symbol) and x.name == "s"}
        if len(found) > 1:
            raise ModelError("several different symbols are named 's': pass the Laplace variable explicitly as s=")
        return found.pop() if found else sp.Symbol("s")

    def _validate_entry(self, e: Any, where: str) -> sp.Expr:
        s = self.s
        if isinstance(e, (str, bytes)):
            raise ModelError(f"{where} is a string {e!r}: use TransferMatrixModel.from_strings for text entries")
        if isinstance(e, bool) or e is None:
            raise ModelError(f"{where}: expected a rational function of {s}, got {e!r}")
        if isinstance(e, (int, float)):
            return _to_rational_number(e, where)
        if not isinstance(e, sp.Expr):
            raise ModelError(f"{where}: expected a sympy expression or a number, got {type(e).__name__}")
        if e.has(sp.zoo, sp.oo, -sp.oo, sp.nan):
            raise ModelError(f"{where} = {e} is infinite or undefined: expected a finite rational function")
        if e.has(sp.Float):
            e = sp.nsimplify(e, rational=True)
        if e.has(sp.I):
            raise ModelError(f"{where} = {e} has complex coefficients: expected real coefficients")
        for x in e.free_symbols:
            if not isinstance(x, sp.Symbol):
                raise ModelError(f"{where} = {e}: {x} is not a plain symbol")
        syms = sorted(e.free_symbols, key=str)
        if not e.is_rational_function(*syms) or e.atoms(sp.Function) or e.has(sp.pi, sp.E):
            raise ModelError(
                f"{where} = {e} is not a rational function of {s} and the parameters "
                "(no exp, sqrt, delays or non-integer powers)"
            )
        num, den = sp.fraction(sp.cancel(sp.together(e)))
        if den == 0:
            raise ModelError(f"{where} = {e} has a zero denominator")
        dn = sp.Poly(num, s).degree() if num != 0 else -1
        dd = sp.Poly(den, s).degree()
        if dn > dd:
            raise ModelError(
                f"{where} = {e} is improper (numerator degree {dn} > denominator degree {dd} in {s}): "
                "expected a proper transfer function"
            )
        return sp.cancel(num / den)

    def _validate_matrix(self, rows: Any, what: str) -> sp.ImmutableMatrix:
        if isinstance(rows, sp.MatrixBase):
            if what == "G" and rows.rows > 0 and rows.cols == 0:
                return sp.ImmutableMatrix.zeros(rows.rows, 0)      # no control inputs (fault-only / autonomous)
            if rows.rows == 0 or rows.cols == 0:
                raise ModelError(f"{what} is empty ({rows.rows}x{rows.cols}): expected at least one row and column")
            rows = rows.tolist()
        out = [[self._validate_entry(e, f"{what}[{i},{j}]") for j, e in enumerate(r)] for i, r in enumerate(rows)]
        return sp.ImmutableMatrix(out)

    @staticmethod
    def _names(names: Sequence[str] | None, n: int, what: str, prefix: str) -> tuple[str, ...]:
        if names is None:
            return tuple(_default_names(prefix, n))
        if isinstance(names, str):
            names = [names]
        if not isinstance(names, (list, tuple)):
            raise ModelError(f"{what} must be a list of names, got {type(names).__name__} {names!r}")
        names = list(names)
        if len(names) != n:
            raise ModelError(f"{len(names)} {what} names given ({names}) but the matrix has {n}: expected {n}")
        for nm in names:
            if not is_identifier(nm):
                raise ModelError(f"{what} name {nm!r} is not an identifier (letters, digits, '_', starting with a letter)")
            if nm.lower() in RESERVED_NAMES:
                raise ModelError(f"{what} name {nm!r} is reserved (it reads as a non-finite number)")
        if len(set(names)) != n:
            raise ModelError(f"{what} names {names} are not unique")
        return tuple(names)

    def validate_params(self, params: Mapping[str, float]) -> dict[str, float]:
        """Check a ``{name: value}`` mapping against the model's parameters; return float values.

        Examples
        --------
        >>> TransferMatrixModel.from_strings([["K/(s + 1)"]]).validate_params({"K": 2})
        {'K': 2.0}
        """
        if not isinstance(params, Mapping):
            raise ModelError(f"params must be a mapping name -> value, got {type(params).__name__}")
        known = {p.name for p in self.parameters}
        out = {}
        for k, v in params.items():
            if k not in known:
                raise ModelError(f"unknown parameter {k!r}; the model's parameters are {sorted(known)}")
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise ModelError(f"parameter {k!r} value {v!r} is not a number") from None
            if not math.isfinite(fv):
                raise ModelError(f"parameter {k!r} value {v!r} is not finite")
            check_parameter_magnitude(k, fv, "")
            if fv <= 0 and any(p.name == k and p.is_positive for p in self.parameters):
                raise ModelError(f"parameter {k!r} is declared positive, got {v!r}")
            out[k] = fv
        return out

    def parameter_values(self, params: Mapping[str, float] | None = None,
                         defaults: Mapping[str, float] | None = None) -> tuple[dict[str, float], list[str]]:
        """``(values, missing)``: *defaults* (the nominal values) updated by the checked *params*, and the names of
        the parameters still without a value (each caller says, in its own error, where to give them).

        Examples
        --------
        >>> TransferMatrixModel.from_strings([["K/(T*s + 1)"]], params={"K": 2}).parameter_values({"K": 3})
        ({'K': 3.0}, ['T'])
        """
        values = dict(self.nominal if defaults is None else defaults)
        if params is not None:
            values.update(self.validate_params(params))
        return values, [p.name for p in self.parameters if p.name not in values]

    def set_signal_ranges(self, ranges: Mapping[str, Sequence[float]]) -> None:
        """Declare the plausible range ``(min, max)`` of measured outputs and inputs, in their own units.

        A finite value outside its range is a fault of that signal (the monitor reports it), not data.  Signals
        not named keep the default ``+-DEFAULT_SIGNAL_LIMIT`` (1e12).

        Examples
        --------
        >>> m = TransferMatrixModel.from_strings([["1/(s + 1)"]], outputs=["y"])
        >>> m.set_signal_ranges({"y": (-10, 10)})
        >>> m.signal_ranges["y"]
        (-10.0, 10.0)
        """
        if not isinstance(ranges, Mapping):
            raise ModelError(f"signal ranges must be a mapping name -> (min, max), got {type(ranges).__name__}")
        new = dict(self.signal_ranges)
        for name, rng in ranges.items():
            if name not in new:
                raise ModelError(f"signal range for unknown signal {name!r}; the signals are {list(new)}")
            if isinstance(rng, (str, bytes)) or not isinstance(rng, Sequence) or len(rng) != 2:
                raise ModelError(f"signal {name!r}: range must be (min, max), got {rng!r}")
            lo, hi = (file_number(v, f"signal {name!r} range") for v in rng)
            if not lo < hi:
                raise ModelError(f"signal {name!r}: range min {lo:g} must be below max {hi:g}")
            new[name] = (lo, hi)
        self.signal_ranges = new

    def declare_sensor_aliases(self, aliases: Mapping[str, str]) -> TransferMatrixModel:
        """Other names of outputs that faults on this plant may use (``{"level": "h1"}``: ``SensorOffset("level",
        ...)`` corrupts ``h1``); a model file declares them as ``[signals.h1] alias = "level"``.

        Parameters
        ----------
        aliases : mapping alias -> output name
            Added to those declared before.

        Returns
        -------
        TransferMatrixModel
            The model itself.

        Examples
        --------
        >>> m = TransferMatrixModel.from_strings([["1/(s + 1)"]], outputs=["h1"])
        >>> m.declare_sensor_aliases({"level": "h1"}).sensor_aliases
        {'level': 'h1'}
        """
        from .injection import check_aliases

        try:
            new = check_aliases(aliases, self.outputs, f"model {self.name!r}: sensor aliases")
        except ValueError as exc:
            raise ModelError(str(exc)) from None
        clash = [k for k in new if k in (*self.inputs, *self.disturbances)]
        if clash:
            raise ModelError(f"model {self.name!r}: sensor alias {clash[0]!r} is already a signal name")
        self.sensor_aliases = {**self.sensor_aliases, **new}
        return self

    def declare_uncertainty(self, parameters: Mapping[str, Any] | None = None, noise: Mapping[str, float] | None = None,
                            input_offsets: Mapping[str, float] | None = None) -> None:
        """Declare what is known about the plant beyond its nominal model.

        Parameters
        ----------
        parameters : mapping name -> r or (min, max)
            A relative bound ``r`` (``0.1`` = the nominal value +-10 %) or an interval that contains the nominal
            value.  Parameters declared positive must stay positive.
        noise : mapping output name -> sigma
            Standard deviation of each sensor's noise, in the output's units.
        input_offsets : mapping input name -> bound
            Bound on an unknown additive offset of each input (e.g. a friction-balancing PWM known to +-b).

        Examples
        --------
        >>> m = TransferMatrixModel.from_strings([["K/(T*s + 1)"]], params={"K": 2.0, "T": 0.5}, positive=["K", "T"])
        >>> m.declare_uncertainty(parameters={"K": 0.1, "T": (0.4, 0.6)}, noise={"y1": 0.2})
        >>> m.parameter_bounds
        {'K': (1.8, 2.2), 'T': (0.4, 0.6)}
        """
        new_bounds = dict(self.parameter_bounds)
        for name, spec in (parameters or {}).items():
            sym = self.parameter(name)
            if name not in self.nominal:
                raise ModelError(f"parameter {name!r} has no nominal value: an uncertainty needs one")
            v = self.nominal[name]
            if isinstance(spec, (int, float)) and not isinstance(spec, bool):
                b = parameter_interval(name, v, {"uncertainty": spec}, bool(sym.is_positive), "uncertainty")
            elif isinstance(spec, Sequence) and not isinstance(spec, (str, bytes)) and len(spec) == 2:
                b = parameter_interval(name, v, {"min": spec[0], "max": spec[1]}, bool(sym.is_positive), "uncertainty")
            else:
                raise ModelError(f"uncertainty of {name!r} must be a fraction or (min, max), got {spec!r}")
            new_bounds[name] = b
        new_noise = _nonnegative_by_name(self.noise, noise, self.outputs, "noise", "outputs")
        new_off = _nonnegative_by_name(self.input_offsets, input_offsets, self.inputs, "input offset", "inputs")
        self.parameter_bounds, self.noise, self.input_offsets = new_bounds, new_noise, new_off

    # --------------------------------------------------------------- constructors
    @classmethod
    def from_strings(
        cls,
        G: Sequence[Sequence[str]],
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        laplace: str = "s",
        Gd: Sequence[Sequence[str]] | None = None,
        disturbances: Sequence[str] | None = None,
        positive: Iterable[str] = (),
        params: Mapping[str, float] | None = None,
        parameters: Iterable[str] | None = None,
        name: str = "model",
        description: str = "",
        meta: Mapping[str, Any] | None = None,
        options: ModelOptions | None = None,
    ) -> TransferMatrixModel:
        """Build a model from strings such as ``"K1/(T1*s + 1)"``.

        The strings are parsed by a whitelist parser (never ``eval``/``sympify``).
        Every name other than the Laplace variable becomes a real parameter symbol;
        names in *positive* become positive symbols.  When *parameters* is given,
        any other name is refused.

        Examples
        --------
        >>> m = TransferMatrixModel.from_strings([["2/(s - 1)"], ["1/(s + 2)"]])
        >>> m.G
        Matrix([
        [2/(s - 1)],
        [1/(s + 2)]])
        """
        if not is_identifier(laplace):
            raise ModelError(f"Laplace variable name {laplace!r} is not an identifier")
        positive = list(positive)
        table: dict[str, sp.Symbol] = {laplace: sp.Symbol(laplace)}
        declared = None if parameters is None else list(parameters)
        for nm in positive + (declared or []):
            if not is_identifier(nm):
                raise ModelError(f"parameter name {nm!r} is not an identifier")
            if nm.lower() in RESERVED_NAMES:
                raise ModelError(f"parameter name {nm!r} is reserved (it reads as a non-finite number)")
            if nm == laplace:
                raise ModelError(f"parameter name {nm!r} clashes with the Laplace variable")
        for nm in set(positive) | set(declared or []):
            table[nm] = sp.Symbol(nm, positive=True) if nm in positive else sp.Symbol(nm, real=True)

        def parse_matrix(M: Any, what: str) -> list[list[sp.Expr]]:
            rows = _as_matrix(M, what)
            if isinstance(rows, sp.MatrixBase):
                if what == "G" and rows.cols == 0 and isinstance(M, (list, tuple)):
                    return [[] for _ in range(rows.rows)]           # no control inputs
                raise ModelError(f"{what}: from_strings expects a list of rows of strings")
            out = []
            for i, r in enumerate(rows):
                row = []
                for j, e in enumerate(r):
                    where = f"{what}[{i},{j}]"
                    if isinstance(e, (int, float)) and not isinstance(e, bool):
                        e = repr(e)
                    if not isinstance(e, str):
                        raise ModelError(f"{where}: expected a string, got {type(e).__name__}")
                    try:
                        row.append(parse_rational(e, laplace, table, allow_new=declared is None, where=where))
                    except ParseError:
                        raise
                out.append(row)
            return out

        Gm = parse_matrix(G, "G")
        Gdm = None if Gd is None else parse_matrix(Gd, "Gd")
        return cls(Gm, inputs=inputs, outputs=outputs, s=table[laplace], Gd=Gdm, disturbances=disturbances,
                   params=params, name=name, description=description, meta=meta, options=options)

    @classmethod
    def from_control(
        cls,
        sys: Any,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        name: str = "model",
        tol: float | None = DEFAULT_TOL,
        discrete: str | None = None,
    ) -> TransferMatrixModel:
        """Build a model from a python-control ``TransferFunction`` or ``StateSpace``, keeping the signal names and
        the system's name (python-control's default names ``u[0]`` are not identifiers: those become ``u1`` ...).

        A ``StateSpace`` is converted exactly through :meth:`from_statespace` (floats become the rationals of their
        decimal representation); no round-off enters.  A ``TransferFunction``'s coefficients may carry round-off
        (from ``ss2tf``, say): with *tol* (relative, default ``1e-9``) tiny coefficients are dropped, poles and zeros
        closer than ``sqrt(tol)`` cancel and shared poles are made equal (:mod:`fdi_symbolic.roundoff`) before the
        entries become exact; ``tol=None`` takes the coefficients as they are.  ``options.mcmillan_degree`` records
        the system's order (the numerical McMillan degree of a transfer function, the state dimension of a state
        space): a residual of higher order gives a ``StructureWarning``.

        A **discrete-time** system (``dt > 0``) is refused unless ``discrete="tustin"``: the design's stability and
        properness tests and the realization are continuous-time, so the model becomes its exact continuous-time
        Tustin equivalent ``G(s) = Gd((2 + s Ts)/(2 - s Ts))``, and ``options.codegen`` holds ``Ts = dt`` and
        ``method = "tustin"``: realized that way, the filter acts on the discrete plant exactly.  A pole at
        ``z = -1`` has no such equivalent and is refused.

        Examples
        --------
        >>> import control
        >>> m = TransferMatrixModel.from_control(control.tf([2], [1, 3]))
        >>> m.G[0, 0]
        2/(s + 3)
        """
        import control
        import numpy as np

        if not isinstance(sys, (control.StateSpace, control.TransferFunction)):
            raise ModelError(f"expected a control.TransferFunction or control.StateSpace, got {type(sys).__name__}")
        if discrete not in (None, "tustin"):
            raise ModelError(f"discrete must be None or 'tustin', got {discrete!r}")
        if sys.dt not in (0, None) and sys.dt is not False:
            if discrete is None:
                raise ModelError(
                    f"the system is discrete-time (dt={sys.dt}): the design's stability and properness tests and the "
                    "realization are continuous-time; pass discrete='tustin' to design on its exact continuous-time "
                    "Tustin equivalent (realized with the same Ts by Tustin, the filter acts on the discrete plant "
                    "exactly), or give the continuous-time model")
            if sys.dt is True or not (isinstance(sys.dt, (int, float)) and math.isfinite(sys.dt) and sys.dt > 0):
                raise ModelError(f"dt={sys.dt!r}: a discrete-time system needs its sample time in seconds")
            labels = dict(inputs=sys.input_labels, outputs=sys.output_labels, name=getattr(sys, "name", None))
            as_z = (control.ss(sys.A, sys.B, sys.C, sys.D, **labels) if isinstance(sys, control.StateSpace)
                    else control.tf(sys.num, sys.den, **labels))       # the same system, its variable read as z
            return cls._from_tustin(cls.from_control(as_z, inputs, outputs, name, tol), float(sys.dt), tol)
        if isinstance(sys, control.StateSpace):
            # exactly through the state space (floating-point ss2tf turns round-off into structure)
            labels_ok = all(is_identifier(x) for x in (*sys.input_labels, *sys.output_labels))
            sys_name = getattr(sys, "name", "") or ""
            model = cls.from_statespace(
                np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float), np.asarray(sys.C, dtype=float),
                np.asarray(sys.D, dtype=float),
                inputs=inputs if inputs is not None else (list(sys.input_labels) if labels_ok else None),
                outputs=outputs if outputs is not None else (list(sys.output_labels) if labels_ok else None),
                name=name if name != "model" or not is_identifier(sys_name) else sys_name)
            model.options = replace(model.options, mcmillan_degree=int(sys.nstates))
            return model
        s = sp.Symbol("s")
        entries = _tf_coefficients(sys)
        rows = _exact_entries(entries, tol, s)
        labels_ok = all(is_identifier(x) for x in (*sys.input_labels, *sys.output_labels))
        in_names = inputs if inputs is not None else (list(sys.input_labels) if labels_ok else None)
        out_names = outputs if outputs is not None else (list(sys.output_labels) if labels_ok else None)
        sys_name = getattr(sys, "name", "") or ""
        model = cls(rows, inputs=in_names, outputs=out_names, s=s,
                    name=name if name != "model" or not is_identifier(sys_name) else sys_name)
        model.options = replace(model.options, mcmillan_degree=mcmillan_degree(entries))
        return model

    @classmethod
    def _from_tustin(cls, zmodel: TransferMatrixModel, Ts: float, tol: float | None) -> TransferMatrixModel:
        """The continuous-time Tustin equivalent of a model whose variable stands for ``z`` (its float coefficients,
        from c2d, cleaned of round-off with *tol* first: a (z + 1) factor must stay one)."""
        import numpy as np

        s, T = zmodel.s, sp.Rational(repr(Ts))
        Gz = zmodel.G
        if tol is not None:
            entries = [[tuple(np.array([float(c) for c in sp.Poly(x, s).all_coeffs()])
                              for x in sp.fraction(sp.cancel(zmodel.G[i, j]))) for j in range(zmodel.nu)]
                       for i in range(zmodel.ny)]
            cleaned = clean_transfer_matrix(entries, tol)
            Gz = sp.Matrix(zmodel.ny, zmodel.nu, [0 if e is None else _exact_poly(e[0], s) / _exact_poly(e[1], s)
                                                  for row in cleaned for e in row])
        G = []
        for i in range(zmodel.ny):
            row = []
            for j in range(zmodel.nu):
                e = sp.cancel(Gz[i, j].subs(s, (2 + s * T) / (2 - s * T)))
                num, den = sp.fraction(e)
                if e != 0 and sp.Poly(num, s).degree() > sp.Poly(den, s).degree():
                    raise ModelError(f"G[{i},{j}] has a pole at z = -1 (the Nyquist frequency): it has no "
                                     "continuous-time Tustin equivalent")
                row.append(e)
            G.append(row)
        model = cls(G, inputs=zmodel.inputs, outputs=zmodel.outputs, s=s, name=zmodel.name)
        model.options = replace(zmodel.options, codegen=CodegenOptions(True, Ts=Ts, method="tustin"), discrete_Ts=Ts)
        return model

    @classmethod
    def from_statespace(
        cls,
        A: Any,
        B: Any,
        C: Any,
        D: Any = None,
        E: Any = None,
        Bd: Any = None,
        Dd: Any = None,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        disturbances: Sequence[str] | None = None,
        params: Mapping[str, float] | None = None,
        name: str = "model",
        s: sp.Symbol | None = None,
    ) -> TransferMatrixModel:
        """A model from a (descriptor) state space ``E x' = A x + B u + Bd d``, ``y = C x + D u + Dd d``, exactly.

        ``G(s) = C (s E - A)^-1 B + D`` (and ``Gd`` from ``Bd``, ``Dd``) is computed in exact arithmetic: integer,
        rational and symbolic entries stay exact, floats become the rationals of their decimal representation.
        ``E`` defaults to the identity; a singular ``E`` (a descriptor system) is allowed as long as the pencil
        ``s E - A`` is regular and the resulting ``G`` is proper.

        Examples
        --------
        >>> import sympy as sp
        >>> K, T = sp.symbols("K T", positive=True)
        >>> TransferMatrixModel.from_statespace([[-1 / T]], [[K / T]], [[1], [2]]).G.T
        Matrix([[K/(T*s + 1), 2*K/(T*s + 1)]])
        """
        mats = {}
        for key, M in (("A", A), ("B", B), ("C", C)):
            mats[key] = _exact_matrix(M, key)
        n = mats["A"].rows
        if mats["A"].cols != n:
            raise ModelError(f"A must be square, got {mats['A'].rows}x{mats['A'].cols}")
        if mats["B"].rows != n:
            raise ModelError(f"B has {mats['B'].rows} rows, expected {n} (one per state of A)")
        if mats["C"].cols != n:
            raise ModelError(f"C has {mats['C'].cols} columns, expected {n} (one per state of A)")
        p, m = mats["C"].rows, mats["B"].cols
        Dm = sp.zeros(p, m) if D is None else _exact_matrix(D, "D")
        if Dm.shape != (p, m):
            raise ModelError(f"D has shape {Dm.shape}, expected ({p}, {m}) (outputs x inputs)")
        Em = sp.eye(n) if E is None else _exact_matrix(E, "E")
        if Em.shape != (n, n):
            raise ModelError(f"E has shape {Em.shape}, expected ({n}, {n})")
        s = s if s is not None else sp.Symbol("s")
        pencil = s * Em - mats["A"]
        det = sp.expand(pencil.det(method="berkowitz"))
        if det == 0:
            raise ModelError("the pencil s E - A is singular for every s: the descriptor system has no unique solution")
        adj = pencil.adjugate(method="berkowitz")

        def transfer(Bm: sp.Matrix, Dx: sp.Matrix) -> list[list[sp.Expr]]:
            N = mats["C"] * adj * Bm
            return [[sp.cancel(N[i, j] / det + Dx[i, j]) for j in range(Bm.cols)] for i in range(p)]
        Gd = None
        if Bd is not None or Dd is not None:
            Bdm = _exact_matrix(Bd, "Bd") if Bd is not None else None
            nd = Bdm.cols if Bdm is not None else _exact_matrix(Dd, "Dd").cols
            Bdm = Bdm if Bdm is not None else sp.zeros(n, nd)
            Ddm = _exact_matrix(Dd, "Dd") if Dd is not None else sp.zeros(p, nd)
            if Bdm.rows != n or Ddm.shape != (p, Bdm.cols):
                raise ModelError(f"Bd must be {n} x nd and Dd {p} x nd, got {Bdm.shape} and {Ddm.shape}")
            Gd = transfer(Bdm, Ddm)
        return cls(transfer(mats["B"], Dm), inputs=inputs, outputs=outputs, s=s, Gd=Gd, disturbances=disturbances,
                   params=params, name=name)

    @classmethod
    def from_file(cls, path: str | Path) -> TransferMatrixModel:
        """Read a TOML model file (see ``models/servo.toml`` and the model-file guide, docs/guide/modelfiles.md).

        Examples
        --------
        >>> m = TransferMatrixModel.from_file("models/servo.toml")
        >>> m.name, m.outputs
        ('servo', ('y1', 'y2'))
        """
        return cls._from_contents(read_model_file(path), str(path))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "model") -> TransferMatrixModel:
        """Build a model from the parsed contents of a model file (checked by :mod:`fdi_symbolic.modelfile`)."""
        return cls._from_contents(read_model_data(data, where), where)

    @classmethod
    def _from_contents(cls, f: ModelFileContents, where: str) -> TransferMatrixModel:
        """The model of a checked model file: the transfer matrices parsed, the signals' ranges and the declared
        uncertainty set; a model error names the file (*where*)."""
        try:
            model = cls.from_strings(
                f.G, inputs=f.inputs, outputs=f.outputs, laplace=f.laplace, Gd=f.Gd, disturbances=f.disturbances,
                positive=f.positive, params=f.nominal, parameters=f.parameters, name=f.name,
                description=f.description, options=f.options,
            )
            op = f.options.runtime.operating_point or {}
            unknown = [k for k in op if k not in (*model.outputs, *model.inputs)]
            if unknown:
                raise ModelError(f"[runtime] operating_point names unknown signals {unknown}; the signals are "
                                 f"{[*model.outputs, *model.inputs]}")
            model.set_signal_ranges(f.signal_ranges)
            model.declare_uncertainty(parameters=f.bounds, noise=f.noise, input_offsets=f.input_offsets)
            model.declare_sensor_aliases(f.sensor_aliases)
        except ModelError as exc:
            raise type(exc)(f"{where}: {exc}") from None
        return model

    # ------------------------------------------------------------------- queries
    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nu)``."""
        return tuple(self.G.shape)  # type: ignore[return-value]

    @property
    def sample_time(self) -> float | None:
        """The monitor's sample time: the model file's ``[runtime] Ts``, else its ``[codegen] Ts``, else None.

        Examples
        --------
        >>> TransferMatrixModel.from_file("models/servo.toml").sample_time
        0.001
        """
        for table in (self.options.runtime, self.options.codegen):
            if table.Ts is not None:
                return float(table.Ts)
        return None

    @property
    def mask(self) -> float | None:
        """Seconds from the start during which the monitor raises no flag (``[runtime] mask``), or None.

        Examples
        --------
        >>> TransferMatrixModel.from_file("models/servo.toml").mask
        3.0
        """
        m = self.options.runtime.mask
        return None if m is None else float(m)

    @property
    def input_sampling(self) -> str:
        """How the plant's inputs act between samples (``[runtime] inputs``): ``"hold"`` (a sampled controller holds
        them, the default, as :func:`~fdi_symbolic.plant.simulate_model` simulates) or ``"tustin"`` (the plant behaves
        as its Tustin discretization).  The model-error bounds follow it (``plant="zoh"`` or ``"tustin"``).

        Examples
        --------
        >>> TransferMatrixModel.from_file("models/wind_turbine.toml").input_sampling
        'hold'
        """
        return self.options.runtime.inputs or "hold"

    @property
    def operating_point(self) -> dict[str, float]:
        """The values the linear model is taken about (``[runtime] operating_point``), subtracted from the measured
        signals before filtering: e.g. the PWM that balances the servo's Coulomb friction.

        Examples
        --------
        >>> TransferMatrixModel.from_file("models/servo.toml").operating_point
        {'u': 0.00426}
        """
        return {k: float(v) for k, v in (self.options.runtime.operating_point or {}).items()}

    @property
    def units(self) -> dict[str, str]:
        """The units of the signals the model file declares (``[signals.NAME] unit``), by signal name.

        Examples
        --------
        >>> TransferMatrixModel.from_file("models/three_tank.toml").units["h1"]
        'm'
        """
        return dict(self.options.signal_units or {})

    @property
    def meta(self) -> Mapping[str, Any]:
        """A read-only view of :attr:`options` in the older dict form (``meta["codegen"]["Ts"]``, the tables the
        model file declares with the keys it gives, ``meta["mcmillan_degree"]`` ...); the package reads
        :attr:`options`.  Assigning a whole mapping sets the options from it.

        Examples
        --------
        >>> dict(TransferMatrixModel.from_file("models/servo.toml").meta["codegen"])
        {'Ts': 0.001, 'method': 'tustin'}
        """
        return self.options.as_meta()

    @meta.setter
    def meta(self, value: Mapping[str, Any]) -> None:
        self.options = ModelOptions.from_meta(value)

    @property
    def ny(self) -> int:
        return self.G.shape[0]

    @property
    def nu(self) -> int:
        return self.G.shape[1]

    @property
    def nd(self) -> int:
        return self.Gd.shape[1]

    def design_options(self) -> dict[str, Any]:
        """The keyword arguments of :func:`~fdi_symbolic.design.design_structured_residuals` for this model's design,
        as the CLI's ``design`` and ``codegen`` use them: ``normalize``, ``poles`` and ``scaling`` always, with their
        effective values (the ``[design]`` table's, else the defaults: ``None``, ``None`` for the plant's slowest
        stable pole, ``"dc"``, or ``None`` with ``normalize = "paper"``), and ``faults``, ``extra_faults`` (from
        ``process_faults``) and ``structure`` where the table gives them (blind sets given as lists become sets).

        Examples
        --------
        >>> TransferMatrixModel.from_file("models/servo.toml").design_options()
        {'normalize': 'paper', 'poles': None, 'scaling': None}
        >>> TransferMatrixModel.from_file("models/three_tank.toml").design_options()
        {'normalize': None, 'poles': None, 'scaling': 'dc'}
        """
        cfg = self.options.design
        normalize = None if cfg.normalize in (None, "none") else cfg.normalize
        out: dict[str, Any] = {"normalize": normalize, "poles": cfg.poles}
        if cfg.scaling is not None:
            out["scaling"] = None if cfg.scaling == "none" else cfg.scaling
        else:
            out["scaling"] = None if normalize == "paper" else "dc"
        if cfg.faults is not None:
            out["faults"] = list(cfg.faults)
        if cfg.process_faults is not None:
            out["extra_faults"] = {k: [str(e) for e in v] for k, v in cfg.process_faults.items()}
        if cfg.structure is not None:
            st = cfg.structure
            if isinstance(st, list) and st and isinstance(st[0], list) and (not st[0] or isinstance(st[0][0], str)):
                st = [set(r) for r in st]
            out["structure"] = st
        return out

    def parameter(self, name: str) -> sp.Symbol:
        """The parameter symbol called *name* (``ModelError`` when unknown)."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise ModelError(f"unknown parameter {name!r}; the model's parameters are {[p.name for p in self.parameters]}")

    def substitute(self, params: Mapping[str, float] | None = None, *, rest: str = "symbolic") -> TransferMatrixModel:
        """A copy with the values of *params* substituted; the other parameters stay symbolic (with their nominal
        values and bounds), so ``m.substitute({"m": 1500.0})`` keeps every parameter but ``m``.

        Parameters
        ----------
        params : mapping name -> value, optional
            The values to substitute.  ``None`` (the default): every parameter at its nominal value (a numeric copy).
        rest : {"symbolic", "nominal"}
            What happens to the parameters *params* does not name: ``"symbolic"`` (the default) keeps them,
            ``"nominal"`` substitutes their nominal values as well.

        Examples
        --------
        >>> m = TransferMatrixModel.from_strings([["K/(T*s + 1)"]], params={"K": 2, "T": 0.5})
        >>> m.substitute().G[0, 0]
        4/(s + 2)
        >>> m.substitute({"K": 3}).G[0, 0], m.substitute({"K": 3}, rest="nominal").G[0, 0]
        (3/(T*s + 1), 6/(s + 2))
        """
        if rest not in ("symbolic", "nominal"):
            raise ModelError(f"rest must be 'symbolic' or 'nominal', got {rest!r}")
        values = dict(self.nominal) if params is None or rest == "nominal" else {}
        values.update(self.validate_params({} if params is None else params))
        sub = {self.parameter(k): _to_rational_number(v, k) for k, v in values.items()}
        G = self.G.subs(sub)
        Gd = self.Gd.subs(sub) if self.nd else None
        kept = {k: v for k, v in self.nominal.items() if k not in values}
        out = TransferMatrixModel(G.applyfunc(sp.cancel), self.inputs, self.outputs, self.s,
                                  None if Gd is None else Gd.applyfunc(sp.cancel), self.disturbances,
                                  kept, self.name, self.description, options=self.options)
        out.signal_ranges = dict(self.signal_ranges)
        out.parameter_bounds = {k: v for k, v in self.parameter_bounds.items() if k not in values}
        out.noise, out.input_offsets = dict(self.noise), dict(self.input_offsets)
        out.sensor_aliases = dict(self.sensor_aliases)
        return out

    def __repr__(self) -> str:
        return (f"TransferMatrixModel(name={self.name!r}, ny={self.ny}, nu={self.nu}, nd={self.nd}, "
                f"inputs={list(self.inputs)}, outputs={list(self.outputs)}, "
                f"parameters={[p.name for p in self.parameters]})")

    def _repr_latex_(self) -> str:
        lhs = sp.latex(sp.Matrix([sp.Symbol(o) for o in self.outputs]))
        rhs = sp.latex(sp.Matrix(self.G)) + sp.latex(sp.Matrix([sp.Symbol(i) for i in self.inputs]))
        if self.nd:
            rhs += " + " + sp.latex(sp.Matrix(self.Gd)) + sp.latex(sp.Matrix([sp.Symbol(d) for d in self.disturbances]))
        return f"$${lhs} = {rhs}$$"
