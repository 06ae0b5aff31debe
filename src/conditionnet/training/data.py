"""Training data: (segment, camera) units, triplet sampling, pre/post swap and paraphrase augmentation.

SegmentUnit of sampling. Every (segment, camera) pair is one training "segment": the paper records each
demonstration with two cameras "to increase variability", so each view is its own sample of the action.
An epoch visits every unit once, in a seeded random order, `batch_size` units per batch; each unit gives
one triplet (I-, I+, a): a pre frame and a post frame drawn uniformly, i.e. one of all pre x post
combinations (paper, Dataset; docs/training.md).

Determinism. Everything random about batch `step` of `epoch` on `rank` comes from a generator seeded by
(seed, epoch, step, rank), so a resumed run replays the same data order from (epoch, step) alone.

Swap augmentation (probability `swap_prob`, only for successful, precondition-met triplets), from the
suite's relations "post-state of A ≡ pre-state of B":
- inverse pair (post A ≡ pre B and post B ≡ pre A, e.g. "pick up X" <-> "place X on Y"):
  the sample becomes (I+, I-, B): I+ is B's precondition, I- is B's effect; it stays in the consistency
  loss (e_B = -e_A is a real transition of B).
- one-way forward (post A ≡ pre B only): (I-, I+, B) with I+ labelled B's precondition and I- unlabelled.
- one-way backward (post C ≡ pre A only): (I-, I+, C) with I- labelled C's effect and I+ unlabelled.
One-way samples leave the consistency loss (their images are not a transition of the new action).
Among the applicable options one is chosen uniformly.

Augmented views (`features.augment_views` K > 0, `features.augment_prob` p): each image of a training
triplet is replaced by one of the K cached augmented views of its frame with probability p
(conditionnet.encoders.augment); labels and text are unchanged, since a view changes the look, not the state.

Other-action samples (probability `other_action_prob`, episodes with measured `conditions` only, i.e.
simulated ones): the same two frames with the text of another task action B, labelled with B's measured
state at each frame (e.g. B unsatisfied while the robot holds an object B does not use). They
generalise the swap beyond the relations table: the monitor asks every action about every frame, and a
"next feasible action" is only as good as the model's answer for actions it is not executing. They leave
the consistency loss (the frames are not a transition of B).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from conditionnet.datasets import EFFECT, PRECONDITION, UNKNOWN_CONDITION, UNSATISFIED, Dataset, Segment
from conditionnet.models.losses import IGNORE_INDEX

log = logging.getLogger(__name__)


# ---- units ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SegmentUnit:
    """One (segment, camera) training unit."""

    episode_id: str
    segment_index: int
    camera: str  # "" = drawn from `cameras` per sample
    segment: Segment
    cameras: tuple[str, ...] = ()
    # the episode's measured per-frame state of every action (EpisodeMeta.conditions), shared by its units
    conditions: Mapping[str, tuple[int, ...]] = field(default_factory=dict, compare=False, repr=False)

    @property
    def key(self) -> str:
        return f"{self.episode_id}/{self.segment_index}/{self.camera}"


def make_units(
    ds: Dataset, episode_ids: Sequence[str], cameras: Sequence[str] | None = None, per_camera: bool = True
) -> list[SegmentUnit]:
    """All usable units of the given episodes: segments with at least one pre and one post frame.

    per_camera=True: one unit per (segment, camera) (default). False: one unit per segment whose camera
    is drawn at random each time it is sampled (`SegmentUnit.camera` is then "", `SegmentUnit.cameras` the choices);
    half the steps per epoch with two cameras, for when the CPU budget is tight.
    """
    cams = list(cameras) if cameras else list(ds.info.cameras)
    unknown = [c for c in cams if c not in ds.info.cameras]
    if unknown:
        raise ValueError(f"camera(s) {unknown} not in dataset {ds.root} (has {list(ds.info.cameras)})")
    units = []
    for eid in episode_ids:
        meta = ds.meta(eid)
        for i, seg in enumerate(meta.segments):
            if seg.pre[1] <= seg.pre[0] or seg.post[1] <= seg.post[0]:
                log.debug("skipping %s segment %d: empty pre or post phase", eid, i)
                continue
            if per_camera:
                units.extend(SegmentUnit(eid, i, cam, seg, conditions=meta.conditions) for cam in cams)
            else:
                units.append(SegmentUnit(eid, i, "", seg, tuple(cams), meta.conditions))
    return units


def repeat_failures(units: Sequence[SegmentUnit], repeat: int) -> list[SegmentUnit]:
    """`units` with each unit of a failed (anomalous) segment listed `repeat` times: an epoch then visits
    it that often, each visit drawing its own paraphrase and other-action sample (and camera, with
    `data.unit=segment`); failed segments are never swapped."""
    return [u for u in units for _ in range(repeat if u.segment.anomalous else 1)]


def pre_label(seg: Segment) -> int:
    return PRECONDITION if seg.precondition_met else UNSATISFIED


def post_label(seg: Segment) -> int:
    return EFFECT if seg.success else UNSATISFIED


# ---- relations (swap) ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SwapOption:
    kind: str  # "inverse" | "forward" | "backward"
    action: str


class Relations:
    """The suite's "post-state of A ≡ pre-state of B" table and the swaps it allows."""

    def __init__(self, pairs: Iterable[tuple[str, str]] = ()):
        self.pairs = {(" ".join(a.split()), " ".join(b.split())) for a, b in pairs}

    def __len__(self) -> int:
        return len(self.pairs)

    def options(self, action: str) -> list[SwapOption]:
        out = []
        for a, b in sorted(self.pairs):
            if a == action:
                kind = "inverse" if (b, a) in self.pairs else "forward"
                out.append(SwapOption(kind, b))
            elif b == action and (b, a) not in self.pairs:
                out.append(SwapOption("backward", a))
        return out

    def actions(self) -> set[str]:
        return {x for pair in self.pairs for x in pair}


def _relations_file(path: Path) -> list:
    """The relations in a YAML file: a suite file (validated, so its errors name the key and the fix) or a
    file with just a `relations` list."""
    import yaml

    data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    if isinstance(data, dict) and "actions" in data:
        from conditionnet.suites import load_suite

        return list(load_suite(path).relations)
    return list(data.get("relations") or []) if isinstance(data, dict) else []


def load_relations(name_or_path: str | None) -> Relations:
    """Relations of a suite (by name, via conditionnet.suites) or a suite YAML file; empty if unknown."""
    if not name_or_path:
        return Relations()
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") and path.exists():
        raw = _relations_file(path)
    else:
        try:
            from conditionnet.suites import load_suite

            raw = list(load_suite(str(name_or_path)).relations)
        except Exception as exc:  # noqa: BLE001 - an unknown suite (imported data) still trains, without swaps
            log.warning("no swap relations for suite %r (%s); pre/post swap augmentation is off", name_or_path, exc)
            return Relations()
    pairs = []
    for i, rel in enumerate(raw or []):
        get = rel.get if isinstance(rel, dict) else (lambda k, r=rel: getattr(r, k, None))
        a, b = get("post_of"), get("pre_of")
        if not a or not b:
            raise ValueError(f"suite {name_or_path}: relations[{i}] needs post_of and pre_of, got {rel!r}")
        pairs.append((str(a), str(b)))
    return Relations(pairs)


# ---- text table --------------------------------------------------------------------------------

# Words that say nothing of which action a sentence asks for.
_FUNCTION_WORDS = frozenset(
    "a an the this that these those it its of on onto in into to from with at by for up down off out over "
    "and or then please now so is be are was your my our some all".split()
)


def content_words(sentence: str) -> set[str]:
    """The lower-cased words of `sentence` less function words ("lift the juice bottle" -> lift, juice, bottle)."""
    return {w for w in re.findall(r"[a-z]+", sentence.lower()) if w not in _FUNCTION_WORDS}


class TextTable:
    """Unique sentences -> one embedding matrix; per action its canonical row and its paraphrase rows."""

    def __init__(self, actions: Iterable[str], bank=None, max_per_action: int = 256, seed: int = 0):
        self.actions = sorted({" ".join(a.split()) for a in actions})
        rng = np.random.default_rng(seed)
        strings: dict[str, int] = {}
        self.canonical: dict[str, int] = {}
        self.paraphrases: dict[str, np.ndarray] = {}
        for action in self.actions:
            sentences = bank.enumerate(action, max_per_action, rng) if bank is not None else [action]
            rows = [strings.setdefault(s, len(strings)) for s in sentences]
            self.canonical[action] = strings.setdefault(action, len(strings))
            self.paraphrases[action] = np.asarray(rows, dtype=np.int64)
        self.strings = list(strings)
        self.embeddings: torch.Tensor | None = None
        self._hard: dict[tuple[str, str], np.ndarray] = {}

    def embed(self, text_encoder, batch_size: int = 256) -> TextTable:
        parts = [text_encoder.encode(self.strings[i : i + batch_size]) for i in range(0, len(self.strings), batch_size)]
        self.embeddings = torch.cat(parts).float() if parts else torch.empty(0, text_encoder.dim)
        return self

    def sample(self, action: str, rng: np.random.Generator, paraphrase: bool) -> int:
        if not paraphrase:
            return self.canonical[action]
        rows = self.paraphrases[action]
        return int(rows[rng.integers(len(rows))])

    def contrast_batch(self, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """`count` (row, action index) draws for the paraphrase-contrastive loss (`data.text_contrast`):
        an action uniformly, then one of its sentences (canonical or paraphrase) uniformly."""
        labels = rng.integers(len(self.actions), size=count)
        rows = np.array([self.sample(self.actions[a], rng, paraphrase=True) for a in labels.tolist()], dtype=np.int64)
        return rows, labels.astype(np.int64)

    def _word_shares(self, action: str) -> dict[str, float]:
        """Content word -> the share of `action`'s sentences (canonical and paraphrases) that use it."""
        rows = [self.canonical[action], *self.paraphrases[action].tolist()]
        counts: dict[str, int] = {}
        for r in rows:
            for w in content_words(self.strings[r]):
                counts[w] = counts.get(w, 0) + 1
        return {w: n / len(rows) for w, n in counts.items()}

    def marker_words(self, action: str, other: str) -> set[str]:
        """Words that mark `action` against `other`: in at least 5 % of `action`'s sentences and at most a
        quarter as often in `other`'s ("lift", "grab" for a pick-up against a pour; not "bottle", which
        both name)."""
        mine, theirs = self._word_shares(action), self._word_shares(other)
        return {w for w, share in mine.items() if share >= 0.05 and theirs.get(w, 0.0) <= share / 4}

    def hard_rows(self, action: str, against: str) -> np.ndarray:
        """The sentences of `action` that use a word marking `against` (maybe none): words of two actions."""
        key = (action, against)
        if key not in self._hard:
            markers = self.marker_words(against, action)
            rows = self.paraphrases[action]
            self._hard[key] = np.asarray(
                [r for r in rows.tolist() if content_words(self.strings[r]) & markers], dtype=np.int64
            )
        return self._hard[key]


# ---- triplets ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TripletSpec:
    """What to load for one sample: two frames of a unit, the text row, labels and the mask."""

    unit: SegmentUnit
    camera: str
    first_frame: int  # the image in the "pre" slot after any swap
    second_frame: int
    text_row: int
    labels: tuple[int, int]
    consistency: bool
    swap: str  # "", a SwapOption kind, or "other" (another action's measured state)
    views: tuple[int, int] = (0, 0)  # augmented view of each image (0: the clean frame; features.augment_views)


def _rng(*keys: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(k) & 0xFFFFFFFF for k in keys]))


class TripletSampler:
    """Seeded, resumable batches of TripletSpecs for one process of `world_size`."""

    def __init__(
        self,
        units: Sequence[SegmentUnit],
        text: TextTable,
        batch_size: int = 32,
        seed: int = 0,
        swap_prob: float = 0.5,
        relations: Relations | None = None,
        paraphrase: bool = True,
        rank: int = 0,
        world_size: int = 1,
        other_action_prob: float = 0.0,
        views: int = 0,
        view_prob: float = 0.0,
        hard_negative_prob: float = 0.0,
    ):
        if not units:
            raise ValueError("no training units: the training split has no segment with pre and post frames")
        self.units = list(units)
        self.text = text
        self.batch_size = batch_size
        self.seed = seed
        self.swap_prob = swap_prob
        self.relations = relations or Relations()
        self.paraphrase = paraphrase
        self.rank, self.world_size = rank, world_size
        self.other_action_prob = other_action_prob
        self.hard_negative_prob = hard_negative_prob
        self.views, self.view_prob = views, view_prob
        known = set(text.actions)
        self._known = known
        self._options = {a: [o for o in self.relations.options(a) if o.action in known] for a in known}

    @property
    def units_per_rank(self) -> int:
        return -(-len(self.units) // self.world_size)

    @property
    def batches_per_epoch(self) -> int:
        return -(-self.units_per_rank // self.batch_size)

    def epoch_units(self, epoch: int) -> list[SegmentUnit]:
        order = _rng(self.seed, epoch, 0xE90C).permutation(len(self.units))
        # Pad by wrapping so every rank gets the same number of units (and batches).
        padded = np.concatenate([order, order[: self.units_per_rank * self.world_size - len(order)]])
        return [self.units[i] for i in padded[self.rank :: self.world_size]]

    def batch(self, epoch: int, step: int) -> list[TripletSpec]:
        units = self.epoch_units(epoch)[step * self.batch_size : (step + 1) * self.batch_size]
        rng = _rng(self.seed, epoch, step, self.rank, 0xBA7C)
        specs = [self.triplet(u, rng) for u in units]
        if self.views > 0:
            # a generator of their own: the triplets are the same as in a run without views
            vrng = _rng(self.seed, epoch, step, self.rank, 0x71E5)
            specs = [replace(s, views=self._draw_views(vrng)) for s in specs]
        return specs

    def _draw_views(self, rng: np.random.Generator) -> tuple[int, int]:
        pre, post = (int(rng.integers(1, self.views + 1)) if rng.random() < self.view_prob else 0 for _ in range(2))
        return pre, post

    def triplet(self, unit: SegmentUnit, rng: np.random.Generator, augment: bool = True) -> TripletSpec:
        seg = unit.segment
        camera = unit.camera or unit.cameras[int(rng.integers(len(unit.cameras)))]
        f_pre = int(rng.integers(seg.pre[0], seg.pre[1]))
        f_post = int(rng.integers(seg.post[0], seg.post[1]))
        action = seg.action
        if augment and self.other_action_prob > 0 and unit.conditions:
            other = self._other_action(unit, action, f_pre, f_post, camera, rng)
            if other is not None:
                return other
        swap_draw = rng.random()
        options = self._options.get(action, []) if augment and not seg.anomalous else []
        if options and swap_draw < self.swap_prob:
            opt = options[int(rng.integers(len(options)))]
            row = self.text.sample(opt.action, rng, self.paraphrase and augment)
            if opt.kind == "inverse":
                return TripletSpec(unit, camera, f_post, f_pre, row, (PRECONDITION, EFFECT), True, opt.kind)
            if opt.kind == "forward":
                return TripletSpec(unit, camera, f_pre, f_post, row, (IGNORE_INDEX, PRECONDITION), False, opt.kind)
            return TripletSpec(unit, camera, f_pre, f_post, row, (EFFECT, IGNORE_INDEX), False, opt.kind)
        row = self.text.sample(action, rng, self.paraphrase and augment)
        return TripletSpec(unit, camera, f_pre, f_post, row, (pre_label(seg), post_label(seg)), not seg.anomalous, "")

    def _other_action(
        self, unit: SegmentUnit, action: str, f_pre: int, f_post: int, camera: str, rng: np.random.Generator
    ) -> TripletSpec | None:
        # draws nothing for episodes without measurements, so their batches stay as without this option
        others = sorted(b for b in unit.conditions if b != action and b in self._known)
        if not others or rng.random() >= self.other_action_prob:
            return None
        b = others[int(rng.integers(len(others)))]
        states = unit.conditions[b]
        labels = tuple(IGNORE_INDEX if states[f] == UNKNOWN_CONDITION else states[f] for f in (f_pre, f_post))
        if labels == (IGNORE_INDEX, IGNORE_INDEX):
            return None
        return TripletSpec(unit, camera, f_pre, f_post, self._other_row(b, action, rng), labels, False, "other")

    def _other_row(self, other: str, action: str, rng: np.random.Generator) -> int:
        # the extra draw only when asked for, so runs without hard negatives replay as before
        if self.paraphrase and self.hard_negative_prob > 0 and rng.random() < self.hard_negative_prob:
            hard = self.text.hard_rows(other, action)
            if len(hard):
                return int(hard[rng.integers(len(hard))])
        return self.text.sample(other, rng, self.paraphrase)

    def fixed_triplets(self, units: Sequence[SegmentUnit], count: int, seed: int) -> list[TripletSpec]:
        """A reproducible set of un-augmented, canonical-text triplets (validation loss)."""
        if count <= 0 or not units:
            return []
        rng = _rng(seed, 0x7A1)
        picks = rng.choice(len(units), size=count, replace=len(units) < count)
        return [self.triplet(units[i], rng, augment=False) for i in picks]


# ---- token sources -----------------------------------------------------------------------------


class TokenSource(Protocol):
    def tokens(self, episode_id: str, camera: str, frame: int) -> torch.Tensor: ...


def _tokens(source: TokenSource, spec: TripletSpec, slot: int) -> torch.Tensor:
    frame = spec.first_frame if slot == 0 else spec.second_frame
    view = spec.views[slot]
    if view:  # a ViewedTokens (conditionnet.features.loading) when the sampler draws views
        return source.view_tokens(view, spec.unit.episode_id, spec.camera, frame)  # type: ignore[attr-defined]
    return source.tokens(spec.unit.episode_id, spec.camera, frame)


def jitter_text(text: torch.Tensor, std: float, generator: torch.Generator) -> torch.Tensor:
    """(B, D) unit sentence embeddings moved by N(0, std²) per coordinate, renormalised (data.text_noise)."""
    noise = torch.randn(text.shape, generator=generator, dtype=torch.float32) * std
    return torch.nn.functional.normalize(text.float() + noise, dim=-1).to(text.dtype)


def collate(specs: Sequence[TripletSpec], source: TokenSource, text: TextTable) -> dict[str, torch.Tensor]:
    """Stack a batch: tokens_pre/tokens_post (B, T, D), text (B, text_dim), labels (B, 2), consistency_mask (B,)."""
    first = [_tokens(source, s, 0) for s in specs]
    second = [_tokens(source, s, 1) for s in specs]
    rows = torch.tensor([s.text_row for s in specs], dtype=torch.long)
    return {
        "tokens_pre": torch.stack([torch.as_tensor(t) for t in first]),
        "tokens_post": torch.stack([torch.as_tensor(t) for t in second]),
        "text": text.embeddings[rows],
        "labels": torch.tensor([s.labels for s in specs], dtype=torch.long),
        "consistency_mask": torch.tensor([s.consistency for s in specs], dtype=torch.bool),
    }
