"""Moved: the measured accuracy of single precision lives in :mod:`fdi_symbolic.codegen.accuracy`.
This module forwards the old names."""
from ._moved import forward

__getattr__ = forward(__name__, {}, default="fdi_symbolic.codegen.accuracy")
