"""Records of any plant: time, its measured outputs and inputs by name, and optional true fault labels.

A :class:`Record` is what the monitor runs on, what thresholds are calibrated from and what the simulators
(:func:`fdi_symbolic.plant.simulate_model`, the servo's own) produce.  Its columns are named after the model's
signals, so a monitor picks ``z = [y; u]`` by name whatever the column order of the source.  It converts from and to
numpy arrays, pandas DataFrames and CSV files; the CSV reader is strict (header, field count, numbers, strictly
increasing finite time stamps, a size limit), while NaN and inf are allowed in the signals (a sensor gap is data).

Examples
--------
>>> import numpy as np
>>> rec = Record.from_array(np.zeros((4, 3)), Ts=0.5, outputs=["h1", "h2"], inputs=["q1"])
>>> rec.t.tolist(), rec.z().shape, rec.fault_onset is None
([0.0, 0.5, 1.0, 1.5], (4, 3), True)
"""

from __future__ import annotations

import csv
import io
import math
import sys
import warnings
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import SimulationError
from .files import MAX_RECORD_ARRAY_BYTES, MAX_RECORD_FILE_BYTES, open_binary, write_file
from .parsing import is_identifier

__all__ = ["Record", "NO_FAULT_LABEL", "check_csv_time", "fill_labels", "read_csv_columns"]

#: the label of a fault-free sample
NO_FAULT_LABEL = "no fault"


def _names(names: Any, what: str) -> tuple[str, ...]:
    if isinstance(names, str) or not isinstance(names, Sequence):
        raise SimulationError(f"{what} must be a list of signal names, got {names!r}")
    out = tuple(names)
    bad = [n for n in out if not (isinstance(n, str) and is_identifier(n))]
    if bad:
        raise SimulationError(f"{what}: {bad} are not signal names (identifiers such as y1 or q_in)")
    return out


def fill_labels(n: int, value: str = NO_FAULT_LABEL) -> np.ndarray:
    """An object array of *n* copies of *value* (``np.full`` is ten times slower for objects).

    Examples
    --------
    >>> fill_labels(2).tolist()
    ['no fault', 'no fault']
    """
    out = np.empty(n, dtype=object)
    out[:] = value
    return out


def check_csv_time(t: np.ndarray, name: str) -> None:
    """Time stamps read from a CSV file must be finite and strictly increasing (the error names the line).

    Examples
    --------
    >>> check_csv_time(np.array([0.0, 0.5]), "r.csv")
    """
    if not np.all(np.isfinite(t)):
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise SimulationError(f"{name!r} line {k + 2}: time stamp {t[k]!r} is not finite")
    if len(t) > 1 and not np.all(np.diff(t) > 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise SimulationError(f"{name!r} line {k + 2}: time stamps must be strictly increasing "
                              f"({t[k - 1]!r} then {t[k]!r})")


def _mib(n: float) -> str:
    return f"{n / (1 << 20):.4g} MiB"


def read_csv_columns(path: str | Path, columns: Sequence[str], label: str | None = "fault_label",
                     header: Sequence[str] | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """The numeric *columns* of a record CSV as an ``(N, len(columns))`` float64 array, and its *label* column.

    Strict: a regular UTF-8 file of at most ``MAX_RECORD_FILE_BYTES``; a header holding every name of *columns*
    once (exactly *header* when given); every row as many fields as the header; every field of *columns* a number
    (NaN and inf allowed; time stamps are the caller's to check).  Blank lines are skipped.  The arrays' memory
    (8 bytes per numeric field and row, 8 per label) is estimated from the file's line count and checked against
    ``MAX_RECORD_ARRAY_BYTES`` before any value is read; the values are read column-wise by numpy's C reader
    (peak memory a small multiple of the arrays, not of the text), labels shared between equal rows.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "r.csv"
    >>> _ = p.write_text("t,note,y,fault_label\\n0,a,1.5,no fault\\n0.5,b,nan,f_y\\n")
    >>> data, labels = read_csv_columns(p, ["t", "y"])
    >>> data.tolist(), labels.tolist()
    ([[0.0, 1.5], [0.5, nan]], ['no fault', 'f_y'])
    """
    name = str(path)
    columns = list(columns)
    with open_binary(path, "record file", MAX_RECORD_FILE_BYTES, SimulationError) as fb:
        lines = 0
        while block := fb.read(1 << 20):
            lines += block.count(b"\n")
        fb.seek(0)
        fh = io.TextIOWrapper(fb, encoding="utf-8", errors="strict", newline="")
        try:
            try:
                head = next(csv.reader(fh), None)
            except csv.Error as exc:
                raise SimulationError(f"{name!r} is not a valid CSV file: {exc}") from None
            if head is None:
                raise SimulationError(f"{name!r} is empty: expected a header {','.join(header or columns)}")
            _check_header(name, head, columns, header)
            idx = [head.index(c) for c in columns]
            lab = head.index(label) if label is not None and label in head else None
            per_row = 8 * len(columns) + (8 if lab is not None else 0)
            need = (lines + 1) * per_row
            if need > MAX_RECORD_ARRAY_BYTES:
                raise SimulationError(f"{name!r}: about {lines} rows of {len(columns)} numbers would need "
                                      f"{_mib(need)} of memory; the limit is {_mib(MAX_RECORD_ARRAY_BYTES)} "
                                      "(MAX_RECORD_ARRAY_BYTES): split the record")
            numeric = set(idx)
            fields = [("f8" if k in numeric else "O" if k == lab else "U1") for k in range(len(head))]
            dtype = np.dtype([(f"c{k}", f) for k, f in enumerate(fields)])
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)      # "input contained no data"
                    table = np.loadtxt(fh, dtype=dtype, delimiter=",", quotechar='"', comments=None, ndmin=1,
                                       converters={lab: sys.intern} if lab is not None else None)
            except UnicodeDecodeError:
                raise
            except ValueError:
                pass
            else:
                data = np.empty((len(table), len(columns)))
                for j, k in enumerate(idx):
                    data[:, j] = table[f"c{k}"]
                labels = table[f"c{lab}"].copy() if lab is not None else None
                return data, labels
        except UnicodeDecodeError as exc:
            raise SimulationError(f"record file {name!r} is not UTF-8 text ({exc.reason})") from None
        finally:
            fh.detach()
    _locate_csv_error(path, head, idx)          # the fast reader refused the file: find the line, say why
    raise SimulationError(f"{name!r} is not a valid record CSV")


def _check_header(name: str, head: list[str], columns: list[str], exact: Sequence[str] | None) -> None:
    """Linear in the header's length (a set and a Counter, not a count per column)."""
    if exact is not None:
        if head != list(exact):
            raise SimulationError(f"{name!r} is not a record CSV (unexpected header): expected {','.join(exact)}")
        return
    have = set(head)
    missing = [c for c in columns if c not in have]
    dup = sorted(c for c, n in Counter(head).items() if n > 1)
    if missing or dup:
        shown = head if len(head) <= 50 else [*head[:50], f"... ({len(head)} columns)"]
        raise SimulationError(f"{name!r}: header {shown} " + (f"lacks {missing}" if missing else f"repeats {dup[:20]}")
                              + f"; expected {columns}")


def _locate_csv_error(path: str | Path, head: list[str], idx: list[int]) -> None:
    """Stream the file row by row (constant memory) and raise the first field-count or number error, by line."""
    name = str(path)
    with open_binary(path, "record file", MAX_RECORD_FILE_BYTES, SimulationError) as fb:
        fh = io.TextIOWrapper(fb, encoding="utf-8", errors="strict", newline="")
        try:
            rows = csv.reader(fh)
            next(rows)
            n = len(head)
            for k, r in enumerate(rows):
                if not r:
                    continue
                if len(r) != n:
                    raise SimulationError(f"{name!r} line {k + 2}: {len(r)} fields, expected {n} fields "
                                          f"({'fields missing' if len(r) < n else 'extra fields'})")
                try:
                    [float(r[i]) for i in idx]
                except ValueError:
                    raise SimulationError(f"{name!r} line {k + 2}: non-numeric value in {[r[i] for i in idx]}") from None
        except csv.Error as exc:
            raise SimulationError(f"{name!r} is not a valid CSV file: {exc}") from None
        except UnicodeDecodeError as exc:
            raise SimulationError(f"record file {name!r} is not UTF-8 text ({exc.reason})") from None
        finally:
            fh.detach()


@dataclass
class Record:
    """One run of a plant: ``t`` (N), outputs ``y`` (N x ny) and inputs ``u`` (N x nu), named, and the true fault
    label of every sample (``"no fault"`` or a fault name such as ``"f_h1"``; all ``"no fault"`` by default).

    Examples
    --------
    >>> import numpy as np
    >>> rec = Record(np.arange(3) * 0.1, np.ones((3, 1)), np.zeros((3, 1)), ("y",), ("u",),
    ...              np.array(["no fault", "f_y", "f_y"], dtype=object))
    >>> rec.fault_onset, rec.Ts
    (0.1, 0.1)
    """

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    fault_labels: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.outputs = _names(self.outputs, "outputs")
        self.inputs = _names(self.inputs, "inputs")
        both = (*self.outputs, *self.inputs)
        if len(set(both)) != len(both):
            raise SimulationError(f"signal names must be unique, got {list(both)}")
        try:
            self.t = np.asarray(self.t, dtype=float).reshape(-1)
            self.y = np.asarray(self.y, dtype=float).reshape(len(self.t), len(self.outputs))
            self.u = np.asarray(self.u, dtype=float).reshape(len(self.t), len(self.inputs))
        except (TypeError, ValueError) as exc:
            raise SimulationError(f"record columns must be numbers of matching lengths ({exc})") from None
        n = len(self.t)
        if not np.all(np.isfinite(self.t)):
            raise SimulationError("record time stamps must be finite")
        if n > 1 and not np.all(np.diff(self.t) > 0):
            k = int(np.flatnonzero(np.diff(self.t) <= 0)[0]) + 1
            raise SimulationError(f"record time stamps must be strictly increasing (sample {k}: {self.t[k - 1]!r} then "
                                  f"{self.t[k]!r})")
        if self.fault_labels is None:
            self.fault_labels = fill_labels(n)
        self.fault_labels = np.asarray(self.fault_labels, dtype=object).reshape(-1)
        if len(self.fault_labels) != n:
            raise SimulationError(f"fault_labels has {len(self.fault_labels)} entries, t has {n}")
        if not all(isinstance(v, str) and v for v in self.fault_labels):
            raise SimulationError("fault labels must be non-empty strings ('no fault' or a fault name)")

    # ----------------------------------------------------------------- queries
    def __len__(self) -> int:
        return len(self.t)

    @property
    def Ts(self) -> float | None:
        """The median sample interval (None for a single sample)."""
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else None

    @property
    def signals(self) -> tuple[str, ...]:
        return (*self.outputs, *self.inputs)

    @property
    def fault_onset(self) -> float | None:
        """Time of the first sample with a true fault, or None."""
        idx = np.flatnonzero(self.fault_labels != NO_FAULT_LABEL)
        return float(self.t[idx[0]]) if idx.size else None

    def z(self, names: Sequence[str] | None = None) -> np.ndarray:
        """``[y; u]`` (N x (ny + nu)), or the columns *names* in that order (a filter's inputs).

        Examples
        --------
        >>> import numpy as np
        >>> rec = Record.from_array([[1.0, 2.0, 3.0]], Ts=1.0, outputs=["a", "b"], inputs=["u"])
        >>> rec.z(["u", "a"]).tolist()
        [[3.0, 1.0]]
        """
        Z = np.column_stack([self.y, self.u]) if len(self.signals) else np.zeros((len(self.t), 0))
        if names is None:
            return Z
        names = list(names)
        missing = [n for n in names if n not in self.signals]
        if missing:
            raise SimulationError(f"the record has no signal(s) {missing}; it has {list(self.signals)}")
        return Z[:, [self.signals.index(n) for n in names]]

    # ----------------------------------------------------------------- conversions
    @classmethod
    def from_array(cls, Z: Any, Ts: float, outputs: Sequence[str], inputs: Sequence[str], t0: float = 0.0,
                   fault_labels: Any = None) -> Record:
        """A record from an ``N x (ny + nu)`` array ``[y, u]`` sampled every *Ts* seconds from *t0*.

        Examples
        --------
        >>> Record.from_array([[0.0, 1.0]], Ts=0.1, outputs=["y"], inputs=["u"]).u.tolist()
        [[1.0]]
        """
        if isinstance(Ts, bool) or not isinstance(Ts, (int, float)) or not math.isfinite(Ts) or Ts <= 0:
            raise SimulationError(f"Ts must be a positive number of seconds, got {Ts!r}")
        outputs, inputs = _names(outputs, "outputs"), _names(inputs, "inputs")
        try:
            Z = np.asarray(Z, dtype=float)
        except (TypeError, ValueError):
            raise SimulationError("Z must be an array of numbers") from None
        nz = len(outputs) + len(inputs)
        if Z.ndim != 2 or Z.shape[1] != nz:
            raise SimulationError(f"Z must be an (N, {nz}) array (columns {[*outputs, *inputs]}), got shape {Z.shape}")
        t = float(t0) + np.arange(Z.shape[0]) * float(Ts)
        return cls(t, Z[:, :len(outputs)], Z[:, len(outputs):], outputs, inputs, fault_labels)

    @classmethod
    def for_model(cls, model: Any, Z: Any, Ts: float | None = None, t0: float = 0.0,
                  fault_labels: Any = None) -> Record:
        """:meth:`from_array` with the signal names of *model* and its sample time (``[runtime] Ts``) by default.

        Examples
        --------
        >>> import numpy as np
        >>> from fdi_symbolic import TransferMatrixModel
        >>> m = TransferMatrixModel.from_file("models/servo.toml")
        >>> Record.for_model(m, np.zeros((2, 3))).signals, Record.for_model(m, np.zeros((2, 3))).Ts
        (('y1', 'y2', 'u'), 0.001)
        """
        Ts = Ts if Ts is not None else model.sample_time
        if Ts is None:
            raise SimulationError(f"model {model.name!r} has no sample time: give Ts= or [runtime] Ts in the model file")
        return cls.from_array(Z, Ts, model.outputs, model.inputs, t0, fault_labels)

    def to_frame(self) -> Any:
        """A pandas DataFrame with columns ``t``, the outputs, the inputs and ``fault_label``."""
        import pandas as pd

        data = {"t": self.t}
        data.update({n: self.y[:, k] for k, n in enumerate(self.outputs)})
        data.update({n: self.u[:, k] for k, n in enumerate(self.inputs)})
        data["fault_label"] = self.fault_labels
        return pd.DataFrame(data)

    @classmethod
    def from_frame(cls, df: Any, outputs: Sequence[str], inputs: Sequence[str]) -> Record:
        """A record from a DataFrame with a ``t`` column, the named signals and an optional ``fault_label``.

        Examples
        --------
        >>> import pandas as pd
        >>> df = pd.DataFrame({"t": [0.0, 1.0], "y": [1.0, 2.0], "u": [0.0, 0.0]})
        >>> Record.from_frame(df, ["y"], ["u"]).y[:, 0].tolist()
        [1.0, 2.0]
        """
        outputs, inputs = _names(outputs, "outputs"), _names(inputs, "inputs")
        cols = list(getattr(df, "columns", []))
        missing = [c for c in ("t", *outputs, *inputs) if c not in cols]
        if missing:
            raise SimulationError(f"the DataFrame has no column(s) {missing}; it has {cols}")
        labels = df["fault_label"].astype(str).to_numpy(dtype=object) if "fault_label" in cols else None
        try:
            return cls(df["t"].to_numpy(dtype=float), df[list(outputs)].to_numpy(dtype=float).reshape(len(df), -1),
                       df[list(inputs)].to_numpy(dtype=float).reshape(len(df), -1), outputs, inputs, labels)
        except (TypeError, ValueError):
            raise SimulationError("the DataFrame's signal columns must be numbers") from None

    def to_csv(self, path: str | Path) -> Path:
        """Write the record as CSV: ``t, <outputs>, <inputs>, fault_label`` (a row per sample, exact floats)."""
        def rows(fh) -> None:
            w = csv.writer(fh)
            w.writerow(["t", *self.outputs, *self.inputs, "fault_label"])
            for k in range(len(self.t)):
                w.writerow([repr(float(self.t[k])), *(repr(float(v)) for v in self.y[k]),
                            *(repr(float(v)) for v in self.u[k]), self.fault_labels[k]])

        return write_file(path, rows, SimulationError)      # atomic; a link at *path* is replaced, not followed

    @classmethod
    def from_csv(cls, path: str | Path, outputs: Sequence[str], inputs: Sequence[str]) -> Record:
        """Read a record CSV whose header is ``t``, then the named signals (any order), optionally ``fault_label``.

        Strict: the header must hold ``t`` and every named signal once, every row as many fields as the header,
        every signal field a number and the time stamps finite and strictly increasing; the file must be a
        regular UTF-8 file of at most ``MAX_RECORD_FILE_BYTES``.  Signal values may be NaN or inf.

        Examples
        --------
        >>> import numpy as np, tempfile, os
        >>> rec = Record.from_array(np.ones((2, 2)), Ts=0.5, outputs=["h1"], inputs=["q1"])
        >>> path = rec.to_csv(os.path.join(tempfile.mkdtemp(), "r.csv"))
        >>> Record.from_csv(path, ["h1"], ["q1"]).t.tolist()
        [0.0, 0.5]
        """
        outputs, inputs = _names(outputs, "outputs"), _names(inputs, "inputs")
        name = str(path)
        data, labels = read_csv_columns(path, ["t", *outputs, *inputs])
        t = data[:, 0]
        check_csv_time(t, name)
        ny = len(outputs)
        return cls(t, data[:, 1:1 + ny], data[:, 1 + ny:], outputs, inputs, labels)
