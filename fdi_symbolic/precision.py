"""Moved: single precision and the realization forms live in :mod:`fdi_symbolic.codegen.precision`.
This module forwards the old names."""
from ._moved import forward

__getattr__ = forward(__name__, {}, default="fdi_symbolic.codegen.precision")
