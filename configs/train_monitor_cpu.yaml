# The model the monitor runs in real time on a 2-core CPU (docs/results.md, "Execution monitoring"):
# a 168 px input (12 x 12 patches: about half the work of the paper's 224 px per step) and
# failed segments visited three times per epoch, with 28 epochs so the step count stays near the
# default's. Cache the matching features first: conditionnet features DATA --image-size 168
features:
  image_size: 168
model:
  num_patches: 144
data:
  failure_repeat: 3
optim:
  epochs: 28
