"""Model files (``fdi_symbolic.modelfile``): the strict schema (unknown keys, typed options, signals), the
``[design]`` table, and models without control inputs.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import sympy as sp

from fdi_symbolic import TransferMatrixModel, design_structured_residuals
from fdi_symbolic.errors import ModelError
from tests.conftest import patched_model_file

ROOT = Path(__file__).resolve().parent.parent


SERVO = ROOT / "models" / "servo.toml"


@pytest.mark.parametrize("patch, match", [
    (("[design]\nnormalize = \"paper\"", "[design]\nnormalise = \"paper\""), "unknown keys \\['normalise'\\] in \\[design\\]"),
    (("[codegen]\nTs = 0.001", "[codegen]\nTS = 0.001"), "unknown keys \\['TS'\\] in \\[codegen\\]"),
    (("Ts = 0.001", "Ts = 0.001\nruntime_parameters = 'false'"), "runtime_parameters = 'false' must be true or false"),
    (("Ts = 0.001", "Ts = true"), "Ts = True must be a number"),
    (("Ts = 0.001", "Ts = 1e-300"), r"\[codegen\] Ts must be a sample time in 1e-9 \.\.\. 1e5 s .*, got 1e-300"),
    (("Ts = 0.001", "Ts = 'abc'"), "Ts = 'abc' must be a number"),
    (("Ts = 0.001", "Ts = -1.0"), r"\[codegen\] Ts must be a sample time in 1e-9 \.\.\. 1e5 s .*, got -1.0"),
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


_TRIPLE = '''name = "triple"
inputs = ["u"]
outputs = ["y1", "y2", "y3"]
[transfer]
G = [["1/(s+1)"], ["1/(s+2)"], ["1/(s+3)"]]
[design]
poles = -2
'''


def test_model_file_without_inputs(tmp_path):
    from fdi_symbolic.errors import ModelError

    path = tmp_path / "level.toml"
    path.write_text('name = "level"\ninputs = []\noutputs = ["h1", "h2", "h3"]\n[transfer]\nG = [[], [], []]\n'
                    'Gd = [["1/(s+2)"], ["1/(s+2)"], ["2/(s+2)"]]\n')
    m = TransferMatrixModel.from_file(path)
    assert m.nu == 0 and m.G.shape == (3, 0)
    d = design_structured_residuals(m, structure=[[0, 1, 1], [1, 0, 1], [1, 1, 0]])
    assert d.Q.tolist() == [[0, 1, sp.Rational(-1, 2)], [1, 0, sp.Rational(-1, 2)], [1, -1, 0]]  # dc-scaled rows
    with pytest.raises(ModelError, match="must say so with inputs=\\[\\]"):
        TransferMatrixModel(sp.zeros(3, 0))


def test_design_table_gives_faults_process_faults_and_structure(tmp_path, capsys):
    from fdi_symbolic.cli import main

    path = tmp_path / "triple.toml"
    path.write_text(_TRIPLE + 'faults = ["f_y1", "f_y2"]\nstructure = [["f_y1"], ["f_y2"], ["leak"]]\n'
                              '[design.process_faults]\nleak = ["0", "0", "1/(s+4)"]\n')
    m = TransferMatrixModel.from_file(path)
    opts = m.design_options()
    assert opts == {"normalize": None, "poles": -2, "scaling": "dc", "faults": ["f_y1", "f_y2"],
                    "extra_faults": {"leak": ["0", "0", "1/(s+4)"]},
                    "structure": [{"f_y1"}, {"f_y2"}, {"leak"}]}
    d = design_structured_residuals(m, **opts)
    assert d.faults == ("f_y1", "f_y2", "leak") and d.signature.isolability() == "strong"
    assert main(["design", str(path)]) == 0
    assert "r3: blind to leak; order" in capsys.readouterr().out
    path.write_text(_TRIPLE + 'structure = "strong"\n')
    assert design_structured_residuals(TransferMatrixModel.from_file(path),
                                       **TransferMatrixModel.from_file(path).design_options()
                                       ).signature.isolability() == "strong"


@pytest.mark.parametrize("extra, match", [
    ('faults = "f_y1"\n', "faults = 'f_y1' must be a non-empty list"),
    ('structure = "best"\n', "structure = 'best' must be"),
    ('structure = [[1, 2]]\n', r"structure = \[\[1, 2\]\] must be"),
    ('[design.process_faults]\nleak = "1"\n', "process_faults must be a table"),
])
def test_bad_design_tables(tmp_path, extra, match):
    from fdi_symbolic.errors import ModelError

    path = tmp_path / "bad.toml"
    path.write_text(_TRIPLE + extra)
    with pytest.raises(ModelError, match=match):
        TransferMatrixModel.from_file(path)
