# Ablation: full model without the consistency loss (paper Table: w/o consistency 0.93 / 0.92).
model:
  use_consistency_loss: false
