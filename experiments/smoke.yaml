# The shape of full.yaml with tiny budgets, for tests and a quick look.
#   ./xfer run experiments/smoke.yaml --db db/smoke.sqlite
tasks: [right, left]
seeds: [0]
checkpoints: checkpoints/smoke
defaults:
  dqn: { eval_every: 20, eval_episodes: 10, replay_capacity: 2000 }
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
