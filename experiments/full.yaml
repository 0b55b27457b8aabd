# The paper's protocol (Isele & Cosgun 2017), on all five tasks, and its
# sim-to-real arm on the shipped recordings (SYNTHETIC: made by `xfer record`
# from SUMO; point `recordings:` at your own).
#   ./xfer run experiments/full.yaml
recordings:
  real_train: ../recordings/synthetic-left/train.yaml
  real_test: ../recordings/synthetic-left/test.yaml
tasks: [right, left, left2, forward, challenge]
seeds: [0]
defaults:
  dqn: { eval_every: 1000, eval_episodes: 100 }
  train: { checkpoint_every: 5000 }
  evaluate: { episodes: 200, seed: 0 }
stages:
  # Single-task training from scratch, with a learning curve.
  scratch:
    for_each: { task: tasks }
    train: { task: task, iterations: 25000 }
  # The 10k pretrains: identical to the scratch runs but shorter, so they are
  # served from the scratch runs' 10k checkpoints.
  pretrain:
    for_each: { task: tasks }
    train: { task: task, iterations: 10000 }
  # Fine-tune each pretrained net on every other task, with a learning curve.
  finetune:
    for_each: { source: tasks, target: tasks }
    where: source != target
    train: { task: target, iterations: 25000, init: "pretrain[source]" }
  # Direct copy: the scratch net of each task, evaluated on every task.
  direct:
    for_each: { source: tasks, target: tasks }
    evaluate: { model: "scratch[source]", task: target }
  # Reverse transfer: the fine-tuned net back on its source task.
  reverse:
    for_each: { source: tasks, target: tasks }
    where: source != target
    evaluate: { model: "finetune[source,target]", task: source }
  # Sim-to-real (Fig. 5): the 10k `left` net fine-tuned on the train
  # recording, against training there from scratch; both curves on the train
  # and the test recording.
  real_finetune:
    for_each: { source: [left] }
    train: { task: real_train, iterations: 5000, init: "pretrain[source]", curve_on: [real_train, real_test], dqn: { eval_every: 250 } }
  real_scratch:
    train: { task: real_train, iterations: 5000, curve_on: [real_train, real_test], dqn: { eval_every: 250 } }
