"""Exception and warning classes of fdi-symbolic.

Every error the toolkit raises on bad input is one of these.  Each subclasses the
built-in exception a Python user would expect (``ValueError`` for bad values,
``TypeError`` for bad types), so ``except ValueError`` keeps working.

Examples
--------
>>> from fdi_symbolic.errors import ModelError
>>> issubclass(ModelError, ValueError)
True
"""

from __future__ import annotations

__all__ = [
    "FDIError",
    "ModelError",
    "ParseError",
    "DesignError",
    "SignatureError",
    "StabilityWarning",
    "RealizationError",
    "CodegenError",
    "SimulationError",
]


class FDIError(Exception):
    """Base class of every fdi-symbolic error."""


class ModelError(FDIError, ValueError):
    """A transfer-matrix model is malformed (shape, names, entries, file)."""


class ParseError(ModelError):
    """A model string is not a rational expression of the allowed grammar."""


class DesignError(FDIError, ValueError):
    """A residual specification cannot be met (infeasible, unknown fault, bad poles)."""


class SignatureError(FDIError, ValueError):
    """A fault-signature table is malformed (shape, names, non-binary entries)."""


class StabilityWarning(UserWarning):
    """Stability of a filter could not be proven for all parameter values."""


class RealizationError(FDIError, ValueError):
    """A design cannot be realized or discretized (unbound parameters, bad Ts, unstable filter)."""


class CodegenError(FDIError, ValueError):
    """Code cannot be generated (unsafe name, unwritable output, failed compile)."""


class SimulationError(FDIError, ValueError):
    """A simulation, record or monitoring request is malformed (faults, times, shapes, data)."""
