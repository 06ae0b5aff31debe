"""The model source: a Predictor behind the monitor (fake predictor; then a random-weight run dir)."""

from __future__ import annotations

import numpy as np
import pytest

from conditionnet.monitor.condition_sources import ModelSource, Observation
from conditionnet.monitor.monitor import MonitorConfig
from conditionnet.monitor.world import BARTENDING_ACTIONS


class FakePredictor:
    def __init__(self):
        self.embedded, self.calls = [], []

    def embed_actions(self, actions):
        self.embedded.append(list(actions))

    def predict(self, images, actions):
        self.calls.append((np.asarray(images).shape, list(actions)))
        out = np.zeros((len(images), len(actions), 3), np.float32)
        out[..., 1] = 1.0
        return out


def test_model_source_batches_all_actions_per_frame_and_caches_text():
    fake = FakePredictor()
    src = ModelSource(fake, BARTENDING_ACTIONS)
    assert fake.embedded == [list(BARTENDING_ACTIONS)]  # text once, up front
    probs = src.predict(Observation(0, 0, 0.0, np.zeros((32, 32, 3), np.uint8)))
    assert probs.shape == (6, 3) and fake.calls == [((1, 32, 32, 3), list(BARTENDING_ACTIONS))]
    with pytest.raises(ValueError, match="camera image"):
        src.predict(Observation(1, 1, 0.1, None))


def test_model_source_asks_with_the_users_wording_but_reports_per_canonical_action():
    fake = FakePredictor()
    wording = {BARTENDING_ACTIONS[1]: "fill the cup with juice"}
    src = ModelSource(fake, BARTENDING_ACTIONS, texts=wording)
    asked = [wording.get(a, a) for a in BARTENDING_ACTIONS]
    assert fake.embedded == [asked]
    assert src.predict(Observation(0, 0, 0.0, np.zeros((8, 8, 3), np.uint8))).shape == (6, 3)
    assert fake.calls[-1][1] == asked and src.actions == tuple(BARTENDING_ACTIONS)


def test_monitor_with_a_random_weight_run_on_the_sim(tmp_path):
    torch = pytest.importorskip("torch")
    pytest.importorskip("pybullet")
    from safetensors.torch import save_file

    from conditionnet.models.conditionnet import ConditionNet, ConditionNetConfig
    from conditionnet.monitor.runner import run_scenario
    from conditionnet.runs.config import TrainConfig, save_config

    cfg = TrainConfig()
    cfg.features.text_encoder = "hash"  # no sentence-transformers load: this test is about the plumbing
    run = tmp_path / "run"
    save_config(cfg, run / "config.yaml")
    torch.manual_seed(0)
    save_file(
        {k: v.contiguous() for k, v in ConditionNet(ConditionNetConfig()).state_dict().items()},
        str(run / "model.safetensors"),
    )
    res = run_scenario(
        run, "nominal", tmp_path / "out", seed=0, image_size=(64, 64), config=MonitorConfig(max_ticks=12), video=True
    )
    assert res.source == "model" and res.task_result == "timeout"  # 12 ticks: just the plumbing
    assert res.frames == 12 and res.frames_evaluated + res.frames_dropped == 12
    assert res.latency_ms_median is not None and res.latency_ms_median > 0
    import json

    lines = [json.loads(line) for line in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    probs = [r["probs"] for e in lines for r in e["results"] if "probs" in r]
    assert probs and all(abs(sum(p) - 1.0) < 1e-3 for row in probs for p in row.values())
    assert (tmp_path / "out" / "camera_overlay.mp4").stat().st_size > 0


def test_the_monitor_draws_the_camera_with_the_training_data_renderer(tmp_path):
    import json

    from conditionnet.monitor.runner import training_renderer

    data, run = tmp_path / "data", tmp_path / "run"
    data.mkdir()
    run.mkdir()
    assert training_renderer(None) == "tiny"  # the oracle, or no run: the generator's default
    assert training_renderer(run) == "tiny"  # an older run without train_summary.json
    (run / "train_summary.json").write_text(json.dumps({"data_dir": str(data)}))
    assert training_renderer(run) == "tiny"  # data moved away or imported: no dataset.json
    (data / "dataset.json").write_text(json.dumps({"extra": {"scene": {"renderer": "egl"}}}))
    assert training_renderer(run) == "egl"
    (data / "dataset.json").write_text(json.dumps({"extra": {"scene": {"renderer": "vulkan"}}}))
    assert training_renderer(run) == "tiny"
