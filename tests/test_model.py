"""TransferMatrixModel (``fdi_symbolic.model``): construction from strings, state space and python-control,
validation, refused entries and fuzzed text.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fdi_symbolic import ModelError, TransferMatrixModel, design_structured_residuals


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
    with pytest.raises(ModelError, match=r"discrete-time \(dt=0.1\).*pass discrete='tustin'"):
        TransferMatrixModel.from_control(control.tf([1], [1, 0.5], 0.1))
    with pytest.raises(ModelError, match="expected a control.TransferFunction"):
        TransferMatrixModel.from_control("1/(s+1)")


def test_discrete_plant_through_its_exact_tustin_equivalent():
    """A discrete-time plant (here the Tustin images at Ts = 0.1 s of 2/(s+1) and 1/(s+4), as a
    transfer function and as a state space) designs on its exact continuous-time Tustin equivalent; realized at the
    same Ts by Tustin, the filter's residuals on the discrete plant's own output are zero to round-off."""
    import numpy as np
    from scipy.signal import lfilter

    from fdi_symbolic import design_structured_residuals, realize

    s = sp.Symbol("s")
    d1 = control.c2d(control.tf([2.0], [1.0, 1.0]), 0.1, "tustin")
    d2 = control.c2d(control.tf([1.0], [1.0, 4.0]), 0.1, "tustin")
    dz = control.tf([[d1.num[0][0]], [d2.num[0][0]]], [[d1.den[0][0]], [d2.den[0][0]]], 0.1,
                    inputs=["u"], outputs=["y1", "y2"], name="plant")
    m = TransferMatrixModel.from_control(dz, discrete="tustin")
    assert list(m.G) == [2 / (s + 1), 1 / (s + 4)] and m.meta["codegen"] == {"Ts": 0.1, "method": "tustin"}
    ssz = control.c2d(control.ss([[-1.0, 0], [0, -4.0]], [[1.0], [1.0]], [[2.0, 0], [0, 1.0]], [[0], [0]]), 0.1,
                      "tustin")
    assert list(TransferMatrixModel.from_control(ssz, discrete="tustin").G) == [2 / (s + 1), 1 / (s + 4)]
    f = realize(design_structured_residuals(m), Ts=0.1, method="tustin")
    u = np.random.default_rng(0).normal(size=400)
    Y = np.column_stack([lfilter(dz.num[i][0], dz.den[i][0], u) for i in range(2)])
    assert np.abs(f.simulate(np.column_stack([Y, u]))).max() < 1e-12
    with pytest.raises(ModelError, match="pole at z = -1"):
        TransferMatrixModel.from_control(control.tf([1], [1, 1], 0.1), discrete="tustin")
    with pytest.raises(ModelError, match="discrete must be"):
        TransferMatrixModel.from_control(dz, discrete="zoh")


def test_model_file_names_must_be_declared(tmp_path):
    """A model file without [parameters] cannot use a parameter it never declares (the README's
    rule), and the message says where to declare it."""
    p = tmp_path / "m.toml"
    p.write_text('inputs = ["u"]\noutputs = ["y1", "y2"]\n[transfer]\nG = [["K/(T*s+1)"], ["1/(s+1)"]]\n')
    with pytest.raises(ModelError, match=r"unknown name 'K'; declared parameters: none .*\[parameters.K\]"):
        TransferMatrixModel.from_file(p)


def test_model_file_signal_units():
    m = TransferMatrixModel.from_file("models/three_tank.toml")
    assert m.units == {"h1": "m", "h2": "m", "h3": "m", "q1": "m^3/s", "q2": "m^3/s"}
    assert TransferMatrixModel.from_strings([["1/(s+1)"]]).units == {}


def test_model_file_refuses_a_discrete_variable(tmp_path):
    p = tmp_path / "z.toml"
    p.write_text('laplace = "z"\n[transfer]\nG = [["1/(z - 0.5)"]]\n')
    with pytest.raises(ModelError, match='laplace = "z": discrete-time models are not read from model files'):
        TransferMatrixModel.from_file(p)


def test_substitute_replaces_only_the_given_parameters():
    """Substituting six of the vehicle's seven parameters keeps the seventh (vx) symbolic, with its
    nominal value and scheduled range; rest="nominal" asks for "all the others at nominal"."""
    m = TransferMatrixModel.from_file("models/vehicle.toml")
    six = {k: v for k, v in m.nominal.items() if k != "vx"}
    mv = m.substitute(six)
    assert [p.name for p in mv.parameters] == ["vx"] and mv.parameter("vx").is_positive
    assert mv.nominal == {"vx": 25.0} and mv.parameter_bounds == {"vx": (15.0, 35.0)}
    assert m.substitute(six, rest="nominal").parameters == () and m.substitute().parameters == ()
    assert [p.name for p in m.substitute({}).parameters] == [p.name for p in m.parameters]
    with pytest.raises(ModelError, match="rest must be 'symbolic' or 'nominal', got 'all'"):
        m.substitute(six, rest="all")


@pytest.mark.parametrize("signals, match", [
    ('[signals.y1]\nalias = "level"\n[signals.y2]\nalias = "level"\n', "alias 'level' names two signals"),
    ('[signals.u]\nalias = "valve"\n', "alias 'valve' names 'u', not an output"),
    ('[signals.y1]\nalias = "y2"\n', "alias 'y2' is already the name of an output"),
    ('[signals.y1]\nalias = "u"\n', "sensor alias 'u' is already a signal name"),
    ('[signals.y1]\nalias = 3\n', r"\[signals.y1\] alias = 3 must be a string"),
])
def test_model_file_declares_sensor_aliases_of_its_outputs(tmp_path, signals, match):
    """A model file names its outputs' sensors (``[signals.y2] alias = "tacho"``): the aliases belong
    to the model (``sensor_aliases``); an alias shared by two outputs, of an input, or that is already a signal's
    name is refused."""
    head = 'inputs = ["u"]\noutputs = ["y1", "y2"]\n[transfer]\nG = [["1/(s + 1)"], ["2/(s + 1)"]]\n'
    p = tmp_path / "m.toml"
    p.write_text(head + '[signals.y2]\nalias = "level"\n')
    assert TransferMatrixModel.from_file(p).sensor_aliases == {"level": "y2"}
    p.write_text(head + signals)
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_file(p)


@pytest.mark.parametrize("path, codegen, runtime, design", [
    ("models/servo.toml", {"Ts": 0.001, "method": "tustin", "precision": None},
     {"Ts": 0.001, "mask": 3.0, "operating_point": {"u": 0.00426}}, {"normalize": "paper", "poles": None}),
    ("models/three_tank.toml", {"Ts": 0.5, "method": "tustin", "precision": "single"},
     {"Ts": 0.5, "mask": 120.0, "operating_point": None}, {"normalize": None, "poles": None}),
])
def test_model_file_options_are_typed(path, codegen, runtime, design):
    """The model file's [codegen], [runtime] and [design] tables are typed options (model.options); model.meta is
    a read-only view of them in the older dict form, and meta= builds the same options."""
    import dataclasses

    from fdi_symbolic.modelfile import CodegenOptions, ModelOptions, RuntimeOptions

    m = TransferMatrixModel.from_file(path)
    opts = m.options
    assert isinstance(opts, ModelOptions) and isinstance(opts.codegen, CodegenOptions)
    assert isinstance(opts.runtime, RuntimeOptions) and opts.codegen.declared and opts.runtime.declared
    assert {k: getattr(opts.codegen, k) for k in codegen} == codegen
    assert {k: getattr(opts.runtime, k) for k in runtime} == runtime
    assert {k: getattr(opts.design, k) for k in design} == design
    assert m.sample_time == runtime["Ts"] and m.mask == runtime["mask"]
    assert m.meta["codegen"] == {k: v for k, v in codegen.items() if v is not None}
    with pytest.raises(TypeError, match="read-only view of model.options"):
        m.meta["codegen"] = {}
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.codegen.Ts = 1.0           # type: ignore[misc]
    again = TransferMatrixModel(m.G, m.inputs, m.outputs, m.s, params=m.nominal, name=m.name, meta=m.meta)
    assert again.options == opts and again.design_options() == m.design_options()


@pytest.mark.parametrize("kwargs, match", [
    ({"meta": {"codegen": {"Ts": -1.0}}}, r"\[codegen\] Ts must be a sample time in 1e-9 \.\.\. 1e5 s .*, got -1.0"),
    ({"meta": {"runtime": {"mask": "3"}}}, r"\[runtime\] mask = '3' must be a number"),
    ({"meta": 3}, "meta must be a mapping"),
    ({"options": {"codegen": {}}}, "options must be a ModelOptions"),
    ({"meta": {}, "options": "x"}, "either options= or meta="),
])
def test_model_options_are_checked(kwargs, match):
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_strings([["1/(s + 1)"]], **kwargs)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(max_size=40))
def test_model_fuzz_gives_model_errors(text):
    try:
        TransferMatrixModel.from_strings([[text]])
    except ModelError:
        pass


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


def test_from_statespace_symbolic_is_exact():
    K, T = sp.symbols("K T", positive=True)
    m = TransferMatrixModel.from_statespace([[-1 / T]], [[K / T]], [[1], [2]])
    assert sp.simplify(m.G[0, 0] - K / (T * m.s + 1)) == 0 and sp.simplify(m.G[1, 0] - 2 * K / (T * m.s + 1)) == 0
    assert m.parameters == (K, T)


def test_from_statespace_descriptor_with_an_algebraic_state():
    """E = diag(1, 0): x2 = u is algebraic, so y = x1 + x2 has a feedthrough: G = 1/(s+1) + 1 = (s+2)/(s+1)."""
    m = TransferMatrixModel.from_statespace([[-1, 0], [0, -1]], [[1], [1]], [[1, 1]], E=[[1, 0], [0, 0]])
    assert sp.simplify(m.G[0, 0] - (m.s + 2) / (m.s + 1)) == 0


def test_from_statespace_disturbance_input():
    m = TransferMatrixModel.from_statespace([[-2]], [[1]], [[1], [1]], Bd=[[3]], Dd=[[0], [1]])
    assert sp.simplify(m.Gd[0, 0] - 3 / (m.s + 2)) == 0 and sp.simplify(m.Gd[1, 0] - (3 / (m.s + 2) + 1)) == 0


def test_from_control_statespace_is_exact_and_keeps_names():
    """A 3-state, 2x2 plant with decimal coefficients: through floating-point ss2tf the transfer functions carry
    round-off that the design reads as structure (orders 3, 3, 5, 5); the exact conversion gives 3, 3, 2, 2."""
    import control

    A = np.array([[-0.3, 1.7, 0], [0, -1.1, 0.4], [0.2, 0, -2.3]])
    B = np.array([[1.0, 0], [0, 0.5], [0.3, 1]])
    C = np.array([[1.0, 0, 0], [0, 1, 1]])
    sys = control.ss(A, B, C, np.zeros((2, 2)), inputs=["q1", "q2"], outputs=["h1", "h2"], name="tank")
    m = TransferMatrixModel.from_control(sys)
    assert m.name == "tank" and m.outputs == ("h1", "h2") and m.inputs == ("q1", "q2")
    G = (sp.Matrix(C) * (m.s * sp.eye(3) - sp.Matrix(A).applyfunc(sp.nsimplify)).inv()
         * sp.Matrix(B).applyfunc(sp.nsimplify))
    assert all(sp.simplify(a - sp.nsimplify(b)) == 0 for a, b in zip(m.G, G.applyfunc(sp.nsimplify)))
    assert design_structured_residuals(m).orders == (3, 3, 2, 2)


def test_from_control_transfer_function_cleans_roundoff():
    """The same plant through floating-point ss2tf.  Taken as it is (tol=None) the round-off is
    structure: orders 3, 3, 5, 5 above the McMillan degree 3, and a StructureWarning says so.  Cleaned (the default
    tol = 1e-9: tiny coefficients dropped, near pole/zero pairs cancelled, coefficients the simplest rationals within
    tol) the model is exactly C (sI - A)^-1 B again, the orders are 3, 3, 2, 2 and the names are kept."""
    import warnings

    import control

    from fdi_symbolic.errors import StructureWarning

    A = np.array([[-0.3, 1.7, 0], [0, -1.1, 0.4], [0.2, 0, -2.3]])
    B = np.array([[1.0, 0], [0, 0.5], [0.3, 1]])
    C = np.array([[1.0, 0, 0], [0, 1, 1]])
    tf = control.ss2tf(control.ss(A, B, C, np.zeros((2, 2))))
    tf = control.tf(tf.num, tf.den, inputs=["q1", "q2"], outputs=["h1", "h2"], name="tank")
    raw = TransferMatrixModel.from_control(tf, tol=None)
    assert raw.meta["mcmillan_degree"] == 3
    with pytest.warns(StructureWarning, match="above the plant's McMillan degree 3"):
        assert max(design_structured_residuals(raw).orders) > 3
    m = TransferMatrixModel.from_control(tf)
    assert m.name == "tank" and m.outputs == ("h1", "h2") and m.inputs == ("q1", "q2")
    G = (sp.Matrix(C) * (m.s * sp.eye(3) - sp.Matrix(A).applyfunc(sp.nsimplify)).inv()
         * sp.Matrix(B).applyfunc(sp.nsimplify))
    assert all(sp.simplify(a - b) == 0 for a, b in zip(m.G, G))
    with warnings.catch_warnings():
        warnings.simplefilter("error", StructureWarning)
        assert design_structured_residuals(m).orders == (3, 3, 2, 2)


@pytest.mark.parametrize("kwargs, match", [
    (dict(A=[[1, 2]], B=[[1]], C=[[1]]), "A must be square"),
    (dict(A=[[0]], B=[[1], [2]], C=[[1]]), "B has 2 rows, expected 1"),
    (dict(A=[[0]], B=[[1]], C=[[1, 2]]), "C has 2 columns, expected 1"),
    (dict(A=[[0]], B=[[1]], C=[[1]], D=[[1, 2]]), r"D has shape \(1, 2\), expected \(1, 1\)"),
    (dict(A=[[0]], B=[[1]], C=[[1]], E=[[0]]), "pencil s E - A is singular"),
    (dict(A=[[float("nan")]], B=[[1]], C=[[1]]), r"A\[0,0\]: non-finite"),
    (dict(A=[["x"]], B=[[1]], C=[[1]]), r"A\[0,0\]: expected a number or a sympy expression"),
    (dict(A=[[1, 0], [0, 1]], B=[[0], [1]], C=[[1, 0]], E=[[0, 1], [0, 0]]), "improper"),    # G = -s
])
def test_from_statespace_bad_input(kwargs, match):
    from fdi_symbolic.errors import ModelError

    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_statespace(**kwargs)
