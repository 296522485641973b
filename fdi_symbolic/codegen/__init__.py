"""Code generation: C (through CasADi's CodeGenerator) and standalone Python residual filters.

:func:`emit` writes, into ``outdir``:

* ``<name>.c`` — the CasADi-generated step function plus a small wrapper:
  ``<name>_reset``, ``<name>_step`` and the batch loop ``<name>_run`` (C99, no heap, no mutable globals),
* ``<name>.h`` — the hand-readable header (sizes, parameter struct, functions),
* ``<name>.py`` — a standalone module (standard library only; numpy arrays are accepted and returned),
* ``manifest.json`` — model, parameters, Ts, method, residual equations, signature, content hashes.

Each file is written to a hidden temporary file in ``outdir`` and renamed over its target only when all of them
are complete (:func:`fdi_symbolic.files.write_files`): a failure leaves the previous output untouched and never a
half-written file, and any other file in ``outdir`` is left alone.

Examples
--------
>>> import tempfile, pathlib
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
>>> from fdi_symbolic.codegen import emit
>>> m = TransferMatrixModel.from_file("models/servo.toml")
>>> filt = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
>>> out = pathlib.Path(tempfile.mkdtemp()) / "servo"
>>> sorted(p.name for p in emit(filt, out, "servo"))
['manifest.json', 'servo.c', 'servo.h', 'servo.py']
"""

from __future__ import annotations

import functools
import hashlib
import json
import keyword
import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CodegenError
from .files import write_files
from .precision import check_precision, delta_form, float32_literal
from .realize import DiscreteResidualFilter

__all__ = ["emit", "generated_files", "c_source", "c_header", "python_source", "safe_name", "pole_rule", "LANGS",
           "CompiledFilter", "compile_filter"]

LANGS = ("c", "python")
_C_KEYWORDS = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum", "extern",
    "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return", "short", "signed",
    "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void", "volatile", "while", "main",
}
# C++ keywords too: the header is included from C++ (extern "C")
_CXX_KEYWORDS = {"alignas", "alignof", "and", "and_eq", "asm", "bitand", "bitor", "bool", "catch", "char16_t", "char32_t",
                 "char8_t", "class", "compl", "concept", "consteval", "constexpr", "constinit", "const_cast", "co_await",
                 "co_return", "co_yield", "decltype", "delete", "dynamic_cast", "explicit", "export", "false", "friend",
                 "mutable", "namespace", "new", "noexcept", "not", "not_eq", "nullptr", "operator", "or", "or_eq",
                 "private", "protected", "public", "reinterpret_cast", "requires", "static_assert", "static_cast",
                 "template", "this", "thread_local", "throw", "true", "try", "typeid", "typename", "typeof", "using",
                 "virtual", "wchar_t", "xor", "xor_eq"}
# object-like macros of the C headers the generated code includes (math.h, stddef.h, errno.h, limits.h, float.h ...)
_C_MACROS = {"NAN", "INFINITY", "HUGE_VAL", "HUGE_VALF", "HUGE_VALL", "NULL", "EOF", "MATH_ERRNO", "MATH_ERREXCEPT",
             "math_errhandling", "errno", "stdin", "stdout", "stderr", "assert", "offsetof", "I", "complex",
             "imaginary", "isfinite", "isnan", "isinf", "signbit", "fpclassify", "isnormal", "unix", "linux", "i386"}
_C_MACRO_PREFIX = re.compile(r"(FP_|M_|E[A-Z0-9]|INT|UINT|LONG|ULONG|LLONG|ULLONG|SHRT|USHRT|CHAR|SCHAR|UCHAR|DBL_|FLT_|"
                             r"LDBL_|SIZE_|PTRDIFF_|WCHAR_|SIG|CASADI|casadi)")
# C standard and common POSIX headers: a generated <name>.h must not shadow one of them
_C_HEADERS = {"assert", "complex", "ctype", "errno", "fenv", "float", "inttypes", "iso646", "limits", "locale", "math",
              "setjmp", "signal", "stdalign", "stdarg", "stdatomic", "stdbit", "stdbool", "stdckdint", "stddef",
              "stdint", "stdio", "stdlib", "stdnoreturn", "string", "tgmath", "threads", "time", "uchar", "wchar",
              "wctype", "unistd", "fcntl", "pthread", "dlfcn", "strings", "sched", "semaphore", "poll", "termios",
              "dirent", "glob", "libgen", "regex", "syslog", "utime", "alloca", "malloc", "memory", "features",
              "endian", "byteswap", "elf", "link", "casadi"}
_PY_KEYWORDS = {"False", "None", "True", "and", "as", "assert", "async", "await", "break", "class", "continue",
                "def", "del", "elif", "else", "except", "finally", "for", "from", "global", "if", "import", "in",
                "is", "lambda", "nonlocal", "not", "or", "pass", "raise", "return", "try", "while", "with", "yield"}


def safe_name(name: object) -> str:
    """Return *name* when it is a safe C and Python identifier, else raise :class:`CodegenError`.

    Examples
    --------
    >>> safe_name("servo")
    'servo'
    """
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,62}", name):
        raise CodegenError(f"name {name!r} is not a safe identifier: use letters, digits and '_', starting with a letter")
    if name in _C_KEYWORDS or name in _PY_KEYWORDS or name in _CXX_KEYWORDS or name.startswith("casadi"):
        raise CodegenError(f"name {name!r} is a reserved word in C, C++ or Python")
    if name.lower() in _C_HEADERS or name in sys.stdlib_module_names or name in _C_MACROS:
        raise CodegenError(f"name {name!r} would shadow the standard C header <{name}.h> or the Python module "
                           f"{name!r}: choose another name (e.g. {name}_fdi)")
    if name.lower() in _installed_modules():
        raise CodegenError(f"name {name!r} would shadow the installed Python package {name!r} (the generated {name}.py "
                           f"is imported by that name): choose another name (e.g. {name}_fdi)")
    return name


@functools.lru_cache(maxsize=1)
def _installed_modules() -> frozenset[str]:
    """Lower-case names of the top-level Python modules of the installed distributions (numpy, scipy, casadi,
    control, ...) and of the packages the generated code or this project import; compared without case, for
    case-insensitive file systems."""
    from importlib.metadata import packages_distributions

    try:
        names = set(packages_distributions())
    except (OSError, ValueError):         # pragma: no cover - unreadable package metadata
        names = set()
    return frozenset(n.lower() for n in names | {"fdi_symbolic", "numpy", "scipy", "casadi", "control", "sympy"})


def _identifiers(names: Iterable[str], taken: Iterable[str] = ()) -> dict[str, str]:
    """C and Python identifiers for parameter names: a name that is a keyword or macro in C, C++ or Python, or
    that a C header may define, gets a trailing ``_`` (repeated until unique).

    Examples
    --------
    >>> _identifiers(["K1", "int", "NAN", "lambda"])
    {'K1': 'K1', 'int': 'int_', 'NAN': 'NAN_', 'lambda': 'lambda_'}
    """
    used = set(taken)
    out = {}
    for n in names:
        ident = n
        reserved = (n in _C_KEYWORDS or n in _CXX_KEYWORDS or n in _PY_KEYWORDS or keyword.issoftkeyword(n)
                    or n in _C_MACROS or n.isupper() and len(n) > 2 and _C_MACRO_PREFIX.match(n) is not None
                    or n.startswith("casadi") or n in ("nan", "inf", "isfinite", "coefficients"))
        if reserved:
            ident = n + "_"
        while ident in used:
            ident += "_"
        used.add(ident)
        out[n] = ident
    return out


def _c_num(v: float, precision: str = "double") -> str:
    """A C literal (``f``-suffixed binary32 in single precision); NaN (a runtime parameter without a default) is
    ``NAN`` from <math.h>."""
    if precision == "single":
        return float32_literal(v)
    return "(double)NAN" if v != v else _num(v)      # NAN is a float: the cast keeps -Wdouble-promotion quiet


def _c_real(precision: str) -> tuple[str, str, str]:
    """(C type, literal suffix, math-function suffix) of a precision."""
    return ("float", "f", "f") if precision == "single" else ("double", "", "")


_F_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")
_KERNEL_SIG = re.compile(r"(int casadi_f\d+\(const casadi_real\*\* arg, casadi_real\*\* res, casadi_int\* iw, "
                         r"casadi_real\* w, int mem\) \{)\n")


def _tidy_casadi(code: str, precision: str) -> str:
    """CasADi's generated code made warning-free under ``-Wall -Wextra -Wconversion -Wdouble-promotion`` (the
    kernels' unused work arguments are cast to void) and, in single precision, with every floating constant of the
    kernels written as the nearest binary32 with an ``f`` suffix (no double arithmetic anywhere)."""
    code = _KERNEL_SIG.sub(lambda m: m.group(1) + "\n  (void)arg; (void)res; (void)iw; (void)w; (void)mem;\n", code)
    code = re.sub(r"(void \w+_release\(int mem\) \{)\n\}", r"\1\n  (void)mem;\n}", code)
    if precision == "single":
        lines = code.split("\n")
        for k, line in enumerate(lines):
            if re.match(r"\s+a\d+=", line):
                lines[k] = _F_LITERAL.sub(lambda m: float32_literal(float(m.group(1))), line)
        code = "\n".join(lines)
    return code


def _num(v: float) -> str:
    r = repr(float(v))
    return r if ("." in r or "e" in r or "n" in r) else r + ".0"


def _check_filter(filt: DiscreteResidualFilter) -> None:
    if not isinstance(filt, DiscreteResidualFilter):
        raise CodegenError(f"expected a DiscreteResidualFilter, got {type(filt).__name__}")
    if filt.runtime_parameters:
        return
    for what, M in (("A", filt.A), ("B", filt.B), ("C", filt.C), ("D", filt.D)):
        if not np.all(np.isfinite(M)):
            raise CodegenError(f"filter matrix {what} holds NaN or inf")


def _coefficients(filt: DiscreteResidualFilter):
    """Runtime-parameter filters: SX of the non-zero coefficients of [A B; C D] and of the characteristic
    polynomial of A (monic, highest power first, leading 1 left out), as functions of p."""
    import casadi as ca

    from .realize import sympy_to_sx

    p = ca.SX.sym("p", len(filt.runtime_parameters))
    table = {n: p[k] for k, n in enumerate(filt.runtime_parameters)}
    entries = filt.coefficient_entries()
    mats = dict(zip("ABCD", filt.symbolic))
    exprs = [sympy_to_sx(mats[m][i, j], table) for m, i, j in entries]
    factors = _stability_factors(filt)
    charpoly = [sympy_to_sx(a, table) for f in factors for a in f]
    return p, entries, exprs, charpoly, [len(f) for f in factors]


def _stability_factors(filt: DiscreteResidualFilter) -> list[list]:
    """The square-free factors of det(zI - A(p)) that depend on the parameters, each monic, as lists of sympy
    coefficients (highest power first, the leading 1 left out).

    A Schur test on the whole characteristic polynomial is ill-conditioned when poles repeat (a pole of multiplicity
    m moves by eps^(1/m) under rounding, across the unit circle for filters with poles near z = 1); on square-free
    factors it is not.  Factors without parameters are checked here, once.
    """
    import sympy as sp
    from sympy.polys.matrices import DomainMatrix

    filt = filt.__dict__.get("_direct", filt)        # the poles are those of the direct form's A
    A = filt.symbolic[0]
    if A.shape[0] == 0:
        return []
    dm = DomainMatrix.from_Matrix(sp.Matrix(A))
    z = sp.Dummy("z")
    poly = sp.Poly(sum(dm.domain.to_sympy(c) * z ** k for k, c in enumerate(reversed(dm.charpoly()))), z)
    out = []
    for f, _ in poly.sqf_list()[1]:
        coeffs = [sp.cancel(c / f.LC()) for c in f.all_coeffs()][1:]
        if all(c.is_number for c in coeffs):
            roots = np.roots([1.0, *[float(c) for c in coeffs]]) if coeffs else []
            if len(roots) and np.max(np.abs(roots)) >= 1:  # pragma: no cover - realize() refuses unstable filters
                raise CodegenError("the filter has a pole on or outside the unit circle for every parameter value")
            continue
        out.append(coeffs)
    return out


def _positive_indices(filt: DiscreteResidualFilter) -> list[int]:
    """Indices of the runtime parameters declared positive in the model."""
    if filt.design is None:
        return []
    return [k for k, n in enumerate(filt.runtime_parameters) if filt.design.model.parameter(n).is_positive]


def _coefficient_grid(filt: DiscreteResidualFilter, fill) -> dict[str, list[list]]:
    """A, B, C, D as nested lists with ``fill(k)`` at the k-th non-zero coefficient and 0 elsewhere."""
    grids = {m: [[0] * M.shape[1] for _ in range(M.shape[0])] for m, M in zip("ABCD", filt.symbolic)}
    for k, (m, i, j) in enumerate(filt.coefficient_entries()):
        grids[m][i][j] = fill(k)
    return grids


def _casadi_functions(filt: DiscreteResidualFilter, name: str, delta: bool = False, group: bool = False):
    """(step kernel, coefficient function or None); *delta*: the filter's A is A - I and the kernel computes
    x + (A x + B z); *group*: equal and opposite input coefficients share one product
    (:func:`~fdi_symbolic.realize.affine_terms`)."""
    import casadi as ca

    from .realize import _sx_affine

    if not filt.runtime_parameters:
        x, z = ca.SX.sym("x", filt.nx), ca.SX.sym("z", filt.nz)
        xn = _sx_affine(filt.A.tolist(), filt.B.tolist(), x, z, group)
        r = _sx_affine(filt.C.tolist(), filt.D.tolist(), x, z, group)
        step = ca.Function(f"{name}_casadi_step", [x, z], [x + xn if delta else xn, r], ["x", "z"], ["x_next", "r"])
        return step, None
    x = ca.SX.sym("x", filt.nx)
    z = ca.SX.sym("z", filt.nz)
    p, entries, exprs, charpoly, _ = _coefficients(filt)
    c = ca.SX.sym("c", len(entries))
    g = _coefficient_grid(filt, lambda k: c[k])
    xn = _sx_affine(g["A"], g["B"], x, z)
    step = ca.Function(f"{name}_casadi_step", [x, z, c],
                       [x + xn if delta else xn, _sx_affine(g["C"], g["D"], x, z)],
                       ["x", "z", "c"], ["x_next", "r"])
    coeffs = ca.Function(f"{name}_casadi_coeffs", [p], [ca.vertcat(*exprs) if exprs else ca.SX(0, 1),
                                                          ca.vertcat(*charpoly) if charpoly else ca.SX(0, 1)],
                         ["p"], ["c", "a"])
    return step, coeffs


_C_SCHUR = """/* 1 when every root of z^n + a[0] z^(n-1) + ... + a[n-1] lies strictly inside the unit circle (Schur-Cohn-Jury
 * step-down recursion), else 0.  Applied to each parameter-dependent square-free factor of det(zI - A). */
static int {name}_schur_stable(const double *a, int n)
{
    double b[{N}_NX + 1], c[{N}_NX + 1];
    int i, m;
    b[0] = 1.0;
    for (i = 1; i <= n; ++i) b[i] = a[i - 1];
    for (m = n; m >= 1; --m) {
        double k = b[m] / b[0];
        if (!(fabs(k) < 1.0)) return 0;
        for (i = 0; i < m; ++i) c[i] = b[i] - k * b[m - i];
        for (i = 0; i < m; ++i) b[i] = c[i] / c[0];
    }
    return 1;
}

"""


def c_source(filt: DiscreteResidualFilter, name: str, precision: str = "double", form: str | None = None) -> str:
    """The C translation unit: CasADi-generated kernels plus the wrapper functions of ``<name>.h``.

    *precision* ``"single"`` makes every array, constant and operation ``float`` (no double arithmetic; the
    ``casadi_real`` of CasADi's code is ``float``); *form* ``"delta"`` (the default in single precision) computes
    ``x + ((A - I) x + B z)``, ``"direct"`` (the default in double) ``A x + B z``
    (:mod:`fdi_symbolic.precision`).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> "long servo_run(" in c_source(f, "servo")
    True
    """
    import casadi as ca

    _check_filter(filt)
    name = safe_name(name)
    precision, form = _check_form(filt, precision, form)
    R, F, _ = _c_real(precision)
    N = name.upper()
    filt = filt if form == "direct" else delta_form(filt)
    step, coeffs = _casadi_functions(filt, name, delta=form == "delta", group=precision == "single")
    cg = ca.CodeGenerator(f"{name}_casadi", {"with_header": False, "casadi_real": R,
                                              "casadi_int": "long long int", "with_mem": False})
    cg.add(step)
    if coeffs is not None:
        cg.add(coeffs)
    casadi_code = _tidy_casadi(cg.dump(), precision)
    for k in range(2 if coeffs is not None else 1):
        kernel = f"static int casadi_f{k}("
        if casadi_code.count(kernel) != 1:  # pragma: no cover - guards against a CasADi format change
            raise CodegenError("unexpected CasADi code layout: cannot find the generated kernels")
        casadi_code = casadi_code.replace(kernel, f"{N}_INLINE_KERNEL int casadi_f{k}(")
    inline_kernel = (f"#if defined(__GNUC__) || defined(__clang__)\n#define {N}_INLINE_KERNEL static inline "
                     f"__attribute__((always_inline))\n#else\n#define {N}_INLINE_KERNEL static inline\n#endif\n")
    casadi_code = inline_kernel + casadi_code
    sz_w = max(int(step.sz_w()), int(coeffs.sz_w()) if coeffs is not None else 0)
    sz_iw = max(int(step.sz_iw()), int(coeffs.sz_iw()) if coeffs is not None else 0)
    # One NaN/inf test per sample, after the kernel: x - x is 0 for finite x and NaN for NaN or +-inf.  A
    # non-finite input reaches the new state through every non-zero column of B, so testing the new state covers
    # those inputs (and overflow); inputs that reach no state are tested directly.
    Bnz = filt.symbolic[1] if filt.runtime_parameters else filt.B
    reach = [any(Bnz[i, j] != 0 for i in range(filt.nx)) for j in range(filt.nz)]
    terms = [f"(xn[{i}] - xn[{i}])" for i in range(filt.nx)] + [f"(z[{j}] - z[{j}])" for j in range(filt.nz) if not reach[j]]
    finite = " + ".join(terms) or "0.0"
    if coeffs is None:
        c_arg, c_set, c_param = "", "", ""
        step_body = f"    (void)p;\n    return {name}_core(x, z, r);"
        run_prep = "    (void)p;\n"
        run_call = f"{name}_core(x, Zk, Rk)"
    else:
        defaults = ", ".join(_c_num(filt.params.get(n, float("nan"))) for n in filt.runtime_parameters)
        c_arg = ", const double *c"
        c_set = "\n    arg[2] = c;"
        sign_checks = "".join(f"    if (!(pp[{k}] > 0.0)) return 3;   /* {filt.runtime_parameters[k]} is declared positive */\n"
                              for k in _positive_indices(filt))
        degrees = _coefficients(filt)[4]
        na = max(sum(degrees), 1)
        schur_fn = _C_SCHUR.replace("{name}", name).replace("{N}", N) if degrees else ""
        stab_checks, off = "", 0
        for deg in degrees:
            stab_checks += f"    if (!{name}_schur_stable(a + {off}, {deg})) return 4;\n"
            off += deg
        c_param = f"""
static const double {name}_default_p[{N}_NP] = {{ {defaults} }};

{schur_fn}int {name}_coefficients(const double *p, double *c)
{{
    const casadi_real *arg[1];
    casadi_real *res[2];
    casadi_real a[{na} + 1];
    casadi_real w[{sz_w} + 1];
    long long int iw[{sz_iw} + 1];
    const double *pp = p ? p : {name}_default_p;
    int i;
    for (i = 0; i < {N}_NP; ++i) if (!isfinite(pp[i])) return 2;
{sign_checks}    arg[0] = pp;
    res[0] = c;
    res[1] = a;
    casadi_f1(arg, res, iw, w, 0);
    for (i = 0; i < {N}_NC; ++i) if (!isfinite(c[i])) return 2;
    for (i = 0; i < {sum(degrees)}; ++i) if (!isfinite(a[i])) return 2;
{stab_checks}    return 0;
}}
"""
        step_body = (f"    double c[{N}_NC + 1];\n    int e = {name}_coefficients(p, c);\n    if (e) {{\n        int i;\n"
                     f"        for (i = 0; i < {N}_NR; ++i) r[i] = (double)NAN;\n        return e;\n    }}\n"
                     f"    return {name}_core(x, z, c, r);")
        run_prep = (f"    double c[{N}_NC + 1];\n    if ({name}_coefficients(p, c)) {{\n"
                    f"        for (k = 0; k < n; ++k, Rk += {N}_NR) for (i = 0; i < {N}_NR; ++i) Rk[i] = (double)NAN;\n"
                    f"        return n < 0 ? 0 : n;\n    }}\n")
        run_call = f"{name}_core(x, Zk, c, Rk)"
    run_i = "    int i;\n" if coeffs is not None else ""
    n_args = 3 if coeffs is not None else 2
    if form == "compensated":       # x + d with Kahan's carry: x[0..n) the states, x[n..2n) their carries
        update = (f"    for (i = 0; i < {filt.nx}; ++i) {{\n        {R} y = xn[i] - x[{filt.nx} + i];\n"
                  f"        {R} s = x[i] + y;\n        x[{filt.nx} + i] = (s - x[i]) - y;\n        x[i] = s;\n    }}")
    else:
        update = f"    for (i = 0; i < {N}_NX; ++i) x[i] = xn[i];"
    wrapper = f"""
/* ------------------------------------------------------------------------------------------------ */
/* fdi-symbolic wrapper: see {name}.h. C99, no heap allocation, no mutable globals.                   */
#include "{name}.h"

/* Inline the CasADi kernel into the loops (its pointer checks then fold away). */
#if defined(__GNUC__) || defined(__clang__)
#define {N}_INLINE static inline __attribute__((always_inline))
#else
#define {N}_INLINE static inline
#endif
{c_param}
void {name}_reset({R} *x)
{{
    int i;
    for (i = 0; i < {N}_NX; ++i) x[i] = 0.0{F};
}}

{N}_INLINE int {name}_core({R} *x, const {R} *z{c_arg}, {R} *r)
{{
    const casadi_real *arg[{n_args}];
    casadi_real *res[2];
    casadi_real xn[{N}_NX + 1];
    casadi_real w[{sz_w} + 1];
    long long int iw[{sz_iw} + 1];
    int i;
#if defined(__GNUC__) || defined(__clang__)
    if (x == 0 || z == 0 || r == 0) __builtin_unreachable();   /* lets the kernel's null checks fold */
#endif
    {R} t;
    arg[0] = x;
    arg[1] = z;{c_set}
    res[0] = xn;
    res[1] = r;
    casadi_f0(arg, res, iw, w, 0);
    t = {finite};   /* NaN when z held NaN or inf (see codegen.py) */
    if (t != t) {{
        for (i = 0; i < {N}_NR; ++i) r[i] = {"NAN" if precision == "single" else "(double)NAN"};
        return 1;
    }}
{update}
    return 0;
}}

int {name}_step({R} *x, const {R} *z, const {R} *p, {R} *r)
{{
{step_body}
}}

long {name}_run({R} *x, const {R} *Z, long n, const {R} *p, {R} *R)
{{
    long k, bad = 0;
    const {R} *Zk = Z;
    {R} *Rk = R;
{run_i}{run_prep}    for (k = 0; k < n; ++k, Zk += {N}_NZ, Rk += {N}_NR) bad += {run_call} != 0;
    return bad;
}}
"""
    head = f"/* Residual filter '{name}' generated by fdi-symbolic from model '{filt.name}'. Do not edit. */\n"
    return head + casadi_code + wrapper


def pole_rule(filt: DiscreteResidualFilter) -> str:
    """How the filter's poles were chosen, and at which parameter values (one line, written into the headers and the
    manifest): a pole that follows the plant follows it at the design's nominal values, not at the values baked in
    or given at run time.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/three_tank.toml")
    >>> print(pole_rule(realize(design_structured_residuals(m), params=m.nominal)))   # doctest: +NORMALIZE_WHITESPACE
    filter poles at s = -0.0454 (the plant's slowest stable pole; pass poles= to choose), at Ar = 1.5, c13 = 0.5,
    c32 = 0.4, c20 = 0.3
    """
    design = filt.design
    if design is None:
        return "filter poles: not recorded (a filter without its design)"
    model = design.model
    at = ", ".join(f"{k} = {_num(v)}" for k, v in model.nominal.items())
    if design.normalize == "paper":
        return "filter denominators: the plant's own (normalize = paper), as the parameters give them"
    if design.poles == "plant":
        return "filter poles: the plant's stable poles (poles = plant), as the parameters give them"
    if design.poles is not None:
        return f"filter poles: given ({design.poles}), fixed for every parameter value"
    note = design.pole_note or "filter poles: the default"
    return note + (f", at {at}" if at and "slowest stable pole" in note else "")


def _check_single_runtime(precision: object, runtime_parameters: Iterable[str]) -> None:
    """Single precision needs the parameters baked in (checked before any design by the CLI)."""
    runtime_parameters = list(runtime_parameters)
    if precision == "single" and runtime_parameters:
        raise CodegenError("single precision needs the parameters baked in: computing the coefficients from "
                           f"{list(runtime_parameters)} in float on the target loses the digits of poles near "
                           "z = 1; generate without --runtime-parameters (regenerate for new values), or use double")


def _check_form(filt: DiscreteResidualFilter, precision: object, form: object) -> tuple[str, str]:
    """Validated (precision, form) for this filter: single precision needs the parameters baked in."""
    precision, form = check_precision(precision, form)
    _check_single_runtime(precision, filt.runtime_parameters)
    return precision, form


def c_header(filt: DiscreteResidualFilter, name: str, precision: str = "double", form: str | None = None,
             accuracy: str = "") -> str:
    """The hand-readable header ``<name>.h`` (*accuracy*: lines on the rounding error, written into its comment).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> "#define SERVO_NX 2" in c_header(f, "servo")
    True
    """
    _check_filter(filt)
    name = safe_name(name)
    precision, form = _check_form(filt, precision, form)
    R, F, _ = _c_real(precision)
    N = name.upper()
    runtime = bool(filt.runtime_parameters)
    names = list(filt.runtime_parameters) if runtime else list(filt.params)
    ident = _identifiers(names, ("unused",))
    fields = "\n".join(f"    {R} {ident[k]};" + (f"   /* {k} */" if ident[k] != k else "") for k in names) \
        or f"    {R} unused;"
    values = [filt.params.get(k, float("nan")) for k in names]
    init = ", ".join(_c_num(v, precision) for v in values) or f"0.0{F}"
    math_h = "#include <math.h>   /* NAN: runtime parameters without a default value */\n\n" \
        if any(v != v for v in values) else ""
    zdoc = ", ".join(filt.inputs)
    rdoc = ", ".join(filt.residuals)
    if runtime:
        nc = len(filt.coefficient_entries())
        np_ = len(names)
        pdoc = (f" * Runtime parameters p = [{', '.join(names)}] ({N}_NP values, the fields of {name}_params in order):\n"
                f" * pass p (an array, or a {name}_params cast to const double *), or NULL for the defaults.\n"
                f" * {name}_run evaluates the coefficients once per call, {name}_step on every call.")
        extra = (f"\n/* The {N}_NC non-zero coefficients of [A B; C D] for parameters p (NULL: defaults).\n"
                 f" * Returns 0; 2 when a parameter or a coefficient is not finite; 3 when a parameter declared\n"
                 f" * positive in the model is not; 4 when the filter would be unstable for these parameters\n"
                 f" * (Schur-Cohn-Jury test of det(zI - A)). {name}_step returns the same code and {name}_run\n"
                 f" * returns n (r set to NaN) when the coefficients are refused. */\n"
                 f"int {name}_coefficients(const double *p, double *c);\n")
        what = "defaults of the runtime parameters"
    else:
        nc = np_ = 0
        pdoc = f" * The parameters are baked into the code ({N}_NP = 0): pass p = NULL."
        extra = ""
        what = "the values baked into the code"
    if form == "compensated":
        law = ("x[k+1] = x[k] + ((A - I) x[k] + B z[k]) (delta form; the addition carries its rounding error, Kahan),\n"
               " * r[k] = C x[k] + D z[k]")
    elif form == "delta":
        law = "x[k+1] = x[k] + ((A - I) x[k] + B z[k]) (delta form),  r[k] = C x[k] + D z[k]"
    else:
        law = "x[k+1] = A x[k] + B z[k],  r[k] = C x[k] + D z[k]"
    prec = ("single precision (IEEE binary32 float): every array, constant and operation is float"
            if precision == "single" else "double precision")
    acc = "".join(f" * {line}\n" if line else " *\n" for line in accuracy.splitlines())
    nx_doc = (f"{2 * filt.nx}   /* filter states, then their carries */" if form == "compensated"
              else f"{filt.nx}   /* filter states */")
    return f"""/* Residual filter '{name}' generated by fdi-symbolic. Do not edit.
 *
 * {law}
 * Ts = {_num(filt.Ts)} s ({filt.method}), {prec}
 * z = [{zdoc}]   (measured outputs, then inputs, in the model's units)
 * r = [{rdoc}]
 * {pole_rule(filt)}
 *
 * Usage:  {name}_real x[{N}_NX]; {name}_reset(x);  every sample: {name}_step(x, z, p, r);
{pdoc}
{acc} */
#ifndef {N}_H
#define {N}_H

{math_h}#ifdef __cplusplus
extern "C" {{
#endif

#define {N}_NX {nx_doc}
#define {N}_NZ {filt.nz}   /* inputs z = [y; u] per sample */
#define {N}_NR {filt.nr}   /* residuals per sample */
#define {N}_NP {np_}   /* runtime parameters (0: baked in) */
#define {N}_NC {nc}   /* coefficients computed from the parameters (0: baked in) */
#define {N}_TS {_c_num(filt.Ts, precision)}
#define {N}_SINGLE {int(precision == "single")}   /* 1: float arithmetic, 0: double */
typedef {R} {name}_real;

/* Parameter values: {what}. */
typedef struct {{
{fields}
}} {name}_params;
#define {N}_PARAMS_DEFAULT {{ {init} }}

/* Set the state to zero (call before the first sample). */
void {name}_reset({R} *x);

/* One sample: updates x ({N}_NX) in place and writes r ({N}_NR) from z ({N}_NZ).
 * Returns 0; returns 1 (r set to NaN, x unchanged) when z holds NaN or inf. */
int {name}_step({R} *x, const {R} *z, const {R} *p, {R} *r);

/* n samples: Z is n x {N}_NZ and R is n x {N}_NR, row-major. Returns the number of non-finite samples
 * (a long, as n: it cannot overflow). */
long {name}_run({R} *x, const {R} *Z, long n, const {R} *p, {R} *R);
{extra}
#ifdef __cplusplus
}}
#endif

#endif /* {N}_H */
"""


def _py_affine(M, N, xs: list[str], zs: list[str], single: bool = False) -> list[str]:
    """Python source of ``M x + N z`` over the terms of :func:`~fdi_symbolic.realize.affine_terms`, in the C code's
    order; entries are floats or coefficient names (*single*: constants as numpy float32 and equal and opposite
    input coefficients grouped, as the single-precision C computes them, so the arithmetic is bit for bit the same)."""
    from .realize import affine_terms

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


def python_source(filt: DiscreteResidualFilter, name: str, precision: str = "double", form: str | None = None) -> str:
    """A standalone Python module (standard library only) with ``ResidualFilter``.

    In single precision it emulates the generated C exactly: every value is a numpy ``float32`` and every operation
    is the C code's, in its order (the module then needs numpy).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> "class ResidualFilter" in python_source(f, "servo")
    True
    """
    import sympy as sp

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
        entries = filt.coefficient_entries()
        g = _coefficient_grid(filt, lambda k: f"c{k}")
        A, B, C, D = g["A"], g["B"], g["C"], g["D"]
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
        init = _PY_INIT_RUNTIME
        pdoc = f"Runtime parameters {pnames} (defaults in PARAMS)."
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
    fin = " and ".join(f"isfinite({z})" for z in zs)
    rtuple = "(" + ", ".join(rexpr) + ("," if nr == 1 else "") + ")"

    def update(indent: str) -> str:
        if not nx:
            return ""
        if form != "compensated":
            return f"{indent}{', '.join(xs)}{',' if nx == 1 else ''} = {', '.join(xexpr)}{',' if nx == 1 else ''}\n"
        ds = [f"d{i}" for i in range(nx)]
        out = f"{indent}{', '.join(ds)}{',' if nx == 1 else ''} = {', '.join(xexpr)}{',' if nx == 1 else ''}\n"
        for i in range(nx):
            out += f"{indent}y = d{i} - e{i}; s = x{i} + y; e{i} = (s - x{i}) - y; x{i} = s\n"
        return out
    xupd = update("            ")
    xupd_step = update("        ")
    xload = f"        {xt} = self.x\n" if nx else ""
    xstore = f"        self.x = [{', '.join(xs + es)}]\n" if nx else ""
    cload = f"        {', '.join(cnames)}{',' if len(cnames) == 1 else ''} = self.c\n" if cnames else ""
    if runtime:
        ct = f"{', '.join(cnames)}{',' if len(cnames) == 1 else ''}"
        at_fn = _PY_AT
        p_arg, P_arg = ", p=None", ", P=None"
        p_doc = ("\n\n        p: this sample's parameters (NP values in PARAMETERS order, or a mapping name -> value; the "
                 "others\n        as constructed), as the C code's _step(x, z, p, r); None: those given at construction.")
        P_doc = ("\n\n        P: the parameters of each sample (N rows of NP values in PARAMETERS order), all checked first; "
                 "None: those\n        given at construction.")
        cload_step = f"        {ct} = self.c if p is None else self._at(p)\n"
        cload_run = "        coeffs = [self.c] * len(rows) if P is None else self._schedule(P, len(rows))\n"
        row_var = "row, cs in zip(rows, coeffs)"
        c_row = f"            {ct} = cs\n"
    else:
        at_fn, p_arg, P_arg, p_doc, P_doc, c_row = "", "", "", "", "", ""
        cload_step, cload_run, row_var = "", cload, "row in rows"
    params = {k: float(v) for k, v in filt.params.items()}
    law = ("x[k+1] = x[k] + ((A - I) x[k] + B z[k]) (delta form)" if form == "delta" else "x[k+1] = A x[k] + B z[k]")
    if single:
        prec = ("Single precision: every value is a numpy float32 and every operation that of the generated C, in "
                "its order,\nso the results are those of the C code bit for bit (this module needs numpy).\n")
        imports = "from math import isfinite, nan\nfrom numbers import Real\n\nfrom numpy import float32 as F\n"
        conv, zero, rdtype = "F(v)", "F(0.0)", "numpy.float32"
    else:
        prec = "Needs only the standard library; numpy arrays are accepted by run() and returned as numpy arrays.\n"
        imports = "from math import isfinite, nan\nfrom numbers import Real\n"
        conv, zero, rdtype = "float(v)", "0.0", "float"
    return f'''"""Residual filter '{name}' generated by fdi-symbolic from model '{filt.name}'. Do not edit.

{law},  r[k] = C x[k] + D z[k],  Ts = {_num(filt.Ts)} s ({filt.method}).
z = {list(filt.inputs)}; r = {list(filt.residuals)}.
{pole_rule(filt)}.
{pdoc}
{prec}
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
RESIDUALS = {tuple(filt.residuals)!r}
PARAMETERS = {tuple(pnames)!r}
PARAMS = {params!r}
PRECISION = {precision!r}
FORM = {form!r}

__all__ = ["ResidualFilter", "NX", "NZ", "NR", "TS", "INPUTS", "RESIDUALS", "PARAMETERS", "PARAMS"]{coeff_fn}{_PY_SAMPLES}


class ResidualFilter:
    """Streaming residuals: step(z) for one sample, run(Z) for a record (N x NZ), reset()."""

    def __init__(self, params=None):
{init}        self.reset()

    def reset(self):
        """Zero the filter state."""
        self.x = [{zero}] * NX

{at_fn}    def step(self, z{p_arg}):
        """Residuals of one sample z (NZ values); NaN residuals and an unchanged state for non-finite z.{p_doc}"""
        {zt} = ({conv} for v in _sample(z, "z"))
{cload_step}        if not ({fin}):
            return [nan] * NR
{xload}        r = {rtuple}
{xupd_step}{xstore}        return list(r)

    def run(self, Z{P_arg}):
        """Residuals of a whole record Z (N x NZ, rows are samples); returns N x NR.{P_doc}"""
        rows = _rows(Z)
        out = []
        append = out.append
        bad = (nan,) * NR
{cload_run}{xload}        for {row_var}:
{c_row}            {zt} = ({conv} for v in row)
            if not ({fin}):
                append(bad)
                continue
            append({rtuple})
{xupd}{xstore}        if hasattr(Z, "tolist"):
            import numpy

            return numpy.array(out, dtype={rdtype}).reshape(len(out), NR)
        return [list(r) for r in out]
'''


def _threshold_spec(filt: DiscreteResidualFilter, thresholds: Any, envelope: Any) -> dict | None:
    """Validated constants of the robust thresholds J = noise + offset + sum_j c_ij s_ij (or None)."""
    if thresholds is None:
        if envelope is not None:
            raise CodegenError("an envelope needs the noise thresholds it is added to: pass thresholds=")
        return None
    th = np.asarray(thresholds, dtype=float).reshape(-1)
    if th.size != filt.nr or not np.all(np.isfinite(th)) or np.any(th <= 0):
        raise CodegenError(f"thresholds must be {filt.nr} positive finite numbers, got {th.tolist()}")
    ny = len(filt.design.model.outputs) if filt.design is not None else filt.nz
    nu = filt.nz - ny
    if getattr(envelope, "uses_outputs", False):
        if tuple(envelope.inputs) != tuple(filt.inputs) or len(envelope.residuals) != filt.nr:
            raise CodegenError(f"the model-error bound is for signals {list(envelope.inputs)} and "
                               f"{len(envelope.residuals)} residuals; the filter has {list(filt.inputs)} and {filt.nr}")
        if abs(float(envelope.Ts) - filt.Ts) > 1e-12 * filt.Ts:
            raise CodegenError(f"the model-error bound was computed for Ts = {envelope.Ts:g} s, the filter has "
                               f"{filt.Ts:g} s")
        mats = {k: np.asarray(getattr(envelope, k), float) for k in ("A", "B", "C", "D", "weights", "offset")}
        if not all(np.all(np.isfinite(v)) for v in mats.values()):
            raise CodegenError("the model-error bound holds non-finite coefficients")
        return {"kind": "bound", "noise": th, "ny": ny, "nu": nu, **mats}
    if envelope is None:
        c, rho, order, offset = np.zeros((filt.nr, nu)), np.zeros((filt.nr, nu)), np.ones((filt.nr, nu), int), \
            np.zeros(filt.nr)
    else:
        if not all(hasattr(envelope, a) for a in ("coef", "rho", "order", "offset")):
            raise CodegenError(f"envelope must be a ModelErrorEnvelope or ModelErrorBound, got {type(envelope).__name__}")
        c, rho, order, offset = (np.asarray(envelope.coef, float), np.asarray(envelope.rho, float),
                                 np.asarray(envelope.order, int), np.asarray(envelope.offset, float))
        if c.shape != (filt.nr, nu):
            raise CodegenError(f"the envelope bounds {c.shape[0]} residuals of {c.shape[1]} inputs; the filter has "
                               f"{filt.nr} residuals and {nu} inputs")
        if abs(float(envelope.Ts) - filt.Ts) > 1e-12 * filt.Ts:
            raise CodegenError(f"the envelope was computed for Ts = {envelope.Ts:g} s, the filter has {filt.Ts:g} s")
    return {"kind": "envelope", "noise": th, "offset": offset, "c": c, "rho": rho, "order": order, "ny": ny, "nu": nu}


def _c_bound(spec: dict, name: str, precision: str = "double") -> tuple[str, str]:
    """(C definitions, header declarations) of the thresholds from a ModelErrorBound (filters of z, then |.|); in
    single precision in float and in delta form (s + ((A - I) s + B z)), as the residual filter."""
    N = name.upper()
    R, F, M = _c_real(precision)
    single = precision == "single"
    A, B, C, D, Wt = spec["A"], spec["B"], spec["C"], spec["D"], spec["weights"]
    nx, nz = B.shape
    m, nr = C.shape[0], Wt.shape[0]
    ns = max(nx, 1)
    Ak = A - np.eye(nx) if single else A

    def arr(v):
        vals = np.ravel(v)
        return ", ".join(_c_num(x, precision) for x in vals) if vals.size else f"0.0{F}"
    start = "s[i]" if single else f"0.0{F}"
    law = "s+ = s + ((A - I) s + B z) (delta form)" if single else "s+ = A s + B z"
    c_text = f"""
/* Robust thresholds (fdi_symbolic.modelerror.ModelErrorBound): J = noise + offset + W |phi|, with phi = C s + D z
 * and {law}: fixed filters of the measured z whose weighted magnitudes bound the fault-free residual of
 * every plant in the declared parameter box.  A residual is at 1 above J, undecided between noise and J. */
static const {R} {name}_th_noise[{nr}] = {{ {arr(spec["noise"])} }};
static const {R} {name}_th_offset[{nr}] = {{ {arr(spec["offset"])} }};
static const {R} {name}_th_A[{max(nx * nx, 1)}] = {{ {arr(Ak)} }};
static const {R} {name}_th_B[{max(nx * nz, 1)}] = {{ {arr(B)} }};
static const {R} {name}_th_C[{max(m * nx, 1)}] = {{ {arr(C)} }};
static const {R} {name}_th_D[{max(m * nz, 1)}] = {{ {arr(D)} }};
static const {R} {name}_th_W[{max(nr * m, 1)}] = {{ {arr(Wt)} }};

void {name}_thresholds_reset({R} *s)
{{
    int i;
    for (i = 0; i < {N}_NS; ++i) s[i] = 0.0{F};
}}

void {name}_thresholds({R} *s, const {R} *z, {R} *J)
{{
    {R} zz[{nz}], xn[{ns}];
    int i, j, t;
    for (j = 0; j < {nz}; ++j) zz[j] = isfinite(z[j]) ? z[j] : 0.0{F};
    for (i = 0; i < {nr}; ++i) J[i] = {name}_th_noise[i] + {name}_th_offset[i];
    for (t = 0; t < {m}; ++t) {{
        {R} phi = 0.0{F};
        for (j = 0; j < {nx}; ++j) phi += {name}_th_C[t * {nx} + j] * s[j];
        for (j = 0; j < {nz}; ++j) phi += {name}_th_D[t * {nz} + j] * zz[j];
        phi = fabs{M}(phi);
        for (i = 0; i < {nr}; ++i) J[i] += {name}_th_W[i * {m} + t] * phi;
    }}
    for (i = 0; i < {nx}; ++i) {{
        {R} acc = 0.0{F};
        for (j = 0; j < {nx}; ++j) acc += {name}_th_A[i * {nx} + j] * s[j];
        for (j = 0; j < {nz}; ++j) acc += {name}_th_B[i * {nz} + j] * zz[j];
        xn[i] = {start} + acc;
    }}
    for (i = 0; i < {nx}; ++i) s[i] = xn[i];
}}
""".replace("xn[i] = 0.0 + acc;", "xn[i] = acc;")
    h_text = f"""
/* Robust thresholds for every residual, sample by sample, from z (same z as {name}_step):
 * J ({N}_NR values) = noise threshold + model-error bound.  s holds {N}_NS values of state. */
#define {N}_NS {ns}
void {name}_thresholds_reset({R} *s);
void {name}_thresholds({R} *s, const {R} *z, {R} *J);
"""
    return c_text, h_text


def _py_consts(single: bool) -> tuple[str, str]:
    """(how a list of constants is written, the zero) in the Python thresholds of a precision."""
    return ("[F(v) for v in {}]", "F(0.0)") if single else ("{}", "0.0")


def _py_bound(spec: dict, precision: str = "double") -> str:
    single = precision == "single"
    A, B, C, D, Wt = spec["A"], spec["B"], spec["C"], spec["D"], spec["weights"]
    nx, nz = B.shape
    m, nr = C.shape[0], Wt.shape[0]
    wrap, zero = _py_consts(single)
    Ak = A - np.eye(nx) if single else A

    def lists(M):
        return "[" + ", ".join(wrap.format([float(v) for v in row]) for row in M) + "]"

    def vec(v):
        return wrap.format([float(x) for x in v])
    start = "self.s[i]" if single else None
    conv = "F(v)" if single else "float(v)"
    return f'''


TH_NOISE = {vec(spec["noise"])}
TH_OFFSET = {vec(spec["offset"])}
TH_A = {lists(Ak)}
TH_B = {lists(B)}
TH_C = {lists(C)}
TH_D = {lists(D)}
TH_W = {lists(Wt)}


class Thresholds:
    """Robust thresholds J (noise + model-error bound) per sample, from z (as ResidualFilter.step)."""

    def __init__(self):
        self.reset()

    def reset(self):
        """Zero the bound's filter state."""
        self.s = [{zero}] * {nx}

    def step(self, z):
        """J for one sample z (NZ values); non-finite values count as 0."""
        zz = [{conv} if isfinite(float(v)) else {zero} for v in z]
        out = [TH_NOISE[i] + TH_OFFSET[i] for i in range({nr})]
        for t in range({m}):
            phi = {zero}
            for c, x in zip(TH_C[t], self.s):
                phi += c * x
            for d, v in zip(TH_D[t], zz):
                phi += d * v
            phi = abs(phi)
            for i in range({nr}):
                out[i] += TH_W[i][t] * phi
        new = []
        for i in range({nx}):
            acc = {zero}
            for a, x in zip(TH_A[i], self.s):
                acc += a * x
            for b, v in zip(TH_B[i], zz):
                acc += b * v
            new.append({start + " + acc" if start else "acc"})
        self.s = new
        return out

    def run(self, Z):
        """J for a whole record (N x NZ)."""
        rows = Z.tolist() if hasattr(Z, "tolist") else Z
        return [self.step(z) for z in rows]
'''


def _c_thresholds(spec: dict, name: str, precision: str = "double") -> tuple[str, str]:
    """(C definitions, header declarations) of <name>_thresholds_reset / <name>_thresholds."""
    if spec["kind"] == "bound":
        return _c_bound(spec, name, precision)
    N = name.upper()
    R, F, M = _c_real(precision)
    single = precision == "single"
    nr, nu = spec["c"].shape

    def arr(v):
        return ", ".join(_c_num(x, precision) for x in np.ravel(v))
    if single:      # delta form: s + ((rho - 1) s + a), rho - 1 stored
        rec1 = f"s[2 * k] = s[2 * k] + ({name}_th_rho[k] * s[2 * k] + a);"
        rec2 = f"s[2 * k + 1] = s[2 * k + 1] + ({name}_th_rho[k] * s[2 * k + 1] + s[2 * k]);"
        rho, what = spec["rho"] - 1.0, "rho_ij - 1 (delta form)"
    else:
        rec1 = f"s[2 * k] = {name}_th_rho[k] * s[2 * k] + a;"
        rec2 = f"s[2 * k + 1] = {name}_th_rho[k] * s[2 * k + 1] + s[2 * k];"
        rho, what = spec["rho"], "rho_ij"
    c_text = f"""
/* Robust thresholds (fdi_symbolic.thresholds): J = noise + offset + sum_j c_ij s_ij, s_ij = |u_j| through
 * 1 / (1 - rho_ij z^-1)^order_ij ({name}_th_rho holds {what}).  A residual is at 1 above J, undecided between
 * noise and J. */
static const {R} {name}_th_noise[{nr}] = {{ {arr(spec["noise"])} }};
static const {R} {name}_th_offset[{nr}] = {{ {arr(spec["offset"])} }};
static const {R} {name}_th_c[{nr * nu}] = {{ {arr(spec["c"])} }};
static const {R} {name}_th_rho[{nr * nu}] = {{ {arr(rho)} }};
static const int {name}_th_order[{nr * nu}] = {{ {", ".join(str(int(x)) for x in np.ravel(spec["order"]))} }};

void {name}_thresholds_reset({R} *s)
{{
    int i;
    for (i = 0; i < {N}_NS; ++i) s[i] = 0.0{F};
}}

void {name}_thresholds({R} *s, const {R} *z, {R} *J)
{{
    int i, j;
    for (i = 0; i < {N}_NR; ++i) {{
        {R} acc = {name}_th_noise[i] + {name}_th_offset[i];
        for (j = 0; j < {nu}; ++j) {{
            int k = i * {nu} + j;
            {R} a = fabs{M}(z[{spec["ny"]} + j]);
            if (!isfinite(a)) a = 0.0{F};
            {rec1}
            {rec2}
            acc += {name}_th_c[k] * ({name}_th_order[k] == 2 ? s[2 * k + 1] : s[2 * k]);
        }}
        J[i] = acc;
    }}
}}
"""
    h_text = f"""
/* Robust thresholds for every residual, sample by sample, from the inputs in z (same z as {name}_step):
 * J ({N}_NR values) = noise threshold + model-error bound.  s holds {N}_NS values of state. */
#define {N}_NS {2 * nr * nu}
void {name}_thresholds_reset({R} *s);
void {name}_thresholds({R} *s, const {R} *z, {R} *J);
"""
    return c_text, h_text


def _py_thresholds(spec: dict, precision: str = "double") -> str:
    if spec["kind"] == "bound":
        return _py_bound(spec, precision)
    single = precision == "single"
    nr, nu = spec["c"].shape
    wrap, zero = _py_consts(single)
    rho = spec["rho"] - 1.0 if single else spec["rho"]

    def lists(M):
        return "[" + ", ".join(wrap.format([float(v) for v in row]) for row in M) + "]"
    if single:
        rec1 = "self.s1[i][j] = self.s1[i][j] + (rho * self.s1[i][j] + a)"
        rec2 = "self.s2[i][j] = self.s2[i][j] + (rho * self.s2[i][j] + self.s1[i][j])"
    else:
        rec1 = "self.s1[i][j] = rho * self.s1[i][j] + a"
        rec2 = "self.s2[i][j] = rho * self.s2[i][j] + self.s1[i][j]"
    conv = "F(z[TH_NY + j])" if single else "float(z[TH_NY + j])"
    return f'''


TH_NOISE = {wrap.format([float(v) for v in spec["noise"]])}
TH_OFFSET = {wrap.format([float(v) for v in spec["offset"]])}
TH_C = {lists(spec["c"])}
TH_RHO = {lists(rho)}{"  # rho - 1 (delta form)" if single else ""}
TH_ORDER = {[[int(v) for v in row] for row in spec["order"]]!r}
TH_NY = {spec["ny"]}


class Thresholds:
    """Robust thresholds J (noise + model-error bound) per sample, from the inputs of z (as ResidualFilter.step)."""

    def __init__(self):
        self.reset()

    def reset(self):
        """Zero the envelope state."""
        self.s1 = [[{zero}] * {nu} for _ in range({nr})]
        self.s2 = [[{zero}] * {nu} for _ in range({nr})]

    def step(self, z):
        """J for one sample z (NZ values); non-finite inputs count as 0."""
        out = []
        for i in range({nr}):
            acc = TH_NOISE[i] + TH_OFFSET[i]
            for j in range({nu}):
                a = abs({conv})
                if not isfinite(a):
                    a = {zero}
                rho = TH_RHO[i][j]
                {rec1}
                {rec2}
                acc += TH_C[i][j] * (self.s2[i][j] if TH_ORDER[i][j] == 2 else self.s1[i][j])
            out.append(acc)
        return out

    def run(self, Z):
        """J for a whole record (N x NZ)."""
        rows = Z.tolist() if hasattr(Z, "tolist") else Z
        return [self.step(z) for z in rows]
'''


def _manifest(filt: DiscreteResidualFilter, name: str, files: dict[str, str], extra: dict | None = None) -> str:
    import casadi as ca

    design = filt.design
    info = {
        "name": name,
        "generator": "fdi-symbolic",
        "casadi": ca.__version__,
        "model": filt.name,
        "inputs": list(filt.inputs),
        "residuals": list(filt.residuals),
        "parameters": {k: float(v) for k, v in filt.params.items()},
        "runtime_parameters": list(filt.runtime_parameters),
        "Ts": float(filt.Ts),
        "method": filt.method,
        "nx": filt.nx, "nz": filt.nz, "nr": filt.nr,
        "A": filt.A.tolist(), "B": filt.B.tolist(), "C": filt.C.tolist(), "D": filt.D.tolist(),
        **(extra or {}),
        "sha256": {k: hashlib.sha256(v.encode()).hexdigest() for k, v in sorted(files.items())},
    }
    if design is not None:
        info["residual_equations"] = [f"{e.lhs} = {e.rhs}" for e in design.residual_equations()]
        info["faults"] = list(design.faults)
        info["signature"] = design.signature.to_dict()
        info["signature_table"] = design.signature.table().splitlines()
        info["normalize"] = design.normalize
        info["pole_rule"] = pole_rule(filt)
    return json.dumps(info, indent=2, sort_keys=False) + "\n"


def emit(filt: DiscreteResidualFilter, outdir: str | os.PathLike, name: str | None = None,
         langs: Iterable[str] = LANGS, thresholds: Any = None, envelope: Any = None, precision: str = "double",
         form: str | None = None, accuracy: Any = None) -> list[Path]:
    """Write the generated filter into *outdir* as one set, atomically; return the written paths.

    The files (:func:`generated_files`) are staged as hidden temporary files and swapped in together: a failure
    part-way restores the files already replaced, so *outdir* holds the previous set or the new one, never a mix.

    Parameters
    ----------
    filt : DiscreteResidualFilter
    outdir : path
        Target folder (created if needed).  Only ``<name>.c``, ``<name>.h``, ``<name>.py`` and ``manifest.json``
        are replaced, each atomically; other files in the folder are left alone.
    name : str, optional
        Identifier for files and C symbols (default: the model name).
    langs : iterable of {"c", "python"}
    thresholds : sequence of float, optional
        Noise thresholds (one per residual): with them the code also computes the robust thresholds
        ``J = thresholds + model-error bound`` sample by sample (C ``<name>_thresholds``, Python ``Thresholds``).
    envelope : ModelErrorBound or ModelErrorEnvelope, optional
        The model-error bound: :class:`fdi_symbolic.modelerror.ModelErrorBound` (from z, provable over the declared
        box) or :class:`fdi_symbolic.thresholds.ModelErrorEnvelope` (from the inputs, sampled); without it
        J = thresholds.
    precision : {"double", "single"}
        The arithmetic of the C code (``float`` everywhere in single precision) and of the Python module (numpy
        float32 in single precision, bit for bit the C code's).
    form : {"direct", "delta", "compensated"}, optional
        The realization the code computes (default: compensated in single, direct in double precision; see
        :mod:`fdi_symbolic.precision`).
    accuracy : PrecisionReport, optional
        The measured cost of the precision (:func:`fdi_symbolic.accuracy.measure_precision`): stated in the header
        and the manifest.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> [p.name for p in emit(f, pathlib.Path(tempfile.mkdtemp()) / "s", "servo", langs=("python",))]
    ['servo.py', 'manifest.json']
    """
    return write_files(outdir, generated_files(filt, name, langs, thresholds, envelope, precision, form, accuracy),
                       CodegenError)


def generated_files(filt: DiscreteResidualFilter, name: str | None = None, langs: Iterable[str] = LANGS,
                    thresholds: Any = None, envelope: Any = None, precision: str = "double", form: str | None = None,
                    accuracy: Any = None) -> dict[str, str]:
    """The files :func:`emit` writes, as ``{file name: text}``, without writing anything (same arguments).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> list(generated_files(f, "servo", langs=("c",)))
    ['servo.c', 'servo.h', 'manifest.json']
    """
    _check_filter(filt)
    name = safe_name(filt.name if name is None else name)
    langs = tuple(langs)
    bad = [x for x in langs if x not in LANGS]
    if bad or not langs:
        raise CodegenError(f"langs must be a non-empty subset of {list(LANGS)}, got {list(langs)}")
    precision, form = _check_form(filt, precision, form)
    spec = _threshold_spec(filt, thresholds, envelope)
    if accuracy is not None and not (hasattr(accuracy, "lines") and getattr(accuracy, "form", None) == form
                                     and getattr(accuracy, "precision", None) == precision):
        raise CodegenError(f"accuracy must be the PrecisionReport of this precision ({precision}) and form ({form})")
    note = "\n".join(accuracy.lines()) if accuracy is not None else ""
    files: dict[str, str] = {}
    if "c" in langs:
        c_text, h_text = c_source(filt, name, precision, form), c_header(filt, name, precision, form, note)
        if spec is not None:
            c_th, h_th = _c_thresholds(spec, name, precision)
            c_text += c_th
            end = f"\n#ifdef __cplusplus\n}}\n#endif\n\n#endif /* {name.upper()}_H */\n"
            h_text = h_text[: -len(end)] + h_th + end if h_text.endswith(end) else h_text + h_th
        files[f"{name}.c"] = c_text
        files[f"{name}.h"] = h_text
    if "python" in langs:
        files[f"{name}.py"] = (python_source(filt, name, precision, form)
                               + (_py_thresholds(spec, precision) if spec is not None else ""))
    measured = None if accuracy is None else {
        "samples": accuracy.samples,
        "thresholds": {r: float(f"{v:.3g}") for r, v in zip(filt.residuals, accuracy.thresholds)},
        "worst_fraction_of_threshold_at_most": {r: v for r, v in zip(filt.residuals, accuracy.bounds())}}
    files["manifest.json"] = _manifest(filt, name, files, {"precision": precision, "form": form,
                                                           "measured_precision": measured})
    return files


def _cache_dir() -> Path:
    base = os.environ.get("FDI_SYMBOLIC_CACHE")
    return Path(base) if base else Path.home() / ".cache" / "fdi-symbolic"


def _private_cache() -> Path:
    """The compiled-filter cache: ``$FDI_SYMBOLIC_CACHE`` (default ``~/.cache/fdi-symbolic``) itself when it is
    created now (mode 0700) or is already private (the user's, no access for group or others); inside an existing
    folder that others may use (``/tmp``, a shared project folder), the private subfolder ``fdi-symbolic-<uid>`` of
    it, created with mode 0700.  The mode of an existing folder is never changed; a subfolder that is a link,
    another user's or open to others is refused.
    """
    base = _cache_dir()
    uid = os.getuid() if hasattr(os, "getuid") else None
    try:
        try:
            base.mkdir(mode=0o700, parents=True)
            os.chmod(base, 0o700)          # a folder made now, whatever the umask
            return base
        except FileExistsError:
            pass
        st = os.stat(base)
        if not stat.S_ISDIR(st.st_mode):
            raise CodegenError(f"compiled-filter cache {str(base)!r} is not a folder: set FDI_SYMBOLIC_CACHE to a "
                               "folder of your own")
        if uid is None or (st.st_uid == uid and not st.st_mode & 0o077):
            return base
        cache = base / f"fdi-symbolic-{uid}"      # a shared folder: a private one inside it, its mode left alone
        try:
            cache.mkdir(mode=0o700)
            os.chmod(cache, 0o700)
        except FileExistsError:
            pass
        st = os.lstat(cache)
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != uid or st.st_mode & 0o077:
            what = ("is a symbolic link" if stat.S_ISLNK(st.st_mode) else "is not a folder"
                    if not stat.S_ISDIR(st.st_mode) else "belongs to another user"
                    if st.st_uid != uid else f"is open to others (mode {stat.S_IMODE(st.st_mode):04o})")
            raise CodegenError(f"compiled-filter cache {str(cache)!r} (the private folder inside the shared "
                               f"{str(base)!r}) {what}: remove it, or set FDI_SYMBOLIC_CACHE to a folder of your own")
    except OSError as exc:
        raise CodegenError(f"compiled-filter cache {str(base)!r} is not usable: {exc.strerror or exc}") from None
    return cache


def _verified(lib: Path, stamp: Path) -> bool:
    """True when *lib* exists and its SHA-256 equals the one recorded beside it when it was built."""
    try:
        recorded = stamp.read_text().strip()
        return hashlib.sha256(lib.read_bytes()).hexdigest() == recorded
    except OSError:
        return False


def _compiler() -> str | None:
    for cc in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if cc and shutil.which(cc):
            return shutil.which(cc)
    return None


def compile_cached(cc: str, files: dict[str, str], main: str, stem: str, what: str) -> Path:
    """A shared library built from *files* (name -> text; *main* is the C file to compile) in the private cache,
    keyed by the hash of the sources; the library's SHA-256 is recorded beside it and checked before every use, and a
    library that does not match is rebuilt.  Raises ``OSError``/``CalledProcessError`` for a broken toolchain.

    Examples
    --------
    >>> cc = _compiler()
    >>> lib = compile_cached(cc, {"k.c": "int k(void) { return 7; }"}, "k.c", "k", "doc example") if cc else None
    >>> lib is None or lib.name.startswith("libk_")
    True
    """
    key = hashlib.sha256("".join(files[k] for k in sorted(files)).encode()).hexdigest()[:20]
    cache = _private_cache()
    lib = cache / f"lib{stem}_{key}.so"
    stamp = lib.with_suffix(".so.sha256")
    if not _verified(lib, stamp):
        work = Path(tempfile.mkdtemp(prefix=".build-", dir=cache))
        try:
            write_files(work, files, CodegenError)
            subprocess.run([cc, "-O2", "-std=c99", "-shared", "-fPIC", str(work / main), "-o", str(work / "lib.so"),
                            "-lm"], check=True, capture_output=True)
            digest = hashlib.sha256((work / "lib.so").read_bytes()).hexdigest()
            write_files(work, {"lib.sha256": digest + "\n"}, CodegenError)
            os.replace(work / "lib.so", lib)
            os.replace(work / "lib.sha256", stamp)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        if not _verified(lib, stamp):  # pragma: no cover - a concurrent writer in our own private folder
            raise CodegenError(f"{what} {str(lib)!r} does not match its recorded hash")
    return lib


class CompiledFilter:
    """The generated C batch loop called from Python through ctypes, compiled on first use.

    The shared library is cached under ``$FDI_SYMBOLIC_CACHE`` (default ``~/.cache/fdi-symbolic``, a folder of
    mode 0700 owned by the user; in a folder others may use, a private subfolder of it), keyed by the hash of the C
    source; the SHA-256 of the library is recorded beside it and checked before every load, and a library that does
    not match is rebuilt.  Without a C compiler (or with ``use_c=False``) the same interface runs on
    ``scipy.signal.dlsim`` instead; ``backend`` says which is in use.

    Examples
    --------
    >>> import numpy as np
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> filt = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> cf = CompiledFilter(filt)
    >>> cf.run(np.zeros((5, 3))).shape
    (5, 3)
    """

    def __init__(self, filt: DiscreteResidualFilter, name: str = "fdi_filter", use_c: bool = True,
                 precision: str = "double", form: str | None = None) -> None:
        _check_filter(filt)
        self.precision, self.form = _check_form(filt, precision, form)
        self.filt = filt
        self.name = safe_name(name)
        self.nx, self.nz, self.nr = filt.nx * (2 if self.form == "compensated" else 1), filt.nz, filt.nr
        self._dtype = np.float32 if self.precision == "single" else np.float64
        self.x = np.zeros(self.nx, dtype=self._dtype)
        self._dll = None
        self._emulated = None
        self.backend = "scipy" if self.precision == "double" else "python"
        cc = _compiler() if use_c else None
        if cc is not None:
            try:
                self._dll = self._build(cc)
                self.backend = "c"
            except (OSError, subprocess.CalledProcessError):  # pragma: no cover - broken toolchains
                self._dll = None

    #: what a pickle or ``copy.deepcopy`` leaves out (ctypes handles): rebuilt from the filter on load
    _UNPICKLED = ("_dll", "_run_c", "_P", "_emulated", "_run_scheduled_c")

    def __getstate__(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if k not in self._UNPICKLED}

    def __setstate__(self, state: dict) -> None:
        """Load the library again from the cache (compiled if it is not there; the scipy or Python path where no
        compiler is), with the state ``x`` as it was."""
        self.__dict__.update(state)
        self._dll = None
        self._emulated = None
        if self.backend == "c":
            cc = _compiler()
            try:
                if cc is None:
                    raise OSError("no C compiler")
                self._dll = self._build(cc)
            except (OSError, subprocess.CalledProcessError):   # another machine without a toolchain
                self.backend = "scipy" if self.precision == "double" else "python"

    def _build(self, cc: str):
        import ctypes

        src = c_source(self.filt, self.name, self.precision, self.form)
        hdr = c_header(self.filt, self.name, self.precision, self.form)
        if self.filt.runtime_parameters:    # the batch loop with parameters per sample: _step on each row of P
            n, N = self.name, self.name.upper()
            src += (f"\nlong {n}_run_scheduled(double *x, const double *Z, long n, const double *P, double *R)\n{{\n"
                    f"    long k, bad = 0;\n    for (k = 0; k < n; ++k)\n"
                    f"        bad += {n}_step(x, Z + k * {N}_NZ, P + k * {N}_NP, R + k * {N}_NR) != 0;\n"
                    f"    return bad;\n}}\n")
        lib = compile_cached(cc, {f"{self.name}.c": src, f"{self.name}.h": hdr}, f"{self.name}.c", self.name,
                             "compiled filter")
        dll = ctypes.CDLL(str(lib))
        P = ctypes.POINTER(ctypes.c_float if self.precision == "single" else ctypes.c_double)
        fn = dll[f"{self.name}_run"]
        fn.argtypes = [P, P, ctypes.c_long, P, P]
        fn.restype = ctypes.c_long
        self._run_c = fn
        self._P = P
        if self.filt.runtime_parameters:
            fs = dll[f"{self.name}_run_scheduled"]
            fs.argtypes = [P, P, ctypes.c_long, P, P]
            fs.restype = ctypes.c_long
            self._run_scheduled_c = fs
        return dll

    @classmethod
    def shared(cls, filt: DiscreteResidualFilter) -> CompiledFilter:
        """A CompiledFilter of *filt* that reuses the library already built for this filter object (generating the
        C source costs milliseconds: a campaign builds many monitors on a few filters); its own state.

        Examples
        --------
        >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
        >>> m = TransferMatrixModel.from_file("models/servo.toml")
        >>> filt = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
        >>> a, b = CompiledFilter.shared(filt), CompiledFilter.shared(filt)
        >>> a is not b and a._dll is b._dll
        True
        """
        base = filt.__dict__.get("_compiled_base")
        if base is None:
            base = cls(filt)
            filt.__dict__["_compiled_base"] = base
        new = cls.__new__(cls)
        new.__dict__.update(base.__dict__)
        new.x = np.zeros(base.nx, dtype=base._dtype)
        return new

    def reset(self) -> None:
        """Zero the state."""
        self.x = np.zeros(self.nx, dtype=self._dtype)

    def run(self, Z, P=None) -> np.ndarray:
        """Residuals of a record ``Z`` (N x nz); the state carries over between calls.

        Rows holding NaN or inf give NaN residuals and leave the state unchanged.  *P* (N x np, a filter with
        runtime parameters only; see ``filt.schedule``) gives the parameters per sample: the generated C's
        ``_step(x, z, p, r)`` on each row (a linear parameter-varying filter: the state carries over, the
        coefficients are each sample's; a sample whose parameters make the filter undefined or unstable gives NaN
        residuals and leaves the state unchanged), or without a compiler the same in numpy.
        """
        Z = np.ascontiguousarray(Z, dtype=self._dtype)
        if Z.ndim != 2 or Z.shape[1] != self.nz:
            raise CodegenError(f"Z must have shape (N, {self.nz}) (columns {list(self.filt.inputs)}), got {Z.shape}")
        if P is not None:
            return self._run_scheduled(Z, P)
        R = np.empty((Z.shape[0], self.nr), dtype=self._dtype)
        if self._dll is not None:
            P = self._P
            self._run_c(self.x.ctypes.data_as(P), Z.ctypes.data_as(P), Z.shape[0], None, R.ctypes.data_as(P))
            return R
        if self.precision == "single":      # no compiler: the generated Python module, float32 bit for bit
            if self._emulated is None:
                space: dict = {}
                exec(compile(python_source(self.filt, self.name, "single", self.form), f"<{self.name}.py>", "exec"),
                     space)   # our own generated code, not user text
                self._emulated = space["ResidualFilter"]()
            self._emulated.x = [np.float32(v) for v in self.x]
            R = self._emulated.run(Z) if len(Z) else R
            self.x = np.array(self._emulated.x, dtype=np.float32)
            return np.asarray(R, dtype=np.float32).reshape(-1, self.nr)
        from scipy.signal import dlsim

        good = np.all(np.isfinite(Z), axis=1)
        R[~good] = np.nan
        if good.any():
            f = self.filt
            if f.nx:
                _, Rg, X = dlsim((f.A, f.B, f.C, f.D, f.Ts), Z[good], x0=self.x)
                self.x = f.A @ X[-1] + f.B @ Z[good][-1]
            else:
                Rg = Z[good] @ f.D.T
            R[good] = np.asarray(Rg).reshape(-1, self.nr)
        return R

    def _run_scheduled(self, Z: np.ndarray, P: Any) -> np.ndarray:
        names = self.filt.runtime_parameters
        if not names:
            raise CodegenError("this filter has its parameters baked in: it takes no parameters per sample (P)")
        if self.form == "compensated":
            raise CodegenError("parameters per sample need the direct or delta form (not compensated)")
        try:
            P = np.ascontiguousarray(P, dtype=np.float64)
        except (TypeError, ValueError):
            raise CodegenError(f"P must be an (N, {len(names)}) array of numbers {list(names)}") from None
        if P.ndim == 1 and len(names) == 1:
            P = P.reshape(-1, 1)
        if P.shape != (Z.shape[0], len(names)):
            raise CodegenError(f"P must have shape ({Z.shape[0]}, {len(names)}) (columns {list(names)}), "
                               f"got {P.shape}")
        if self._dll is not None:
            R = np.empty((Z.shape[0], self.nr), dtype=np.float64)
            ptr = self._P
            self._run_scheduled_c(self.x.ctypes.data_as(ptr), Z.ctypes.data_as(ptr), Z.shape[0],
                                  P.ctypes.data_as(ptr), R.ctypes.data_as(ptr))
            return R
        R, x = self.filt.simulate_scheduled(Z, P, x0=self.x, return_state=True)   # the same filter, in numpy
        self.x = np.asarray(x, dtype=self._dtype)
        return R

    def step(self, z, p=None) -> np.ndarray:
        """Residuals of one sample (*p*: its runtime parameter values, for a filter that has them)."""
        z2 = np.asarray(z, dtype=self._dtype).reshape(1, self.nz)
        if p is None:
            return self.run(z2)[0]
        return self.run(z2, np.asarray(p, dtype=np.float64).reshape(1, -1))[0]


def compile_filter(filt: DiscreteResidualFilter, use_c: bool = True) -> CompiledFilter:
    """Shorthand for :class:`CompiledFilter` (compiled C batch loop, scipy fallback).

    Examples
    --------
    >>> import numpy as np
    >>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
    >>> m = TransferMatrixModel.from_file("models/servo.toml")
    >>> f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
    >>> compile_filter(f).run(np.ones((2, 3))).shape
    (2, 3)
    """
    return CompiledFilter(filt, use_c=use_c)
