"""The model file's schema: reading a TOML model file, checking every table, and the typed options a model carries.

This module owns what a model file may say and how it is checked: the top-level keys, ``[parameters]``,
``[transfer]``, ``[signals]``, ``[design]``, ``[codegen]`` and ``[runtime]`` (a ``Ts`` is checked by
:func:`fdi_symbolic.numerics.check_sample_time`), the parameter magnitudes :data:`PARAMETER_RANGE` and the default signal range
:data:`DEFAULT_SIGNAL_LIMIT`.  It turns a file into a :class:`ModelFileContents` (the strings of the transfer
matrices, the parameter declarations and the typed :class:`ModelOptions`), which
:meth:`fdi_symbolic.model.TransferMatrixModel.from_dict` builds the model from.  The options are frozen
dataclasses (:class:`DesignOptions`, :class:`CodegenOptions`, :class:`RuntimeOptions`), read as
``model.options.codegen.Ts`` and so on; ``model.meta`` is a read-only view of them for older code.

It may import only :mod:`fdi_symbolic.errors`, :mod:`fdi_symbolic.numerics`, :mod:`fdi_symbolic.files`,
:mod:`fdi_symbolic.parsing` and :mod:`fdi_symbolic.injection` (the fault types a ``[campaign]`` scenario may name;
it imports only errors and parsing): it knows no model, design or filter.

Examples
--------
>>> contents = read_model_file("models/three_tank.toml")
>>> contents.options.codegen.Ts, contents.options.runtime.mask, contents.options.design.scaling
(0.5, 120.0, None)
"""

from __future__ import annotations

import importlib.resources
import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ModelError
from .files import MAX_MODEL_FILE_BYTES, read_text
from .injection import GENERIC_FAULTS, ProcessFault
from .numerics import check_sample_time
from .parsing import is_identifier

__all__ = ["bundled_model", "bundled_models", "DEFAULT_SIGNAL_LIMIT", "PARAMETER_RANGE", "DesignOptions",
           "CodegenOptions", "RuntimeOptions", "CampaignOptions", "ModelOptions", "ModelFileContents", "read_model_file",
           "read_model_data", "file_number", "check_parameter_magnitude", "parameter_interval", "INPUT_SAMPLINGS"]

FILE_KEYS = {"name", "description", "laplace", "inputs", "outputs", "disturbances",
             "parameters", "transfer", "design", "codegen", "runtime", "signals", "campaign"}
PARAM_KEYS = {"value", "positive", "unit", "description", "source", "uncertainty", "min", "max"}
SIGNAL_KEYS = {"min", "max", "unit", "description", "noise", "offset", "alias"}
DESIGN_KEYS = {"normalize", "poles", "scaling", "faults", "process_faults", "structure", "settle"}
CODEGEN_KEYS = {"Ts", "method", "runtime_parameters", "precision"}
RUNTIME_KEYS = {"Ts", "mask", "operating_point", "inputs"}
#: how the plant's inputs act between samples (``[runtime] inputs``): held by a sampled controller, or as Tustin
INPUT_SAMPLINGS = ("hold", "tustin")
CAMPAIGN_KEYS = {"duration", "runs", "onset", "offsets", "gain", "step", "period", "scenarios"}
#: the keys of one ``[campaign.scenarios.NAME]`` table, and the fault types its ``faults`` may name
SCENARIO_KEYS = {"faults", "onset_spread", "model_error", "noise", "declared_box"}
SCENARIO_FAULT_TYPES = tuple(c.__name__ for c in GENERIC_FAULTS if c is not ProcessFault)
#: default plausible range of every signal (in its own units) where the model file declares none: finite values
#: beyond it are a fault of that signal, not data (see ResidualMonitor)
DEFAULT_SIGNAL_LIMIT = 1e12
#: magnitudes a parameter value (nominal, bound or run-time value) may have, besides 0: beyond them the products of
#: parameters in the filter coefficients overflow or underflow double precision (1e308, 1e-308), and no physical
#: constant in any unit system comes near them
PARAMETER_RANGE = (1e-100, 1e100)


# ------------------------------------------------------------------------------------------------ typed options
@dataclass(frozen=True)
class DesignOptions:
    """The ``[design]`` table as written (``None``: the key is not given); :meth:`TransferMatrixModel.design_options`
    turns it into the design's keyword arguments with their effective values.

    Parameters
    ----------
    declared : bool
        Whether the model file has a ``[design]`` table.
    normalize : {"paper", "none"} or None
        The design's row normalization (``"paper"``: the paper's rows, eqs. 18-23).
    poles : "plant", number, list of numbers, mapping residual -> number or list, or None
        The filter poles (``"plant"``: the plant's own denominators; numbers: real poles, each < 0; a table
        ``{ r1 = -2.0 }``: those residuals' poles, the default rule for the others).
    scaling : {"dc", "none"} or None
        ``"dc"``: each residual in the units of the first fault it sees; ``"none"``: the rows as normalized.
    faults : list of str or None
        The default faults to keep (``None``: all of them).
    process_faults : mapping name -> list of entries, or None
        Process-fault columns added to the faults (the design's ``extra_faults``).
    structure : "strong", "weak", 0/1 matrix, list of blind fault-name lists, or None
        The structure to design (``None``: one residual per fault, blind to it).
    settle : float or None
        Seconds within which the default filter poles settle to 1 % (else the ``[runtime] mask``'s; see
        :func:`~fdi_symbolic.design.design_structured_residuals`).

    Examples
    --------
    >>> options = read_model_file("models/servo.toml").options.design
    >>> options.normalize, options.poles, options.settle
    ('paper', None, None)
    """

    declared: bool = False
    normalize: str | None = None
    poles: Any = None
    scaling: str | None = None
    faults: list[str] | None = None
    process_faults: dict[str, list] | None = None
    structure: Any = None
    settle: float | None = None
    _KEYS = ("normalize", "poles", "scaling", "faults", "process_faults", "structure", "settle")


@dataclass(frozen=True)
class CodegenOptions:
    """The ``[codegen]`` table (``None``: the key is not given; the code generator's defaults apply).

    Parameters
    ----------
    declared : bool
        Whether the model file has a ``[codegen]`` table (``make codegen`` emits only those models).
    Ts : float or None
        Sample time of the generated code, seconds.
    method : {"tustin", "zoh"} or None
        The discretization of the generated filters.
    runtime_parameters : bool or None
        Whether the generated code takes the parameters at run time (else they are compiled in).
    precision : {"double", "single"} or None
        The floating-point type of the generated C code.

    Examples
    --------
    >>> read_model_file("models/three_tank.toml").options.codegen.precision
    'single'
    """

    declared: bool = False
    Ts: float | None = None
    method: str | None = None
    runtime_parameters: bool | None = None
    precision: str | None = None
    _KEYS = ("Ts", "method", "runtime_parameters", "precision")


@dataclass(frozen=True)
class RuntimeOptions:
    """The ``[runtime]`` table: how the monitor runs (``None``: not given; there are no plant-specific defaults).

    Parameters
    ----------
    declared : bool
        Whether the model file has a ``[runtime]`` table.
    Ts : float or None
        The monitor's sample time, seconds.
    mask : float or None
        Seconds from the start without flags while the filters settle.
    operating_point : mapping signal -> value, or None
        Subtracted from the signals before filtering.
    inputs : {"hold", "tustin"} or None
        How the plant's inputs act between samples: ``"hold"`` (a sampled controller holds each input until the next
        sample, as :func:`~fdi_symbolic.plant.simulate_model` simulates; what None means) or ``"tustin"`` (the plant
        behaves as its Tustin discretization).  The model-error bounds cover the plant so sampled.

    Examples
    --------
    >>> read_model_file("models/servo.toml").options.runtime
    RuntimeOptions(declared=True, Ts=0.001, mask=3.0, operating_point={'u': 0.00426}, inputs=None)
    """

    declared: bool = False
    Ts: float | None = None
    mask: float | None = None
    operating_point: dict[str, float] | None = None
    inputs: str | None = None
    _KEYS = ("Ts", "mask", "operating_point", "inputs")


@dataclass(frozen=True)
class CampaignOptions:
    """The ``[campaign]`` table: what ``fdi-symbolic compare MODEL.toml`` runs (``None``: the default derived from
    the model, see :func:`fdi_symbolic.campaign.default_model_scenarios`).

    Parameters
    ----------
    declared : bool
        Whether the model file has a ``[campaign]`` table.
    duration : float or None
        Seconds of each run (default: 20 masks).
    runs : int or None
        Runs in all (default: the command's ``--runs``).
    onset : float or None
        Seconds from the start of each run to the fault onsets (default: half the run).
    offsets : list of float or None
        Sensor offsets as multiples of each sensor's smallest detectable offset (default 2, 4, 8).
    gain : float or None
        The actuator gain of the actuator-fault scenarios (default 0.7).
    step : float or None
        The input profile's square wave: amplitude as a fraction of each input's declared range (default 0.1).
    period : float or None
        Seconds of one period of that square wave (default: 8 masks).
    scenarios : dict or None
        Scenarios of the model's own (``[campaign.scenarios.NAME]``: ``faults``, a list of inline tables with a
        ``type`` of :data:`SCENARIO_FAULT_TYPES` and that class's arguments, ``t0`` optional: the campaign's onset;
        ``onset_spread``, ``model_error``, ``noise``, ``declared_box`` as :class:`fdi_symbolic.campaign.Scenario`),
        run beside the default ones (:func:`fdi_symbolic.campaign.declared_scenarios`).

    Examples
    --------
    >>> read_model_file("models/three_tank.toml").options.campaign.offsets
    [2.0, 4.0, 8.0]
    """

    declared: bool = False
    duration: float | None = None
    runs: int | None = None
    onset: float | None = None
    offsets: list[float] | None = None
    gain: float | None = None
    step: float | None = None
    period: float | None = None
    scenarios: dict[str, dict[str, Any]] | None = None
    _KEYS = ("duration", "runs", "onset", "offsets", "gain", "step", "period", "scenarios")


@dataclass(frozen=True)
class ModelOptions:
    """Everything a model carries beside its transfer matrices: the model file's option tables, and what the
    constructors learn (the McMillan degree of a python-control system, the sample time of a discrete one).

    Parameters
    ----------
    design, codegen, runtime : DesignOptions, CodegenOptions, RuntimeOptions
        The model file's tables (empty, ``declared=False``, where absent).
    parameter_info : mapping name -> {"unit", "description", "source"}, or None
        What the model file says about each parameter besides its value.
    signal_units : mapping signal -> unit, or None
        The ``unit`` of each signal the model file's ``[signals]`` table gives one for.
    mcmillan_degree : int or None
        The order of the system a model was converted from (a residual of higher order warns).
    discrete_Ts : float or None
        The sample time of the discrete-time system a model is the Tustin equivalent of.
    extra : mapping
        Any other entries of a ``meta=`` mapping given to the constructor, kept as given.
    campaign : CampaignOptions
        The model file's ``[campaign]`` table (empty, ``declared=False``, where absent).

    Examples
    --------
    >>> ModelOptions.from_meta({"codegen": {"Ts": 0.1}}).codegen
    CodegenOptions(declared=True, Ts=0.1, method=None, runtime_parameters=None, precision=None)
    """

    design: DesignOptions = field(default_factory=DesignOptions)
    codegen: CodegenOptions = field(default_factory=CodegenOptions)
    runtime: RuntimeOptions = field(default_factory=RuntimeOptions)
    parameter_info: dict[str, dict[str, str]] | None = None
    signal_units: dict[str, str] | None = None
    mcmillan_degree: int | None = None
    discrete_Ts: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    campaign: CampaignOptions = field(default_factory=CampaignOptions)

    @classmethod
    def from_tables(cls, data: Mapping[str, Any], where: str = "model") -> ModelOptions:
        """The options of a model file's parsed contents *data* (the ``[design]``, ``[codegen]``, ``[runtime]``
        tables, checked, the parameters' information and the signals' units)."""
        design = _design_options(data.get("design"), where)
        codegen = _codegen_options(data.get("codegen"), where)
        runtime = _runtime_options(data.get("runtime"), where)
        info = {p: {k: v for k, v in spec.items() if k in ("unit", "description", "source")}
                for p, spec in (data.get("parameters") or {}).items() if isinstance(spec, Mapping)}
        units = {n: spec["unit"] for n, spec in (data.get("signals") or {}).items()
                 if isinstance(spec, Mapping) and isinstance(spec.get("unit"), str)}
        return cls(design, codegen, runtime, parameter_info=info, signal_units=units or None,
                   campaign=_campaign_options(data.get("campaign"), where))

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any] | None, where: str = "meta") -> ModelOptions:
        """The options of a ``meta`` mapping (``{"codegen": {"Ts": 0.001}, "mcmillan_degree": 3, ...}``),
        its tables checked as a model file's; other keys are kept in :attr:`extra`."""
        if meta is None:
            return cls()
        if isinstance(meta, ModelOptions):
            return meta
        if not isinstance(meta, Mapping):
            raise ModelError(f"meta must be a mapping (e.g. {{'codegen': {{'Ts': 0.001}}}}), got {type(meta).__name__}")
        kw: dict[str, Any] = {"design": _design_options(meta.get("design"), where),
                              "codegen": _codegen_options(meta.get("codegen"), where),
                              "runtime": _runtime_options(meta.get("runtime"), where),
                              "campaign": _campaign_options(meta.get("campaign"), where)}
        for key in ("parameter_info", "signal_units"):
            if meta.get(key) is not None:
                if not isinstance(meta[key], Mapping):
                    raise ModelError(f"{where}: {key} = {meta[key]!r} must be a mapping by name")
                kw[key] = {k: dict(v) if isinstance(v, Mapping) else v for k, v in meta[key].items()}
        if meta.get("mcmillan_degree") is not None:
            n = meta["mcmillan_degree"]
            if isinstance(n, bool) or not isinstance(n, int) or n < 0:
                raise ModelError(f"{where}: mcmillan_degree = {n!r} must be an integer >= 0")
            kw["mcmillan_degree"] = n
        if meta.get("discrete_Ts") is not None:
            kw["discrete_Ts"] = file_number(meta["discrete_Ts"], f"{where}: discrete_Ts")
        known = {"design", "codegen", "runtime", "campaign", "parameter_info", "signal_units", "mcmillan_degree",
                 "discrete_Ts"}
        kw["extra"] = {k: v for k, v in meta.items() if k not in known}
        return cls(**kw)

    def as_meta(self) -> Mapping[str, Any]:
        """The read-only ``meta`` view of these options: the tables declared, with the keys given, as the model
        file wrote them, and the other entries that are set.

        Examples
        --------
        >>> dict(ModelOptions(codegen=CodegenOptions(True, Ts=0.1, method="tustin")).as_meta()["codegen"])
        {'Ts': 0.1, 'method': 'tustin'}
        """
        out: dict[str, Any] = {}
        for key in ("design", "codegen", "runtime", "campaign"):
            tbl = getattr(self, key)
            if tbl.declared:
                out[key] = _ReadOnly({k: getattr(tbl, k) for k in tbl._KEYS if getattr(tbl, k) is not None})
        for key in ("parameter_info", "signal_units", "mcmillan_degree", "discrete_Ts"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        out.update(self.extra)
        return _ReadOnly(out)


class _ReadOnly(Mapping):
    """A read-only mapping (``model.meta``): a write is refused with a TypeError that says where the options live."""

    def __init__(self, data: dict[str, Any]) -> None:
        self._data = data

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __repr__(self) -> str:
        return repr(self._data)

    def __setitem__(self, key: str, value: Any) -> None:
        raise TypeError(f"model.meta is a read-only view of model.options: set {key!r} with "
                        "model.options = dataclasses.replace(model.options, ...) or assign a whole model.meta = {...}")

    __delitem__ = __setitem__


def _design_options(tbl: Any, where: str) -> DesignOptions:
    if tbl is None:
        return DesignOptions()
    tbl = _check_design_table(tbl, where)
    return DesignOptions(True, **{k: tbl[k] for k in DesignOptions._KEYS if k in tbl})


def _codegen_options(tbl: Any, where: str) -> CodegenOptions:
    if tbl is None:
        return CodegenOptions()
    tbl = _check_codegen_table(tbl, where)
    return CodegenOptions(True, **{k: tbl[k] for k in CodegenOptions._KEYS if k in tbl})


def _campaign_options(tbl: Any, where: str) -> CampaignOptions:
    if tbl is None:
        return CampaignOptions()
    tbl = _check_table(tbl, "campaign", CAMPAIGN_KEYS, where)
    out: dict[str, Any] = {}
    for k in ("duration", "onset", "period"):
        if k in tbl:
            out[k] = file_number(tbl[k], f"{where}: [campaign] {k}")
            if out[k] < 0 or (k != "onset" and out[k] == 0):
                raise ModelError(f"{where}: [campaign] {k} = {tbl[k]!r} must be a positive number of seconds")
    if "runs" in tbl:
        n = tbl["runs"]
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 1_000_000:
            raise ModelError(f"{where}: [campaign] runs = {n!r} must be an integer in 1 ... 1000000")
        out["runs"] = n
    if "offsets" in tbl:
        v = tbl["offsets"]
        if not isinstance(v, list) or not v:
            raise ModelError(f"{where}: [campaign] offsets must be a list of multiples, e.g. offsets = [2, 4, 8]")
        out["offsets"] = [file_number(x, f"{where}: [campaign] offsets") for x in v]
        if any(x <= 0 for x in out["offsets"]):
            raise ModelError(f"{where}: [campaign] offsets = {v!r} must be positive multiples")
    if "gain" in tbl:
        out["gain"] = file_number(tbl["gain"], f"{where}: [campaign] gain")
        if not 0 <= out["gain"] < 1:
            raise ModelError(f"{where}: [campaign] gain = {tbl['gain']!r} must be in [0, 1) (a gain loss)")
    if "step" in tbl:
        out["step"] = file_number(tbl["step"], f"{where}: [campaign] step")
        if not 0 <= out["step"] <= 0.5:
            raise ModelError(f"{where}: [campaign] step = {tbl['step']!r} must be a fraction in [0, 0.5]")
    if "scenarios" in tbl:
        out["scenarios"] = _campaign_scenarios(tbl["scenarios"], where)
    if "duration" in out and "onset" in out and out["onset"] >= out["duration"]:
        raise ModelError(f"{where}: [campaign] onset = {out['onset']:g} s must be before the end of the "
                         f"{out['duration']:g} s run")
    return CampaignOptions(True, **out)


def _campaign_scenarios(tbl: Any, where: str) -> dict[str, dict[str, Any]]:
    """The ``[campaign.scenarios]`` tables checked for their shape (the faults' arguments are checked where the
    scenarios are built, :func:`fdi_symbolic.campaign.declared_scenarios`)."""
    if not isinstance(tbl, Mapping) or not tbl:
        raise ModelError(f"{where}: [campaign] scenarios must be tables [campaign.scenarios.NAME] with faults = [...]")
    out = {}
    for name, spec in tbl.items():
        what = f"{where}: [campaign.scenarios.{name}]"
        if not is_identifier(name):
            raise ModelError(f"{what}: the scenario name must be an identifier")
        if not isinstance(spec, Mapping):
            raise ModelError(f"{what} must be a table with faults = [...]")
        unknown = sorted(set(spec) - SCENARIO_KEYS)
        if unknown:
            raise ModelError(f"{what}: unknown keys {unknown}; expected some of {sorted(SCENARIO_KEYS)}")
        faults = spec.get("faults", [])
        if not isinstance(faults, list) or not all(isinstance(f, Mapping) for f in faults):
            raise ModelError(f"{what}: faults must be a list of inline tables, e.g. "
                             '[{ type = "SensorStuck", sensor = "y1", value = 1.4 }]')
        for f in faults:
            if f.get("type") not in SCENARIO_FAULT_TYPES:
                raise ModelError(f"{what}: fault type {f.get('type')!r} is not one of {list(SCENARIO_FAULT_TYPES)}")
        out[name] = {**spec, "faults": [dict(f) for f in faults]}
    return out


def _runtime_options(tbl: Any, where: str) -> RuntimeOptions:
    if tbl is None:
        return RuntimeOptions()
    tbl = _check_runtime_table(tbl, where)
    return RuntimeOptions(True, **{k: dict(tbl[k]) if k == "operating_point" else tbl[k]
                                   for k in RuntimeOptions._KEYS if k in tbl})


# ------------------------------------------------------------------------------------------------ value checks
def check_parameter_magnitude(name: str, v: float, where: str) -> None:
    """Refuse a parameter value outside :data:`PARAMETER_RANGE` (0 allowed); *where* prefixes the message.

    Parameters
    ----------
    name : str
        The parameter's name, for the message.
    v : float
        The value checked.
    where : str
        Prefix of the message (e.g. ``"m.toml: "``; may be empty).

    Raises
    ------
    ModelError
        *v* is not zero and its magnitude is outside :data:`PARAMETER_RANGE`.

    Examples
    --------
    >>> check_parameter_magnitude("K", 1e200, "")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    fdi_symbolic.errors.ModelError: parameter 'K' = 1e+200 is outside the supported magnitudes 1e-100 ... 1e+100 ...
    """
    if v != 0 and not PARAMETER_RANGE[0] <= abs(v) <= PARAMETER_RANGE[1]:
        raise ModelError(f"{where}parameter {name!r} = {v!r} is outside the supported magnitudes {PARAMETER_RANGE[0]:g} "
                         f"... {PARAMETER_RANGE[1]:g} (or 0): the filter coefficients, products of the parameters, would "
                         "overflow or underflow double precision; rescale the model's units")


def file_number(v: Any, where: str) -> float:
    """*v* as a float: a finite int or float (not a bool), else a ``ModelError`` naming *where*.

    Parameters
    ----------
    v : Any
        The value read from the file.
    where : str
        What the message names (e.g. ``"m.toml: [runtime] Ts"``).

    Returns
    -------
    float

    Examples
    --------
    >>> file_number(3, "Ts")
    3.0
    """
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ModelError(f"{where} = {v!r} must be a number")
    if not math.isfinite(float(v)):
        raise ModelError(f"{where} = {v!r} must be finite")
    return float(v)


def _check_table(tbl: Any, name: str, keys: set[str], where: str) -> Mapping[str, Any]:
    if tbl is None:
        return {}
    if not isinstance(tbl, Mapping):
        raise ModelError(f"{where}: [{name}] must be a table, got {tbl!r}")
    bad = set(tbl) - keys
    if bad:
        raise ModelError(f"{where}: unknown keys {sorted(bad)} in [{name}]; allowed: {sorted(keys)}")
    return tbl


def _check_design_table(tbl: Any, where: str) -> Mapping[str, Any]:
    tbl = _check_table(tbl, "design", DESIGN_KEYS, where)
    if "normalize" in tbl and tbl["normalize"] not in ("paper", "none"):
        raise ModelError(f"{where}: [design] normalize = {tbl['normalize']!r} must be \"paper\" or \"none\"")
    if "scaling" in tbl and tbl["scaling"] not in ("dc", "none"):
        raise ModelError(f"{where}: [design] scaling = {tbl['scaling']!r} must be \"dc\" (each residual in the units "
                         "of the first fault it sees) or \"none\"")
    if "poles" in tbl:
        poles = tbl["poles"]
        if isinstance(poles, Mapping):
            if not poles:
                raise ModelError(f"{where}: [design] poles = {{}}: a table of poles names at least one residual, "
                                 "e.g. poles = { r1 = -2.0 }")
            for name, value in poles.items():
                _check_file_poles(value, f"{where}: [design] poles.{name}")
        elif poles != "plant":
            _check_file_poles(poles, f"{where}: [design] poles")
    if "settle" in tbl:
        settle = file_number(tbl["settle"], f"{where}: [design] settle")
        if settle <= 0:
            raise ModelError(f"{where}: [design] settle = {tbl['settle']!r} must be > 0 seconds (the time within "
                             "which the default filters settle to 1 %)")
    if "faults" in tbl:
        f = tbl["faults"]
        if not isinstance(f, list) or not f or not all(isinstance(x, str) and x for x in f):
            raise ModelError(f"{where}: [design] faults = {f!r} must be a non-empty list of fault names, "
                             'e.g. ["f_h1", "f_q1"]')
    if "process_faults" in tbl:
        pf = tbl["process_faults"]
        if not isinstance(pf, dict) or not pf or not all(
                isinstance(v, list) and v and all(isinstance(e, (str, int, float)) and not isinstance(e, bool) for e in v)
                for v in pf.values()):
            raise ModelError(f"{where}: [design] process_faults must be a table name = [one entry per output], "
                             'e.g. leak = ["1/(Ar*s)", "0", "0"]')
    if "structure" in tbl:
        st = tbl["structure"]
        ok = st in ("strong", "weak") or (
            isinstance(st, list) and st and all(isinstance(r, list) for r in st) and (
                all(all(v in (0, 1) and not isinstance(v, bool) for v in r) and r for r in st)
                or all(all(isinstance(v, str) for v in r) for r in st)))
        if not ok:
            raise ModelError(f"{where}: [design] structure = {st!r} must be \"strong\", \"weak\", a 0/1 matrix "
                             "(residuals x faults) or a list of blind fault-name lists")
    return tbl


def _check_file_poles(poles: Any, where: str) -> None:
    """Filter poles of a model file: a negative number or a non-empty list of them."""
    items = poles if isinstance(poles, list) else [poles]
    if not items or not all(isinstance(p, (int, float)) and not isinstance(p, bool) and math.isfinite(p) for p in items):
        raise ModelError(f"{where} = {poles!r} must be \"plant\", a number, a non-empty list of finite numbers (real "
                         "poles, each < 0) or a table residual = poles")
    if any(p >= 0 for p in items):
        raise ModelError(f"{where} = {poles!r}: every pole must be negative (a stable filter)")


def _check_sample_time(tbl: Mapping[str, Any], table: str, where: str) -> None:
    """A table's ``Ts``: a sample time (:func:`~fdi_symbolic.numerics.check_sample_time`)."""
    if "Ts" in tbl:
        check_sample_time(file_number(tbl["Ts"], f"{where}: [{table}] Ts"), where=f"{where}: [{table}] Ts",
                          error=ModelError)


def _check_codegen_table(tbl: Any, where: str) -> Mapping[str, Any]:
    tbl = _check_table(tbl, "codegen", CODEGEN_KEYS, where)
    _check_sample_time(tbl, "codegen", where)
    if "method" in tbl and tbl["method"] not in ("tustin", "zoh"):
        raise ModelError(f"{where}: [codegen] method = {tbl['method']!r} must be \"tustin\" or \"zoh\"")
    if "runtime_parameters" in tbl and not isinstance(tbl["runtime_parameters"], bool):
        raise ModelError(f"{where}: [codegen] runtime_parameters = {tbl['runtime_parameters']!r} must be true or false")
    if "precision" in tbl and tbl["precision"] not in ("double", "single"):
        raise ModelError(f"{where}: [codegen] precision = {tbl['precision']!r} must be \"double\" or \"single\"")
    if tbl.get("precision") == "single" and tbl.get("runtime_parameters"):
        raise ModelError(f"{where}: [codegen] precision = \"single\" needs the parameters baked in "
                         "(runtime_parameters = false): computing the coefficients in float loses poles near z = 1")
    return tbl


def _check_runtime_table(tbl: Any, where: str) -> Mapping[str, Any]:
    tbl = _check_table(tbl, "runtime", RUNTIME_KEYS, where)
    _check_sample_time(tbl, "runtime", where)
    if "mask" in tbl:
        mask = file_number(tbl["mask"], f"{where}: [runtime] mask")
        if mask < 0:
            raise ModelError(f"{where}: [runtime] mask = {tbl['mask']!r} must be >= 0 seconds")
    if "operating_point" in tbl:
        op = tbl["operating_point"]
        if not isinstance(op, Mapping) or not op:
            raise ModelError(f"{where}: [runtime] operating_point must be a table signal = value, e.g. "
                             "operating_point = { u = 0.0043 }")
        for k, v in op.items():
            file_number(v, f"{where}: [runtime] operating_point.{k}")
    if "inputs" in tbl and tbl["inputs"] not in INPUT_SAMPLINGS:
        raise ModelError(f"{where}: [runtime] inputs = {tbl['inputs']!r} must be \"hold\" (a sampled controller holds "
                         "its inputs between samples) or \"tustin\" (the plant behaves as its Tustin discretization)")
    return tbl


def _signal_table(tbl: Any, where: str) -> tuple[dict[str, tuple[float, float]], dict[str, float], dict[str, float]]:
    """(ranges, noise sigmas, input-offset bounds) from the [signals] table."""
    if tbl is None:
        return {}, {}, {}
    if not isinstance(tbl, Mapping):
        raise ModelError(f"{where}: [signals] must be a table of signal tables, e.g. [signals.y1] min = -10, max = 10")
    out, noise, offsets = {}, {}, {}
    for name, spec in tbl.items():
        _check_table(spec, f"signals.{name}", SIGNAL_KEYS, where)
        for key, dest in (("noise", noise), ("offset", offsets)):
            if key in spec:
                v = file_number(spec[key], f"{where}: [signals.{name}] {key}")
                if v < 0:
                    raise ModelError(f"{where}: [signals.{name}] {key} = {v!r} must be >= 0")
                dest[name] = v
        lo = file_number(spec.get("min", -DEFAULT_SIGNAL_LIMIT), f"{where}: [signals.{name}] min")
        hi = file_number(spec.get("max", DEFAULT_SIGNAL_LIMIT), f"{where}: [signals.{name}] max")
        for k in ("unit", "description", "alias"):
            if k in spec and not isinstance(spec[k], str):
                raise ModelError(f"{where}: [signals.{name}] {k} = {spec[k]!r} must be a string")
        if "min" in spec or "max" in spec:
            out[name] = (lo, hi)
    return out, noise, offsets


def parameter_interval(name: str, value: float | None, spec: Mapping[str, Any], positive: bool,
                       where: str) -> tuple[float, float] | None:
    """The declared interval of a parameter: ``uncertainty = r`` (relative, value * (1 +- r)) or ``min``/``max``;
    None when *spec* declares neither.

    Parameters
    ----------
    name : str
        The parameter's name, for the messages.
    value : float or None
        Its nominal value (``None``: none given, an error where an interval is declared).
    spec : mapping
        The parameter's table (``uncertainty``, ``min``, ``max``).
    positive : bool
        Whether the parameter is declared positive (its interval must then stay above 0).
    where : str
        What the messages name (the file's path).

    Returns
    -------
    tuple of (float, float) or None
        ``(lo, hi)``, or None when no interval is declared.

    Examples
    --------
    >>> parameter_interval("K", 2.0, {"uncertainty": 0.1}, True, "m.toml")
    (1.8, 2.2)
    """
    has_rel, has_abs = "uncertainty" in spec, "min" in spec or "max" in spec
    if not (has_rel or has_abs):
        return None
    if value is None:
        raise ModelError(f"{where}: parameter {name!r} declares an uncertainty but no value")
    if has_rel and has_abs:
        raise ModelError(f"{where}: parameter {name!r}: give either uncertainty (relative) or min/max, not both")
    if has_rel:
        r = file_number(spec["uncertainty"], f"{where}: parameter {name!r} uncertainty")
        if not 0 <= r < 1:
            raise ModelError(f"{where}: parameter {name!r}: uncertainty = {r!r} must be a fraction in [0, 1) "
                             "(0.1 = +-10 %)")
        lo, hi = sorted((value * (1 - r), value * (1 + r)))
    else:
        if not ("min" in spec and "max" in spec):
            raise ModelError(f"{where}: parameter {name!r}: give both min and max")
        lo = file_number(spec["min"], f"{where}: parameter {name!r} min")
        hi = file_number(spec["max"], f"{where}: parameter {name!r} max")
        if not lo <= value <= hi:
            raise ModelError(f"{where}: parameter {name!r}: expected min <= value <= max, got {lo!r}, {value!r}, {hi!r}")
    if positive and not lo > 0:
        raise ModelError(f"{where}: parameter {name!r} is declared positive but its interval reaches {lo!r}")
    for v in (lo, hi):
        check_parameter_magnitude(name, v, f"{where}: uncertainty of ")
    return (lo, hi)


# ------------------------------------------------------------------------------------------------ the whole file
@dataclass(frozen=True)
class ModelFileContents:
    """A model file, checked: what :meth:`TransferMatrixModel.from_dict` builds the model from.

    Parameters
    ----------
    G, Gd : list of rows of str, or None
        The ``[transfer]`` matrices as written.
    laplace : str
        The name of the Laplace variable in the expressions (default ``"s"``).
    inputs, outputs, disturbances : list of str or None
        The signal names (``None``: not given; the model's defaults ``u``, ``y1`` ... apply).
    name, description : str
        The model's name (default ``"model"``) and description (default empty).
    parameters : list of str
        Every declared parameter name, in file order.
    positive : list of str
        The parameters declared positive.
    nominal : dict name -> float
        The parameters' nominal values (only those that give one).
    bounds : dict name -> (min, max)
        The declared parameter intervals.
    signal_ranges : dict signal -> (min, max)
        The declared signal ranges (only the signals that give ``min`` or ``max``).
    noise, input_offsets : dict signal -> float
        The sensor-noise standard deviations (``noise``) and input-offset bounds (``offset``), each >= 0.
    options : ModelOptions
        The option tables and the parameters' and signals' information.
    sensor_aliases : dict alias -> output
        Other names of outputs (``[signals.NAME] alias``) that faults on this plant may use.

    Examples
    --------
    >>> f = read_model_file("models/servo.toml")
    >>> f.G, f.parameters
    ([['K1/(T1*s + 1)'], ['K2/(T2*s + 1)']], ['K1', 'T1', 'K2', 'T2'])
    """

    G: Any
    Gd: Any
    laplace: str
    inputs: list[str] | None
    outputs: list[str] | None
    disturbances: list[str] | None
    name: str
    description: str
    parameters: list[str]
    positive: list[str]
    nominal: dict[str, float]
    bounds: dict[str, tuple[float, float]]
    signal_ranges: dict[str, tuple[float, float]]
    noise: dict[str, float]
    input_offsets: dict[str, float]
    options: ModelOptions
    sensor_aliases: dict[str, str] = field(default_factory=dict)


def bundled_models() -> list[str]:
    """The names of the model files shipped with the package (``fdi_symbolic/models/*.toml``).

    Examples
    --------
    >>> "servo" in bundled_models()
    True
    """
    folder = importlib.resources.files("fdi_symbolic").joinpath("models")
    return sorted(p.name[: -len(".toml")] for p in folder.iterdir() if p.name.endswith(".toml"))


def bundled_model(name: str) -> Path:
    """The path of the model file *name* shipped with the package (the servo's models the demo and the paper's
    experiments read, and the worked examples), wherever the package is installed.

    Parameters
    ----------
    name : str
        The model's file name without ``.toml`` (one of :func:`bundled_models`).

    Returns
    -------
    pathlib.Path
        The installed file.

    Examples
    --------
    >>> bundled_model("servo").name
    'servo.toml'
    """
    names = bundled_models()
    if not isinstance(name, str) or name not in names:
        raise ModelError(f"no bundled model {name!r}; the package ships {names}")
    path = importlib.resources.files("fdi_symbolic").joinpath("models", f"{name}.toml")
    if not isinstance(path, Path):               # a zipped install: the files are not on the file system
        raise ModelError(f"the bundled model {name!r} is not a file on disk ({path}); install the package "
                             "unzipped (pip installs wheels unzipped)")
    return path


def read_model_file(path: str | Path) -> ModelFileContents:
    """Read and check a TOML model file (see ``models/servo.toml`` and the model-file guide, docs/guide/modelfiles.md).

    Parameters
    ----------
    path : str or Path
        The model file.

    Returns
    -------
    ModelFileContents

    Raises
    ------
    ModelError
        An unreadable, oversized or invalid TOML file, or any key or value the schema refuses.

    Examples
    --------
    >>> read_model_file("models/servo.toml").options.runtime.mask
    3.0
    """
    text = read_text(path, "model file", MAX_MODEL_FILE_BYTES, ModelError)
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ModelError(f"model file {str(path)!r} is not valid TOML: {exc}") from None
    return read_model_data(data, where=str(path))


def read_model_data(data: Mapping[str, Any], where: str = "model") -> ModelFileContents:
    """Check the parsed contents of a model file (a TOML document as a mapping).

    Parameters
    ----------
    data : mapping
        The top-level table of the file.
    where : str
        What the messages name (the file's path).

    Returns
    -------
    ModelFileContents

    Raises
    ------
    ModelError
        Unknown keys, missing ``[transfer] G``, or a value of the wrong type or out of range, named.

    Examples
    --------
    >>> read_model_data({"transfer": {"G": [["K/(s + 1)"]]}, "parameters": {"K": 2}}).nominal
    {'K': 2.0}
    """
    if not isinstance(data, Mapping):
        raise ModelError(f"{where}: expected a table of keys")
    _check_top_level(data, where)
    params_tbl = data.get("parameters", {})
    positive, nominal, bounds = _parameters(params_tbl, where)
    options = ModelOptions.from_tables(data, where)
    signals, noise, offsets = _signal_table(data.get("signals"), where)
    named = [(spec["alias"], n) for n, spec in (data.get("signals") or {}).items()
             if isinstance(spec, Mapping) and "alias" in spec]
    twice = sorted({a for a, _ in named if [b for b, _ in named].count(a) > 1})
    if twice:
        raise ModelError(f"{where}: [signals] alias {twice[0]!r} names two signals: one alias names one output")
    transfer = data["transfer"]
    return ModelFileContents(
        G=transfer["G"], Gd=transfer.get("Gd"), laplace=data.get("laplace", "s"), inputs=data.get("inputs"),
        outputs=data.get("outputs"), disturbances=data.get("disturbances"), name=data.get("name", "model"),
        description=data.get("description", ""), parameters=list(params_tbl), positive=positive, nominal=nominal,
        bounds=bounds, signal_ranges=signals, noise=noise, input_offsets=offsets, options=options,
        sensor_aliases=dict(named))


def _check_top_level(data: Mapping[str, Any], where: str) -> None:
    """The top-level keys, ``[transfer]``, the strings and the signal-name lists."""
    unknown = set(data) - FILE_KEYS
    if unknown:
        raise ModelError(f"{where}: unknown keys {sorted(unknown)}; allowed: {sorted(FILE_KEYS)}")
    transfer = data.get("transfer")
    if not isinstance(transfer, Mapping) or "G" not in transfer:
        raise ModelError(f"{where}: missing [transfer] table with the matrix G")
    bad = set(transfer) - {"G", "Gd"}
    if bad:
        raise ModelError(f"{where}: unknown keys {sorted(bad)} in [transfer]; allowed: ['G', 'Gd']")
    if not isinstance(data.get("parameters", {}), Mapping):
        raise ModelError(f"{where}: [parameters] must be a table")
    for key in ("name", "description", "laplace"):
        if key in data and not isinstance(data[key], str):
            raise ModelError(f"{where}: {key} = {data[key]!r} must be a string")
    if data.get("laplace") == "z":
        raise ModelError(f"{where}: laplace = \"z\": discrete-time models are not read from model files (the design "
                         "and realization are continuous-time); give the continuous-time model, or in Python "
                         "TransferMatrixModel.from_control(sys_z, discrete=\"tustin\") for its exact Tustin "
                         "equivalent")
    for key in ("inputs", "outputs", "disturbances"):
        v = data.get(key)
        if v is not None and not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            raise ModelError(f"{where}: {key} = {v!r} must be a list of names, e.g. {key} = [\"a\", \"b\"]")


def _parameters(params_tbl: Mapping[str, Any], where: str) -> tuple[list[str], dict[str, float], dict[str, tuple]]:
    """(positive names, nominal values, declared intervals) of the ``[parameters]`` table."""
    positive, nominal, bounds = [], {}, {}
    for pname, spec in params_tbl.items():
        if isinstance(spec, Mapping):
            bad = set(spec) - PARAM_KEYS
            if bad:
                raise ModelError(f"{where}: parameter {pname!r} has unknown keys {sorted(bad)}; "
                                 f"allowed: {sorted(PARAM_KEYS)}")
            pos = spec.get("positive", False)
            if not isinstance(pos, bool):
                raise ModelError(f"{where}: parameter {pname!r}: positive = {pos!r} must be true or false")
            if pos:
                positive.append(pname)
            if "value" in spec:
                nominal[pname] = file_number(spec["value"], f"{where}: parameter {pname!r} value")
                if pos and not nominal[pname] > 0:
                    raise ModelError(f"{where}: parameter {pname!r} is declared positive but its value is "
                                     f"{spec['value']!r}")
            for k in ("unit", "description", "source"):
                if k in spec and not isinstance(spec[k], str):
                    raise ModelError(f"{where}: parameter {pname!r}: {k} = {spec[k]!r} must be a string")
            b = parameter_interval(pname, nominal.get(pname), spec, pos, where)
            if b is not None:
                bounds[pname] = b
        elif isinstance(spec, (int, float)) and not isinstance(spec, bool):
            nominal[pname] = file_number(spec, f"{where}: parameter {pname!r}")
        else:
            raise ModelError(f"{where}: parameter {pname!r} must be a number or a table with 'value', got {spec!r}")
    return positive, nominal, bounds
