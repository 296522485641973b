"""Every public function and class documents itself with a runnable example (run as doctests by pytest)."""

import importlib
import inspect

import pytest

from .test_layering import ORDER


@pytest.mark.parametrize("name", ORDER)
def test_public_api_has_examples(name):
    mod = importlib.import_module(f"fdi_symbolic.{name}")
    missing = []
    for attr in getattr(mod, "__all__", []):
        obj = getattr(mod, attr)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            doc = inspect.getdoc(obj) or ""
            if "Examples" not in doc or ">>>" not in doc:
                missing.append(attr)
    assert not missing, f"{name}: public names without a docstring example: {missing}"


def test_guide_vehicle_example_runs_with_the_stated_results():
    """The user guide's 'Parameters that vary while running' block (docs/guide/runtime.md), run as written: the
    filter fed vx(t) per sample has no false alarm on the speed ramp, the one frozen at 25 m/s has the 116 the page
    states."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "docs" / "guide" / "runtime.md").read_text()
    section = text[text.index("## Parameters that vary while running"):]
    block = re.search(r"```python\n(.*?)```", section, flags=re.S).group(1)
    lines = block.splitlines()
    lines[-2] = "fed = " + lines[-2]
    lines[-1] = "frozen = " + lines[-1]
    space: dict = {}
    exec(compile("\n".join(lines), "runtime.md-vehicle", "exec"), space)
    assert space["fed"].false_alarm_count == 0
    assert space["frozen"].false_alarm_count == 116


def test_readme_example_runs(tmp_path, monkeypatch):
    """The README's ten-line example, run as written from a folder holding models/: it designs the servo, prints a
    strong signature and writes the generated filter with its manifest."""
    import contextlib
    import io
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    text = (root / "README.md").read_text()
    block = re.search(r"```python\n(.*?)```", text, flags=re.S).group(1)
    (tmp_path / "models").symlink_to(root / "models")
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "README-example", "exec"), {})
    assert out.getvalue().strip().endswith("strong")
    assert sorted(p.name for p in (tmp_path / "out" / "servo").iterdir()) == [
        "servo.c", "servo.h", "servo.manifest.json", "servo.py"]
