"""A tiny drawn-scene dataset and a tiny image encoder, for tests, benchmarks and smoke runs.

`write_toy_dataset` writes episodes in the real dataset format (DatasetWriter): a grey gripper and a
coloured bottle on a table; "pick up bottle" moves the bottle from the table into the gripper,
"place bottle on table" puts it back. Failed grasps leave the bottle on the table, so pre and post
frames differ exactly where the labels say they should. `PatchColorEncoder` stands in for DINOv2 with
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
  - {post_of: pick up bottle, pre_of: place bottle on table}
  - {post_of: place bottle on table, pre_of: pick up bottle}
"""


def _scene(rng: np.random.Generator, size: int, bottle_in_hand: bool, bottle_x: float, gripper_x: float) -> np.ndarray:
    img = np.full((size, size, 3), 235, np.uint8)
    img[int(size * 0.75) :, :] = (150, 110, 70)  # table
    gx = int(np.clip(gripper_x + rng.normal(0, 0.01), 0.1, 0.9) * size)
    gy = int(size * (0.2 + rng.normal(0, 0.01)))
    img[max(0, gy - 4) : gy + 4, max(0, gx - 6) : gx + 6] = (90, 90, 90)  # gripper
    if bottle_in_hand:
        bx, by = gx, gy + 10
    else:
        bx, by = int(np.clip(bottle_x, 0.1, 0.9) * size), int(size * 0.62)
    img[max(0, by - 10) : by + 10, max(0, bx - 7) : bx + 7] = (30, 160, 60)  # bottle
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
    """Episodes of "pick up bottle" then (if it worked) "place bottle on table"; writes split.json."""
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

        for _ in range(n):  # pick up: pre
            add(False, x0, 0.5)
        for k in range(n):  # core: gripper moves down to the bottle
            add(False, x0, 0.5 + (x0 - 0.5) * (k + 1) / n)
        pick_post = len(frames)
        for _ in range(n):  # post: bottle in hand, or still on the table after a miss
            add(not fail, x0, x0)
        segments.append(
            Segment(
                "pick up bottle",
                (0, n),
                (n, 2 * n),
                (pick_post, pick_post + n),
                success=not fail,
                failure="grasp_miss" if fail else "none",
            )
        )
        if not fail:
            for k in range(n):  # place: core, moving to x1
                add(True, x0, x0 + (x1 - x0) * (k + 1) / n)
            start = len(frames)
            for _ in range(n):
                add(False, x1, x1)
            segments.append(
                Segment("place bottle on table", (pick_post, pick_post + n), (pick_post + n, start), (start, start + n))
            )
        writer.write_episode(f"toy-{e:03d}", iter(frames), segments)
    writer.write_split(seed=seed)
    (Path(root) / "toy_suite.yaml").write_text(TOY_RELATIONS_YAML)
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
