# Orchestration-overhead benchmark (scripts/bench_sweep.sh): eight independent
# training runs of similar length (two one-lane tasks, four seeds) on two
# workers, so that what is measured is the orchestrator, not the imbalance of
# unequal jobs at the end.
tasks: [right, left]
seeds: [0, 1, 2, 3]
workers: 2
checkpoints: checkpoints/bench-sweep
defaults:
  dqn: { eval_every: 0 }
  train: { checkpoint_every: 500 }
stages:
  scratch:
    for_each: { task: tasks }
    train: { task: task, iterations: 1000 }
