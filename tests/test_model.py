"""ConditionNET model: shapes, the two-stage API, ablation switches, parameter counts."""

import pytest
import torch

from conditionnet.models import MODELS, build_model, get_model_classes
from conditionnet.models.conditionnet import ConditionNet, ConditionNetConfig
from conditionnet.models.conditionnet.modeling_conditionnet import TEXT_CONTRAST_TEMPERATURE, sinusoidal_positions
from conditionnet.models.losses import supervised_contrastive

torch.set_num_threads(1)


def tiny(**kw) -> ConditionNetConfig:
    base = dict(width=32, num_heads=4, token_dim=24, text_dim=16, head_hidden=32, num_patches=16, dropout=0.0)
    base.update(kw)
    return ConditionNetConfig(**base)


def batch(b=4, cfg=None):
    cfg = cfg or tiny()
    g = torch.Generator().manual_seed(0)
    return {
        "tokens_pre": torch.randn(b, cfg.num_tokens, cfg.token_dim, generator=g),
        "tokens_post": torch.randn(b, cfg.num_tokens, cfg.token_dim, generator=g),
        "text": torch.randn(b, cfg.text_dim, generator=g),
        "consistency_mask": torch.tensor([True, True, False, True])[:b],
    }


def test_forward_shapes_and_consistency_loss():
    torch.manual_seed(0)
    model = ConditionNet(tiny())
    out = model(batch())
    assert out["logits"].shape == (4, 2, 3)
    assert set(out["aux_losses"]) == {"consistency"}
    assert out["aux_losses"]["consistency"].ndim == 0


def test_text_contrast_loss_reads_the_projected_sentences_only():
    torch.manual_seed(0)
    model = ConditionNet(tiny())
    b = batch()
    b["contrast_text"] = torch.randn(10, 16, generator=torch.Generator().manual_seed(1))
    b["contrast_labels"] = torch.tensor([0, 0, 1, 1, 2, 2, 0, 1, 2, 3])
    out = model(b)
    expected = supervised_contrastive(
        model.text_proj(b["contrast_text"]), b["contrast_labels"], TEXT_CONTRAST_TEMPERATURE
    )
    assert out["aux_losses"]["text_contrast"].item() == pytest.approx(expected.item(), rel=1e-6)
    model.zero_grad()
    out["aux_losses"]["text_contrast"].backward()
    grads = {n for n, p in model.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0}
    assert grads == {"text_proj.weight", "text_proj.bias"} or grads == {"text_proj.weight"}
    # the condition logits do not depend on the contrast sentences
    assert torch.equal(out["logits"], model(batch())["logits"])


def test_two_stage_api_matches_forward():
    torch.manual_seed(0)
    cfg = tiny()
    model = ConditionNet(cfg).eval()
    b = batch(cfg=cfg)
    with torch.no_grad():
        logits = model(b)["logits"]
        pre = model.condition(model.encode_state(b["tokens_pre"]), b["text"].unsqueeze(1))[:, 0]
        post = model.predict_frames(b["tokens_post"], b["text"].unsqueeze(1))[:, 0]
    torch.testing.assert_close(logits[:, 0], pre, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(logits[:, 1], post, rtol=1e-5, atol=1e-5)


def test_many_actions_per_frame_equal_one_at_a_time():
    torch.manual_seed(0)
    cfg = tiny()
    model = ConditionNet(cfg).eval()
    tokens = torch.randn(3, cfg.num_tokens, cfg.token_dim)
    actions = torch.randn(5, cfg.text_dim)
    with torch.no_grad():
        state = model.encode_state(tokens)  # once per frame
        together = model.condition(state, actions)  # (3, 5, 3)
        single = torch.stack([model.condition(state, actions[a : a + 1])[:, 0] for a in range(5)], dim=1)
    assert together.shape == (3, 5, 3)
    torch.testing.assert_close(together, single, rtol=1e-5, atol=1e-5)


def test_state_does_not_depend_on_action_and_condition_does():
    torch.manual_seed(0)
    cfg = tiny()
    model = ConditionNet(cfg).eval()
    tokens = torch.randn(2, cfg.num_tokens, cfg.token_dim)
    with torch.no_grad():
        out = model.condition(model.encode_state(tokens), torch.randn(2, cfg.text_dim))
    assert not torch.allclose(out[:, 0], out[:, 1])


@pytest.mark.parametrize(
    "switches, has_consistency",
    [
        ({}, True),
        ({"use_consistency_loss": False}, False),
        ({"use_state_transformer": False}, False),
        ({"use_condition_transformer": False}, False),
    ],
)
def test_ablation_variants(switches, has_consistency):
    torch.manual_seed(0)
    cfg = tiny(**switches)
    model = ConditionNet(cfg)
    out = model(batch(cfg=cfg))
    assert out["logits"].shape == (4, 2, 3)
    assert ("consistency" in out["aux_losses"]) == has_consistency
    out["logits"].sum().backward()  # every variant trains
    if not cfg.use_state_transformer:
        assert len(model.condition_transformer.blocks) == cfg.state_depth + cfg.condition_depth
        assert not hasattr(model, "state_transformer")
    if not cfg.use_condition_transformer:
        assert not hasattr(model, "condition_transformer")


def test_both_transformers_off_is_rejected():
    with pytest.raises(ValueError, match="at least one"):
        tiny(use_state_transformer=False, use_condition_transformer=False)


def test_default_parameter_count_matches_paper():
    model = ConditionNet(ConditionNetConfig())
    trainable = model.num_parameters()
    backbone = 22_056_192  # ViT-S/14 (37x37 position grid), see conditionnet.scripts.info.backbone_parameters
    assert 7.0e6 < trainable < 7.8e6
    assert 29.0e6 < trainable + backbone < 31.0e6  # the paper's ≈30M per timestep


def test_cls_token_is_standard_normal():
    torch.manual_seed(0)
    model = ConditionNet(ConditionNetConfig(width=384))
    std = float(model.cls_token.detach().std())
    assert 0.85 < std < 1.15


def test_sinusoidal_positions():
    pe = sinusoidal_positions(257, 384)
    assert pe.shape == (257, 384)
    torch.testing.assert_close(pe[0, 0::2], torch.zeros(192))
    torch.testing.assert_close(pe[0, 1::2], torch.ones(192))
    assert not torch.allclose(pe[1], pe[2])


def test_wrong_token_shape_is_explained():
    model = ConditionNet(tiny())
    with pytest.raises(ValueError, match="num_patches"):
        model.encode_state(torch.randn(1, 10, 24))


def test_registry():
    assert get_model_classes("conditionnet") == (ConditionNetConfig, ConditionNet)
    assert isinstance(build_model(tiny()), ConditionNet)
    with pytest.raises(ValueError, match="registered models"):
        get_model_classes("nope")
    # one registry for every model; `conditionnet train` takes only those with the triplet interface
    assert set(MODELS) == {"conditionnet", "dino_mlp", "clip_mlp", "fino_net", "tp_vqa"}
    from conditionnet.models import triplet_models
    from conditionnet.runs.config import ConfigError, load_config

    assert triplet_models() == ["conditionnet", "dino_mlp"]
    with pytest.raises(ConfigError, match="not trained by `conditionnet train`"):
        load_config(None, ["model_type=fino_net"])


def test_first_token_only_matches_the_full_encoder():
    """The Condition Transformer's shortcut (last block for token 0 only) computes exactly E of the full pass."""
    import torch

    from conditionnet.models.conditionnet.configuration_conditionnet import ConditionNetConfig
    from conditionnet.models.conditionnet.modeling_conditionnet import Encoder

    torch.manual_seed(0)
    cfg = ConditionNetConfig(width=32, num_heads=4, dropout=0.0)
    enc = Encoder(cfg, depth=3).eval()
    x = torch.randn(5, 17, 32)
    full = enc(x)
    short = enc(x, first_token_only=True)
    assert short.shape == (5, 1, 32)
    torch.testing.assert_close(short[:, 0], full[:, 0], rtol=1e-5, atol=1e-5)
    # and the shortcut does not ignore the other tokens: changing one changes E
    x2 = x.clone()
    x2[:, 9] += torch.randn(32)  # not a constant shift: LayerNorm would remove that
    assert not torch.allclose(enc(x2, first_token_only=True)[:, 0], short[:, 0])


@pytest.mark.parametrize("depth", [1, 2, 3])
def test_shared_tokens_projected_once_match_one_sequence_per_action(depth):
    """forward_prefixed (first block's q/k/v of the shared tokens computed once per frame) gives, for every
    (frame, action), token 0's output of the plain pass over [prefix, shared...]."""
    from conditionnet.models.conditionnet.modeling_conditionnet import Encoder

    torch.manual_seed(0)
    enc = Encoder(ConditionNetConfig(width=32, num_heads=4, dropout=0.0), depth=depth).eval()
    prefix, shared = torch.randn(3, 5, 32), torch.randn(3, 11, 32)
    out = enc.forward_prefixed(prefix, shared)
    assert out.shape == (15, 1, 32)
    for n in range(3):
        for a in range(5):
            plain = enc(torch.cat([prefix[n, a][None, None], shared[n][None]], dim=1))[0, 0]
            torch.testing.assert_close(out[n * 5 + a, 0], plain, rtol=1e-5, atol=1e-5)
    # gradients reach the shared tokens through every action (training calls the same path)
    shared.requires_grad_(True)
    enc.forward_prefixed(prefix, shared).sum().backward()
    assert shared.grad is not None and shared.grad.abs().sum() > 0
