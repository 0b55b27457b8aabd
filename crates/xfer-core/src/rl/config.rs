//! The DQN's hyperparameters, as the spec's `dqn:` section and the worker's
//! job file carry them: one documented field each, their defaults and
//! limits, the check that reports the first bad one, and when the learning
//! curve is evaluated. The learning itself is the engine's (`xfer::rl::dqn`).
use serde::{Deserialize, Serialize};

use super::numerics::Numerics;
use super::schedule::EvalAt;

/// Hyperparameters. The paper gives batch 60, ε = 0.05 and RMSProp; the
/// learning rate, γ and the replay size are ours.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DqnConfig {
    /// RMSProp learning rate.
    pub learning_rate: f64,
    /// RMSProp smoothing constant of the squared-gradient average.
    pub rms_alpha: f64,
    /// RMSProp term added to the denominator.
    pub rms_eps: f64,
    /// Discount per SUMO step (0.2 s); a wait of k steps is discounted γ^k.
    pub gamma: f64,
    /// Decisions per gradient step (paper: 60).
    pub batch_size: usize,
    /// Exploration rate of the ε-greedy behaviour policy (paper: 0.05).
    pub epsilon: f64,
    /// Replay capacity, in decisions.
    pub replay_capacity: usize,
    /// Evaluate for the learning curve every this many iterations, from 0
    /// (0: never, or at `eval_at` instead).
    pub eval_every: u64,
    /// Evaluate for the learning curve at exactly these iterations instead
    /// (see `schedule`); needs `eval_every: 0`. Left out of the serialised
    /// settings when empty, so runs without it keep their ids.
    #[serde(skip_serializing_if = "EvalAt::is_empty")]
    pub eval_at: EvalAt,
    /// Greedy episodes per evaluation.
    pub eval_episodes: u64,
    /// Seed of the evaluation episodes, shared by every model.
    pub eval_seed: u64,
    /// What computes the gradient step: `rust` (xfer's own kernels over the
    /// sparse observations; the default) or `tch` (libtorch's autograd).
    /// The two give equal gradients up to rounding, not the same bits, so it
    /// is part of every run's id.
    pub backend: Backend,
    /// torch threads (the `tch` backend); results are bitwise reproducible
    /// for a fixed count. The `rust` backend runs on one thread.
    pub threads: i32,
    /// `native` (fastest; numbers tied to the CPU) or `portable` (instruction
    /// sets pinned: the same numbers on any x86-64 CPU). Left out of the
    /// serialised settings when native, so native runs keep their ids.
    #[serde(skip_serializing_if = "Numerics::is_native")]
    pub numerics: Numerics,
}

impl Default for DqnConfig {
    fn default() -> Self {
        DqnConfig {
            learning_rate: 5e-4,
            rms_alpha: 0.95,
            rms_eps: 0.01,
            gamma: 0.99,
            batch_size: 60,
            epsilon: 0.05,
            replay_capacity: 100_000,
            eval_every: 1000,
            eval_at: EvalAt::default(),
            eval_episodes: 100,
            eval_seed: 0,
            backend: Backend::Rust,
            threads: 1,
            numerics: Numerics::Native,
        }
    }
}

/// What computes the gradient of a step (`DqnConfig::backend`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// xfer's forward and backward pass in Rust, over the occupied cells of
    /// each observation; one thread, the same bits on any x86-64 CPU.
    #[default]
    Rust,
    /// libtorch's autograd on the dense batch.
    Tch,
}

/// Most torch threads a run may ask for.
pub const MAX_THREADS: i32 = 256;
/// Largest batch, in decisions (a batch is 5.6 kB a decision, dense).
pub const MAX_BATCH_SIZE: usize = 10_000;
/// Largest replay capacity, in decisions (the paper's is 100k).
pub const MAX_REPLAY_CAPACITY: usize = 10_000_000;
/// Most greedy episodes per learning-curve evaluation.
pub const MAX_EVAL_EPISODES: u64 = 1_000_000;

/// An invalid hyperparameter.
#[derive(Debug, thiserror::Error)]
#[error("invalid DQN setting `{field}` = {value}: {problem}")]
pub struct ConfigError {
    pub field: &'static str,
    pub value: String,
    pub problem: &'static str,
}

impl DqnConfig {
    /// Checks the settings, reporting the first problem.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, value: String, problem| {
            Err(ConfigError {
                field,
                value,
                problem,
            })
        };
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return bad(
                "learning_rate",
                self.learning_rate.to_string(),
                "must be positive",
            );
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return bad("gamma", self.gamma.to_string(), "must be in (0, 1]");
        }
        if !(0.0..=1.0).contains(&self.epsilon) {
            return bad("epsilon", self.epsilon.to_string(), "must be in [0, 1]");
        }
        if self.batch_size == 0 || self.batch_size > MAX_BATCH_SIZE {
            return bad(
                "batch_size",
                self.batch_size.to_string(),
                "must be from 1 to 10000",
            );
        }
        if self.replay_capacity < self.batch_size {
            return bad(
                "replay_capacity",
                self.replay_capacity.to_string(),
                "must hold at least one batch",
            );
        }
        if self.replay_capacity > MAX_REPLAY_CAPACITY {
            return bad(
                "replay_capacity",
                self.replay_capacity.to_string(),
                "must be at most 10000000",
            );
        }
        if !(0.0..1.0).contains(&self.rms_alpha) {
            return bad("rms_alpha", self.rms_alpha.to_string(), "must be in [0, 1)");
        }
        if !(self.rms_eps.is_finite() && self.rms_eps > 0.0) {
            return bad("rms_eps", self.rms_eps.to_string(), "must be positive");
        }
        if self.eval_every > 0 && !self.eval_at.is_empty() {
            return bad(
                "eval_at",
                format!("{:?}", self.eval_at.points()),
                "cannot be combined with eval_every: give one schedule (eval_every: 0 with eval_at, or eval_every alone)",
            );
        }
        if self.eval_every > 0 && self.eval_episodes == 0 {
            return bad("eval_episodes", "0".into(), "must be at least 1 when eval_every is set (or set eval_every: 0 for no learning curve)");
        }
        if !self.eval_at.is_empty() && self.eval_episodes == 0 {
            return bad(
                "eval_episodes",
                "0".into(),
                "must be at least 1 when eval_at lists evaluation points",
            );
        }
        if self.eval_episodes > MAX_EVAL_EPISODES {
            return bad(
                "eval_episodes",
                self.eval_episodes.to_string(),
                "must be at most 1000000",
            );
        }
        if !(1..=MAX_THREADS).contains(&self.threads) {
            return bad("threads", self.threads.to_string(), "must be from 1 to 256");
        }
        if self.threads != 1 && self.backend == Backend::Rust {
            return bad(
                "threads",
                self.threads.to_string(),
                "applies to `backend: tch` only: the rust backend runs on one thread (set backend: tch, or leave threads out)",
            );
        }

        Ok(())
    }

    /// Whether the learning curve is evaluated after `iteration` iterations:
    /// at the `eval_at` points when given, else every `eval_every` from 0.
    pub fn evaluates_at(&self, iteration: u64) -> bool {
        if !self.eval_at.is_empty() {
            self.eval_at.contains(iteration)
        } else {
            self.eval_every > 0 && iteration % self.eval_every == 0
        }
    }

    /// How many curve evaluations a run makes from `done` iterations (the
    /// point at `done` itself only when `done` is 0) up to `to`.
    pub fn evaluations_between(&self, done: u64, to: u64) -> u64 {
        let counts = |p: u64| p <= to && (p > done || (p == 0 && done == 0));
        if !self.eval_at.is_empty() {
            self.eval_at.points().iter().filter(|p| counts(**p)).count() as u64
        } else {
            match (
                to.checked_div(self.eval_every),
                done.checked_div(self.eval_every),
            ) {
                (Some(upto), Some(before)) => upto - before + u64::from(done == 0),
                _ => 0,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_bad_values_are_named() {
        DqnConfig::default().validate().unwrap();
        let e = DqnConfig {
            gamma: 0.0,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.field, "gamma");
        let both = DqnConfig {
            eval_at: EvalAt::from_points(&[0, 10]).unwrap(),
            ..Default::default()
        };
        assert_eq!(both.validate().unwrap_err().field, "eval_at");
        // Each RMSProp setting is named for itself.
        assert_eq!(
            DqnConfig {
                rms_eps: 0.0,
                ..Default::default()
            }
            .validate()
            .unwrap_err()
            .field,
            "rms_eps"
        );
        assert_eq!(
            DqnConfig {
                rms_eps: f64::NAN,
                ..Default::default()
            }
            .validate()
            .unwrap_err()
            .field,
            "rms_eps"
        );
        assert_eq!(
            DqnConfig {
                rms_alpha: 1.0,
                ..Default::default()
            }
            .validate()
            .unwrap_err()
            .field,
            "rms_alpha"
        );
    }

    #[test]
    fn the_curve_is_evaluated_every_eval_every_or_at_eval_at() {
        let every = DqnConfig {
            eval_every: 100,
            ..Default::default()
        };
        assert!(every.evaluates_at(0) && every.evaluates_at(300) && !every.evaluates_at(150));
        assert_eq!(
            (
                every.evaluations_between(0, 1000),
                every.evaluations_between(250, 1000)
            ),
            (11, 8)
        );
        let at = DqnConfig {
            eval_every: 0,
            eval_at: EvalAt::from_points(&[0, 10, 30, 100, 1000]).unwrap(),
            ..Default::default()
        };
        assert!(
            at.evaluates_at(0)
                && at.evaluates_at(30)
                && !at.evaluates_at(20)
                && !at.evaluates_at(200)
        );
        assert_eq!(
            (
                at.evaluations_between(0, 100),
                at.evaluations_between(10, 2000)
            ),
            (4, 3)
        );
        let never = DqnConfig {
            eval_every: 0,
            ..Default::default()
        };
        assert!(!never.evaluates_at(0));
        assert_eq!(never.evaluations_between(0, 100), 0);
        // Runs without eval_at serialise as before (their ids do not change).
        assert!(!serde_yaml::to_string(&every).unwrap().contains("eval_at"));
        assert!(serde_yaml::to_string(&at)
            .unwrap()
            .contains("eval_at:\n- 0\n- 10"));
    }
}
