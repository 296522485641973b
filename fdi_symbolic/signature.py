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

from collections.abc import Sequence
from itertools import combinations
from typing import Any

import numpy as np

from .errors import SignatureError

__all__ = ["FaultSignature", "NO_FAULT"]

NO_FAULT = "no fault"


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

    Examples
    --------
    >>> t2 = FaultSignature([[1, 0, 0, 1], [0, 1, 1, 1]], ["f1", "f2", "f3", "f4"])
    >>> t2.isolability(), t2.indistinguishable_pairs()
    ('none', [('f2', 'f3')])
    >>> t = FaultSignature([[1, 1], [0, 1]], ["fa", "fb"], persistent=[[1, 0], [0, 1]])
    >>> t.isolability(), t.isolability(frequency=0)     # r1 sees a step of fb only while it settles
    ('weak', 'weak')
    """

    def __init__(self, matrix: Any, faults: Sequence[str], residuals: Sequence[str] | None = None,
                 persistent: Any = None) -> None:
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
        """The fault whose column equals the binary residual vector, ``"no fault"``, or ``"unknown"``.

        With indistinguishable faults the names are joined with ``"|"``.

        Examples
        --------
        >>> FaultSignature([[0, 1, 1], [1, 0, 1], [1, 1, 0]], ["f_y1", "f_y2", "f_u"]).diagnose([1, 0, 1])
        'f_y2'
        """
        flags = tuple(int(bool(v)) for v in flags)
        if len(flags) != len(self.residuals):
            raise SignatureError(f"{len(flags)} flags for {len(self.residuals)} residuals")
        hits = [name for name, col in self._columns() if col == flags]
        return "|".join(hits) if hits else "unknown"

    # ---------------------------------------------------------------- display
    def table(self) -> str:
        """Plain-text table with a ``no fault`` column, like the paper's Tables 1-5."""
        header = ["", NO_FAULT, *self.faults]
        rows = [[r, "0", *(("1*" if v and not p else str(int(v))) for v, p in zip(self.matrix[i], self.persistent[i]))]
                for i, r in enumerate(self.residuals)]
        widths = [max(len(x[c]) for x in [header, *rows]) for c in range(len(header))]
        line = lambda cells: "  ".join(c.rjust(w) if k else c.ljust(w) for k, (c, w) in enumerate(zip(cells, widths)))  # noqa: E731
        out = [line(header), *(line(r) for r in rows)]
        if np.any(self.matrix != self.persistent):
            out.append("1* = seen only transiently by a step fault (Rf(0) = 0)")
        return "\n".join(out)

    def to_dict(self) -> dict[str, Any]:
        return {"faults": list(self.faults), "residuals": list(self.residuals),
                "matrix": self.matrix.tolist(), "isolability": self.isolability(),
                "min_distance": self.min_distance()}

    def __str__(self) -> str:
        return f"{self.table()}\nisolability: {self.isolability()} (min distance {self.min_distance()})"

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
        for i, r in enumerate(self.residuals):
            cells = "".join(
                f'<td style="background:{"#f4a6a6" if v else "#e8f4e8"};text-align:center">{int(v)}</td>'
                for v in [0, *self.matrix[i]])
            body += f"<tr><th>{r}</th>{cells}</tr>"
        verdict = f"<p>isolability: <b>{self.isolability()}</b> (min distance {self.min_distance()})</p>"
        return f"<table><tr>{head}</tr>{body}</table>{verdict}"
