"""What `conditionnet experiments` runs: the rows of the paper's Tables I-III and their settings.

A row is one model or variant, trained and evaluated once per seed. `kind` picks how it runs:

- `triplet`: the ConditionNET trainer (`conditionnet train`) with `overrides` (ablation switches,
  `model_type=dino_mlp`, `data.paraphrase=false`), then scored on the validation split;
- `dino_frame` / `clip_mlp`: the per-frame MLP path in `conditionnet.training.frame`;
- `fino_net`: 8-frame windows, binary success/failure (`conditionnet.training.fino_net`);
- `tp_vqa`: zero-shot VQA on predicate questions (`conditionnet.models.tp_vqa`), one run.

`tables` says where a row appears: `quantitative` (Table I, canonical validation text), `ablation`
(Table II) and `robustness` (Table III), both validated on held-out paraphrases as in the paper.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

KINDS = ("triplet", "dino_frame", "clip_mlp", "fino_net", "tp_vqa")
TABLES = ("quantitative", "ablation", "robustness")


class ExperimentConfigError(ValueError):
    """A bad experiments config; the message names the file and key."""


@dataclass
class RowSpec:
    name: str  # run directory name, [a-z0-9_]
    label: str  # as printed in the tables
    kind: str = "triplet"
    tables: list[str] = field(default_factory=lambda: ["quantitative"])
    overrides: list[str] = field(default_factory=list)  # `conditionnet train` key=value (triplet rows)
    seeded: bool = True  # False: one run (TP-VQA has no training)
    paraphrase: bool = True  # train with (training-partition) paraphrases

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ExperimentConfigError(f"row {self.name}: kind {self.kind!r} unknown; use one of {', '.join(KINDS)}")
        bad = [t for t in self.tables if t not in TABLES]
        if bad:
            raise ExperimentConfigError(f"row {self.name}: tables {bad} unknown; use {', '.join(TABLES)}")
        if not self.name.replace("_", "").isalnum():
            raise ExperimentConfigError(f"row name {self.name!r}: use letters, digits and '_'")

    @property
    def paraphrased_eval(self) -> bool:
        return any(t in self.tables for t in ("ablation", "robustness"))


def default_rows() -> list[RowSpec]:
    return [
        RowSpec("clip_mlp", "CLIP+MLP", "clip_mlp"),
        RowSpec("dino_mlp", "DINO+MLP", "triplet", overrides=["model_type=dino_mlp"]),
        RowSpec("fino_net", "FINO-Net", "fino_net"),
        RowSpec("tp_vqa", "TP-VQA", "tp_vqa", seeded=False),
        RowSpec("conditionnet", "ConditionNET", "triplet", tables=["quantitative", "ablation", "robustness"]),
        RowSpec(
            "no_state_transformer",
            "w/o State Transformer",
            "triplet",
            tables=["ablation"],
            overrides=["model.use_state_transformer=false"],
        ),
        RowSpec(
            "no_condition_transformer",
            "w/o Condition Transformer",
            "triplet",
            tables=["ablation"],
            overrides=["model.use_condition_transformer=false"],
        ),
        RowSpec(
            "no_consistency",
            "w/o L_consistency",
            "triplet",
            tables=["ablation"],
            overrides=["model.use_consistency_loss=false"],
        ),
        RowSpec(
            "no_paraphrase",
            "ConditionNET, no paraphrases in training",
            "triplet",
            tables=["robustness"],
            overrides=["data.paraphrase=false"],
            paraphrase=False,
        ),
        # our addition to the paper's training: measures what the other-action samples change offline
        RowSpec(
            "no_other_action",
            "w/o other-action samples (ours)",
            "triplet",
            tables=["ablation"],
            overrides=["data.other_action_prob=0"],
        ),
    ]


@dataclass
class FrameSettings:
    """The per-frame MLP path (CLIP+MLP, and DINO+MLP with kind dino_frame)."""

    epochs: int = 40
    batch_segments: int = 32
    lr: float = 5e-4
    weight_decay: float = 0.2
    max_steps: int = 0  # 0: no cap
    hidden: int = 512
    depth: int = 2
    dropout: float = 0.1


@dataclass
class FinoSettings:
    image_size: int = 112  # 224 in the authors' code; 112 keeps a CPU run to hours, not days
    filters: list[int] = field(default_factory=lambda: [32, 64, 64])  # authors: 64, 128, 128
    head_hidden: int = 1024
    dropout: float = 0.4
    num_frames: int = 8
    epochs: int = 30
    batch_size: int = 16
    lr: float = 1e-4
    max_steps: int = 0


@dataclass
class LatencySettings:
    enabled: bool = True
    actions: int = 6
    suite: str = "bartending"  # whose task actions TP-VQA grounds into questions (a packaged name or a suite file)
    runs: int = 20
    warmup: int = 3
    image_size: int = 224
    threads: int = 0  # 0: one per physical core
    tiny: bool = False  # tests: tiny architectures instead of the real ones


#: Per run directory: the scores of a finished run, and why a row did not run.
METRICS = "metrics.json"
STATUS = "status.json"


def seeds_for(row: RowSpec, seeds: int) -> list[int]:
    """The training seeds of a row: `seeds` of them, or just 0 for a row without training randomness."""
    return list(range(seeds)) if row.seeded else [0]


@dataclass
class ExperimentConfig:
    seeds: int = 3
    rows: list[RowSpec] = field(default_factory=default_rows)
    train_config: str = ""  # `conditionnet train --config` for triplet rows ("" = its defaults)
    train_overrides: list[str] = field(default_factory=list)  # added to every triplet row
    # model.* overrides per registered model (e.g. conditionnet: [model.width=256], dino_mlp: [model.hidden=256])
    model_overrides: dict[str, list[str]] = field(default_factory=dict)
    text_encoder: str = "minilm"  # for the frame path and paraphrased scoring of triplet rows
    text_path: str = ""
    image_weights: str = ""
    image_dtype: str = "auto"  # encoder precision (conditionnet.precision)
    features: str = "cache"  # "cache" (DINOv2 feature cache) or "synthetic" (tests)
    clip_path: str = ""
    vqa_path: str = ""
    cameras: list[str] = field(default_factory=list)  # empty: all
    paraphrase_bank: str = ""  # suite name or YAML; "" = the dataset's suite
    paraphrase_holdout: float = 0.3  # share of each verb's / object's variants kept for validation only
    paraphrase_split_seed: int = 0
    window: int = 8  # anomaly rule: consecutive mismatching frames
    eval_timelines: int = 2  # timeline plots `conditionnet evaluate` draws per triplet run
    frame: FrameSettings = field(default_factory=FrameSettings)
    fino: FinoSettings = field(default_factory=FinoSettings)
    latency: LatencySettings = field(default_factory=LatencySettings)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _build(cls, data: Any, where: str):
    if data is None:
        return cls()
    if not isinstance(data, dict):
        raise ExperimentConfigError(f"{where}: expected a mapping, got {data!r}")
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ExperimentConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; valid: {', '.join(names)}")
    kwargs = {}
    for key, value in data.items():
        default = (
            names[key].default_factory()
            if names[key].default_factory is not dataclasses.MISSING
            else names[key].default
        )
        if key == "rows":
            if not isinstance(value, list):
                raise ExperimentConfigError(f"{where}.rows: expected a list of rows")
            kwargs[key] = [
                _build(RowSpec, r, f"{where}.rows[{i}]")
                if isinstance(r, dict) and "label" in r
                else _row_by_name(r, f"{where}.rows[{i}]")
                for i, r in enumerate(value)
            ]
        elif dataclasses.is_dataclass(default):
            kwargs[key] = _build(type(default), value, f"{where}.{key}")
        else:
            kwargs[key] = value
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ExperimentConfigError(f"{where}: {exc}") from None


def _row_by_name(entry: Any, where: str) -> RowSpec:
    """A row given by name picks the default row of that name (optionally with changed fields)."""
    rows = {r.name: r for r in default_rows()}
    name = entry.get("name") if isinstance(entry, dict) else entry
    if name not in rows:
        raise ExperimentConfigError(
            f"{where}: unknown row {name!r}; default rows: {', '.join(rows)} (a new row needs name, label and kind)"
        )
    row = rows[name]
    return (
        dataclasses.replace(row, **{k: v for k, v in entry.items() if k != "name"}) if isinstance(entry, dict) else row
    )


def load_experiment_config(path: str | Path | None = None, overrides: dict | None = None) -> ExperimentConfig:
    data: dict = {}
    where = "defaults"
    if path:
        path = Path(path)
        if not path.exists():
            raise ExperimentConfigError(f"{path}: experiments config not found")
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
        where = str(path)
    data.update(overrides or {})
    cfg = _build(ExperimentConfig, data, where)
    if cfg.seeds < 1:
        raise ExperimentConfigError(f"{where}: seeds must be >= 1")
    names = [r.name for r in cfg.rows]
    if len(set(names)) != len(names):
        raise ExperimentConfigError(f"{where}: duplicate row names in {names}")
    return cfg
