"""Training end to end on generated data: loss falls, exact resume, safetensors-only artefacts, DDP."""

import csv
import json
import os
import subprocess
import sys
from types import SimpleNamespace

import pytest
import torch
from safetensors.torch import load_file

from conditionnet.runs.config import ConfigError, load_config
from conditionnet.testing import TINY_MODEL, PatchColorEncoder, write_toy_dataset
from conditionnet.training.loop import TrainingError, _check_text_contrast, lr_at, train

torch.set_num_threads(1)

# the toy model of conditionnet.testing less its synthetic-token source (most tests here read the toy cache)
TINY = [o for o in TINY_MODEL if o != "features.source=synthetic"] + [
    "optim.lr=3e-3",
    "optim.weight_decay=0.01",
    "progress=false",
    "num_threads=1",
    "data.val_triplets=64",
    "log_every_steps=1",
]


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    root = write_toy_dataset(tmp_path_factory.mktemp("data") / "toy", episodes=12)
    return root


def tiny_cfg(toy, *extra):
    return load_config(None, TINY + [f"data.relations={toy / 'toy_suite.yaml'}", *extra])


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_lr_schedule_warmup_then_cosine():
    assert lr_at(0, 100, 10, 1.0, 0.0) == pytest.approx(0.1)
    assert lr_at(9, 100, 10, 1.0, 0.0) == pytest.approx(1.0)
    assert lr_at(55, 100, 10, 1.0, 0.0) == pytest.approx(0.5)
    assert lr_at(100, 100, 10, 1.0, 0.1) == pytest.approx(0.1)


def test_end_to_end_on_drawn_images_loss_falls(toy, tmp_path):
    from conditionnet.features import FeatureCache

    cache = FeatureCache.build(toy, PatchColorEncoder(32, grid=4), progress=False)
    run = tmp_path / "run"
    result = train(tiny_cfg(toy, "optim.epochs=30"), toy, run, token_source=cache)
    assert result.finished and result.global_step == result.total_steps == 30 * 4
    losses = [float(r["loss_condition"]) for r in rows(run / "logs" / "train.csv")]
    first, last = sum(losses[:8]) / 8, sum(losses[-16:]) / 16
    assert last < first - 0.1, (first, last)
    for name in (
        "model.safetensors",
        "config.yaml",
        "split.json",
        "train_summary.json",
        "logs/val.csv",
        "logs/train.log",
    ):
        assert (run / name).exists(), name
    split = json.loads((run / "split.json").read_text())
    assert split["train"] and split["val"] and not set(split["train"]) & set(split["val"])
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["triplets_per_second"] > 0 and summary["loss_weights"]["condition"] > 0
    from conditionnet.evaluation import evaluate_run

    metrics = evaluate_run(run, toy, token_source=cache, progress=False, timelines=1)
    assert metrics["condition_learning"]["support"] > 0 and (run / "eval" / "report.md").exists()


def test_synthetic_features_learn_to_perfection(toy, tmp_path):
    run = tmp_path / "run"
    train(tiny_cfg(toy, "optim.epochs=15", "features.source=synthetic"), toy, run)
    val = rows(run / "logs" / "val.csv")
    assert float(val[-1]["val_loss"]) < 0.5 * float(val[0]["val_loss"])
    assert float(val[-1]["val_accuracy"]) > 0.9


def test_the_run_records_its_text_weights_and_is_read_with_them_only(toy, tmp_path):
    from dataclasses import replace

    from conditionnet.features.loading import FeatureSettingsError, load_text_encoder_for
    from conditionnet.runs import load_run

    run = tmp_path / "run"
    train(tiny_cfg(toy, "optim.epochs=1", "features.source=synthetic"), toy, run)
    cfg = load_run(run).config
    assert cfg.features.text_weights == load_text_encoder_for(cfg).cache_key
    other = replace(cfg, features=replace(cfg.features, text_weights="minilm-w0123456789abcdef-d384"))
    with pytest.raises(FeatureSettingsError, match="features.text_weights"):
        load_text_encoder_for(other)


@pytest.mark.parametrize(
    "noise",
    [[], ["data.text_noise=0.05"], ["data.text_contrast=16", "data.paraphrase_bank=BANK"]],
    ids=["plain", "text_noise", "text_contrast"],
)
def test_resume_is_exact(toy, tmp_path, noise):
    noise = [o.replace("BANK", str(toy / "toy_paraphrases.yaml")) for o in noise]
    cfg = ["optim.epochs=3", "features.source=synthetic", "model.dropout=0.1", "checkpoint_every_steps=3", *noise]
    full = tmp_path / "full"
    train(tiny_cfg(toy, *cfg), toy, full)
    part = tmp_path / "part"
    first = train(tiny_cfg(toy, *cfg, "stop_after_steps=5"), toy, part)
    assert not first.finished and first.global_step == 5
    assert not (part / "model.safetensors").exists()
    with pytest.raises(TrainingError, match="--resume"):
        train(tiny_cfg(toy, *cfg), toy, part)
    second = train(tiny_cfg(toy, *cfg), toy, part, resume=True)
    assert second.finished and second.global_step == 12
    a, b = load_file(str(full / "model.safetensors")), load_file(str(part / "model.safetensors"))
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    # the log has each step once, in order
    assert [int(r["step"]) for r in rows(part / "logs" / "train.csv")] == list(range(1, 13))


def test_text_noise_changes_training_and_zero_is_off(toy, tmp_path):
    cfg = ["optim.epochs=1", "features.source=synthetic"]
    weights = {}
    for name, extra in {"off": [], "zero": ["data.text_noise=0"], "on": ["data.text_noise=0.05"]}.items():
        train(tiny_cfg(toy, *cfg, *extra), toy, tmp_path / name)
        weights[name] = load_file(str(tmp_path / name / "model.safetensors"))
    assert all(torch.equal(weights["off"][k], weights["zero"][k]) for k in weights["off"])
    assert not all(torch.equal(weights["off"][k], weights["on"][k]) for k in weights["off"])


def test_text_contrast_pulls_paraphrases_together_and_leaves_the_triplets_alone(toy, tmp_path):
    bank = f"data.paraphrase_bank={toy / 'toy_paraphrases.yaml'}"
    cfg = ["optim.epochs=6", "features.source=synthetic", bank]
    train(tiny_cfg(toy, *cfg), toy, tmp_path / "off")
    train(tiny_cfg(toy, *cfg, "data.text_contrast=32"), toy, tmp_path / "on")
    off, on = rows(tmp_path / "off" / "logs" / "train.csv"), rows(tmp_path / "on" / "logs" / "train.csv")
    # step 1: the same triplets, dropout and initial weights, so the same condition loss
    assert off[0]["loss_condition"] == on[0]["loss_condition"]
    assert off[0]["loss_text_contrast"] == ""
    contrast = [float(r["loss_text_contrast"]) for r in on]
    assert contrast[-1] < contrast[0] - 0.3
    weights = json.loads((tmp_path / "on" / "checkpoints" / "latest.json").read_text())
    state = json.loads((tmp_path / "on" / "checkpoints" / weights["dir"] / "state.json").read_text())
    assert "text_contrast" in state["loss_weights"]


def test_text_contrast_needs_paraphrases_and_a_model_that_reads_it(toy, tmp_path):
    with pytest.raises(TrainingError, match="data.text_contrast: no action has a paraphrase"):
        train(
            tiny_cfg(toy, "features.source=synthetic", "data.text_contrast=16", "data.paraphrase=false"),
            toy,
            tmp_path / "a",
        )
    with pytest.raises(TrainingError, match="model_type 'dino_mlp' has no paraphrase-contrastive loss"):
        cfg = load_config(None, ["model_type=dino_mlp", "data.text_contrast=16"])
        _check_text_contrast(SimpleNamespace(cfg=cfg, model=torch.nn.Linear(2, 2), table=None))
    with pytest.raises(ConfigError, match="data.text_contrast must be 0"):
        tiny_cfg(toy, "data.text_contrast=1").validate()


def test_checkpoints_are_safetensors_and_json_only(toy, tmp_path):
    run = tmp_path / "run"
    train(tiny_cfg(toy, "optim.epochs=2", "features.source=synthetic"), toy, run)
    files = [p for p in run.rglob("*") if p.is_file()]
    suffixes = {p.suffix for p in files}
    assert suffixes <= {".safetensors", ".json", ".yaml", ".csv", ".log"}, suffixes
    latest = json.loads((run / "checkpoints" / "latest.json").read_text())
    state = json.loads((run / "checkpoints" / latest["dir"] / "state.json").read_text())
    assert state["global_step"] == 8 and state["epoch"] == 2 and state["loss_weights"]


def test_loading_never_unpickles(toy, tmp_path, monkeypatch):
    run = tmp_path / "run"
    train(tiny_cfg(toy, "optim.epochs=1", "features.source=synthetic"), toy, run)

    def forbidden(*a, **k):
        raise AssertionError("torch.load called")

    monkeypatch.setattr(torch, "load", forbidden)
    from conditionnet.runs import load_run

    loaded = load_run(run)
    assert sum(p.numel() for p in loaded.model.parameters()) > 0
    # resuming reads safetensors too
    train(tiny_cfg(toy, "optim.epochs=1", "features.source=synthetic"), toy, run, resume=True)


def test_unknown_suite_trains_without_swaps_or_paraphrases(toy, tmp_path, caplog):
    run = tmp_path / "run"
    cfg = load_config(None, TINY + ["optim.epochs=1", "features.source=synthetic"])  # suite "toy": no relations file
    with caplog.at_level("WARNING"):
        train(cfg, toy, run)
    assert (run / "model.safetensors").exists()
    assert "swap augmentation is off" in caplog.text and "no paraphrase bank" in caplog.text


def test_two_process_gloo_keeps_replicas_in_sync(toy, tmp_path):
    run = tmp_path / "ddp"
    args = [
        "--data",
        str(toy),
        "--out",
        str(run),
        *TINY,
        "optim.epochs=2",
        "features.source=synthetic",
        f"data.relations={toy / 'toy_suite.yaml'}",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--nproc-per-node",
        "2",
        "--master-port",
        "29731",
        "-m",
        "conditionnet.cli",
        "train",
        *args,
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    sync = json.loads((run / "ddp_sync.json").read_text())
    assert sync["world_size"] == 2 and len(set(sync["param_checksums"])) == 1
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["world_size"] == 2 and summary["steps_per_epoch"] == 2  # 30 units / 2 ranks / 8 per batch
