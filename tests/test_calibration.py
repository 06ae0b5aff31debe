"""Calibrated alarms: the conformal window, its false-alarm guarantee, per-phase windows, the command."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from conditionnet.anomaly import longest_mismatch_run, segment_anomaly
from conditionnet.cli import main
from conditionnet.datasets.format import EFFECT, PRECONDITION, UNSATISFIED
from conditionnet.evaluation.calibration import (
    INFINITE,
    CalibrationError,
    PhaseScore,
    calibrate_windows,
    conformal_window,
    phase_scores,
    windows_for,
)
from conditionnet.runs.config import load_config
from conditionnet.testing import TINY_MODEL, write_toy_dataset
from conditionnet.training.loop import train

torch.set_num_threads(1)


def test_conformal_window_is_the_order_statistic_plus_one():
    scores = [0.0] * 99 + [5.0]
    assert conformal_window(scores, 0.05) == 1  # rank ceil(101 * 0.95) = 96: a zero
    assert conformal_window(scores, 0.01) == 6  # rank 100: the 5
    assert conformal_window(scores[:10], 0.01) is None  # 10 samples cannot bound 1 %
    assert conformal_window([INFINITE] * 100, 0.05) is None  # every phase all-mismatching: no window helps


def test_calibrated_windows_keep_the_false_alarm_rate_under_alpha():
    """The guarantee, checked by simulation: nominal streak scores from one distribution, calibrate on 300,
    measure on fresh ones; averaged over many calibration sets the rate stays under alpha."""
    rng = np.random.default_rng(0)
    alpha = 0.1
    rates = []
    for _ in range(60):
        cal = [PhaseScore("a", p, float(s)) for p in ("pre", "post") for s in rng.geometric(0.35, 300) - 1]
        k = calibrate_windows(cal, alpha)["windows"]["a"]
        fresh = rng.geometric(0.35, (20000, 2)) - 1  # one pre and one post score per nominal segment
        rates.append(np.mean((fresh[:, 0] >= k["pre"]) | (fresh[:, 1] >= k["post"])))
    assert np.mean(rates) <= alpha
    assert np.mean(rates) >= alpha / 4  # and the windows are not needlessly long


def test_actions_with_too_few_samples_use_the_pooled_window_and_too_few_overall_is_an_error():
    many = [PhaseScore("a", p, float(i % 4)) for p in ("pre", "post") for i in range(200)]
    few = [PhaseScore("b", p, 9.0) for p in ("pre", "post") for _ in range(5)]
    cal = calibrate_windows(many + few, 0.05)
    assert cal["windows"]["b"] == cal["pooled"] and cal["source"]["b"]["pre"].startswith("pooled")
    assert cal["source"]["a"]["pre"].startswith("own")
    assert windows_for(cal, "never seen") == cal["pooled"]
    with pytest.raises(CalibrationError, match=r"need at least 199"):
        calibrate_windows(few, 0.01)
    misread = [PhaseScore("a", p, INFINITE if i < 3 else 1.0) for p in ("pre", "post") for i in range(400)]
    with pytest.raises(CalibrationError, match=r"mismatches every frame of 3 of them and at most 1 may"):
        calibrate_windows(misread, 0.01)
    assert calibrate_windows(misread, 0.05)["pooled"] == {"pre": 2, "post": 2}


def test_phase_scores_and_per_phase_windows_follow_the_rule():
    seg = SimpleNamespace(pre=(0, 10), core=(10, 12), post=(12, 16))
    pred = dict.fromkeys(range(16), PRECONDITION)
    pred.update({3: UNSATISFIED, 4: UNSATISFIED, 5: UNSATISFIED})  # a 3-frame dip in pre
    pred.update(dict.fromkeys(range(12, 16), UNSATISFIED))  # post never shows the effect
    assert longest_mismatch_run(pred, "pre", seg.pre) == (3, 10)
    scores = {s.phase: s.score for s in phase_scores("a", pred, seg)}
    assert scores == {"pre": 3.0, "post": INFINITE}
    assert segment_anomaly(pred, seg.pre, seg.post, seg.core, {"pre": 4, "post": 8}).phase == "post"  # all 4 mismatch
    assert segment_anomaly(pred, seg.pre, seg.post, seg.core, {"pre": 3, "post": 8}).phase == "pre"
    pred.update(dict.fromkeys(range(12, 16), EFFECT))
    assert not segment_anomaly(pred, seg.pre, seg.post, seg.core, {"pre": 4, "post": 1}).anomalous
    assert math.isinf(INFINITE)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("cal")
    data = write_toy_dataset(root / "toy", episodes=12)
    heldout = write_toy_dataset(root / "heldout", episodes=8, seed=5)
    tiny_cfg = [
        *TINY_MODEL,
        "optim.lr=3e-3",
        "progress=false",
        "num_threads=1",
        "optim.epochs=8",
    ]
    train(load_config(None, tiny_cfg + [f"data.relations={data / 'toy_suite.yaml'}"]), data, root / "run")
    return SimpleNamespace(run=root / "run", data=data, heldout=heldout)


def test_calibrate_command_writes_windows_and_the_heldout_tradeoff(tiny, capsys):
    out = tiny.run / "calibration.json"
    assert main(["calibrate", "--run", str(tiny.run), "--alpha", "0.3", "--heldout", str(tiny.heldout)]) == 0
    cal = json.loads(out.read_text())
    entry = cal["alphas"]["0.3"]
    assert set(entry["pooled"]) == {"pre", "post"} and all(k >= 1 for k in entry["pooled"].values())
    assert cal["calibration_data"]["split"] == "val"  # the run's own data: its validation split
    held = json.loads((tiny.run / "calibration_heldout.json").read_text())
    rules = [r["rule"] for r in held["rows"]]
    assert "uniform 8" in rules and "calibrated alpha=0.3" in rules
    assert (tiny.run / "calibration_heldout.png").stat().st_size > 0
    assert "| calibrated alpha=0.3 |" in capsys.readouterr().out


def test_calibrate_refuses_bad_alphas_and_the_calibration_data_as_heldout(tiny, capsys):
    assert main(["calibrate", "--run", str(tiny.run), "--alpha", "1.5"]) == 2
    assert "(0, 1)" in capsys.readouterr().err
    assert main(["calibrate", "--run", str(tiny.run), "--data", str(tiny.data), "--heldout", str(tiny.data)]) == 2
    assert "another dataset" in capsys.readouterr().err
