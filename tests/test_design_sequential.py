"""``fdi-symbolic design MODEL --uncertainty``: the smallest step the sequential (cusum) test detects at the stated
false-alarm rate, checked against an independent computation from the cusum evaluation of the model's monitors."""

from __future__ import annotations

import pytest

from fdi_symbolic import TransferMatrixModel
from fdi_symbolic.cli import _sequential_smallest_faults, _worst_over_input_ranges, main
from fdi_symbolic.modelerror import steady_state_error_bound
from fdi_symbolic.robust import model_monitors
from fdi_symbolic.sequential import cusum_arl


def _tables(out: str) -> tuple[dict, dict]:
    lines = out.splitlines()
    model_error = {}
    for line in lines[lines.index(next(x for x in lines if x.startswith("residual"))) + 1:]:
        if not line.strip():
            break
        name, *vals = line.split()
        model_error[name] = float(vals[2])
    start = lines.index(next(x for x in lines if x.startswith("smallest step fault the sequential test")))
    seq = {}
    for line in lines[start + 2:]:
        if line.startswith("("):
            break
        f, r, size, delay, d2, rb, box, box2 = line.split()
        seq[f] = (r, float(size), float(delay), float(d2), rb, float(box), float(box2))
    return model_error, seq


def test_three_tank_sequential_sizes_and_delays_match_the_cusum_test(capsys):
    assert main(["design", "models/three_tank.toml", "--uncertainty"]) == 0
    out = capsys.readouterr().out
    J, seq = _tables(out)
    assert set(seq) == {"f_h1", "f_h2", "f_h3", "f_q1", "f_q2"}
    assert "Gaussian white sensor noise" in out and "a step fault" in out
    m = TransferMatrixModel.from_file("models/three_tank.toml")
    mons = model_monitors(m, evaluations=["cusum"])           # the cusum evaluation at 0.1 per hour per monitor
    test, design = mons.sequential, mons.design
    bound = _worst_over_input_ranges(design, steady_state_error_bound)[0]
    assert [float(f"{v:.4g}") for v in bound] == list(J.values())          # the model error column printed
    full = _sequential_smallest_faults(design, mons.filter, bound, 0.1)
    names = list(mons.filter.residuals)
    dc = design.fault_gains()[0]
    for f, (r, size, delay, d2, rb, box, box2) in seq.items():
        row = full[f]
        assert (row["residual"], row["box_residual"]) == (r, rb)
        assert [float(f"{row[k]:.4g}") for k in ("size", "delay", "delay_2x", "box_size", "box_delay_2x")] == \
            [size, delay, d2, box, box2]
        j = list(design.faults).index(f)
        for res, kind in ((r, "nominal"), (rb, "box")):
            i = names.index(res)
            g, k, h = abs(float(test.gain[i])), float(test.k[i]), float(test.h[i])
            D = g * bound[i]              # a constant model error through the settled whitening filter
            a = row["size" if kind == "nominal" else "box_size"] * dc[i, j]       # its residual step
            # a plant in the box adds at most |gain| J of whitened model error against the fault
            worst = g * bound[i] if kind == "box" else 0.0
            # the size is where the statistic's increments turn positive beyond the drift
            assert a * g - worst - D == pytest.approx(k, abs=1e-9 * D), (f, kind)
            if kind == "nominal":
                assert row["delay"] == pytest.approx(cusum_arl(k, h, mu=a * g - D) * test.Ts, rel=1e-5)
                assert row["delay_2x"] == pytest.approx(cusum_arl(k, h, mu=2 * a * g - D) * test.Ts, rel=1e-5)
            else:
                assert row["box_delay_2x"] == pytest.approx(cusum_arl(k, h, mu=2 * a * g - worst - D) * test.Ts,
                                                            rel=1e-5)
        assert box > size and delay > d2
    # against the monitor itself, on the nominal plant at constant inputs: an h3 offset of half the printed size is
    # never detected, one of twice the size always, within a few times the stated mean delay
    import numpy as np

    from fdi_symbolic.injection import SensorOffset
    from fdi_symbolic.plant import simulate_model

    mon = mons.monitor("cusum")
    size, d2 = seq["f_h3"][1], seq["f_h3"][3]
    U = np.full((int(2400 / m.sample_time), 2), 0.05)
    for seed in range(3):
        for factor, found in ((0.5, False), (2.0, True)):
            rec = simulate_model(m, U, m.sample_time, (SensorOffset("h3", factor * size, 1200.0),), m.noise, None,
                                 seed, None)
            res = mon.run(rec)
            assert res.false_alarm_count == 0 and (res.detection_time is not None) == found, (seed, factor)
            if found:
                assert res.detection_time < 4 * d2 and "f_h3" in res.isolated.split("|")
