# Sim-to-real (Isele & Cosgun 2017, Fig. 5): pretrain on simulated `left`,
# fine-tune on a recorded intersection, against training on the recording
# from scratch; both evaluated during training on the train and the test
# recording. The recordings shipped in recordings/synthetic-left are
# SYNTHETIC (made by `xfer record` from SUMO with sensor noise, dropouts and
# jitter), not real-world data; point `recordings:` at your own to use them.
#   ./xfer run experiments/real.yaml --db db/real.sqlite
recordings:
  real_train: ../recordings/synthetic-left/train.yaml
  real_test: ../recordings/synthetic-left/test.yaml
seeds: [0]
checkpoints: checkpoints/real
defaults:
  dqn: { eval_every: 250, eval_episodes: 100 }
  train: { checkpoint_every: 1000 }
stages:
  # The simulation network.
  pretrain:
    train: { task: left, iterations: 10000 }
  # Fine-tuned on the train recording.
  finetune:
    train: { task: real_train, iterations: 5000, init: pretrain, curve_on: [real_train, real_test] }
  # Trained on the train recording from scratch.
  scratch:
    train: { task: real_train, iterations: 5000, curve_on: [real_train, real_test] }
