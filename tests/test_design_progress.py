"""The design's progress: a line or a bar per residual with the time left, a bar only where someone
watches and once the design has run ``PROGRESS_DELAY_S``, and a one-line estimate from the model's size before a
design of minutes (``estimate_design_seconds``).  No timing: a fake clock, a fake tqdm, a patched calibration."""

from __future__ import annotations

import io
import itertools
import random

import pytest
import sympy as sp

import fdi_symbolic.design as design_mod
import fdi_symbolic.progress as progress_mod
from fdi_symbolic import TransferMatrixModel, design_structured_residuals
from fdi_symbolic.design import ESTIMATE_NOTE_S, PROGRESS_DELAY_S, estimate_design_seconds
from fdi_symbolic.errors import DesignError
from fdi_symbolic.progress import _duration, progress

SERVO = "models/servo.toml"


def numeric_model(ny: int, nu: int, seed: int = 0) -> TransferMatrixModel:
    """bench/run.py's numeric builder (not imported: bench/run.py silences warnings when imported)."""
    s, rng = sp.Symbol("s"), random.Random(seed)
    return TransferMatrixModel([[sp.Integer(rng.randint(1, 9)) / (s + rng.randint(1, 40)) for _ in range(nu)]
                                for _ in range(ny)])


def symbolic_model(ny: int, nu: int) -> TransferMatrixModel:
    """bench/run.py's symbolic builder: K, T per entry."""
    names = [f"{c}{i}{j}" for c in "KT" for i in range(1, ny + 1) for j in range(1, nu + 1)]
    G = [[f"K{i}{j}/(T{i}{j}*s + 1)" for j in range(1, nu + 1)] for i in range(1, ny + 1)]
    return TransferMatrixModel.from_strings(G, positive=names)


@pytest.fixture
def fake_clock(monkeypatch):
    """A clock that advances 1.5 s at every reading."""
    ticks = itertools.count()
    monkeypatch.setattr(progress_mod, "clock", lambda: 1.5 * next(ticks))


class FakeTqdm:
    """Records the keywords tqdm is called with and yields the items."""

    calls: list = []

    def __init__(self, items, **kw):
        FakeTqdm.calls.append(kw)
        self.items = items

    def __iter__(self):
        return iter(self.items)


@pytest.fixture
def watched(monkeypatch):
    """As if stderr were a terminal: progress.interactive() true, tqdm replaced by FakeTqdm."""
    import tqdm.auto

    FakeTqdm.calls = []
    monkeypatch.setattr(progress_mod, "interactive", lambda: True)
    monkeypatch.setattr(tqdm.auto, "tqdm", FakeTqdm)
    return FakeTqdm.calls


def test_lines_every_item_with_the_time_left_from_the_items_done(fake_clock):
    out = io.StringIO()
    assert list(progress(range(3), 3, "design", "residual", show=True, stream=out, every=1)) == [0, 1, 2]
    assert out.getvalue().splitlines() == ["design: 1/3 residuals, 1.5 s, about 3 s left",
                                           "design: 2/3 residuals, 3.0 s, about 2 s left",
                                           "design: 3/3 residuals, 4.5 s, about 0 s left"]


def test_time_left_at_the_slowest_item_where_items_differ(monkeypatch):
    """Residuals of a symbolic design differ (3x2 K, T per entry: 0.8 s for a sensor fault's, 5 minutes for an
    actuator fault's): after a slow one the time left is counted at its time, not at the mean."""
    readings = iter([0.0, 1.0, 2.0, 302.0, 602.0])
    monkeypatch.setattr(progress_mod, "clock", lambda: next(readings))
    out = io.StringIO()
    list(progress(range(4), 4, "design", "residual", show=True, stream=out, every=1))
    assert out.getvalue().splitlines() == ["design: 1/4 residuals, 1.0 s, about 3 s left",
                                           "design: 2/4 residuals, 2.0 s, about 2 s left",
                                           "design: 3/4 residuals, 302.0 s, about 5 min left",
                                           "design: 4/4 residuals, 602.0 s, about 0 s left"]


def test_time_left_in_minutes_and_hours():
    assert [_duration(x) for x in (0.4, 99, 100, 5999, 6000, 36000)] == ["0 s", "99 s", "2 min", "100 min", "1.7 h",
                                                                          "10.0 h"]


def test_design_asked_prints_a_line_per_residual_with_the_time_left(fake_clock, capsys):
    d = design_structured_residuals(TransferMatrixModel.from_file(SERVO), progress=True)
    assert d.verify()
    assert capsys.readouterr().err.splitlines() == ["design: 1/3 residuals, 1.5 s, about 3 s left",
                                                    "design: 2/3 residuals, 3.0 s, about 2 s left",
                                                    "design: 3/3 residuals, 4.5 s, about 0 s left"]


def test_watched_design_of_few_residuals_gets_a_bar_after_the_delay(watched, capsys):
    """A design of any number of residuals (here three) has a bar where someone watches, shown
    once it has run PROGRESS_DELAY_S (tqdm's delay), and from the start when asked."""
    m = TransferMatrixModel.from_file(SERVO)
    design_structured_residuals(m)
    assert watched == [dict(total=3, desc="design", unit="residual", leave=False, delay=PROGRESS_DELAY_S)]
    assert PROGRESS_DELAY_S == 2.0
    design_structured_residuals(m, progress=True)
    assert watched[1]["delay"] == 0.0
    design_structured_residuals(m, progress=False)
    assert len(watched) == 2 and capsys.readouterr().err == ""


def test_a_design_of_minutes_says_so_first(monkeypatch, watched, capsys):
    """The calibration scaled up 10^7 times: the servo's estimate is minutes, and one line says so, on what it is
    based, before the bar."""
    m = TransferMatrixModel.from_file(SERVO)
    seconds, basis = estimate_design_seconds(m)
    assert basis == "2 outputs, 1 input, 3 residuals, 4 symbolic parameters, entry degree 1" and seconds < 1
    monkeypatch.setattr(design_mod, "_COST_SCALE", design_mod._COST_SCALE * 1e7)
    monkeypatch.setattr(design_mod, "_COST_BASE", design_mod._COST_BASE * 1e7)
    big, _ = estimate_design_seconds(m)
    assert big == pytest.approx(seconds * 1e7) and big >= ESTIMATE_NOTE_S
    design_structured_residuals(m)
    assert capsys.readouterr().err == (f"design: 3 residuals, estimated about {_duration(big)} (from the model's "
                                       f"size: {basis})\n")
    assert len(watched) == 1


def test_no_estimate_line_in_a_log_unless_asked(monkeypatch, capsys):
    monkeypatch.setattr(design_mod, "_COST_SCALE", design_mod._COST_SCALE * 1e7)
    m = TransferMatrixModel.from_file(SERVO)
    design_structured_residuals(m)
    assert capsys.readouterr().err == ""
    design_structured_residuals(m, progress=True)
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("design: 3 residuals, estimated about ") and err[-1].startswith("design: 3/3 residuals")


def test_estimate_on_the_bench_builders():
    """The calibration models (measured on this project's 2-core machine): seconds for the 10x5 numeric model (2.0 s) and the 40x1
    one (11 s), under a second for the small ones and the symbolic 3x2 (0.31 s), tens of seconds for the symbolic
    6x3 (22 s), and minutes for a symbolic 8x4 (64 parameters): the one-line estimate is printed there only."""
    est = {name: estimate_design_seconds(m)[0] for name, m in [
        ("2x1", numeric_model(2, 1)), ("10x5", numeric_model(10, 5)), ("40x1", numeric_model(40, 1)),
        ("sym2x1", symbolic_model(2, 1)), ("sym3x2", symbolic_model(3, 2)), ("sym6x3", symbolic_model(6, 3)),
        ("sym8x4", symbolic_model(8, 4))]}
    assert est["2x1"] < 0.1 and est["sym2x1"] < 0.1 and est["sym3x2"] < 1
    assert 0.7 < est["10x5"] < 6 and 4 < est["40x1"] < 30
    assert 8 < est["sym6x3"] < ESTIMATE_NOTE_S < est["sym8x4"]
    s = sp.Symbol("s")
    first = TransferMatrixModel([[1 / (s + 1)], [2 / (s + 3)]])
    second = TransferMatrixModel([[1 / (s + 1) ** 2], [2 / ((s + 3) * (s + 4))]])
    (t1, _), (t2, basis) = estimate_design_seconds(first), estimate_design_seconds(second)
    c = 3 * design_mod._COST_SCALE * 2 ** design_mod._COST_OUTPUTS
    assert basis.endswith("entry degree 2") and t2 - t1 == pytest.approx(c * (2 ** design_mod._COST_DEGREE - 1))
    assert estimate_design_seconds(numeric_model(3, 2), residuals=10)[1].endswith("10 residuals, 0 symbolic "
                                                                                   "parameters, entry degree 1")


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "3"])
def test_estimate_refuses_a_bad_count_of_residuals(bad):
    with pytest.raises(DesignError, match="residuals must be a positive integer"):
        estimate_design_seconds(numeric_model(2, 1), residuals=bad)
    with pytest.raises(DesignError, match="model must be a TransferMatrixModel, got list"):
        estimate_design_seconds([[1]])


def test_one_progress_bar_for_work_counted_in_chunks(fake_clock, monkeypatch):
    """progress.progress_bar (the campaign's bar): progress's lines, counted by update(n); tqdm where watched; off in
    a log unless asked."""
    import tqdm.auto

    out = io.StringIO()
    bar = progress_mod.progress_bar(10, "campaign runs", "run", show=True, stream=out)
    bar.update(2)
    bar.update(8)
    bar.close()
    assert out.getvalue().splitlines() == ["campaign runs: 2/10 runs, 1.5 s, about 6 s left",
                                           "campaign runs: 10/10 runs, 3.0 s, about 0 s left"]
    monkeypatch.setattr(progress_mod, "interactive", lambda: False)
    bar = progress_mod.progress_bar(4, "campaign runs", "run")
    bar.update(4)
    calls = []
    monkeypatch.setattr(progress_mod, "interactive", lambda: True)
    monkeypatch.setattr(tqdm.auto, "tqdm", lambda **kw: calls.append(kw))
    progress_mod.progress_bar(4, "campaign runs", "run", show=True, leave=True)
    assert calls == [dict(total=4, desc="campaign runs", unit="run", leave=True)]
