"""Round-off cleaning of float transfer functions (``fdi_symbolic.roundoff``)."""

from __future__ import annotations

import numpy as np
import pytest


def test_roundoff_cleaning_cancels_near_pole_zero_pairs():
    from fdi_symbolic.errors import ModelError
    from fdi_symbolic.roundoff import clean_transfer_matrix, mcmillan_degree

    # (s + 1.0000000001)(s + 3) / ((s + 1)(s + 2)(s + 3)): both pairs cancel, 1/(s + 2) is left
    num, den = np.poly([-1.0000000001, -3.0]), np.poly([-1.0, -2.0, -3.0])
    n, d, changed = clean_transfer_matrix([[(num, den)]])[0][0]
    assert (n, d, changed) == ([1], [1, 2], True)
    n, d, changed = clean_transfer_matrix([[(np.array([1.0, 1.1]), np.array([1.0, 3.0, 2.0]))]])[0][0]
    assert not changed and d == [1, 3, 2]              # a zero at -1.1 is not a pole at -1
    assert mcmillan_degree([[(num, den)]]) == 1
    with pytest.raises(ModelError, match="tol must be"):
        clean_transfer_matrix([[(num, den)]], tol=0.5)
