"""Generated code (``fdi_symbolic.codegen``): C compiled with the system compiler, the standalone Python module,
atomic emission, awkward and shadowing names, runtime parameters checked for sign and stability, the compile cache.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import shutil
import subprocess
import time
from pathlib import Path

import casadi as ca
import control
import numpy as np
import pytest
import scipy.signal as sig

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.cli import main
from fdi_symbolic.codegen import CompiledFilter, emit, safe_name
from fdi_symbolic.codegen.names import _identifiers
from fdi_symbolic.errors import CodegenError, StabilityWarning
from tests.conftest import THREE_TANK, THREE_TANK_D

ROOT = Path(__file__).resolve().parent.parent
CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")
needs_plain_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler named cc")  # tests that run cc itself
DISTINCT = {"K1": 300.0, "T1": 0.5, "K2": 310.0, "T2": 0.6}


@pytest.fixture(scope="module")
def servo_design():
    m = TransferMatrixModel.from_file(ROOT / "models" / "servo.toml")
    return design_structured_residuals(m, normalize="paper")


@pytest.fixture(scope="module")
def filt(servo_design):
    return realize(servo_design, params=DISTINCT, Ts=1e-3)


@pytest.fixture(scope="module")
def emitted(filt, tmp_path_factory):
    out = tmp_path_factory.mktemp("gen") / "servo4"
    emit(filt, out, "servo4")
    return out


def _load_py(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem + "_generated", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _compile_shared(src_dir: Path, name: str, extra=()) -> ctypes.CDLL:
    lib = src_dir / f"lib{name}.so"
    subprocess.run([CC, "-O2", "-Wall", "-Werror", "-std=c99", "-shared", "-fPIC", *extra,
                    str(src_dir / f"{name}.c"), "-o", str(lib), "-lm"], check=True, capture_output=True)
    dll = ctypes.CDLL(str(lib))
    P = ctypes.POINTER(ctypes.c_double)
    dll[f"{name}_run"].argtypes = [P, P, ctypes.c_long, P, P]
    dll[f"{name}_run"].restype = ctypes.c_long
    dll[f"{name}_step"].argtypes = [P, P, P, P]
    dll[f"{name}_step"].restype = ctypes.c_int
    return dll


def _ptr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _c_run(dll, name, Z, nx, nr):
    Z = np.ascontiguousarray(Z, dtype=float)
    x = np.zeros(nx)
    R = np.empty((Z.shape[0], nr))
    bad = dll[f"{name}_run"](_ptr(x), _ptr(Z), Z.shape[0], None, _ptr(R))
    return R, x, bad


def test_casadi_function_matches_simulate(filt):
    F = filt.to_casadi()
    assert F.name() == "residual_step" and F.n_in() == 2 and F.n_out() == 2
    rng = np.random.default_rng(1)
    Z = rng.normal(size=(300, 3))
    x = np.zeros(filt.nx)
    R = []
    for z in Z:
        x_next, r = F(x, z)
        R.append(np.asarray(r).ravel())
        x = np.asarray(x_next).ravel()
    assert np.allclose(np.array(R), filt.simulate(Z), rtol=1e-12, atol=1e-9)
    batch = filt.to_casadi_batch(100)
    Xs, Rs = batch(np.zeros(filt.nx), Z[:100].T)
    assert np.allclose(np.asarray(Rs).T, filt.simulate(Z[:100]), rtol=1e-12, atol=1e-9)
    assert isinstance(batch, ca.Function)


@needs_cc
def test_c_equals_dlsim_over_1e5_samples(filt, emitted):
    dll = _compile_shared(emitted, "servo4")
    rng = np.random.default_rng(2)
    Z = rng.normal(size=(100_000, 3)) * [30.0, 30.0, 0.01]
    R, x, bad = _c_run(dll, "servo4", Z, filt.nx, filt.nr)
    assert bad == 0
    _, Rd, Xd = sig.dlsim((filt.A, filt.B, filt.C, filt.D, filt.Ts), Z)
    scale = np.max(np.abs(Rd), axis=0)
    assert np.max(np.abs(R - Rd) / scale) < 1e-10          # documented: 1e-10 of each residual's range


@needs_cc
def test_c_follows_the_continuous_filter(servo_design, tmp_path):
    """Tustin at a fine Ts against the continuous-time response of Q(s) (lsim of the continuous realization)."""
    Ts = 1e-4
    f = realize(servo_design, params=DISTINCT, Ts=Ts)
    emit(f, tmp_path / "fine", "fine")
    dll = _compile_shared(tmp_path / "fine", "fine")
    t = np.arange(0, 10, Ts)                                    # 1e5 samples
    rng = np.random.default_rng(11)
    w, ph = rng.uniform(0.2, 20.0, size=(3, 6)), rng.uniform(0, 2 * np.pi, size=(3, 6))
    Z = np.column_stack([np.sin(np.outer(t, w[i]) + ph[i]).sum(axis=1) for i in range(3)]) * [20.0, 25.0, 0.01]
    R, _, _ = _c_run(dll, "fine", Z, f.nx, f.nr)
    Ac, Bc, Cc, Dc = f.continuous
    Rc = control.forced_response(control.ss(Ac, Bc, Cc, Dc), t, Z.T).outputs.T
    assert np.max(np.abs(R - Rc)) / np.max(np.abs(Rc)) < 1e-3   # documented: 0.1 % at Ts = 0.1 ms


@needs_cc
def test_python_module_equals_c(filt, emitted):
    dll = _compile_shared(emitted, "servo4")
    mod = _load_py(emitted / "servo4.py")
    rng = np.random.default_rng(3)
    Z = rng.normal(size=(20_000, 3)) * [30.0, 30.0, 0.01]
    Rc, xc, _ = _c_run(dll, "servo4", Z, filt.nx, filt.nr)
    f = mod.ResidualFilter()
    Rp = f.run(Z)
    scale = np.max(np.abs(Rc), axis=0)
    assert np.max(np.abs(Rp - Rc) / np.maximum(np.abs(Rc), 1e-6 * scale)) <= 1e-9
    assert np.allclose(f.x, xc, rtol=1e-9)
    g = mod.ResidualFilter()
    assert np.allclose([g.step(z) for z in Z[:50]], Rc[:50], rtol=1e-9, atol=1e-12)
    assert mod.NX == filt.nx and mod.INPUTS == ("y1", "y2", "u")


def test_python_module_rejects_bad_input(emitted):
    mod = _load_py(emitted / "servo4.py")
    f = mod.ResidualFilter()
    x_before = list(f.x)
    assert all(np.isnan(f.step([np.nan, 0.0, 0.0])))
    assert f.x == x_before
    with pytest.raises(ValueError, match="3 values"):
        f.step([1.0, 2.0])
    with pytest.raises(ValueError, match="unknown parameters"):
        mod.ResidualFilter({"K9": 1.0})
    with pytest.raises(ValueError, match="baked into"):
        mod.ResidualFilter({"K1": 1.0})


@needs_cc
def test_c_nonfinite_input_is_flagged_and_does_not_poison(filt, emitted):
    dll = _compile_shared(emitted, "servo4")
    Z = np.ones((10, 3))
    Z[:, 2] = 0.5                       # u within its declared range [-1, 1] less z0
    Z[4, 1] = np.nan
    Z[6, 0] = np.inf
    R, x, bad = _c_run(dll, "servo4", Z, filt.nx, filt.nr)
    assert bad == 2
    assert np.all(np.isnan(R[4])) and np.all(np.isnan(R[6]))
    assert np.all(np.isfinite(R[[0, 1, 2, 3, 5, 7, 8, 9]])) and np.all(np.isfinite(x))
    good = np.delete(Z, [4, 6], axis=0)
    assert np.allclose(np.delete(R, [4, 6], axis=0), filt.simulate(good), rtol=1e-12, atol=1e-9)


HARNESS = r"""
#include <math.h>
#include <stdio.h>
#include "servo4.h"
int main(void) {
    double x[SERVO4_NX], z[SERVO4_NZ], r[SERVO4_NR], Z[64 * SERVO4_NZ], R[64 * SERVO4_NR];
    unsigned long long s = 12345;
    long k; int i, bad = 0;
    servo4_reset(x);
    for (k = 0; k < 200000; ++k) {
        for (i = 0; i < SERVO4_NZ; ++i) { s = s * 6364136223846793005ULL + 1442695040888963407ULL;
                                          z[i] = ((double)(s >> 11) / 9007199254740992.0 - 0.5) * (i == 2 ? 1.9 : 60.0); }
        bad += servo4_step(x, z, NULL, r);
    }
    for (i = 0; i < 64 * SERVO4_NZ; ++i) Z[i] = i % SERVO4_NZ == 2 ? 0.001 * i : (double)i;   /* u within its range */
    Z[7] = NAN;
    bad += servo4_run(x, Z, 64, NULL, R);
    for (i = 0; i < SERVO4_NX; ++i) if (!isfinite(x[i])) return 3;
    printf("bad=%d\n", bad);
    return bad == 1 ? 0 : 2;
}
"""


@needs_cc
def test_sanitizers_report_nothing(emitted, tmp_path):
    (tmp_path / "h.c").write_text(HARNESS)
    exe = tmp_path / "h"
    build = subprocess.run([CC, "-O1", "-g", "-std=c99", "-Wall", "-Werror", "-fsanitize=address,undefined",
                            "-fno-sanitize-recover=all", f"-I{emitted}", str(tmp_path / "h.c"),
                            str(emitted / "servo4.c"), "-o", str(exe), "-lm"], capture_output=True, text=True)
    if build.returncode != 0 and "sanitize" in build.stderr:
        pytest.skip("compiler without sanitizer runtime")
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(exe)], capture_output=True, text=True, env={"ASAN_OPTIONS": "detect_leaks=1"})
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "bad=1"
    assert "runtime error" not in run.stderr and "AddressSanitizer" not in run.stderr


def test_emit_is_deterministic(filt, tmp_path):
    a = emit(filt, tmp_path / "a", "servo4")
    b = emit(filt, tmp_path / "b", "servo4")
    assert [p.read_bytes() for p in a] == [p.read_bytes() for p in b]


def test_committed_generated_equals_fresh_codegen(tmp_path):
    assert main(["codegen-all", str(ROOT / "models"), str(tmp_path)]) == 0
    committed = ROOT / "generated"
    fresh = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    assert fresh, "codegen produced nothing"
    assert fresh == sorted(p.relative_to(committed) for p in committed.rglob("*") if p.is_file()), \
        "generated/ has other files than `make codegen` produces"
    for rel in fresh:
        assert (tmp_path / rel).read_bytes() == (committed / rel).read_bytes(), \
            f"generated/{rel} differs from a fresh `make codegen`: run it and commit generated/"


def test_manifest_contents(emitted):
    import hashlib
    import json

    man = json.loads((emitted / "servo4.manifest.json").read_text())
    assert man["Ts"] == 1e-3 and man["method"] == "tustin" and man["parameters"]["K1"] == 300.0
    assert man["signature"]["isolability"] == "strong" and len(man["residual_equations"]) == 3
    for fname, digest in man["sha256"].items():
        assert hashlib.sha256((emitted / fname).read_bytes()).hexdigest() == digest


def test_failed_emit_leaves_previous_output(filt, tmp_path, monkeypatch):
    out = tmp_path / "keep"
    emit(filt, out, "servo4")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    import fdi_symbolic.codegen.generate as cg

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(cg, "_manifest", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        emit(filt, out, "servo4")
    import fdi_symbolic.files as files

    real_fdopen = os.fdopen
    calls = {"n": 0}

    def failing_fdopen(fd, *a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            os.close(fd)
            raise OSError(28, "No space left on device")
        return real_fdopen(fd, *a, **k)

    monkeypatch.undo()
    monkeypatch.setattr(files.os, "fdopen", failing_fdopen)
    with pytest.raises(CodegenError, match="No space left.*previous files are unchanged"):
        emit(filt, out, "servo4")
    monkeypatch.undo()

    def interrupted_fdopen(fd, *a, **k):
        os.close(fd)
        raise KeyboardInterrupt

    monkeypatch.setattr(files.os, "fdopen", interrupted_fdopen)
    with pytest.raises(KeyboardInterrupt):
        emit(filt, out, "servo4")
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before    # no hidden temporary files either
    assert [p.name for p in tmp_path.iterdir()] == ["keep"]


def _failing_on_call(n, exc):
    """os.replace that raises *exc* on its n-th call (the roll-back's own calls succeed)."""
    real, calls = os.replace, {"n": 0}

    def replace(*a, **k):
        calls["n"] += 1
        if calls["n"] == n:
            raise exc
        return real(*a, **k)

    return replace


def _tree(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("exc, match", [(OSError(1, "Operation not permitted"), "not permitted.*previous files are "
                                         "unchanged"), (KeyboardInterrupt(), None)])
def test_failure_in_the_middle_of_a_codegen_write_restores_the_previous_set(filt, tmp_path, monkeypatch, exc, match):
    """The swap fails on the 3rd file (an immutable servo.py, a full disk, Ctrl-C): the two files already replaced
    are put back, so the folder holds the old set, not new .c/.h beside the old .py and manifest; the same across
    the folders of codegen-all (the failure in the second model's folder restores the first's)."""
    import fdi_symbolic.files as files

    out = tmp_path / "keep"
    emit(filt, out, "servo4")
    before = _tree(out)
    other = realize(filt.design, params=DISTINCT, Ts=1e-2)
    monkeypatch.setattr(files.os, "replace", _failing_on_call(3, exc))
    with pytest.raises(type(exc) if isinstance(exc, KeyboardInterrupt) else CodegenError, match=match):
        emit(other, out, "servo4")
    monkeypatch.undo()
    assert _tree(out) == before                     # every file the old one, no temporary or backup left
    models = tmp_path / "models"
    models.mkdir()
    text = (ROOT / "models" / "servo.toml").read_text()
    (models / "a.toml").write_text(text)
    (models / "b.toml").write_text(text.replace('name = "servo"', 'name = "servo_b"', 1))
    assert main(["codegen-all", str(models), str(tmp_path / "gen")]) == 0
    before = _tree(tmp_path / "gen")
    for m in ("a", "b"):
        (models / f"{m}.toml").write_text((models / f"{m}.toml").read_text().replace("Ts = 0.001", "Ts = 0.002"))
    monkeypatch.setattr(files.os, "replace", _failing_on_call(6, exc))     # the 2nd file of the 2nd folder
    assert main(["codegen-all", str(models), str(tmp_path / "gen")]) == (130 if isinstance(exc, KeyboardInterrupt) else 2)
    monkeypatch.undo()
    assert _tree(tmp_path / "gen") == before
    assert main(["codegen-all", str(models), str(tmp_path / "gen")]) == 0
    assert "SERVO_B_TS 0.002" in (tmp_path / "gen" / "servo_b" / "servo_b.h").read_text()


@pytest.mark.parametrize("mode", [0o755, 0o777, 0o1777, 0o750])
def test_compile_cache_never_changes_an_existing_folders_mode(tmp_path, monkeypatch, mode):
    """FDI_SYMBOLIC_CACHE naming an existing folder others may use: a private subfolder inside it, its mode kept."""
    import stat

    from fdi_symbolic.codegen.compiled import _private_cache, compile_cached

    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(mode)
    monkeypatch.setenv("FDI_SYMBOLIC_CACHE", str(shared))
    cache = _private_cache()
    assert stat.S_IMODE(os.stat(shared).st_mode) == mode
    assert cache == shared / f"fdi-symbolic-{os.getuid()}" and stat.S_IMODE(os.stat(cache).st_mode) == 0o700
    if CC:
        assert compile_cached(CC, {"k.c": "int k(void) { return 7; }"}, "k.c", "k", "test").parent == cache
    assert stat.S_IMODE(os.stat(shared).st_mode) == mode
    own = tmp_path / "own"                              # the user's private folder is the cache itself
    own.mkdir(mode=0o700)
    monkeypatch.setenv("FDI_SYMBOLIC_CACHE", str(own))
    assert _private_cache() == own
    monkeypatch.setenv("FDI_SYMBOLIC_CACHE", str(tmp_path / "new" / "cache"))     # made now: 0700, used itself
    assert _private_cache() == tmp_path / "new" / "cache"
    assert stat.S_IMODE(os.stat(tmp_path / "new" / "cache").st_mode) == 0o700
    monkeypatch.setenv("FDI_SYMBOLIC_CACHE", str(shared))
    shutil.rmtree(cache)
    cache.symlink_to(own)                               # planted by someone else in the shared folder
    with pytest.raises(CodegenError, match="is a symbolic link"):
        _private_cache()
    cache.unlink()
    cache.mkdir(mode=0o755)
    cache.chmod(0o755)
    with pytest.raises(CodegenError, match="open to others"):
        _private_cache()
    assert stat.S_IMODE(os.stat(cache).st_mode) == 0o755


@pytest.mark.parametrize("name", ["my filter", "1abc", "int", "casadi_x", "a-b", "", "x" * 80, "import"])
def test_unsafe_names_refused(filt, tmp_path, name):
    with pytest.raises(CodegenError, match="not a safe identifier|reserved"):
        emit(filt, tmp_path / "x", name)
    assert not (tmp_path / "x").exists()


def test_bad_emit_arguments(filt, tmp_path):
    with pytest.raises(CodegenError, match="langs"):
        emit(filt, tmp_path / "x", "ok", langs=("fortran",))
    with pytest.raises(CodegenError, match="DiscreteResidualFilter"):
        emit("filter", tmp_path / "x", "ok")  # type: ignore[arg-type]
    (tmp_path / "file").write_text("x")
    with pytest.raises(CodegenError, match="not a folder"):
        emit(filt, tmp_path / "file", "ok")
    assert safe_name("servo_2") == "servo_2"


def test_cli_codegen(tmp_path, capsys):
    assert main(["codegen", str(ROOT / "models" / "servo.toml"), "--Ts", "0.002", "--out", str(tmp_path / "s")]) == 0
    assert (tmp_path / "s" / "servo.h").read_text().count("#define SERVO_TS 0.002") == 1
    assert main(["codegen", str(ROOT / "models" / "servo.toml"), "--Ts", "-1", "--out", str(tmp_path / "t")]) == 2
    assert not (tmp_path / "t").exists()


@pytest.mark.parametrize("use_c", [True, False])
def test_compiled_filter_backends_agree(filt, use_c, tmp_path, monkeypatch):
    from fdi_symbolic.codegen import compile_filter

    monkeypatch.setenv("FDI_SYMBOLIC_CACHE", str(tmp_path))
    cf = compile_filter(filt, use_c=use_c)
    assert cf.backend == ("c" if (use_c and CC) else "scipy")
    rng = np.random.default_rng(5)
    Z = rng.normal(size=(3000, 3)) * [30.0, 30.0, 0.01]
    Z[100, 2] = np.nan
    R1 = cf.run(Z[:1500])
    R2 = cf.run(Z[1500:])          # state carries over between chunks
    ref = filt.simulate(np.delete(Z, 100, axis=0))
    got = np.delete(np.vstack([R1, R2]), 100, axis=0)
    assert np.all(np.isnan(R1[100]))
    assert np.allclose(got, ref, rtol=1e-9, atol=1e-9)
    cf.reset()
    assert np.allclose(cf.step(Z[0]), ref[0])
    with pytest.raises(CodegenError, match="shape"):
        cf.run(np.zeros((3, 2)))


@needs_cc
def test_runtime_parameter_code_matches_numeric_realization(servo_design, tmp_path):
    """C and Python generated with runtime parameters: values passed at run time, no regeneration."""
    f = realize(servo_design, Ts=1e-3)
    emit(f, tmp_path / "rt", "servo_rt")
    header = (tmp_path / "rt" / "servo_rt.h").read_text()
    assert "#define SERVO_RT_NP 4" in header
    dll = _compile_shared(tmp_path / "rt", "servo_rt")
    rng = np.random.default_rng(7)
    Z = rng.normal(size=(5000, 3)) * [30.0, 30.0, 0.01]
    p = np.array([DISTINCT[k] for k in f.runtime_parameters])
    x = np.zeros(f.nx)
    R = np.empty((Z.shape[0], f.nr))
    Zc = np.ascontiguousarray(Z)
    assert dll["servo_rt_run"](_ptr(x), _ptr(Zc), Z.shape[0], _ptr(p), _ptr(R)) == 0
    ref = realize(servo_design, params=DISTINCT, Ts=1e-3).simulate(Z)
    assert np.allclose(R, ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))
    R0, _, _ = _c_run(dll, "servo_rt", Z, f.nx, f.nr)          # p = NULL: the nominal defaults
    assert np.allclose(R0, f.simulate(Z), rtol=1e-9, atol=1e-9 * np.max(np.abs(R0)))
    mod = _load_py(tmp_path / "rt" / "servo_rt.py")
    Rp = mod.ResidualFilter(DISTINCT).run(Z)
    assert np.allclose(Rp, R, rtol=1e-9, atol=1e-9 * np.max(np.abs(R)))
    with pytest.raises(ValueError, match="unknown parameters"):
        mod.ResidualFilter({"K9": 1.0})
    with pytest.raises(ValueError, match="undefined|declared positive"):
        mod.ResidualFilter({**DISTINCT, "T2": -0.0005})      # 2000 T2 + 1 = 0: a zero denominator
    bad = np.array([DISTINCT["K1"], DISTINCT["K2"], DISTINCT["T1"], -0.0005])
    x = np.zeros(f.nx)
    assert dll["servo_rt_run"](_ptr(x), _ptr(Zc), 10, _ptr(bad), _ptr(R)) == 10
    assert np.all(np.isnan(R[:10]))


@needs_cc
def test_static_filter_without_states(tmp_path):
    """Varga 2017 Example 5.10 (triplex): static residuals, NX = 0; every input is tested directly."""
    m = TransferMatrixModel.from_strings([["1/(s+1)"]] * 3, Gd=[["1/(s+2)"]] * 3)
    d = design_structured_residuals(m, faults=["f_y1", "f_y2", "f_y3"], structure=[{"f_y1"}, {"f_y2"}, {"f_y3"}])
    f = realize(d, Ts=1e-3)
    assert f.nx == 0
    emit(f, tmp_path / "tri", "triplex")
    dll = _compile_shared(tmp_path / "tri", "triplex")
    Z = np.array([[1.0, 2.0, 4.0, 0.0], [1.0, np.inf, 4.0, 0.0]])
    R, x, bad = _c_run(dll, "triplex", Z, 0, 3)
    assert bad == 1 and np.allclose(R[0], [-2.0, -3.0, -1.0]) and np.all(np.isnan(R[1]))
    mod = _load_py(tmp_path / "tri" / "triplex.py")
    assert np.allclose(mod.ResidualFilter().run(Z[:1]), R[:1])


@needs_cc
def test_guide_c_example_compiles_and_runs(tmp_path):
    """The complete C program of the user guide (docs/guide/codegen.md), against the committed generated/servo."""
    text = (ROOT / "docs" / "guide" / "codegen.md").read_text()
    block = text.split("```c\n", 1)[1].split("```", 1)[0]
    (tmp_path / "main.c").write_text(block)
    exe = tmp_path / "main"
    subprocess.run([CC, "-O2", "-std=c99", "-Wall", "-Werror", f"-I{ROOT / 'generated' / 'servo'}", str(tmp_path / "main.c"),
                    str(ROOT / "generated" / "servo" / "servo.c"), "-o", str(exe), "-lm"], check=True)
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    r1, r2, r3 = (float(v.split("=")[1]) for v in out.strip().split("  "))
    assert abs(r1) > 4 and abs(r2) < 0.1 and abs(r3) > 4        # the tacho fault lights r1 and r3 (Table 5)


@pytest.mark.parametrize("precision", ["double", "single"])
@pytest.mark.parametrize("use_c", [True, False])
def test_compiled_filter_pickles_and_deep_copies_with_its_state(filt, precision, use_c):
    """A CompiledFilter (a ctypes library) round-trips through pickle and deepcopy in the middle
    of a record: the copy loads the library again (same backend) and continues from the same state with the same
    outputs, bit for bit."""
    import copy
    import pickle

    from fdi_symbolic.codegen import CompiledFilter

    if use_c and CC is None:
        pytest.skip("no C compiler")
    Z = np.random.default_rng(5).normal(size=(400, 3))
    cf = CompiledFilter(filt, use_c=use_c, precision=precision)
    cf.run(Z[:200])
    copies = [pickle.loads(pickle.dumps(cf)), copy.deepcopy(cf)]
    want = cf.run(Z[200:])
    for c in copies:
        assert c.backend == cf.backend == ("c" if use_c else "scipy" if precision == "double" else "python")
        assert np.array_equal(c.run(Z[200:]), want)
        c.reset()
        cf.reset()
        assert np.array_equal(c.run(Z), cf.run(Z))


def _ka_model(tmp_path, a: float):
    """G = [K/(s + a); 1/(s + 2)] with the filter pole at -1: the plant pole -a meets it at a = 1."""
    path = tmp_path / f"ka{a:g}.toml"
    path.write_text(f'name = "ka"\ninputs = ["u"]\noutputs = ["y1", "y2"]\n'
                    f'[parameters.K]\nvalue = 1.5\npositive = true\n[parameters.a]\nvalue = {a!r}\npositive = true\n'
                    '[transfer]\nG = [["K/(s + a)"], ["1/(s + 2)"]]\n[design]\npoles = [-1.0]\n')
    m = TransferMatrixModel.from_file(path)
    return design_structured_residuals(m, **m.design_options())


def test_runtime_parameters_without_parameter_dependent_divisions(tmp_path):
    """No coefficient divides by a - 1: codegen works at the nominal a = 1, and code built at a = 2 run at a = 1
    equals code built at a = 1 (and the numeric realization there)."""
    at1 = realize(_ka_model(tmp_path, 1.0), Ts=0.01)
    at2 = realize(_ka_model(tmp_path, 2.0), Ts=0.01)
    emit(at1, tmp_path / "one", "ka")
    emit(at2, tmp_path / "two", "ka")
    rng = np.random.default_rng(3)
    Z = rng.normal(size=(2000, 3))
    ref = realize(_ka_model(tmp_path, 1.0), params={"K": 1.5, "a": 1.0}, Ts=0.01).simulate(Z)
    R1 = _load_py(tmp_path / "one" / "ka.py").ResidualFilter().run(Z)
    R2 = _load_py(tmp_path / "two" / "ka.py").ResidualFilter({"a": 1.0}).run(Z)
    scale = np.max(np.abs(ref), axis=0)
    assert np.all(np.abs(R1 - ref) <= 1e-9 * scale) and np.all(np.abs(R2 - R1) <= 1e-9 * scale)
    near = _load_py(tmp_path / "two" / "ka.py").ResidualFilter({"a": 1.0 + 1e-10}).run(Z)
    assert np.all(np.abs(near - R1) <= 1e-9 * scale)        # no lost digits next to a = 1 either
    if CC is not None:
        dll = _compile_shared(tmp_path / "two", "ka")
        x, R = np.zeros(at2.nx), np.empty((Z.shape[0], at2.nr))
        p = np.array([1.5, 1.0])
        assert dll["ka_run"](_ptr(x), _ptr(np.ascontiguousarray(Z)), Z.shape[0], _ptr(p), _ptr(R)) == 0
        assert np.all(np.abs(R - R1) <= 1e-9 * scale)


@pytest.mark.parametrize("name", ["numpy", "scipy", "control", "fdi_symbolic", "sympy", "Numpy", "json"])
def test_names_that_shadow_python_modules_refused(filt, tmp_path, capsys, name):
    """A generated NAME.py must not shadow an installed package or a standard module it, or its user, imports."""
    with pytest.raises(CodegenError, match=f"would shadow the (installed Python package|standard C header).*'{name}'"):
        emit(filt, tmp_path / "x", name)
    assert main(["codegen", str(ROOT / "models" / "servo.toml"), "--name", name, "--out", str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "would shadow" in err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


@pytest.mark.parametrize("call, bad, error, match", [
    ("step", "123", TypeError, "z must be a sequence of 3 numbers"),
    ("step", {1.0, 2.0, 3.0}, TypeError, "got set"),
    ("step", {"y1": 1.0, "y2": 2.0, "u": 3.0}, TypeError, "got dict"),
    ("step", None, TypeError, "got NoneType"),
    ("step", 3.0, TypeError, "got float"),
    ("step", [None, 1.0, 2.0], TypeError, "real numbers .* got NoneType None"),
    ("step", ["1", 2.0, 3.0], TypeError, "got str '1'"),
    ("step", [True, 1.0, 2.0], TypeError, "got bool True"),
    ("step", [1.0, 2.0], ValueError, "must have 3 values"),
    ("run", "abc", TypeError, "Z must be an N x 3 array"),
    ("run", None, TypeError, "got NoneType"),
    ("run", [[1.0, 2.0, 3.0], "abc"], TypeError, "row 1 of Z must be a sequence"),
    ("run", [[1.0, 2.0, 3.0], [1.0, None, 3.0]], TypeError, "row 1 of Z must hold 3 real numbers"),
    ("run", np.array([["1", "2", "3"]]), TypeError, "row 0 of Z must hold .* got str"),
    ("run", np.zeros((2, 2)), ValueError, r"shape \(N, 3\)"),
    ("run", np.zeros(3), ValueError, r"shape \(N, 3\)"),
])
def test_generated_python_validates_samples(emitted, call, bad, error, match):
    """Samples are real numbers, the right count: strings, sets, dicts and None are refused with a clear error."""
    f = _load_py(emitted / "servo4.py").ResidualFilter()
    with pytest.raises(error, match=match):
        getattr(f, call)(bad)
    assert f.x == [0.0] * len(f.x)                   # the state is untouched
    good = [[1.0, 2.0, 0.01], [3.0, 4.0, 0.02]]
    ref = f.run(good)
    f.reset()
    assert f.run([(1, 2, np.float64(0.01)), np.array([3.0, 4.0, 0.02])]) == ref
    f.reset()
    assert f.step(np.array([1.0, 2.0, 0.01])) == ref[0] and f.step((3, 4, 0.02)) == ref[1]


@needs_cc
def test_c_run_counts_in_long(tmp_path):
    """The batch loop's count of non-finite samples has the type of n (long): no int overflow past INT_MAX."""
    for name, filt_ in (("servo", None), ("ka", realize(_ka_model(tmp_path, 2.0), Ts=0.01))):
        src = ROOT / "generated" / "servo" if filt_ is None else tmp_path / name
        if filt_ is not None:
            emit(filt_, src, name)
        (tmp_path / "main.c").write_text(
            f'#include <math.h>\n#include "{name}.h"\n'
            f'_Static_assert(sizeof({name}_run(0, 0, 0, 0, 0)) == sizeof(long), "run returns a long");\n'
            f"int main(void) {{ double x[{name.upper()}_NX], Z[4 * {name.upper()}_NZ] = {{0}}, R[4 * {name.upper()}_NR];\n"
            f"  long bad; {name}_reset(x); Z[1] = NAN; Z[3 * {name.upper()}_NZ] = INFINITY;\n"
            f"  bad = {name}_run(x, Z, 4L, 0, R); return bad == 2L ? 0 : 1; }}\n")
        exe = tmp_path / f"main_{name}"
        subprocess.run([CC, "-std=c11", "-Wall", "-Wextra", "-Wconversion", "-Werror", f"-I{src}", str(tmp_path / "main.c"),
                        str(src / f"{name}.c"), "-o", str(exe), "-lm"], check=True, capture_output=True)
        assert subprocess.run([str(exe)]).returncode == 0


def test_generated_python_parameters_per_sample_equal_the_c_step(vehicle_vx):
    """The generated Python's step(z, p) / run(Z, P) and CompiledFilter.run(Z, P) (the C _step(x, z, p, r) per
    sample) agree on a speed ramp; without a compiler the numpy loop gives the same."""
    from fdi_symbolic.codegen import CompiledFilter, python_source

    f = vehicle_vx[3]
    rng = np.random.default_rng(5)
    n = 400
    Z = rng.standard_normal((n, 4)) * [0.05, 1.0, 0.05, 0.02]
    Z[7, 1] = np.nan
    P = f.schedule({"vx": np.linspace(15.0, 35.0, n)}, np.arange(n) * f.Ts)
    cf = CompiledFilter(f)
    Rc = cf.run(Z, P)
    space: dict = {}
    exec(compile(python_source(f, "vehicle"), "<vehicle.py>", "exec"), space)
    py = space["ResidualFilter"]()
    Rp = py.run(Z, P)
    scale = np.nanmax(np.abs(Rc))
    assert np.isnan(Rc[7]).all() and np.isnan(Rp[7]).all()
    assert np.nanmax(np.abs(Rp - Rc)) <= 1e-12 * scale
    py.reset()
    Rs = np.array([py.step(z, p) for z, p in zip(Z, P)])
    assert np.nanmax(np.abs(Rs - Rc)) <= 1e-12 * scale
    py.reset()
    assert np.allclose(py.step(Z[0], {"vx": float(P[0, 0])}), Rc[0], rtol=0, atol=1e-12 * scale)
    assert np.nanmax(np.abs(CompiledFilter(f, use_c=False).run(Z, P) - Rc)) <= 1e-12 * scale
    # constant p: the coefficients fixed at construction
    py.reset()
    assert np.allclose(py.run(Z[:50]), space["ResidualFilter"]({"vx": 25.0}).run(Z[:50], P[:50] * 0 + 25.0),
                       equal_nan=True)
    with pytest.raises(ValueError, match="declared positive"):
        py.step(Z[0], [-3.0])
    with pytest.raises(ValueError, match="one row of parameters per row"):
        py.run(Z, P[:10])
    with pytest.raises(CodegenError, match="shape"):
        cf.run(Z, P[:10])


def test_cli_param_bakes_the_runtime_parameter_code_at_that_value(tmp_path, capsys):
    """`codegen --param vx=10` is the runtime-parameter code evaluated at vx = 10 (same design, same
    pole, which followed the file's nominal 25 m/s), to 1e-9 of each residual's scale; the headers say which pole and
    at which values it followed."""
    from .conftest import vehicle_vx_file

    path = vehicle_vx_file(tmp_path)
    assert main(["codegen", str(path), "--param", "vx=10", "--langs", "c,python", "--out", str(tmp_path / "fixed")]) == 0
    assert main(["codegen", str(path), "--runtime-parameters", "--langs", "python", "--out", str(tmp_path / "rt")]) == 0
    fixed = _load_py(tmp_path / "fixed" / "vehicle_vx.py")
    rt = _load_py(tmp_path / "rt" / "vehicle_vx.py")
    assert fixed.PARAMS == {"vx": 10.0} and fixed.PARAMETERS == () and rt.PARAMETERS == ("vx",)
    rng = np.random.default_rng(0)
    Z = np.cumsum(rng.normal(size=(2000, 4)), axis=0) * [0.01, 0.1, 0.01, 0.002]      # r, ay, r2, delta
    a = np.asarray(fixed.ResidualFilter().run(Z))
    b = np.asarray(rt.ResidualFilter(params={"vx": 10.0}).run(Z))
    scale = np.max(np.abs(b), axis=0)
    assert np.all(scale > 0) and np.max(np.abs(a - b) / scale) < 1e-9
    b25 = np.asarray(rt.ResidualFilter().run(Z))                  # at the nominal 25 m/s: another filter
    assert np.max(np.abs(a - b25) / scale) > 1e-3
    rule = "filter poles at s = -7.24 (the plant's slowest stable pole, to 3 digits; pass poles= to choose), at vx = 25.0"
    assert rule in (tmp_path / "fixed" / "vehicle_vx.h").read_text() and rule in fixed.__doc__
    assert rule in (tmp_path / "rt" / "vehicle_vx.py").read_text()
    capsys.readouterr()


@pytest.mark.parametrize("argv, match", [
    (["--param", "vx"], "--param must be NAME=VALUE"),
    (["--param", "speed=10"], "--param: unknown parameter 'speed'; the model's parameters are \\['vx'\\]"),
    (["--param", "vx=0"], "--param: parameter 'vx' is declared positive"),
    (["--param", "vx=10,vx=12"], "--param vx is given twice"),
    (["--param", "vx=10", "--runtime-parameters"], "--param bakes parameter values into the code"),
])
def test_cli_bad_param(tmp_path, capsys, argv, match):
    import re

    from .conftest import vehicle_vx_file

    path = vehicle_vx_file(tmp_path)
    assert main(["codegen", str(path), "--out", str(tmp_path / "g"), *argv]) == 2
    err = capsys.readouterr().err
    assert re.search(match, err) and err.count("\n") == 1 and not (tmp_path / "g" / "vehicle_vx.py").exists()


def test_single_precision_with_runtime_parameters_is_refused_before_the_design(tmp_path, capsys, monkeypatch):
    """Refused at once, before the vehicle's design (8.4 s) runs, with the same message."""
    import fdi_symbolic.cli as cli

    def no_design(*a, **k):
        raise AssertionError("designed before refusing")

    monkeypatch.setattr(cli, "design_structured_residuals", no_design)
    assert main(["codegen", "models/vehicle.toml", "--runtime-parameters", "--precision", "single",
                 "--out", str(tmp_path / "g")]) == 2
    err = capsys.readouterr().err
    assert "single precision needs the parameters baked in" in err and "'vx'" in err


def test_tidy_casadi_is_the_one_rewriter_of_casadi_c(tmp_path):
    """codegen.c.tidy_casadi: warning-free kernels, inlined kernels, and (what the servo simulator needs) CasADi's
    helpers static inline with fmin/fmax as comparisons; the rewritten code still compiles."""
    import shutil
    import subprocess

    import casadi as ca

    from fdi_symbolic.codegen import tidy_casadi

    x = ca.SX.sym("x", 2)
    cg = ca.CodeGenerator("k", {"with_header": False, "casadi_real": "double", "casadi_int": "long long int",
                                "with_mem": False})
    cg.add(ca.Function("f", [x], [ca.fmax(x[0], x[1]) + ca.fmin(x[0], 0.1) * ca.fabs(x[1])]))
    raw = cg.dump()
    code = tidy_casadi(raw, kernels=1, helpers=True, finite_minmax=True)
    assert "(void)arg; (void)res; (void)iw; (void)w; (void)mem;" in code
    assert "static inline int casadi_f0(" in code and "static int casadi_f0(" not in code
    assert "static inline casadi_real casadi_fmax(" in code and "return x>y ? x : y;" in code
    assert "return fmin(x, y);" not in code
    assert tidy_casadi(raw) == tidy_casadi(raw, "double", kernels=0)       # defaults: only the warning fixes
    assert "static int casadi_f0(" in tidy_casadi(raw)
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc:
        (tmp_path / "k.c").write_text(code)
        subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-c", str(tmp_path / "k.c"), "-o",
                        str(tmp_path / "k.o")], check=True, capture_output=True)


@pytest.mark.parametrize("args, kwargs, match", [
    ((b"code",), {}, "code must be CasADi's generated C as a str, got bytes"),
    (("code", "half"), {}, r"precision must be one of \['double', 'single'\], got 'half'"),
    (("code",), {"kernels": -1}, "kernels must be a count of kernels"),
    (("code",), {"kernels": True}, "kernels must be a count of kernels"),
    (("code",), {"kernels": 1}, "unexpected CasADi code layout"),
])
def test_tidy_casadi_validates_its_input(args, kwargs, match):
    from fdi_symbolic.codegen import tidy_casadi
    from fdi_symbolic.errors import CodegenError

    with pytest.raises(CodegenError, match=match):
        tidy_casadi(*args, **kwargs)


SERVO = ROOT / "models" / "servo.toml"


AWKWARD = ["int", "NULL", "lambda", "double", "class", "HUGE_VAL", "EOF", "errno", "EDOM", "M_PI", "SERVO_NX", "isfinite",
           "match", "c0", "inf_", "None_", "I"]


def _p(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _compile(folder: Path, name: str):
    lib = folder / f"lib{name}.so"
    subprocess.run(["cc", "-O1", "-std=c99", "-shared", "-fPIC", str(folder / f"{name}.c"), "-o", str(lib), "-lm"],
                   check=True, capture_output=True)
    dll = ctypes.CDLL(str(lib))
    P = ctypes.POINTER(ctypes.c_double)
    for fn in ("run",):
        f = dll[f"{name}_{fn}"]
        f.argtypes = [P, P, ctypes.c_long, P, P]
        f.restype = ctypes.c_int
    try:
        f = dll[f"{name}_coefficients"]
        f.argtypes = [P, P]
        f.restype = ctypes.c_int
    except AttributeError:
        pass
    return dll


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(f"gen_{path.stem}_{abs(hash(str(path)))}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@needs_plain_cc
def test_three_tank_runtime_parameter_codegen_is_fast_and_correct(tmp_path):
    """The three-tank plant (h1, h2, h3 from pump flows q1, q2) with runtime parameters: under a minute, and the
    generated C equals the filter realized with the values baked in."""
    path = tmp_path / "threetank.toml"
    path.write_text(THREE_TANK.replace("/D", "/" + THREE_TANK_D))
    t = time.perf_counter()
    assert main(["codegen", str(path), "--out", str(tmp_path / "gen")]) == 0
    assert time.perf_counter() - t < 60.0
    m = TransferMatrixModel.from_file(path)
    d = design_structured_residuals(m, scaling="dc")          # the CLI's default scaling
    ref = realize(d, params=m.nominal, Ts=0.01)
    lib = _compile(tmp_path / "gen", "threetank")
    rng = np.random.default_rng(3)
    Z = np.ascontiguousarray(rng.normal(size=(3000, 5)))
    nx = int(open(tmp_path / "gen" / "threetank.h").read().split("#define THREETANK_NX ")[1].split()[0])
    x, R = np.zeros(nx), np.empty((3000, ref.nr))
    assert lib.threetank_run(_p(x), _p(Z), 3000, None, _p(R)) == 0
    expect = ref.simulate(Z)
    assert np.allclose(R, expect, rtol=1e-8, atol=1e-8 * np.abs(expect).max())


@needs_plain_cc
@pytest.mark.parametrize("runtime", [False, True])
@pytest.mark.parametrize("chunk", range(5))
def test_awkward_parameter_names_compile_and_import(tmp_path, runtime, chunk):
    names = AWKWARD[4 * chunk: 4 * chunk + 4]
    terms = " + ".join(f"{n}" for n in names)
    m = TransferMatrixModel.from_strings([[f"({terms})/(s + 2)"], ["1/(s + 3)"]], name="servo",
                                         params={n: 1.0 + k for k, n in enumerate(names)})
    filt = realize(design_structured_residuals(m), params=None if runtime else m.nominal, Ts=0.01)
    out = tmp_path / "g"
    emit(filt, out, "awk")
    subprocess.run(["cc", "-std=c99", "-Wall", "-Werror", "-c", str(out / "awk.c"), "-o", str(tmp_path / "a.o")],
                   check=True, capture_output=True)
    subprocess.run(["c++", "-fsyntax-only", "-x", "c++", str(out / "awk.h")], check=True, capture_output=True) \
        if shutil.which("c++") else None
    mod = _load(out / "awk.py")
    f = mod.ResidualFilter()
    assert len(f.step([0.0] * filt.nz)) == filt.nr


def test_identifiers_are_unique_and_safe():
    ids = _identifiers(["int", "int_", "lambda", "K1", "NAN"])
    assert len(set(ids.values())) == 5 and ids["K1"] == "K1" and ids["int"] != "int" and ids["int_"] != ids["int"]


@pytest.mark.parametrize("name", ["math", "stdio", "string", "os", "json", "Math", "time", "class", "template",
                                  "NAN", "casadi"])
def test_names_that_shadow_headers_or_modules(servo_filter, tmp_path, name):
    with pytest.raises(CodegenError, match="shadow|reserved|safe identifier"):
        emit(servo_filter, tmp_path, name)
    assert list(tmp_path.iterdir()) == []
    assert safe_name("servo_math") == "servo_math"


@needs_plain_cc
def test_runtime_parameter_without_value_builds(tmp_path):
    m = TransferMatrixModel.from_strings([["K/(s + 2)"], ["1/(s + 3)"]], params={})
    filt = realize(design_structured_residuals(m), params=None, Ts=0.01)
    emit(filt, tmp_path, "noval")
    assert "{ (double)NAN }" in (tmp_path / "noval.h").read_text()
    lib = _compile(tmp_path, "noval")
    c = np.zeros(64)
    assert lib.noval_coefficients(None, _p(c)) == 2                  # no default value: not finite
    assert lib.noval_coefficients(_p(np.array([2.0])), _p(c)) == 0


@needs_plain_cc
def test_runtime_parameters_checked_for_sign_and_stability(tmp_path):
    """Servo with T1 = T2 = -0.001: refused (declared positive, code 3).  A plant whose parameters are not declared
    positive but make the filter unstable: code 4 from the Schur-Cohn-Jury test, ValueError in Python."""
    m = TransferMatrixModel.from_file(SERVO)
    filt = realize(design_structured_residuals(m, normalize="paper"), params=None, Ts=1e-3)
    emit(filt, tmp_path / "a", "srv")
    lib = _compile(tmp_path / "a", "srv")
    c = np.zeros(64)
    order = list(filt.runtime_parameters)
    good = {"K1": 3209.7, "K2": 3209.7, "T1": 0.788, "T2": 0.788}
    bad = {**good, "T1": -0.001, "T2": -0.001}
    assert lib.srv_coefficients(_p(np.array([good[k] for k in order])), _p(c)) == 0
    assert lib.srv_coefficients(_p(np.array([bad[k] for k in order])), _p(c)) == 3
    mod = _load(tmp_path / "a" / "srv.py")
    with pytest.raises(ValueError, match="declared positive"):
        mod.ResidualFilter(bad)
    # the same plant with a parameter of free sign in the pole: a = -2 makes s - 2 the "stable" pole
    m2 = TransferMatrixModel.from_strings([["1/(s + a)"], ["2/(s + 3)"]], params={"a": 1.0})
    with pytest.warns(StabilityWarning, match="cannot prove"):
        f2 = realize(design_structured_residuals(m2, normalize="paper"), params=None, Ts=0.01)
    emit(f2, tmp_path / "b", "freea")
    lib2 = _compile(tmp_path / "b", "freea")
    assert lib2.freea_coefficients(_p(np.array([1.0])), _p(c)) == 0
    assert lib2.freea_coefficients(_p(np.array([-2.0])), _p(c)) == 4
    Z = np.ascontiguousarray(np.ones((50, f2.nz)))
    x, R = np.zeros(f2.nx), np.empty((50, f2.nr))
    assert lib2.freea_run(_p(x), _p(Z), 50, _p(np.array([-2.0])), _p(R)) == 50 and np.isnan(R).all()
    mod2 = _load(tmp_path / "b" / "freea.py")
    with pytest.raises(ValueError, match="unstable"):
        mod2.ResidualFilter({"a": -2.0})


@pytest.mark.parametrize("seed", range(6))
def test_schur_test_agrees_with_roots(tmp_path, seed):
    from fdi_symbolic.codegen.python import _PY_SCHUR

    ns: dict = {}
    exec(_PY_SCHUR, ns)  # the function the generated modules carry
    rng = np.random.default_rng(seed)
    for _ in range(200):
        n = int(rng.integers(1, 7))
        roots = rng.uniform(0.3, 1.2, n) * np.exp(1j * rng.uniform(0, np.pi, n))
        poly = np.real(np.poly(np.concatenate([roots, roots.conj()])))[1:]
        expect = bool(np.all(np.abs(np.roots(np.concatenate([[1.0], poly]))) < 1))
        assert ns["schur_stable"](list(poly)) == expect


@needs_plain_cc
def test_compiled_filter_cache_is_verified(servo_filter, tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("FDI_SYMBOLIC_CACHE", str(cache))
    CompiledFilter(servo_filter, name="vf")
    assert (os.stat(cache).st_mode & 0o777) == 0o700
    libs = list(cache.glob("libvf_*.so"))
    assert len(libs) == 1 and libs[0].with_suffix(".so.sha256").exists()
    planted = cache / "planted"
    planted.write_bytes(b"\x7fELF not the library we built")
    os.replace(planted, libs[0])                                   # a planted file of the right name (new inode)
    cf = CompiledFilter(servo_filter, name="vf")                   # rebuilt, not loaded
    assert libs[0].read_bytes()[:4] == b"\x7fELF" and b"not the library" not in libs[0].read_bytes()
    assert cf.backend == "c" and cf.run(np.zeros((3, 3))).shape == (3, 3)
    cache.chmod(0o777)                                             # opened to others: its mode is left alone,
    CompiledFilter(servo_filter, name="vf")                        # the libraries go to a private subfolder
    assert (os.stat(cache).st_mode & 0o777) == 0o777
    assert (os.stat(cache / f"fdi-symbolic-{os.getuid()}").st_mode & 0o777) == 0o700


@pytest.mark.parametrize("name, match", [
    ("x" * 64, r"it has 64 characters, at most 63"),
    ("con", r"reserved device name on Windows"),
    ("AUX", r"reserved device name on Windows"),
    ("com1", r"reserved device name on Windows"),
])
def test_names_too_long_or_reserved_by_a_file_system_are_refused_with_the_reason(filt, tmp_path, name, match):
    """A name over 63 characters says its length; Windows' device names (con, aux, nul, com1 ...) are refused in
    any case, before anything is written."""
    with pytest.raises(CodegenError, match=match):
        emit(filt, tmp_path / "x", name)
    assert not (tmp_path / "x").exists()
    assert safe_name("x" * 63) == "x" * 63 and safe_name("console") == "console"


@pytest.mark.skipif(CC is None, reason="no C compiler")
@pytest.mark.parametrize("flag", ["-ffast-math", "-ffinite-math-only"])
def test_generated_c_refuses_to_compile_where_its_nan_guard_would_be_removed(emitted, tmp_path, flag):
    """-ffast-math and -ffinite-math-only let the compiler remove the test that returns 1 at a NaN or inf sample
    (every later residual would then be NaN): the generated .c stops with #error saying why; without the flag it
    compiles."""
    src = emitted / "servo4.c"
    bad = subprocess.run([CC, "-std=c99", "-O2", flag, "-c", str(src), "-o", str(tmp_path / "a.o")],
                         capture_output=True, text=True)
    assert bad.returncode != 0 and "without -ffast-math / -ffinite-math-only" in bad.stderr
    ok = subprocess.run([CC, "-std=c99", "-O2", "-c", str(src), "-o", str(tmp_path / "b.o")], capture_output=True,
                        text=True)
    assert ok.returncode == 0, ok.stderr


def test_renamed_parameters_never_take_another_parameters_name(tmp_path):
    """Parameters ``int`` and ``int_``: ``int_`` keeps its own name in C and Python, ``int`` (a C keyword) becomes
    ``int__``, and the header's struct says which field holds which parameter (``p.int_ = 7`` sets ``int_``)."""
    import re

    m = TransferMatrixModel.from_strings([["int/(s + 2)"], ["int_/(s + 3)"]], params={"int": 2.0, "int_": 5.0})
    filt = realize(design_structured_residuals(m), params=None, Ts=0.01)
    emit(filt, tmp_path, "pnames")
    header = (tmp_path / "pnames.h").read_text()
    fields = dict(re.findall(r"^\s+double (\w+);(?:\s+/\* (\w+) \*/)?", header, flags=re.M))
    assert fields["int_"] == "" and fields["int__"] == "int"
    assert _identifiers(["int_", "int"]) == {"int_": "int_", "int": "int__"}


@pytest.mark.skipif(CC is None, reason="no C compiler")
def test_a_c_file_refuses_a_header_of_another_generation(filt, tmp_path):
    """The header defines NAME_GENERATION (from both texts) and the .c checks it: ``make`` during a code generation
    cannot compile a new .c against an old .h; the same filter gives the same number (reproducible)."""
    a, b = tmp_path / "a", tmp_path / "b"
    emit(filt, a, "gen")
    other = realize(design_structured_residuals(TransferMatrixModel.from_file(SERVO), normalize="paper"),
                    params=DISTINCT, Ts=2e-3)
    emit(other, b, "gen")
    assert (a / "gen.h").read_text() != (b / "gen.h").read_text()
    emit(filt, tmp_path / "again", "gen")
    assert (tmp_path / "again" / "gen.h").read_text() == (a / "gen.h").read_text()
    (b / "gen.h").replace(a / "gen.h")                       # the old header beside the new source
    out = subprocess.run([CC, "-std=c99", "-c", str(a / "gen.c"), "-o", str(tmp_path / "x.o")], capture_output=True,
                         text=True)
    assert out.returncode != 0 and "from different code generations" in out.stderr


def test_two_models_in_one_folder_keep_their_manifests_and_names_differing_in_case_are_refused(filt, tmp_path):
    """One manifest per model (``NAME.manifest.json``): a second model generated into the folder leaves the first's;
    a name that differs from a model's in the folder only in case (same include guard, the same files on a
    case-insensitive file system) is refused before anything is written."""
    emit(filt, tmp_path, "servo_a")
    emit(filt, tmp_path, "servo_b")
    assert {p.name for p in tmp_path.glob("*.manifest.json")} == {"servo_a.manifest.json", "servo_b.manifest.json"}
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(CodegenError, match=r"holds servo_a\.\w+ of the model 'servo_a': 'SERVO_A' differs from it only "
                                           r"in case"):
        emit(filt, tmp_path, "SERVO_A")
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_readers_of_a_generated_folder_never_take_a_mixed_set(filt, tmp_path):
    """``read_generated`` checks every file against the manifest's SHA-256: a folder caught half-way through a
    replacement (a new .c beside the old manifest) is refused, a whole set is read."""
    from fdi_symbolic.codegen.generate import read_generated

    emit(filt, tmp_path / "a", "mix")
    emit(realize(design_structured_residuals(TransferMatrixModel.from_file(SERVO), normalize="paper"),
                 params=DISTINCT, Ts=2e-3), tmp_path / "b", "mix")
    assert set(read_generated(tmp_path / "a", "mix")) == {"mix.c", "mix.h", "mix.py", "mix.manifest.json"}
    (tmp_path / "b" / "mix.c").replace(tmp_path / "a" / "mix.c")
    with pytest.raises(CodegenError, match=r"mix\.c differ from the manifest of 'mix'"):
        read_generated(tmp_path / "a", "mix")
    with pytest.raises(CodegenError, match="no complete generated set"):
        read_generated(tmp_path / "none", "mix")


# ------------------------------------------------------------------- the operating point and the measured accuracy
def test_generated_code_states_the_operating_point_it_takes_z_about(tmp_path):
    """The generated files state the operating point the filter's inputs are taken about (the servo's PWM that
    balances its Coulomb friction, ``[runtime] operating_point = { u = 0.00426 }``): ``SERVO_Z0`` in C, ``Z0`` in
    Python, and a header line saying the code subtracts nothing.  The Python module run on ``z - Z0`` of an absolute
    record gives the monitor's residuals of that record (the monitor subtracts the operating point itself)."""
    from fdi_symbolic.codegen.generate import codegen_filter, write_model_code
    from fdi_symbolic.monitor import ResidualMonitor
    from fdi_symbolic.plant import simulate_model

    path = ROOT / "models" / "servo.toml"
    out = tmp_path / "servo"
    write_model_code(path, out=out)
    h = (out / "servo.h").read_text()
    assert "#define SERVO_Z0 { 0.0, 0.0, 0.00426 }" in h
    assert "operating point z0 ([runtime] operating_point: u = 0.00426, 0 for the others): the code subtracts nothing" in h
    mod = _load_py(out / "servo.py")
    assert mod.Z0 == (0.0, 0.0, 0.00426) and "Z0" in mod.__all__
    m = TransferMatrixModel.from_file(path)
    Ts = m.sample_time
    t = np.arange(2000) * Ts
    u = (0.00426 + 0.05 * (t > 0.5))[:, None]
    rec = simulate_model(m, u, Ts, seed=3)
    assert np.allclose(rec.u[:10, 0], 0.00426)                            # the record is absolute
    filt, _ = codegen_filter(m)
    mon = ResidualMonitor(filt, np.ones(filt.nr))
    Z = np.hstack([rec.y, rec.u])
    r_code = np.asarray(mod.ResidualFilter().run(Z - np.asarray(mod.Z0)))
    r_mon = mon.run(rec).residuals
    assert np.max(np.abs(r_code - r_mon)) <= 1e-9 * max(1.0, np.max(np.abs(r_mon)))
    r_raw = np.asarray(mod.ResidualFilter().run(Z))                      # without subtracting: a different answer
    assert np.max(np.abs(r_raw - r_mon)) > 1e-3


def test_double_precision_code_states_its_measured_accuracy(tmp_path):
    """Double-precision code states what it was measured to cost, against an extended-precision reference, in the
    header and the manifest; the stated bound is at least the error measured again independently (``check_accuracy``
    on a different record length)."""
    import json

    from fdi_symbolic.codegen.accuracy import check_accuracy
    from fdi_symbolic.codegen.generate import codegen_filter, write_model_code

    path = ROOT / "models" / "servo.toml"
    out = tmp_path / "servo"
    write_model_code(path, out=out)
    h = (out / "servo.h").read_text()
    assert "double precision" in h and "Measured against long double" in h
    assert "worst |r double - r long double| as a fraction of the threshold: r1: <= " in h
    man = json.loads((out / "servo.manifest.json").read_text())
    stated = man["measured_precision"]["worst_fraction_of_threshold_at_most"]
    assert set(stated) == {"r1", "r2", "r3"} and all(0 < v < 1e-6 for v in stated.values())
    m = TransferMatrixModel.from_file(path)
    filt, _ = codegen_filter(m)
    again = check_accuracy(m, filt, "double", n=50_000).double
    assert all(v <= stated[r] for r, v in zip(again.residuals, again.fraction))
