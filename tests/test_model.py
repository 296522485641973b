"""TransferMatrixModel construction and validation."""

import control
import pytest
import sympy as sp

from fdi_symbolic import ModelError, TransferMatrixModel


def test_from_strings_names_and_symbols(paper_model):
    m = paper_model
    assert m.shape == (2, 1) and m.inputs == ("u",) and m.outputs == ("y1", "y2")
    assert [p.name for p in m.parameters] == ["K1", "K2", "T1", "T2"]
    K1, T1 = m.parameter("K1"), m.parameter("T1")
    assert sp.simplify(m.G[0, 0] - K1 / (T1 * m.s + 1)) == 0
    assert all(p.is_real for p in m.parameters)


def test_positive_parameters():
    m = TransferMatrixModel.from_strings([["K/(T*s+1)"]], positive=["K", "T"])
    assert m.parameter("T").is_positive


def test_from_file_servo():
    m = TransferMatrixModel.from_file("models/servo.toml")
    assert m.name == "servo" and m.outputs == ("y1", "y2")
    assert m.parameter("T1").is_positive
    assert m.nominal["T1"] == pytest.approx(0.788)
    assert m.meta["codegen"]["Ts"] == 0.001
    num = m.substitute()
    assert num.parameters == ()
    assert sp.simplify(num.G[0, 0] - sp.Rational("3209.7") / (sp.Rational("0.788") * num.s + 1)) == 0


def test_from_control_tf_and_ss():
    sys = control.tf([[[1], [2, 1]]], [[[1, 1], [1, 3, 2]]])
    m = TransferMatrixModel.from_control(sys)
    s = m.s
    assert m.shape == (1, 2)
    assert sp.simplify(m.G[0, 1] - (2 * s + 1) / (s**2 + 3 * s + 2)) == 0
    ss = control.ss([[-2.0]], [[1.0]], [[3.0]], [[0.0]])
    m2 = TransferMatrixModel.from_control(ss)
    assert sp.simplify(m2.G[0, 0] - 3 / (m2.s + 2)) == 0


def test_sympy_matrix_input_and_floats():
    s = sp.Symbol("s")
    m = TransferMatrixModel(sp.Matrix([[0.5 / (s + 1)], [2 / (s + 3)]]))
    assert sp.simplify(m.G[0, 0] - sp.Rational(1, 2) / (s + 1)) == 0


def test_disturbance_model():
    m = TransferMatrixModel.from_strings([["1/(s+1)"], ["1/(s+2)"]], Gd=[["1/(s+3)"], ["0"]])
    assert m.nd == 1 and m.disturbances == ("d1",)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(G=[["exp(-s)"]]), "function call 'exp'"),
        (dict(G=[["sqrt(s)"]]), "function call 'sqrt'"),
        (dict(G=[["s^2/(s+1)"]]), "improper"),
        (dict(G=[["s"]]), "improper"),
        (dict(G=[["1/(s+1)", "1/(s+2)"], ["1/(s+1)"]]), "different lengths"),
        (dict(G=[]), "empty"),
        (dict(G=[[]]), "empty rows"),
        (dict(G=[["0"], ["0"]]), "identically zero"),
        (dict(G=[["1/(s+1)"]], inputs=["u", "v"]), "2 inputs names"),
        (dict(G=[["1/(s+1)"]], outputs=["2y"]), "not an identifier"),
        (dict(G=[["1/(s+1)"]], outputs=["s"]), "clashes with the Laplace variable"),
        (dict(G=[["K/(s+1)"]], outputs=["K"]), "already used"),
        (dict(G=[["1/(s+1)"], ["1/(s+2)"]], outputs=["y", "y"]), "not unique"),
        (dict(G=[["1/(s+1)"]], Gd=[["1/(s+1)"], ["1"]]), "Gd has 2 rows"),
        (dict(G=[["1/(s+1)"]], params={"K": 1.0}), "unknown parameter 'K'"),
        (dict(G=[["K/(s+1)"]], params={"K": float("nan")}), "not finite"),
        (dict(G=[["1/(s+1)"]], laplace="2s"), "Laplace variable name"),
        (dict(G=[["1/(s+1)"]], positive=["s"]), "clashes with the Laplace variable"),
        (dict(G=[["1/(s+1)"]], name="my model"), "not an identifier"),
        (dict(G=["1/(s+1)"]), "expected a list of entries"),
        (dict(G=[[None]]), "expected a string"),
    ],
)
def test_bad_models_raise(kwargs, match):
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_strings(**kwargs)


@pytest.mark.parametrize(
    "entry, match",
    [
        (sp.exp(-sp.Symbol("s")), "not a rational function"),
        (sp.sqrt(sp.Symbol("s")), "not a rational function"),
        (sp.Symbol("s") ** 2 / (sp.Symbol("s") + 1), "improper"),
        ("1/(s+1)", "use TransferMatrixModel.from_strings"),
        (sp.I / (sp.Symbol("s") + 1), "complex coefficients"),
        (sp.zoo, "infinite or undefined"),
        (float("inf"), "non-finite"),
        (sp.Function("f")(sp.Symbol("s")), "not a rational function"),
    ],
)
def test_bad_sympy_entries(entry, match):
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel([[entry]])


def test_model_error_is_value_error():
    with pytest.raises(ValueError):
        TransferMatrixModel.from_strings([["s^3"]])


@pytest.mark.parametrize(
    "text, match",
    [
        ("name = 'x'\n", "missing \\[transfer\\]"),
        ("[transfer]\nG = [['1/(s+1)']]\nbogus = 1\n", "unknown keys \\['bogus'\\]"),
        ("[transfer]\nG = [['K/(s+1)']]\n[parameters]\nT = 1.0\n", "unknown name 'K'"),
        ("[transfer]\nG = [['1/(s+1)']]\n[parameters.K]\nvalue = 1\ncolour = 'red'\n", "unknown keys \\['colour'\\]"),
        ("this is not toml", "not valid TOML"),
    ],
)
def test_bad_model_files(tmp_path, text, match):
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_file(p)


def test_missing_file():
    with pytest.raises(ModelError, match="not found"):
        TransferMatrixModel.from_file("models/nope.toml")


def test_from_control_rejects_discrete_and_other_types():
    with pytest.raises(ModelError, match="continuous-time"):
        TransferMatrixModel.from_control(control.tf([1], [1, 0.5], 0.1))
    with pytest.raises(ModelError, match="expected a control.TransferFunction"):
        TransferMatrixModel.from_control("1/(s+1)")
