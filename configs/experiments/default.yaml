# `conditionnet experiments --config configs/experiments/default.yaml`: every row of the paper's
# Tables I-III on a 2-core CPU. All rows and their switches are the built-in defaults
# (src/conditionnet/experiments/config.py); list `rows:` to run a subset or add rows.
seeds: 3
train_config: ""            # `conditionnet train --config` for ConditionNET-trainer rows ("" = paper defaults)
train_overrides: []         # e.g. [optim.epochs=20] for a quicker pass
text_encoder: minilm        # what the triplet rows are trained and scored with
features: cache             # the dataset's DINOv2 feature cache (built once if missing)
image_dtype: auto           # encoder precision: bf16 only where native, else fp32
clip_path: ""               # local CLIP directory (else the HF cache; else CLIP+MLP is "not run")
vqa_path: ""                # local ViLT/BLIP VQA directory (or $CONDITIONNET_VQA_MODEL) for TP-VQA
paraphrase_holdout: 0.3     # share of each verb's/object's wordings kept for validation only
paraphrase_split_seed: 0
window: 8
frame:                      # CLIP+MLP (and DINO+MLP with kind dino_frame): the paper's optimiser settings
  epochs: 40
  batch_segments: 32
  lr: 5.0e-4
  weight_decay: 0.2
  hidden: 512
  depth: 2
fino:                       # FINO-Net, reduced from the authors' 224 px / 64-128-128 to fit a CPU budget
  image_size: 112
  filters: [32, 64, 64]
  head_hidden: 1024
  num_frames: 8
  epochs: 30
  batch_size: 16
  lr: 1.0e-4
latency:
  actions: 6
  runs: 20
  image_size: 224
