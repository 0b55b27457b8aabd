# Orchestration-overhead benchmark (scripts/bench_sweep.sh): four independent
# training runs on two workers.
tasks: [right, left, forward, left2]
workers: 2
checkpoints: checkpoints/bench-sweep
defaults:
  dqn: { eval_every: 0 }
  train: { checkpoint_every: 500 }
stages:
  scratch:
    for_each: { task: tasks }
    train: { task: task, iterations: 1500 }
