"""The Python emitter: a standalone module ``<name>.py`` with ``ResidualFilter`` (standard library only; numpy
float32 in single precision, bit for bit the C code's arithmetic).

Owns: Python source text of a residual filter.  May import: :mod:`fdi_symbolic.errors`, :mod:`fdi_symbolic.realize`
and the codegen modules ``precision``, ``names`` and ``structure``.
"""

from __future__ import annotations

import ast

import numpy as np

from ..errors import CodegenError
from ..realize import DiscreteResidualFilter
from .names import _identifiers, _num, safe_name
from .precision import delta_form
from .structure import (
    _check_filter,
    _check_form,
    _coefficient_grid,
    _declared_bounds,
    _positive_indices,
    _stability_factors,
    operating_point,
    pole_rule,
)

__all__ = ["python_source"]


def _py_affine(M, N, xs: list[str], zs: list[str], single: bool = False) -> list[str]:
    """Python source of ``M x + N z`` over the terms of :func:`~fdi_symbolic.realize.affine_terms`, in the C code's
    order; entries are floats or coefficient names (*single*: constants as numpy float32 and equal and opposite
    input coefficients grouped, as the single-precision C computes them, so the arithmetic is bit for bit the same)."""
    from ..realize import affine_terms

    out = []
    for terms in affine_terms(M, N, single):
        parts = []
        for c, members in terms:
            v = ""
            for k, (sign, kind, j) in enumerate(members):
                name = xs[j] if kind == "x" else zs[j]
                v = (name if sign > 0 else f"-{name}") if k == 0 else v + (f" + {name}" if sign > 0 else f" - {name}")
            if len(members) > 1:
                v = f"({v})"
            if isinstance(c, str):
                parts.append(f"{c} * {v}")
            else:
                lit = f"F({str(np.float32(c))})" if single else _num(c)
                parts.append(v if c == 1.0 else f"{lit} * {v}")
        out.append(" + ".join(parts) if parts else ("F(0.0)" if single else "0.0"))
    return out


_PY_INIT_BAKED = '''        if params is not None:
            unknown = set(params) - set(PARAMS)
            if unknown:
                raise ValueError(f"unknown parameters {sorted(unknown)}; this filter's parameters are {sorted(PARAMS)}")
            changed = [k for k, v in params.items() if float(v) != PARAMS[k]]
            if changed:
                raise ValueError(f"parameters {changed} are baked into this filter; regenerate it for new values")
        self.c = ()
        self.params = dict(PARAMS)
'''


_PY_INIT_RUNTIME = '''        values = dict(PARAMS)
        if params is not None:
            unknown = set(params) - set(PARAMETERS)
            if unknown:
                raise ValueError(f"unknown parameters {sorted(unknown)}; this filter's parameters are {list(PARAMETERS)}")
            values.update({k: float(v) for k, v in params.items()})
        self.c = _checked(values)
        self.params = values
        self._key, self._kc = tuple(values[k] for k in PARAMETERS), self.c
'''


_PY_CHECKED = '''

def _checked(values):
    """The coefficients for the parameter values *values* (a dict over PARAMETERS), checked: finite, positive
    where declared, a stable filter (ValueError otherwise)."""
    missing = [k for k in PARAMETERS if k not in values]
    if missing:
        raise ValueError(f"parameters {missing} have no values: pass them in params")
    bad = [k for k in PARAMETERS if not isfinite(values[k])]
    if bad:
        raise ValueError(f"parameters {bad} are not finite: {values}")
    bad = [k for k in POSITIVE if not values[k] > 0]
    if bad:
        raise ValueError(f"parameters {bad} are declared positive in the model: got {values}")
    p = [values[k] for k in PARAMETERS]
    try:
        c = coefficients(*p)
        factors = stability_factors(*p)
    except (ZeroDivisionError, OverflowError):
        raise ValueError(f"the filter is undefined for the parameters {values}") from None
    if not all(isfinite(v) for v in c + tuple(a for f in factors for a in f)):
        raise ValueError(f"the filter is undefined for the parameters {values}")
    if not all(schur_stable(f) for f in factors):
        raise ValueError(f"the filter is unstable for the parameters {values} (a pole on or outside the unit circle)")
    return c
'''


_PY_AT = '''    def _at(self, p):
        """The checked coefficients for one sample's parameters p (the last ones are remembered)."""
        if isinstance(p, dict):
            unknown = set(p) - set(PARAMETERS)
            if unknown:
                raise ValueError(f"unknown parameters {sorted(unknown)}; this filter's parameters are {list(PARAMETERS)}")
            values = dict(self.params)
            values.update({k: _number(v, "p") for k, v in p.items()})
        else:
            if isinstance(p, (str, bytes, bytearray, set, frozenset)) or not hasattr(p, "__len__") or len(p) != NP:
                raise ValueError(f"p must hold {NP} numbers {list(PARAMETERS)} (or be a mapping name -> value)")
            values = dict(zip(PARAMETERS, (_number(v, "p") for v in p)))
        key = tuple(values[k] for k in PARAMETERS)
        if key != self._key:
            self._kc = _checked(values)
            self._key = key
        return self._kc

    def _schedule(self, P, n):
        """The checked coefficients of every row of P (n rows), before any state changes."""
        rows = P.tolist() if hasattr(P, "tolist") else list(P)
        if len(rows) != n:
            raise ValueError(f"P must have one row of parameters per row of Z ({n}), got {len(rows)}")
        return [self._at(p) for p in rows]

'''


_PY_SCHUR = '''

def schur_stable(a):
    """True when every root of z^n + a[0] z^(n-1) + ... + a[n-1] lies strictly inside the unit circle
    (Schur-Cohn-Jury step-down recursion)."""
    b = [1.0, *a]
    for m in range(len(a), 0, -1):
        k = b[m] / b[0]
        if not abs(k) < 1.0:
            return False
        c = [b[i] - k * b[m - i] for i in range(m)]
        b = [v / c[0] for v in c]
    return True
'''


_PY_SAMPLES = '''


def _number(v, what):
    """A sample value as a float: real numbers only (int, float, numpy numbers; not bool, str, None ...)."""
    if isinstance(v, bool) or not isinstance(v, Real):
        raise TypeError(f"{what} must hold {NZ} real numbers {list(INPUTS)}, got {type(v).__name__} {v!r}")
    return float(v)


def _sample(z, what):
    """The NZ values of one sample z: a list, tuple or 1-D array of real numbers (not a str, set or dict)."""
    if isinstance(z, (str, bytes, bytearray, set, frozenset, dict)) or not hasattr(z, "__len__") \\
            or not hasattr(z, "__getitem__"):
        raise TypeError(f"{what} must be a sequence of {NZ} numbers {list(INPUTS)}, got {type(z).__name__}")
    if len(z) != NZ:
        raise ValueError(f"{what} must have {NZ} values {list(INPUTS)}, got {len(z)}")
    return [v if type(v) is float else _number(v, what) for v in z]


def _rows(Z):
    """The rows of a record Z (N x NZ): a numeric 2-D array, or a sequence of samples (each checked by _sample)."""
    kind = getattr(getattr(Z, "dtype", None), "kind", None)
    if kind in ("f", "i", "u") and hasattr(Z, "tolist"):
        if len(Z.shape) != 2 or Z.shape[1] != NZ:
            raise ValueError(f"Z must have shape (N, {NZ}) (columns {list(INPUTS)}), got {tuple(Z.shape)}")
        return Z.tolist()
    if isinstance(Z, (str, bytes, bytearray, set, frozenset, dict)) or not hasattr(Z, "__iter__"):
        raise TypeError(f"Z must be an N x {NZ} array or a sequence of samples, got {type(Z).__name__}")
    rows = Z.tolist() if hasattr(Z, "tolist") else Z
    if type(rows) is list and {type(r) for r in rows} <= {list, tuple} and {len(r) for r in rows} <= {NZ} \\
            and {type(v) for r in rows for v in r} <= {float}:
        return rows                          # rows of plain floats: checked in one pass, no per-row message
    return [_sample(row, f"row {k} of Z") for k, row in enumerate(rows)]'''


def _py_coefficients_fn(filt: DiscreteResidualFilter) -> tuple[tuple, list[str], str]:
    """For a filter with runtime parameters: (A, B, C, D with coefficient names ``c<k>`` at the non-zero entries,
    those names, the module's ``coefficients``, ``stability_factors``, ``POSITIVE``, Schur test and ``_checked``)."""
    import sympy as sp

    pnames = list(filt.runtime_parameters)
    entries = filt.coefficient_entries()
    g = _coefficient_grid(filt, lambda k: f"c{k}")
    symmats = dict(zip("ABCD", filt.symbolic))
    ident = _identifiers(pnames, [f"c{k}" for k in range(len(entries))] + ["a"])
    rename = {sym: sp.Symbol(ident[sym.name]) for M in filt.symbolic for sym in M.free_symbols}

    def code(e) -> str:
        return sp.pycode(sp.sympify(e).xreplace(rename))
    exprs = [code(symmats[m][i, j]) for m, i, j in entries]
    cnames = [f"c{k}" for k in range(len(entries))]
    comma = "," if len(exprs) == 1 else ""
    args = ", ".join(ident[n] for n in pnames)
    factors = _stability_factors(filt)
    cp = ["(" + "".join(code(a) + ", " for a in f) + ")" for f in factors]
    coeff_fn = (f"\n\n\ndef coefficients({args}):\n"
                f'    """The non-zero coefficients of [A B; C D] for these parameter values (in PARAMETERS order)."""\n'
                f"    return ({', '.join(exprs)}{comma})\n"
                f"\n\ndef stability_factors({args}):\n"
                f'    """The parameter-dependent square-free factors of det(zI - A), monic: (a0, a1, ...) for\n'
                f'    z^n + a0 z^(n-1) + ... (factors without parameters were checked when the code was generated)."""\n'
                f"    return ({', '.join(cp)}{',' if len(cp) == 1 else ''})\n"
                f"\n\nPOSITIVE = {tuple(pnames[k] for k in _positive_indices(filt))!r}\n"
                + _PY_SCHUR + _PY_CHECKED)
    return (g["A"], g["B"], g["C"], g["D"]), cnames, coeff_fn


def _py_state_update(xs: list[str], xexpr: list[str], form: str, indent: str) -> str:
    """The Python lines that store the new state (in the compensated form x + d with Kahan's carries e<i>)."""
    nx = len(xs)
    if not nx:
        return ""
    if form != "compensated":
        return f"{indent}{', '.join(xs)}{',' if nx == 1 else ''} = {', '.join(xexpr)}{',' if nx == 1 else ''}\n"
    ds = [f"d{i}" for i in range(nx)]
    out = f"{indent}{', '.join(ds)}{',' if nx == 1 else ''} = {', '.join(xexpr)}{',' if nx == 1 else ''}\n"
    for i in range(nx):
        out += f"{indent}y = d{i} - e{i}; s = x{i} + y; e{i} = (s - x{i}) - y; x{i} = s\n"
    return out


def _py_schedule(cnames: list[str], runtime: bool) -> dict[str, str]:
    """The pieces of ``step`` and ``run`` that load the coefficients: fixed (``self.c``), or with runtime parameters
    also those of one sample (``p``) or of every row (``P``)."""
    cload = f"        {', '.join(cnames)}{',' if len(cnames) == 1 else ''} = self.c\n" if cnames else ""
    if not runtime:
        return {"at_fn": "", "p_arg": "", "P_arg": "", "p_doc": "", "P_doc": "", "c_row": "", "cload_step": "",
                "cload_run": cload, "row_var": "row in rows"}
    ct = f"{', '.join(cnames)}{',' if len(cnames) == 1 else ''}"
    return {
        "at_fn": _PY_AT,
        "p_arg": ", p=None", "P_arg": ", P=None",
        "p_doc": ("\n\n        p: this sample's parameters (NP values in PARAMETERS order, or a mapping name -> value; the "
                  "others\n        as constructed), as the C code's _step(x, z, p, r); None: those given at construction."),
        "P_doc": ("\n\n        P: the parameters of each sample (N rows of NP values in PARAMETERS order), all checked "
                  "first; None: those\n        given at construction."),
        "cload_step": f"        {ct} = self.c if p is None else self._at(p)\n",
        "cload_run": "        coeffs = [self.c] * len(rows) if P is None else self._schedule(P, len(rows))\n",
        "row_var": "row, cs in zip(rows, coeffs)",
        "c_row": f"            {ct} = cs\n",
    }


def _py_precision(single: bool) -> tuple[str, str, str, str, str]:
    """(the module docstring's line on precision, its imports, how a sample value is converted, the zero, the dtype of
    run()'s numpy result) of a precision."""
    if single:
        prec = ("Single precision: every value is a numpy float32 and every operation that of the generated C, in "
                "its order,\nso the results are those of the C code bit for bit (this module needs numpy).\n")
        imports = "from math import isfinite, nan\nfrom numbers import Real\n\nfrom numpy import float32 as F\n"
        return prec, imports, "F(v)", "F(0.0)", "numpy.float32"
    prec = "Needs only the standard library; numpy arrays are accepted by run() and returned as numpy arrays.\n"
    return prec, "from math import isfinite, nan\nfrom numbers import Real\n", "float(v)", "0.0", "float"


def _with_exports(source: str) -> str:
    """*source* (a generated module) with its ``__all__`` listing every public name it defines at the top level
    (classes, functions, constants): the names already listed first, then the others in the order of definition."""
    tree = ast.parse(source)
    names, node_all = [], None
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            names.append(node.name)
        elif isinstance(node, ast.Assign):
            for t in node.targets:
                if isinstance(t, ast.Name):
                    names.append(t.id)
                    if t.id == "__all__":
                        node_all = node
    if node_all is None:  # pragma: no cover - the template has one
        raise CodegenError("internal: the generated module has no __all__")
    listed = list(ast.literal_eval(node_all.value))
    listed += [n for n in names if not n.startswith("_") and n not in listed]
    lines, row = [], "__all__ = ["
    for k, n in enumerate(listed):
        item = f'"{n}"' + ("]" if k == len(listed) - 1 else ",")
        if len(row) + 1 + len(item) > 117 and row.strip():
            lines.append(row)
            row = "           " + item
        else:
            row += ("" if row.endswith("[") else " ") + item
    lines.append(row)
    text = source.split("\n")
    text[node_all.lineno - 1: node_all.end_lineno] = lines
    return "\n".join(text)


def python_source(filt: DiscreteResidualFilter, name: str, precision: str = "double", form: str | None = None,
                  ranges: bool = True) -> str:
    """A standalone Python module (standard library only) with ``ResidualFilter``.

    In single precision it emulates the generated C exactly: every value is a numpy ``float32`` and every operation
    is the C code's, in its order (the module then needs numpy).  Where the model declares signal ranges (and
    *ranges*), a sample outside them is skipped as :meth:`~fdi_symbolic.monitor.ResidualMonitor.step` skips it:
    NaN residuals, the state unchanged (the bounds in ``ZMIN``, ``ZMAX``: the ranges less ``Z0``).

    Parameters
    ----------
    filt : DiscreteResidualFilter
        The realized residual filter.
    name : str
        The module's name (a safe C and Python identifier), written into its text.
    precision : {"double", "single"}
        The arithmetic of the code (default double).
    form : {"direct", "delta", "compensated"}, optional
        The realization computed (default: compensated in single, direct in double precision).
    ranges : bool
        Check each sample against the model's declared signal ranges (default True; without declared ranges, or
        False, only that it is finite).

    Returns
    -------
    str
        The text of ``<name>.py``.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> "class ResidualFilter" in python_source(f, "servo")
    True
    """
    _check_filter(filt)
    name = safe_name(name)
    precision, form = _check_form(filt, precision, form)
    single = precision == "single"
    filt = filt if form == "direct" else delta_form(filt)
    nx, nz, nr = filt.nx, filt.nz, filt.nr
    runtime = bool(filt.runtime_parameters)
    xs = [f"x{i}" for i in range(nx)]
    zs = [f"z{i}" for i in range(nz)]
    pnames = list(filt.runtime_parameters)
    if runtime:
        (A, B, C, D), cnames, coeff_fn = _py_coefficients_fn(filt)
        init, pdoc = _PY_INIT_RUNTIME, f"Runtime parameters {pnames} (defaults in PARAMS)."
    else:
        A, B, C, D = (M.tolist() for M in (filt.A, filt.B, filt.C, filt.D))
        cnames, coeff_fn, init = [], "", _PY_INIT_BAKED
        pdoc = "Parameters baked in (PARAMS)."
    rexpr = _py_affine(C, D, xs, zs, single)
    xexpr = _py_affine(A, B, xs, zs, single)
    if form == "delta":
        xexpr = [f"{xs[i]} + ({e})" for i, e in enumerate(xexpr)]
    zt = ", ".join(zs) + ("," if nz == 1 else "")
    es = [f"e{i}" for i in range(nx)] if form == "compensated" else []      # Kahan's carries, after the states
    xt = ", ".join(xs + es) + ("," if nx + len(es) == 1 else "")
    bounds = _declared_bounds(filt) if ranges else None
    if bounds is None:
        fin, bload, zlim, zdoc, skip = " and ".join(f"isfinite({z})" for z in zs), "", "", "", "non-finite z"
    else:
        fin = " and ".join(f"lo[{j}] <= {z} <= hi[{j}]" for j, z in enumerate(zs))
        bload = "        lo, hi = ZMIN, ZMAX\n"
        wrap = (lambda v: f"tuple(F(v) for v in {tuple(v)!r})") if single else (lambda v: repr(tuple(v)))
        zlim = (f"ZMIN = {wrap(bounds[0])}  # the declared ranges less Z0: a z outside is skipped\n"
                f"ZMAX = {wrap(bounds[1])}\n")
        zdoc = ("A sample outside [ZMIN, ZMAX] (the model's declared [signals] ranges less Z0) or not finite is skipped, "
                "as\nResidualMonitor.step skips it: NaN residuals, the state unchanged.\n")
        skip = "a z outside [ZMIN, ZMAX] or not\n        finite (the sample skipped, as ResidualMonitor.step skips it)"
    rtuple = "(" + ", ".join(rexpr) + ("," if nr == 1 else "") + ")"
    xupd = _py_state_update(xs, xexpr, form, "            ")
    xupd_step = _py_state_update(xs, xexpr, form, "        ")
    xload = f"        {xt} = self.x\n" if nx else ""
    xstore = f"        self.x = [{', '.join(xs + es)}]\n" if nx else ""
    sched = _py_schedule(cnames, runtime)
    at_fn, p_arg, P_arg, p_doc, P_doc = sched["at_fn"], sched["p_arg"], sched["P_arg"], sched["p_doc"], sched["P_doc"]
    cload_step, cload_run, row_var, c_row = sched["cload_step"], sched["cload_run"], sched["row_var"], sched["c_row"]
    params = {k: float(v) for k, v in filt.params.items()}
    law = ("x[k+1] = x[k] + ((A - I) x[k] + B z[k]) (delta form)" if form == "delta" else "x[k+1] = A x[k] + B z[k]")
    prec, imports, conv, zero, rdtype = _py_precision(single)
    z0, z0_doc = operating_point(filt)
    return _with_exports(f'''"""Residual filter '{name}' generated by fdi-symbolic from model '{filt.name}'. Do not edit.

{law},  r[k] = C x[k] + D z[k],  Ts = {_num(filt.Ts)} s ({filt.method}).
z = {list(filt.inputs)}; r = {list(filt.residuals)}.
{z0_doc} (Z0 holds z0).
{pole_rule(filt)}.
{pdoc}
{prec}{zdoc}
>>> f = ResidualFilter()
>>> len(f.step([0.0] * NZ)) == NR
True
"""

{imports}
NX = {nx + len(es)}{"  # the states, then their carries (compensated summation)" if es else ""}
NZ = {nz}
NR = {nr}
{"NP = " + str(len(pnames)) + chr(10) if runtime else ""}TS = {_num(filt.Ts)}
METHOD = {filt.method!r}
INPUTS = {tuple(filt.inputs)!r}
Z0 = {tuple(z0)!r}  # the operating point: step() takes z - Z0
{zlim}RESIDUALS = {tuple(filt.residuals)!r}
PARAMETERS = {tuple(pnames)!r}
PARAMS = {params!r}
PRECISION = {precision!r}
FORM = {form!r}

__all__ = ["ResidualFilter", "NX", "NZ", "NR", "TS", "INPUTS", "Z0", "RESIDUALS", "PARAMETERS", "PARAMS"]{coeff_fn}{_PY_SAMPLES}


class ResidualFilter:
    """Streaming residuals: step(z) for one sample, run(Z) for a record (N x NZ), reset()."""

    def __init__(self, params=None):
{init}        self.reset()

    def reset(self):
        """Zero the filter state."""
        self.x = [{zero}] * NX

{at_fn}    def step(self, z{p_arg}):
        """Residuals of one sample z (NZ values); NaN residuals and an unchanged state for {skip}.{p_doc}"""
        {zt} = ({conv} for v in _sample(z, "z"))
{cload_step}{bload}        if not ({fin}):
            return [nan] * NR
{xload}        r = {rtuple}
{xupd_step}{xstore}        return list(r)

    def run(self, Z{P_arg}):
        """Residuals of a whole record Z (N x NZ, rows are samples); returns N x NR.{P_doc}"""
        rows = _rows(Z)
        out = []
        append = out.append
        bad = (nan,) * NR
{cload_run}{bload}{xload}        for {row_var}:
{c_row}            {zt} = ({conv} for v in row)
            if not ({fin}):
                append(bad)
                continue
            append({rtuple})
{xupd}{xstore}        if hasattr(Z, "tolist"):
            import numpy

            return numpy.array(out, dtype={rdtype}).reshape(len(out), NR)
        return [list(r) for r in out]
''')
