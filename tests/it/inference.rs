//! The batch-1 decision path (`rl::inference`) against the tch network it
//! copies, on grids from real SUMO episodes and the shipped recordings, and
//! on every decision of real training runs: the same greedy action every
//! time, and Q-values within 1e-5.
use crate::common;
use xfer::rl::config::DqnConfig;
use xfer::rl::dqn::Trainer;
use xfer::rl::inference::argmax;
use xfer::rl::network::QNetwork;
use xfer::rl::tch_net::TchNet;
use xfer::rng::Rng;
use xfer::sim::env::{Layout, Scene};
use xfer::sim::observation::Grid;
use xfer::sim::{Action, Env, EnvError, Intersection, SimParams, Step, SumoTask, Task};

/// Largest |Δq| allowed between the two paths.
const TOLERANCE: f32 = 1e-5;

/// A real environment that keeps a copy of every observation it returns.
struct Recorder<'a> {
    env: &'a mut dyn Env,
    grids: Vec<Grid>,
}

impl Env for Recorder<'_> {
    fn reset(&mut self, episode_seed: u64) -> Result<Grid, EnvError> {
        let g = self.env.reset(episode_seed)?;
        self.grids.push(g.clone());
        Ok(g)
    }
    fn step(&mut self, action: Action) -> Result<Step, EnvError> {
        let s = self.env.step(action)?;
        if s.outcome.is_none() {
            self.grids.push(s.obs.clone());
        }
        Ok(s)
    }
    fn scene(&self) -> &Scene {
        self.env.scene()
    }
    fn layout(&self) -> &Layout {
        self.env.layout()
    }
    fn time_to_cross(&self) -> Option<f64> {
        self.env.time_to_cross()
    }
}

/// At least `n` decision grids of uniformly random episodes on `task`.
fn random_grids(task: &Task, n: usize, seed: u64) -> Vec<Grid> {
    let mut env = xfer::sim::open(task, SimParams::default()).unwrap();
    let mut rng = Rng::new(seed);
    let mut grids = Vec::new();
    let mut episode = 0;
    while grids.len() < n {
        grids.push(env.reset(xfer::rng::derive_seed(seed, episode)).unwrap());
        episode += 1;
        loop {
            let s = env.step(Action::ALL[rng.below(5) as usize]).unwrap();
            if s.outcome.is_some() {
                break;
            }
            grids.push(s.obs);
        }
    }
    grids
}

/// Checks both paths on every grid; returns the largest |Δq| seen.
fn check(net: &QNetwork, grids: &[Grid], what: &str) -> f32 {
    let mut worst = 0.0f32;
    let reference = TchNet::with_params(&net.tch_params(), tch::Device::Cpu);
    for (i, g) in grids.iter().enumerate() {
        let (fast, tch) = (net.q_values(g), reference.q_values(g));
        for a in 0..5 {
            let d = (fast[a] - tch[a]).abs();
            assert!(
                d <= TOLERANCE,
                "{what}, grid {i}: q[{a}] = {} (batch-1 path) vs {} (tch)",
                fast[a],
                tch[a]
            );
            worst = worst.max(d);
        }
        assert_eq!(
            net.greedy(g),
            argmax(&tch),
            "{what}, grid {i}: q {fast:?} vs tch {tch:?}"
        );
    }
    worst
}

fn recordings() -> Vec<Task> {
    ["train", "test"]
        .iter()
        .map(|n| {
            Task::from_cli(&format!(
                "{}/recordings/synthetic-left/{n}.yaml",
                env!("CARGO_MANIFEST_DIR")
            ))
            .unwrap()
        })
        .collect()
}

#[test]
fn every_grid_of_random_episodes_gets_the_action_and_q_values_of_tch() {
    common::one_torch_thread();
    let mut grids = Vec::new();
    for task in Task::all_sumo().into_iter().chain(recordings()) {
        grids.extend(random_grids(&task, 2000, 5));
    }
    let occupied = |g: &Grid| g.values[..18 * 26].iter().filter(|v| **v != 0.0).count();
    assert!(
        grids.len() >= 14_000 && grids.iter().any(|g| occupied(g) >= 8),
        "too few or too empty grids"
    );
    // Fresh networks, and one that has learned for a while (weights far from
    // their initialisation, Q-values spread over the returns' range).
    let mut worst = 0.0f32;
    for seed in 0..3 {
        worst = worst.max(check(
            &QNetwork::new(seed),
            &grids,
            &format!("fresh network {seed}"),
        ));
    }
    let mut env = Intersection::new(SumoTask::Left2, SimParams::default()).unwrap();
    let mut t = Trainer::new(
        "left2".into(),
        SimParams::default(),
        DqnConfig::default(),
        4,
    );
    for _ in 0..400 {
        t.iterate(&mut env).unwrap();
    }
    drop(env);
    worst = worst.max(check(&t.net, &grids, "trained network"));
    eprintln!("{} grids, largest |Δq| {worst:e}", grids.len());
}

/// Every decision of a training run, with the weights it was taken with:
/// since the batch-1 path picks tch's action each time, training is the
/// same, bit for bit, as when tch took the decisions.
#[test]
fn every_decision_of_training_runs_gets_the_action_of_tch() {
    common::one_torch_thread();
    for task in [SumoTask::Right, SumoTask::Challenge] {
        let mut env = Intersection::new(task, SimParams::default()).unwrap();
        let mut t = Trainer::new(
            task.name().into(),
            SimParams::default(),
            DqnConfig::default(),
            9,
        );
        let mut reference = QNetwork::new(0);
        let mut decisions = 0;
        for i in 0..300 {
            let before = t.net.export();
            let mut rec = Recorder {
                env: &mut env,
                grids: Vec::new(),
            };
            t.iterate(&mut rec).unwrap();
            reference.import(&before).unwrap();
            decisions += rec.grids.len();
            check(&reference, &rec.grids, &format!("{task}, iteration {i}"));
        }
        assert!(decisions > 1000, "{decisions} decisions");
        assert!(t.replay.len() > 60, "gradient steps were taken");
    }
}

#[test]
fn a_stale_copy_is_never_used_after_import_or_a_gradient_step() {
    common::one_torch_thread();
    let grids = random_grids(&Task::Sumo(SumoTask::Left), 200, 1);
    let mut net = QNetwork::new(1);
    let before: Vec<[f32; 5]> = grids.iter().map(|g| net.q_values(g)).collect();
    net.import(&QNetwork::new(2).export()).unwrap();
    check(&net, &grids, "after import");
    assert!(grids
        .iter()
        .zip(&before)
        .any(|(g, b)| net.q_values(g) != *b));
    let mut env = Intersection::new(SumoTask::Left, SimParams::default()).unwrap();
    let mut t = Trainer::new("left".into(), SimParams::default(), DqnConfig::default(), 3);
    while t.replay.len() < 60 {
        t.iterate(&mut env).unwrap();
    }
    let q0 = t.net.q_values(&grids[0]);
    t.gradient_step();
    check(&t.net, &grids, "after a gradient step");
    assert_ne!(t.net.q_values(&grids[0]), q0);
}
