"""Lower layers never import higher ones (data flows one way)."""

import ast
import re
from pathlib import Path

import pytest

# lowest first; a module may import only modules listed before it.  The servo rig's package (servo.*) sits above
# every generic module and below the CLI: a module inside it may import any generic module and the servo modules
# listed before it; no generic module may import it.
ORDER = ["errors", "progress", "numerics",
         "files", "parsing", "records", "injection", "roundoff", "modelfile", "model", "polyalg", "intervals", "signature",
         "faults", "structures", "design",
         "uncertainty",
         "realize", "plant", "modelerror", "sequential",
         "codegen.precision", "codegen.names", "codegen.structure", "codegen.c", "codegen.python",
         "codegen.thresholds", "codegen.sequential", "codegen.compiled", "codegen.accuracy", "codegen.generate", "codegen",
         "thresholds", "gains", "monitor", "robust", "modelbank", "campaign",
         "servo.plant", "servo.identification", "servo.experiments", "servo.figures", "servo.campaign", "servo.demo",
         "servo",
         "cli"]
# generic modules exempt from the servo check below (allowed to import the servo rig); kept empty
SERVO_PENDING: set[str] = set()
PKG = Path(__file__).resolve().parent.parent / "fdi_symbolic"


def _name(path: Path) -> str:
    """The module's dotted name inside the package (``servo.plant``; a package is its ``__init__``)."""
    rel = path.relative_to(PKG).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _path(name: str) -> Path:
    base = PKG.joinpath(*name.split("."))
    return base / "__init__.py" if base.is_dir() else base.with_suffix(".py")


def _imports(path: Path) -> set[str]:
    """The package modules *path* imports, by dotted name (a subpackage's module, else the top-level module)."""
    tree = ast.parse(path.read_text())
    here = _name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    known = {_name(p) for p in PKG.rglob("*.py")}
    out = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
            dotted = [*base, *(node.module.split(".") if node.module else [])]
        elif node.module and node.module.startswith("fdi_symbolic."):
            dotted = node.module.split(".")[1:]
        else:
            continue
        targets = [[*dotted, a.name] for a in node.names] if not node.module or not dotted else [dotted]
        for target in targets:
            while target and ".".join(target) not in known:
                target = target[:-1]
            if target:
                out.add(".".join(target))
    return out - {_name(path)}


def test_every_module_is_placed():
    mods = {_name(p) for p in PKG.rglob("*.py")} - {"", "__main__"}
    placed = set(ORDER)
    assert mods <= placed, f"place new modules in ORDER: {sorted(mods - placed)}"


def test_no_generic_module_imports_the_servo_rig():
    """The servo package sits on top: a module outside it never imports it."""
    generic = [n for n in ORDER if not (n == "servo" or n.startswith("servo.")) and n != "cli"]
    bad = {n: sorted(i for i in _imports(_path(n)) if i == "servo" or i.startswith("servo."))
           for n in generic if _path(n).exists()}
    bad = {n: v for n, v in bad.items() if v and n not in SERVO_PENDING}
    assert not bad, f"generic modules import the servo rig: {bad}"


@pytest.mark.parametrize("name", ORDER)
def test_no_upward_imports(name):
    path = _path(name)
    if not path.exists():
        pytest.skip("not written yet")
    allowed = set(ORDER[: ORDER.index(name)])
    bad = _imports(path) - allowed
    assert not bad, f"{name} imports higher layers {sorted(bad)}"


_SERVO_WORDS = re.compile(r"servo|rpm|encoder|tacho", re.IGNORECASE)
# generic modules exempt from the servo-words check (allowed to speak of the servo rig); kept empty
SERVO_WORDS_PENDING: set[str] = set()


def _servo_words(path: Path) -> list[tuple[int, str]]:
    """Names, imports and string constants (docstrings excepted) of *path* that speak of the servo rig."""
    tree = ast.parse(path.read_text())
    docs = {id(node.body[0].value) for node in ast.walk(tree)
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.body
            and isinstance(node.body[0], ast.Expr) and isinstance(node.body[0].value, ast.Constant)}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            text = "" if id(node) in docs else node.value
        else:
            text = {ast.Name: "id", ast.Attribute: "attr", ast.arg: "arg", ast.FunctionDef: "name",
                    ast.ClassDef: "name", ast.alias: "name", ast.ImportFrom: "module"}.get(type(node), "")
            text = (getattr(node, text, None) or "") if text else ""
        if _SERVO_WORDS.search(text):
            out.append((node.lineno, text[:60]))
    return out


@pytest.mark.parametrize("name", [n for n in ORDER if not (n == "servo" or n.startswith("servo.") or n == "cli")])
def test_generic_code_does_not_speak_of_the_servo(name):
    """Outside fdi_symbolic/servo/ (and the CLI above it) no name, import, default or message refers
    to the servo, rpm, the encoder or the tachogenerator (docstrings may use the servo's model file as an example)."""
    if name in SERVO_WORDS_PENDING or not _path(name).exists():
        pytest.skip("exempt (SERVO_WORDS_PENDING) or not in the package")
    found = _servo_words(_path(name))
    assert not found, f"{name} speaks of the servo rig at {found}"


def test_package_exports_the_names_users_need():
    """``import fdi_symbolic`` gives what a script needs from the model file to a campaign, each name once in
    ``__all__`` (the run-time ones imported on first use, casadi, matplotlib and dask not at all); not the paper's
    experiments (:mod:`fdi_symbolic.servo`); an unknown name is an AttributeError."""
    import subprocess
    import sys

    import fdi_symbolic
    from fdi_symbolic import errors, injection

    names = ("TransferMatrixModel", "ModelOptions", "design_structured_residuals", "ResidualDesign", "FaultSignature",
             "realize", "DiscreteResidualFilter", "emit", "Record", "simulate_model", "calibrate_thresholds",
             "noise_thresholds", "ResidualMonitor", "model_monitors", "ModelErrorBound", "Scenario",
             "run_model_campaign", *(f.__name__ for f in injection.GENERIC_FAULTS), *errors.__all__)
    assert len(fdi_symbolic.__all__) == len(set(fdi_symbolic.__all__)), "a name listed twice in __all__"
    assert set(fdi_symbolic.__all__) == set(names)
    for name in names:
        assert callable(getattr(fdi_symbolic, name)), name
    assert fdi_symbolic.Record is fdi_symbolic.records.Record and fdi_symbolic.Scenario is fdi_symbolic.campaign.Scenario
    for name in ("experiment1", "experiment2", "nope"):
        with pytest.raises(AttributeError, match=f"no attribute '{name}'"):
            getattr(fdi_symbolic, name)
    code = ("import sys, fdi_symbolic; print(sorted(m for m in ('casadi', 'matplotlib', 'dask', 'control', "
            "'fdi_symbolic.codegen', 'fdi_symbolic.monitor', 'fdi_symbolic.campaign') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", f"import fdi_symbolic imports {out.strip()}"


@pytest.mark.parametrize("name", ["monitor", "thresholds", "modelerror", "numerics", "uncertainty"])
def test_shared_numerics_are_public_no_private_imports_among_these_modules(name):
    """Tustin sections, impulse responses, l1 norms and named vectors have one public home (numerics)."""
    tree = ast.parse((PKG / f"{name}.py").read_text())
    own = {"monitor", "thresholds", "modelerror", "numerics"}
    bad = [f"{node.module}.{a.name}" for node in ast.walk(tree)
           if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module in own
           for a in node.names if a.name.startswith("_")]
    assert not bad, f"{name} imports private names {bad}"
