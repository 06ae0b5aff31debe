"""Typed training configuration: dataclasses, YAML files and `key=value` command-line overrides.

    cfg = load_config("configs/train_default.yaml", ["optim.lr=1e-3", "model.width=256"])
    save_config(cfg, run_dir / "config.yaml")

Every value is type-checked against the dataclass field it lands in; unknown keys and bad values raise
ConfigError naming the key (and the closest valid key), the expected type and the source (file / CLI).
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from conditionnet.fileio import write_text_atomic
from conditionnet.models.conditionnet.configuration_conditionnet import ConditionNetConfig
from conditionnet.precision import PRECISIONS


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names it and says what is expected."""


@dataclass
class DataConfig:
    batch_size: int = 32  # segments per batch (per process); each contributes one triplet
    swap_prob: float = 0.5  # pre/post swap augmentation probability (paper: 0.5)
    # another action's measured state on the same frames (simulated data only; not in the paper)
    other_action_prob: float = 0.25
    # of those, the share whose sentence for the other action is a hard negative: one of its paraphrases that
    # uses a word marking the frames' own action ("pour from the container" on a pick-up of the bottle), so a
    # word of the running action cannot stand in for the action asked about (not in the paper; 0: off)
    hard_negative_prob: float = 0.0
    # std of Gaussian noise added to each coordinate of a training sample's unit-length sentence embedding,
    # which is then renormalised: the model meets points between the bank's sentences, not only the
    # sentences themselves (0.03 on 384 dimensions: cosine ≈ 0.86 to the clean embedding; not in the paper; 0: off)
    text_noise: float = 0.0
    # sentences per step for the paraphrase-contrastive loss on the text projection (supervised contrastive,
    # Khosla et al. 2020): the bank's sentences of one action are pulled together and those of different
    # actions apart, so an unseen wording lands among its own action's (docs/training.md; not in the
    # paper; 0: off)
    text_contrast: int = 0
    # every unit of a failed segment this many times per epoch (1: the paper's one visit); failures are
    # a quarter of the paper-preset data and a kind such as a spilled pour only a few segments of it
    failure_repeat: int = 1
    relations: str = ""  # suite name or YAML path for the swap relations; "" = the dataset's suite
    paraphrase: bool = True
    paraphrase_bank: str = ""  # suite name or YAML path; "" = the dataset's suite
    max_paraphrases_per_action: int = 256  # distinct sentences embedded per action (sampled if more)
    min_cosine_verb: float = 0.6  # meaning check thresholds (cosine to the canonical sentence)
    min_cosine_object: float = 0.6
    cameras: list[str] = field(default_factory=list)  # empty: every camera of the dataset
    unit: str = "segment_camera"  # "segment_camera": each (segment, camera) is a unit; "segment": random camera
    split_seed: int = 0  # used only when the dataset has no split.json
    val_triplets: int = 64  # fixed validation triplets scored after every epoch (0: off)


@dataclass
class OptimConfig:
    epochs: int = 40
    lr: float = 5e-4
    weight_decay: float = 0.2
    betas: list[float] = field(default_factory=lambda: [0.9, 0.98])
    eps: float = 1e-6
    warmup_epochs: float = 2.0
    min_lr_ratio: float = 0.0  # cosine decays to lr * min_lr_ratio
    grad_clip: float = 1.0  # 0: off
    # AdamW's fused kernel: the same update as the per-parameter loop in one pass over memory (2x faster
    # optimiser step on a CPU); false selects torch's default implementation
    fused: bool = True


@dataclass
class FeatureConfig:
    source: str = "cache"  # "cache": the dataset's feature cache; "synthetic": label-dependent noise (tests)
    image_weights: str = ""  # image encoder weights path; "" = default search (docs/weights.md)
    image_dtype: str = "auto"  # encoder precision (conditionnet.precision): auto = bf16 only where native
    # the backbone's input side in pixels (a multiple of 14): 224 as in the paper; 168 (12 x 12 patches,
    # model.num_patches=144) halves the per-frame cost on a small CPU (docs/results.md, latency)
    image_size: int = 224
    build_if_missing: bool = True  # compute the cache once if the dataset has none
    # augmented views (conditionnet.encoders.augment): training reads views 1..augment_views of the cache
    # (`conditionnet features DATA --augment-views K`) and swaps each training frame for one of its views
    # with probability augment_prob; a frame without a cached view stays clean
    augment_views: int = 0
    augment_prob: float = 0.5
    text_encoder: str = "minilm"  # "minilm" | "mpnet" | "clip" (encoders.text), "hash" in tests
    # the text encoder's folder, or a text adapter (`conditionnet data adapt-text`); a relative path that the run
    # folder holds is read from there (a shipped model's text_adapter/), else from the working directory
    text_path: str = ""
    # the text encoder's weights key (`TextEncoder.cache_key`), recorded by training: the run's text is read with
    # those weights or not at all (a features.text_path folder replaced since gives an error, not other text)
    text_weights: str = ""
    # a text normaliser (`conditionnet data adapt-text --objective canonical`) put in front of the text encoder
    # wherever the run is read (evaluation, monitoring, prediction), never in training: it maps the suite's
    # wordings onto the canonical sentences' embeddings, which the model reads as trained. Read like text_path
    text_normaliser: str = ""
    # with a text normaliser: give each wording the embedding of the canonical sentence it is read as (nearest
    # anchor) instead of the adapted embedding beside it (encoders.text.NormalisedTextEncoder)
    text_snap: bool = False


@dataclass
class TrainConfig:
    model_type: str = "conditionnet"
    model: Any = field(default_factory=ConditionNetConfig)  # the registered config class of model_type
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    features: FeatureConfig = field(default_factory=FeatureConfig)
    seed: int = 0
    amp: str = "auto"  # training precision (conditionnet.precision): auto = bf16 only where native, else fp32
    num_threads: int = 0  # torch intra-op threads; 0 = one per physical core (conditionnet.hardware)
    checkpoint_every_steps: int = 100  # plus one at the end of every epoch
    keep_checkpoints: int = 2
    log_every_steps: int = 10
    stop_after_steps: int = 0  # stop (as if interrupted) after this global step; 0 = off
    progress: bool = True

    def validate(self) -> TrainConfig:
        checks = [
            (self.data.batch_size >= 1, "data.batch_size must be >= 1"),
            (self.features.augment_views >= 0, "features.augment_views must be an integer >= 0 (0: no views)"),
            (0.0 <= self.features.augment_prob <= 1.0, "features.augment_prob must be in [0, 1]"),
            (0.0 <= self.data.swap_prob <= 1.0, "data.swap_prob must be in [0, 1]"),
            (0.0 <= self.data.other_action_prob <= 1.0, "data.other_action_prob must be in [0, 1]"),
            (0.0 <= self.data.hard_negative_prob <= 1.0, "data.hard_negative_prob must be in [0, 1]"),
            (self.data.text_noise >= 0.0, "data.text_noise must be >= 0 (0: off)"),
            (
                self.data.text_contrast == 0 or self.data.text_contrast >= 2,
                "data.text_contrast must be 0 (off) or >= 2 sentences per step (e.g. 128)",
            ),
            (self.data.failure_repeat >= 1, "data.failure_repeat must be an integer >= 1 (1: no oversampling)"),
            (self.optim.epochs >= 1, "optim.epochs must be >= 1"),
            (self.optim.lr > 0, "optim.lr must be > 0"),
            (
                len(self.optim.betas) == 2 and all(0 <= b < 1 for b in self.optim.betas),
                "optim.betas must be two numbers in [0, 1)",
            ),
            (self.optim.warmup_epochs >= 0, "optim.warmup_epochs must be >= 0"),
            (
                self.amp in PRECISIONS,
                f"amp must be one of {', '.join(PRECISIONS)} (auto: bf16 where native, else fp32)",
            ),
            (
                self.features.image_dtype in PRECISIONS,
                f"features.image_dtype must be one of {', '.join(PRECISIONS)} (auto: bf16 where native, else fp32)",
            ),
            (self.num_threads >= 0, "num_threads must be >= 0 (0: one per physical core)"),
            (self.data.unit in ("segment_camera", "segment"), "data.unit must be 'segment_camera' or 'segment'"),
            (self.features.source in ("cache", "synthetic"), "features.source must be 'cache' or 'synthetic'"),
            (
                self.features.image_size >= 14 and self.features.image_size % 14 == 0,
                f"features.image_size must be a positive multiple of the patch size 14, got {self.features.image_size}",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)
        return self


# ---- generic typed (de)serialisation ------------------------------------------------------------


def _model_config_class(model_type: str):
    from conditionnet.models import MODELS, get_model_classes, triplet_models

    try:
        config_class = get_model_classes(model_type)[0]
    except ValueError as exc:
        raise ConfigError(f"model_type: {exc}") from None
    if MODELS[model_type].interface != "triplet":
        raise ConfigError(
            f"model_type: {model_type!r} is not trained by `conditionnet train` (it reads "
            f"{MODELS[model_type].interface.replace('_', ' ')}; `conditionnet experiments` runs it); "
            f"choose one of {', '.join(triplet_models())}"
        )
    return config_class


def _coerce(value: Any, tp: Any, key: str, where: str) -> Any:
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _coerce(value, args[0], key, where)
    if origin in (list, tuple):
        (inner, *_) = typing.get_args(tp) or (Any,)
        if isinstance(value, str):
            text = value.strip()
            value = yaml.safe_load(text) if text.startswith("[") else [v for v in text.split(",") if v.strip()]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: {key} expects a list, got {value!r}")
        return [_coerce(v, inner, f"{key}[{i}]", where) for i, v in enumerate(value)]
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "yes", "1", "on", "false", "no", "0", "off"):
            return value.lower() in ("true", "yes", "1", "on")
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
        raise ConfigError(f"{where}: {key} expects true/false, got {value!r}")
    if tp is int:
        if isinstance(value, bool):
            raise ConfigError(f"{where}: {key} expects an integer, got {value!r}")
        try:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError
            return int(float(value)) if isinstance(value, (str, float)) else int(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: {key} expects an integer, got {value!r}") from None
    if tp is float:
        if isinstance(value, bool):
            raise ConfigError(f"{where}: {key} expects a number, got {value!r}")
        try:
            return float(value)  # also "1e-3", which YAML 1.1 reads as a string
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: {key} expects a number, got {value!r}") from None
    if tp is str:
        if value is None:
            return ""
        if isinstance(value, (dict, list)):
            raise ConfigError(f"{where}: {key} expects a string, got {value!r}")
        return str(value)
    return value


def _from_dict(cls, data: dict, prefix: str, where: str):
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {prefix or 'config'} must be a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    for key in data:
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f"; did you mean {prefix}{close[0]}?" if close else f"; valid keys: {', '.join(names)}"
            raise ConfigError(f"{where}: unknown key {prefix}{key}{hint}")
    kwargs = {}
    for name in names:
        if name not in data:
            continue
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = _from_dict(tp, data[name], f"{prefix}{name}.", where)
        else:
            kwargs[name] = _coerce(data[name], tp, f"{prefix}{name}", where)
    try:
        return cls(**kwargs)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def config_from_dict(data: dict, where: str = "config") -> TrainConfig:
    data = dict(data or {})
    model_type = str(data.get("model_type", "conditionnet"))
    model_cls = _model_config_class(model_type)
    model_data = dict(data.pop("model", None) or {})
    model_data.setdefault("model_type", model_type)
    cfg = _from_dict(TrainConfig, data, "", where)
    cfg.model = _from_dict(model_cls, model_data, "model.", where)
    if cfg.model.model_type != cfg.model_type:
        raise ConfigError(f"{where}: model.model_type {cfg.model.model_type!r} != model_type {cfg.model_type!r}")
    return cfg.validate()


def config_to_dict(cfg: TrainConfig) -> dict:
    return dataclasses.asdict(cfg)


def _set_dotted(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    node = data
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"command line: {key}: {part} is not a section")
    node[parts[-1]] = value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """`key.sub=value` strings; values are YAML scalars/lists and are type-checked later."""
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"command line: override {item!r} must look like key=value (e.g. optim.lr=1e-3)")
        key, raw = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"command line: override {item!r} has an empty key")
        try:
            value = yaml.safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError:
            value = raw
        _set_dotted(data, key, value)
    return data


def load_config(path: str | os.PathLike | None = None, overrides: list[str] | None = None) -> TrainConfig:
    """Defaults, then the YAML file (if any), then the overrides; type-checked at every level."""
    data: dict = {}
    where = "defaults"
    if path:
        path = Path(path)
        if not path.exists():
            raise ConfigError(f"{path}: config file not found")
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"{path}: invalid YAML: {exc}") from None
        where = str(path)
    base = config_from_dict(data, where)  # report file errors against the file
    merged = config_to_dict(base)
    new_type = override_value(overrides or [], "model_type")
    if new_type is not None and str(new_type) != merged.get("model_type"):
        # another model: its own config class, from its defaults (the old model's fields do not apply)
        merged["model_type"], merged["model"] = str(new_type), {}
    merged = apply_overrides(merged, overrides or [])
    return config_from_dict(merged, "command line" if overrides else where)


def override_value(overrides: list[str], key: str, default: Any = None) -> Any:
    """The (YAML-parsed) value the last ``key=value`` override gives ``key``, else ``default``."""
    for item in reversed(list(overrides)):
        k, sep, raw = item.partition("=")
        if sep and k.strip() == key:
            return yaml.safe_load(raw) if raw else raw
    return default


def save_config(cfg: TrainConfig, path: str | os.PathLike) -> Path:
    return write_text_atomic(path, yaml.safe_dump(config_to_dict(cfg), sort_keys=False))
