# Does the jumpstart survive denser traffic? The paper's jumpstart (fine-tuning) and
# direct-copy findings on two tasks at three traffic densities (cars per second per lane:
# 0.2 is the paper's), three seeds each, with a budget for about 30 minutes on 2 cores.
#   ./xfer plan experiments/density.yaml        # the product and its expected time
#   ./xfer run experiments/density.yaml --db db/density.sqlite
#   ./xfer sql "SELECT density, source, target, COUNT(*) AS seeds, ROUND(AVG(jumpstart), 3) AS jumpstart FROM transfer_metrics GROUP BY 1, 2, 3" --db db/density.sqlite
#   ./xfer sql "SELECT density, source, target, ROUND(AVG(success_rate), 3) AS success FROM direct_copy GROUP BY 1, 2, 3" --db db/density.sqlite
tasks: [right, left]
seeds: [0, 1, 2]
checkpoints: checkpoints/density
defaults:
  dqn: { eval_at: [0, 250, 500, 1000, 1500, 2000, 3000, 4000, 5000], eval_episodes: 50 }
  train: { checkpoint_every: 1000 }
  evaluate: { episodes: 200, seed: 0 }
stages:
  scratch:
    for_each: { density: { sim.arrival_probability: [0.1, 0.2, 0.4] }, task: tasks }
    train: { task: task, iterations: 5000 }
  pretrain:  # the scratch runs' 2000-iteration checkpoints
    for_each: { density: { sim.arrival_probability: [0.1, 0.2, 0.4] }, task: tasks }
    train: { task: task, iterations: 2000 }
  finetune:
    for_each: { density: { sim.arrival_probability: [0.1, 0.2, 0.4] }, source: tasks, target: tasks }
    where: source != target
    train: { task: target, iterations: 5000, init: "pretrain[density, source]" }
  direct:
    for_each: { density: { sim.arrival_probability: [0.1, 0.2, 0.4] }, source: tasks, target: tasks }
    evaluate: { model: "scratch[density, source]", task: target }
