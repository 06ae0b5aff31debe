"""Baselines, ablations and the paper's tables on any dataset in our format (`conditionnet experiments`).

from conditionnet.experiments import load_experiment_config, run_experiments
run_experiments("data/sim", "runs/experiments", load_experiment_config("configs/experiments/default.yaml"))
"""

from .config import ExperimentConfig, ExperimentConfigError, RowSpec, default_rows, load_experiment_config

__all__ = [
    "ExperimentConfig",
    "ExperimentConfigError",
    "RowSpec",
    "default_rows",
    "load_experiment_config",
    "run_experiments",
]


def run_experiments(*args, **kwargs):
    from .runner import run_experiments as _run

    return _run(*args, **kwargs)
