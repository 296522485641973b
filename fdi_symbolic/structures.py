"""Achievable fault-signature rows and the choice of a structure (what FDITools' fdigenspec / fdisspec do, exactly).

A residual blind to a fault set ``B`` (and to the disturbances) exists when ``rank [Gd, G_B] < ny``; it then sees
exactly the faults ``f`` with ``rank [Gd, G_B, g_f] > rank [Gd, G_B]`` (a generic combination of the null-space
rows sees every fault some row sees).  So every achievable 0/1 row is the pattern of "seeable" faults of some blind
set, and enumerating the blind sets by their ranks, without designing anything, gives all of them.  For each row
the number of independent residuals is ``ny - rank [Gd, G_B]`` and the least order comes from the minimal basis of
the residual-generator space ``[[G, Gd, G_B], [I, 0, 0]]`` (as :func:`~fdi_symbolic.design.design_structured_residuals` does).

Ranks are exact ranks over ``QQ(s, parameters)``.  To be fast they are first taken at two random rational points, modulo a prime
(evaluation and the prime can only lower a rank): a full rank found there is the exact rank; a lower one is confirmed by the exact
symbolic rank.  The least orders are computed symbolically.

Examples
--------
>>> from fdi_symbolic import TransferMatrixModel
>>> t = achievable_structures(TransferMatrixModel.from_file("models/servo.toml"))
>>> [r.pattern for r in t.rows]                 # f_y1 f_y2 f_u: the paper's three rows and the full one
[(0, 1, 1), (1, 0, 1), (1, 1, 0), (1, 1, 1)]
"""

from __future__ import annotations

import itertools
import math
import os
import random
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sp
from sympy import QQ

from .errors import DesignError, InternalError
from .faults import Fault, make_faults
from .model import TransferMatrixModel
from .polyalg import _P, RationalAlgebra, _rank_mod_p
from .progress import progress as _progress

__all__ = ["achievable_structures", "choose_structure", "AchievableRow", "StructureTable", "MAX_STRUCTURE_FAULTS"]

#: faults up to which all 2^nf blind sets are enumerated
MAX_STRUCTURE_FAULTS = 16


@dataclass(frozen=True)
class AchievableRow:
    """One achievable signature row: ``pattern`` over the faults (1 = sees), the blind set, the number of
    independent residuals with this row, and the least McMillan order of one of them.

    Parameters
    ----------
    pattern : tuple of int
        The 0/1 row over the table's faults (1: the residual sees the fault).
    blind : frozenset of str
        The faults the residual is blind to (those with a 0 in *pattern*).
    count : int
        The number of independent residuals with this row, ``ny - rank [Gd, G_B]``.
    least_order : int
        The least McMillan order of one residual with this row.

    Examples
    --------
    >>> AchievableRow((0, 1), frozenset({"f_a"}), 1, 0).pattern
    (0, 1)
    """

    pattern: tuple[int, ...]
    blind: frozenset[str]
    count: int
    least_order: int


@dataclass(frozen=True)
class StructureTable:
    """All achievable rows of a model, as a table.

    Parameters
    ----------
    faults : tuple of str
        The fault names, in the order of the patterns' columns.
    rows : tuple of AchievableRow
        The achievable rows, fewest seen faults first.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> print(achievable_structures(TransferMatrixModel.from_file("models/servo.toml")).table())
    f_y1 f_y2 f_u   residuals  least order
       0    1   1           1            1
       1    0   1           1            1
       1    1   0           1            1
       1    1   1           2            1
    """

    faults: tuple[str, ...]
    rows: tuple[AchievableRow, ...]

    def table(self) -> str:
        """A plain-text table, one line per achievable row."""
        w = [max(len(f), 1) for f in self.faults]
        head = " ".join(f"{f:>{k}}" for f, k in zip(self.faults, w)) + f"{'residuals':>12}{'least order':>13}"
        lines = [head]
        for r in self.rows:
            lines.append(" ".join(f"{v:>{k}}" for v, k in zip(r.pattern, w)) + f"{r.count:>12}{r.least_order:>13}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.table()

    def matrix(self) -> list[list[int]]:
        """The rows as a 0/1 matrix (rows x faults)."""
        return [list(r.pattern) for r in self.rows]


def _row_response(alg: RationalAlgebra, model: TransferMatrixModel, q: list, fault: Fault, col: list):
    """The fault response ``q_y g`` of a polynomial generator row *q* on ``[y; u]``: a sensor fault reads ``q_y[i]``
    and an actuator fault ``-q_u[j]`` (``q_y G + q_u = 0``) without any product; a process fault takes the dot."""
    if fault.kind == "sensor":
        return alg.poly(q[model.outputs.index(fault.signal)])
    if fault.kind == "actuator":
        return -alg.poly(q[model.ny + model.inputs.index(fault.signal)])
    return alg.dot([alg.poly(x) for x in q[: model.ny]], col)


def _least_order(gen: list, gsens: dict[str, list], target: list[str]) -> int:
    """The least degree of a combination of the (degree-sorted) minimal basis rows *gen* that sees every target
    fault: by the predictable-degree property of a minimal basis, the degree of ``sum a_k(s) v_k`` is the largest
    ``deg a_k + deg v_k``, and a generic constant combination of rows sees a fault as soon as one row does."""
    need = set(target)
    order = gen[0][0] if gen else 0
    for j, (deg, _) in enumerate(gen):
        covered = {f for f in need if gsens[f][j]}
        if covered:
            order = max(order, deg)
            need -= covered
        if not need:
            break
    return order


def _evaluator(alg: RationalAlgebra, model: TransferMatrixModel, seed: int):
    rng = random.Random(seed)
    point = {model.s: sp.Rational(rng.randint(10_000, 10_000_000), rng.randint(1, 9_999))}
    for p in model.parameters:
        point[p] = sp.Rational(rng.randint(1, 10_000_000), rng.randint(1, 9_999))

    def value(x) -> Any:
        return QQ.convert(sp.Rational(alg.to_sympy(x).subs(point)))
    return value


def _rank(cols: list[list], ny: int) -> int:
    """The rank of rational point values modulo a prime (at most their rational rank: a rank below full is
    confirmed exactly by the caller)."""
    if not cols:
        return 0
    rows = []
    for i in range(ny):
        row = [c[i] for c in cols]
        den = math.lcm(*[int(v.denominator) for v in row])
        rows.append([int(v.numerator) * (den // int(v.denominator)) for v in row])
    return _rank_mod_p(rows, _P)


def achievable_structures(model: TransferMatrixModel, faults: Any = None, extra_faults: Any = None,
                          progress: bool | None = None) -> StructureTable:
    """Every 0/1 row an exact residual can realize (see the module), with its count and least order.

    Parameters
    ----------
    model : TransferMatrixModel
        The model whose achievable rows are enumerated.
    faults : None, list of str, or mapping name -> column
        The faults, as in :func:`~fdi_symbolic.design.design_structured_residuals` (``None``: the defaults).
    extra_faults : mapping name -> column, optional
        Process faults added to *faults*, as in :func:`~fdi_symbolic.design.design_structured_residuals`.
    progress : bool or None
        Progress on stderr over the blind sets' ranks and the rows' least orders, as for
        :func:`~fdi_symbolic.design.design_structured_residuals` (``None``: where someone watches, after 2 s).

    Returns
    -------
    StructureTable
        The achievable rows, at most ``2**nf`` blind sets enumerated (nf at most ``MAX_STRUCTURE_FAULTS``), each
        set's rank computed once.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> m = TransferMatrixModel.from_strings([["1/(s+1)"]] * 3)
    >>> t = achievable_structures(m, faults=["f_y1", "f_y2", "f_y3"])
    >>> [(r.pattern, r.least_order) for r in t.rows if sum(r.pattern) == 2]     # y_i - y_j: static comparisons
    [((0, 1, 1), 0), ((1, 0, 1), 0), ((1, 1, 0), 0)]
    """
    if not isinstance(model, TransferMatrixModel):
        raise DesignError(f"model must be a TransferMatrixModel, got {type(model).__name__}")
    fault_list = make_faults(model, faults, extra_faults)
    names = [f.name for f in fault_list]
    if len(names) > MAX_STRUCTURE_FAULTS:
        raise DesignError(f"{len(names)} faults give 2^{len(names)} blind sets; at most {MAX_STRUCTURE_FAULTS} "
                          "are enumerated: choose the faults to compare")
    ny = model.ny
    alg = RationalAlgebra(model.s, model.parameters)
    G = [[alg.to_field(x) for x in model.G.row(i)] for i in range(ny)]
    gd = [[alg.to_field(model.Gd[i, j]) for i in range(ny)] for j in range(model.nd)]
    gcols = {f.name: [alg.to_field(f.column[i]) for i in range(ny)] for f in fault_list}
    evals = [_evaluator(alg, model, seed) for seed in (1, 2)]
    num = [{k: [[ev(x) for x in c] for c in v] for k, v in (("gd", gd), *((f, [gcols[f]]) for f in names))}
           for ev in evals]

    poly_cols = {"gd": [alg.clear_column(c) for c in gd if any(c)],
                 **{f: alg.clear_column(gcols[f]) for f in names if any(gcols[f])}}

    ranks: dict[frozenset[str], int] = {}

    def rank(blind: tuple[str, ...], extra: str | None = None) -> int:
        key = frozenset(blind) | ({extra} if extra else set())
        if key not in ranks:                 # rank(B, f) is rank(B + {f}): each set once
            ranks[key] = _set_rank(tuple(f for f in names if f in key))
        return ranks[key]

    def _set_rank(blind: tuple[str, ...]) -> int:
        out = 0
        for tab in num:
            out = max(out, _rank(list(tab["gd"]) + [tab[f][0] for f in blind], ny))
        if out < min(ny, len(gd) + len(blind)):      # a rank below full may be a point's drop: confirm it exactly
            out = alg.rank(list(poly_cols["gd"]) + [poly_cols[f] for f in blind if f in poly_cols])
        return out

    found: dict[tuple[int, ...], tuple[frozenset[str], int]] = {}
    sets = (blind for k in range(len(names) + 1) for blind in itertools.combinations(names, k))
    for blind in _progress(sets, 2 ** len(names), "structures: ranks", "blind set", show=progress, delay=2.0):
        rb = rank(blind)
        if rb >= ny:
            continue
        seen = tuple(0 if f in blind else int(rank(blind, f) > rb) for f in names)
        if not any(seen) or seen in found:
            continue
        found[seen] = (frozenset(f for f, v in zip(names, seen) if not v), ny - rb)
    rows = []
    for pattern, (blind, count) in _progress(list(found.items()), len(found), "structures: least orders", "row",
                                             show=progress, delay=2.0):
        target = [f for f, v in zip(names, pattern) if v]
        bcols = list(poly_cols["gd"]) + [poly_cols[f] for f in names if f in blind and f in poly_cols]
        seen: set[str] = set()

        def enough(rows_found: list, target=target, seen=seen) -> bool:
            for _, vec in rows_found:
                seen.update(f.name for f in fault_list if f.name in target and f.name not in seen
                            and _row_response(alg, model, vec, f, gcols[f.name]))
            return seen >= set(target)
        try:
            basis = alg.left_minimal_basis(bcols, ny)
            gen = alg.generator_minimal_basis(basis, G, enough, bcols)
        except InternalError as exc:
            raise InternalError.at(model.name, f"structures, the row blind to {sorted(blind)}", exc) from (
                exc if os.environ.get("FDI_SYMBOLIC_DEBUG") else None)
        gsens = {f.name: [_row_response(alg, model, vec, f, gcols[f.name]) for _, vec in gen]
                 for f in fault_list if f.name in target}
        rows.append(AchievableRow(pattern, blind, count, _least_order(gen, gsens, target)))
    rows.sort(key=lambda r: (sum(r.pattern), r.pattern))
    return StructureTable(tuple(names), tuple(rows))


def choose_structure(model: TransferMatrixModel, isolability: str = "strong", faults: Any = None,
                     max_rows: int = 8, extra_faults: Any = None, table: StructureTable | None = None,
                     progress: bool | None = None) -> list[list[int]]:
    """A smallest set of achievable rows whose signature has the requested *isolability* (the paper's sense:
    ``"weak"`` every two columns, "no fault" included, differ; ``"strong"`` they differ in at least two rows),
    with the least total order among the smallest sets (the first such set of row indices in lexicographic order
    among equals).  Returns the 0/1 structure (rows x faults).

    The choice is a set multicover (every pair of columns told apart once, or twice for strong isolability),
    solved exactly as a few small integer programs (scipy's ``milp``): no enumeration of row combinations.

    Parameters
    ----------
    model : TransferMatrixModel
        The model whose achievable rows are chosen from.
    isolability : {"strong", "weak"}, default "strong"
        The isolability the chosen signature must have.
    faults : None, list of str, or mapping name -> column
        The faults, as in :func:`~fdi_symbolic.design.design_structured_residuals` (``None``: the defaults).
    max_rows : int, default 8
        The most rows tried; a :class:`~fdi_symbolic.errors.DesignError` when no set that small suffices.
    extra_faults : mapping name -> column, optional
        Process faults added to *faults*, as in :func:`~fdi_symbolic.design.design_structured_residuals`.
    table : StructureTable, optional
        The model's :func:`achievable_structures` with these faults, where it is at hand (not computed again).
    progress : bool or None
        Progress of :func:`achievable_structures` when it is computed here.

    Returns
    -------
    list of list of int
        The 0/1 structure, rows x faults.

    Examples
    --------
    >>> from fdi_symbolic import TransferMatrixModel
    >>> choose_structure(TransferMatrixModel.from_file("models/servo.toml"))        # the paper's Table 5
    [[0, 1, 1], [1, 0, 1], [1, 1, 0]]
    """
    if isolability not in ("weak", "strong"):
        raise DesignError(f"isolability must be 'weak' or 'strong', got {isolability!r}")
    if isinstance(max_rows, bool) or not isinstance(max_rows, int) or max_rows < 1:
        raise DesignError(f"max_rows must be a positive integer, got {max_rows!r}")
    if table is not None and not isinstance(table, StructureTable):
        raise DesignError(f"table must be a StructureTable (achievable_structures), got {type(table).__name__}")
    if table is None:
        table = achievable_structures(model, faults, extra_faults, progress=progress)
    rows = list(table.rows)
    chosen = _smallest_cover([r.pattern for r in rows], [r.least_order for r in rows],
                             2 if isolability == "strong" else 1, max_rows)
    if chosen is None:
        raise DesignError(f"no structure of at most {max_rows} achievable rows gives {isolability} isolability of "
                          f"{list(table.faults)}; the achievable rows are:\n{table.table()}")
    return [list(rows[i].pattern) for i in chosen]


def _smallest_cover(patterns: list[tuple[int, ...]], costs: list[int], times: int, max_rows: int) -> tuple | None:
    """The row indices of a smallest set whose columns (a zero column added: "no fault") differ pairwise in at
    least *times* rows, of least total cost among those, lexicographically first among equals; None if none of at
    most *max_rows* rows exists.

    A set multicover, solved exactly as integer programs (scipy's ``milp``, HiGHS): the least size, then the least
    cost at that size, then each row in turn kept where a set of that size and cost still exists with it."""
    from scipy.optimize import Bounds, LinearConstraint, milp

    n = len(patterns)
    if not n:
        return None
    nf = len(patterns[0])
    cols = [[p[c] for p in patterns] for c in range(nf)] + [[0] * n]
    A = np.array([[1.0 if cols[a][r] != cols[b][r] else 0.0 for r in range(n)]
                  for a in range(nf + 1) for b in range(a + 1, nf + 1)])
    if (A.sum(axis=1) < times).any():
        return None
    ones, cost = np.ones(n), np.array(costs, dtype=float)
    cover = LinearConstraint(A, lb=times, ub=np.inf)
    lo, hi = np.zeros(n), np.ones(n)

    def solve(c, extra: list) -> Any:
        res = milp(c, constraints=[cover, *extra], integrality=ones, bounds=Bounds(lo, hi))
        return res if res.status == 0 else None
    res = solve(ones, [])
    if res is None:
        return None
    size = int(round(res.fun))
    if size > max_rows:
        return None
    fixed = [LinearConstraint(ones, lb=size, ub=size)]
    best = solve(cost, fixed)
    if best is None:                                 # pragma: no cover - the size was just found feasible
        return None
    fixed.append(LinearConstraint(cost, lb=round(best.fun), ub=round(best.fun)))
    chosen: list[int] = []
    for r in range(n):
        if len(chosen) == size:
            break
        lo[r] = 1.0
        if solve(ones, fixed) is None:
            lo[r], hi[r] = 0.0, 0.0
        else:
            chosen.append(r)
    return tuple(chosen)
