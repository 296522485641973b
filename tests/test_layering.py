"""Lower layers never import higher ones (data flows one way)."""

import ast
from pathlib import Path

import pytest

# lowest first; a module may import only modules listed before it ("codegen.c": fdi_symbolic/codegen/c.py;
# "codegen": the package's __init__)
ORDER = ["_moved", "errors", "progress",
         "files", "parsing", "records", "injection", "roundoff", "model", "polyalg", "intervals", "signature",
         "faults", "structures", "design",
         "uncertainty",
         "realize", "plant", "thresholds", "gains", "modelerror",
         "codegen.precision", "codegen.names", "codegen.structure", "codegen.c", "codegen.python",
         "codegen.thresholds", "codegen.generate", "codegen.compiled", "codegen", "codegen.accuracy",
         "servo",
         "runtime", "modelbank", "experiments", "evaluate", "cli"]
# old import paths of modules that moved: they forward their names through _moved and import nothing else
FORWARDING = {"precision", "accuracy"}
PKG = Path(__file__).resolve().parent.parent / "fdi_symbolic"


def _path(name: str) -> Path:
    """The file of an entry of ORDER or FORWARDING ("codegen.c" -> codegen/c.py, a package -> its __init__.py)."""
    path = PKG.joinpath(*name.split("."))
    return path / "__init__.py" if path.is_dir() else path.with_suffix(".py")


def _name(path: Path) -> str:
    """The entry of ORDER of a file of the package (the inverse of _path)."""
    parts = path.relative_to(PKG).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The package's modules *path* imports, as entries of ORDER (relative and absolute imports; a name of a
    subpackage is its module where it has one, else the subpackage)."""
    tree = ast.parse(path.read_text())
    package = _name(path).split(".")[:-1] if path.name != "__init__.py" else _name(path).split(".")
    out = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
            target = [*base, *(node.module.split(".") if node.module else [])]
        elif node.module and node.module.startswith("fdi_symbolic."):
            target = node.module.split(".")[1:]
        else:
            continue
        candidates = [".".join(target + [a.name]) for a in node.names] if not node.module else [".".join(target)]
        for c in candidates:
            while c and c not in ORDER and c not in FORWARDING and "." in c:
                c = c.rsplit(".", 1)[0]
            if c:
                out.add(c)
    return out


def test_every_module_is_placed():
    mods = {_name(p) for p in PKG.rglob("*.py")} - {"", "__main__"}
    placed = set(ORDER) | FORWARDING
    assert mods <= placed, f"place new modules in ORDER: {sorted(mods - placed)}"


@pytest.mark.parametrize("name", ORDER)
def test_no_upward_imports(name):
    path = _path(name)
    if not path.exists():
        pytest.skip("not written yet")
    allowed = set(ORDER[: ORDER.index(name)])
    bad = _imports(path) - allowed
    assert not bad, f"{name} imports higher layers {sorted(bad)}"


@pytest.mark.parametrize("name", sorted(FORWARDING))
def test_forwarding_modules_only_forward(name):
    """A forwarding module imports only _moved (its names come from their new home on first use), and nothing
    inside the package imports it (internal code imports from the new home)."""
    assert _imports(_path(name)) <= {"_moved"}, f"{name} should only forward its names"
    users = [_name(p) for p in PKG.rglob("*.py") if name in _imports(p)]
    assert not users, f"{users} import the forwarding module {name}: import from its new home"
