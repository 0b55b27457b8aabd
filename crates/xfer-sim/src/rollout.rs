//! Playing whole episodes with a policy and summarising their outcomes.
use super::env::{Env, EnvError};
use super::outcome::Outcome;
use super::policy::Policy;
use crate::rng::derive_seed;
use crate::stats::{block_bootstrap, wilson, Rate};
use std::collections::BTreeMap;

/// One finished episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    pub outcome: Outcome,
    /// Decisions taken.
    pub decisions: u32,
    /// SUMO steps taken.
    pub steps: u32,
    /// Sum of rewards.
    pub reward: f64,
    /// Seconds from go to clear, on success.
    pub time_to_cross: Option<f64>,
    /// The stretch of recorded traffic it replayed (`Env::traffic_block`).
    pub block: Option<u64>,
}

/// Plays one episode from `episode_seed` to its end.
pub fn play(
    env: &mut dyn Env,
    policy: &mut dyn Policy,
    episode_seed: u64,
) -> Result<Episode, EnvError> {
    let mut obs = env.reset(episode_seed)?;
    let block = env.traffic_block();
    let (mut decisions, mut steps, mut reward) = (0u32, 0u32, 0.0);
    loop {
        let action = policy.act(&obs, env.scene(), env.layout());
        let step = env.step(action)?;
        decisions += 1;
        steps += step.steps;
        reward += step.reward;
        obs = step.obs;
        if let Some(outcome) = step.outcome {
            return Ok(Episode {
                outcome,
                decisions,
                steps,
                reward,
                time_to_cross: env.time_to_cross(),
                block,
            });
        }
    }
}

/// Outcome counts over many episodes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    pub episodes: u64,
    pub successes: u64,
    pub collisions: u64,
    pub timeouts: u64,
    pub decisions: u64,
    /// Crossing times of the successful episodes, s.
    pub crossing_times: Vec<f64>,
    /// On a recording: per stretch of traffic, [episodes, successes, collisions, timeouts].
    pub blocks: BTreeMap<u64, [u64; 4]>,
}

impl Summary {
    pub fn add(&mut self, e: &Episode) {
        self.episodes += 1;
        self.decisions += e.decisions as u64;
        match e.outcome {
            Outcome::Success => self.successes += 1,
            Outcome::Collision => self.collisions += 1,
            Outcome::Timeout => self.timeouts += 1,
        }
        self.crossing_times.extend(e.time_to_cross);
        if let Some(b) = e.block {
            let counts = self.blocks.entry(b).or_default();
            counts[0] += 1;
            counts[match e.outcome {
                Outcome::Success => 1,
                Outcome::Collision => 2,
                Outcome::Timeout => 3,
            }] += 1;
        }
    }
    /// A rate with its interval: Wilson over independent episodes; on a
    /// recording, where episodes overlap in time, the block bootstrap over
    /// its independent stretches (see `stats::block_bootstrap`).
    fn rate(&self, hits: u64, column: usize) -> Rate {
        if self.blocks.is_empty() {
            wilson(hits, self.episodes)
        } else {
            block_bootstrap(
                &self
                    .blocks
                    .values()
                    .map(|c| (c[column], c[0]))
                    .collect::<Vec<_>>(),
            )
        }
    }
    pub fn success(&self) -> Rate {
        self.rate(self.successes, 1)
    }
    pub fn collision(&self) -> Rate {
        self.rate(self.collisions, 2)
    }
    pub fn timeout(&self) -> Rate {
        self.rate(self.timeouts, 3)
    }
    /// Mean time to cross over successful episodes, s.
    pub fn mean_time_to_cross(&self) -> Option<f64> {
        (!self.crossing_times.is_empty())
            .then(|| self.crossing_times.iter().sum::<f64>() / self.crossing_times.len() as f64)
    }
}

/// Plays episodes `0..episodes`; episode `i` draws its traffic from
/// `derive_seed(seed, i)`, so every policy meets the same traffic.
pub fn run(
    env: &mut dyn Env,
    policy: &mut dyn Policy,
    episodes: u64,
    seed: u64,
) -> Result<Summary, EnvError> {
    run_each(env, policy, episodes, seed, |_, _| Ok(()))
}

/// `run`, handing each finished episode with its index to `each` as it ends
/// (`xfer sim --episodes-csv`). An error from `each` stops the run.
pub fn run_each(
    env: &mut dyn Env,
    policy: &mut dyn Policy,
    episodes: u64,
    seed: u64,
    mut each: impl FnMut(u64, &Episode) -> Result<(), EnvError>,
) -> Result<Summary, EnvError> {
    let mut summary = Summary::default();
    for i in 0..episodes {
        let episode = play(env, policy, derive_seed(seed, i))?;
        each(i, &episode)?;
        summary.add(&episode);
    }
    Ok(summary)
}
