//! Simulation cost per decision and simulated steps per second, per task:
//! the five SUMO tasks and the two shipped (synthetic) recordings replayed.
//!
//! `cargo bench --bench sim` (through ./scripts/bench.sh, which sets up the
//! environment). Plays episodes with the uniformly random policy (its mean
//! wait is 3 steps) and times every `Env::step` and `Env::reset` with
//! `Instant`. Prints a Markdown table for the README.
//! The last column is a digest of everything the episodes showed (every
//! observation, every car of every scene to the bit, rewards, steps,
//! outcomes): equal digests from two builds mean the simulation is unchanged.
//! `XFER_BENCH_DECISIONS` sets the decisions per task (default 20 000) and
//! `XFER_BENCH_TASKS` (comma-separated names) restricts the tasks.
use std::time::Instant;

use xfer::rng::{derive_seed, Rng};
use xfer::sim::policy::{Policy, Random};
use xfer::sim::{Env, SimParams, Step, Task};

/// FNV-1a over 64-bit words: a change detector, not a cryptographic hash.
struct Digest(u64);

impl Digest {
    fn word(&mut self, w: u64) {
        for b in w.to_le_bytes() {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }
    fn obs(&mut self, values: &[f32]) {
        for v in values {
            self.word(v.to_bits() as u64);
        }
    }
    fn scene(&mut self, env: &dyn Env) {
        let scene = env.scene();
        self.word(scene.step as u64);
        for car in &scene.cars {
            for b in car.id.bytes() {
                self.word(b as u64);
            }
            for v in [car.pos.x, car.pos.y, car.speed, car.heading_deg] {
                self.word(v.to_bits());
            }
        }
    }
    fn step(&mut self, step: &Step) {
        self.obs(&step.obs.values);
        self.word(step.reward.to_bits());
        self.word(step.steps as u64);
        self.word(step.outcome.map_or(0, |o| o as u64 + 1));
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let decisions_per_task: usize = std::env::var("XFER_BENCH_DECISIONS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_000);
    println!("| task | decisions/s (incl. resets) | median µs/decision | p90 µs/decision | mean µs/decision | mean µs/reset | steps/s | cars in range (mean) | trace digest |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut tasks = Task::all_sumo();
    for name in ["train", "test"] {
        let file = root.join(format!("recordings/synthetic-left/{name}.yaml"));
        tasks.push(
            Task::recording(&format!("recording {name}"), &file)
                .unwrap()
                .0,
        );
    }
    // XFER_BENCH_TASKS=left2,challenge restricts the run (for profiling).
    if let Ok(only) = std::env::var("XFER_BENCH_TASKS") {
        let only: Vec<&str> = only.split(',').collect();
        tasks.retain(|t| only.contains(&t.name()));
    }
    for task in tasks {
        let mut env = xfer::sim::open(&task, SimParams::default()).unwrap();
        let mut policy = Random { rng: Rng::new(1) };
        let (mut decision_us, mut reset_us) = (Vec::new(), Vec::new());
        let (mut steps, mut cars, mut episode) = (0u64, 0usize, 0u64);
        let mut digest = Digest(0xcbf2_9ce4_8422_2325);
        let start = Instant::now();
        'outer: loop {
            let t = Instant::now();
            let mut obs = env.reset(derive_seed(9, episode)).unwrap();
            reset_us.push(t.elapsed().as_secs_f64() * 1e6);
            digest.obs(&obs.values);
            digest.scene(env.as_ref());
            episode += 1;
            loop {
                let action = policy.act(&obs, env.scene(), env.layout());
                let t = Instant::now();
                let step = env.step(action).unwrap();
                decision_us.push(t.elapsed().as_secs_f64() * 1e6);
                digest.step(&step);
                digest.scene(env.as_ref());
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
            "| {task} | {:.0} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} | {:.1} | {:016x} |",
            n / wall,
            percentile(&decision_us, 0.5),
            percentile(&decision_us, 0.9),
            mean,
            reset_us.iter().sum::<f64>() / reset_us.len() as f64,
            steps as f64 / total_step_time,
            cars as f64 / n,
            digest.0,
        );
    }
}
