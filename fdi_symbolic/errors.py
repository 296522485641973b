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
    "StructureWarning",
    "TimeScaleWarning",
    "NumericsWarning",
    "CampaignWarning",
    "RealizationError",
    "CodegenError",
    "SimulationError",
    "InternalError",
]


class FDIError(Exception):
    """Base class of every fdi-symbolic error.

    Examples
    --------
    >>> from fdi_symbolic.errors import FDIError, ModelError
    >>> issubclass(ModelError, FDIError)
    True
    """


class ModelError(FDIError, ValueError):
    """A transfer-matrix model is malformed (shape, names, entries, file).

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> try:
    ...     TransferMatrixModel.from_strings([["s^2/(s+1)"]])
    ... except ModelError as exc:
    ...     print(type(exc).__name__)
    ModelError
    """


class ParseError(ModelError):
    """A model string is not a rational expression of the allowed grammar.

    Examples
    --------
    >>> from fdi_symbolic.parsing import parse_rational
    >>> try:
    ...     parse_rational("exp(-s)")
    ... except ParseError:
    ...     print("refused")
    refused
    """


class DesignError(FDIError, ValueError):
    """A residual specification cannot be met (infeasible, unknown fault, bad poles).

    Examples
    --------
    >>> issubclass(DesignError, ValueError)
    True
    """


class SignatureError(FDIError, ValueError):
    """A fault-signature table is malformed (shape, names, non-binary entries).

    Examples
    --------
    >>> issubclass(SignatureError, ValueError)
    True
    """


class StabilityWarning(UserWarning):
    """Stability of a filter could not be proven for all parameter values.

    Examples
    --------
    >>> issubclass(StabilityWarning, UserWarning)
    True
    """


class StructureWarning(UserWarning):
    """A requested structure leaves a detectable fault unseen by every residual (legitimate, but worth knowing).

    Examples
    --------
    >>> issubclass(StructureWarning, UserWarning)
    True
    """


class TimeScaleWarning(UserWarning):
    """Given filter poles are far from the plant's time scale (faults may hide in the filter's dynamics).

    Examples
    --------
    >>> issubclass(TimeScaleWarning, UserWarning)
    True
    """


class NumericsWarning(UserWarning):
    """A computation that loses precision: a filter pole that nearly cancels a zero it does not cancel, a
    realization whose measured accuracy is below what its use needs.

    Examples
    --------
    >>> issubclass(NumericsWarning, UserWarning)
    True
    """


class CampaignWarning(UserWarning):
    """A campaign runs with less than was asked (fewer worker processes than requested: cores or memory).

    Examples
    --------
    >>> issubclass(CampaignWarning, UserWarning)
    True
    """


class RealizationError(FDIError, ValueError):
    """A design cannot be realized or discretized (unbound parameters, bad Ts, unstable filter).

    Examples
    --------
    >>> issubclass(RealizationError, ValueError)
    True
    """


class CodegenError(FDIError, ValueError):
    """Code cannot be generated (unsafe name, unwritable output, failed compile).

    Examples
    --------
    >>> issubclass(CodegenError, ValueError)
    True
    """


class SimulationError(FDIError, ValueError):
    """A simulation, record or monitoring request is malformed (faults, times, shapes, data).

    Examples
    --------
    >>> issubclass(SimulationError, ValueError)
    True
    """


class InternalError(FDIError, RuntimeError):
    """A mathematical invariant of the toolkit's own computation failed: a defect of fdi-symbolic, not of the input.

    The message names the model and the step; please report it with the model.  The command line prints it on one
    line (the traceback with ``FDI_SYMBOLIC_DEBUG=1``).

    Examples
    --------
    >>> issubclass(InternalError, RuntimeError)
    True
    >>> str(InternalError.at("servo", "residual r1", "a test"))  # doctest: +ELLIPSIS
    "model 'servo', residual r1: a test; this is a defect of fdi-symbolic, please report it with the model ..."
    """

    @classmethod
    def at(cls, model: str, step: str, detail: object) -> InternalError:
        """The error of model *model* at *step* (what failed: *detail*), with the request to report it."""
        return cls(f"model {model!r}, {step}: {detail}; this is a defect of fdi-symbolic, please report it with the "
                   "model (FDI_SYMBOLIC_DEBUG=1 shows the traceback)")
