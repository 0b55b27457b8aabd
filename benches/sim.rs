//! Simulation cost per decision and simulated steps per second, per task:
//! the five SUMO tasks and the two shipped (synthetic) recordings replayed.
//!
//! `cargo bench --bench sim` (through ./scripts/bench.sh, which sets up the
//! environment). Plays episodes with the uniformly random policy (its mean
//! wait is 3 steps) and times every `Env::step` and `Env::reset` with
//! `Instant`. Prints a Markdown table for the README.
use std::time::Instant;

use xfer::rng::{derive_seed, Rng};
use xfer::sim::policy::{Policy, Random};
use xfer::sim::{SimParams, Task};

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let decisions_per_task: usize = std::env::var("XFER_BENCH_DECISIONS").ok().and_then(|s| s.parse().ok()).unwrap_or(20_000);
    println!("| task | decisions/s (incl. resets) | median µs/decision | p90 µs/decision | mean µs/decision | mean µs/reset | steps/s | cars in range (mean) |");
    println!("|---|---|---|---|---|---|---|---|");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut tasks = Task::all_sumo();
    for name in ["train", "test"] {
        let file = root.join(format!("recordings/synthetic-left/{name}.yaml"));
        tasks.push(Task::recording(&format!("recording {name}"), &file).unwrap().0);
    }
    for task in tasks {
        let mut env = task.open(SimParams::default()).unwrap();
        let mut policy = Random { rng: Rng::new(1) };
        let (mut decision_us, mut reset_us) = (Vec::new(), Vec::new());
        let (mut steps, mut cars, mut episode) = (0u64, 0usize, 0u64);
        let start = Instant::now();
        'outer: loop {
            let t = Instant::now();
            let mut obs = env.reset(derive_seed(9, episode)).unwrap();
            reset_us.push(t.elapsed().as_secs_f64() * 1e6);
            episode += 1;
            loop {
                let action = policy.act(&obs, env.scene(), env.layout());
                let t = Instant::now();
                let step = env.step(action).unwrap();
                decision_us.push(t.elapsed().as_secs_f64() * 1e6);
                steps += step.steps as u64;
                cars += env.scene().cars.len();
                obs = step.obs;
                if decision_us.len() >= decisions_per_task {
                    break 'outer;
                }
                if step.outcome.is_some() {
                    break;
                }
            }
        }
        let wall = start.elapsed().as_secs_f64();
        let total_step_time: f64 = decision_us.iter().sum::<f64>() * 1e-6;
        let n = decision_us.len() as f64;
        let mean = decision_us.iter().sum::<f64>() / n;
        decision_us.sort_by(f64::total_cmp);
        println!(
            "| {task} | {:.0} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} | {:.1} |",
            n / wall,
            percentile(&decision_us, 0.5),
            percentile(&decision_us, 0.9),
            mean,
            reset_us.iter().sum::<f64>() / reset_us.len() as f64,
            steps as f64 / total_step_time,
            cars as f64 / n,
        );
    }
}
