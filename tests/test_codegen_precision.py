"""Single-precision generated code (``fdi_symbolic.codegen.precision``): float C, its float32 Python emulation,
accuracy against double on long records, warning-free builds under strict flags, and the Cortex-M4F cross build
(no double-precision calls).
"""

import ctypes
import importlib.util
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.cli import main
from fdi_symbolic.codegen import CompiledFilter, c_source, emit, python_source
from fdi_symbolic.codegen.accuracy import measure_precision, precision_record, standard_report
from fdi_symbolic.codegen.precision import check_precision, delta_form, float32_literal
from fdi_symbolic.errors import CodegenError, ModelError

ROOT = Path(__file__).resolve().parent.parent
CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")
STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wconversion", "-Wdouble-promotion", "-Wshadow", "-pedantic",
          "-Werror"]


@pytest.fixture(scope="module")
def servo():
    m = TransferMatrixModel.from_file(ROOT / "models" / "servo.toml")
    return m, realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)


@pytest.fixture(scope="module")
def tanks():
    """The 3-output, 2-input three-tank model with a disturbance (tests/test_example_three_tank.py's plant)."""
    m = TransferMatrixModel.from_file(ROOT / "models" / "three_tank.toml")
    assert m.nd >= 1 and len(m.outputs) == 3
    return m, realize(design_structured_residuals(m), params=m.nominal)


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem + "_f32", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("v, lit", [(0.1, "0.1f"), (3.0, "3.0f"), (-2.0353202282815475, "-2.0353203f"),
                                    (1e-20, "1e-20f"), (float("nan"), "NAN")])
def test_float32_literals(v, lit):
    assert float32_literal(v) == lit
    if lit != "NAN":
        assert np.float32(float(lit[:-1])) == np.float32(v)     # reads back as the same binary32


def test_float32_literal_refuses_what_does_not_fit():
    with pytest.raises(CodegenError, match="does not fit single precision"):
        float32_literal(1e39)


@pytest.mark.parametrize("precision, form, match", [
    ("half", None, "precision must be one of"),
    ("single", "modal", "form must be one of"),
])
def test_bad_precision_arguments(precision, form, match):
    with pytest.raises(CodegenError, match=match):
        check_precision(precision, form)


def test_defaults_per_precision():
    assert check_precision("double") == ("double", "direct")
    assert check_precision("single") == ("single", "compensated")


def test_delta_form_is_a_minus_identity(servo):
    _, f = servo
    d = delta_form(f)
    assert np.array_equal(d.A, f.A - np.eye(f.nx)) and d.B is f.B


def test_single_refuses_runtime_parameters(servo, tmp_path):
    m, _ = servo
    f = realize(design_structured_residuals(m, normalize="paper"), Ts=0.001)    # parameters at run time
    with pytest.raises(CodegenError, match="single precision needs the parameters baked in"):
        emit(f, tmp_path, "srv", precision="single")


def test_model_file_precision_is_checked(tmp_path):
    text = (ROOT / "models" / "servo.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('method = "tustin"\n', 'method = "tustin"\nprecision = "half"\n', 1))
    with pytest.raises(ModelError, match=r"\[codegen\] precision = 'half'"):
        TransferMatrixModel.from_file(bad)


def test_single_c_has_no_double_anywhere(servo):
    _, f = servo
    src = c_source(f, "srv", "single")
    assert "double" not in src
    body = src[src.index("int casadi_f0("):]
    literals = re.findall(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?f?)(?![\w.])", body)
    assert literals and all(x.endswith("f") for x in literals), [x for x in literals if not x.endswith("f")]


@needs_cc
@pytest.mark.parametrize("which", ["servo", "tanks"])
def test_c_float_equals_python_float32_bit_for_bit(which, request, tmp_path):
    m, f = request.getfixturevalue(which)
    Z, _ = precision_record(m, f, n=20_000)
    c = CompiledFilter(f, precision="single")
    assert c.backend == "c"
    emit(f, tmp_path, "flt", precision="single", langs=("python",))
    mod = _load(tmp_path / "flt.py")
    assert mod.PRECISION == "single" and mod.FORM == "compensated"
    py = mod.ResidualFilter().run(Z)
    assert py.dtype == np.float32
    assert np.array_equal(c.run(Z), py)                      # the same binary32 operations, in the same order
    one = mod.ResidualFilter()
    assert np.array_equal(np.array([one.step(z) for z in Z[:50]], dtype=np.float32), py[:50])


@needs_cc
def test_servo_single_precision_accuracy_on_the_paper_faults(servo):
    """1e6 samples of the closed-loop servo (the paper's tacho and encoder offsets, an actuator fault, reference
    steps), thresholds of experiment 1: the compensated form stays below 1e-3 of every threshold; the direct form
    (what a plain float loop computes) does not, and the plain delta form lies between."""
    from fdi_symbolic import servo as sv
    from fdi_symbolic.servo.experiments import setup_experiment1

    _, f = servo
    faults = [[sv.SensorOffset("tacho", 5.0, t0=100.0)], [sv.SensorOffset("encoder", 5.0, t0=100.0)],
              [sv.ActuatorGain(0.7, t0=100.0)], []]
    recs = sv.simulate_many(4, duration=250.0, seeds=[1, 2, 3, 4], faults=faults,
                            reference=lambda t: 30.0 + 20.0 * ((t // 20) % 2))
    Z = np.vstack([r.z() for r in recs])
    assert Z.shape[0] == 1_000_000
    th = setup_experiment1().thresholds
    rep = {form: measure_precision(f, Z, th, form=form) for form in ("direct", "delta", "compensated")}
    assert np.all(rep["compensated"].fraction <= 1e-3), rep["compensated"].fraction
    assert rep["direct"].fraction.max() > 5 * rep["compensated"].fraction.max()
    assert rep["delta"].fraction[:2].max() < rep["direct"].fraction[:2].max()


@needs_cc
def test_servo_at_full_scale_and_tanks_meet_the_target(servo, tanks):
    """The standard record of fdi_symbolic.codegen.accuracy (inputs over their whole declared range: the servo up to
    3,200 rpm) for the servo and the three tanks with their disturbance."""
    for m, f in (servo, tanks):
        rep = standard_report(m, f, n=400_000)
        assert np.all(rep.fraction <= 1e-3), (m.name, rep.fraction)
        assert all(b >= v for b, v in zip(rep.bounds(), rep.fraction))
    direct = standard_report(*servo, form="direct", n=400_000)
    assert direct.fraction.max() > 1e-3            # why the direct form is not emitted in single precision


@needs_cc
def test_compiled_filter_single_without_a_compiler_emulates(servo):
    m, f = servo
    Z, _ = precision_record(m, f, n=3_000)
    a = CompiledFilter(f, precision="single")
    b = CompiledFilter(f, precision="single", use_c=False)
    assert b.backend == "python"
    assert np.array_equal(a.run(Z[:1500]), b.run(Z[:1500]))
    assert np.array_equal(a.run(Z[1500:]), b.run(Z[1500:]))     # the state carries over in both


def _strict_build(cc: str, src: Path, out: Path, extra=()):
    return subprocess.run([cc, *STRICT, *extra, "-c", str(src), "-o", str(out)], capture_output=True, text=True)


@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("precision", ["double", "single"])
def test_generated_c_builds_under_strict_flags(cc, precision, servo, tanks, tmp_path):
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} is not installed (apt-get install {cc})")
    from fdi_symbolic.thresholds import noise_thresholds

    for m, f in (servo, tanks):
        th = noise_thresholds(f, m.noise or {n: 0.1 for n in m.outputs}, 0.1)
        for k, kw in enumerate(({}, {"thresholds": th})):
            out = tmp_path / f"{m.name}{k}{precision}"
            emit(f, out, "flt", precision=precision, langs=("c",), **kw)
            r = _strict_build(cc, out / "flt.c", out / "flt.o")
            assert r.returncode == 0, r.stderr
    if precision == "double":          # parameters at run time (double only): the coefficient code too
        m, _ = servo
        out = tmp_path / "runtime"
        emit(realize(design_structured_residuals(m, normalize="paper"), Ts=0.001), out, "flt", langs=("c",))
        r = _strict_build(cc, out / "flt.c", out / "flt.o")
        assert r.returncode == 0, r.stderr


ARM = shutil.which("arm-none-eabi-gcc")


@pytest.mark.skipif(ARM is None, reason="arm-none-eabi-gcc is not installed (apt-get install gcc-arm-none-eabi)")
@pytest.mark.parametrize("which", ["servo", "tanks"])
def test_cortex_m4f_build_has_no_double_precision_calls(which, request, tmp_path):
    m, f = request.getfixturevalue(which)
    emit(f, tmp_path, "flt", precision="single", langs=("c",))
    obj = tmp_path / "flt.o"
    r = _strict_build(ARM, tmp_path / "flt.c", obj, ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16",
                                                     "-mfloat-abi=hard", "-fstack-usage"])
    assert r.returncode == 0, r.stderr
    nm = subprocess.run([shutil.which("arm-none-eabi-nm") or "arm-none-eabi-nm", str(obj)], capture_output=True,
                        text=True, check=True).stdout
    undefined = [line.split()[-1] for line in nm.splitlines() if " U " in line]
    assert not [s for s in undefined if s.startswith("__aeabi_d")], undefined
    assert not undefined, f"the filter links {undefined}: no libm or runtime call belongs in it"
    su = (tmp_path / "flt.su").read_text()
    step = [line for line in su.splitlines() if "flt_step" in line]
    assert step and "static" in step[0]             # bounded stack, no alloca / VLA


@needs_cc
def test_double_precision_c_still_builds_under_strict_flags(tmp_path):
    """generated/ as committed (the servo in double precision, the tanks in single) builds with the strict flags."""
    for c in sorted((ROOT / "generated").glob("*/*.c")):
        r = _strict_build(CC, c, tmp_path / (c.stem + ".o"))
        assert r.returncode == 0, (c, r.stderr)
    assert "float" in (ROOT / "generated" / "three_tank" / "three_tank.h").read_text()
    assert "Measured against double precision on 1,000,000 samples" in \
        (ROOT / "generated" / "three_tank" / "three_tank.h").read_text()


@needs_cc
def test_cli_codegen_single(tmp_path, capsys):
    assert main(["codegen", str(ROOT / "models" / "servo.toml"), "--precision", "single", "--out",
                 str(tmp_path / "s")]) == 0
    h = (tmp_path / "s" / "servo.h").read_text()
    assert "typedef float servo_real;" in h and "int servo_step(float *x, const float *z, const float *p, float *r);" in h
    assert re.search(r"worst \|r single - r double\| as a fraction of the threshold: r1: <= \de-0[4-9]", h), h
    dll = ctypes.CDLL(str(_shared(tmp_path / "s", "servo")))
    P = ctypes.POINTER(ctypes.c_float)
    dll.servo_step.argtypes = [P, P, P, P]
    x, z, r = np.zeros(4, np.float32), np.array([30.0, 30.0, 0.0094], np.float32), np.zeros(3, np.float32)
    assert dll.servo_step(x.ctypes.data_as(P), z.ctypes.data_as(P), None, r.ctypes.data_as(P)) == 0
    z[0] = np.nan
    assert dll.servo_step(x.ctypes.data_as(P), z.ctypes.data_as(P), None, r.ctypes.data_as(P)) == 1
    assert np.all(np.isnan(r))


def _shared(folder: Path, name: str) -> Path:
    lib = folder / f"lib{name}.so"
    subprocess.run([CC, "-O2", "-std=c99", "-shared", "-fPIC", str(folder / f"{name}.c"), "-o", str(lib)],
                   check=True, capture_output=True)
    return lib


def test_single_python_thresholds_emulate_float(servo, tmp_path):
    from fdi_symbolic.thresholds import noise_thresholds

    m, f = servo
    th = noise_thresholds(f, m.noise, 0.1)
    emit(f, tmp_path, "thf", precision="single", thresholds=th, langs=("python",))
    mod = _load(tmp_path / "thf.py")
    J = mod.Thresholds().step([30.0, 30.0, 0.01])
    assert all(isinstance(v, np.float32) for v in J)
    assert np.allclose(np.array(J, float), th, rtol=1e-6)


def test_emit_refuses_a_report_of_another_form(servo, tmp_path):
    m, f = servo
    Z, _ = precision_record(m, f, n=2_000)
    rep = measure_precision(f, Z, [1.5, 1.4, 500.0], form="delta", use_c=False)
    with pytest.raises(CodegenError, match="PrecisionReport of this precision"):
        emit(f, tmp_path, "srv", precision="single", accuracy=rep)


@pytest.mark.parametrize("Z, th, match", [
    (np.zeros((10, 2)), [1, 1, 1], "Z must have shape"),
    (np.full((10, 3), np.nan), [1, 1, 1], "NaN or inf"),
    (np.zeros((10, 3)), [1, 0, 1], "thresholds must be 3 positive"),
])
def test_measure_precision_validates(servo, Z, th, match):
    with pytest.raises(CodegenError, match=match):
        measure_precision(servo[1], Z, th)


def test_python_source_single_mentions_numpy(servo):
    src = python_source(servo[1], "srv", "single")
    assert "from numpy import float32 as F" in src and "PRECISION = 'single'" in src


@pytest.mark.skipif(ARM is None and CC is None, reason="no C compiler")
def test_guide_interrupt_example_compiles(servo, tmp_path):
    """The user guide's 1 kHz SysTick handler (docs/guide/codegen.md), against the single-precision servo, under the
    strict flags (for the Cortex-M4F when its toolchain is installed, else for the host)."""
    text = (ROOT / "docs" / "guide" / "codegen.md").read_text()
    block = text[text.index("A 1 kHz timer interrupt"):]
    code = block[block.index("```c\n") + 5: block.index("\n```", block.index("```c\n"))]
    emit(servo[1], tmp_path, "servo", precision="single", langs=("c",))
    (tmp_path / "isr.c").write_text(code + "\n")
    cc, arch = (ARM, ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]) if ARM else (CC, [])
    r = _strict_build(cc, tmp_path / "isr.c", tmp_path / "isr.o", [*arch, "-I", str(tmp_path)])
    assert r.returncode == 0, r.stderr
