# The authors' sizes where ours differ from default.yaml: FINO-Net at 224 px with 64/128/128 filters
# (78.7M parameters; slow on a CPU, meant for a GPU or a long run).
seeds: 3
fino:
  image_size: 224
  filters: [64, 128, 128]
  head_hidden: 1024
  epochs: 30
  batch_size: 16
  lr: 1.0e-4
