"""Fault-signature tables and their isolability (paper Tables 1-5).

A signature (structure) matrix ``S`` has one row per residual and one column per
fault; ``S[i, k] = 1`` when residual *i* reacts to fault *k*.  With the all-zero
"no fault" column added, the paper calls a table

* **strongly isolating** when every two columns differ in at least two residuals
  (one wrong residual bit cannot turn one diagnosis into another),
* **weakly isolating** when all columns differ but some only in one residual,
* **not isolating** when two columns are equal (indistinguishable faults).

This module depends on nothing but numpy; a design hands it its 0/1 matrix.

Examples
--------
>>> from fdi_symbolic import FaultSignature
>>> t5 = FaultSignature([[0, 1, 1], [1, 0, 1], [1, 1, 0]], ["f_y1", "f_y2", "f_u"], ["r1", "r2", "r3"])
>>> t5.isolability(), t5.min_distance()
('strong', 2)
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from itertools import combinations
from typing import Any

import numpy as np

from .errors import SignatureError

__all__ = ["FaultSignature", "MULTIPLE_FAULTS", "NO_FAULT", "UNKNOWN", "decision_sets", "multiple_faults",
           "smallest_fault_sets"]

NO_FAULT = "no fault"
UNKNOWN = "unknown"
#: the decision text of a residual pattern that no single fault fits: ``"more than one fault: {f_a, f_b}"``
MULTIPLE_FAULTS = "more than one fault"


def multiple_faults(sets: Sequence[Sequence[str]]) -> str:
    """The decision text for a pattern that only sets of faults fit: ``"more than one fault: {f_a, f_b}"``, the
    smallest consistent sets joined by ``" or "`` (faults in the order given).

    Parameters
    ----------
    sets : sequence of sequences of str
        The fault sets (at least one), each a sequence of fault names.

    Returns
    -------
    str
        The decision text.

    Examples
    --------
    >>> multiple_faults([("f_wr2", "f_wg2")])
    'more than one fault: {f_wr2, f_wg2}'
    >>> multiple_faults([("a", "b"), ("a", "c")])
    'more than one fault: {a, b} or {a, c}'
    """
    if not sets:
        raise SignatureError("multiple_faults needs at least one set of faults")
    return MULTIPLE_FAULTS + ": " + " or ".join("{" + ", ".join(s) + "}" for s in sets)


def decision_sets(decision: str) -> list[frozenset]:
    """The fault sets a decision text stands for: one set per alternative.

    A single fault ``"f_a"`` gives ``[{f_a}]``, faults undecided between ``"f_a|f_b"`` give ``[{f_a}, {f_b}]``, a
    multiple-fault decision (:func:`multiple_faults`) its sets; ``"no fault"`` and ``"unknown"`` give ``[]``.

    Parameters
    ----------
    decision : str
        A monitor decision text.

    Returns
    -------
    list of frozenset
        One set of fault names per alternative.

    Examples
    --------
    >>> decision_sets("more than one fault: {f_wr2, f_wg2}") == [frozenset({"f_wr2", "f_wg2"})]
    True
    >>> decision_sets("f_a|f_b") == [frozenset({"f_a"}), frozenset({"f_b"})]
    True
    """
    decision = str(decision)
    if decision in (NO_FAULT, UNKNOWN):
        return []
    if decision.startswith(MULTIPLE_FAULTS + ": "):
        body = decision[len(MULTIPLE_FAULTS) + 2:]
        return [frozenset(x.strip() for x in part.strip()[1:-1].split(",")) for part in body.split(" or ")]
    return [frozenset([f]) for f in decision.split("|")]


def smallest_fault_sets(matrix: Any, fired: Sequence[bool], allowed: Sequence[bool],
                        budget: int = 200_000) -> list[tuple[int, ...]]:
    """The smallest sets (two faults or more) of *allowed* faults that together reach every *fired* residual.

    A set fits when each fired residual sees (``matrix[i, k] = 1``) at least one of its faults; the faults that a
    quiet residual rules out are left out of *allowed* by the caller.  Sets are searched by size and the first size
    with any is returned (column indices in increasing order); empty when none fits or more than *budget* sets would
    be tried.

    Parameters
    ----------
    matrix : array_like of 0/1
        The signature (residuals x faults) the sets are read from.
    fired : sequence of bool
        Per residual, whether it fired.
    allowed : sequence of bool
        Per fault, whether it may be in a set (not ruled out by a quiet residual).
    budget : int, default 200000
        The most sets tried before giving up (an empty answer).

    Returns
    -------
    list of tuple of int
        The smallest fitting sets, as column indices.

    Examples
    --------
    >>> smallest_fault_sets([[1, 0, 0], [0, 1, 0], [1, 1, 1]], [1, 1, 1], [1, 1, 1])
    [(0, 1)]
    """
    from math import comb

    S = np.asarray(matrix, dtype=bool)
    rows = np.flatnonzero(np.asarray(fired, dtype=bool))
    cand = [k for k in np.flatnonzero(np.asarray(allowed, dtype=bool)) if S[rows, k].any()]
    if not rows.size:
        return []
    tried = 0
    for size in range(2, len(cand) + 1):
        tried += comb(len(cand), size)
        if tried > budget:
            return []
        found = [c for c in combinations(cand, size) if S[np.ix_(rows, list(c))].any(axis=1).all()]
        if found:
            return [tuple(int(k) for k in c) for c in found]
    return []


class FaultSignature:
    """A binary fault-signature table.

    Parameters
    ----------
    matrix : array_like of 0/1
        ``nr x nf``: rows are residuals, columns faults.
    faults : sequence of str
        Fault names (one per column).
    residuals : sequence of str, optional
        Residual names (default ``r1, r2, ...``).
    persistent : array_like of 0/1, optional
        ``nr x nf``: the entries that persist for a step (constant) fault, ``Rf(0) != 0`` (strong detectability at
        frequency 0).  An entry in ``matrix`` but not here sees a step fault only transiently; the table marks it
        ``1*`` and ``isolability(frequency=0)`` uses this matrix.  Default: every entry persists.
    conditions : mapping, optional
        ``(residual, fault) -> where``: entries that are 1 for almost all parameter values but 0 where the text
        *where* (e.g. ``"T1 - T2 = 0"``) holds (a symbolic design's :attr:`~fdi_symbolic.design.ResidualDesign.conditions`);
        with *fault* None the residual itself is undefined there.  The table marks such an entry ``1c`` (a row
        ``r?``) and lists the conditions under it.

    Examples
    --------
    >>> t2 = FaultSignature([[1, 0, 0, 1], [0, 1, 1, 1]], ["f1", "f2", "f3", "f4"])
    >>> t2.isolability(), t2.indistinguishable_pairs()
    ('none', [('f2', 'f3')])
    >>> t = FaultSignature([[1, 1], [0, 1]], ["fa", "fb"], persistent=[[1, 0], [0, 1]])
    >>> t.isolability(), t.isolability(frequency=0)     # r1 sees a step of fb only while it settles
    ('weak', 'weak')
    >>> print(FaultSignature([[1, 1]], ["fa", "fb"], conditions={("r1", "fb"): "T1 - T2 = 0"}).table())
        no fault  fa  fb
    r1         0   1  1c
    1c = lost where a condition holds:
      r1 loses fb where T1 - T2 = 0
    """

    def __init__(self, matrix: Any, faults: Sequence[str], residuals: Sequence[str] | None = None,
                 persistent: Any = None, conditions: Mapping[tuple[str, str | None], str] | None = None) -> None:
        try:
            M = np.array(matrix, dtype=object)
        except Exception as exc:  # pragma: no cover - numpy rarely fails here
            raise SignatureError(f"signature matrix is not an array: {exc}") from None
        if M.ndim != 2 or M.shape[0] == 0 or M.shape[1] == 0:
            raise SignatureError(f"signature matrix must be 2-D and non-empty (residuals x faults), got shape {M.shape}")
        for v in M.flat:
            if isinstance(v, bool) or (isinstance(v, (int, np.integer)) and v in (0, 1)) or (
                    isinstance(v, (float, np.floating)) and v in (0.0, 1.0)) or isinstance(v, np.bool_):
                continue
            raise SignatureError(f"signature entries must be 0 or 1, got {v!r}")
        self.matrix = M.astype(np.int8)
        nr, nf = self.matrix.shape
        faults = [faults] if isinstance(faults, str) else list(faults)
        if len(faults) != nf:
            raise SignatureError(f"{len(faults)} fault names for {nf} columns: expected {nf}")
        residuals = [f"r{i + 1}" for i in range(nr)] if residuals is None else list(residuals)
        if len(residuals) != nr:
            raise SignatureError(f"{len(residuals)} residual names for {nr} rows: expected {nr}")
        for what, names in (("fault", faults), ("residual", residuals)):
            for n in names:
                if not isinstance(n, str) or not n or n == NO_FAULT:
                    raise SignatureError(f"{what} name {n!r} is not a valid name")
            if len(set(names)) != len(names):
                raise SignatureError(f"{what} names {names} are not unique")
        self.faults: tuple[str, ...] = tuple(faults)
        self.residuals: tuple[str, ...] = tuple(residuals)
        if persistent is None:
            self.persistent = self.matrix.copy()
        else:
            P = np.array(persistent)
            if P.shape != self.matrix.shape or not np.all(np.isin(P, (0, 1))):
                raise SignatureError(f"persistent must be a 0/1 matrix of shape {self.matrix.shape}")
            if np.any(P.astype(np.int8) > self.matrix):
                raise SignatureError("persistent entries must be a subset of the signature's entries")
            self.persistent = P.astype(np.int8)
        self.conditions: dict[tuple[str, str | None], str] = self._check_conditions(conditions)

    def _check_conditions(self, conditions: Any) -> dict[tuple[str, str | None], str]:
        if conditions is None:
            return {}
        if not isinstance(conditions, Mapping):
            raise SignatureError(f"conditions must map (residual, fault) to a text, got {type(conditions).__name__}")
        out: dict[tuple[str, str | None], str] = {}
        for key, where in conditions.items():
            if not (isinstance(key, tuple) and len(key) == 2 and key[0] in self.residuals
                    and (key[1] is None or key[1] in self.faults)):
                raise SignatureError(f"condition key {key!r} is not (residual, fault or None) of this table; the "
                                     f"residuals are {list(self.residuals)}, the faults {list(self.faults)}")
            if not isinstance(where, str) or not where:
                raise SignatureError(f"condition of {key!r} must be a non-empty text, got {where!r}")
            if key[1] is not None and not self.matrix[self.residuals.index(key[0]), self.faults.index(key[1])]:
                raise SignatureError(f"condition of {key!r}: that entry is 0, so there is nothing to lose")
            out[key] = where
        return out

    @classmethod
    def from_design(cls, design: Any) -> FaultSignature:
        """The signature of a :class:`~fdi_symbolic.design.ResidualDesign`."""
        return design.signature

    # ---------------------------------------------------------------- queries
    def _index(self, fault: str) -> int:
        try:
            return self.faults.index(fault)
        except ValueError:
            raise SignatureError(f"unknown fault {fault!r}; the table's faults are {list(self.faults)}") from None

    def column(self, fault: str) -> tuple[int, ...]:
        """The binary pattern a fault produces (``no fault`` gives zeros)."""
        if fault == NO_FAULT:
            return (0,) * len(self.residuals)
        return tuple(int(v) for v in self.matrix[:, self._index(fault)])

    def is_detectable(self, fault: str) -> bool:
        """True when at least one residual reacts to *fault*."""
        return any(self.column(fault))

    def _columns(self) -> list[tuple[str, tuple[int, ...]]]:
        return [(NO_FAULT, self.column(NO_FAULT))] + [(f, self.column(f)) for f in self.faults]

    def distance(self, a: str, b: str) -> int:
        """Number of residuals in which the patterns of *a* and *b* differ."""
        ca, cb = self.column(a), self.column(b)
        return sum(x != y for x, y in zip(ca, cb))

    def indistinguishable_pairs(self) -> list[tuple[str, str]]:
        """Pairs of columns (``no fault`` included) with identical patterns."""
        cols = self._columns()
        return [(a, b) for (a, ca), (b, cb) in combinations(cols, 2) if ca == cb]

    def min_distance(self) -> int:
        """Smallest Hamming distance between two columns, ``no fault`` included."""
        cols = self._columns()
        return min(sum(x != y for x, y in zip(ca, cb)) for (_, ca), (_, cb) in combinations(cols, 2))

    def isolability(self, frequency: float | None = None) -> str:
        """``"strong"``, ``"weak"`` or ``"none"`` in the paper's sense.

        ``frequency=0``: for constant (step) faults, from the entries that persist (``Rf(0) != 0``).
        """
        if frequency is None:
            d = self.min_distance()
        elif frequency == 0 and not isinstance(frequency, bool):
            d = FaultSignature(self.persistent, self.faults, self.residuals).min_distance()
        else:
            raise SignatureError(f"frequency must be None or 0 (other frequencies: design.signature_at(s0)), "
                                 f"got {frequency!r}")
        return "strong" if d >= 2 else ("weak" if d == 1 else "none")

    def diagnose(self, flags: Sequence[int]) -> str:
        """The fault whose column equals the binary residual vector, ``"no fault"``, or, when no single column does,
        the smallest sets of faults whose columns together equal it (:func:`multiple_faults`), else ``"unknown"``.

        With indistinguishable faults the names are joined with ``"|"``.

        Examples
        --------
        >>> t = FaultSignature([[0, 1, 1], [1, 0, 1], [1, 1, 0]], ["f_y1", "f_y2", "f_u"])
        >>> t.diagnose([1, 0, 1])
        'f_y2'
        >>> FaultSignature([[1, 0], [0, 1]], ["fa", "fb"]).diagnose([1, 1])
        'more than one fault: {fa, fb}'
        """
        flags = tuple(int(bool(v)) for v in flags)
        if len(flags) != len(self.residuals):
            raise SignatureError(f"{len(flags)} flags for {len(self.residuals)} residuals")
        hits = [name for name, col in self._columns() if col == flags]
        if hits:
            return "|".join(hits)
        inside = [not np.any(self.matrix[:, k] & ~np.array(flags, dtype=np.int8)) for k in range(len(self.faults))]
        sets = smallest_fault_sets(self.matrix, flags, inside)
        return multiple_faults([[self.faults[k] for k in c] for c in sets]) if sets else UNKNOWN

    def verdict(self) -> str:
        """The isolability in one line: of the signature, and for constant (step) faults where that differs.

        Examples
        --------
        >>> FaultSignature([[1, 1], [0, 1]], ["fa", "fb"], persistent=[[1, 0], [0, 1]]).verdict()
        'weak (min distance 1); for constant faults weak (min distance 1: fb seen only transiently by r1)'
        """
        head = f"{self.isolability()} (min distance {self.min_distance()})"
        if np.array_equal(self.persistent, self.matrix):
            return head
        d0 = FaultSignature(self.persistent, self.faults, self.residuals).min_distance()
        only = self.matrix.astype(bool) & ~self.persistent.astype(bool)
        trans = "; ".join(f"{f} seen only transiently by " + ", ".join(r for i, r in enumerate(self.residuals) if only[i, k])
                          for k, f in enumerate(self.faults) if only[:, k].any())
        return f"{head}; for constant faults {self.isolability(frequency=0)} (min distance {d0}: {trans})"

    # ---------------------------------------------------------------- display
    def _cell(self, i: int, k: int) -> str:
        """An entry as the tables show it: 0, 1, ``1*`` (transient for a step fault), ``1c`` (lost under a condition)."""
        v = self.matrix[i, k]
        if not v:
            return "0"
        if (self.residuals[i], self.faults[k]) in self.conditions:
            return "1c"
        return "1" if self.persistent[i, k] else "1*"

    def _row_name(self, i: int) -> str:
        r = self.residuals[i]
        return f"{r}?" if (r, None) in self.conditions else r

    def legend(self) -> list[str]:
        """The lines that explain the table's marks (``1*``, ``1c``, ``r?``), empty when it has none."""
        out = []
        if any(self._cell(i, k) == "1*" for i in range(len(self.residuals)) for k in range(len(self.faults))):
            out.append("1* = seen only transiently by a step fault (Rf(0) = 0)")
        lost = [f"  {r} loses {f} where {w}" for (r, f), w in self.conditions.items() if f is not None]
        if lost:
            out += ["1c = lost where a condition holds:", *lost]
        undefined = [f"  {r} where {w}" for (r, f), w in self.conditions.items() if f is None]
        if undefined:
            out += ["r? = undefined (a denominator of its filter vanishes):", *undefined]
        return out

    def table(self) -> str:
        """Plain-text table with a ``no fault`` column, like the paper's Tables 1-5 (marks: :meth:`legend`)."""
        header = ["", NO_FAULT, *self.faults]
        rows = [[self._row_name(i), "0", *(self._cell(i, k) for k in range(len(self.faults)))]
                for i in range(len(self.residuals))]
        widths = [max(len(x[c]) for x in [header, *rows]) for c in range(len(header))]
        line = lambda cells: "  ".join(c.rjust(w) if k else c.ljust(w) for k, (c, w) in enumerate(zip(cells, widths)))  # noqa: E731
        return "\n".join([line(header), *(line(r) for r in rows), *self.legend()])

    def to_dict(self) -> dict[str, Any]:
        return {"faults": list(self.faults), "residuals": list(self.residuals),
                "matrix": self.matrix.tolist(), "isolability": self.isolability(),
                "min_distance": self.min_distance(),
                "persistent": self.persistent.tolist(), "isolability_constant": self.isolability(frequency=0),
                "min_distance_constant": FaultSignature(self.persistent, self.faults, self.residuals).min_distance(),
                "conditions": [{"residual": r, "fault": f, "where": w} for (r, f), w in self.conditions.items()]}

    def __str__(self) -> str:
        return f"{self.table()}\nisolability: {self.verdict()}"

    def __repr__(self) -> str:
        return f"FaultSignature(matrix={self.matrix.tolist()}, faults={list(self.faults)}, residuals={list(self.residuals)})"

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, FaultSignature) and self.faults == other.faults
                and self.residuals == other.residuals and np.array_equal(self.matrix, other.matrix))

    def __hash__(self) -> int:
        return hash((self.faults, self.residuals, self.matrix.tobytes()))

    def _repr_html_(self) -> str:
        head = "".join(f"<th>{h}</th>" for h in ["", NO_FAULT, *self.faults])
        body = ""
        for i in range(len(self.residuals)):
            marks = ["0", *(self._cell(i, k) for k in range(len(self.faults)))]
            cells = "".join(
                f'<td style="background:{"#f4a6a6" if m != "0" else "#e8f4e8"};text-align:center">{m}</td>'
                for m in marks)
            body += f"<tr><th>{html.escape(self._row_name(i))}</th>{cells}</tr>"
        verdict = f"<p>isolability: <b>{self.isolability()}</b> (min distance {self.min_distance()})</p>"
        legend = "".join(f"<p>{html.escape(x)}</p>" for x in self.legend())
        return f"<table><tr>{head}</tr>{body}</table>{verdict}{legend}"
