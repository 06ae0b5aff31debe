"""Frames of the bartending task straight from the simulator, without writing a dataset (e.g. calibration)."""

from __future__ import annotations

import numpy as np

DEFAULT_FRAMES = 32


def sim_frames(
    num_frames: int = DEFAULT_FRAMES,
    seed: int = 0,
    frames_per_scene: int = 4,
    every: int = 15,
    image_size: tuple[int, int] = (224, 224),
) -> list[np.ndarray]:
    """Render frames of the bartending simulator: scene ``seed + k`` starts at task stage ``k mod 6`` and runs
    that stage's action, rendering both cameras every ``every`` ticks, ``frames_per_scene`` frames a scene.

    Each scene has its own randomised poses, colours and light, and the stages put each object in the
    gripper in turn, so a few dozen frames cover what the encoder sees in the data and under the monitor.
    """
    from conditionnet.sim import TASK, BartendingScene, Scenario, SceneConfig, SkillLibrary

    if num_frames < 1 or frames_per_scene < 1 or every < 1:
        raise ValueError("sim_frames: num_frames, frames_per_scene and every must be >= 1")
    library = SkillLibrary()
    out: list[np.ndarray] = []
    k = 0
    while len(out) < num_frames:
        stage = k % len(TASK)
        # TinyRenderer: the generator's renderer (frames drawn like the training data's), and unlike the EGL
        # plugin it prints nothing from C
        config = SceneConfig(image_size=tuple(image_size), renderer="tiny")
        with BartendingScene(config, seed=seed + k, scenario=Scenario(stage=stage)) as scene:
            skill = library.create(TASK[stage], scene)
            motions = [skill.pre, skill.core]
            got, tick = 0, 0
            while got < frames_per_scene and len(out) < num_frames:  # each render adds a frame per camera
                if tick % every == 0:
                    rendered = list(scene.render().values())
                    take = rendered[: min(frames_per_scene - got, num_frames - len(out))]
                    out.extend(take)
                    got += len(take)
                before = scene.state.tick
                if motions and motions[0].step():
                    motions.pop(0)  # finished: the next motion starts on the next tick
                if scene.state.tick == before:  # the effect phase, or an empty motion: keep time moving
                    scene.tick()
                tick += 1
        k += 1
    return out
