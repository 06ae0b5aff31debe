"""Training ConditionNET: typed config, triplet data pipeline, losses, checkpoints and the loop.

    from conditionnet.training.config import load_config
    from conditionnet.training.loop import train
    train(load_config("configs/train_default.yaml", ["optim.lr=1e-3"]), "data/sim", "runs/full")

The submodules import torch; import the ones you need (nothing is imported here).
"""
