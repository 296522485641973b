"""The command-line interface (``fdi_symbolic.cli``): commands and options, and every refused input as one
``fdi-symbolic: error:`` line with exit status 2 (the CLI walk).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fdi_symbolic.cli import main
from tests.conftest import patched_model_file
from tests.test_files import _fifo


def test_design_text(capsys):
    assert main(["design", "models/servo.toml"]) == 0
    out = capsys.readouterr().out
    assert "r3 = -K1*y2/(T1*s + 1) + K2*y1/(T2*s + 1)" in out
    assert "isolability: strong" in out


def test_design_json(capsys):
    assert main(["design", "models/servo.toml", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["W"][0] == ["0", "1"] and data["signature"]["isolability"] == "strong"
    assert data["faults"] == ["f_y1", "f_y2", "f_u"]


def test_design_latex(capsys):
    assert main(["design", "models/servo.toml", "--latex"]) == 0
    out = capsys.readouterr().out
    assert "\\frac{K_{2}}{T_{2} s + 1}" in out


def test_design_poles_override(capsys):
    assert main(["design", "models/servo.toml", "--normalize", "none", "--poles", "-5"]) == 0
    assert "s + 5" in capsys.readouterr().out


def test_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[transfer]\nG = [['exp(-s)']]\n")
    assert main(["design", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fdi-symbolic: error:") and "function call 'exp'" in err
    assert main(["design", "models/missing.toml"]) == 2
    assert main(["design", "models/servo.toml", "--normalize", "none", "--poles", "abc"]) == 2


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "fdi_symbolic.cli", "design", "models/servo.toml"],
                       capture_output=True, text=True, check=True)
    assert "no fault" in r.stdout


def test_demo_runs_experiment1_end_to_end(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "tacho +5 rpm offset: detected" in out and "isolated: f_y2" in out
    assert "residuals firing at the end: r1, r3" in out
    assert "all faults isolated as the signature predicts" in out
    assert len(list(tmp_path.glob("*.png"))) == 17
    assert "fault-free, paper's fixed thresholds:" in out and "adaptive thresholds: 0" in out
    assert "tacho +10 rpm at 18 s, adaptive:" in out and "isolated: f_y1|f_y2" in out
    # the sequential evaluation on the same rig: no false alarm, the 10 rpm offset isolated with its estimate
    assert "sequential (CUSUM, 10 h between false alarms per residual): 0" in out
    assert "tacho +10 rpm at 18 s, cusum:" in out and "estimate: f_y2 from t = 18" in out
    assert (tmp_path / "experiment1_cusum_tacho10_thresholds.png").exists()


def test_notebook_displays():
    from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize

    m = TransferMatrixModel.from_file("models/servo.toml")
    d = design_structured_residuals(m, normalize="paper")
    html = d._repr_html_()
    assert "Structured residuals" in html and "<table>" in html and "strong" in html
    assert d._repr_latex_().startswith("$$")
    f = realize(d, params=m.nominal, Ts=1e-3)
    assert "2 states" in f._repr_html_() and "A =" in str(f)
    assert "runtime parameters K1" in realize(d, Ts=1e-3)._repr_html_()


def test_compare_refuses_campaign_sizes_at_once(tmp_path, capsys):
    """--runs, the runs --hours needs and the samples in all are bounded before any run, one line."""
    cases = [(["--runs", "10000000"], "--runs must be a finite number in 1 ... 1e+06"),
             (["--hours", "1e6"], "--hours 1e+06 needs 133333334 runs of 30 s, above the limit of 1000000 runs"),
             (["--runs", "1000000", "--duration", "3600"], "MAX_CAMPAIGN_SAMPLES")]
    for extra, expect in cases:
        status = main(["compare", "--no-progress", "--out", str(tmp_path / "o"), *extra])
        err = capsys.readouterr().err
        assert status == 2 and err.startswith("fdi-symbolic: error: ") and err.count("\n") == 1, err
        assert expect in err, err
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").iterdir())     # no campaign output


_SERVO = open("models/servo.toml").read()
_PHYSICAL = open("models/servo_physical.toml").read()


@pytest.mark.parametrize("text, args, match", [
    (_SERVO.replace("value = 3209.7", "value = 1e308", 1), ["codegen"], "'K1' = 1e\\+308 is outside the supported"),
    (_SERVO.replace("value = 3209.7", "value = 1e308", 1), ["design", "--gains"], "'K1' = 1e\\+308 is outside"),
    (_SERVO.replace("value = 3209.7", "value = 3209.7\nmin = 1e-300\nmax = 1e300", 1),
     ["design", "--uncertainty", "--operating-point", "u=0.01"], "uncertainty of parameter 'K1' = 1e-300"),
    (_SERVO.replace("value = 0.788", "value = 1e-90", 1), ["design", "--gains"], "too long for the filter's fastest pole"),
    (_SERVO.replace("value = 0.788", "value = 1e-90", 1), ["codegen"], "rounds onto the unit circle"),
    (_PHYSICAL.replace("uncertainty = 0.1", "min = 1e-90\nmax = 1e90"),
     ["design", "--uncertainty", "--operating-point", "u=0.0136", "--Ts", "0.001"], "overflows double precision"),
    (_SERVO.replace("noise = 0.2 ", "noise = 1e300 ", 1), ["design", "--uncertainty"], "noise std overflows"),
])
def test_extreme_parameter_values_give_one_error_line(tmp_path, capsys, text, args, match):
    """Values beyond double precision's reach: the package's own error, one line, rc 2, no numpy warning first."""
    import re
    import warnings

    path = tmp_path / "m.toml"
    path.write_text(text)
    cmd = [args[0], str(path), *args[1:]] + (["--out", str(tmp_path / "out")] if args[0] == "codegen" else [])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(cmd) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fdi-symbolic: error:") and re.search(match, err), err
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not list((tmp_path / "out").glob("*")) if (tmp_path / "out").exists() else True   # nothing written


def test_demo_refuses_a_model_other_than_the_servo(tmp_path, capsys):
    """The demo simulates the servo rig: another model's design above servo results would be a wrong answer."""
    assert main(["demo", "--model", "models/three_tank.toml", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr()
    assert "needs its model (models/servo.toml)" in err.err and "'three_tank'" in err.err and err.out == ""
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("which", ["vehicle", "three_tank"])
def test_design_printout_has_no_matrix_drawing(tmp_path, capsys, which):
    """`design` prints no wrapped sympy drawing of W (~250 lines off a wide terminal): the residual equations
    one per line, W one entry per line only with --show-W, and no other line above 130 characters."""
    import re

    from .conftest import vehicle_vx_file

    path = str(vehicle_vx_file(tmp_path)) if which == "vehicle" else "models/three_tank.toml"
    assert main(["design", path]) == 0
    lines = capsys.readouterr().out.splitlines()
    equation = re.compile(r"^\s*(r|res)\d+ = |^\s*W\[")
    assert len(lines) < 50 and not any(line.startswith("W =") for line in lines)
    assert [line for line in lines if len(line) > 130 and not equation.match(line)] == []
    assert sum(bool(re.match(r"^(r|res)\d+ = ", line)) for line in lines) in (4, 5)
    assert main(["design", path, "--show-W"]) == 0
    shown = capsys.readouterr().out.splitlines()
    entries = [line for line in shown if line.startswith("  W[")]
    assert entries and all(line.count(" = ") == 1 for line in entries)
    assert [line for line in shown if len(line) > 130 and not equation.match(line)] == []
    if which == "vehicle":
        # weighted rows: a first-order row in vx (the vehicle's least-order rows, weighted by the noise)
        w1 = next(line for line in entries if line.startswith("  W[res1, ay] = "))
        assert "vx" in w1 and "*s" in w1
        assert main(["design", path, "--param", "vx=10"]) == 0
        at10 = capsys.readouterr().out
        assert "at vx = 10.0 (--param" in at10 and "res3 = 3.639e-5*ay*(279*s + 80000)/(25*s + 181)" in at10


@pytest.mark.parametrize("extra, match", [
    (["--param", "vx=10", "--uncertainty"], "--param with --uncertainty"),
    (["--param", "vx=10", "--json"], "--param with --json or --latex"),
    (["--param", "vx"], "--param must be NAME=VALUE"),
    (["--param", "m=1500"], "--param: unknown parameter 'm'"),
])
def test_design_param_refusals(tmp_path, capsys, extra, match):
    from .conftest import vehicle_vx_file

    assert main(["design", str(vehicle_vx_file(tmp_path)), *extra]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1


def test_design_prints_practical_detectability(capsys, tmp_path):
    """The design printout judges every signature entry against a fault of plausible size (at the
    model's sample time), or says why it cannot."""
    assert main(["design", "models/servo.toml"]) == 0
    out = capsys.readouterr().out
    assert "practical detectability (x: seen, but a fault of 1x its signal's range span" in out
    assert "isolability: strong (min distance 2), also in practice" in out
    bare = tmp_path / "bare.toml"
    bare.write_text('inputs = ["u"]\noutputs = ["y1", "y2"]\n[transfer]\nG = [["1/(s+1)"], ["1/(s+2)"]]\n')
    assert main(["design", str(bare)]) == 0
    assert "practical detectability: not judged (no sample time" in capsys.readouterr().out
    assert main(["design", str(bare), "--Ts", "0.01"]) == 0
    assert "not judged (no sensor noise declared)" in capsys.readouterr().out


@pytest.mark.parametrize("precision", ["half", "float", 32])
def test_codegen_precision_is_checked_by_the_one_precision_check(precision):
    """codegen_filter checks the precision with codegen.precision.check_precision: the same CodegenError as
    emit() and CompiledFilter, naming where the precision came from."""
    from fdi_symbolic import TransferMatrixModel
    from fdi_symbolic.codegen.generate import codegen_filter
    from fdi_symbolic.errors import CodegenError

    m = TransferMatrixModel.from_file("models/three_tank.toml")
    with pytest.raises(CodegenError, match=r"precision must be one of \['double', 'single'\] \(\[codegen\] precision "
                                           rf"or --precision\), got {precision!r}"):
        codegen_filter(m, precision=precision)


def test_codegen_refuses_a_model_without_a_sample_time(tmp_path, capsys):
    """No --Ts, no [codegen] Ts and no [runtime] Ts: codegen refuses with one line naming the model and how to give
    a sample time (there is no default that fits every plant); a [runtime] Ts alone is taken."""
    from fdi_symbolic.codegen.generate import codegen_filter
    from fdi_symbolic.model import TransferMatrixModel

    path = tmp_path / "slow.toml"
    path.write_text('name = "slow"\n[transfer]\nG = [["1/(60*s + 1)"], ["2/(90*s + 1)"]]\n[codegen]\nmethod = "tustin"\n')
    out = tmp_path / "g"
    assert main(["codegen", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "model 'slow' has no sample time: give --Ts" in err and "[runtime]" in err
    assert not out.exists() or not any(out.iterdir())
    assert main(["codegen", str(path), "--out", str(out), "--Ts", "0.5", "--langs", "python"]) == 0
    path.write_text(path.read_text() + "[runtime]\nTs = 2.0\n")
    filt, _ = codegen_filter(TransferMatrixModel.from_file(path))
    assert filt.Ts == 2.0


def test_cli_has_no_servo_constants():
    """The servo's 1 ms and 3 s mask live in its model file: the CLI reads them from there for the servo's campaign
    (compare), and no generic command falls back to them."""
    import ast
    from pathlib import Path

    from fdi_symbolic import cli

    tree = ast.parse(Path(cli.__file__).read_text())
    funcs = [f for f in tree.body if isinstance(f, ast.FunctionDef) and f.name != "build_parser"]   # not flag ranges
    consts = {n.value for f in funcs for n in ast.walk(f) if isinstance(n, ast.Constant) and isinstance(n.value, float)}
    assert not consts & {0.001, 3.0}
    assert cli._servo_runtime() == (0.001, 3.0)


ROOT = Path(__file__).resolve().parent.parent


SERVO = ROOT / "models" / "servo.toml"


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


def test_cli_poles_with_a_leading_minus(capsys):
    from fdi_symbolic.cli import main

    assert main(["design", "models/servo.toml", "--normalize", "none", "--poles", "-5,-5"]) == 0
    assert "s + 5" in capsys.readouterr().out


def test_codegen_takes_the_design_options(tmp_path, capsys):
    import json

    from fdi_symbolic.cli import main

    assert main(["codegen", "models/servo.toml", "--normalize", "none", "--poles", "-5", "--out",
                 str(tmp_path / "g"), "--langs", "python"]) == 0
    info = json.loads((tmp_path / "g" / "servo.manifest.json").read_text())
    assert info["normalize"] is None and any("s + 5" in e for e in info["residual_equations"])


def test_design_progress_flag_forces_the_lines_in_a_log(capsys):
    """``design --progress`` shows the design's progress (a line per residual with the time left)
    on stderr although stderr is not a terminal; without it nothing is written there."""
    assert main(["design", "models/servo.toml"]) == 0
    assert capsys.readouterr().err == ""
    assert main(["design", "models/servo.toml", "--progress"]) == 0
    captured = capsys.readouterr()
    err = captured.err.splitlines()
    assert [x.split(",")[0] for x in err] == [f"design: {k}/3 residuals" for k in (1, 2, 3)]
    assert all(x.endswith(" s left") for x in err) and "r3 = " in captured.out


def test_design_progress_flag_of_codegen(tmp_path, capsys):
    assert main(["codegen", "models/servo.toml", "--out", str(tmp_path / "g"), "--langs", "python"]) == 0
    assert capsys.readouterr().err == ""
    assert main(["codegen", "models/servo.toml", "--out", str(tmp_path / "h"), "--langs", "python",
                 "--progress"]) == 0
    assert capsys.readouterr().err.splitlines()[-1].startswith("design: 3/3 residuals, ")
    assert (tmp_path / "g" / "servo.py").read_text() == (tmp_path / "h" / "servo.py").read_text()


def test_uncertainty_is_about_the_models_operating_point(tmp_path, capsys):
    """With a ``[runtime] operating_point`` the declared input range is absolute and the model error
    is that of the deviations from the operating point: the worst over ``u in [0, 4]`` about ``u0 = 3`` is the bound
    at a deviation of 3 (not 4), and ``--operating-point u=3.5`` is absolute (a deviation of 0.5)."""
    import numpy as np

    from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    from fdi_symbolic.modelerror import steady_state_error_bound

    p = tmp_path / "m.toml"
    p.write_text('[transfer]\nG = [["K/(s+1)"], ["2/(s+1)"]]\n[parameters.K]\nvalue = 1.0\nuncertainty = 0.1\n'
                 '[signals.y1]\nnoise = 0.1\n[signals.y2]\nnoise = 0.1\n[signals.u]\nmin = 0.0\nmax = 4.0\n'
                 '[runtime]\nTs = 0.01\noperating_point = { u = 3.0 }\n')
    m = TransferMatrixModel.from_file(p)
    d = design_structured_residuals(m, **m.design_options())

    def column(out):
        return [float(r[3]) for r in (line.split() for line in out.splitlines()) if r[:1] in (["r1"], ["r2"], ["r3"])]

    assert main(["design", str(p), "--uncertainty"]) == 0
    out = capsys.readouterr().out
    assert "the worst over the declared input ranges u in [0, 4] about the operating point u = 3" in out
    worst = np.max([steady_state_error_bound(d, {"u": v}) for v in (-3.0, 1.0)], axis=0)
    assert column(out) == pytest.approx(worst, rel=1e-3) and max(worst) > 0
    assert max(worst) < 0.99 * max(steady_state_error_bound(d, {"u": 4.0}))          # the absolute 4 would overstate it
    assert main(["design", str(p), "--uncertainty", "--operating-point", "u=3.5"]) == 0
    out = capsys.readouterr().out
    assert "operating point u = 3.5" in out
    assert column(out) == pytest.approx(steady_state_error_bound(d, {"u": 0.5}), rel=1e-3)


def test_uncertainty_defaults_to_the_worst_over_the_declared_input_ranges(tmp_path, capsys):
    """``design --uncertainty`` without --operating-point does not take u = 0 (where a model in deviations has no
    model error at all): it takes the worst over the inputs' declared [signals] ranges (every vertex) and says so,
    and without a declared range it says that the figure is the one at u = 0.  The sample time falls back to
    [runtime] Ts as codegen's does."""
    import numpy as np

    from fdi_symbolic import TransferMatrixModel, design_structured_residuals
    from fdi_symbolic.modelerror import steady_state_error_bound

    path = "models/servo_physical.toml"
    assert main(["design", path, "--uncertainty", "--Ts", "0.001"]) == 0
    out = capsys.readouterr().out
    assert "operating point the worst over the declared input ranges u in [-1, 1]" in out
    m = TransferMatrixModel.from_file(path)
    d = design_structured_residuals(m, **m.design_options())          # the file's [design], as the CLI does
    worst = np.max([steady_state_error_bound(d, {"u": v}) for v in (-1.0, 1.0)], axis=0)
    rows = [line.split() for line in out.splitlines() if line.split()[:1] in (["r1"], ["r2"], ["r3"])]
    assert [float(r[3]) for r in rows] == pytest.approx(worst, rel=1e-3, abs=1e-9)
    assert worst[0] > 100 * float(steady_state_error_bound(d, {"u": 0.0})[0] + 1e-12)      # u = 0 said nothing
    p = tmp_path / "m.toml"
    p.write_text('[transfer]\nG = [["K/(s+1)"], ["2/(s+1)"]]\n[parameters.K]\nvalue = 1.0\nuncertainty = 0.1\n'
                 '[signals.y1]\nnoise = 0.1\n[signals.y2]\nnoise = 0.1\n[runtime]\nTs = 0.01\n')
    assert main(["design", str(p), "--uncertainty"]) == 0
    assert ("u = 0 (the operating point; no [signals] range of the inputs: the model error there is 0; give "
            "--operating-point)") in capsys.readouterr().out


def test_compare_on_a_missing_or_bad_model_creates_no_out_folder(tmp_path):
    """``compare`` reads the model file before it creates ``--out``: a missing or malformed model leaves nothing."""
    out = tmp_path / "out"
    assert main(["compare", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    assert main(["compare", str(bad), "--out", str(out)]) == 2
    assert not out.exists()
