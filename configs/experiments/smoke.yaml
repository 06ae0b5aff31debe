# A minutes-long pass over every row to check a dataset and the pipeline end to end (numbers meaningless).
seeds: 1
train_overrides: [optim.epochs=2]
frame: {epochs: 2}
fino: {image_size: 64, filters: [8, 16, 16], head_hidden: 64, epochs: 1}
latency: {runs: 3, warmup: 1}
