"""Issue 9: careless and hostile input.  Nothing the user owns is lost, nothing hangs, every mistake is one error.

Each class of the issue has a table here; the CLI walk at the end asserts the one-line ``fdi-symbolic: error:``
form and exit status 2 for every row.
"""

from __future__ import annotations

import ctypes
import importlib.util
import math
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
from fdi_symbolic.cli import main
from fdi_symbolic.codegen import CompiledFilter, emit, safe_name
from fdi_symbolic.codegen.names import _identifiers
from fdi_symbolic.errors import CodegenError, FDIError, ModelError, ParseError, SimulationError, StabilityWarning
from fdi_symbolic.evaluate import Scenario, run_campaign
from fdi_symbolic.files import read_text
from fdi_symbolic.parsing import MAX_BITS, MAX_DEGREE, MAX_TERMS, parse_rational
from fdi_symbolic.runtime import ResidualMonitor
from fdi_symbolic.servo import Record, SensorOffset, simulate
from tests.conftest import patched_model_file

ROOT = Path(__file__).resolve().parent.parent
SERVO = ROOT / "models" / "servo.toml"
needs_cc = pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")


@pytest.fixture(scope="module")
def servo_filter():
    m = TransferMatrixModel.from_file(SERVO)
    return realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=1e-3)


# ------------------------------------------------------------------------------------------ 1. user files
def test_codegen_into_a_folder_with_user_files_keeps_them(tmp_path):
    proj = tmp_path / "proj"
    (proj / "src").mkdir(parents=True)
    (proj / "notes.txt").write_text("keep")
    (proj / "src" / "main.c").write_text("int main(void){return 0;}")
    assert main(["codegen", str(SERVO), "--out", str(proj)]) == 0
    names = sorted(p.name for p in proj.iterdir())
    assert names == ["manifest.json", "notes.txt", "servo.c", "servo.h", "servo.py", "src"]
    assert (proj / "notes.txt").read_text() == "keep" and (proj / "src" / "main.c").exists()
    assert main(["codegen", str(SERVO), "--out", str(proj)]) == 0            # regenerate in place
    assert sorted(p.name for p in proj.iterdir()) == names                  # no hidden leftovers


def test_codegen_out_dot(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.txt").write_text("x")
    assert main(["codegen", str(SERVO), "--out", "."]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["manifest.json", "mine.txt", "servo.c", "servo.h", "servo.py"]


def test_generated_file_name_that_is_a_user_folder_is_refused(servo_filter, tmp_path):
    (tmp_path / "servo.c").mkdir()
    with pytest.raises(CodegenError, match="is a folder"):
        emit(servo_filter, tmp_path, "servo")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["servo.c"]


def test_failed_write_keeps_previous_files_and_leaves_nothing(servo_filter, tmp_path, monkeypatch):
    emit(servo_filter, tmp_path, "servo")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    import fdi_symbolic.files as files

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "replace", full)
    with pytest.raises(CodegenError, match="No space left"):
        emit(servo_filter, tmp_path, "servo")
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


@pytest.mark.skipif(os.geteuid() == 0 if hasattr(os, "geteuid") else True, reason="root ignores permissions")
def test_unwritable_folder_is_one_error(servo_filter, tmp_path):  # pragma: no cover - CI runs as root
    tmp_path.chmod(0o500)
    try:
        with pytest.raises(CodegenError, match="not writable"):
            emit(servo_filter, tmp_path / "x", "servo")
    finally:
        tmp_path.chmod(0o700)


def test_codegen_all_refuses_two_models_with_one_name(tmp_path, capsys):
    models = tmp_path / "models"
    models.mkdir()
    text = SERVO.read_text()
    (models / "a.toml").write_text(text)
    (models / "b.toml").write_text(text.replace("T1 s + 1", "T1 s+1"))
    assert main(["codegen-all", str(models), str(tmp_path / "gen")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "both have name = 'servo'" in err
    assert not (tmp_path / "gen").exists()


@pytest.mark.parametrize("cmd", [["demo"], ["compare", "--runs", "1", "--duration", "4"]])
def test_demo_and_compare_check_out_first(tmp_path, capsys, cmd):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    t = time.perf_counter()
    assert main([*cmd, "--out", str(blocker)]) == 2
    assert time.perf_counter() - t < 5.0         # refused before any simulation
    err = capsys.readouterr().err
    assert err.startswith("fdi-symbolic: error:") and "not a folder" in err and err.count("\n") == 1


def _link_outputs(tmp_path, writer):
    """Write *writer*'s output into a folder where another user planted links to the victim's files."""
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "data.csv").write_text("the victim's data")
    out = tmp_path / "out"
    out.mkdir()
    if writer == "compare":
        names = ["false_alarms.csv", "false_alarm_runs.csv"]
        for n in names:
            (out / n).symlink_to(victim / "data.csv")
        assert main(["compare", "--hours", "0.001", "--duration", "4", "--workers", "1", "--no-progress",
                     "--evaluations", "fixed", "--out", str(out)]) == 0
    elif writer == "demo figures":
        from fdi_symbolic.experiments import experiment1, save_figures

        names = ["experiment1_tacho_offset_fig5_outputs.png", "experiment1_tacho_offset_fig7_residuals.png"]
        for n in names:
            (out / n).symlink_to(victim / "data.csv")
        save_figures(experiment1(duration=4.0), out, "experiment1_tacho_offset")
    elif writer == "records":
        from fdi_symbolic.records import Record as GenericRecord

        names = ["servo.csv", "generic.csv"]
        for n in names:
            (out / n).symlink_to(victim / "data.csv")
        rec = simulate(duration=0.05)
        rec.to_csv(out / "servo.csv")
        GenericRecord(rec.t, rec.z()[:, :2], rec.z()[:, 2:], ("y1", "y2"), ("u",)).to_csv(out / "generic.csv")
    else:  # codegen: a link at a generated name, and a link as the folder codegen-all names itself
        names = ["servo.h"]
        (out / "servo.h").symlink_to(victim / "data.csv")
        assert main(["codegen", str(SERVO), "--out", str(out)]) == 0
        models = tmp_path / "models"
        models.mkdir()
        shutil.copy(SERVO, models)
        (tmp_path / "gen").mkdir()
        (tmp_path / "gen" / "servo").symlink_to(victim)
        assert main(["codegen-all", str(models), str(tmp_path / "gen")]) == 2
        assert sorted(p.name for p in victim.iterdir()) == ["data.csv"]
    return victim, out, names


@pytest.mark.parametrize("writer", ["compare", "demo figures", "records", "codegen", "every writer in the source"])
def test_outputs_replace_planted_links_and_never_write_through_them(tmp_path, capsys, writer):
    """Issue 20, item 4: a link ``out/false_alarms.csv -> ~/victim`` in a shared folder is replaced by the new
    regular file; the victim is never written.  Every writer of the package and the benchmarks uses files.py."""
    if writer == "every writer in the source":
        import re

        raw = re.compile(r"\.write_text\(|\.write_bytes\(|\bopen\([^)]*[\"'][wax]b?\+?[\"']|savefig\((?!buf\b)"
                         r"|(?<!def )\bto_csv\((?!index=|self)|np\.save|json\.dump\(|shutil\.copy")
        bad = [f"{p.relative_to(ROOT)}:{k}: {line.strip()}" for p in [*(ROOT / "fdi_symbolic").rglob("*.py"),
                                                                      *(ROOT / "bench").glob("*.py")]
               if p.name != "files.py" for k, line in enumerate(p.read_text().splitlines(), 1)
               if raw.search(line.split("#")[0]) and ">>>" not in line]
        assert not bad, "files written without fdi_symbolic.files:\n" + "\n".join(bad)
        return
    victim, out, names = _link_outputs(tmp_path, writer)
    assert (victim / "data.csv").read_text() == "the victim's data"
    for n in names:
        assert not (out / n).is_symlink() and (out / n).stat().st_size > 0
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]      # no temporary or backup left
    if writer == "codegen":
        assert "is a symbolic link" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ 2. bounded work
@pytest.mark.parametrize("text, match", [
    ("((((2^64)^64)^64)^64)^64", "bits"),
    ("1/(((s+1)^64)^64)^64", "degree"),
    ("(s+1)^64*(s+2)^64", "degree"),
    ("1e99999999", "too large"),
    ("1e-99999999/(s+1)", "too large"),
    ("1" + "0" * 800, "too large"),
    ("1e" + "9" * 5000, "too large"),
    ("(a+b+c+d+s)^60", "terms"),
    ("(" * 70 + "s" + ")" * 70, "nested deeper"),
    ("-" * 200 + "s", "nested deeper"),
    ("2^" * 200 + "2", "nested deeper"),
    ("s" * 10_001, "longer than the limit"),
])
def test_parser_limits(text, match):
    t = time.perf_counter()
    with pytest.raises(ParseError, match=match):
        parse_rational(text)
    assert time.perf_counter() - t < 2.0


def test_parser_limits_leave_real_models_alone():
    # a 12th-order entry with four parameters, well inside every limit
    parse_rational("K*(s+1)^6/((T1*s+1)^6*(T2*s+1)^6)")
    parse_rational("(s+1)^64/(s+2)^36")
    assert MAX_DEGREE >= 64 and MAX_TERMS >= 1000 and MAX_BITS >= 1000


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(alphabet="s()+-*/^.0123456789eKT ", max_size=60))
def test_parser_fuzz_is_bounded(text):
    """Any short string over the grammar's alphabet parses or raises ParseError, quickly."""
    t = time.perf_counter()
    try:
        parse_rational(text)
    except ParseError:
        pass
    assert time.perf_counter() - t < 2.0


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=40))
def test_model_fuzz_gives_model_errors(text):
    try:
        TransferMatrixModel.from_strings([[text]])
    except ModelError:
        pass


@pytest.mark.parametrize("make, match", [
    (lambda d: d, "is not a regular file \\(a folder\\)"),
    (lambda d: Path("/dev/zero"), "character device"),
    (lambda d: _fifo(d), "FIFO"),
    (lambda d: _big(d), "limit is 1 MiB"),
    (lambda d: _bytes(d, b"name = \"\xff\xfe\"\n"), "not UTF-8"),
    (lambda d: d / "missing.toml", "not found"),
])
def test_model_file_reads_are_bounded(tmp_path, make, match):
    t = time.perf_counter()
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_file(make(tmp_path))
    assert time.perf_counter() - t < 2.0


def _fifo(d: Path) -> Path:
    p = d / "fifo.toml"
    os.mkfifo(p)
    return p


def _big(d: Path) -> Path:
    p = d / "big.toml"
    p.write_text("#" * (2 << 20))
    return p


def _bytes(d: Path, data: bytes) -> Path:
    p = d / "b.toml"
    p.write_bytes(data)
    return p


def test_read_text_refuses_oversize_files(tmp_path):
    (tmp_path / "x").write_text("abc")
    assert read_text(tmp_path / "x", "x", 3) == "abc"
    with pytest.raises(FDIError, match="limit"):
        read_text(tmp_path / "x", "x", 2)


@pytest.mark.parametrize("how", ["script", "stdin"])
def test_campaign_without_main_guard_finishes(tmp_path, how):
    script = ("from fdi_symbolic.evaluate import Scenario, run_campaign\n"
              "res = run_campaign([Scenario('no_fault')], runs=2, duration=4.0, progress=False, workers=2)\n"
              "print('errors', int(res.summary['errors'].sum()))\n")
    path = tmp_path / "campaign_script.py"
    path.write_text(script)
    args = [sys.executable, str(path)] if how == "script" else [sys.executable, "-"]
    proc = subprocess.run(args, input=None if how == "script" else script, capture_output=True, text=True,
                          timeout=240, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().endswith("errors 0")
    assert "Traceback" not in proc.stderr and "leaked" not in proc.stderr


def _listener(greeting: bytes | None):
    """A loopback TCP service that is not a Dask scheduler: it sends *greeting* (or nothing) and holds on."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    stop = threading.Event()

    def serve():
        srv.settimeout(0.2)
        conns = []
        while not stop.is_set():
            try:
                c, _ = srv.accept()
            except OSError:
                continue
            conns.append(c)
            if greeting:
                c.sendall(greeting)
        for c in conns:
            c.close()
        srv.close()

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    return srv.getsockname()[1], stop


@pytest.mark.parametrize("greeting, match", [
    (b"HTTP/1.1 400 Bad Request\r\n\r\n", "not a Dask scheduler"),
    (b"SSH-2.0-OpenSSH_9.6\r\n", "not a Dask scheduler"),
    (None, "no Dask scheduler answered"),
])
def test_dask_address_of_another_service(greeting, match):
    from fdi_symbolic.evaluate import _dask_client

    port, stop = _listener(greeting)
    try:
        t = time.perf_counter()
        with pytest.raises(SimulationError, match=match):
            _dask_client(f"tcp://127.0.0.1:{port}", timeout=1.0)
        assert time.perf_counter() - t < 5.0
    finally:
        stop.set()


@pytest.mark.parametrize("address, match", [
    ("tcp://127.0.0.1:1", "cannot connect"),
    ("localhost:8786", "form tcp://host:port"),
    ("tcp://host:99999", "form tcp://host:port"),
    ("tcp://a b:1", "form tcp://host:port"),
])
def test_dask_bad_addresses(address, match):
    from fdi_symbolic.evaluate import _dask_client

    with pytest.raises(SimulationError, match=match):
        _dask_client(address, timeout=1.0)


def test_big_single_input_model_designs_in_bounded_time():
    """40 outputs, one input (567 bytes): the design finishes (progress bar shown) instead of running for minutes."""
    rows = [[f"1/(s+{k})"] for k in range(1, 41)]
    m = TransferMatrixModel.from_strings(rows)
    t = time.perf_counter()
    d = design_structured_residuals(m)
    assert time.perf_counter() - t < 60.0
    assert d.signature.isolability() == "strong"


THREE_TANK = """name = "threetank"
inputs = ["q1", "q2"]
outputs = ["h1", "h2", "h3"]
[parameters.c13]
value = 0.5
positive = true
[parameters.c32]
value = 0.4
positive = true
[parameters.c20]
value = 0.3
positive = true
[parameters.Ar]
value = 1.5
positive = true
[transfer]
G = [["(Ar^2*s^2 + Ar*c13*s + Ar*c20*s + 2*Ar*c32*s + c13*c20 + c13*c32 + c20*c32)/D", "c13*c32/D"],
     ["c13*c32/D", "(Ar^2*s^2 + 2*Ar*c13*s + Ar*c32*s + c13*c32)/D"],
     ["c13*(Ar*s + c20 + c32)/D", "c32*(Ar*s + c13)/D"]]
[codegen]
Ts = 0.01
runtime_parameters = true
"""
THREE_TANK_D = "(Ar^3*s^3 + 2*Ar^2*c13*s^2 + Ar^2*c20*s^2 + 2*Ar^2*c32*s^2 + 2*Ar*c13*c20*s + 3*Ar*c13*c32*s + " \
               "Ar*c20*c32*s + c13*c20*c32)"


@needs_cc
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


# ------------------------------------------------------------------------------------------ 3. one error contract
@pytest.mark.parametrize("rows, match", [
    ([["1/(s*(s+1)-s^2-s)"]], "division by zero"),
    ([["nan"]], "not a finite number"),
    ([["inf/(s+1)"]], "not a finite number"),
    ([[float("nan")]], "not a finite number"),
    ([["\u0663/(s+1)"]], "unexpected character"),
    ([["1/(s+1)", "x"]], "unknown name|ModelError|not"),
])
def test_model_entries_refused(rows, match):
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_strings(rows, parameters=[])


@pytest.mark.parametrize("data", [
    [[1.0, 2.0, 3.0], [1.0, 2.0]],
    [["a", "b", "c"]],
    np.zeros((4, 2)),
    "abc",
])
def test_monitor_run_on_bad_data(servo_filter, data):
    mon = ResidualMonitor(servo_filter, thresholds=1.0, mask=0.0)
    with pytest.raises(SimulationError, match="data must be"):
        mon.run(data)


@pytest.mark.parametrize("text, match", [
    (b"\xff\xfe garbage", "UTF-8"),
    (b"t,u,y_encoder,y_tacho,reference,fault_label\n0.0,0,0,0\n", "missing"),
    (b"t,u,y_encoder,y_tacho,reference,fault_label\n0.0,0,0,0,0,no fault,extra\n", "6 fields"),
    (b"t,u,y_encoder,y_tacho,reference,fault_label\nnan,0,0,0,0,no fault\n", "time"),
    (b"t,u,y_encoder,y_tacho,reference,fault_label\n0.001,0,0,0,0,no fault\n0.0,0,0,0,0,no fault\n", "increasing"),
    (b"t,u,y_encoder,y_tacho,reference,fault_label\n0.0,x,0,0,0,no fault\n", "non-numeric"),
    (b"t,u\n", "header"),
    (b"", "header"),
])
def test_bad_csv_records(tmp_path, text, match):
    p = tmp_path / "rec.csv"
    p.write_bytes(text)
    with pytest.raises(SimulationError, match=match):
        Record.from_csv(p)


def test_csv_round_trip(tmp_path):
    rec = simulate(duration=0.5)
    back = Record.from_csv(rec.to_csv(tmp_path / "r.csv"))
    assert np.array_equal(back.y_tacho, rec.y_tacho) and back.Ts == pytest.approx(rec.Ts)


# ------------------------------------------------------------------------------------------ 4. strict configuration
@pytest.mark.parametrize("patch, match", [
    (("[design]\nnormalize = \"paper\"", "[design]\nnormalise = \"paper\""), "unknown keys \\['normalise'\\] in \\[design\\]"),
    (("[codegen]\nTs = 0.001", "[codegen]\nTS = 0.001"), "unknown keys \\['TS'\\] in \\[codegen\\]"),
    (("Ts = 0.001", "Ts = 0.001\nruntime_parameters = 'false'"), "runtime_parameters = 'false' must be true or false"),
    (("Ts = 0.001", "Ts = true"), "Ts = True must be a number"),
    (("Ts = 0.001", "Ts = 1e-300"), "outside"),
    (("Ts = 0.001", "Ts = 'abc'"), "Ts = 'abc' must be a number"),
    (("Ts = 0.001", "Ts = -1.0"), "outside"),
    (("method = \"tustin\"", "method = \"euler\""), "method = 'euler'"),
    (("value = 3209.7", "value = true"), "value = True must be a number"),
    (("value = 3209.7", "value = 'big'"), "must be a number"),
    (("positive = true\nunit = \"rpm\"\ndescription = \"encoder",
      "positive = 'no'\nunit = \"rpm\"\ndescription = \"encoder"), "positive = 'no' must be true or false"),
    (("value = 0.788", "value = -0.788"), "declared positive"),
    (("inputs = [\"u\"]", "inputs = 5"), "inputs = 5 must be a list of names"),
    (("inputs = [\"u\"]", "inputs = [1]"), "must be a list of names"),
    (("name = \"servo\"", "name = 7"), "name = 7 must be a string"),
    (("normalize = \"paper\"", "normalize = \"Paper\""), "normalize = 'Paper'"),
    (("normalize = \"paper\"", "poles = [1.0]"), "must be negative"),
    (("normalize = \"paper\"", "poles = 'fast'"), "poles = 'fast'"),
    (("unit = \"rpm\"\n\n[signals.y2]", "unit = 3\n\n[signals.y2]"), "unit = 3 must be a string"),
    (("[signals.u]\nmin = -1.0", "[signals.u]\nmin = 2.0"), "min 2 must be below max 1"),
    (("[signals.u]", "[signals.w]"), "unknown signal 'w'"),
    (("[signals.u]\nmin = -1.0", "[signals.u]\nlow = -1.0"), "unknown keys \\['low'\\] in \\[signals.u\\]"),
])
def test_strict_model_file(tmp_path, patch, match):
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_file(patched_model_file(tmp_path, SERVO, *patch))


# ------------------------------------------------------------------------------------------ 5. generated code
AWKWARD = ["int", "NULL", "lambda", "double", "class", "HUGE_VAL", "EOF", "errno", "EDOM", "M_PI", "SERVO_NX", "isfinite",
           "match", "c0", "inf_", "None_", "I"]


@needs_cc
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


@needs_cc
def test_runtime_parameter_without_value_builds(tmp_path):
    m = TransferMatrixModel.from_strings([["K/(s + 2)"], ["1/(s + 3)"]], params={})
    filt = realize(design_structured_residuals(m), params=None, Ts=0.01)
    emit(filt, tmp_path, "noval")
    assert "{ (double)NAN }" in (tmp_path / "noval.h").read_text()
    lib = _compile(tmp_path, "noval")
    c = np.zeros(64)
    assert lib.noval_coefficients(None, _p(c)) == 2                  # no default value: not finite
    assert lib.noval_coefficients(_p(np.array([2.0])), _p(c)) == 0


@needs_cc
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


@needs_cc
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


# ------------------------------------------------------------------------------------------ 6. absurd data
def test_absurd_sensor_reading_is_a_fault_of_that_sensor(servo_filter):
    rec = simulate(duration=8.0)
    rec.y_tacho[5000:] = 1e308
    mon = ResidualMonitor(servo_filter, thresholds=[1e6, 1e6, 1e6], mask=0.0)
    res = mon.run(rec.z())
    assert set(res.decisions[5000:]) == {"f_y2"} and res.detected_at == pytest.approx(5.0)
    assert mon.step([0.0, 1e308], [0.0]).decision == "f_y2"
    assert mon.step([0.0, 20000.0], [0.0]).decision == "f_y2"     # servo.toml: |y2| <= 10000 rpm
    assert mon.step([1e300, 1e300], [0.0]).decision == "unknown"   # two sensors at once: no single culprit
    assert mon.step([0.0, 0.0], [5.0]).decision == "unknown"       # PWM outside [-1, 1]
    assert mon.step([0.0, 0.0], [0.0]).valid                      # and the state was not corrupted


def test_default_ranges_for_a_plant_without_signals_table():
    m = TransferMatrixModel.from_strings([["1/(s + 1)"], ["2/(s + 1)"]])
    f = realize(design_structured_residuals(m), params={}, Ts=0.01)
    mon = ResidualMonitor(f, thresholds=1.0, mask=0.0)
    assert mon.step([1e200, 0.0], [0.0]).decision == "f_y1"
    assert mon.step([1e11, 0.0], [0.0]).valid                     # large but within the default 1e12


@pytest.mark.parametrize("kwargs, match", [
    ({"duration": math.inf}, "duration"),
    ({"duration": float("nan")}, "duration"),
    ({"duration": 1e9}, "duration"),
    ({"workers": -1}, "workers"),
    ({"seed": -3}, "seed"),
    ({"Ts": 0.0}, "Ts"),
])
def test_campaign_arguments_refused_up_front(kwargs, match):
    with pytest.raises(SimulationError, match=match):
        run_campaign([Scenario("no_fault")], runs=1, progress=False, **kwargs)


@pytest.mark.parametrize("faults", [("tacho offset",), (3.0,), "tacho", (None,)])
def test_scenario_with_non_fault_refused(faults):
    with pytest.raises(SimulationError, match="not a fault|sequence of fault"):
        Scenario("bad", faults)


def test_scenario_accepts_faults():
    assert Scenario("ok", (SensorOffset("tacho", 5.0, 10.0),)).truth == "f_y2"


# ------------------------------------------------------------------------------------------ the CLI walk
def _model_with(tmp_path: Path, old: str, new: str) -> str:
    return str(patched_model_file(tmp_path, SERVO, old, new))


CLI_ROWS = [
    # (argv builder, text expected in the one line)
    (lambda d: ["design", str(d)], "not a regular file"),
    (lambda d: ["design", "/dev/zero"], "character device"),
    (lambda d: ["design", str(d / "nope.toml")], "not found"),
    (lambda d: ["design", _model_with(d, "K1/(T1*s + 1)", "1/(s*(s+1)-s^2-s)")], "division by zero"),
    (lambda d: ["design", _model_with(d, "K1/(T1*s + 1)", "K1/(T1*s + 1)^99999")], "exponent"),
    (lambda d: ["design", _model_with(d, "K1/(T1*s + 1)", "1e99999999/(T1*s+1)")], "too large"),
    (lambda d: ["design", _model_with(d, "K1/(T1*s + 1)", "(" * 100 + "s" + ")" * 100)], "nested deeper"),
    (lambda d: ["design", _model_with(d, "K1/(T1*s + 1)", "nan")], "not a finite number"),
    (lambda d: ["design", _model_with(d, "K1/(T1*s + 1)", "\u0663/(T1*s+1)")], "unexpected character"),
    (lambda d: ["design", _model_with(d, "inputs = [\"u\"]", "inputs = 5")], "must be a list of names"),
    (lambda d: ["design", _model_with(d, "[transfer]", "[transfer")], "not valid TOML"),
    (lambda d: ["design", _model_with(d, "Ts = 0.001", "Ts = 'abc'")], "must be a number"),
    (lambda d: ["design", str(SERVO), "--poles", "abc"], "--poles"),
    (lambda d: ["design", str(SERVO), "--normalize", "none", "--poles", "1"], "stable"),
    (lambda d: ["design", str(SERVO), "--normalize", "none", "--poles", "nan"], "finite"),
    (lambda d: ["design", str(SERVO), "--normalize", "none", "--poles=-1e300"], "outside 1e-06 ... 1e+08 rad/s"),
    (lambda d: ["design", str(SERVO), "--normalize", "none", "--poles=-1e-300"], "outside 1e-06 ... 1e+08 rad/s"),
    (lambda d: ["design", _model_with(d, "normalize = \"paper\"", "poles = [-1e300]")], "rad/s"),
    (lambda d: ["design", _model_with(d, "outputs = [\"y1\", \"y2\"]", "outputs = [\"y1\", \"nan\"]")], "reserved"),
    (lambda d: ["design", _model_with(d, "[parameters.K1]", "[parameters.Inf]")], "reserved"),
    (lambda d: ["design", _model_with(d, "G = [[\"K1/(T1*s + 1)\"], [\"K2/(T2*s + 1)\"]]", "G = \"K1\"")], "list of rows"),
    (lambda d: ["design", _model_with(d, "G = [[\"K1/(T1*s + 1)\"], [\"K2/(T2*s + 1)\"]]", "G = [[{a=1}], [\"K2\"]]")],
     "expected a string"),
    (lambda d: ["design", _model_with(d, "laplace = \"s\"", "laplace = [\"s\"]")], "must be a string"),
    (lambda d: ["design"], "required"),
    (lambda d: ["desing", str(SERVO)], "invalid choice"),
    (lambda d: ["codegen", str(SERVO), "--Ts", "abc"], "--Ts"),
    (lambda d: ["codegen", str(SERVO), "--Ts", "1e-300"], "--Ts"),
    (lambda d: ["codegen", str(SERVO), "--Ts", "inf"], "--Ts"),
    (lambda d: ["codegen", str(SERVO), "--name", "math", "--out", str(d / "o")], "shadow"),
    (lambda d: ["codegen", str(SERVO), "--name", "my name", "--out", str(d / "o")], "safe identifier"),
    (lambda d: ["codegen", str(SERVO), "--langs", "fortran", "--out", str(d / "o")], "--langs"),
    (lambda d: ["codegen", str(SERVO), "--out", str(SERVO)], "not a folder"),
    (lambda d: ["codegen", str(SERVO), "--method", "euler"], "invalid choice"),
    (lambda d: ["codegen-all", str(d / "none"), str(d / "o")], "not a folder"),
    (lambda d: ["codegen-all", str(d), str(d / "o")], "no model files"),
    (lambda d: ["compare", "--workers", "-1"], "--workers"),
    (lambda d: ["compare", "--runs", "0"], "--runs"),
    (lambda d: ["compare", "--duration", "inf"], "--duration"),
    (lambda d: ["compare", "--duration", "2"], "--duration"),
    (lambda d: ["compare", "--seed", "-1"], "--seed"),
    (lambda d: ["compare", "--runs", "1", "--duration", "30", "--scheduler", "localhost", "--out", str(d / "o")],
     "tcp://host:port"),
    (lambda d: ["demo", "--seed", "x"], "--seed"),
    (lambda d: ["compare", "--evaluations", "fast", "--out", str(d / "o")], "--evaluations"),
    (lambda d: ["compare", "--scenarios", "all"], "invalid choice"),
]


@pytest.mark.parametrize("row", range(len(CLI_ROWS)))
def test_cli_walk_one_line_errors(tmp_path, capsys, row):
    build, expect = CLI_ROWS[row]
    status = main(build(tmp_path))
    captured = capsys.readouterr()
    err = captured.err
    assert status == 2, err
    assert err.startswith("fdi-symbolic: error: ") and err.count("\n") == 1, err
    assert expect in err, err
    assert "Traceback" not in err + captured.out


def test_cli_fifo_model_does_not_block(tmp_path):
    fifo = _fifo(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "fdi_symbolic.cli", "design", str(fifo)], capture_output=True,
                          text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "FIFO" in proc.stderr


# ------------------------------------------------------------------------------------------ helpers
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


def test_tiny_sample_time_refused(servo_filter):
    from fdi_symbolic.errors import RealizationError

    design = servo_filter.design
    for params in (design.model.nominal, None):
        with pytest.raises(RealizationError, match="too small for the filter's slowest pole"):
            realize(design, params=params, Ts=1e-300)


def test_large_design_is_summarized_not_drawn():
    m = TransferMatrixModel.from_strings([[f"1/(s+{k})"] for k in range(1, 10)])
    text = str(design_structured_residuals(m))
    assert "W = (10 x 9 matrix, too large to display" in text and "r10 = " in text
