# The paper's protocol (Isele & Cosgun 2017), on all five tasks, and its
# Section 5 ("Real Data") on the shipped recordings (SYNTHETIC: made by
# `xfer record` from SUMO; point `recordings:` at your own): sim-to-real and
# real-to-sim. Three seeds, so that every finding can be decided over seeds.
#   ./xfer run experiments/full.yaml              # seeds 0, 1, 2
#   ./xfer run experiments/full.yaml --seeds 0    # seed 0 only; adding seeds later reuses its jobs
recordings:
  real_train: ../recordings/synthetic-left/train.yaml
  real_test: ../recordings/synthetic-left/test.yaml
tasks: [right, left, left2, forward, challenge]
seeds: [0, 1, 2]
defaults:
  # Learning curves at chosen iterations, dense early: scratch training on the
  # single-lane tasks reaches ~90% within the first 1000 iterations.
  dqn: { eval_at: [0, 100, 200, 300, 500, 700, 1000, 1500, 2000, 3000, 4000, 5000, 7000, 10000, 15000, 20000, 25000], eval_episodes: 100 }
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
    train: { task: real_train, iterations: 5000, init: "pretrain[source]", curve_on: [real_train, real_test], dqn: { eval_at: [0, 50, 100, 150, 200, 300, 400, 500, 700, 1000, 1500, 2000, 2500, 3000, 4000, 5000] } }
  real_scratch:
    train: { task: real_train, iterations: 5000, curve_on: [real_train, real_test], dqn: { eval_at: [0, 50, 100, 150, 200, 300, 400, 500, 700, 1000, 1500, 2000, 2500, 3000, 4000, 5000] } }
  # Real-to-sim (Section 5): the net trained on the recording from scratch (so
  # that no simulated training reaches it) fine-tuned on simulated `left`,
  # against the scratch run there …
  sim_from_real:
    for_each: { target: [left] }
    train: { task: target, iterations: 25000, init: real_scratch }
  # … and the net fine-tuned on the recording applied directly to its
  # simulated source task (the paper: it "consistently timed out"), next to
  # the recording-only net.
  real_direct:
    for_each: { source: [left] }
    evaluate: { model: "real_finetune[source]", task: source }
  real_scratch_direct:
    evaluate: { model: real_scratch, task: left }
  # Blind go and TTC on each recording: Fig. 5's reference lines (one job each, shared by the seeds).
  real_go:
    for_each: { rec: [real_train, real_test] }
    evaluate: { policy: go, task: rec }
  real_ttc:
    for_each: { rec: [real_train, real_test] }
    evaluate: { policy: ttc, task: rec }
