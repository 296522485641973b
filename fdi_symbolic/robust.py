"""Robust evaluation of any model's residuals from its model file alone: the ``fixed``, ``fixed-robust`` and
``adaptive`` monitors the servo's experiment 1 has, for an engineer's own plant.

- ``fixed``: thresholds ``margin * max |r_i|`` of a nominal fault-free run of the model's plant
  (:func:`~fdi_symbolic.plant.simulate_model` with the declared ``[signals] noise``), as in the paper.  Blind to
  model error: a plant inside the declared uncertainty may false-alarm.
- ``fixed-robust``: one constant threshold per residual that covers noise (``false_alarms_per_hour``) and the
  model error of every plant in the declared box for inputs within ``input_range``
  (:class:`~fdi_symbolic.modelerror.ModelErrorEnvelope`: ``noise + offset + gain @ max |u - u0|``, its ``offset``
  holding the discretization term of a plant with held inputs at the same ``|u - u0|``).
- ``adaptive``: noise thresholds plus the model-error bound ``J(t)`` computed from the measured inputs and
  outputs (:class:`~fdi_symbolic.modelerror.ModelErrorBound`, provable over the declared box), the noise that
  ``J`` picks up from the outputs included in the noise part.

Both bounds cover the plant as it is sampled: the model file's ``[runtime] inputs`` (``"hold"``, the default: a
sampled controller holds its inputs between samples, as :func:`~fdi_symbolic.plant.simulate_model` simulates; or
``"tustin"``), or ``model_monitors(plant=...)``.

The robust evaluations need the model's declared parameter uncertainty (``[parameters.X] uncertainty`` or
``min``/``max``) and sensor noise (``[signals.Y] noise``); a model without them has ``fixed`` only.

Everything is in the model's absolute units: inputs and records are absolute, the model's ``[runtime]
operating_point`` is subtracted inside the monitor (and ``input_range`` is absolute too).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import SimulationError

__all__ = ["EVALUATIONS", "ROBUST_FALSE_ALARMS_PER_HOUR", "ModelMonitors", "available_evaluations", "input_profile",
           "model_monitors", "signals_over"]

#: the evaluations of a model's residuals, as for the servo's experiment 1
EVALUATIONS = ("fixed", "fixed-robust", "adaptive", "cusum")

#: false-alarm onsets per hour from noise the robust thresholds are set for (the servo's value)
ROBUST_FALSE_ALARMS_PER_HOUR = 0.1

_CACHE: dict[tuple, Any] = {}
_CACHE_SIZE = 8


def available_evaluations(model: Any) -> tuple[str, ...]:
    """The evaluations *model* supports: all four with declared parameter uncertainty and noise on every output,
    else ``("fixed",)``.

    Parameters
    ----------
    model : TransferMatrixModel
        The model.

    Returns
    -------
    tuple of str

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> m = TransferMatrixModel.from_file("models/three_tank.toml")
    >>> available_evaluations(m)
    ('fixed', 'fixed-robust', 'adaptive', 'cusum')
    >>> available_evaluations(TransferMatrixModel.from_strings([["1/(s + 1)"]]))
    ('fixed',)
    """
    ok = bool(model.parameter_bounds) and all(y in model.noise and model.noise[y] > 0 for y in model.outputs)
    return EVALUATIONS if ok else ("fixed",)


@dataclass(frozen=True)
class ModelMonitors:
    """A model's residual filter and its three evaluations (see the module); :meth:`monitor` builds one.

    Parameters
    ----------
    design : ResidualDesign
        The design monitored (the model's default design, its model file's ``[design]``, unless one was given).
    filter : DiscreteResidualFilter
        The design realized at the nominal values and the model's ``[runtime] Ts``.
    mask : float
        Seconds from each record's first sample without flags.
    fixed : numpy.ndarray
        The ``fixed`` thresholds (a nominal fault-free run, times the margin).
    noise : numpy.ndarray or None
        The ``adaptive`` noise thresholds (the noise ``bound`` picks up included); None without declared uncertainty.
    robust : numpy.ndarray or None
        The ``fixed-robust`` thresholds; None without declared uncertainty.
    bound : ModelErrorBound or None
        ``J(t)`` from the measured inputs and outputs.
    envelope : ModelErrorEnvelope or None
        The input-only model-error envelope behind ``robust``.
    input_range : dict
        Per input, the absolute ``(min, max)`` the ``fixed-robust`` thresholds hold over.
    plant : str or None
        The plant the robust evaluations cover: ``"zoh"`` (inputs held between samples) or ``"tustin"``; None with
        ``fixed`` alone.
    sequential : CusumTest or None
        The ``cusum`` evaluation's tests (:class:`~fdi_symbolic.sequential.CusumTest`): each residual whitened by
        its noise, for the same stated false-alarm rate per monitor as the noise thresholds (shared out over the
        residuals), with ``J(t)`` as its dead zone.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> mons = model_monitors(TransferMatrixModel.from_strings([["1/(s + 1)"], ["2/(s + 3)"]]), mask=5.0, Ts=0.1)
    >>> mons.evaluations, mons.monitor("fixed").mask
    (('fixed',), 5.0)
    """

    design: Any
    filter: Any
    mask: float
    fixed: np.ndarray
    noise: np.ndarray | None = None
    robust: np.ndarray | None = None
    bound: Any = None
    envelope: Any = None
    input_range: Mapping[str, tuple[float, float]] | None = None
    plant: str | None = None
    sequential: Any = None

    @property
    def evaluations(self) -> tuple[str, ...]:
        """The evaluations these monitors have."""
        return EVALUATIONS if self.bound is not None else ("fixed",)

    def thresholds(self, evaluation: str = "fixed") -> np.ndarray:
        """The constant thresholds of *evaluation* (for ``adaptive``: its noise part; ``J(t)`` adds to it)."""
        self._check(evaluation)
        return {"fixed": self.fixed, "fixed-robust": self.robust, "adaptive": self.noise, "cusum": self.noise}[evaluation]

    def _check(self, evaluation: Any) -> None:
        if evaluation not in EVALUATIONS:
            raise SimulationError(f"evaluation must be one of {list(EVALUATIONS)}, got {evaluation!r}")
        if evaluation not in self.evaluations:
            model = self.design.model
            lacks = "no parameter uncertainty" if not model.parameter_bounds else "no noise on some outputs"
            raise SimulationError(
                f"evaluation {evaluation!r} needs the model's declared uncertainty and sensor noise: model "
                f"{model.name!r} declares {lacks} ([parameters.X] uncertainty = 0.05 and [signals.Y] noise = sigma "
                "in the model file)")

    def monitor(self, evaluation: str = "adaptive", **options: Any):
        """A :class:`~fdi_symbolic.monitor.ResidualMonitor` of *evaluation* (``"fixed"``, ``"fixed-robust"``,
        ``"adaptive"`` or ``"cusum"``); *options* are further keyword arguments of the monitor (``debounce``, ``hold``, ...)."""
        from .monitor import ResidualMonitor

        self._check(evaluation)
        upper = self.bound if evaluation in ("adaptive", "cusum") else None
        if evaluation == "cusum":
            options = {"sequential": self.sequential, **options}
        return ResidualMonitor(self.filter, self.thresholds(evaluation), mask=self.mask, upper=upper, **options)


def _input_range(model: Any, given: Any, profile: np.ndarray | None) -> dict[str, tuple[float, float]]:
    """Per input, the absolute range the fixed-robust thresholds hold over: *given*, else the input profile's, else
    the declared ``[signals]`` range, else the operating point alone."""
    from .modelfile import DEFAULT_SIGNAL_LIMIT

    op = model.operating_point
    out = {}
    if given is not None:
        if not isinstance(given, Mapping):
            raise SimulationError(f"input_range must be a mapping input -> (min, max), got {type(given).__name__}")
        unknown = sorted(set(given) - set(model.inputs))
        if unknown:
            raise SimulationError(f"input_range names unknown inputs {unknown}; the inputs are {list(model.inputs)}")
    for j, name in enumerate(model.inputs):
        if given is not None and name in given:
            try:
                lo, hi = (float(v) for v in given[name])
            except (TypeError, ValueError):
                raise SimulationError(f"input_range[{name!r}] must be (min, max), got {given[name]!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise SimulationError(f"input_range[{name!r}] must be finite with min <= max, got {given[name]!r}")
        elif profile is not None:
            lo, hi = float(np.min(profile[:, j])), float(np.max(profile[:, j]))
        elif name in model.signal_ranges and model.signal_ranges[name] != (-DEFAULT_SIGNAL_LIMIT, DEFAULT_SIGNAL_LIMIT):
            lo, hi = (float(v) for v in model.signal_ranges[name])
        else:
            lo = hi = float(op.get(name, 0.0))
        out[name] = (lo, hi)
    return out


def _robust_parts(model: Any, design: Any, filt: Any, plant: str, steps: Mapping[str, float],
                  amplitudes: Mapping[str, float]) -> tuple[Any, Any]:
    """The model-error bound and envelope of *design* at the filter's Ts for *plant*, the held plant's input changes
    per sample *steps* and largest ``|u - u0|`` *amplitudes* (cached: each samples the declared box)."""
    from .modelerror import ModelErrorBound, ModelErrorEnvelope

    key = (model.name, str(model.G), str(model.Gd), tuple(sorted(model.nominal.items())),
           tuple(sorted(model.parameter_bounds.items())), tuple(sorted(model.input_offsets.items())),
           str(design.Q), float(filt.Ts), plant, tuple(sorted(steps.items())), tuple(sorted(amplitudes.items())))
    if key not in _CACHE:
        bound = ModelErrorBound(design, filt.Ts, params=model.nominal, plant=plant, input_steps=steps)
        # coefficients monotone over the box (the bound's enclosures equal the vertex values): the envelope's maximum
        # is at the vertices, which are then enough (the discretization taps are sampled maxima: left out)
        k = len(bound._sos)
        points = "vertices" if np.all(bound.weights[:, :k] <= bound.inner[:, :k] * (1 + 1e-9) + 1e-300) else "box"
        env = ModelErrorEnvelope(design, filt.Ts, params=model.nominal, points=points, plant=plant,
                                 input_bounds=amplitudes)
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = (bound, env)
    return _CACHE[key]


def model_monitors(model: Any, inputs: Any = None, duration: float | None = None, margin: float = 1.5,
                   false_alarms_per_hour: float = ROBUST_FALSE_ALARMS_PER_HOUR, input_range: Any = None,
                   mask: float | None = None, Ts: float | None = None, seed: int = 0,
                   evaluations: Sequence[str] | None = None, fixed: Any = None,
                   disturbances: Any = None, design: Any = None, plant: str | None = None,
                   nuisance: float | None = None) -> ModelMonitors:
    """The monitors of a model's default design (or of *design*) for every evaluation it supports (see the module),
    from the model file alone.

    Parameters
    ----------
    model : TransferMatrixModel
        The model, with nominal values (and, for the robust evaluations, declared uncertainty and sensor noise).
    inputs : array_like or callable, optional
        The absolute input profile of the calibration run (``(N, nu)`` or a function of the time vector); default:
        held at the operating point (0 for inputs without one).
    duration : float, optional
        Seconds of the calibration run (default: 10 masks, at least 100 samples).
    margin : float, default 1.5
        Factor on the calibration run's largest fault-free residual (``fixed``).
    false_alarms_per_hour : float, default ROBUST_FALSE_ALARMS_PER_HOUR
        The noise part of the robust thresholds.
    input_range : mapping input -> (min, max), optional
        Absolute inputs the ``fixed-robust`` thresholds must hold over (default: the range of *inputs*, else the
        declared ``[signals]`` range, else the operating point); with held inputs both robust evaluations cover the
        discretization error of inputs in it (changes per sample up to its width).
    mask, Ts : float, optional
        Seconds without flags and the sample time (default: the model's ``[runtime]`` values).
    seed : int, default 0
        Noise seed of the calibration run.
    evaluations : sequence of str, optional
        The evaluations wanted (default: :func:`available_evaluations`); one the model cannot support is refused.
    fixed : sequence of float, optional
        The ``fixed`` thresholds (instead of calibrating them).
    disturbances : array_like or callable, optional
        The disturbances of the calibration run, as *inputs* (default 0).
    design : ResidualDesign, optional
        The design to monitor, of *model* (default: the model's default design, its ``[design]`` table).
    plant : {"zoh", "tustin"}, optional
        The plant the robust evaluations cover (:class:`~fdi_symbolic.modelerror.ModelErrorBound`'s ``plant=``):
        default, the model file's ``[runtime] inputs`` (``"hold"``, the default, is ``"zoh"``: a sampled controller
        holds its inputs between samples, as the calibration run simulates).
    nuisance : float, optional
        Seconds of the longest window of the ``"cusum"`` evaluation's GLR with the model-error bound's terms as
        nuisance parameters (:class:`~fdi_symbolic.sequential.CusumTest`'s ``nuisance``): long enough to span the
        changes of the operating point that tell a model error from a fault (e.g. a step of the input profile).
        Default: none (the CUSUM alone).

    Returns
    -------
    ModelMonitors

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> m = TransferMatrixModel.from_strings([["K/(s + 1)"], ["1/(s + 2)"]], params={"K": 2.0})
    >>> m.declare_uncertainty(parameters={"K": 0.1}, noise={"y1": 0.01, "y2": 0.01})
    >>> mons = model_monitors(m, inputs=lambda t: 1.0 + (t > 10), mask=5.0, Ts=0.05)
    >>> mons.evaluations
    ('fixed', 'fixed-robust', 'adaptive', 'cusum')
    >>> bool(mons.robust[1] > mons.noise[1])       # r2 sees K: its constant threshold covers 10 % of K at u = 2
    True
    >>> mons.plant           # a plant whose inputs are held between samples ([runtime] inputs = "hold", the default)
    'zoh'
    """
    from .design import ResidualDesign, design_structured_residuals
    from .model import TransferMatrixModel
    from .modelerror import sampled_plant
    from .monitor import _as_thresholds
    from .plant import simulate_model
    from .realize import realize
    from .thresholds import calibrate_thresholds, mask_of, noise_thresholds

    if not isinstance(model, TransferMatrixModel):
        raise SimulationError(f"model must be a TransferMatrixModel, got {type(model).__name__}")
    can = available_evaluations(model)
    wanted = can if evaluations is None else _check_evaluations(evaluations)
    missing = [e for e in wanted if e not in can]
    if missing:
        raise SimulationError(
            f"evaluations {missing} need declared parameter uncertainty and sensor noise on every output; model "
            f"{model.name!r} declares {sorted(model.parameter_bounds) or 'no uncertainty'} and noise on "
            f"{sorted(model.noise) or 'no output'} ([parameters.X] uncertainty and [signals.Y] noise in the model file)")
    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not (math.isfinite(margin) and margin > 0):
        raise SimulationError(f"margin must be a positive number, got {margin!r}")
    if nuisance is not None and (isinstance(nuisance, bool) or not isinstance(nuisance, (int, float))
                                 or not (math.isfinite(nuisance) and nuisance > 0)):
        raise SimulationError(f"nuisance must be a positive number of seconds, got {nuisance!r}")
    if design is None:
        design = design_structured_residuals(model, **model.design_options())
    elif not isinstance(design, ResidualDesign):
        raise SimulationError(f"design must be a ResidualDesign, got {type(design).__name__}")
    elif design.model is not model:
        raise SimulationError(f"design is a design of model {design.model.name!r}, not of {model.name!r}: design it "
                              "on the model given")
    try:
        plant = sampled_plant(model, plant)
    except ValueError as e:
        raise SimulationError(str(e)) from None
    filt = realize(design, params=model.nominal, Ts=Ts)
    mask = mask_of(filt, mask)                 # given, else the model's [runtime] mask, else refused
    if duration is None:
        duration = max(10.0 * mask, 100 * filt.Ts)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (mask < duration <= 1e7):
        raise SimulationError(f"duration must be a number of seconds above the {mask:g} s mask, got {duration!r}")
    t = np.arange(max(2, int(round(duration / filt.Ts)))) * filt.Ts
    U = input_profile(model, inputs, t)
    if fixed is None:
        D = None if disturbances is None else signals_over(disturbances, t, model.nd, "disturbances")
        cal = simulate_model(model, U, filt.Ts, (), dict(model.noise), D, seed)
        fixed = calibrate_thresholds(filt, [cal], margin=margin, mask=mask)
    fixed = _as_thresholds(fixed, filt.nr)
    if set(wanted) == {"fixed"}:
        return ModelMonitors(filt.design, filt, mask, fixed)
    rng = _input_range(model, input_range, U if inputs is not None else None)
    op = model.operating_point
    dev = {k: (lo - op.get(k, 0.0), hi - op.get(k, 0.0)) for k, (lo, hi) in rng.items()}
    # the held plant's discretization error holds for inputs in the same range: changes per sample up to its width
    # (a step from the operating point included), |u - u0| up to its farthest end
    steps = {k: max(hi, 0.0) - min(lo, 0.0) for k, (lo, hi) in dev.items()}
    amplitudes = {k: max(abs(lo), abs(hi)) for k, (lo, hi) in dev.items()}
    bound, env = _robust_parts(model, filt.design, filt, plant, steps, amplitudes)
    sigma = dict(model.noise)
    noise = noise_thresholds(filt, sigma, false_alarms_per_hour, allowance=bound.noise_terms(sigma))
    du = np.array([amplitudes[k] for k in model.inputs])
    robust = noise_thresholds(filt, sigma, false_alarms_per_hour) + env.offset + (env.gain @ du if len(du) else 0.0)
    from .sequential import MAX_WINDOW, CusumTest

    windows = None
    if nuisance is not None:
        windows = int(round(nuisance / filt.Ts))
        if not 1 <= windows <= MAX_WINDOW:
            raise SimulationError(f"nuisance = {nuisance:g} s is {windows} samples at Ts = {filt.Ts:g} s; the windows "
                                  f"take 1 ... {MAX_WINDOW} samples")
    seq = CusumTest(filt, sigma, hours=filt.nr / float(false_alarms_per_hour), nuisance=windows)
    return ModelMonitors(filt.design, filt, mask, fixed, noise, robust, bound, env, rng, plant, seq)


def input_profile(model: Any, inputs: Any, t: np.ndarray) -> np.ndarray:
    """The absolute inputs ``(len(t), nu)`` of a run: *inputs* (an array, or a function of the time vector), or the
    model's operating point held (0 for inputs without one) when None.

    Parameters
    ----------
    model : TransferMatrixModel
        The model (its inputs and operating point).
    inputs : array_like, callable or None
        The profile.
    t : numpy.ndarray
        The run's sample times, seconds.

    Returns
    -------
    numpy.ndarray

    Examples
    --------
    >>> import numpy as np
    >>> from fdi_symbolic import TransferMatrixModel
    >>> m = TransferMatrixModel.from_strings([["1/(s + 1)"]])
    >>> input_profile(m, lambda t: np.sin(t), np.arange(3.0)).shape
    (3, 1)
    """
    if inputs is None:
        op = model.operating_point
        return np.tile([float(op.get(k, 0.0)) for k in model.inputs], (len(t), 1)).reshape(len(t), model.nu)
    return signals_over(inputs, t, model.nu, "inputs")


def signals_over(given: Any, t: np.ndarray, n: int, what: str) -> np.ndarray:
    """An ``(len(t), n)`` array of signals from *given* (an array, or a function of the time vector), finite; zeros
    for None.

    Parameters
    ----------
    given : array_like, callable or None
        The signals.
    t : numpy.ndarray
        The sample times, seconds.
    n : int
        The number of signals.
    what : str
        Their name in the error messages.

    Returns
    -------
    numpy.ndarray

    Examples
    --------
    >>> import numpy as np
    >>> signals_over(None, np.arange(3.0), 2, "disturbances").shape
    (3, 2)
    """
    if given is None:
        return np.zeros((len(t), n))
    U = given(t) if callable(given) else given
    try:
        U = np.asarray(U, dtype=float).reshape(len(t), n)
    except (TypeError, ValueError):
        raise SimulationError(f"{what} must give a ({len(t)}, {n}) array (an array, or a function of the time "
                              "vector)") from None
    if not np.all(np.isfinite(U)):
        raise SimulationError(f"{what} contain NaN or inf")
    return U


def _check_evaluations(evaluations: Any) -> tuple[str, ...]:
    ev = (evaluations,) if isinstance(evaluations, str) else tuple(evaluations)
    bad = [e for e in ev if e not in EVALUATIONS]
    if bad or not ev:
        raise SimulationError(f"unknown evaluations {bad}; expected a non-empty subset of {list(EVALUATIONS)}")
    return tuple(dict.fromkeys(ev))
