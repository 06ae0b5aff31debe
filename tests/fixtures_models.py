"""Stand-in models for tests of the monitor and of review: `predict(images, actions)` answers from the pixels
of the toy scene (`conditionnet.testing.write_toy_dataset`), with no weights."""

from __future__ import annotations

import numpy as np

from conditionnet.datasets.format import EFFECT, PRECONDITION


def vague(label: int) -> np.ndarray:
    """Probabilities whose most probable class is `label`, at 0.4: uncertain at the default threshold."""
    row = np.full(3, 0.3, np.float32)
    row[label] = 0.4
    return row


class BlockModel:
    """Reads the toy scene: the green block high up is in the gripper (lifted), low down on the table.

    `vague_lifted`: unsure whenever the block is lifted; `always`: that class everywhere, confidently.
    """

    def __init__(self, vague_lifted: bool = False, always: int | None = None):
        self.vague_lifted, self.always = vague_lifted, always

    def predict(self, images, actions):
        out = np.full((len(images), len(actions), 3), 0.05, np.float32)
        for i, im in enumerate(images):
            im = np.asarray(im).astype(int)
            green = (im[..., 1] > 120) & (im[..., 0] < 80) & (im[..., 2] < 100)
            rows = np.nonzero(green.any(axis=1))[0]
            in_hand = rows.size > 0 and rows.mean() < im.shape[0] * 0.5
            for j, a in enumerate(actions):
                lift = a.startswith("lift")
                if self.always is not None:
                    out[i, j, self.always] = 0.9
                elif in_hand and self.vague_lifted:
                    out[i, j] = vague(EFFECT if lift else PRECONDITION)
                else:
                    out[i, j, (EFFECT if lift else PRECONDITION) if in_hand else (PRECONDITION if lift else EFFECT)] = (
                        0.9
                    )
        return out
