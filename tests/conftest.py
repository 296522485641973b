from pathlib import Path

import pytest
import sympy as sp

from fdi_symbolic import TransferMatrixModel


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
