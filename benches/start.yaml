# Per-job fixed cost (scripts/bench_start.sh): the ten short jobs of
# tests/it/resume.rs's kill test (4 training runs of 20–40 iterations, 6
# evaluations of 10 episodes), where starting and ending each worker process
# (libtorch, CPython, libsumo) is most of the work.
tasks: [right, left]
seeds: [0]
checkpoints: ck
defaults:
  dqn: { eval_at: [0, 5, 10, 20, 30, 40], eval_episodes: 5, replay_capacity: 1000 }
  train: { checkpoint_every: 20 }
  evaluate: { episodes: 10, seed: 0 }
stages:
  scratch:
    for_each: { task: tasks }
    train: { task: task, iterations: 40 }
  pretrain:
    for_each: { task: tasks }
    train: { task: task, iterations: 20 }
  finetune:
    for_each: { source: tasks, target: tasks }
    where: source != target
    train: { task: target, iterations: 40, init: "pretrain[source]" }
  direct:
    for_each: { source: tasks, target: tasks }
    evaluate: { model: "scratch[source]", task: target }
  reverse:
    for_each: { source: tasks, target: tasks }
    where: source != target
    evaluate: { model: "finetune[source,target]", task: source }
