# Paraphrase-robustness experiment: train on canonical text only, evaluate with --text paraphrased
# (paper: 0.92 / 0.89 on paraphrased validation text).
data:
  paraphrase: false
