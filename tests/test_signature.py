"""FaultSignature: isolability verdicts, queries and validation."""

import numpy as np
import pytest

from fdi_symbolic import FaultSignature, SignatureError


def test_distance_and_detectability():
    sig = FaultSignature([[1, 0, 0], [0, 1, 0]], ["f1", "f2", "f3"])
    assert sig.is_detectable("f1") and not sig.is_detectable("f3")
    assert sig.indistinguishable_pairs() == [("no fault", "f3")]
    assert sig.isolability() == "none"
    assert sig.distance("f1", "f2") == 2
    assert sig.diagnose([0, 0]) == "no fault|f3"
    assert sig.diagnose([1, 1]) == "more than one fault: {f1, f2}"      # f1 and f2 together, no single fault


def test_numpy_and_bool_input():
    sig = FaultSignature(np.array([[True, False], [False, True], [True, True]]), ["a", "b"])
    assert sig.matrix.dtype == np.int8
    assert sig.isolability() == "strong"   # a=101, b=011, none=000: pairwise distance 2


def test_table_text_and_html():
    sig = FaultSignature([[0, 1], [1, 1]], ["f_a", "f_b"], ["ra", "rb"])
    lines = sig.table().splitlines()
    assert lines[0].split() == ["no", "fault", "f_a", "f_b"]
    assert lines[2].split() == ["rb", "0", "1", "1"]
    html = sig._repr_html_()
    assert "<table>" in html and "weak" in html
    assert "isolability: weak" in str(sig)
    assert sig.to_dict()["min_distance"] == 1
    assert sig == FaultSignature([[0, 1], [1, 1]], ["f_a", "f_b"], ["ra", "rb"])


@pytest.mark.parametrize(
    "args, match",
    [
        (([[0, 2]], ["a", "b"]), "must be 0 or 1"),
        (([[0, 0.5]], ["a", "b"]), "must be 0 or 1"),
        (([[0, 1]], ["a"]), "1 fault names for 2 columns"),
        (([[0, 1]], ["a", "a"]), "not unique"),
        (([[0, 1]], ["a", "b"], ["r1", "r2"]), "2 residual names for 1 rows"),
        (([], ["a"]), "non-empty"),
        (([1, 0], ["a", "b"]), "2-D"),
        (([[0, 1]], ["a", "no fault"]), "not a valid name"),
    ],
)
def test_bad_signatures(args, match):
    with pytest.raises(SignatureError, match=match):
        FaultSignature(*args)


def test_unknown_fault_and_wrong_flag_count():
    sig = FaultSignature([[0, 1]], ["a", "b"])
    with pytest.raises(SignatureError, match="unknown fault 'c'"):
        sig.is_detectable("c")
    with pytest.raises(SignatureError, match="2 flags for 1 residuals"):
        sig.diagnose([1, 0])
