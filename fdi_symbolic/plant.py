"""A linear simulator for any model: the plant of a model file as an engineer's own test rig.

:func:`simulate_model` realizes ``[G, Gd, g_process]`` at the parameter values exactly (minimal realization over the
rationals, :mod:`fdi_symbolic.realize`), discretizes it exactly for inputs held between samples (zero-order hold,
the matrix exponential), and runs it on given inputs, disturbances and the faults of :mod:`fdi_symbolic.injection`:
sensor faults corrupt the readings, actuator faults the applied inputs (the record keeps the commanded ones, which
is what a monitor sees), process faults enter through their own columns.  Sensor noise is white and Gaussian, per
output.  The result is a :class:`~fdi_symbolic.records.Record` labelled with the faults active at each sample.

Signals are physical at the edges and deviations inside: the inputs given and the outputs recorded are the absolute
values the actuators take and the sensors read; the model's operating point (``[runtime] operating_point``: the
inputs and outputs the linear model is taken about) is subtracted from the inputs before the plant and added to its
outputs, as :class:`~fdi_symbolic.monitor.ResidualMonitor` subtracts it again, so that a record from
:func:`simulate_model` looks like one from the plant.  A model without an operating point is taken about zero
(absolute and deviation signals are the same).  Faults act on the physical signals: an actuator gain scales the
absolute input (a pump at 70 % delivers 70 % of its absolute flow), a sensor gain the absolute reading, a stuck
sensor holds its absolute reading, a dropout reads 0.

The plant starts at rest at the operating point (``x = 0``) unless ``start="steady"``, which starts it at the
steady state of the first input sample (stable plants).

Examples
--------
>>> import numpy as np
>>> from fdi_symbolic import TransferMatrixModel
>>> from fdi_symbolic.injection import SensorOffset
>>> m = TransferMatrixModel.from_strings([["2/(s + 1)"], ["1/(s + 2)"]])
>>> rec = simulate_model(m, np.ones((2000, 1)), Ts=0.01, faults=[SensorOffset("y1", 0.5, 10.0)], noise=0)
>>> round(float(rec.y[-1, 0]), 3), rec.fault_labels[-1], rec.fault_onset     # 2 at steady state, + 0.5
(2.5, 'f_y1', 10.0)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import scipy.linalg
import sympy as sp
from sympy import QQ

from .errors import FDIError, SimulationError
from .faults import make_faults
from .injection import (
    GENERIC_FAULTS,
    ActuatorGain,
    ActuatorOffset,
    ParameterChange,
    ProcessFault,
    SensorDrift,
    SensorDropout,
    SensorGain,
    SensorOffset,
    SensorStuck,
    resolve_sensor,
)
from .model import TransferMatrixModel
from .numerics import check_sample_time
from .realize import _to_float, continuous_realization, minimal_realization
from .records import Record, fill_labels

__all__ = ["simulate_model", "discrete_plant"]


def _values(model: TransferMatrixModel, params: Mapping[str, float] | None) -> dict[str, float]:
    try:
        values, missing = model.parameter_values(params or None)
    except FDIError as exc:
        raise SimulationError(str(exc)) from None
    if missing:
        raise SimulationError(f"parameters {missing} have no value: give them (params=, or value = in the model file)")
    return values


def discrete_plant(model: TransferMatrixModel, Ts: float, params: Mapping[str, float] | None = None,
                   columns: Sequence[Sequence[Any]] = ()) -> tuple[np.ndarray, ...]:
    """``(A, B, C, D)``: the zero-order-hold discretization at *Ts* of a minimal realization of ``[G, Gd, columns]``
    at the parameter values (nominal, updated by *params*); its inputs are ``u``, then ``d``, then one per column.

    Parameters
    ----------
    model : TransferMatrixModel
        The model (``G`` from the inputs, ``Gd`` from the disturbances).
    Ts : float
        Sample time, in seconds.
    params : mapping, optional
        Parameter values updating the nominal ones.
    columns : sequence of columns
        Extra input columns (one transfer-function entry per output each: process faults), default none.

    Returns
    -------
    tuple of ndarray
        ``(A, B, C, D)`` of the discrete state-space plant.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> A, B, C, D = discrete_plant(TransferMatrixModel.from_strings([["1/(s + 1)"]]), Ts=0.1)
    >>> round(float(A[0, 0]), 6)                       # exp(-0.1)
    0.904837
    """
    if not isinstance(model, TransferMatrixModel):
        raise SimulationError(f"model must be a TransferMatrixModel, got {type(model).__name__}")
    exact = _exact_plant(model, _values(model, params), columns)
    if exact is None:
        return np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((model.ny, 0)), np.zeros((model.ny, 0))
    return _zoh(exact, float(Ts))


def _zoh(exact: Any, Ts: float) -> tuple[np.ndarray, ...]:
    """The zero-order-hold discretization of an exact realization (its states kept)."""
    from scipy.signal import cont2discrete

    Ac, Bc, Cc, Dc = (_to_float(X) for X in exact)
    if Ac.size == 0:
        return np.zeros((0, 0)), np.zeros((0, Bc.shape[1])), np.zeros((Cc.shape[0], 0)), Dc
    Ad, Bd, Cd, Dd, _ = cont2discrete((Ac, Bc, Cc, Dc), Ts, method="zoh")
    return np.asarray(Ad), np.asarray(Bd), np.asarray(Cd), np.asarray(Dd)


def _exact_plant(model: TransferMatrixModel, values: Mapping[str, float], columns: Sequence[Sequence[Any]]) -> Any:
    """The exact minimal realization over QQ of ``[G, Gd, columns]`` at *values* (DomainMatrices ``A, B, C, D``), or
    None for a plant without inputs."""
    sub = {model.parameter(k): sp.Rational(repr(float(v))) for k, v in values.items()}
    M = sp.Matrix.hstack(*(m for m in (model.G, model.Gd) if m.cols), *(sp.Matrix(list(c)) for c in columns)) \
        if (model.nu or model.nd or columns) else sp.zeros(model.ny, 0)
    if M.cols == 0:
        return None
    rows = _monic_rows(M, sub, model.s, QQ, f"at {values}")
    return minimal_realization(*continuous_realization(rows))


def _observability_rows(A: Any, C: Any) -> list[tuple[int, int]]:
    """Luenberger's selection: ``(k, i)`` of the rows ``C_i A^k`` that form a basis of the observable space, taken
    in the order of ``k`` (every output's reading, then every first derivative, ...), each row kept when it is
    independent of those before it (exact rank over QQ)."""
    n, ny = A.shape[0], C.shape[0]
    chosen: list[tuple[int, int]] = []
    basis = None
    power = C
    for k in range(n):
        for i in range(ny):
            row = power[i:i + 1, :]
            trial = row if basis is None else basis.vstack(row)
            if trial.rank() > (0 if basis is None else basis.shape[0]):
                basis = trial
                chosen.append((k, i))
        if basis is not None and basis.shape[0] == n:
            break
        power = power * A
    return chosen


def _carry_map(before: Any, after: Any) -> np.ndarray:
    """The matrix taking the state of the realization *before* a parameter change to that of the realization *after*
    it, so that the outputs and their derivatives that determine the state after (:func:`_observability_rows` of
    *after*: ``C_i A^k x``, the part the state gives) are continuous through the change.  Exact over QQ."""
    A1, _, C1, _ = before
    A2, _, C2, _ = after
    n1, n2 = A1.shape[0], A2.shape[0]
    if n2 == 0:
        return np.zeros((0, n1))
    chosen = _observability_rows(A2, C2)
    if len(chosen) < n2:       # a minimal realization is observable: every state is read through some output
        raise SimulationError("the plant after a parameter change is not observable from its outputs")
    top = max(k for k, _ in chosen)

    def rows(A: Any, C: Any) -> Any:
        powers, P = [], C
        for _ in range(top + 1):
            powers.append(P)
            P = P * A
        out = powers[chosen[0][0]][chosen[0][1]:chosen[0][1] + 1, :]
        for k, i in chosen[1:]:
            out = out.vstack(powers[k][i:i + 1, :])
        return out

    O2 = rows(A2, C2)
    if n1 == 0:
        return np.zeros((n2, 0))
    return _to_float(O2.inv() * rows(A1, C1))


def _monic_rows(M: sp.Matrix, sub: Mapping, s: sp.Symbol, domain: Any, where: str) -> list:
    """The entries of *M* at the values *sub* as (numerator, denominator) polynomials in *s* over *domain* with a
    monic denominator (what :func:`~fdi_symbolic.realize.continuous_realization` takes); an undefined or improper
    entry is refused, naming it and *where*."""
    rows = []
    for i in range(M.rows):
        row = []
        for j in range(M.cols):
            num, den = sp.fraction(sp.cancel(sp.sympify(M[i, j]).subs(sub)))
            pn, pd = sp.Poly(num, s, domain=domain), sp.Poly(den, s, domain=domain)
            if pd.is_zero or pn.degree() > pd.degree():
                raise SimulationError(f"entry [{i},{j}] of the plant is undefined or improper {where}")
            lc = pd.LC()
            row.append((pn.quo_ground(lc), pd.quo_ground(lc)))
        rows.append(row)
    return rows


def _varying(params: Any) -> tuple[dict, dict]:
    """Split *params* into constant values and parameters that vary per sample (arrays, callables of t)."""
    if params is None:
        return {}, {}
    if not isinstance(params, Mapping):
        raise SimulationError(f"params must be a mapping name -> value (a number, an array of one value per sample "
                              f"or a callable of t), got {type(params).__name__}")
    const, vary = {}, {}
    for k, v in params.items():
        if callable(v) or (not isinstance(v, (str, bytes)) and np.ndim(v) > 0):
            vary[k] = v
        else:
            const[k] = v
    return const, vary


class _LPVPlant:
    """The plant with some parameters left symbolic: its column-wise controllable realization over QQ(those
    parameters) (the same state coordinates at every value), evaluated in numpy and discretized exactly (zero-order
    hold, the matrix exponential) once per distinct value."""

    def __init__(self, model: TransferMatrixModel, values: Mapping[str, float], names: list[str],
                 columns: Sequence[Sequence[Any]]) -> None:
        syms = [model.parameter(n) for n in names]
        sub = {model.parameter(k): sp.Rational(repr(float(v))) for k, v in values.items() if k not in names}
        M = sp.Matrix.hstack(*(m for m in (model.G, model.Gd) if m.cols), *(sp.Matrix(list(c)) for c in columns))
        K = QQ.frac_field(*syms)
        rows = _monic_rows(M, sub, model.s, K, f"for varying {names}")
        mats = continuous_realization(rows, K)
        sym = [sp.Matrix(X.shape[0], X.shape[1], [K.to_sympy(v) for r in X.to_list() for v in r]) for X in mats]
        self.shape = [X.shape for X in sym]
        self.names = names
        self._fn = sp.lambdify(syms, sym, modules="numpy")
        self._cache: dict[tuple, tuple] = {}

    def at(self, p: tuple, Ts: float) -> tuple[np.ndarray, ...]:
        out = self._cache.get(p)
        if out is None:
            with np.errstate(all="ignore"):
                Ac, Bc, Cc, Dc = (np.asarray(X, dtype=float).reshape(sh) for X, sh in zip(self._fn(*p), self.shape))
            if not all(np.all(np.isfinite(X)) for X in (Ac, Bc, Cc, Dc)):
                raise SimulationError(f"the plant is undefined at {dict(zip(self.names, p))}")
            n, m = Bc.shape
            E = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((m, n + m))]]) * Ts)
            out = (E[:n, :n], E[:n, n:], Cc, Dc)
            if len(self._cache) > 65536:
                self._cache.clear()
            self._cache[p] = out
        return out


def _simulate_lpv(model: TransferMatrixModel, const: Mapping[str, float], vary: Mapping[str, Any],
                  columns: Sequence[Sequence[Any]], W: np.ndarray, t: np.ndarray, Ts: float,
                  start: str) -> tuple[np.ndarray, np.ndarray]:
    from .realize import parameter_trace

    values = _values(model, const)
    try:
        names = [model.parameter(k).name for k in vary]
    except FDIError as exc:
        raise SimulationError(str(exc)) from None
    positive = {p.name for p in model.parameters if p.is_positive}
    P = parameter_trace(names, vary, values, t - t[0], positive, SimulationError)
    plant = _LPVPlant(model, values, names, columns)
    N = W.shape[0]
    Y = np.empty((N, model.ny))
    Ad, Bd, Cc, Dc = plant.at(tuple(P[0]), Ts)
    x = np.zeros(Ad.shape[0])
    if start == "steady" and x.size:
        try:
            x = np.linalg.solve(np.eye(x.size) - Ad, Bd @ W[0])
        except np.linalg.LinAlgError:
            raise SimulationError("start='steady' needs a plant without integrators (I - A is singular)") from None
    last = None
    for k in range(N):
        key = tuple(P[k])
        if key != last:
            Ad, Bd, Cc, Dc = plant.at(key, Ts)
            last = key
        Y[k] = Cc @ x + Dc @ W[k]
        x = Ad @ x + Bd @ W[k]
    return Y, P


def _segments(model: TransferMatrixModel, const: Mapping[str, float], changes: Sequence[ParameterChange],
              columns: Sequence[Sequence[Any]], t: np.ndarray, Ts: float) -> list[tuple]:
    """The plant between parameter changes: ``(first sample, A, B, C, D, T)`` per segment, ``T`` the map of the
    state from the segment before (:func:`_carry_map`; None for the first).  The changes at one sample are one
    switch; a change from ``t0`` acts from the first sample at or after it."""
    base = dict(const)
    exact = _exact_plant(model, _values(model, base), columns) if changes else None
    if exact is None:           # no change, or a plant without inputs (no state)
        return [(0, *discrete_plant(model, Ts, const or None, columns), None)]
    out = [(0, *_zoh(exact, Ts), None)]
    starts = sorted({int(np.argmax(t >= f.t0)) for f in changes if t[-1] >= f.t0})
    for k0 in starts:
        base.update({f.parameter: f.value for f in changes if t[-1] >= f.t0 and int(np.argmax(t >= f.t0)) == k0})
        new = _exact_plant(model, _values(model, base), columns)
        T = _carry_map(exact, new)
        if k0 == 0:             # a change from the first sample: the plant from the start
            out = []
            T = None
        out.append((k0, *_zoh(new, Ts), T))
        exact = new
    return out


def _array(x: Any, n: int | None, cols: int, what: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise SimulationError(f"{what} must be an array of numbers") from None
    if a.ndim == 1 and cols == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] != cols or (n is not None and a.shape[0] != n):
        want = f"({'N' if n is None else n}, {cols})"
        raise SimulationError(f"{what} must be an {want} array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise SimulationError(f"{what} must be finite (NaN or inf in the inputs of a simulation)")
    return a


def _sigmas(model: TransferMatrixModel, noise: Any) -> np.ndarray:
    if noise is None:
        return np.array([model.noise.get(y, 0.0) for y in model.outputs])
    if isinstance(noise, Mapping):
        unknown = [k for k in noise if k not in model.outputs]
        if unknown:
            raise SimulationError(f"noise names unknown outputs {unknown}; the outputs are {list(model.outputs)}")
        sig = np.array([noise.get(y, 0.0) for y in model.outputs], dtype=float)
    else:
        try:
            sig = np.broadcast_to(np.asarray(noise, dtype=float), (model.ny,)).copy()
        except (TypeError, ValueError):
            raise SimulationError(f"noise must be None, a number, {model.ny} numbers or a mapping output -> sigma, "
                                  f"got {noise!r}") from None
    if not np.all(np.isfinite(sig)) or np.any(sig < 0):
        raise SimulationError(f"noise standard deviations must be finite and >= 0, got {sig.tolist()}")
    return sig


def _check_change(model: TransferMatrixModel, f: ParameterChange) -> None:
    """Refuse a parameter change of a parameter the model does not have, or to a value it cannot take."""
    names = [p.name for p in model.parameters]
    if f.parameter not in names:
        raise SimulationError(f"ParameterChange of {f.parameter!r}: not a parameter of model {model.name!r} "
                              f"(its parameters: {sorted(names)})")
    if f.value <= 0 and any(p.name == f.parameter and p.is_positive for p in model.parameters):
        raise SimulationError(f"ParameterChange of {f.parameter!r} to {f.value!r}: the parameter is declared "
                              "positive (a value > 0 expected)")
    try:
        model.validate_params({f.parameter: f.value})
    except FDIError as exc:
        raise SimulationError(f"ParameterChange of {f.parameter!r}: {exc}") from None


def _check_faults(model: TransferMatrixModel, faults: Sequence[Any]) -> list[Any]:
    if isinstance(faults, (str, bytes)) or not isinstance(faults, Sequence):
        raise SimulationError(f"faults must be a list of fault objects, got {faults!r}")
    seen, resolved = set(), []
    for f in faults:
        if not isinstance(f, GENERIC_FAULTS):
            raise SimulationError(f"unknown fault {f!r}; expected one of {[c.__name__ for c in GENERIC_FAULTS]}")
        f = resolve_sensor(f, model.outputs, model.sensor_aliases, f"model {model.name!r}")   # the plant's aliases
        resolved.append(f)
        if isinstance(f, (ActuatorGain, ActuatorOffset)) and f.input not in model.inputs:
            raise SimulationError(f"{type(f).__name__} on {f.input!r}: not an input of model {model.name!r} "
                                  f"(inputs {list(model.inputs)})")
        if isinstance(f, ParameterChange):
            _check_change(model, f)
        if isinstance(f, ProcessFault) and len(f.column) != model.ny:
            raise SimulationError(f"ProcessFault {f.name!r}: column has {len(f.column)} entries, the model "
                                  f"{model.ny} outputs")
        slot = (type(f).__name__, getattr(f, "output", None) or getattr(f, "input", None) or getattr(f, "name", None)
                or getattr(f, "parameter", None))
        if slot in seen:
            raise SimulationError(f"two {slot[0]} faults on {slot[1]!r} in one run: combine them into one")
        seen.add(slot)
    return resolved


def simulate_model(model: TransferMatrixModel, u: Any, Ts: float | None = None, faults: Sequence[Any] = (),
                   noise: Any = None, disturbances: Any = None, seed: int = 0,
                   params: Mapping[str, float] | None = None, start: str = "rest") -> Record:
    """Simulate the model's plant on inputs *u* (``N x nu``) sampled every *Ts* seconds; see the module.

    Parameters
    ----------
    model : TransferMatrixModel
        The model whose plant is simulated (``G``, ``Gd`` and its declared signals).
    u : array (N, nu)
        Commanded inputs in absolute units (the model's operating point is subtracted inside), held between samples
        (for ``nu = 0``: an ``(N, 0)`` array).
    Ts : float, optional
        Sample time in seconds (default: the model's ``[runtime] Ts``).
    faults : sequence of :mod:`fdi_symbolic.injection` faults
        The faults injected (default none).  A :class:`~fdi_symbolic.injection.ParameterChange` switches the plant
        at the first sample at or after its ``t0`` (changes at one sample are one switch) with its state carried
        through: the outputs and the derivatives that determine the state after the change (Luenberger's
        selection: every output's reading, then every first derivative, ... while independent; the part the state
        gives, ``C_i A^k x``) are continuous.  That is the physical state where the parameter acts on the highest
        of those derivatives only: a natural frequency or damping of a second-order loop whose position is read, a
        stiffness seen through a position, an efficiency or a bandwidth on the side of the reading; on the wind
        turbine the pitch hydraulics, ``eta_dt`` and ``alpha_gc`` follow its physical equations to 1e-13, while a
        change of ``Kdt`` (which acts on the rotor acceleration, a derivative held continuous) is off by 0.5 % of
        the generator speed.  A transfer matrix alone does not say more.
    noise : None, number, sequence or mapping output -> sigma
        Sensor noise standard deviations (default: the model's declared ``[signals] noise``; 0 for none).
    disturbances : array (N, nd), optional
        The model's disturbance inputs (default 0).
    seed : int
        Seed of the noise generator (an integer >= 0, default 0).
    params : mapping, optional
        The plant's parameter values (default: nominal): a plant that differs from the design model.  A value may
        also vary while running: an array of one value per sample, or a callable of ``t`` (seconds from the first
        sample; given the array of times, or one time).  The plant is then linear parameter-varying: the states of
        its column-wise controllable realization over the varying parameters carry over, and each sample is the
        exact zero-order-hold step of the plant at that sample's values (computed once per distinct value).  A
        transfer matrix does not fix how a varying parameter acts between its state coordinates, so only slow
        variation is independent of that choice.  A constant array gives the constant-parameter run.
    start : "rest" or "steady"
        ``"rest"`` (default): ``x = 0``; ``"steady"``: the steady state of the first input sample (stable plants).

    Returns
    -------
    Record
        The simulated record (absolute outputs, commanded absolute inputs, fault labels and onset).

    Examples
    --------
    >>> import numpy as np
    >>> from fdi_symbolic import TransferMatrixModel
    >>> from fdi_symbolic.injection import ActuatorGain
    >>> m = TransferMatrixModel.from_strings([["1/(s + 1)"]])
    >>> rec = simulate_model(m, np.ones((1000, 1)), Ts=0.01, faults=[ActuatorGain(0.5, 5.0)], noise=0)
    >>> round(float(rec.y[-1, 0]), 2), float(rec.u[-1, 0])   # half the gain; the record keeps the command
    (0.5, 1.0)
    """
    if not isinstance(model, TransferMatrixModel):
        raise SimulationError(f"model must be a TransferMatrixModel, got {type(model).__name__}")
    if Ts is None:
        Ts = model.sample_time
        if Ts is None:
            raise SimulationError(f"model {model.name!r} has no sample time: give Ts= or [runtime] Ts in the model file")
    check_sample_time(Ts)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SimulationError(f"seed must be an integer >= 0, got {seed!r}")
    if start not in ("rest", "steady"):
        raise SimulationError(f"start must be 'rest' or 'steady', got {start!r}")
    U = _array(u, None, model.nu, "u")
    N = U.shape[0]
    if N < 2:
        raise SimulationError(f"u has {N} samples: a simulation needs at least 2")
    Dist = np.zeros((N, model.nd)) if disturbances is None else _array(disturbances, N, model.nd, "disturbances")
    faults = _check_faults(model, faults)
    sig = _sigmas(model, noise)
    process = [f for f in faults if isinstance(f, ProcessFault)]
    try:
        columns = [list(make_faults(model, {f.name: list(f.column)})[0].column) for f in process]
    except FDIError as exc:
        raise SimulationError(f"process fault column: {exc}") from None
    const, vary = _varying(params)
    t = np.arange(N) * float(Ts)
    if vary:
        from .realize import parameter_trace

        try:
            trace = parameter_trace(list(vary), vary, {}, t, (), SimulationError)
        except SimulationError:
            trace = None        # the LPV path says what is wrong, naming the parameter
        if trace is not None and np.all(trace == trace[:1]):        # constant: the constant-parameter run
            const.update({k: float(trace[0, j]) for j, k in enumerate(vary)})
            vary = {}
    changes = sorted((f for f in faults if isinstance(f, ParameterChange)), key=lambda f: f.t0)
    if changes and vary:
        raise SimulationError(f"ParameterChange of {changes[0].parameter!r} in a run whose params= vary while "
                              "running: give the change in the schedule, or constant params=")
    if not vary:
        segments = _segments(model, const, changes, columns, t, float(Ts))
    # physical signals at the edges, deviations inside: the plant is linear about the operating point
    op = model.operating_point
    u0 = np.array([op.get(name, 0.0) for name in model.inputs], dtype=float)
    y0 = np.array([op.get(name, 0.0) for name in model.outputs], dtype=float)
    applied = U.copy()                  # the absolute inputs the actuators deliver
    for f in faults:
        if isinstance(f, ActuatorGain):
            j = model.inputs.index(f.input)
            applied[t >= f.t0, j] *= f.factor
        elif isinstance(f, ActuatorOffset):
            j = model.inputs.index(f.input)
            applied[t >= f.t0, j] += f.size
    P = np.column_stack([np.where(t >= f.t0, f.size, 0.0) for f in process]) if process else np.zeros((N, 0))
    W = np.column_stack([applied - u0, Dist, P])
    if vary:
        Y, trace = _simulate_lpv(model, const, vary, columns, W, t, float(Ts), start)
    else:
        A, B = segments[0][1], segments[0][2]
        n = A.shape[0]
        x = np.zeros(n)
        if start == "steady" and n:
            try:
                x = np.linalg.solve(np.eye(n) - A, B @ W[0])
            except np.linalg.LinAlgError:
                raise SimulationError("start='steady' needs a plant without integrators (I - A is singular)") from None
        Y = np.empty((N, model.ny))
        for j, (k0, A, B, C, D, T) in enumerate(segments):
            k1 = segments[j + 1][0] if j + 1 < len(segments) else N
            if T is not None:
                x = T @ x               # the state carried through the parameter change
            BW = W[k0:k1] @ B.T if A.shape[0] else np.zeros((k1 - k0, 0))
            for k in range(k0, k1):
                Y[k] = C @ x
                x = A @ x + BW[k - k0]
            Y[k0:k1] += W[k0:k1] @ D.T
    Y += y0                             # the absolute levels the sensors read
    rng = np.random.default_rng(seed)
    Y += rng.standard_normal(Y.shape) * sig
    for f in faults:
        if not hasattr(f, "sensor"):
            continue
        i = model.outputs.index(f.output)
        on = t >= f.t0
        if isinstance(f, SensorOffset):
            Y[on, i] += f.size
        elif isinstance(f, SensorDrift):
            Y[on, i] += f.rate * (t[on] - f.t0)
        elif isinstance(f, SensorGain):
            Y[on, i] *= f.factor
        elif isinstance(f, SensorStuck):
            k0 = int(np.argmax(on)) if on.any() else None
            if k0 is not None:
                Y[on, i] = Y[k0, i] if f.value is None else f.value
        elif isinstance(f, SensorDropout):
            Y[on, i] = 0.0
    labels = fill_labels(N)
    for t0 in sorted({f.t0 for f in faults}):         # the label changes only at the onsets
        labels[t >= t0] = "+".join(sorted({f.fault for f in faults if f.t0 <= t0}))
    return Record(t, Y, U, model.outputs, model.inputs, labels,
                  meta={"model": model.name, "Ts": float(Ts), "seed": seed, "faults": [repr(f) for f in faults],
                        "params": dict(const),
                        **({"scheduled": {k: trace[:, j].copy() for j, k in enumerate(vary)}} if vary else {})})
