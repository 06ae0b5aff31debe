# ConditionNET training defaults = the paper (Model architecture, Training details).
# Override any key on the command line: conditionnet train --data D --out R --config this.yaml optim.lr=1e-3
model_type: conditionnet
model:
  model_type: conditionnet
  token_dim: 384
  num_patches: 256
  drop_backbone_cls: true
  text_dim: 384
  width: 384
  state_depth: 2
  condition_depth: 2
  num_heads: 6
  mlp_ratio: 4.0
  dropout: 0.1
  attn_dropout: 0.0
  head_hidden: 384
  num_classes: 3
  use_state_transformer: true
  use_condition_transformer: true
  use_consistency_loss: true
  init_temperature: 0.07
  max_logit_scale: 100.0
data:
  batch_size: 32
  swap_prob: 0.5
  other_action_prob: 0.25
  hard_negative_prob: 0.0
  text_noise: 0.0
  text_contrast: 0
  failure_repeat: 1
  relations: ''
  paraphrase: true
  paraphrase_bank: ''
  max_paraphrases_per_action: 256
  min_cosine_verb: 0.6
  min_cosine_object: 0.6
  cameras: []
  split_seed: 0
  val_triplets: 64
optim:
  epochs: 40
  lr: 0.0005
  weight_decay: 0.2
  betas:
  - 0.9
  - 0.98
  eps: 1.0e-06
  warmup_epochs: 2.0
  min_lr_ratio: 0.0
  grad_clip: 1.0
  fused: true                # fused AdamW kernel (same update, one pass over memory)
features:
  source: cache
  image_weights: ''
  image_dtype: auto          # precision: bf16 only where the CPU computes it natively, else fp32
  build_if_missing: true
  text_encoder: minilm
  text_path: ''              # a sentence-transformers folder or a text adapter from `conditionnet data adapt-text`
  text_weights: ''           # recorded by training: the text encoder's weights key
seed: 0
amp: auto                    # training precision, same rule (docs/performance.md)
num_threads: 0               # 0: one per physical core
checkpoint_every_steps: 100
keep_checkpoints: 2
log_every_steps: 10
stop_after_steps: 0
progress: true
