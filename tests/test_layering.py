"""Lower layers never import higher ones (data flows one way)."""

import ast
from pathlib import Path

import pytest

# lowest first; a module may import only modules listed before it
ORDER = ["_moved", "errors", "progress", "numerics",
         "files", "parsing", "records", "injection", "roundoff", "model", "polyalg", "intervals", "signature",
         "faults", "structures", "design",
         "uncertainty",
         "realize", "precision", "plant", "modelerror", "codegen", "thresholds", "gains", "servo",
         "monitor", "accuracy", "modelbank", "experiments", "evaluate", "cli"]
# old paths kept by a forwarding module (fdi_symbolic._moved.forward): they import nothing of the package
FORWARDING = {"runtime"}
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
    assert mods <= set(ORDER) | FORWARDING, f"place new modules in ORDER: {sorted(mods - set(ORDER) - FORWARDING)}"


@pytest.mark.parametrize("name", ORDER)
def test_no_upward_imports(name):
    path = PKG / f"{name}.py"
    if not path.exists():
        pytest.skip("not written yet")
    allowed = set(ORDER[: ORDER.index(name)])
    bad = _imports(path) - allowed
    assert not bad, f"{name} imports higher layers {sorted(bad)}"


@pytest.mark.parametrize("name", sorted(FORWARDING))
def test_forwarding_modules_import_only_the_forwarder(name):
    assert _imports(PKG / f"{name}.py") <= {"_moved"}


@pytest.mark.parametrize("name", ["monitor", "thresholds", "modelerror", "numerics", "uncertainty"])
def test_shared_numerics_are_public_no_private_imports_among_these_modules(name):
    """Tustin sections, impulse responses, l1 norms and named vectors have one public home (numerics)."""
    tree = ast.parse((PKG / f"{name}.py").read_text())
    own = {"monitor", "thresholds", "modelerror", "numerics"}
    bad = [f"{node.module}.{a.name}" for node in ast.walk(tree)
           if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module in own
           for a in node.names if a.name.startswith("_")]
    assert not bad, f"{name} imports private names {bad}"
