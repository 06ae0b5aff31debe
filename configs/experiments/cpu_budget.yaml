# Every row of Tables I-III on the 2-core development machine (no GPU) in a few hours per seed: the
# paper's settings except a shorter schedule (20 epochs of one unit per segment: a quarter of the paper's
# steps; 240 steps on the 544-episode data, 320 on today's --preset paper with its 30 whole-task episodes).
# Numbers from this config are a reduced-budget reproduction, not the paper's 40-epoch protocol
# (configs/experiments/default.yaml); docs/results.md says which config each table came from.
#   conditionnet experiments --data data/sim_paper --out runs/experiments_cpu --config configs/experiments/cpu_budget.yaml
# Rows run seed-major (seed 0 of every row first), so a pass cut short still fills every row once.
seeds: 3
# ConditionNET and its ablations first: on this CPU a pass is often cut short, and Tables II-III need them
rows: [conditionnet, no_state_transformer, no_condition_transformer, no_consistency, no_other_action,
       no_paraphrase, dino_mlp, clip_mlp, tp_vqa, fino_net]
# data.unit=segment: one unit per segment, its camera drawn per visit, so an epoch has half the steps;
# warm-up 5% of them as in the paper (2 of 40 epochs).
train_overrides: [optim.epochs=20, optim.warmup_epochs=1, data.unit=segment]
frame: {epochs: 20}
# FINO-Net at the default 112 px / 32-64-64 took ≈ 20 s a step here with a training job on the other
# core (3+ h for 10 epochs); 64 px with 16-32-32 filters took ≈ 1.4 s (≈ 15 min). A much smaller net than
# the authors' (224 px, 64-128-128).
fino: {image_size: 64, filters: [16, 32, 32], epochs: 10}
latency: {runs: 10, warmup: 2}
