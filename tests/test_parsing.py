"""The whitelist parser (``fdi_symbolic.parsing``): accepted grammar, refused text (never evaluated) and bounded
work on hostile text.
"""

from __future__ import annotations

import os
import time

import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fdi_symbolic.errors import ParseError
from fdi_symbolic.parsing import MAX_BITS, MAX_DEGREE, MAX_TERMS, is_identifier, parse_rational


def test_parses_rational_grammar():
    table = {}
    e = parse_rational("-K1*(s^2 + 2**1*s)/(T1*s + 1)^2 + 1e-3", "s", table)
    s, K1, T1 = table["s"], table["K1"], table["T1"]
    assert sp.simplify(e - (-K1 * (s**2 + 2 * s) / (T1 * s + 1) ** 2 + sp.Rational(1, 1000))) == 0
    assert K1.is_real and not s.is_real


def test_numbers_are_exact_rationals():
    assert parse_rational("0.1") == sp.Rational(1, 10)
    assert parse_rational("2.5e2") == 250


def test_power_binds_tighter_than_unary_minus():
    s = sp.Symbol("s")
    assert parse_rational("-s^2", "s", {"s": s}) == -(s**2)
    assert parse_rational("s^-1", "s", {"s": s}) == 1 / s


@pytest.mark.parametrize(
    "text, match",
    [
        ("exp(-s)", "function call 'exp'"),
        ("sqrt(s)", "function call 'sqrt'"),
        ("s^0.5", "not an integer constant"),
        ("s^K", "not an integer constant"),
        ("s^100", "exceeds the limit"),
        ("2s", "missing operator"),
        ("(s + 1", "unbalanced parenthesis"),
        ("s + 1)", "unexpected"),
        ("1/0", "division by zero"),
        ("", "empty expression"),
        ("s +", "unexpected end"),
        ("s @ 2", "unexpected character '@'"),
        ("__import__('os').system('echo pwned')", "unexpected character"),
        ("__import__(os)", "function call '__import__'"),
        ("lambda: 1", "unexpected character ':'"),
        ("s.real", "unexpected character '.'|missing operator"),
        ("_hidden*s", "not allowed"),
        ("(" * 100 + "s" + ")" * 100, "nested deeper"),
    ],
)
def test_bad_text_is_refused(text, match):
    with pytest.raises(ParseError, match=match):
        parse_rational(text)


def test_injection_is_not_executed(tmp_path):
    marker = tmp_path / "pwned"
    text = f"__import__('os').system('touch {marker}')"
    with pytest.raises(ParseError):
        parse_rational(text)
    assert not marker.exists()
    assert not os.path.exists(marker)


def test_unknown_names_refused_when_declared_only():
    with pytest.raises(ParseError, match="unknown name 'K3'"):
        parse_rational("K3/(s+1)", "s", {"K1": sp.Symbol("K1")}, allow_new=False)


def test_non_string_and_too_long():
    with pytest.raises(ParseError, match="expected a string"):
        parse_rational(3)  # type: ignore[arg-type]
    with pytest.raises(ParseError, match="longer than"):
        parse_rational("s+" * 6000 + "1")


@pytest.mark.parametrize("name, ok", [("K1", True), ("T_2", True), ("2x", False), ("_a", False), ("a-b", False), ("", False)])
def test_is_identifier(name, ok):
    assert is_identifier(name) is ok


@pytest.mark.parametrize("text, match", [
    ("((((2^64)^64)^64)^64)^64", "bits"),
    ("1/(((s+1)^64)^64)^64", "degree"),
    ("(s+1)^64*(s+2)^64", "degree"),
    ("1e99999999", "too large"),
    ("1e-99999999/(s+1)", "too large"),
    ("1" + "0" * 800, "too large"),
    ("1e" + "9" * 5000, "too large"),
    ("(a+b+c+d+s)^60", "terms"),
    ("(" * 70 + "s" + ")" * 70, "nested deeper"),
    ("-" * 200 + "s", "nested deeper"),
    ("2^" * 200 + "2", "nested deeper"),
    ("s" * 10_001, "longer than the limit"),
])
def test_parser_limits(text, match):
    t = time.perf_counter()
    with pytest.raises(ParseError, match=match):
        parse_rational(text)
    assert time.perf_counter() - t < 2.0


def test_parser_limits_leave_real_models_alone():
    # a 12th-order entry with four parameters, well inside every limit
    parse_rational("K*(s+1)^6/((T1*s+1)^6*(T2*s+1)^6)")
    parse_rational("(s+1)^64/(s+2)^36")
    assert MAX_DEGREE >= 64 and MAX_TERMS >= 1000 and MAX_BITS >= 1000


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.text(alphabet="s()+-*/^.0123456789eKT ", max_size=60))
def test_parser_fuzz_is_bounded(text):
    """Any short string over the grammar's alphabet parses or raises ParseError, quickly."""
    t = time.perf_counter()
    try:
        parse_rational(text)
    except ParseError:
        pass
    assert time.perf_counter() - t < 2.0
