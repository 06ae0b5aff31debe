"""The Condition Transformer's per-frame sharing (`forward_prefixed`) against the plain per-action pass.

For each (frame, action) the plain pass runs the Condition Transformer over [s_a, f1^ ... fL^]; the
shortcut computes the patch tokens' attention among themselves once per frame and merges each action's
key into it by log-sum-exp. Both must give the same logits (fp32: to float rounding; bf16 autocast: to
bf16 rounding), at the paper's width and both input sizes.
"""

from __future__ import annotations

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from conditionnet.models.conditionnet import ConditionNet, ConditionNetConfig
from conditionnet.models.conditionnet.modeling_conditionnet import Encoder, SelfAttention

torch.set_num_threads(1)


def _model(num_patches: int, sharpen: float = 3.0, **kw) -> ConditionNet:
    """Paper-sized model, random weights; the attention made peakier than at init (scores x sharpen^2),
    as in a trained model, so the merge weights range from ~0 to ~1."""
    torch.manual_seed(0)
    model = ConditionNet(ConditionNetConfig(num_patches=num_patches, dropout=0.0, **kw)).eval()
    with torch.no_grad():
        for block in model.condition_transformer.blocks:
            w = block.attn.qkv.weight
            w[: 2 * w.shape[1]] *= sharpen  # queries and keys
            block.attn.qkv.bias.normal_(0, 0.5)
            block.attn.proj.bias.normal_(0, 0.5)
    return model


def _plain_logits(model: ConditionNet, state, text: torch.Tensor) -> torch.Tensor:
    """One full Condition Transformer pass per (frame, action) over [s_a, f1^ ... fL^], every output token."""
    _, feats = state
    s = model.text_proj(text)  # (A, W)
    rows = []
    for n in range(feats.shape[0]):
        seqs = torch.cat([s[:, None], feats[n][None].expand(s.shape[0], -1, -1)], dim=1)  # (A, 1+L, W)
        rows.append(model.head(model.condition_transformer(seqs)[:, 0]))
    return torch.stack(rows)


@pytest.mark.parametrize("num_patches", [256, 144])  # 224 px and 168 px inputs
@pytest.mark.parametrize("frames,actions", [(1, 6), (2, 2), (3, 5)])
def test_condition_equals_the_plain_pass_in_fp32(num_patches, frames, actions):
    model = _model(num_patches)
    g = torch.Generator().manual_seed(frames * 10 + actions)
    tokens = torch.randn(frames, num_patches + 1, 384, generator=g)
    text = torch.randn(actions, 384, generator=g)
    with torch.no_grad():
        state = model.encode_state(tokens)
        fast = model.condition(state, text)
        plain = _plain_logits(model, state, text)
    assert fast.shape == (frames, actions, 3)
    torch.testing.assert_close(fast, plain, rtol=1e-5, atol=1e-5)
    assert plain.std() > 0.1  # the logits vary: a degenerate model would pass any comparison


@pytest.mark.parametrize("num_patches", [256, 144])
def test_condition_stays_within_bf16_rounding_of_the_plain_pass_under_autocast(num_patches):
    model = _model(num_patches)
    g = torch.Generator().manual_seed(1)
    tokens = torch.randn(2, num_patches + 1, 384, generator=g)
    text = torch.randn(6, 384, generator=g)
    with torch.no_grad():
        state = model.encode_state(tokens)
        reference = _plain_logits(model, state, text)  # fp32
        with torch.autocast("cpu", dtype=torch.bfloat16):
            state = model.encode_state(tokens)
            fast = model.condition(state, text).float()
            plain = _plain_logits(model, state, text).float()
    err_fast, err_plain = (fast - reference).abs().max(), (plain - reference).abs().max()
    assert err_plain > 0  # autocast really ran in bf16
    torch.testing.assert_close(fast, plain, rtol=0.05, atol=0.05)
    assert err_fast <= 2 * err_plain + 0.01


def test_merged_attention_equals_attention_over_each_sequence():
    # one attention layer, a wide range of scores (the action key dominating some queries, absent for others)
    torch.manual_seed(0)
    attn = SelfAttention(ConditionNetConfig(width=48, num_heads=6, dropout=0.0)).eval()
    n, a, length = 2, 4, 9
    qkv_prefix, qkv_shared = torch.randn(n, a, 3 * 48) * 4, torch.randn(n, length, 3 * 48) * 4
    y_prefix, y_shared = attn.forward_prefixed(qkv_prefix, qkv_shared)
    assert y_prefix.shape == (n, a, 48) and y_shared.shape == (n, a, length, 48)
    for i in range(n):
        for j in range(a):
            qkv = torch.cat([qkv_prefix[i, j][None], qkv_shared[i]])[None]  # (1, 1+L, 3W)
            plain = attn(None, qkv=qkv)[0]
            torch.testing.assert_close(y_prefix[i, j], plain[0], rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(y_shared[i, j], plain[1:], rtol=1e-5, atol=1e-5)


def test_training_through_the_shortcut_matches_the_plain_gradients():
    torch.manual_seed(0)
    enc = Encoder(ConditionNetConfig(width=32, num_heads=4, dropout=0.0), depth=2).train()
    prefix = torch.randn(2, 3, 32, requires_grad=True)
    shared = torch.randn(2, 7, 32, requires_grad=True)
    enc.forward_prefixed(prefix, shared).pow(2).sum().backward()
    fast = [prefix.grad.clone(), shared.grad.clone()] + [p.grad.clone() for p in enc.parameters()]
    for t in [prefix, shared, *enc.parameters()]:
        t.grad = None
    seqs = torch.cat([prefix.reshape(6, 1, 32), shared[:, None].expand(-1, 3, -1, -1).reshape(6, 7, 32)], dim=1)
    enc(seqs)[:, :1].pow(2).sum().backward()
    plain = [prefix.grad, shared.grad] + [p.grad for p in enc.parameters()]
    for x, y in zip(fast, plain):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5)


def _flop_counter() -> FlopCounterMode:
    """Counts matmuls, and the fused CPU attention kernel too (the counter has no formula for it)."""
    from torch.utils.flop_counter import sdpa_flop_count

    def sdpa(query, key, value, *args, out_shape=None, **kwargs):
        return sdpa_flop_count(query, key, value)

    return FlopCounterMode(
        display=False, custom_mapping={torch.ops.aten._scaled_dot_product_flash_attention_for_cpu: sdpa}
    )


def test_the_shortcut_does_less_work_per_step():
    # 1 frame x 6 actions at 224 px: the first block's patch attention and output projection run once
    model = _model(256)
    tokens, text = torch.randn(1, 257, 384), torch.randn(6, 384)
    ct = model.condition_transformer
    with torch.no_grad():
        state = model.encode_state(tokens)
        with _flop_counter() as fast:
            model.condition(state, text)
        with _flop_counter() as plain:  # the shared tokens' q/k/v once, attention per action
            s = model.text_proj(text)
            seqs = torch.cat([s[:, None], state[1].expand(6, -1, -1)], dim=1)
            project = lambda t: ct.blocks[0].attn.qkv(ct.blocks[0].ln_1(t))  # noqa: E731
            qkv_shared = project(state[1])
            first_qkv = torch.cat([project(s)[:, None], qkv_shared.expand(6, -1, -1)], dim=1)
            model.head(ct(seqs, first_token_only=True, first_qkv=first_qkv)[:, 0])
    saved = plain.get_total_flops() - fast.get_total_flops()
    # per action, two L x L x W products and the L x W x W projection (five of six actions saved), less
    # the per-frame projection split per head and the per-action merge
    expected = 2 * (5 * (2 * 256 * 256 * 384 + 256 * 384 * 384))
    assert 0.8 * expected < saved < 1.05 * expected
