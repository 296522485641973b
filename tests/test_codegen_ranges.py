"""Generated code on invalid samples (``emit``, :mod:`fdi_symbolic.codegen`): a z holding NaN or inf, or a finite
value outside its signal's declared range (the model file's ``[signals]``), is skipped as
``ResidualMonitor.step`` skips it.  On a record of the three tanks with out-of-range samples, a NaN, an inf and a
value exactly at a bound, the generated Python and the C (built with ASan/UBSan) give the monitor's residuals, flags,
robust thresholds and sequential statistics sample by sample, in double and single precision; the servo's bounds
are its ranges less the operating point; a model without ranges gets the finite check alone; the Python module's
``__all__`` lists every public name it defines.
"""

from __future__ import annotations

import importlib.util
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
from scipy.signal import lfilter

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.codegen import c_source, emit, generated_files, python_source
from fdi_symbolic.modelerror import ModelErrorBound
from fdi_symbolic.monitor import ResidualMonitor
from fdi_symbolic.numerics import tustin_tf
from fdi_symbolic.sequential import CusumTest
from fdi_symbolic.thresholds import noise_thresholds

from .test_codegen_sequential import sanitized_build

ROOT = Path(__file__).resolve().parent.parent
CC = shutil.which("cc")
TS = 0.5
MASK = 120.0            # the tanks' [runtime] mask
#: the invalid samples of the record: (sample, signal index, value); h in m within [-0.5, 2], q in m^3/s within
#: [0, 0.1].  Samples 700 and 1150 hold a value exactly at a bound: in range, filtered.
INVALID = [(300, 0, 2.5), (301, 0, 2.5), (480, 3, -0.01), (650, 1, math.nan), (820, 2, math.inf), (905, 4, 0.15),
           (1000, 2, -0.6), (1001, 1, -math.inf), (1210, 0, 3.0)]
AT_BOUND = [(700, 3, 0.1), (1150, 4, 0.0)]


@pytest.fixture(scope="module")
def tanks():
    m = TransferMatrixModel.from_file(ROOT / "models" / "three_tank.toml")
    d = design_structured_residuals(m)
    f = realize(d, params=m.nominal, Ts=TS)
    b = ModelErrorBound(d, TS, plant="tustin")
    th = noise_thresholds(f, m.noise, 0.1, allowance=b.noise_terms(m.noise))
    return m, f, b, th, CusumTest(f, m.noise, hours=30.0)


def _record(m, n=1500):
    """``Z = [h1, h2, h3, q1, q2]`` of the nominal tanks (each entry Tustin-discretized), the declared noise on the
    levels, a 3 cm offset of h1 from 2/3 of the record, then the samples of INVALID and AT_BOUND."""
    t = np.arange(n) * TS
    u = np.column_stack([0.04 + 0.01 * np.sin(2 * np.pi * t / 300), 0.03 + 0.01 * (t > 200)])
    sub = {m.parameter(k): sp.Rational(repr(v)) for k, v in m.nominal.items()}
    Y = np.zeros((n, m.ny))
    for i in range(m.ny):
        for j in range(u.shape[1]):
            num, den = sp.fraction(sp.cancel(m.G[i, j].subs(sub)))
            if num != 0:
                b, a = tustin_tf(np.array(sp.Poly(num, m.s).all_coeffs(), float),
                                 np.array(sp.Poly(den, m.s).all_coeffs(), float), TS)
                Y[:, i] += lfilter(b, a, u[:, j])
    rng = np.random.default_rng(11)
    for i, name in enumerate(m.outputs):
        Y[:, i] += m.noise[name] * rng.standard_normal(n)
    Y[2 * n // 3:, 0] += 0.03
    Z = np.column_stack([Y, u])
    for k, j, v in INVALID + AT_BOUND:
        if k < n:
            Z[k, j] = v
    return Z


def _module(path: Path, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _monitor(f, m, b, th, test, Z):
    """The monitor, sample by sample: residuals, flags and valid of ``step`` (noise thresholds), the robust
    thresholds and states of ``run`` (with the bound), and the sequential statistics g and flags of ``step``."""
    ny = m.ny
    mon = ResidualMonitor(f, th, mask=MASK)
    steps = [mon.step(z[:ny], z[ny:]) for z in Z]
    R = np.array([s.residuals for s in steps])
    F = np.array([s.flags for s in steps])
    valid = np.array([s.valid for s in steps])
    res = ResidualMonitor(f, th, mask=MASK, upper=b).run(Z)
    seq = ResidualMonitor(f, np.ones(f.nr), mask=MASK, upper=b, sequential=test)
    G, FS = [], []
    for z in Z:
        s = seq.step(z[:ny], z[ny:])
        G.append(np.maximum(seq._seq_state.p, seq._seq_state.m) / test.h)
        FS.append(s.flags)
    return R, F, valid, res.extra["upper_thresholds"], res.extra["states"], np.array(G), np.array(FS)


def _python(mod, Z):
    """The generated Python's residuals, robust thresholds and cusum (g, fired), chained as a target runs them."""
    filt, thr, cu = mod.ResidualFilter(), mod.Thresholds(), mod.Cusum()
    R, J, G, FS = [], [], [], []
    for k, z in enumerate(Z):
        r = filt.step(z)
        R.append([float(v) for v in r])
        J.append([float(v) for v in thr.step(z)])
        fired, g = cu.step(z, r, k * TS >= MASK)
        G.append([float(v) for v in g])
        FS.append(fired)
    return np.array(R), np.array(J), np.array(G), np.array(FS)


def _c(tmp_path: Path, name: str, Z):
    """The same from the generated C, with _step's return code (1: the sample skipped)."""
    N = name.upper()
    main = tmp_path / f"main_{name}.c"
    main.write_text(f"""#include <stdio.h>
#include "{name}.h"
int main(void) {{
    {name}_real x[{N}_NX], s[{N}_NS], q[{N}_CUSUM_NQ], z[{N}_NZ], r[{N}_NR], J[{N}_NR], g[{N}_NR];
    double zd[{N}_NZ];
    int fired[{N}_NR], i, k, ret;
    {name}_reset(x);
    {name}_thresholds_reset(s);
    {name}_cusum_reset(q);
    for (i = 0; i < {N}_NR; ++i) g[i] = J[i] = 0;
    for (k = 0;; ++k) {{
        for (i = 0; i < {N}_NZ; ++i) if (scanf("%lf", &zd[i]) != 1) return 0;
        for (i = 0; i < {N}_NZ; ++i) z[i] = ({name}_real)zd[i];
        ret = {name}_step(x, z, NULL, r);
        {name}_thresholds(s, z, J);
        {name}_cusum(q, z, r, k * {N}_TS >= {MASK!r}, fired, g);
        printf("%d", ret);
        for (i = 0; i < {N}_NR; ++i) printf(" %.17g %.17g %.17g %d", (double)r[i], (double)J[i], (double)g[i], fired[i]);
        printf("\\n");
    }}
}}
""")
    exe = sanitized_build(main, tmp_path, name, f"run_{name}")
    text = "\n".join(" ".join(repr(float(v)) if np.isfinite(v) else str(v) for v in z) for z in Z) + "\n"
    run = subprocess.run([str(exe)], input=text, capture_output=True, text=True, check=True)
    vals = np.array([[float(v) for v in line.split()] for line in run.stdout.splitlines()])
    assert vals.shape == (len(Z), 1 + 4 * Z.shape[1])
    return vals[:, 0].astype(int), vals[:, 1::4], vals[:, 2::4], vals[:, 3::4], vals[:, 4::4].astype(int)


def _states(R, J, th, after):
    """The robust state per residual (1 above J, 0 at or below a noise threshold equal to J, else 2) as the monitor's
    run sets it without debounce, from residuals R and thresholds J."""
    absr = np.abs(np.nan_to_num(R, nan=0.0))
    ok = np.all(np.isfinite(R), axis=1)[:, None] & after[:, None]
    high, low = (absr > J) & ok, (absr > th[None, :]) & ok
    return np.where(high, 1, np.where(~low & (J <= th[None, :]), 0, 2))


def test_three_tanks_double_equals_the_monitor(tanks, tmp_path):
    """Double precision: the generated Python and C skip exactly the samples the monitor calls invalid (NaN
    residuals; C's _step returns 1), equal its residuals within 1e-9 of their scale with identical noise flags, its
    robust thresholds within 1e-9 (relative) and states, and its sequential statistics within 1e-9 of h with
    identical decisions; the flags fire after the fault and the bound moves."""
    m, f, b, th, test = tanks
    Z = _record(m)
    R0, F0, valid, J0, S0, G0, FS0 = _monitor(f, m, b, th, test, Z)
    bad = sorted({k for k, _, _ in INVALID})
    assert np.flatnonzero(~valid).tolist() == bad                  # the at-bound samples are filtered
    assert F0[2 * len(Z) // 3:].any() and not F0[:2 * len(Z) // 3].any() and (S0 == 1).any()
    assert FS0.any() and np.ptp(J0[valid], axis=0).min() > 0
    emit(f, tmp_path, "tnkr", thresholds=th, envelope=b, sequential=test)
    mod = _module(tmp_path / "tnkr.py", "tnkr_gen")
    after = np.arange(len(Z)) * TS >= MASK
    scale = np.nanmax(np.abs(R0))
    R, J, G, FS = _python(mod, Z)
    assert np.array_equal(np.isnan(R).any(axis=1), ~valid) and np.nanmax(np.abs(R - R0)) <= 1e-9 * scale
    assert np.array_equal(((np.abs(np.nan_to_num(R)) > th) & after[:, None]).astype(int), F0)
    assert np.max(np.abs(J - J0) / J0) <= 1e-9 and np.array_equal(_states(R, J, th, after), S0)
    assert np.max(np.abs(G - G0)) <= 1e-9 and np.array_equal(FS, FS0)
    if CC is None:
        pytest.skip("no C compiler")
    ret, Rc, Jc, Gc, FSc = _c(tmp_path, "tnkr", Z)
    assert np.array_equal(ret == 1, ~valid) and np.array_equal(np.isnan(Rc).any(axis=1), ~valid)
    assert np.nanmax(np.abs(Rc - R0)) <= 1e-9 * scale
    assert np.max(np.abs(Jc - J0) / J0) <= 1e-9 and np.array_equal(_states(Rc, Jc, th, after), S0)
    assert np.max(np.abs(Gc - G0)) <= 1e-9 and np.array_equal(FSc, FS0)


def test_three_tanks_single_precision_skips_the_same_samples(tanks, tmp_path):
    """Single precision (the tanks' own): the float C and its float32 Python emulation agree bit for bit, skip the
    monitor's invalid samples and no others, and stay within 1e-4 of h of the monitor's sequential statistics."""
    m, f, b, th, test = tanks
    Z = _record(m)
    R0, _, valid, J0, _, G0, _ = _monitor(f, m, b, th, test, Z)
    emit(f, tmp_path, "tnkf", thresholds=th, envelope=b, sequential=test, precision="single")
    assert "#define TNKF_ZMIN { -0.5f, -0.5f, -0.5f, 0.0f, 0.0f }" in (tmp_path / "tnkf.h").read_text()
    R, J, G, FS = _python(_module(tmp_path / "tnkf.py", "tnkf_gen"), Z)
    assert np.array_equal(np.isnan(R).any(axis=1), ~valid)
    err = float(np.max(np.abs(G - G0)))
    print(f"three tanks, single precision, out-of-range samples: max |g - g_monitor| = {err:.2e} h")
    assert err <= 1e-4 and np.max(np.abs(J - J0) / J0) <= 1e-4
    if CC is None:
        pytest.skip("no C compiler")
    ret, Rc, Jc, Gc, FSc = _c(tmp_path, "tnkf", Z)
    assert np.array_equal(ret == 1, ~valid)
    assert np.array_equal(Rc, R, equal_nan=True) and np.array_equal(Jc, J) and np.array_equal(Gc, G)
    assert np.array_equal(FSc, FS)


def test_servo_bounds_are_the_ranges_less_the_operating_point(tmp_path):
    """The servo's u in [-1, 1] about z0 = 0.00426: the code takes z - z0 and checks it against [-1.00426, 0.99574];
    a u at either end of its range is filtered, one beyond it skipped, as the monitor does with the raw u."""
    m = TransferMatrixModel.from_file(ROOT / "models" / "servo.toml")
    f = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=1e-3)
    emit(f, tmp_path, "srvr")
    mod = _module(tmp_path / "srvr.py", "srvr_gen")
    assert mod.ZMIN == (-10000.0, -10000.0, -1.0 - 0.00426) and mod.ZMAX == (10000.0, 10000.0, 1.0 - 0.00426)
    raw = np.array([[30.0, 30.0, 0.01]] * 12)
    raw[3, 2], raw[5, 2], raw[7, 2], raw[8, 2], raw[10, 0] = 1.0, -1.0, 1.001, -1.001, 10000.5
    mon = ResidualMonitor(f, [1.0, 1.0, 1.0], mask=0.0)
    steps = [mon.step(z[:2], z[2:]) for z in raw]
    valid = np.array([s.valid for s in steps])
    assert np.flatnonzero(~valid).tolist() == [7, 8, 10]
    Zg = raw - np.array(mod.Z0)
    filt = mod.ResidualFilter()
    R = np.array([filt.step(z) for z in Zg])
    R0 = np.array([s.residuals for s in steps])
    assert np.array_equal(np.isnan(R).any(axis=1), ~valid) and np.nanmax(np.abs(R - R0)) <= 1e-9
    if CC is None:
        pytest.skip("no C compiler")
    main = tmp_path / "main_srvr.c"
    main.write_text('#include <stdio.h>\n#include "srvr.h"\nint main(void) {\n'
                    "    double x[SRVR_NX], z[SRVR_NZ], r[SRVR_NR];\n    srvr_reset(x);\n"
                    '    while (scanf("%lf %lf %lf", &z[0], &z[1], &z[2]) == 3) {\n'
                    '        int ret = srvr_step(x, z, NULL, r);\n        printf("%d %.17g\\n", ret, r[0]);\n    }\n'
                    "    return 0;\n}\n")
    exe = tmp_path / "srvr"
    subprocess.run([CC, "-std=c99", "-Wall", "-Werror", str(main), str(tmp_path / "srvr.c"), "-I", str(tmp_path), "-o",
                    str(exe), "-lm"], check=True, capture_output=True)
    out = subprocess.run([str(exe)], input="\n".join(" ".join(repr(float(v)) for v in z) for z in Zg) + "\n",
                         capture_output=True, text=True, check=True).stdout.split()
    ret, r1 = np.array(out[0::2], int), np.array(out[1::2], float)
    assert np.array_equal(ret == 1, ~valid) and np.nanmax(np.abs(r1 - R0[:, 0])) <= 1e-9
    assert "#define SRVR_ZMAX { 10000.0, 10000.0, 0.99574 }" in (tmp_path / "srvr.h").read_text()


def test_a_model_without_ranges_gets_the_finite_check_alone(tanks):
    """Without declared ranges (or with ranges=False) the code has no bounds and checks only that z is finite;
    the monitor's compiled filter is built without them, so a monitor with wider ranges= filters a sample beyond
    the declared ones."""
    m, f, b, th, test = tanks
    files = generated_files(f, "tnk", thresholds=th, envelope=b, sequential=test)
    assert "TNK_ZMIN" in files["tnk.h"] and "ZMIN = " in files["tnk.py"]
    c_off, py_off = c_source(f, "tnk", ranges=False), python_source(f, "tnk", ranges=False)
    assert "zmin" not in c_off and "ZMIN" not in py_off
    saved = dict(m.signal_ranges)
    try:
        m.signal_ranges = {k: (-1e12, 1e12) for k in saved}
        plain = generated_files(f, "tnk", thresholds=th, envelope=b, sequential=test)
        assert c_source(f, "tnk") == c_off and python_source(f, "tnk") == py_off
    finally:
        m.signal_ranges = saved
    assert "ZMIN" not in plain["tnk.h"] + plain["tnk.py"] and "zmin" not in plain["tnk.c"]
    assert "if not (isfinite(z0) and isfinite(z1) and isfinite(z2) and isfinite(z3) and isfinite(z4)):" in plain["tnk.py"]
    Z = _record(m, 400)
    Z[300, 0] = 2.5
    assert not ResidualMonitor(f, th, mask=MASK).step(Z[300, :3], Z[300, 3:]).valid
    assert np.isfinite(ResidualMonitor(f, th, mask=MASK, ranges={"h1": (-5.0, 5.0)}).residuals(Z)[300]).all()


def test_all_lists_every_public_name(tanks, tmp_path):
    """``__all__`` of the generated module lists every public name it defines, Thresholds and Cusum among them where
    they are emitted, and ``from module import *`` gives them."""
    m, f, b, th, test = tanks
    emit(f, tmp_path / "all", "tnka", thresholds=th, envelope=b, sequential=test)
    emit(f, tmp_path / "one", "tnko", langs=("python",))
    imported = {"isfinite", "nan", "Real", "F"}
    for folder, name, classes in ((tmp_path / "all", "tnka", {"Thresholds", "Cusum"}), (tmp_path / "one", "tnko", set())):
        mod = _module(folder / f"{name}.py", f"{name}_gen")
        public = {n for n in vars(mod) if not n.startswith("_")} - imported
        assert len(mod.__all__) == len(set(mod.__all__)) and set(mod.__all__) == public
        assert classes <= public and not ({"Thresholds", "Cusum"} - classes) & public
        sys.path.insert(0, str(folder))
        try:
            space: dict = {}
            exec(f"from {name} import *", space)
        finally:
            sys.path.remove(str(folder))
            sys.modules.pop(name, None)
        assert {"ResidualFilter", "ZMIN", "ZMAX", "METHOD", *classes} <= set(space)
        assert (space.get("Cusum") is not None) is bool(classes)


if __name__ == "__main__":      # pragma: no cover
    sys.exit(pytest.main([__file__, "-q", "-s"]))
