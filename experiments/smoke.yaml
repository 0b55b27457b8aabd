# The shape of full.yaml with tiny budgets, for tests and a quick look: two
# tasks, two seeds, learning curves at chosen points, and the real-data arms
# on the shipped (synthetic) recordings.
#   ./xfer run experiments/smoke.yaml --db db/smoke.sqlite
recordings:
  real_train: ../recordings/synthetic-left/train.yaml
  real_test: ../recordings/synthetic-left/test.yaml
tasks: [right, left]
seeds: [0, 1]
checkpoints: checkpoints/smoke
defaults:
  dqn: { eval_at: [0, 5, 10, 20, 40, 60], eval_episodes: 10, replay_capacity: 2000 }
  train: { checkpoint_every: 20 }
  evaluate: { episodes: 20, seed: 0 }
stages:
  scratch:
    for_each: { task: tasks }
    train: { task: task, iterations: 60 }
  pretrain:
    for_each: { task: tasks }
    train: { task: task, iterations: 20 }
  finetune:
    for_each: { source: tasks, target: tasks }
    where: source != target
    train: { task: target, iterations: 60, init: "pretrain[source]" }
  direct:
    for_each: { source: tasks, target: tasks }
    evaluate: { model: "scratch[source]", task: target }
  reverse:
    for_each: { source: tasks, target: tasks }
    where: source != target
    evaluate: { model: "finetune[source,target]", task: source }
  real_finetune:
    for_each: { source: [left] }
    train: { task: real_train, iterations: 40, init: "pretrain[source]", curve_on: [real_train, real_test] }
  real_scratch:
    train: { task: real_train, iterations: 40, curve_on: [real_train, real_test] }
  sim_from_real:
    for_each: { target: [left] }
    train: { task: target, iterations: 60, init: real_scratch }
  real_direct:
    for_each: { source: [left] }
    evaluate: { model: "real_finetune[source]", task: source }
  real_scratch_direct:
    evaluate: { model: real_scratch, task: left }
