# Ablation: no State Transformer; the Condition Transformer gets state_depth + condition_depth = 4 layers
# and there is no cls^, hence no consistency loss (paper: 0.92 / 0.91).
model:
  use_state_transformer: false
