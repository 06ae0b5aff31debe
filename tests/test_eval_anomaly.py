"""The anomaly rule (conditionnet.anomaly): streaming filter and segment verdicts on synthetic streams."""

import random

import pytest

from conditionnet.anomaly import ConsecutiveMismatchFilter, segment_anomalous, segment_anomaly

P, E, U = 0, 1, 2


def feed(filt, phase, preds):
    return [filt.update(phase, p) for p in preds]


def test_fires_after_exactly_eight_consecutive_mismatches():
    f = ConsecutiveMismatchFilter(8)
    out = feed(f, "pre", [U] * 7)
    assert not any(out)
    assert f.update("pre", U) is True
    assert f.trigger_phase == "pre"


def test_flicker_never_accumulates():
    f = ConsecutiveMismatchFilter(8)
    stream = ([U] * 7 + [P]) * 10  # 7 wrong, 1 right, repeated: 70 mismatches, never 8 in a row
    assert not any(feed(f, "pre", stream))
    rng = random.Random(0)
    noisy = [U if rng.random() < 0.5 else P for _ in range(200)]
    runs, best = 0, 0
    for p in noisy:
        runs = runs + 1 if p == U else 0
        best = max(best, runs)
    f2 = ConsecutiveMismatchFilter(8)
    assert any(feed(f2, "pre", noisy)) == (best >= 8)


def test_core_is_suspended_and_phase_change_resets():
    f = ConsecutiveMismatchFilter(8)
    feed(f, "pre", [U] * 5)
    assert not any(feed(f, "core", [U] * 50))  # nothing expected during core
    assert f.count == 0
    assert not any(feed(f, "post", [U] * 5))  # reset on phase change: 5 + 5 never combine
    assert f.count == 5


def test_expected_states():
    f = ConsecutiveMismatchFilter(3)
    assert not any(feed(f, "pre", [P] * 10))
    assert not any(feed(f, "post", [E] * 10))
    f.reset()
    assert feed(f, "post", [P, P, P])[-1]  # a precondition during the effect phase is a mismatch


def seg(pre, core, post):
    class S:
        pass

    s = S()
    s.pre, s.core, s.post = pre, core, post
    return s


def test_segment_rule_normal_and_failed_effect():
    s = seg((0, 10), (10, 20), (20, 30))
    ok = [P] * 10 + [U] * 10 + [E] * 10  # core disagreement is ignored
    assert not segment_anomalous(ok, s)
    failed = [P] * 10 + [E] * 10 + [E] * 2 + [U] * 8
    verdict = segment_anomaly(failed, s.pre, s.post, s.core)
    assert verdict.anomalous and verdict.phase == "post" and verdict.frame == 29


def test_segment_rule_flicker_in_post_is_not_anomalous():
    s = seg((0, 10), (10, 12), (12, 40))
    preds = [P] * 12 + [U, E] * 14
    assert not segment_anomalous(preds, s)


def test_short_phase_needs_all_frames():
    s = seg((0, 5), (5, 10), (10, 30))
    assert segment_anomalous([U] * 5 + [E] * 25, s)  # 5-frame pre, all mismatching
    assert not segment_anomalous([U, U, U, U, P] + [E] * 25, s)  # one frame agrees


def test_mapping_input_and_missing_frames():
    preds = {f: P for f in range(0, 10)}
    preds.update({f: U for f in range(20, 30)})
    assert segment_anomalous(preds, pre=(0, 10), post=(20, 30), core=(10, 20))
    assert not segment_anomalous({}, pre=(0, 10), post=(20, 30))
    with pytest.raises(ValueError):
        segment_anomalous(preds)


def test_window_validation():
    with pytest.raises(ValueError):
        ConsecutiveMismatchFilter(0)


def test_anomaly_module_is_torch_free():
    import subprocess
    import sys

    code = "import sys, conditionnet.anomaly; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True)
