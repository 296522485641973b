"""``fdi-symbolic compare MODEL.toml --hours H``: fault-free hours on the nominal plant and on plants in the declared
box, the false-alarm rate per hour with its exact Poisson interval, the stated rate and the verdict on it."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from fdi_symbolic.campaign import CampaignResult, _summarize, false_alarm_rates, rate_verdict
from fdi_symbolic.cli import _report_rates, main

COLUMNS = ["scheme", "evaluation", "plant", "false_alarms", "hours", "rate_per_hour", "ci_low", "ci_high",
           "stated_per_hour", "verdict"]


@pytest.mark.parametrize("k, hours, stated, verdict", [
    (10, 100.0, 0.1, "confirmed"),                  # Garwood: [0.0480, 0.1839] per hour holds 0.1
    (0, 100.0, 0.1, "below (conservative)"),        # [0, 0.0369]
    (30, 100.0, 0.1, "ABOVE the stated rate"),      # [0.2024, 0.4283]
    (4, 100.0, 0.1, "confirmed"),                   # [0.0109, 0.1024]: just holds 0.1
    (3, 100.0, 0.1, "below (conservative)"),        # [0.0062, 0.0877]
    (17, 100.0, 0.1, "confirmed"),                  # [0.0990, 0.2722]: just holds 0.1
    (18, 100.0, 0.1, "ABOVE the stated rate"),      # [0.1067, 0.2845]
    (0, 100.0, None, ""),                           # nothing stated
])
def test_verdict_on_exact_poisson_intervals(k, hours, stated, verdict):
    assert rate_verdict(k, hours, stated) == verdict


def test_poisson_interval_numbers():
    """The interval false_alarm_rates gives, grouped by scenario too, against Garwood's published numbers (10 events,
    95 %: [4.7954, 18.3904]; 0 events: [0, 3.6889])."""
    rows = ([dict(scenario="a", run=r, seed=r, truth="no fault", size=None, scheme="s", evaluation="cusum", error="",
                  fault_free_s=3600.0, false_alarms=1 if r < 10 else 0, isolated="no fault") for r in range(100)]
            + [dict(scenario="b", run=r, seed=r, truth="no fault", size=None, scheme="s", evaluation="cusum", error="",
                    fault_free_s=3600.0, false_alarms=0, isolated="no fault") for r in range(100)])
    res = CampaignResult(*_summarize(rows, 3600.0))
    out = false_alarm_rates(res, by=("scheme", "evaluation", "scenario"), stated=lambda row: 0.1).set_index("scenario")
    assert out.loc["a", "ci_low"] == pytest.approx(0.047954, rel=1e-4)
    assert out.loc["a", "ci_high"] == pytest.approx(0.183904, rel=1e-4)
    assert out.loc["b", "ci_high"] == pytest.approx(0.036889, rel=1e-4) and out.loc["b", "ci_low"] == 0.0
    assert out["verdict"].tolist() == ["confirmed", "below (conservative)"]


def test_a_rate_above_the_stated_one_is_exit_status_1(tmp_path, capsys):
    rows = [dict(scenario="no_fault", run=r, seed=r, truth="no fault", size=None, scheme="structured-residuals",
                 evaluation="cusum", error="", fault_free_s=3600.0, false_alarms=3 if r < 10 else 0,
                 isolated="no fault") for r in range(100)]
    res = CampaignResult(*_summarize(rows, 3600.0))
    res.runs["plant"] = "box"
    rates = false_alarm_rates(res, by=("scheme", "evaluation", "plant"), stated=lambda row: 0.1)
    assert _report_rates(rates, res, tmp_path) == 1
    captured = capsys.readouterr()
    assert "ABOVE the stated rate" in captured.out
    assert captured.err.count("\n") == 1 and "structured-residuals cusum on the box plant (30 in 100.0 h" in captured.err


def _rates(tmp_path, argv):
    status = main(["compare", *argv, "--no-progress", "--out", str(tmp_path)])
    return status, pd.read_csv(tmp_path / "false_alarms.csv", keep_default_na=False, na_values=[""])


def test_three_tank_hours_on_nominal_and_box_plants(tmp_path, capsys):
    status, df = _rates(tmp_path, ["models/three_tank.toml", "--hours", "0.2", "--evaluations", "fixed,cusum"])
    out = capsys.readouterr().out
    assert status == 0
    assert list(df.columns) == COLUMNS
    assert set(zip(df.evaluation, df.plant)) == {(e, p) for e in ("fixed", "cusum") for p in ("nominal", "box")}
    # one run of 2400 s per plant kind, 2280 s after the 120 s mask
    assert df["hours"].tolist() == pytest.approx([2280.0 / 3600.0] * 4)
    cusum = df[df.evaluation == "cusum"]
    assert (cusum["stated_per_hour"] == 0.1).all() and set(cusum["verdict"]) <= {"confirmed", "below (conservative)"}
    fixed = df[df.evaluation == "fixed"]
    assert fixed["stated_per_hour"].isna().all() and fixed["verdict"].isna().all()
    assert "1 on the nominal plant and 1 on plants in the declared box" in out
    runs = pd.read_csv(tmp_path / "false_alarm_runs.csv")
    assert set(runs["scenario"]) == {"no_fault", "no_fault_box"} and (runs["error"].isna()).all()


def test_vehicle_hours_on_the_box_alone(tmp_path, capsys):
    status, df = _rates(tmp_path, ["models/vehicle.toml", "--hours", "0.02", "--plants", "box", "--evaluations",
                                   "adaptive"])
    assert status == 0, capsys.readouterr().err
    assert df[["evaluation", "plant"]].values.tolist() == [["adaptive", "box"]]
    r = df.iloc[0]
    assert r["hours"] == pytest.approx(2 * 38.0 / 3600.0) and r["stated_per_hour"] == 0.1
    if r["false_alarms"] == 0:
        assert r["ci_low"] == 0.0 and r["ci_high"] == pytest.approx(3.6889 / r["hours"], rel=1e-4)


@pytest.mark.parametrize("argv, expect", [
    (["models/three_tank.toml", "--hours", "1e6"],
     "--hours 1e+06 needs 1578948 runs of 2400 s, above the limit of 1000000 runs per campaign"),
    (["models/three_tank.toml", "--hours", "1", "--plants", "bxo"], "argument --plants: invalid choice: 'bxo'"),
    (["models/three_tank.toml", "--plants", "box"], "--plants box takes --hours"),
    (["--plants", "nominal"], "--plants nominal takes --hours"),
    (["--nuisance", "4"], "--nuisance is an option of a model file's campaign"),
    (["models/vehicle.toml", "--nuisance", "0"], "--nuisance"),
])
def test_hours_refusals_are_one_line(tmp_path, capsys, argv, expect):
    status = main(["compare", *argv, "--no-progress", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert status == 2 and err.startswith("fdi-symbolic: error: ") and err.count("\n") == 1, err
    assert expect in err, err
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").iterdir())


def test_servo_hours_on_both_plant_kinds_states_the_robust_rate(tmp_path, capsys):
    status, df = _rates(tmp_path, ["--hours", "0.002", "--duration", "4", "--workers", "1", "--plants", "both",
                                   "--evaluations", "fixed,cusum"])
    assert status == 0, capsys.readouterr().err
    assert list(df.columns) == COLUMNS and set(df["plant"]) == {"nominal", "box"}
    stated = {(r.scheme, r.evaluation): r.stated_per_hour for r in df.itertuples()}
    assert stated[("hardware+model", "cusum")] == 0.1
    assert all(math.isnan(v) for k, v in stated.items() if k != ("hardware+model", "cusum"))


def test_a_model_without_declared_uncertainty_runs_the_nominal_plant(tmp_path, capsys):
    """No declared box: the default is the nominal plant alone (and its fixed evaluation, which states no rate);
    --plants box or both is refused in one line."""
    text = open("models/three_tank.toml").read()
    assert text.count("uncertainty = 0.05") == 3
    path = tmp_path / "tanks.toml"
    path.write_text(text.replace("uncertainty = 0.05", ""))
    for plants in ("box", "both"):
        assert main(["compare", str(path), "--hours", "0.2", "--plants", plants, "--no-progress",
                     "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"--plants {plants}: model 'three_tank' declares no parameter uncertainty" in err
    status, df = _rates(tmp_path / "o", [str(path), "--hours", "0.2"])
    assert status == 0
    assert df[["evaluation", "plant"]].values.tolist() == [["fixed", "nominal"]] and df["verdict"].isna().all()
    assert "on the nominal plant)" in capsys.readouterr().out
