"""Training ConditionNET: triplet data pipeline, losses, checkpoints and the loop (the typed config is
`conditionnet.runs.config`, shared with everything that reads a run).

    from conditionnet.runs.config import load_config
    from conditionnet.training.loop import train
    train(load_config("configs/train_default.yaml", ["optim.lr=1e-3"]), "data/sim", "runs/full")

The submodules import torch; import the ones you need (nothing is imported here).
"""
