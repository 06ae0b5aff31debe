# Every row of Tables I-III on the 2-core development machine (no GPU) in about 75 min per seed:
# the paper's settings except a shorter schedule (240 steps of 32 segments instead of 960).
# Numbers from this config are a reduced-budget reproduction, not the paper's 40-epoch protocol
# (configs/experiments/default.yaml); docs/results.md says which config each table came from.
#   conditionnet experiments --data /work/data/paper --out runs/experiments_cpu --config configs/experiments/cpu_budget.yaml
# Rows run seed-major (seed 0 of every row first), so a pass cut short still fills every row once.
seeds: 3
# data.unit=segment: one unit per segment, its camera drawn per visit, so an epoch is 12 steps, not 24;
# 20 epochs = 240 steps, warm-up 5% of them as in the paper (2 of 40 epochs).
train_overrides: [optim.epochs=20, optim.warmup_epochs=1, data.unit=segment]
frame: {epochs: 20}
fino: {epochs: 10}
latency: {runs: 10, warmup: 2}
