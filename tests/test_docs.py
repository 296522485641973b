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
