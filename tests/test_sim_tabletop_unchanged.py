"""The tabletop simulator's episodes stay what they were when its code was shared with the bartending
simulator: labels, measured conditions, events and draws of a few episodes against stored digests.

The episodes: single actions of four skills as the generator plans them (pick up, pour, push nominal; the
place a toppled cup), one whole task (a missed grasp and its aftermath), and planned failures of three
more skills (a spill, a box missed, a stack toppled). The digests cover segments, per-frame
conditions and the episode's `extra`, not raw physics floats. After a deliberate tabletop change (and a
SIMULATOR_VERSION bump), rewrite tests/data/tabletop_episode_digests.json from `_digests()`.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet")

from conditionnet.sim import EpisodeSpec, SceneConfig, run_episode  # noqa: E402
from conditionnet.sim.generate import GenerateConfig, plan_episode  # noqa: E402
from conditionnet.sim.simulators import get_simulator  # noqa: E402

DIGESTS = Path(__file__).parent / "data" / "tabletop_episode_digests.json"
FAILURES = (("pour balls into bowl", "spill"), ("put cube in box", "outside_box"), ("put brick on block", "topple"))


def _specs() -> list[EpisodeSpec]:
    cfg = GenerateConfig(out=Path("unused"), episodes=8, seed=7, suite="tabletop")
    specs = [plan_episode(cfg, i) for i in (0, 1, 2, 3)] + [plan_episode(cfg, 1, whole_task=True)]
    plan = get_simulator("tabletop").failures.plan
    for k, (action, kind) in enumerate(FAILURES):
        specs.append(EpisodeSpec(kind, 3 + k, (action,), 0, plan(action, kind, np.random.default_rng(k))))
    return specs


def _digests() -> dict[str, str]:
    out = {}
    for spec in _specs():
        r = run_episode(spec, SceneConfig(image_size=(32, 32)), render=False, simulator="tabletop")
        blob = {"segments": [s.__dict__ for s in r.segments], "conditions": r.conditions, "extra": r.extra()}
        out[spec.episode_id] = hashlib.sha256(json.dumps(blob, sort_keys=True, default=list).encode()).hexdigest()
    return out


def test_tabletop_episodes_are_unchanged():
    assert _digests() == json.loads(DIGESTS.read_text())
