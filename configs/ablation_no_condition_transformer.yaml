# Ablation: State Transformer only; the MLP reads [cls^, projected text]; no consistency loss (paper: 0.63 / 0.68).
model:
  use_condition_transformer: false
