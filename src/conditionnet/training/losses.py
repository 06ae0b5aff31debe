"""How training weighs the models' losses (paper, Optimization objectives: alpha, beta fixed on the first batch)."""

from __future__ import annotations


def loss_weights_from_first_batch(losses: dict[str, float]) -> dict[str, float]:
    """α, β, ...: each loss's weight is 1 / (its value on the first batch), so each starts at 1.

    A loss that is zero on the first batch (e.g. no successful triplet for the consistency term) keeps
    weight 1 rather than dividing by zero.
    """
    return {name: (1.0 / value if value > 1e-8 else 1.0) for name, value in losses.items()}
