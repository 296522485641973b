from pathlib import Path

import pytest
import sympy as sp

from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize


def patched_model_file(folder: Path, base: Path, old: str, new: str) -> Path:
    """A copy of the model file *base* in *folder* with the first *old* replaced by *new* (which must be there)."""
    text = Path(base).read_text()
    assert old in text, old
    p = Path(folder) / f"m{abs(hash((str(base), old, new)))}.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.fixture
def paper_model():
    """The paper's single-input two-output model, eqs. (12)-(13), with symbolic parameters."""
    return TransferMatrixModel.from_strings(
        [["K1/(T1*s + 1)"], ["K2/(T2*s + 1)"]], inputs=["u"], outputs=["y1", "y2"]
    )


@pytest.fixture
def paper_symbols(paper_model):
    m = paper_model
    return (m.s, *(m.parameter(n) for n in ("K1", "K2", "T1", "T2")))


def is_zero(expr) -> bool:
    return sp.simplify(expr) == 0


@pytest.fixture(scope="session")
def vehicle_vx():
    """models/vehicle.toml with every parameter but the speed vx substituted: (file model, vx model, design with
    dc scaling, filter with vx as a runtime parameter).  Built by substituting G's entries directly, so that the
    fixture does not depend on model.substitute (which test_model checks on its own)."""
    from fdi_symbolic import design_structured_residuals, realize

    m = TransferMatrixModel.from_file(Path(__file__).parent.parent / "models" / "vehicle.toml")
    sub = {m.parameter(k): sp.Rational(repr(v)) for k, v in m.nominal.items() if k != "vx"}
    mv = TransferMatrixModel(m.G.subs(sub).applyfunc(sp.cancel), m.inputs, m.outputs, m.s, params={"vx": 25.0},
                             name=m.name, meta=m.meta)
    mv.signal_ranges, mv.noise = dict(m.signal_ranges), dict(m.noise)
    mv.parameter_bounds = {"vx": m.parameter_bounds["vx"]}
    d = design_structured_residuals(mv, scaling="dc")
    return m, mv, d, realize(d)


def vehicle_vx_file(folder: Path, codegen: bool = True) -> Path:
    """models/vehicle.toml with every parameter but the speed vx substituted (a design in 0.2 s instead of 15 s and
    more), as a model file in *folder*: outputs r, ay, r2; vx nominal 25 m/s, scheduled 15 ... 35; Ts 10 ms."""
    import tomllib

    base = Path(__file__).resolve().parent.parent / "models" / "vehicle.toml"
    data = tomllib.loads(base.read_text())
    m = TransferMatrixModel.from_file(base).substitute({k: v for k, v in data["parameters"].items()
                                                        for v in [v["value"]] if k != "vx"})
    rows = ",\n     ".join("[" + ", ".join(f'"{sp.sstr(e)}"' for e in m.G.row(i)) + "]" for i in range(m.ny))
    signals = "".join(f"\n[signals.{k}]\n" + "".join(f"{a} = {b!r}\n" for a, b in v.items())
                      for k, v in data["signals"].items()).replace("'", '"')
    text = (f'name = "vehicle_vx"\nlaplace = "s"\ninputs = ["delta"]\noutputs = ["r", "ay", "r2"]\n\n'
            f'[parameters.vx]\nvalue = 25.0\npositive = true\nmin = 15.0\nmax = 35.0\nunit = "m/s"\n{signals}\n'
            f'[transfer]\nG = [{rows}]\n\n[runtime]\nTs = 0.01\nmask = 2.0\n'
            + ('\n[codegen]\nTs = 0.01\n' if codegen else ""))
    p = Path(folder) / "vehicle_vx.toml"
    p.write_text(text)
    return p


# The three tanks in a row as a model file with runtime parameters (the plant of several codegen, model-error
# and envelope tests): G's entries over the common denominator THREE_TANK_D.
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


SERVO = Path(__file__).resolve().parent.parent / "models" / "servo.toml"


@pytest.fixture(scope="module")
def servo_filter():
    m = TransferMatrixModel.from_file(SERVO)
    return realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=1e-3)
