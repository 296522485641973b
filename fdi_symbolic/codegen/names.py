"""Names and literals of the generated code: the identifier check of a filter's name (:func:`safe_name`), the C,
C++ and Python keyword and macro tables, the identifiers of parameter names, and number literals in C and Python.

Owns: what a generated name or number looks like.  May import: :mod:`fdi_symbolic.errors` and
:mod:`fdi_symbolic.codegen.precision`.
"""

from __future__ import annotations

import functools
import keyword
import re
import sys
from collections.abc import Iterable

from ..errors import CodegenError
from .precision import float32_literal

__all__ = ["safe_name"]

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


#: file names Windows reserves whatever their extension, compared without case
_DEVICE_NAMES = frozenset({"con", "prn", "aux", "nul", *(f"com{i}" for i in range(10)), *(f"lpt{i}" for i in range(10))})


def safe_name(name: object) -> str:
    """Return *name* when it is a safe C and Python identifier, else raise :class:`CodegenError`.

    Parameters
    ----------
    name : object
        The candidate name (a str to be accepted).

    Returns
    -------
    str
        *name*, unchanged.

    Examples
    --------
    >>> safe_name("servo")
    'servo'
    """
    if isinstance(name, str) and len(name) > 63 and re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
        raise CodegenError(f"name {name[:20]!r}... is not a safe identifier: it has {len(name)} characters, at most 63 "
                           "(C99 guarantees 63 significant characters of an internal identifier)")
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]{0,62}", name):
        raise CodegenError(f"name {name!r} is not a safe identifier: use letters, digits and '_', starting with a letter")
    if name.lower() in _DEVICE_NAMES:
        raise CodegenError(f"name {name!r} is a reserved device name on Windows (a file {name}.c cannot exist there): "
                           f"choose another name (e.g. {name}_fdi)")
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
    that a C header may define (or one of *taken*), gets a trailing ``_``, repeated until it is no other
    parameter's own name and no other identifier: every other name keeps its spelling, so ``int`` and ``int_``
    become ``int__`` and ``int_`` (never ``int_`` for ``int``), and no two parameters share an identifier.

    Examples
    --------
    >>> _identifiers(["K1", "int", "NAN", "lambda"])
    {'K1': 'K1', 'int': 'int_', 'NAN': 'NAN_', 'lambda': 'lambda_'}
    >>> _identifiers(["int", "int_"])
    {'int': 'int__', 'int_': 'int_'}
    """
    names = list(names)
    taken = set(taken)

    def reserved(n: str) -> bool:
        return (n in _C_KEYWORDS or n in _CXX_KEYWORDS or n in _PY_KEYWORDS or keyword.issoftkeyword(n)
                or n in _C_MACROS or n.isupper() and len(n) > 2 and _C_MACRO_PREFIX.match(n) is not None
                or n.startswith("casadi") or n in ("nan", "inf", "isfinite", "coefficients") or n in taken)
    out = {n: n for n in names if not reserved(n)}
    used = taken | set(out)
    for n in names:
        if n in out:
            continue
        ident = n + "_"
        while ident in used:
            ident += "_"
        used.add(ident)
        out[n] = ident
    return {n: out[n] for n in names}


def _num(v: float) -> str:
    r = repr(float(v))
    return r if ("." in r or "e" in r or "n" in r) else r + ".0"


def _c_num(v: float, precision: str = "double") -> str:
    """A C literal (``f``-suffixed binary32 in single precision); NaN (a runtime parameter without a default) is
    ``NAN`` from <math.h>."""
    if precision == "single":
        return float32_literal(v)
    return "(double)NAN" if v != v else _num(v)      # NAN is a float: the cast keeps -Wdouble-promotion quiet


def _c_real(precision: str) -> tuple[str, str, str]:
    """(C type, literal suffix, math-function suffix) of a precision."""
    return ("float", "f", "f") if precision == "single" else ("double", "", "")
