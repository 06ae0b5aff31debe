"""A tiny drawn-scene dataset and a tiny image encoder, for tests, benchmarks and smoke runs.

`write_toy_dataset` writes episodes in the real dataset format (DatasetWriter): a grey gripper and a
coloured block on a table; "lift block" moves the block from the table into the gripper, "lower block"
puts it back down. Failed grasps leave the block on the table, so pre and post frames differ exactly
where the labels say they should. Its swap relations (`toy_suite.yaml`) and a paraphrase bank for its two
actions (`toy_paraphrases.yaml`) are written beside the data. `PatchColorEncoder` stands in for DINOv2 with
the same interface (mean colour per patch, projected), so the real feature cache can be exercised in
seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

TOY_RELATIONS_YAML = """\
name: toy
relations:
  - {post_of: lift block, pre_of: lower block}
  - {post_of: lower block, pre_of: lift block}
"""

TOY_PARAPHRASES_YAML = """\
name: toy
verbs:
  - {verb: lift, template: "lift {0}", variants: ["lift the {0}", "raise the {0}", "lift up the {0}"]}
  - {verb: lower, template: "lower {0}", variants: ["lower the {0}", "set down the {0}", "put the {0} down"]}
objects:
  block: [cube, brick]
"""


def _scene(rng: np.random.Generator, size: int, block_in_hand: bool, block_x: float, gripper_x: float) -> np.ndarray:
    img = np.full((size, size, 3), 235, np.uint8)
    img[int(size * 0.75) :, :] = (150, 110, 70)  # table
    gx = int(np.clip(gripper_x + rng.normal(0, 0.01), 0.1, 0.9) * size)
    gy = int(size * (0.2 + rng.normal(0, 0.01)))
    img[max(0, gy - 4) : gy + 4, max(0, gx - 6) : gx + 6] = (90, 90, 90)  # gripper
    if block_in_hand:
        bx, by = gx, gy + 10
    else:
        bx, by = int(np.clip(block_x, 0.1, 0.9) * size), int(size * 0.62)
    img[max(0, by - 10) : by + 10, max(0, bx - 7) : bx + 7] = (30, 160, 60)  # block
    noise = rng.integers(-6, 7, img.shape)
    return np.clip(img.astype(np.int16) + noise, 0, 255).astype(np.uint8)


def write_toy_dataset(
    root: str | Path,
    episodes: int = 12,
    size: int = 64,
    cameras: tuple[str, ...] = ("front", "side"),
    failure_rate: float = 0.3,
    seed: int = 0,
    phase_frames: int = 6,
) -> Path:
    """Episodes of "lift block" then (if it worked) "lower block"; writes split.json."""
    from conditionnet.datasets import DatasetWriter, Segment

    rng = np.random.default_rng(seed)
    writer = DatasetWriter(root, suite="toy", fps=10, cameras=cameras, image_size=(size, size), video="png")
    n = phase_frames
    for e in range(episodes):
        fail = bool(rng.random() < failure_rate) or (failure_rate > 0 and e == 0)
        x0, x1 = rng.uniform(0.2, 0.4), rng.uniform(0.6, 0.8)
        frames, segments = [], []

        def add(in_hand, bx, gx):
            frames.append(
                {
                    c: (
                        _scene(rng, size, in_hand, bx, gx)
                        if i == 0
                        else _scene(rng, size, in_hand, bx, gx)[:, ::-1].copy()
                    )
                    for i, c in enumerate(cameras)
                }
            )

        for _ in range(n):  # lift: pre
            add(False, x0, 0.5)
        for k in range(n):  # core: gripper moves down to the block
            add(False, x0, 0.5 + (x0 - 0.5) * (k + 1) / n)
        lift_post = len(frames)
        for _ in range(n):  # post: block in hand, or still on the table after a miss
            add(not fail, x0, x0)
        segments.append(
            Segment(
                "lift block",
                (0, n),
                (n, 2 * n),
                (lift_post, lift_post + n),
                success=not fail,
                failure="grasp_miss" if fail else "none",
            )
        )
        if not fail:
            for k in range(n):  # lower: core, moving to x1
                add(True, x0, x0 + (x1 - x0) * (k + 1) / n)
            start = len(frames)
            for _ in range(n):
                add(False, x1, x1)
            segments.append(
                Segment("lower block", (lift_post, lift_post + n), (lift_post + n, start), (start, start + n))
            )
        writer.write_episode(f"toy-{e:03d}", iter(frames), segments)
    writer.write_split(seed=seed)
    (Path(root) / "toy_suite.yaml").write_text(TOY_RELATIONS_YAML)
    (Path(root) / "toy_paraphrases.yaml").write_text(TOY_PARAPHRASES_YAML)
    return Path(root)


class PatchColorEncoder:
    """A frozen random patch embedding on a grid x grid split of the frame: (B, 1 + grid², dim).

    Each patch's pixels (resized to 8 x 8) are centred and projected by a fixed random matrix, like an
    untrained ViT patch embedding; token 0 is the mean patch token (a stand-in for cls).
    """

    name = "patch-color"
    source = "toy (tests only)"

    def __init__(self, dim: int = 32, grid: int = 4, seed: int = 0):
        self.dim, self.grid = dim, grid
        self.num_tokens = grid * grid + 1
        g = torch.Generator().manual_seed(seed)
        self._proj = torch.randn(3 * 8 * 8, dim, generator=g) / 8.0
        self._pos = 0.1 * torch.randn(grid * grid, dim, generator=g)
        self.cache_key = f"patch-color-d{dim}-g{grid}-s{seed}"
        self.num_parameters = 0

    def describe(self) -> dict:
        return {
            "name": self.name,
            "source": self.source,
            "num_tokens": self.num_tokens,
            "dim": self.dim,
            "num_parameters": 0,
            "cache_key": self.cache_key,
        }

    def encode(self, images, batch_size: int = 32) -> torch.Tensor:
        x = torch.as_tensor(np.stack([np.asarray(im) for im in images])).float().permute(0, 3, 1, 2) / 255.0
        x = torch.nn.functional.interpolate(x, size=(8 * self.grid, 8 * self.grid), mode="area")
        b = x.shape[0]
        patches = x.unfold(2, 8, 8).unfold(3, 8, 8)  # B, 3, g, g, 8, 8
        patches = patches.permute(0, 2, 3, 1, 4, 5).reshape(b, self.grid * self.grid, -1)
        tokens = (patches - 0.5) @ self._proj * 4 + self._pos
        return torch.cat([tokens.mean(1, keepdim=True), tokens], dim=1)


#: Config overrides for a ConditionNET small enough to train in seconds on the toy data: synthetic tokens
#: (SyntheticTokens, 16 patches of 32 dims) and the weight-free hash text encoder.
TINY_MODEL = [
    "model.width=32",
    "model.num_heads=4",
    "model.token_dim=32",
    "model.text_dim=32",
    "model.head_hidden=32",
    "model.num_patches=16",
    "data.batch_size=8",
    "features.text_encoder=hash",
    "features.source=synthetic",
]
