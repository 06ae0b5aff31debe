"""Pre-cast bf16 inference copies: same outputs as autocast over the fp32 weights, original untouched."""

import torch

from conditionnet.encoders.image import ImageEncoder
from conditionnet.encoders.vit import ViTConfig, VisionTransformer
from conditionnet.models.conditionnet import ConditionNet, ConditionNetConfig
from conditionnet.precision import bf16_autocast_copy
from conditionnet.prediction import Predictor

torch.set_num_threads(1)


def _autocast(fn, *args):
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        return fn(*args).float()


def test_copy_is_bit_identical_under_autocast_and_leaves_the_original_fp32():
    torch.manual_seed(0)
    vit = VisionTransformer(ViTConfig(name="tiny", dim=64, depth=2, num_heads=2, pos_grid=4, image_size=28)).eval()
    x = torch.randn(3, 3, 28, 28)
    fast = bf16_autocast_copy(vit)
    assert torch.equal(_autocast(vit, x), _autocast(fast, x))
    assert fast.blocks[0].attn.qkv.weight.dtype == torch.bfloat16
    assert fast.blocks[0].norm1.weight.dtype == torch.float32  # autocast runs norms in fp32
    assert all(p.dtype == torch.float32 for p in vit.parameters())


def test_image_encoder_bf16_matches_autocast_over_its_fp32_model():
    torch.manual_seed(1)
    vit = VisionTransformer(ViTConfig(name="tiny", dim=32, depth=1, num_heads=2, pos_grid=4, image_size=28))
    enc = ImageEncoder(vit, "test", dtype="bf16")
    images = torch.randint(0, 256, (2, 28, 28, 3), dtype=torch.uint8)
    assert torch.equal(enc.encode(images), _autocast(enc.model, enc.preprocess(images)))
    assert all(p.dtype == torch.float32 for p in enc.model.parameters())  # digest and fp32 users unchanged


def test_predictor_bf16_matches_autocast_and_snapshots_the_weights():
    cfg = ConditionNetConfig(width=32, num_heads=4, token_dim=24, text_dim=16, head_hidden=32, num_patches=16,
                             dropout=0.0)
    torch.manual_seed(2)
    model = ConditionNet(cfg).eval()
    pred = Predictor(model, None, amp="bf16")
    tokens, text = torch.randn(2, cfg.num_tokens, cfg.token_dim), torch.randn(3, cfg.text_dim)
    expected = torch.softmax(_autocast(model.predict_frames, tokens, text), -1).numpy()
    got = pred.condition(pred.encode_state(tokens), text)
    assert (got == expected).all()
    assert all(p.dtype == torch.float32 for p in model.parameters())
    assert Predictor(model, None, amp="fp32")._infer is model  # nothing to pre-cast without autocast
