"""A trained run on disk: its typed configuration (`runs.config`) and how it is read back (`runs.loading`).

    from conditionnet.runs import load_run
    run = load_run("runs/full")        # run.config (TrainConfig), run.model (eval mode), run.split

Training writes runs; prediction, evaluation, the monitor and the experiments read them through this package
only, so reading a run never imports the training code.
"""

from .loading import LoadedRun, RunError, latest_checkpoint, load_run

__all__ = ["LoadedRun", "RunError", "latest_checkpoint", "load_run"]
