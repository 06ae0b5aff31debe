"""Baselines: each builds, trains a few steps and is scored on tiny data (DINO+MLP, CLIP+MLP, FINO-Net, TP-VQA)."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from conditionnet.datasets import EFFECT, PRECONDITION, UNSATISFIED, Dataset, Segment
from conditionnet.datasets.synthetic import make_synthetic_dataset
from conditionnet.evaluation.scoring import UnitPrediction, predict_fino_net, predict_frame_model, score_units
from conditionnet.models.dino_mlp import DinoMLP, DinoMLPConfig
from conditionnet.models.fino_net import ConvLSTM, FinoNet, FinoNetConfig
from conditionnet.models.tp_vqa import SKILLS, frame_condition, ground, question
from conditionnet.training.fino_net import FinoTrainConfig, load_windows, train_fino_net, window_indices
from conditionnet.training.frame import FrameFeatures, FrameTrainConfig, TextTable, dataset_units, train_frame_model
from test_baselines_fixtures import make_tiny_clip, make_tiny_vilt


@pytest.fixture(scope="module")
def tiny_ds(tmp_path_factory):
    # Bartending actions, which TP-VQA's skill templates ground.
    actions = ("pick up bottle", "place bottle on table", "wipe table")
    root = make_synthetic_dataset(
        tmp_path_factory.mktemp("bl") / "d", episodes=12, image_size=32, failure_rate=0.3, actions=actions
    )
    return Dataset(root)


def _pixels(images: list[np.ndarray]) -> torch.Tensor:
    """A cheap stand-in image feature: the mean colour of 4 horizontal bands (the synthetic block's height)."""
    x = torch.from_numpy(np.stack(images)).float() / 255.0
    bands = x.view(x.shape[0], 4, -1, x.shape[2], 3).mean(dim=(2, 3))
    return bands.flatten(1)


def _word_hash_encode(texts):
    from conditionnet.testing import HashTextEncoder

    return HashTextEncoder(16).encode(list(texts))


# ---- DINO+MLP --------------------------------------------------------------------------------------


def test_dino_mlp_registry_interface_and_shapes():
    from conditionnet.models import build_model, get_model_classes

    cfg_cls, model_cls = get_model_classes("dino_mlp")
    assert cfg_cls is DinoMLPConfig and model_cls is DinoMLP
    cfg = DinoMLPConfig.from_dict(DinoMLPConfig(token_dim=8, num_tokens=5, text_dim=6, hidden=16).to_dict())
    model = build_model(cfg)
    batch = {"tokens_pre": torch.randn(3, 5, 8), "tokens_post": torch.randn(3, 5, 8), "text": torch.randn(3, 6)}
    out = model(batch)
    assert out["logits"].shape == (3, 2, 3) and out["aux_losses"] == {}
    assert model.predict_frames(torch.randn(4, 5, 8), torch.randn(6, 6)).shape == (4, 6, 3)
    # Only the cls token is read: changing patch tokens leaves the prediction unchanged.
    model.eval()
    tok = torch.randn(2, 5, 8)
    tok2 = tok.clone()
    tok2[:, 1:] += 5.0
    text = torch.randn(1, 6)
    assert torch.allclose(model.predict_frames(tok, text), model.predict_frames(tok2, text))
    with pytest.raises(ValueError):
        DinoMLPConfig.from_dict({"nope": 1})


def test_frame_path_trains_and_scores_dino_like_features(tiny_ds):
    ds = tiny_ds
    split = ds.split()
    train_u, val_u = dataset_units(ds, split["train"]), dataset_units(ds, split["val"])
    assert train_u and val_u and all(u[3].pre[1] > u[3].pre[0] for u in train_u)
    feats = FrameFeatures.build(ds, train_u + val_u, _pixels, name="bands")
    actions = sorted({u[3].action for u in train_u + val_u})
    texts = TextTable(_word_hash_encode, actions + ["lift the bottle"])
    torch.manual_seed(0)
    model = DinoMLP(DinoMLPConfig(token_dim=feats.dim, text_dim=16, hidden=64, dropout=0.0))
    variants = {a: [a] for a in actions}
    variants["pick up bottle"] = ["pick up bottle", "lift the bottle"]
    hist = train_frame_model(
        model,
        train_u,
        feats,
        texts,
        variants,
        FrameTrainConfig(epochs=200, batch_segments=8, lr=3e-3, weight_decay=0.0, max_steps=150),
    )
    assert len(hist) == 150
    first, last = np.mean([h["loss"] for h in hist[:10]]), np.mean([h["loss"] for h in hist[-10:]])
    assert last < 0.5 * first, (first, last)
    preds = predict_frame_model(model, val_u, feats, texts)
    scores = score_units(preds)
    assert scores["num_units"] == len(val_u)
    assert scores["condition"]["accuracy"] > 0.8, scores["condition"]
    assert set(scores["anomaly"]) >= {"accuracy", "precision", "recall", "f1", "confusion_matrix"}


def test_frame_features_roundtrip(tiny_ds, tmp_path):
    units = dataset_units(tiny_ds, tiny_ds.split()["val"])
    path = tmp_path / "f.safetensors"
    a = FrameFeatures.build(tiny_ds, units, _pixels, name="bands", cache=path)
    b = FrameFeatures.load(path)
    assert a.index == b.index and torch.equal(a.features, b.features)
    calls = []
    FrameFeatures.build(tiny_ds, units, lambda x: calls.append(1) or _pixels(x), name="bands", cache=path)
    assert not calls  # served from the cache


# ---- scoring -------------------------------------------------------------------------------------


def test_score_units_perfect_and_rule():
    ok = Segment("pick up bottle", (0, 10), (10, 12), (12, 22), success=True)
    bad = Segment("pick up bottle", (0, 10), (10, 12), (12, 22), success=False)
    perfect = [UnitPrediction("e", 0, "c", s, s.frame_labels()) for s in (ok, bad)]
    res = score_units(perfect)
    assert res["condition"]["f1"] == 1.0 and res["anomaly"]["f1"] == 1.0
    # 7 wrong post frames in a row do not reach the 8-frame window; the frame-level score drops.
    frames = ok.frame_labels()
    for f in range(12, 19):
        frames[f] = UNSATISFIED
    res = score_units([UnitPrediction("e", 0, "c", ok, frames)])
    assert res["anomaly"]["accuracy"] == 1.0 and res["condition"]["accuracy"] < 1.0


# ---- CLIP+MLP --------------------------------------------------------------------------------------


def test_clip_mlp_with_tiny_random_clip(tiny_ds, tmp_path):
    from conditionnet.encoders.clip import ClipFeatures, find_clip
    from conditionnet.models.clip_mlp import ClipMLP, ClipMLPConfig

    assert find_clip(tmp_path / "none")[0] is None and "looked in" in find_clip(tmp_path / "none")[1]
    path = make_tiny_clip(tmp_path / "clip")
    assert find_clip(path)[0] == path
    clip = ClipFeatures(path)
    emb = clip.encode_text(["pick up bottle", "wipe table", "pick up bottle"])
    assert emb.shape == (3, 16) and torch.allclose(emb[0], emb[2]) and not torch.allclose(emb[0], emb[1])
    split = tiny_ds.split()
    units = dataset_units(tiny_ds, split["train"]) + dataset_units(tiny_ds, split["val"])
    feats = FrameFeatures.build(tiny_ds, units, clip.encode_images, name="clip")
    assert feats.dim == 16 and torch.allclose(
        feats.features.float().norm(dim=-1), torch.ones(len(feats.index)), atol=1e-2
    )
    actions = sorted({u[3].action for u in units})
    texts = TextTable(clip.encode_text, actions)
    model = ClipMLP(ClipMLPConfig(image_dim=16, text_dim=16, hidden=32))
    hist = train_frame_model(
        model, units, feats, texts, {a: [a] for a in actions}, FrameTrainConfig(max_steps=5, batch_segments=4)
    )
    assert len(hist) == 5 and all(np.isfinite(h["loss"]) for h in hist)
    res = score_units(predict_frame_model(model, dataset_units(tiny_ds, split["val"]), feats, texts))
    assert 0.0 <= res["condition"]["f1"] <= 1.0


# ---- FINO-Net --------------------------------------------------------------------------------------


def test_fino_net_architecture_matches_authors():
    cfg = FinoNetConfig()  # the authors' 224 px, 64/128/128 filters, 1024 hidden
    assert cfg.feature_side == 24  # 128 x 24 x 24 = the notebook's HIDDEN_SIZE
    model = FinoNet(cfg)
    assert model.head[0].in_features == 128 * 24 * 24 and model.head[0].out_features == 1024
    assert model.head[-1].out_features == 2
    convs = [m for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [64, 64, 256, 128, 128, 512, 128, 128, 512]  # ConvLSTM gates = 4 x hidden
    assert convs[0].in_channels == 3  # RGB branch


def test_convlstm_is_causal():
    torch.manual_seed(0)
    lstm = ConvLSTM(2, 3)
    x = torch.randn(1, 4, 2, 5, 5)
    y = lstm(x)
    x2 = x.clone()
    x2[:, 3] += 1.0
    y2 = lstm(x2)
    assert y.shape == (1, 4, 3, 5, 5)
    assert torch.allclose(y[:, :3], y2[:, :3]) and not torch.allclose(y[:, 3], y2[:, 3])


def test_window_indices_uniform_over_execution():
    seg = Segment("a", (10, 20), (20, 30), (30, 42))
    idx = window_indices(seg, 8)
    assert len(idx) == 8 and idx == sorted(idx) and idx[0] >= 10 and idx[-1] < 42
    assert idx[0] < 20 and idx[-1] >= 30  # spans pre, core and post
    rnd = window_indices(seg, 8, random.Random(0))
    assert all(10 + 4 * k <= f < 10 + 4 * (k + 1) for k, f in enumerate(rnd))


def test_fino_net_trains_and_scores_anomaly_only(tiny_ds):
    cfg = FinoNetConfig(image_size=40, filters=(4, 8, 8), head_hidden=16)
    split = tiny_ds.split()
    train_w = load_windows(tiny_ds, split["train"], cfg, rng=random.Random(0))
    val_w = load_windows(tiny_ds, split["val"], cfg)
    assert train_w[0].frames.shape == (8, 3, 40, 40) and train_w[0].frames.dtype == np.uint8
    model = FinoNet(cfg)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    hist = train_fino_net(model, train_w, FinoTrainConfig(epochs=1, batch_size=4, max_steps=3))
    assert len(hist) == 3 and any(not torch.equal(before[k], v) for k, v in model.state_dict().items())
    preds = predict_fino_net(model, val_w, FinoTrainConfig())
    assert all(p.frames == {} and p.anomalous in (True, False) for p in preds)
    res = score_units(preds, condition=False)
    assert res["condition"] is None and 0.0 <= res["anomaly"]["f1"] <= 1.0
    model.eval()  # dropout is off at evaluation (the notebook's functional dropout is not)
    x = torch.randn(2, 8, 3, 40, 40)
    with torch.no_grad():
        assert torch.equal(model(x), model(x))


# ---- TP-VQA ----------------------------------------------------------------------------------------


def test_tp_vqa_predicates_are_grounded():
    pre, eff = ground("pour juice into the cup")
    assert ("in", ("juice", "cup"), False) in pre and ("in", ("juice", "cup"), True) in eff
    assert question(("holding", ("bottle",), True)) == "Is the robot holding the bottle?"
    pre, eff = ground("put ball on box")
    assert ("on", ("ball", "box"), True) in eff
    for action in ("pick up bottle", "place bottle on table", "pick up cloth", "wipe table", "place cloth on table"):
        p, e = ground(action)
        assert p and e
    with pytest.raises(ValueError, match="no skill template"):
        ground("juggle three balls")
    assert frame_condition(True, False) == PRECONDITION and frame_condition(False, True) == EFFECT
    assert frame_condition(False, False) == UNSATISFIED
    assert len(SKILLS) >= 6


def test_tp_vqa_with_tiny_random_vilt(tiny_ds, tmp_path):
    from conditionnet.encoders.vqa import find_vqa
    from conditionnet.evaluation.scoring import predict_tp_vqa
    from conditionnet.models.tp_vqa import VQAAnswerer

    path = make_tiny_vilt(tmp_path / "vilt")
    assert find_vqa(path)[0] == path and find_vqa(tmp_path / "none")[0] is None
    answerer = VQAAnswerer(path)
    assert not answerer.generative
    yes = answerer.answer_yes(
        [np.zeros((32, 32, 3), np.uint8)] * 2, ["Is the table clean?", "Is the robot holding the bottle?"]
    )
    assert len(yes) == 2 and all(isinstance(v, bool) for v in yes)
    units = dataset_units(tiny_ds, tiny_ds.split()["val"])[:3]
    preds = predict_tp_vqa(tiny_ds, units, answerer)
    assert [len(p.frames) for p in preds] == [len(u[3].frame_labels()) for u in units]
    res = score_units(preds)
    assert 0.0 <= res["condition"]["f1"] <= 1.0 and res["num_units"] == 3


def test_dino_mlp_takes_fp16_cached_tokens_under_bf16_autocast():
    model = DinoMLP(DinoMLPConfig(token_dim=8, num_tokens=5, text_dim=6, hidden=16))
    batch = {
        "tokens_pre": torch.randn(3, 5, 8).half(),
        "tokens_post": torch.randn(3, 5, 8).half(),
        "text": torch.randn(3, 6),
    }
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert model(batch)["logits"].shape == (3, 2, 3)
        assert model.predict_frames(torch.randn(2, 5, 8).half(), torch.randn(4, 6)).shape == (2, 4, 3)
