//! Every tunable of the simulated intersections, with the paper's defaults,
//! and their validation. Specs and `xfer sim --set key=value` both land here.
use serde::{Deserialize, Serialize};

use crate::overrides::{self, OverrideError};

/// Simulation parameters. Defaults follow Isele & Cosgun (2017).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimParams {
    /// Simulated seconds per SUMO step (paper: 0.2 s).
    pub step_length: f64,
    /// Episode cap in SUMO steps, waiting and driving together (paper: 100).
    pub max_steps: u32,
    /// Speed limit of every lane, m/s (paper: 20).
    pub speed_limit: f64,
    /// Probability that a lane emits a car within one second (paper: 0.2).
    /// Per step it is `1 - (1 - p)^step_length`, so the per-second figure
    /// holds for any step length.
    pub arrival_probability: f64,
    /// Lanes each way on the crossing road; `None` takes the task's own.
    pub lanes: Option<u32>,
    /// Lane width, m.
    pub lane_width: f64,
    /// Length of each arm of the crossing road, m. Traffic enters at its
    /// ends, just outside the observation grid's 100 m either side.
    pub road_length: f64,
    /// How far past the junction traffic drives before it leaves, m.
    /// Simulating cars that drive away costs SUMO time and tells the ego nothing.
    pub exit_length: f64,
    /// IDM driver imperfection `sigma` of the traffic (SUMO's dawdling), 0..1.
    pub sigma: f64,
    /// Standard deviation of each car's desired-speed factor around 1.
    pub speed_dev: f64,
    /// IDM desired time headway of the traffic, s.
    pub headway: f64,
    /// Steps simulated after traffic is laid out, before the first decision
    /// (not counted in `max_steps`).
    pub warmup_steps: u32,
    /// When false (the default) the traffic does not brake for an ego that is
    /// already inside the junction: the ego alone answers for the gap it picks.
    pub traffic_yields: bool,
    /// The ego's fixed acceleration once it goes, m/s².
    pub ego_accel: f64,
    /// The ego's top speed on straight road, m/s.
    pub ego_max_speed: f64,
    /// How far the ego's rear must be past the junction to count as clear, m.
    pub clear_margin: f64,
    /// Reward for crossing successfully.
    pub reward_success: f64,
    /// Reward for a collision.
    pub reward_collision: f64,
    /// Reward when the step cap passes.
    pub reward_timeout: f64,
    /// Reward for each SUMO step that passes.
    pub reward_step: f64,
}

impl Default for SimParams {
    fn default() -> Self {
        SimParams {
            step_length: 0.2,
            max_steps: 100,
            speed_limit: 20.0,
            arrival_probability: 0.2,
            lanes: None,
            lane_width: 3.2,
            road_length: 110.0,
            exit_length: 40.0,
            sigma: 0.5,
            speed_dev: 0.1,
            headway: 1.0,
            warmup_steps: 5,
            traffic_yields: false,
            ego_accel: 2.5,
            ego_max_speed: 15.0,
            clear_margin: 1.0,
            reward_success: 1.0,
            reward_collision: -1.0,
            reward_timeout: 0.0,
            reward_step: -0.01,
        }
    }
}

/// One invalid parameter.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("`{field}` = {value}: {problem} (hint: {hint})")]
pub struct ParamError {
    pub field: &'static str,
    pub value: String,
    pub problem: &'static str,
    pub hint: &'static str,
}

/// Problems found in a set of parameters, all of them at once.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    #[error("invalid simulation parameters:\n{}", list(.0))]
    Invalid(Vec<ParamError>),
    #[error(transparent)]
    Override(#[from] OverrideError),
}

fn list(errors: &[ParamError]) -> String {
    errors
        .iter()
        .map(|e| format!("  - {e}"))
        .collect::<Vec<_>>()
        .join("\n")
}

impl SimParams {
    /// Applies `key=value` overrides; values are YAML scalars.
    pub fn with_overrides<'a>(
        self,
        pairs: impl IntoIterator<Item = &'a str>,
    ) -> Result<SimParams, ParamsError> {
        Ok(overrides::apply(self, pairs)?)
    }

    /// Checks every parameter and reports all problems together.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let mut errors = Vec::new();
        let mut check = |ok: bool,
                         field: &'static str,
                         value: String,
                         problem: &'static str,
                         hint: &'static str| {
            if !ok {
                errors.push(ParamError {
                    field,
                    value,
                    problem,
                    hint,
                });
            }
        };
        let finite_pos = |x: f64| x.is_finite() && x > 0.0;
        check(
            finite_pos(self.step_length),
            "step_length",
            self.step_length.to_string(),
            "must be a positive number of seconds",
            "the paper uses 0.2",
        );
        check(
            self.max_steps > 0,
            "max_steps",
            self.max_steps.to_string(),
            "must be at least 1",
            "the paper caps episodes at 100 steps",
        );
        check(
            finite_pos(self.speed_limit),
            "speed_limit",
            self.speed_limit.to_string(),
            "must be a positive speed in m/s",
            "the paper uses 20",
        );
        check(
            (0.0..=1.0).contains(&self.arrival_probability),
            "arrival_probability",
            self.arrival_probability.to_string(),
            "must be a probability in [0, 1]",
            "the paper uses 0.2 per second",
        );
        if let Some(l) = self.lanes {
            check(
                (1..=4).contains(&l),
                "lanes",
                l.to_string(),
                "must be between 1 and 4 lanes each way",
                "leave it unset to use the task's own",
            );
        }
        check(
            self.lane_width.is_finite() && self.lane_width >= 2.0 && self.lane_width <= 6.0,
            "lane_width",
            self.lane_width.to_string(),
            "must be between 2 and 6 m",
            "the default is 3.2",
        );
        check(
            self.road_length.is_finite() && self.road_length >= 50.0 && self.road_length <= 2000.0,
            "road_length",
            self.road_length.to_string(),
            "must be between 50 and 2000 m",
            "the default is 110, just beyond the observation grid",
        );
        check(
            self.exit_length.is_finite()
                && self.exit_length >= 20.0
                && self.exit_length <= self.road_length.max(20.0),
            "exit_length",
            self.exit_length.to_string(),
            "must be between 20 m and road_length",
            "the default is 40",
        );
        check(
            (0.0..=1.0).contains(&self.sigma),
            "sigma",
            self.sigma.to_string(),
            "must be in [0, 1]",
            "SUMO's driver imperfection; the default is 0.5",
        );
        check(
            self.speed_dev.is_finite() && (0.0..=0.5).contains(&self.speed_dev),
            "speed_dev",
            self.speed_dev.to_string(),
            "must be in [0, 0.5]",
            "the default is 0.1",
        );
        check(
            finite_pos(self.headway),
            "headway",
            self.headway.to_string(),
            "must be a positive time in seconds",
            "the default is 1.0",
        );
        check(
            self.warmup_steps <= 10_000,
            "warmup_steps",
            self.warmup_steps.to_string(),
            "must be at most 10000",
            "the default is 5",
        );
        check(
            finite_pos(self.ego_accel),
            "ego_accel",
            self.ego_accel.to_string(),
            "must be a positive acceleration in m/s²",
            "the default is 2.5",
        );
        check(
            finite_pos(self.ego_max_speed),
            "ego_max_speed",
            self.ego_max_speed.to_string(),
            "must be a positive speed in m/s",
            "the default is 15",
        );
        check(
            self.clear_margin.is_finite() && self.clear_margin >= 0.0,
            "clear_margin",
            self.clear_margin.to_string(),
            "must be zero or more metres",
            "the default is 1",
        );
        for (field, v) in [
            ("reward_success", self.reward_success),
            ("reward_collision", self.reward_collision),
            ("reward_timeout", self.reward_timeout),
            ("reward_step", self.reward_step),
        ] {
            check(
                v.is_finite(),
                field,
                v.to_string(),
                "must be a finite number",
                "the defaults are 1, -1, 0 and -0.01",
            );
        }
        if errors.is_empty() {
            Ok(())
        } else {
            Err(ParamsError::Invalid(errors))
        }
    }

    /// The reward for how an episode ended.
    pub fn terminal_reward(&self, outcome: super::outcome::Outcome) -> f64 {
        match outcome {
            super::outcome::Outcome::Success => self.reward_success,
            super::outcome::Outcome::Collision => self.reward_collision,
            super::outcome::Outcome::Timeout => self.reward_timeout,
        }
    }

    /// Probability that a lane emits a car in one SUMO step.
    pub fn arrival_per_step(&self) -> f64 {
        1.0 - (1.0 - self.arrival_probability).powf(self.step_length)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid() {
        SimParams::default().validate().unwrap();
    }

    #[test]
    fn all_problems_are_reported_together() {
        let p = SimParams::default()
            .with_overrides(["arrival_probability=-0.1", "lanes=0", "step_length=0"])
            .unwrap();
        let msg = p.validate().unwrap_err().to_string();
        for field in ["arrival_probability", "lanes", "step_length"] {
            assert!(msg.contains(field), "{msg}");
        }
    }

    #[test]
    fn unknown_key_lists_valid_keys() {
        let e = SimParams::default()
            .with_overrides(["arrival=0.3"])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("arrival") && e.contains("arrival_probability"),
            "{e}"
        );
    }

    #[test]
    fn per_step_probability_compounds_to_the_per_second_one() {
        let p = SimParams::default();
        let none_in_a_second = (1.0 - p.arrival_per_step()).powf(1.0 / p.step_length);
        assert!((none_in_a_second - 0.8).abs() < 1e-12);
    }
}
