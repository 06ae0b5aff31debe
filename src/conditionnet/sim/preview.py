"""Contact sheet of a generated dataset: a few episodes, frames from each phase, labelled."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from conditionnet.fileio import atomic_path

PHASE_COLOURS = {"pre": (200, 60, 60), "core": (90, 90, 90), "post": (40, 150, 60)}


def _pick_segments(ds, count: int) -> list[tuple[str, int]]:
    """(episode, segment) pairs: successes of different actions first, then one per failure kind."""
    pairs = [(eid, i, seg) for eid in ds.episode_ids for i, seg in enumerate(ds.meta(eid).segments)]
    chosen: list[tuple[str, int]] = []
    seen_actions, seen_kinds = set(), set()
    for eid, i, seg in pairs:
        if not seg.anomalous and seg.action not in seen_actions and len(seen_actions) < max(1, count // 3):
            chosen.append((eid, i))
            seen_actions.add(seg.action)
    for eid, i, seg in pairs:
        if seg.anomalous and seg.failure not in seen_kinds:
            chosen.append((eid, i))
            seen_kinds.add(seg.failure)
    for eid, i, _ in pairs:
        if len(chosen) >= count:
            break
        if (eid, i) not in chosen:
            chosen.append((eid, i))
    return chosen[:count]


def _label(img: np.ndarray, lines: list[tuple[str, tuple[int, int, int]]]):
    from PIL import Image, ImageDraw

    pil = Image.fromarray(img)
    draw = ImageDraw.Draw(pil)
    y = 2
    for text, colour in lines:
        w = int(draw.textlength(text)) + 6
        draw.rectangle([0, y, w, y + 12], fill=colour)
        draw.text((3, y), text, fill=(255, 255, 255))
        y += 13
    return np.asarray(pil)


def _row(seg, picks, images, tile: int, columns: int, title: str | None = None) -> np.ndarray:
    from PIL import Image

    outcome = "success" if not seg.anomalous else f"FAIL: {seg.failure}"
    if not seg.precondition_met:
        outcome += " (pre unmet)"
    tiles = []
    for k, ((index, phase), img) in enumerate(zip(picks, images)):
        small = np.asarray(Image.fromarray(img).resize((tile, tile), Image.BILINEAR))
        lines = [(f"{phase} f{index}", PHASE_COLOURS[phase])]
        if k == 0:
            lines.insert(0, (title or seg.action, (30, 30, 120)))
        if k == len(picks) - 1:
            lines.append((outcome, (40, 150, 60) if not seg.anomalous else (200, 40, 40)))
        tiles.append(_label(small, lines))
    row = np.full((tile, columns * tile, 3), 255, np.uint8)
    strip = np.concatenate(tiles, axis=1)[:, : columns * tile]
    row[:, : strip.shape[1]] = strip
    return row


def _picks(seg, frames_per_phase: int) -> list[tuple[int, str]]:
    picks: list[tuple[int, str]] = []
    for phase in ("pre", "core", "post"):
        start, end = getattr(seg, phase)
        if end <= start:
            continue
        idx = np.linspace(start, end - 1, frames_per_phase).round().astype(int)
        picks += [(int(i), phase) for i in dict.fromkeys(idx.tolist())]
    return picks


def _save(rows: list[np.ndarray], out_path) -> Path:
    from PIL import Image

    sheet = np.concatenate(rows, axis=0)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out, suffix=".png") as tmp:
        Image.fromarray(sheet).save(tmp)
    return out


def contact_sheet(
    dataset_dir: str | os.PathLike,
    out_path: str | os.PathLike,
    episodes: int = 8,
    camera: str | None = None,
    frames_per_phase: int = 2,
    tile: int = 160,
) -> Path:
    """Write a PNG grid: one row per action segment, columns sampled from its pre/core/post frames."""
    from ..datasets import Dataset

    ds = Dataset(dataset_dir)
    if len(ds) == 0:
        raise ValueError(f"{dataset_dir}: no episodes to preview")
    cam = camera or ds.info.cameras[0]
    if cam not in ds.info.cameras:
        raise ValueError(f"camera {cam!r} not in the dataset (has {', '.join(ds.info.cameras)})")
    rows = []
    for eid, index in _pick_segments(ds, episodes):
        seg = ds.meta(eid).segments[index]
        picks = _picks(seg, frames_per_phase)
        images = ds.read_frames(eid, cam, [i for i, _ in picks])
        rows.append(_row(seg, picks, images, tile, frames_per_phase * 3))
    return _save(rows, out_path)


def default_showcase(simulator: str = "bartending") -> list[tuple[str, str]]:
    """A nominal run of the task's first action, then every failure kind once (on the first action that has it)."""
    from .simulators import get_simulator

    sim = get_simulator(simulator)
    cases = [(sim.task[0], "none")]
    seen = set()
    for action, kinds in sim.failures.CATALOGUE.items():
        for kind, _ in kinds:
            if kind not in seen:
                seen.add(kind)
                cases.append((action, kind))
    return cases


def showcase(
    out_path: str | os.PathLike,
    cases: list[tuple[str, str]] | None = None,
    seed: int = 0,
    camera: str = "front",
    frames_per_phase: int = 2,
    tile: int = 160,
    simulator: str = "bartending",
) -> Path:
    """Simulate (action, failure kind) cases of `simulator`'s task now and write what each looks like as a
    labelled sheet."""
    from .config import SceneConfig
    from .episode import EpisodeSpec, run_episode
    from .simulators import get_simulator

    sim = get_simulator(simulator)
    rows = []
    with sim.scene_class(SceneConfig(), seed=seed) as scene:
        for k, (action, kind) in enumerate(cases or default_showcase(simulator)):
            plan = sim.failures.plan(action, kind, np.random.default_rng(seed + k))
            frames: list[np.ndarray] = []
            spec = EpisodeSpec(f"showcase-{k}", seed + k, (action,), 0 if kind != "none" else None, plan)
            result = run_episode(spec, scene=scene, on_frame=lambda f: frames.append(f[camera]))
            seg = result.segments[0].to_segment()
            picks = _picks(seg, frames_per_phase)
            title = f"{action} [{kind}]" if kind != "none" else action
            rows.append(_row(seg, picks, [frames[i] for i, _ in picks], tile, frames_per_phase * 3, title))
    return _save(rows, out_path)
