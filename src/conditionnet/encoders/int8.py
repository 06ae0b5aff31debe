"""The DINOv2 backbone in onnxruntime: an fp32 ONNX export and a statically quantized int8 (QDQ) model.

    from conditionnet.encoders.int8 import load_int8_image_encoder
    enc = load_int8_image_encoder(image_size=224)          # calibrated on rendered simulator frames
    enc = load_int8_image_encoder(calibration="data/sim_paper")   # ... or on a dataset's training frames
    tokens = enc.encode(frames)                            # float32 (B, 257, 384), like ImageEncoder

The int8 model is built once per (weights, image size, quantization recipe, calibration frames) and cached
under ``$CONDITIONNET_CACHE/onnx/`` (default ``~/.cache/conditionnet``); later calls load it. Nothing
here is chosen by the precision policy: int8 runs only where it is asked for by name (docs/weights.md
gives the rule and the figures measured so far).

How the graph is built: the torch `VisionTransformer` is exported with its position embedding already
resampled to the target grid by the torch code itself (a copy of the model whose ``pos_grid`` is the target
grid), so the ONNX graph contains no resize and its tokens equal the torch fp32 encoder's to ~1e-5. The
graph is exported for one image size (a batch axis is dynamic); frames are preprocessed by the same code
as `ImageEncoder`.

What is quantized: the weight matmuls of the transformer blocks (qkv, attention output, MLP; ~90 % of
the FLOPs), per output channel, with uint8 activations whose ranges come from MinMax calibration. The
patch embedding and the two activation-by-activation matmuls of attention stay float: in trial
quantizations measured on held-out simulator frames at 224 px, the patch embedding alone moved the tokens
by 2.7 % relative L2 and the attention matmuls alone by 8.6 %, for ~10 % of the compute.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from conditionnet.encoders.image import PREPROCESS_VERSION, ImageEncoder, _as_uint8_batch
from conditionnet.encoders.onnx_import import cache_dir
from conditionnet.encoders.vit import VisionTransformer
from conditionnet.fileio import atomic_path, write_json_atomic

log = logging.getLogger(__name__)

#: Bump when the exported graph changes (opset, names, what is baked in): part of the cached file names.
EXPORT_VERSION = 1
#: Bump when the quantization procedure changes in a way `QuantRecipe` does not describe.
QUANTIZER_VERSION = 1
OPSET = 17
INPUT_NAME, OUTPUT_NAME = "pixels", "tokens"
#: Linear layers of a block, by the exported node names (/blocks.<i>/<layer>/MatMul).
LINEAR_LAYERS = {"qkv": "attn/qkv", "proj": "attn/proj", "fc1": "mlp/fc1", "fc2": "mlp/fc2"}
#: Rendered simulator frames used for calibration when none are given.
DEFAULT_CALIBRATION_FRAMES = 32
#: The largest max-abs difference between the exported fp32 graph and torch that still counts as a good export.
EXPORT_TOLERANCE = 1e-3


class QuantizationError(RuntimeError):
    """The ONNX export or the quantization failed; the message names the file and what to do."""


def _require_onnxruntime():
    try:
        import onnx  # noqa: F401
        import onnxruntime
    except ImportError as e:  # both are project dependencies; a trimmed environment may lack them
        raise QuantizationError(
            f"the onnxruntime backbone needs the onnx and onnxruntime packages ({e}); "
            "reinstall the project (`pip install -e .`) or `pip install onnx onnxruntime`"
        ) from e
    return onnxruntime


# -- recipe ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class QuantRecipe:
    """How the backbone is quantized; its digest is part of the cached model's name and the cache key.

    ``weights``: ``s8`` (symmetric int8, what VNNI / AMX kernels take) or ``u8`` (asymmetric uint8). Without
    VNNI, onnxruntime multiplies uint8 activations by int8 weights with AVX2's 16-bit pair sums, which
    saturate: in a trial on this project's backbone, the patch embedding alone then moved the tokens by 21 %
    relative L2, against 2.7 % with uint8 weights. `default_recipe` picks by the CPU.
    """

    weights: str = "s8"
    layers: tuple[str, ...] = ("qkv", "proj", "fc1", "fc2")
    fp32_blocks: tuple[int, ...] = ()  # blocks whose linear layers stay float
    calibration_method: str = "minmax"
    per_channel: bool = True

    def __post_init__(self):
        if self.weights not in ("s8", "u8"):
            raise ValueError(f"QuantRecipe.weights must be 's8' or 'u8', got {self.weights!r}")
        unknown = [x for x in self.layers if x not in LINEAR_LAYERS]
        if unknown or not self.layers:
            raise ValueError(f"QuantRecipe.layers: unknown {unknown}; choose from {', '.join(LINEAR_LAYERS)}")
        if self.calibration_method not in ("minmax", "entropy", "percentile"):
            raise ValueError(
                f"QuantRecipe.calibration_method: {self.calibration_method!r} (use minmax, entropy or percentile)"
            )

    def to_dict(self) -> dict:
        return {**asdict(self), "quantizer_version": QUANTIZER_VERSION}

    @property
    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:8]


def default_recipe(cpu=None) -> QuantRecipe:
    """int8 weights where the CPU has VNNI or AMX-INT8 (no saturation there), uint8 weights elsewhere."""
    from conditionnet.hardware import cpu_info

    cpu = cpu or cpu_info()
    return QuantRecipe(weights="s8" if cpu.int8_units else "u8")


# -- calibration frames ------------------------------------------------------------------------------
@dataclass(frozen=True)
class CalibrationSet:
    """uint8 RGB frames and where they came from; ``digest`` identifies the frames themselves."""

    frames: list[np.ndarray]
    source: str
    digest: str = field(default="")

    def __post_init__(self):
        if not self.frames:
            raise ValueError(f"calibration set {self.source}: no frames")
        if not self.digest:
            object.__setattr__(self, "digest", frames_digest(self.frames))

    def __len__(self) -> int:
        return len(self.frames)

    def describe(self) -> dict:
        return {"source": self.source, "frames": len(self.frames), "sha256": self.digest}


def frames_digest(frames: Sequence[np.ndarray]) -> str:
    h = hashlib.sha256()
    for f in frames:
        a = np.ascontiguousarray(f)
        h.update(f"{a.shape}{a.dtype}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def dataset_calibration(
    data_dir: str | os.PathLike, num_frames: int = DEFAULT_CALIBRATION_FRAMES, seed: int = 0
) -> CalibrationSet:
    """Frames spread over a dataset's training episodes (all episodes if it has no split), every camera.

    Training frames only, so a validation score measured on int8 tokens is not scored on calibration frames.
    """
    from conditionnet.datasets import Dataset

    ds = Dataset(data_dir)
    try:
        eids = [e for e in ds.split()["train"] if e in set(ds.episode_ids)]
    except FileNotFoundError:
        eids = ds.episode_ids
    if not eids:
        raise ValueError(f"{data_dir}: no episodes to take calibration frames from")
    rng = np.random.default_rng(seed)
    picks = rng.permutation(len(eids))[:num_frames]
    frames: list[np.ndarray] = []
    i = 0
    while len(frames) < num_frames:  # fewer episodes than frames: take more than one frame per episode
        eid = eids[picks[i % len(picks)]]
        meta = ds.meta(eid)
        cameras = sorted(meta.cameras)
        camera = cameras[i % len(cameras)]  # cameras in turn, so every view is calibrated
        index = int(rng.integers(0, max(1, meta.num_frames)))
        frames.extend(ds.read_frames(eid, camera, [index]))
        i += 1
    return CalibrationSet(frames[:num_frames], f"dataset:{Path(data_dir).resolve()}:seed={seed},frames={num_frames}")


def as_calibration(calibration, cache_root: Path | None = None) -> CalibrationSet:
    """A dataset directory, a `CalibrationSet`, or uint8 frames (e.g. `conditionnet.sim.frames.sim_frames`)."""
    if calibration is None:
        raise ValueError(
            "int8 calibration needs frames: a dataset directory, a CalibrationSet or uint8 frames "
            "(benchmarks/encode.py renders simulator frames with conditionnet.sim.frames.sim_frames)"
        )
    if isinstance(calibration, CalibrationSet):
        return calibration
    if isinstance(calibration, (str, os.PathLike)):
        path = Path(calibration)
        if not (path / "dataset.json").exists():
            raise FileNotFoundError(
                f"calibration {path}: not a conditionnet dataset directory (no dataset.json); "
                "pass a dataset made by `conditionnet sim generate` or `conditionnet data import`, "
                "or pass frames rendered with conditionnet.sim.frames.sim_frames"
            )
        return dataset_calibration(path)
    frames = [f.numpy() if isinstance(f, torch.Tensor) else np.asarray(f) for f in _as_uint8_batch(calibration)]
    return CalibrationSet(frames, f"frames:{len(frames)}")


# -- export and quantization -------------------------------------------------------------------------
def _baked_model(model: VisionTransformer, image_size: int) -> VisionTransformer:
    """A copy whose position embedding is already resampled (by the torch code) to ``image_size``'s grid."""
    g = image_size // model.config.patch_size
    baked = VisionTransformer(replace(model.config, pos_grid=g, image_size=image_size))
    sd = dict(model.state_dict())
    with torch.no_grad():
        sd["pos_embed"] = model.interpolate_pos_encoding(g, g).detach().clone()
    baked.load_state_dict(sd)
    return baked.eval().requires_grad_(False)


def export_onnx(model: VisionTransformer, image_size: int, path: str | os.PathLike) -> Path:
    """Export the fp32 backbone for ``image_size`` to ``path`` (atomically) and check it against torch."""
    ort = _require_onnxruntime()
    if image_size % model.config.patch_size:
        raise ValueError(f"image_size {image_size} must be a multiple of the patch size {model.config.patch_size}")
    baked = _baked_model(model, image_size)
    x = torch.randn(2, 3, image_size, image_size, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        ref = model.eval()(x).numpy()
    path = Path(path)
    with atomic_path(path, suffix=".onnx") as tmp:
        with warnings.catch_warnings():
            # The tracer warns about Python conditions on shapes (the patch-size check, the grid test):
            # they are constant for a graph exported for one image size.
            warnings.simplefilter("ignore")
            torch.onnx.export(
                baked,
                (x[:1],),
                str(tmp),
                input_names=[INPUT_NAME],
                output_names=[OUTPUT_NAME],
                dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
                opset_version=OPSET,
                do_constant_folding=True,
                dynamo=False,  # the dynamo exporter needs onnxscript, which the project does not install
            )
        sess = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
        got = sess.run([OUTPUT_NAME], {INPUT_NAME: x.numpy()})[0]
        diff = float(np.abs(got - ref).max())
        if diff > EXPORT_TOLERANCE:
            raise QuantizationError(
                f"{path}: the exported graph differs from the torch backbone by {diff:.2e} "
                f"(max abs, limit {EXPORT_TOLERANCE:g}); the export is broken, nothing was cached"
            )
    log.info("exported the fp32 backbone for %d px to %s (max abs diff vs torch %.1e)", image_size, path, diff)
    return path


class _Reader:
    """onnxruntime's CalibrationDataReader over preprocessed frames, one frame per call (bounded memory)."""

    def __init__(self, pixels: np.ndarray):
        self.pixels = pixels
        self.i = 0

    def get_next(self):
        if self.i >= len(self.pixels):
            return None
        self.i += 1
        return {INPUT_NAME: self.pixels[self.i - 1 : self.i]}

    def rewind(self):
        self.i = 0


def _nodes_to_quantize(model, recipe: QuantRecipe, depth: int) -> list[str]:
    """Names of the weight MatMuls the recipe quantizes; an error if the graph does not have them all."""
    inits = {t.name for t in model.graph.initializer}
    by_name = {n.name: n for n in model.graph.node}
    names, missing = [], []
    for i in range(depth):
        if i in recipe.fp32_blocks:
            continue
        for layer in recipe.layers:
            name = f"/blocks.{i}/{LINEAR_LAYERS[layer]}/MatMul"
            node = by_name.get(name)
            if node is None or node.op_type != "MatMul" or not any(x in inits for x in node.input):
                missing.append(name)
            else:
                names.append(name)
    if missing:
        raise QuantizationError(
            f"the exported graph lacks the weight MatMuls {missing[:4]}; the exporter's node "
            f"names changed: update LINEAR_LAYERS in {__file__}"
        )
    return names


def quantize_onnx(
    fp32_path: str | os.PathLike, out_path: str | os.PathLike, pixels: np.ndarray, recipe: QuantRecipe, depth: int
) -> Path:
    """Static QDQ quantization of an exported backbone, calibrated on ``pixels`` (normalised, N x 3 x S x S)."""
    _require_onnxruntime()
    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quant_pre_process, quantize_static

    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    method = {
        "minmax": CalibrationMethod.MinMax,
        "entropy": CalibrationMethod.Entropy,
        "percentile": CalibrationMethod.Percentile,
    }[recipe.calibration_method]
    with (
        tempfile.TemporaryDirectory(dir=out_path.parent, prefix=".quantize-") as work,
        atomic_path(out_path, suffix=".onnx") as tmp,
    ):
        pre = Path(work) / "pre.onnx"
        # shape inference and graph clean-up first, as onnxruntime's quantization guide asks
        quant_pre_process(str(fp32_path), str(pre))
        nodes = _nodes_to_quantize(onnx.load(str(pre)), recipe, depth)
        quantize_static(
            str(pre),
            str(tmp),
            _Reader(np.ascontiguousarray(pixels, dtype=np.float32)),
            quant_format=QuantFormat.QDQ,
            op_types_to_quantize=["MatMul"],
            nodes_to_quantize=nodes,
            per_channel=recipe.per_channel,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8 if recipe.weights == "s8" else QuantType.QUInt8,
            calibrate_method=method,
        )
    return out_path


# -- cache -------------------------------------------------------------------------------------------
def _stem(base: ImageEncoder) -> str:
    return f"{base.name}-w{base.weights_sha256[:16]}-{base.image_size}px"


def fp32_onnx_path(base: ImageEncoder, root: Path | None = None) -> Path:
    return (root or cache_dir()) / "onnx" / f"{_stem(base)}-fp32-e{EXPORT_VERSION}.onnx"


def int8_onnx_path(
    base: ImageEncoder, recipe: QuantRecipe, calibration: CalibrationSet, root: Path | None = None
) -> Path:
    return (
        (root or cache_dir())
        / "onnx"
        / (f"{_stem(base)}-int8-q{recipe.digest}-cal{calibration.digest[:12]}-e{EXPORT_VERSION}.onnx")
    )


def ensure_fp32_onnx(base: ImageEncoder, root: Path | None = None) -> Path:
    path = fp32_onnx_path(base, root)
    if not path.exists():
        export_onnx(base.model, base.image_size, path)
    return path


def ensure_int8_onnx(
    base: ImageEncoder, recipe: QuantRecipe, calibration: CalibrationSet, root: Path | None = None
) -> Path:
    """The cached int8 model for these weights, size, recipe and calibration frames; built on first use."""
    path = int8_onnx_path(base, recipe, calibration, root)
    if path.exists():
        return path
    fp32 = ensure_fp32_onnx(base, root)
    log.info(
        "quantizing %s to int8 with %d calibration frames (%s), once, into %s",
        fp32.name,
        len(calibration),
        calibration.source,
        path,
    )
    pixels = base.preprocess(calibration.frames).numpy()
    quantize_onnx(fp32, path, pixels, recipe, base.config.depth)
    import onnxruntime

    write_json_atomic(
        path.with_suffix(".json"),
        {
            "fp32_model": fp32.name,
            "recipe": recipe.to_dict(),
            "calibration": calibration.describe(),
            "onnxruntime": onnxruntime.__version__,
            "export_version": EXPORT_VERSION,
        },
    )
    return path


# -- encoder -----------------------------------------------------------------------------------------
class OnnxImageEncoder(ImageEncoder):
    """The frozen backbone run by onnxruntime, int8 (``dtype="int8"``) or fp32; `ImageEncoder`'s interface.

    Preprocessing and identity (name, weights digest, image size) come from the torch encoder it was built
    from; ``model`` is that fp32 torch module, not what runs.
    """

    def __init__(
        self,
        base: ImageEncoder,
        onnx_path: str | os.PathLike,
        dtype: str,
        recipe: QuantRecipe | None = None,
        calibration: CalibrationSet | None = None,
        threads: int = 0,
    ):
        if dtype not in ("int8", "fp32"):
            raise ValueError(f"OnnxImageEncoder dtype must be 'int8' or 'fp32', got {dtype!r}")
        if dtype == "int8" and (recipe is None or calibration is None):
            raise ValueError("an int8 OnnxImageEncoder needs its recipe and calibration set (they name its features)")
        if base.device.type != "cpu":
            raise ValueError(f"OnnxImageEncoder runs on the CPU; build it from a CPU encoder, not {base.device}")
        super().__init__(base.model, base.source, dtype="fp32", device="cpu")
        self.dtype = dtype
        self.requested_dtype = dtype
        self.onnx_path = Path(onnx_path)
        self.recipe = recipe
        self.calibration = calibration.describe() if calibration is not None else None
        self.session = _session(self.onnx_path, threads)
        self.threads = self.session.get_session_options().intra_op_num_threads

    @property
    def cache_key(self) -> str:
        if self.dtype == "fp32":  # the same tokens as the torch fp32 encoder (to ~1e-5): the same features
            return super().cache_key
        return (
            f"{self.name}-w{self.weights_sha256[:16]}-{self.image_size}px-int8-q{self.recipe.digest}"
            f"-cal{self.calibration['sha256'][:12]}-prep{PREPROCESS_VERSION}-pos{self.config.interpolate_offset:g}"
        )

    def describe(self) -> dict:
        import onnxruntime

        d = super().describe()
        d.update(
            dtype=self.dtype,
            requested_dtype=self.requested_dtype,
            cache_key=self.cache_key,
            runtime=f"onnxruntime {onnxruntime.__version__}",
            onnx_model=str(self.onnx_path),
            threads=self.threads,
        )
        if self.dtype == "int8":
            d.update(quantization=self.recipe.to_dict(), calibration=self.calibration)
        return d

    def __repr__(self) -> str:
        return f"OnnxImageEncoder({self.cache_key}, source={self.source}, model={self.onnx_path.name})"

    def forward_preprocessed(self, x: torch.Tensor) -> torch.Tensor:
        s = self.image_size
        if tuple(x.shape[1:]) != (3, s, s):
            raise ValueError(
                f"{self.onnx_path.name} was exported for (B, 3, {s}, {s}) input, got {tuple(x.shape)}; "
                f"use preprocess() or build the encoder with image_size={x.shape[-1]}"
            )
        arr = np.ascontiguousarray(x.detach().to("cpu", torch.float32).numpy())
        return torch.from_numpy(self.session.run([OUTPUT_NAME], {INPUT_NAME: arr})[0])


def _session(path: Path, threads: int = 0):
    ort = _require_onnxruntime()
    from conditionnet.hardware import default_threads

    if threads < 0:
        raise ValueError(f"threads must be >= 0 (0: one per physical core), got {threads}")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads or default_threads()
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    # onnxruntime's pool spins between calls by default; on a shared 2-core machine that takes the CPU from
    # the other processes, the same reason OMP_WAIT_POLICY=PASSIVE is set for torch (conditionnet.hardware).
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.log_severity_level = 3
    try:
        return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # a torn or foreign file in the cache: say which one and how to recover
        raise QuantizationError(f"{path}: onnxruntime cannot load it ({e}); delete the file and it is rebuilt") from e


def build_onnx_encoder(
    base: ImageEncoder,
    dtype: str = "int8",
    calibration=None,
    recipe: QuantRecipe | None = None,
    threads: int = 0,
    cache_root: Path | None = None,
) -> OnnxImageEncoder:
    """The onnxruntime encoder for ``base``'s weights and image size (``dtype`` int8 or fp32), cached.

    ``calibration``: None (rendered simulator frames), a dataset directory, a `CalibrationSet` or uint8 frames.
    """
    if dtype == "fp32":
        return OnnxImageEncoder(base, ensure_fp32_onnx(base, cache_root), "fp32", threads=threads)
    if dtype != "int8":
        raise ValueError(f"dtype must be 'int8' or 'fp32', got {dtype!r}")
    cal = as_calibration(calibration, cache_root)
    recipe = recipe or default_recipe()
    path = ensure_int8_onnx(base, recipe, cal, cache_root)
    return OnnxImageEncoder(base, path, "int8", recipe=recipe, calibration=cal, threads=threads)


def load_int8_image_encoder(
    weights=None,
    image_size: int = 224,
    calibration=None,
    recipe: QuantRecipe | None = None,
    threads: int = 0,
    cache_root: Path | None = None,
) -> OnnxImageEncoder:
    """Resolve the weights as `load_image_encoder` does, then build (once) and load the int8 backbone."""
    from conditionnet.encoders.image import load_image_encoder

    base = load_image_encoder(weights=weights, dtype="fp32", image_size=image_size, cache_root=cache_root)
    return build_onnx_encoder(base, "int8", calibration, recipe, threads, cache_root)


def token_agreement(tokens: torch.Tensor, reference: torch.Tensor) -> dict:
    """Relative L2 error ``||t - ref|| / ||ref||`` over all tokens and the per-token cosine (mean, min)."""
    t, r = tokens.double(), reference.double()
    cos = torch.nn.functional.cosine_similarity(t, r, dim=-1)
    return {"rel_l2": float((t - r).norm() / r.norm()), "cos_mean": float(cos.mean()), "cos_min": float(cos.min())}


__all__ = [
    "CalibrationSet",
    "OnnxImageEncoder",
    "QuantRecipe",
    "QuantizationError",
    "as_calibration",
    "build_onnx_encoder",
    "dataset_calibration",
    "default_recipe",
    "export_onnx",
    "load_int8_image_encoder",
    "quantize_onnx",
    "token_agreement",
]
