"""The servo record's CSV files (``fdi_symbolic.servo.plant``'s ``Record``): refused CSV text and the round trip."""

from __future__ import annotations

import numpy as np
import pytest

from fdi_symbolic.errors import SimulationError
from fdi_symbolic.servo import Record, simulate


@pytest.mark.parametrize("text, match", [
    (b"\xff\xfe garbage", "UTF-8"),
    (b"t,u,y_encoder,y_tacho,reference,fault_label\n0.0,0,0,0\n", "missing"),
    (b"t,u,y_encoder,y_tacho,reference,fault_label\n0.0,0,0,0,0,no fault,extra\n", "6 fields"),
    (b"t,u,y_encoder,y_tacho,reference,fault_label\nnan,0,0,0,0,no fault\n", "time"),
    (b"t,u,y_encoder,y_tacho,reference,fault_label\n0.001,0,0,0,0,no fault\n0.0,0,0,0,0,no fault\n", "increasing"),
    (b"t,u,y_encoder,y_tacho,reference,fault_label\n0.0,x,0,0,0,no fault\n", "non-numeric"),
    (b"t,u\n", "header"),
    (b"", "header"),
])
def test_bad_csv_records(tmp_path, text, match):
    p = tmp_path / "rec.csv"
    p.write_bytes(text)
    with pytest.raises(SimulationError, match=match):
        Record.from_csv(p)



def test_csv_round_trip(tmp_path):
    rec = simulate(duration=0.5)
    back = Record.from_csv(rec.to_csv(tmp_path / "r.csv"))
    assert np.array_equal(back.y_tacho, rec.y_tacho) and back.Ts == pytest.approx(rec.Ts)
