//! The DQN of Isele & Cosgun (2017), Section 4.1, top to bottom.
//!
//! **One iteration** is: play one ε-greedy episode (ε = 0.05) on the
//! training stream, compute the discounted return of every decision when the
//! episode ends and store (observation, action, return) in the replay
//! buffer, then take one RMSProp step on a uniform batch of 60 with loss
//! `mean((Q(s, a) − G)²)`. There is no target network: the targets are the
//! Monte-Carlo n-step returns, which need no bootstrapping. A decision that
//! waits k steps is discounted by γ^k, so the return of decision i is
//! `G_i = r_i + γ^{k_i} · G_{i+1}`, with `r_i` the reward summed over its steps.
//! Every budget counts iterations, as the paper does.
//!
//! **Randomness.** Initial weights come from `seed` (torch's generator is
//! used for nothing else). Exploration and replay sampling draw from two
//! streams of xfer's own RNG derived from `seed`; training episode `e` draws
//! its traffic from `derive_seed(derive_seed(seed, TRAIN_STREAM), e)`.
//! Evaluation is greedy and plays the seeds `derive_seed(eval_seed, j)` —
//! the same episodes as `xfer sim --seed eval_seed` — so it never touches the
//! training streams and every model meets the same traffic.
use std::collections::VecDeque;

use super::backend::BackendStep;
use super::config::DqnConfig;
use super::network::QNetwork;
use super::replay::{sparse, ReplayBuffer, Transition};
use super::rmsprop::RmsProp;
use crate::rng::{derive_seed, Rng};
use crate::sim::env::{Layout, Scene};
use crate::sim::observation::Grid;
use crate::sim::policy::Policy;
use crate::sim::rollout::{self, Summary};
use crate::sim::{Action, Env, EnvError, Outcome, SimParams};

/// Label of the training-episode seed stream.
pub const TRAIN_STREAM: u64 = 0x7472_6169_6e00_0001;
/// Label of the exploration RNG stream.
const EXPLORE_STREAM: u64 = 0x6578_706c_6f72_6501;
/// Label of the replay-sampling RNG stream.
const SAMPLE_STREAM: u64 = 0x7361_6d70_6c65_0001;
/// Training outcomes kept for the "recent success rate".
pub const RECENT: usize = 100;

pub use super::curve::CurvePoint;

/// The curve point of an evaluation of `task` after `iteration` iterations.
fn curve_point(task: &str, iteration: u64, s: &Summary) -> CurvePoint {
    CurvePoint {
        task: task.to_owned(),
        iteration,
        episodes: s.episodes,
        successes: s.successes,
        collisions: s.collisions,
        timeouts: s.timeouts,
        mean_time_to_cross: s.mean_time_to_cross(),
    }
}

/// The greedy policy of a network.
pub struct Greedy<'a>(pub &'a QNetwork);

impl Policy for Greedy<'_> {
    fn act(&mut self, obs: &Grid, _: &Scene, _: &Layout) -> Action {
        Action::ALL[self.0.greedy(obs)]
    }
}

/// Plays `episodes` greedy episodes on the seeds of `eval_seed`.
pub fn evaluate(
    net: &QNetwork,
    env: &mut dyn Env,
    episodes: u64,
    eval_seed: u64,
) -> Result<Summary, EnvError> {
    rollout::run(env, &mut Greedy(net), episodes, eval_seed)
}

/// Discounted returns of an episode's decisions: `(reward, steps)` in order.
pub fn returns(decisions: &[(f64, u32)], gamma: f64) -> Vec<f64> {
    let mut out = vec![0.0; decisions.len()];
    let mut next = 0.0;
    for (i, &(reward, steps)) in decisions.iter().enumerate().rev() {
        next = reward
            + if i + 1 < decisions.len() {
                gamma.powi(steps as i32) * next
            } else {
                0.0
            };
        out[i] = next;
    }
    out
}

/// Everything a training run is: identity, learner and counters. A
/// checkpoint holds all of it.
pub struct Trainer {
    /// The training task's key (`Task::key`).
    pub task: String,
    pub sim: SimParams,
    pub config: DqnConfig,
    pub seed: u64,
    /// Content hash of the checkpoint the weights were initialised from.
    pub init: Option<String>,
    pub net: QNetwork,
    pub opt: RmsProp,
    /// What takes the gradient steps (`config.backend`), with its buffers.
    backend: BackendStep,
    pub replay: ReplayBuffer,
    pub explore: Rng,
    pub sampler: Rng,
    /// Iterations done.
    pub iteration: u64,
    /// Training episodes played (equals `iteration`).
    pub episodes: u64,
    /// Decisions taken in training.
    pub decisions: u64,
    /// Outcomes of the last `RECENT` training episodes.
    pub recent: VecDeque<Outcome>,
    pub curve: Vec<CurvePoint>,
}

impl std::fmt::Debug for Trainer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("task", &self.task)
            .field("seed", &self.seed)
            .field("iteration", &self.iteration)
            .field("replay", &self.replay.len())
            .finish_non_exhaustive()
    }
}

impl Trainer {
    /// A fresh run.
    pub fn new(task: String, sim: SimParams, config: DqnConfig, seed: u64) -> Trainer {
        tch::set_num_threads(config.threads);
        let net = QNetwork::new(seed);
        let opt = RmsProp::new(config.learning_rate, config.rms_alpha, config.rms_eps);
        let backend = BackendStep::new(config.backend);
        Trainer {
            task,
            replay: ReplayBuffer::new(config.replay_capacity),
            explore: Rng::new(derive_seed(seed, EXPLORE_STREAM)),
            sampler: Rng::new(derive_seed(seed, SAMPLE_STREAM)),
            sim,
            config,
            seed,
            init: None,
            net,
            opt,
            backend,
            iteration: 0,
            episodes: 0,
            decisions: 0,
            recent: VecDeque::with_capacity(RECENT),
            curve: Vec::new(),
        }
    }

    /// Success rate over the recent training episodes.
    pub fn recent_success(&self) -> Option<f64> {
        (!self.recent.is_empty()).then(|| {
            self.recent
                .iter()
                .filter(|o| **o == Outcome::Success)
                .count() as f64
                / self.recent.len() as f64
        })
    }

    fn behaviour_action(&mut self, obs: &Grid) -> usize {
        if self.explore.bernoulli(self.config.epsilon) {
            self.explore.below(Action::ALL.len() as u64) as usize
        } else {
            self.net.greedy(obs)
        }
    }

    /// One iteration: an ε-greedy episode into the replay, then one gradient step.
    pub fn iterate(&mut self, env: &mut dyn Env) -> Result<Outcome, EnvError> {
        let episode_seed = derive_seed(derive_seed(self.seed, TRAIN_STREAM), self.episodes);
        let mut obs = env.reset(episode_seed)?;
        let mut taken = Vec::new();
        let mut rewards = Vec::new();
        let outcome = loop {
            let a = self.behaviour_action(&obs);
            let step = env.step(Action::ALL[a])?;
            taken.push((sparse(&obs), a as u8));
            rewards.push((step.reward, step.steps));
            obs = step.obs;
            if let Some(o) = step.outcome {
                break o;
            }
        };
        for ((cells, action), g) in taken.into_iter().zip(returns(&rewards, self.config.gamma)) {
            self.replay.push(Transition {
                cells,
                action,
                ret: g as f32,
            });
        }
        self.decisions += rewards.len() as u64;
        self.episodes += 1;
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(outcome);
        if self.replay.len() >= self.config.batch_size {
            self.gradient_step();
        }
        self.iteration += 1;
        Ok(outcome)
    }

    /// One RMSProp step on a sampled batch; returns the loss.
    pub fn gradient_step(&mut self) -> f64 {
        let batch = self
            .replay
            .sample(&mut self.sampler, self.config.batch_size);
        self.backend.step(&mut self.net, &mut self.opt, &batch)
    }

    /// Evaluates greedily on `env` (the task named `task`) and appends the
    /// point to the learning curve.
    pub fn record_curve_point(
        &mut self,
        task: &str,
        env: &mut dyn Env,
    ) -> Result<CurvePoint, EnvError> {
        let s = evaluate(
            &self.net,
            env,
            self.config.eval_episodes,
            self.config.eval_seed,
        )?;
        let p = curve_point(task, self.iteration, &s);
        self.curve.push(p.clone());
        Ok(p)
    }

    /// Copies weights from another run's checkpoint (fine-tuning). The
    /// optimizer state and the replay buffer start empty: the source's
    /// squared-gradient averages and its stored returns belong to another
    /// task, and a fine-tuned run should be comparable to a scratch run that
    /// differs only in its initial weights.
    pub fn init_from(
        &mut self,
        weights: &[(String, Vec<i64>, Vec<f32>)],
        hash: String,
    ) -> Result<(), String> {
        self.net.import(weights)?;
        self.init = Some(hash);
        Ok(())
    }

    /// Whether the weights, optimizer state and buffers are those of `t`.
    pub fn same_state(&self, t: &Trainer) -> bool {
        self.net.export() == t.net.export()
            && self.opt.square_avg == t.opt.square_avg
            && self.replay == t.replay
            && self.explore == t.explore
            && self.sampler == t.sampler
            && (self.iteration, self.episodes, self.decisions)
                == (t.iteration, t.episodes, t.decisions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn returns_discount_by_the_steps_each_decision_took() {
        // wait 2 (-0.02), wait 8 (-0.08), go: 10 steps then success (-0.10 + 1).
        let g = returns(&[(-0.02, 2), (-0.08, 8), (0.9, 10)], 0.9);
        assert!((g[2] - 0.9).abs() < 1e-12);
        assert!((g[1] - (-0.08 + 0.9f64.powi(8) * 0.9)).abs() < 1e-12);
        assert!((g[0] - (-0.02 + 0.9f64.powi(2) * g[1])).abs() < 1e-12);
    }
}
