"""Achievable structures (``fdi_symbolic.structures``; FDITools' fdigenspec) and the choice of a structure
(fdisspec), exactly.

Reference: Varga, *Solving Fault Diagnosis Problems* (Springer, 2017), section 5.4 (fdigenspec: the achievable
specifications are the patterns of the faults seen by residuals blind to each fault subset) and Example 5.10
(triplex sensors: pairwise differences, static, give strong isolability).
"""

from __future__ import annotations

import itertools
import time
import warnings

import pytest
import sympy as sp

from fdi_symbolic import TransferMatrixModel, design_structured_residuals
from fdi_symbolic.errors import DesignError, StructureWarning
from fdi_symbolic.structures import achievable_structures, choose_structure


def test_servo_rows_are_the_papers_table_5_and_the_full_row():
    t = achievable_structures(TransferMatrixModel.from_file("models/servo.toml"))
    assert t.faults == ("f_y1", "f_y2", "f_u")
    assert t.matrix() == [[0, 1, 1], [1, 0, 1], [1, 1, 0], [1, 1, 1]]
    assert [r.count for r in t.rows] == [1, 1, 1, 2] and [r.least_order for r in t.rows] == [1, 1, 1, 1]
    assert t.rows[2].blind == frozenset({"f_u"})


def test_triplex_sensors_varga_example_5_10():
    """Gu = [1;1;1] g, Gd = [1;1;1] gd, sensor faults only: residuals blind to d compare the sensors pairwise
    (order 0), and y1 + y2 - 2 y3 sees all three (two independent residuals blind to d); no residual blind to d
    sees one sensor alone."""
    m = TransferMatrixModel.from_strings([["K/(T*s+1)"]] * 3, Gd=[["1/(s+2)"]] * 3, positive=["K", "T"])
    t = achievable_structures(m, faults=["f_y1", "f_y2", "f_y3"])
    assert t.matrix() == [[0, 1, 1], [1, 0, 1], [1, 1, 0], [1, 1, 1]]
    assert [r.count for r in t.rows] == [1, 1, 1, 2] and all(r.least_order == 0 for r in t.rows)
    assert choose_structure(m, "strong", faults=["f_y1", "f_y2", "f_y3"]) == [[0, 1, 1], [1, 0, 1], [1, 1, 0]]


def test_every_row_is_realized_by_a_design_with_that_order():
    """Each achievable row, designed as a structure of one residual, has exactly that signature and the least
    order reported; a row that is not in the table is refused by the design."""
    m = TransferMatrixModel.from_strings([["1/(s+1)"], ["2/(s+3)"], ["1/((s+1)*(s+2))"]])
    t = achievable_structures(m)
    patterns = set(map(tuple, t.matrix()))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", StructureWarning)
        for r in t.rows:
            d = design_structured_residuals(m, structure=[list(r.pattern)], poles=-4)
            assert tuple(d.signature.matrix[0]) == r.pattern and d.orders[0] == r.least_order and d.verify()
        for p in itertools.product((0, 1), repeat=len(t.faults)):
            if any(p) and p not in patterns:
                with pytest.raises(DesignError):
                    design_structured_residuals(m, structure=[list(p)], poles=-4)


def test_design_with_structure_strong_uses_the_chosen_rows():
    m = TransferMatrixModel.from_file("models/servo.toml")
    d = design_structured_residuals(m, structure="strong")
    assert d.signature.isolability() == "strong" and d.signature.matrix.tolist() == [[0, 1, 1], [1, 0, 1], [1, 1, 0]]
    weak = design_structured_residuals(m, structure="weak")
    assert weak.signature.isolability() in ("weak", "strong") and len(weak.residuals) == 2
    with pytest.raises(DesignError, match="structure must be 'strong', 'weak'.*got 'best'"):
        design_structured_residuals(m, structure="best")


def test_unachievable_isolability_is_explained():
    g = [["1/(s+1)"], ["1/(s+2)"]]
    m = TransferMatrixModel.from_strings(g, Gd=[["1/(s+3)"], ["0"]])
    with pytest.raises(DesignError, match="no structure of at most 8 achievable rows gives strong"):
        choose_structure(m, "strong")
    with pytest.raises(DesignError, match="isolability must be 'weak' or 'strong'"):
        choose_structure(m, "full")


def test_eight_faults_four_outputs_in_seconds():
    """All 255 patterns of an 8-fault, 4-output model with process faults: by ranks, not one design per pattern
    (measured against that baseline in make bench)."""
    G = [["1/(s+1)", "1/(s+2)"], ["2/(s+3)", "1/(s+1)"], ["1/(s+2)", "3/(s+4)"], ["1/(s+5)", "1/(s+3)"]]
    m = TransferMatrixModel.from_strings(G)
    s = m.s
    faults = {f: f for f in ("f_y1", "f_y2", "f_y3", "f_y4", "f_u1", "f_u2")}
    faults.update({"leak": [1 / (s + 1), 1, 0, 0], "clog": [0, 0, 1 / (s + 2), 1]})
    t0 = time.perf_counter()
    t = achievable_structures(m, faults=faults)
    assert time.perf_counter() - t0 < 30                 # generous here; the 5 s target is measured by make bench
    assert len(t.rows) > 8 and all(1 <= r.count <= 4 for r in t.rows)


def test_cli_structures(capsys):
    from fdi_symbolic.cli import main

    assert main(["structures", "models/servo.toml"]) == 0
    out = capsys.readouterr().out
    assert "f_y1 f_y2 f_u   residuals  least order" in out
    assert "smallest structure with strong isolability (3 residuals): 0 1 1; 1 0 1; 1 1 0" in out
    assert "smallest structure with weak isolability (2 residuals)" in out


def test_bad_arguments():
    with pytest.raises(DesignError, match="model must be a TransferMatrixModel"):
        achievable_structures("servo")
    m = TransferMatrixModel.from_file("models/servo.toml")
    with pytest.raises(DesignError, match="max_rows must be a positive integer"):
        choose_structure(m, max_rows=0)
    big = TransferMatrixModel.from_strings([[f"1/(s+{k})"] for k in range(1, 18)])
    with pytest.raises(DesignError, match="at most 16 are enumerated"):
        achievable_structures(big)
    _ = sp


def _brute_force_choice(patterns, costs, isolability, max_rows):
    """The reference: every combination of rows by size, in lexicographic order, the least total order first."""
    import itertools

    from fdi_symbolic.signature import FaultSignature

    need = {"weak": ("weak", "strong"), "strong": ("strong",)}[isolability]
    names = [f"f{i}" for i in range(len(patterns[0]))]
    for k in range(1, min(max_rows, len(patterns)) + 1):
        best = None
        for combo in itertools.combinations(range(len(patterns)), k):
            M = [list(patterns[i]) for i in combo]
            if FaultSignature(M, names, [f"r{j}" for j in range(k)]).isolability() in need:
                cost = sum(costs[i] for i in combo)
                if best is None or cost < best[0]:
                    best = (cost, combo)
        if best is not None:
            return best[1]
    return None


def test_the_structure_choice_equals_the_exhaustive_search_on_random_tables():
    """choose_structure's integer programs give the exhaustive search's answer (smallest set, least total order,
    lexicographically first among equals) on 300 random tables of achievable rows, feasible or not."""
    import random

    from fdi_symbolic.structures import _smallest_cover

    rng = random.Random(5)
    hits = 0
    for _ in range(300):
        nf, n = rng.randint(2, 5), rng.randint(1, 9)
        patterns = list({tuple(rng.randint(0, 1) for _ in range(nf)) for _ in range(n)} - {(0,) * nf})
        if not patterns:
            continue
        costs = [rng.randint(0, 3) for _ in patterns]
        for iso, times in (("weak", 1), ("strong", 2)):
            max_rows = rng.randint(1, 6)
            ref = _brute_force_choice(patterns, costs, iso, max_rows)
            assert _smallest_cover(patterns, costs, times, max_rows) == ref, (patterns, costs, iso, max_rows)
            hits += ref is not None
    assert hits > 100


def test_nine_faults_and_169_rows_are_chosen_from_without_enumeration():
    """Nine faults and 169 achievable rows (C(169, 5) = 1.1e9 combinations, what the wind turbine has): the strong
    and weak structures come from the integer programs, with strong isolability in 5 rows and weak in 4 (the fewest:
    10 columns need 2^(k-1) >= 10 codewords of distance 2, and 2^k >= 10 of distance 1)."""
    import random

    from fdi_symbolic.signature import FaultSignature
    from fdi_symbolic.structures import AchievableRow, StructureTable

    rng = random.Random(3)
    faults = tuple(f"f{i}" for i in range(9))
    pats = sorted({tuple(rng.randint(0, 1) for _ in range(9)) for _ in range(400)} - {(0,) * 9})[:169]
    table = StructureTable(faults, tuple(AchievableRow(p, frozenset(), 1, rng.randint(1, 3)) for p in pats))
    for iso, size in (("strong", 5), ("weak", 4)):
        M = choose_structure(None, iso, table=table)
        assert len(M) == size
        assert FaultSignature(M, list(faults), [f"r{i}" for i in range(size)]).isolability() in (
            ("strong",) if iso == "strong" else ("weak", "strong"))
