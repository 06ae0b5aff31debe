# The model the monitor runs in real time on a 2-core CPU (docs/results.md, "Eighth pass"):
# a 168 px input (12 x 12 patches; 46 ms a monitor step, against 78 ms at the paper's 224 px) and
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
