"""Lower layers never import higher ones (data flows one way)."""

import ast
from pathlib import Path

import pytest

# lowest first; a module may import only modules listed before it
ORDER = ["errors", "progress",
         "files", "parsing", "records", "injection", "roundoff", "modelfile", "model", "polyalg", "intervals", "signature",
         "faults", "structures", "design",
         "uncertainty",
         "realize", "precision", "plant", "thresholds", "gains", "modelerror", "codegen", "servo",
         "runtime", "accuracy", "modelbank", "experiments", "evaluate", "cli"]
PKG = Path(__file__).resolve().parent.parent / "fdi_symbolic"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
            out.add(node.module.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("fdi_symbolic."):
            out.add(node.module.split(".")[1])
    return out


def test_every_module_is_placed():
    mods = {p.stem for p in PKG.glob("*.py")} - {"__init__", "__main__"}
    assert mods <= set(ORDER), f"place new modules in ORDER: {sorted(mods - set(ORDER))}"


@pytest.mark.parametrize("name", ORDER)
def test_no_upward_imports(name):
    path = PKG / f"{name}.py"
    if not path.exists():
        pytest.skip("not written yet")
    allowed = set(ORDER[: ORDER.index(name)])
    bad = _imports(path) - allowed
    assert not bad, f"{name} imports higher layers {sorted(bad)}"


def test_package_exports_the_names_users_need():
    """``import fdi_symbolic`` gives the monitor, thresholds, the model-error bound, the simulator and emit beside
    the design (imported on first use); an unknown name is an AttributeError."""
    import fdi_symbolic

    for name in ("ResidualMonitor", "simulate_model", "noise_thresholds", "ModelErrorBound", "emit", "ModelOptions",
                 "TransferMatrixModel", "design_structured_residuals", "realize", "experiment1"):
        assert name in fdi_symbolic.__all__ and callable(getattr(fdi_symbolic, name)), name
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        fdi_symbolic.nope  # noqa: B018
