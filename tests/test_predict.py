"""Predictor: many actions per frame, cached text, images through an encoder, CLI."""

import numpy as np
import pytest
import torch

from conditionnet.prediction import Predictor
from conditionnet.runs import RunError, load_run
from conditionnet.runs.config import load_config
from conditionnet.testing import TINY_MODEL, HashTextEncoder, PatchColorEncoder, write_toy_dataset
from conditionnet.training.loop import train

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("pred")
    data = write_toy_dataset(root / "toy", episodes=6)
    run = root / "run"
    cfg = load_config(
        None,
        [
            *TINY_MODEL,
            "progress=false",
            "num_threads=1",
            "optim.epochs=1",
        ],
    )
    train(cfg, data, run)
    return run


class CountingText(HashTextEncoder):
    def __init__(self, dim):
        super().__init__(dim)
        self.calls = []

    def encode(self, texts):
        self.calls.append(list(texts))
        return super().encode(texts)


def test_predict_many_actions_per_frame(run_dir):
    text = CountingText(32)
    pred = Predictor.from_run(run_dir, text_encoder=text, image_encoder=PatchColorEncoder(32, grid=4))
    images = np.random.default_rng(0).integers(0, 255, (3, 64, 64, 3), dtype=np.uint8)
    actions = ["pick up bottle", "place bottle on table", "pour juice into cup"]
    probs = pred.predict(images, actions)
    assert probs.shape == (3, 3, 3)
    np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-5)
    one = np.concatenate([pred.predict(images, [a]) for a in actions], axis=1)
    np.testing.assert_allclose(probs, one, atol=2e-2)  # bf16 autocast; same computation per action
    pred.predict(images[:1], actions)
    assert sum(len(c) for c in text.calls) == 3  # each string encoded once


def test_predict_fp32_is_exact_against_the_model(run_dir):
    run = load_run(run_dir)
    pred = Predictor(run.model, run.config, text_encoder=HashTextEncoder(32), amp="fp32")
    tokens = torch.randn(2, 17, 32)
    probs = pred.predict_tokens(tokens, ["pick up bottle", "wipe table"])
    with torch.no_grad():
        logits = run.model.predict_frames(tokens, HashTextEncoder(32).encode(["pick up bottle", "wipe table"]))
    np.testing.assert_allclose(probs, torch.softmax(logits, -1).numpy(), rtol=1e-5, atol=1e-6)


def test_missing_run_is_explained(tmp_path):
    with pytest.raises(RunError, match="config.yaml"):
        Predictor.from_run(tmp_path)


def test_cli_predict(run_dir, tmp_path, capsys, monkeypatch):
    from PIL import Image

    from conditionnet.cli import main

    img = tmp_path / "frame.png"
    Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(img)
    monkeypatch.setattr(Predictor, "image_encoder", property(lambda self: PatchColorEncoder(32, grid=4)))
    assert (
        main(
            [
                "predict",
                "--run",
                str(run_dir),
                "--image",
                str(img),
                "--action",
                "pick up bottle",
                "--action",
                "place bottle on table",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "precondition" in out and "pick up bottle" in out and "place bottle on table" in out
    assert main(["predict", "--run", str(run_dir), "--image", str(tmp_path / "none.png"), "--action", "x"]) == 2


def test_image_encoder_is_built_at_the_runs_input_size(run_dir, monkeypatch):
    """A run trained on 168 px features is monitored through a 168 px backbone, not the 224 default."""
    import conditionnet.encoders as encoders

    calls = []
    monkeypatch.setattr(encoders, "load_image_encoder", lambda **kw: calls.append(kw) or "encoder")
    pred = Predictor.from_run(run_dir, text_encoder=HashTextEncoder(32))
    pred.config.features.image_size = 168
    assert pred.image_encoder == "encoder"
    # the backbone runs in the Predictor's precision (the hardware's choice), not the training machine's
    assert calls == [{"weights": None, "dtype": pred.amp, "image_size": 168}]


def test_a_run_read_with_other_text_weights_ends_with_the_setting_and_its_file(run_dir, tmp_path, capsys, monkeypatch):
    import shutil

    import yaml
    from PIL import Image

    from conditionnet.cli import main

    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    cfg["features"]["text_weights"] = "minilm-w0123456789abcdef-d384"  # what another encoder would have recorded
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    img = tmp_path / "frame.png"
    Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(img)
    monkeypatch.setattr(Predictor, "image_encoder", property(lambda self: PatchColorEncoder(32, grid=4)))
    assert main(["predict", "--run", str(run), "--image", str(img), "--action", "pick up bottle"]) == 2
    err = capsys.readouterr().err
    assert f"error: {run / 'config.yaml'}: features.text_weights:" in err and "features.text_path" in err
