"""The precision policy (auto = bf16 only where native) on faked CPUs, and the pre-cast inference copies."""

import logging

import pytest
import torch

from conditionnet.encoders.image import ImageEncoder
from conditionnet.encoders.vit import VisionTransformer, ViTConfig
from conditionnet.hardware import CpuInfo, _read_cpuinfo, configure_openmp, configure_threads, default_threads
from conditionnet.models.conditionnet import ConditionNet, ConditionNetConfig
from conditionnet.precision import PrecisionError, autocast, autocast_copy, choose_precision, resolve_precision
from conditionnet.prediction import Predictor
from conditionnet.runs.config import ConfigError, load_config

torch.set_num_threads(1)

AVX2 = CpuInfo(
    model="AMD EPYC", flags=frozenset({"avx2", "fma"}), torch_capability="AVX2", physical_cores=2, logical_cpus=2
)
ZEN4 = CpuInfo(
    model="AMD EPYC 9004",
    flags=frozenset({"avx2", "avx512f", "avx512_bf16", "avx512_vnni"}),
    torch_capability="AVX512",
    physical_cores=2,
    logical_cpus=4,
)
SAPPHIRE = CpuInfo(
    model="Xeon",
    flags=frozenset({"avx512f", "avx512_bf16", "amx_bf16", "amx_int8", "amx_tile"}),
    torch_capability="AVX512",
    physical_cores=4,
    logical_cpus=8,
)
AVX512_NO_BF16 = CpuInfo(model="Xeon Skylake", flags=frozenset({"avx512f", "avx512bw"}), torch_capability="AVX512")


@pytest.mark.parametrize(
    "cpu, expected", [(AVX2, "fp32"), (AVX512_NO_BF16, "fp32"), (ZEN4, "bf16"), (SAPPHIRE, "bf16")]
)
def test_auto_is_bf16_only_where_the_cpu_has_native_bf16(cpu, expected):
    choice = choose_precision("auto", "cpu", cpu=cpu)
    assert choice.precision == expected
    assert choice.requested == "auto" and choice.reason
    assert resolve_precision("auto", cpu=cpu) == expected


def test_capped_kernel_libraries_count_as_no_native_bf16():
    from dataclasses import replace

    assert not replace(ZEN4, onednn_max_isa="AVX2").native_bf16  # ONEDNN_MAX_CPU_ISA=AVX2
    assert not replace(ZEN4, torch_capability="AVX2").native_bf16  # ATEN_CPU_CAPABILITY=avx2
    assert replace(SAPPHIRE, onednn_max_isa="AVX512_CORE_BF16").bf16_units == ("avx512_bf16",)  # AMX capped off
    assert replace(ZEN4, onednn_max_isa="ALL").native_bf16
    assert choose_precision("auto", cpu=replace(ZEN4, onednn_max_isa="AVX2")).precision == "fp32"


def test_cpu_classes_and_int8_units():
    assert (AVX2.cpu_class, ZEN4.cpu_class, SAPPHIRE.cpu_class, AVX512_NO_BF16.cpu_class) == (
        "avx2",
        "avx512_bf16",
        "amx",
        "avx512",
    )
    assert AVX2.int8_units == () and "avx512_vnni" in ZEN4.int8_units and "amx_int8" in SAPPHIRE.int8_units
    arm = CpuInfo(arch="aarch64", flags=frozenset({"bf16", "asimd"}), torch_capability="DEFAULT")
    assert not arm.native_bf16 and arm.cpu_class == "other"  # not measured there: fp32
    assert "AVX2" in AVX2.describe() and AVX2.to_dict()["cpu_class"] == "avx2"


def test_explicit_precisions_are_honoured_and_emulated_bf16_warns(caplog):
    with caplog.at_level(logging.WARNING, logger="conditionnet.precision"):
        assert choose_precision("bf16", cpu=AVX2).precision == "bf16"
    assert "emulated" in caplog.text
    assert choose_precision("fp32", cpu=SAPPHIRE).precision == "fp32"
    with pytest.raises(PrecisionError, match="only supported on CUDA"):
        choose_precision("fp16", "cpu", cpu=AVX2)
    with pytest.raises(PrecisionError, match="auto, fp32, bf16"):
        choose_precision("int4", cpu=AVX2)


def test_cuda_rule_without_a_gpu():
    assert choose_precision("auto", "cuda:0", cuda_bf16=True).precision == "bf16"
    assert choose_precision("auto", "cuda", cuda_bf16=False).precision == "fp16"
    assert choose_precision("auto", "cuda", purpose="training", cuda_bf16=False).precision == "fp32"
    assert choose_precision("fp16", "cuda", cuda_bf16=False).precision == "fp16"


def test_training_config_accepts_auto_and_rejects_unknown_precisions():
    cfg = load_config(None, [])
    assert cfg.amp == "auto" and cfg.features.image_dtype == "auto"
    with pytest.raises(ConfigError, match="amp must be one of"):
        load_config(None, ["amp=float8"])
    with pytest.raises(ConfigError, match="features.image_dtype"):
        load_config(None, ["features.image_dtype=half"])


def test_thread_rule_is_one_per_physical_core(tmp_path):
    assert default_threads(AVX2) == 2 and default_threads(SAPPHIRE) == 4  # hyper-threads not counted
    before = torch.get_num_threads()
    try:
        assert configure_threads(0, cpu=CpuInfo(physical_cores=1)) == 1 and torch.get_num_threads() == 1
        assert configure_threads(2) == 2 and torch.get_num_threads() == 2
        with pytest.raises(ValueError):
            configure_threads(-1)
    finally:
        torch.set_num_threads(before)
    # two logical CPUs on one core (hyper-threads) and a second core: 2 physical cores
    text = "\n\n".join(
        f"processor\t: {i}\nmodel name\t: Test CPU\nflags\t\t: avx2 fma\nphysical id\t: 0\ncore id\t\t: {core}"
        for i, core in enumerate((0, 0, 1, 1))
    )
    (tmp_path / "cpuinfo").write_text(text + "\n")
    model, flags, cores = _read_cpuinfo(tmp_path / "cpuinfo")
    assert model == "Test CPU" and "avx2" in flags
    assert cores in (1, 2)  # 2 when this process may run on CPUs 0-3; fewer under a tighter affinity


def test_openmp_is_told_to_sleep_unless_the_user_chose():
    env = {}
    configure_openmp(env)
    assert env["OMP_WAIT_POLICY"] == "PASSIVE"
    env = {"OMP_WAIT_POLICY": "ACTIVE"}
    configure_openmp(env)
    assert env["OMP_WAIT_POLICY"] == "ACTIVE"


def _autocast(fn, *args):
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        return fn(*args).float()


def test_copy_is_bit_identical_under_autocast_and_leaves_the_original_fp32():
    torch.manual_seed(0)
    vit = VisionTransformer(ViTConfig(name="tiny", dim=64, depth=2, num_heads=2, pos_grid=4, image_size=28)).eval()
    x = torch.randn(3, 3, 28, 28)
    fast = autocast_copy(vit, "bf16")
    assert torch.equal(_autocast(vit, x), _autocast(fast, x))
    assert fast.blocks[0].attn.qkv.weight.dtype == torch.bfloat16
    assert fast.blocks[0].norm1.weight.dtype == torch.float32  # autocast runs norms in fp32
    assert all(p.dtype == torch.float32 for p in vit.parameters())
    assert autocast_copy(vit, "fp32") is vit
    with pytest.raises(PrecisionError, match="resolve 'auto' first"):
        autocast("auto")


def test_image_encoder_bf16_matches_autocast_over_its_fp32_model():
    torch.manual_seed(1)
    vit = VisionTransformer(ViTConfig(name="tiny", dim=32, depth=1, num_heads=2, pos_grid=4, image_size=28))
    enc = ImageEncoder(vit, "test", dtype="bf16")
    images = torch.randint(0, 256, (2, 28, 28, 3), dtype=torch.uint8)
    assert torch.equal(enc.encode(images), _autocast(enc.model, enc.preprocess(images)))
    assert all(p.dtype == torch.float32 for p in enc.model.parameters())  # digest and fp32 users unchanged
    auto = ImageEncoder(vit, "test")  # the default is the policy's choice for this machine
    assert auto.requested_dtype == "auto" and auto.dtype == resolve_precision("auto")
    assert f"-{auto.dtype}-" in auto.cache_key and auto.describe()["requested_dtype"] == "auto"


def test_predictor_bf16_matches_autocast_and_snapshots_the_weights():
    cfg = ConditionNetConfig(
        width=32, num_heads=4, token_dim=24, text_dim=16, head_hidden=32, num_patches=16, dropout=0.0
    )
    torch.manual_seed(2)
    model = ConditionNet(cfg).eval()
    pred = Predictor(model, None, amp="bf16")
    tokens, text = torch.randn(2, cfg.num_tokens, cfg.token_dim), torch.randn(3, cfg.text_dim)
    expected = torch.softmax(_autocast(model.predict_frames, tokens, text), -1).numpy()
    got = pred.condition(pred.encode_state(tokens), text)
    assert (got == expected).all()
    assert all(p.dtype == torch.float32 for p in model.parameters())
    assert Predictor(model, None, amp="fp32")._infer is model  # nothing to pre-cast without autocast
    assert Predictor(model, None).amp == resolve_precision("auto")  # the hardware decides, not the run
