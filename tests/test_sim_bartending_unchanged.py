"""The bartending simulator's episodes stay what they were when the simulator was shared with the tabletop
suite: labels, measured conditions, events and draws of a few episodes against stored digests.

The digests cover discrete outcomes and seeded draws (segments, per-frame conditions, phases, events, juice
counts, layout and colours), not raw physics floats. After a deliberate bartending change (and a
SIMULATOR_VERSION bump), rewrite tests/data/bartending_episode_digests.json from `_digests()`.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet")

from conditionnet.sim import EpisodeSpec, SceneConfig, failures, run_episode  # noqa: E402
from conditionnet.sim.generate import GenerateConfig, plan_episode  # noqa: E402

DIGESTS = Path(__file__).parent / "data" / "bartending_episode_digests.json"


def _digests() -> dict[str, str]:
    cfg = GenerateConfig(out=Path("unused"), episodes=6, seed=7)
    specs = [plan_episode(cfg, i) for i in (0, 1)] + [plan_episode(cfg, 0, whole_task=True)]
    spill = failures.plan("pour juice into cup", "spill", np.random.default_rng(0))
    specs.append(EpisodeSpec("spill", 3, ("pour juice into cup",), 0, spill))
    out = {}
    for spec in specs:
        r = run_episode(spec, SceneConfig(image_size=(32, 32)), render=False)
        blob = {"segments": [s.__dict__ for s in r.segments], "conditions": r.conditions, "extra": r.extra()}
        out[spec.episode_id] = hashlib.sha256(json.dumps(blob, sort_keys=True, default=list).encode()).hexdigest()
    return out


def test_bartending_episodes_are_unchanged():
    assert _digests() == json.loads(DIGESTS.read_text())
