"""Test files are named after what they cover: ``tests/test_<module>.py`` for a module of the package (a subpackage's
module joined by ``_``: ``test_codegen_precision.py`` for ``fdi_symbolic/codegen/precision.py``,
``test_servo_plant.py`` for ``fdi_symbolic/servo/plant.py``), ``tests/test_<module>_<aspect>.py`` for one aspect of
a module (``test_design_paper.py``), ``tests/test_example_<model>.py`` for an end-to-end example on a model file
``models/<model>.toml``, or one of the cross-cutting files of ``CROSS_CUTTING``.
"""

from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
PKG = TESTS.parent / "fdi_symbolic"
MODELS = TESTS.parent / "models"

# files that check the package as a whole, not one module
CROSS_CUTTING = {
    "test_docs.py": "every public name documents itself with a runnable example",
    "test_docstrings.py": "numpydoc sections of the package's docstrings",
    "test_notebooks.py": "every notebook runs top to bottom",
    "test_layering.py": "lower layers never import higher ones",
    "test_layout.py": "test files are named after what they cover (this file)",
    "test_house.py": "no tracker references or change narration in docstrings, comments and pages",
    "test_wheel.py": "the wheel and sdist, installed into a fresh environment and run from an empty folder",
}


def modules() -> set[str]:
    """The package's modules, as test-file stems: ``codegen_precision``."""
    out = set()
    for p in PKG.rglob("*.py"):
        rel = p.relative_to(PKG).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        if parts and not parts[-1].startswith("_"):
            out.add("_".join(parts))
    return out


def covers(stem: str, homes: set[str]) -> bool:
    """Whether the test file ``test_<stem>.py`` is named after a module, a module's aspect or a model's example."""
    if stem.startswith("example_"):
        return (MODELS / f"{stem.removeprefix('example_')}.toml").exists()
    return any(stem == m or stem.startswith(m + "_") for m in homes)


def test_modules_are_found():
    homes = modules()
    assert {"design", "monitor", "campaign", "codegen", "codegen_precision", "servo_plant", "servo_campaign"} <= homes


@pytest.mark.parametrize("path", sorted(TESTS.glob("test_*.py")), ids=lambda p: p.name)
def test_every_test_file_is_named_after_what_it_covers(path):
    if path.name in CROSS_CUTTING:
        return
    stem = path.stem.removeprefix("test_")
    assert covers(stem, modules()), (
        f"tests/{path.name} is named after no module of fdi_symbolic (test_<module>.py, test_<module>_<aspect>.py), "
        f"no model file (test_example_<model>.py), and is not in the cross-cutting list")


def test_the_rule_refuses_what_it_should():
    homes = modules()
    assert covers("design_paper", homes) and covers("servo_plant", homes) and covers("example_three_tank", homes)
    assert not covers("hardening", homes) and not covers("runtime", homes) and not covers("example_nowhere", homes)
    assert not covers("designs", homes)


def test_test_files_say_what_they_cover():
    """Every test file opens with a docstring, and it does not begin with an issue number."""
    import ast

    for path in sorted(TESTS.glob("test_*.py")):
        doc = ast.get_docstring(ast.parse(path.read_text()))
        assert doc, f"tests/{path.name} has no module docstring"
        assert not doc.lower().startswith("issue"), f"tests/{path.name}'s docstring starts with an issue number"
