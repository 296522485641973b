"""Progress of long computations on stderr: a tqdm bar in a terminal or a notebook, plain lines when asked.

A bar (with its estimate of the time left) is drawn where someone watches: stderr a terminal, or a Jupyter kernel;
with ``delay`` it appears only once the work has run that long (short work stays silent).  In a log or a pipe
nothing is written unless asked (``show=True``); then a plain line at every tenth (or every item, ``every=1``), with
the elapsed time and an estimate of the time left from the items done (their mean time; the slowest one's with
``every``, for items of unequal cost), and no carriage-return frames.  :func:`progress` wraps an iterable;
:func:`progress_bar` is the same bar for work counted as it completes (``update(n)``: the chunks of a campaign).

Examples
--------
>>> import io
>>> out = io.StringIO()
>>> list(progress(range(4), 4, "residuals", show=True, stream=out))
[0, 1, 2, 3]
>>> out.getvalue().splitlines()[-1].startswith("residuals: 4/4")
True
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any, TextIO

__all__ = ["interactive", "progress", "progress_bar", "note"]

#: the clock of the plain lines' elapsed time and estimate (a module attribute, so that tests can fake it)
clock = time.perf_counter


def interactive() -> bool:
    """Whether someone watches stderr: a terminal, or a Jupyter kernel (a widget).

    Examples
    --------
    >>> isinstance(interactive(), bool)
    True
    """
    return "ipykernel" in sys.modules or bool(getattr(sys.stderr, "isatty", lambda: False)())


class _Lines:
    """Plain progress lines (a log or a pipe): at every tenth, or every *every* items, and at the last."""

    def __init__(self, total: int, desc: str, unit: str, stream: TextIO, every: int | None) -> None:
        self.total, self.desc, self.unit, self.stream, self.every = total, desc, unit, stream, every
        self.start = self.last = clock()
        self.slowest = 0.0
        self.shown = self.done = 0

    def update(self, n: int = 1) -> None:
        self.done += n
        now = clock()
        self.slowest, self.last = max(self.slowest, (now - self.last) / max(n, 1)), now
        done, total, every = self.done, self.total, self.every
        step = done // every if every else done * 10 // max(total, 1)
        if step > self.shown or done == total:
            self.shown = step
            spent = now - self.start
            # the items left at the mean of those done, or at the slowest one's time where items differ (the
            # residuals of a symbolic design: seconds for some, minutes for others); with lines every item
            left = (self.slowest if every else spent / done) * (total - done)
            print(f"{self.desc}: {done}/{total} {self.unit}s, {spent:.1f} s, about {_duration(left)} left",
                  file=self.stream, flush=True)

    def close(self) -> None:
        pass


class _Silent:
    """No progress at all (not watched, not asked)."""

    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _lines(items: Iterable, total: int, desc: str, unit: str, stream: TextIO, every: int | None) -> Iterator:
    lines = _Lines(total, desc, unit, stream, every)
    for item in items:
        yield item
        lines.update(1)


def _duration(seconds: float) -> str:
    """*seconds* for a person: ``"12 s"``, ``"4 min"``, ``"2.5 h"``.

    Examples
    --------
    >>> _duration(12.4), _duration(240), _duration(9000)
    ('12 s', '4 min', '2.5 h')
    """
    if seconds < 100:
        return f"{seconds:.0f} s"
    if seconds < 6000:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def progress(items: Iterable, total: int, desc: str, unit: str = "item", show: bool | None = None,
             stream: TextIO | None = None, delay: float = 0.0, every: int | None = None) -> Iterable:
    """*items*, reporting progress as they are consumed.

    Parameters
    ----------
    items : iterable
        What is consumed (each item is yielded unchanged).
    total : int
        How many there are (for the estimate).
    desc, unit : str
        What is being done, and what one item is.
    show : bool or None
        ``None``: a bar where someone watches (:func:`interactive`), nothing otherwise; ``True``: a bar there, plain
        lines with an estimate otherwise; ``False``: nothing.
    stream : file, optional
        Where plain lines go (default stderr).
    delay : float
        With ``show=None``, the bar appears only once the work has run *delay* seconds (tqdm's ``delay``); asked for
        (``show=True``), it is shown from the start.
    every : int or None
        Plain lines every *every* items (and at the last), the time left at the slowest item's time so far;
        ``None``: at every tenth, the time left at the mean time of the items done.

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> sum(progress(range(20), 20, "runs", unit="run", show=True, stream=out))
    190
    >>> len(out.getvalue().splitlines()), out.getvalue().splitlines()[0].startswith("runs: 2/20 runs, ")
    (10, True)
    >>> list(progress([1, 2], 2, "runs", show=False))
    [1, 2]
    >>> out = io.StringIO()
    >>> list(progress("abc", 3, "design", "residual", show=True, stream=out, every=1))
    ['a', 'b', 'c']
    >>> len(out.getvalue().splitlines())
    3
    """
    if show is False or (show is None and not interactive()):
        return items
    if stream is None and interactive():
        from tqdm.auto import tqdm

        return tqdm(items, total=total, desc=desc, unit=unit, leave=False, delay=delay if show is None else 0.0)
    return _lines(items, total, desc, unit, stream or sys.stderr, every)


def progress_bar(total: int, desc: str, unit: str = "item", show: bool | None = None, stream: TextIO | None = None,
                 every: int | None = None, leave: bool = False) -> Any:
    """A progress bar for work counted as it completes: ``bar.update(n)`` after *n* more items, ``bar.close()``.

    The same bar as :func:`progress` (a tqdm bar where someone watches, plain lines when asked elsewhere), for work
    that is not one iterable consumed in order (chunks finishing in worker processes).

    Parameters
    ----------
    total : int
        How many items there are.
    desc, unit : str
        What is being done, and what one item is.
    show : bool or None
        As for :func:`progress`: ``None`` a bar only where someone watches; ``True`` plain lines elsewhere too;
        ``False`` nothing.
    stream : file, optional
        Where plain lines go (default stderr).
    every : int or None
        As for :func:`progress`.
    leave : bool
        Keep the tqdm bar on screen once closed.

    Returns
    -------
    object
        With ``update(n=1)`` and ``close()``.

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> bar = progress_bar(3, "campaign runs", "run", show=True, stream=out)
    >>> for n in (2, 1):
    ...     bar.update(n)
    >>> bar.close()
    >>> [line.split(",")[0] for line in out.getvalue().splitlines()]
    ['campaign runs: 2/3 runs', 'campaign runs: 3/3 runs']
    """
    if show is False or (show is None and not interactive()):
        return _Silent()
    if stream is None and interactive():
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, unit=unit, leave=leave)
    return _Lines(total, desc, unit, stream or sys.stderr, every)


def note(message: str, show: bool | None = None, stream: TextIO | None = None) -> None:
    """One line on stderr (before a long step that has no parts to count), where someone watches or when asked.

    Parameters
    ----------
    message : str
        The line to print (a newline is added).
    show : bool or None
        ``None``: print only where someone watches (:func:`interactive`); ``True``: always; ``False``: never.
    stream : file, optional
        Where the line goes (default stderr).

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> note("reducing 40 states (about 10 s)", show=True, stream=out); out.getvalue()
    'reducing 40 states (about 10 s)\\n'
    """
    if show is False or (show is None and not interactive()):
        return
    print(message, file=stream or sys.stderr, flush=True)
