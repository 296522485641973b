"""The generated C run from Python: the private compile cache (:func:`compile_cached`, keyed by the sources'
hash, each library's SHA-256 checked before use) and :class:`CompiledFilter` (ctypes; scipy or the generated Python
where no compiler is).

Owns: building, caching and calling generated C.  May import: :mod:`fdi_symbolic.errors`,
:mod:`fdi_symbolic.files`, :mod:`fdi_symbolic.realize` and the codegen emitters (``names``, ``structure``, ``c``,
``python``).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CodegenError
from ..files import write_files
from ..realize import DiscreteResidualFilter
from .c import c_header, c_source
from .names import safe_name
from .python import python_source
from .structure import _check_filter, _check_form

__all__ = ["compile_cached", "CompiledFilter", "compile_filter"]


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

    Parameters
    ----------
    cc : str
        The C compiler's command (path or name).
    files : dict of str to str
        The sources, file name -> text.
    main : str
        The file of *files* that is compiled (it includes the others).
    stem : str
        The library's name stem (``lib<stem>_<hash>.so``).
    what : str
        What the library is, for the error message.

    Returns
    -------
    pathlib.Path
        The verified shared library in the cache.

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

    Parameters
    ----------
    filt : DiscreteResidualFilter
        The realized residual filter.
    name : str
        Identifier for the generated C symbols (default ``"fdi_filter"``).
    use_c : bool
        Compile the generated C when a compiler exists (default True); False: the scipy or Python path.
    precision : {"double", "single"}
        The arithmetic of the code (default double).
    form : {"direct", "delta", "compensated"}, optional
        The realization computed (default: compensated in single, direct in double precision).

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

        # the filter alone, without the model's signal ranges: the monitor screens the samples itself (its ranges=)
        src = c_source(self.filt, self.name, self.precision, self.form, ranges=False)
        hdr = c_header(self.filt, self.name, self.precision, self.form, ranges=False)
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
                src = python_source(self.filt, self.name, "single", self.form, ranges=False)
                exec(compile(src, f"<{self.name}.py>", "exec"), space)   # our own generated code, not user text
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

    Parameters
    ----------
    filt : DiscreteResidualFilter
        The realized residual filter.
    use_c : bool
        Compile the generated C when a compiler exists (default True); False: ``scipy.signal.dlsim``.

    Returns
    -------
    CompiledFilter
        The filter in double precision, direct form.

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
