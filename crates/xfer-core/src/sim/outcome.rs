//! How an episode ended: the one outcome type that the simulators produce,
//! the rewards are defined over and the evaluations count.

/// How an episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Outcome {
    /// The ego cleared the conflict zone.
    Success,
    /// The ego touched a car.
    Collision,
    /// The step cap passed.
    Timeout,
}

impl Outcome {
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Collision => "collision",
            Outcome::Timeout => "timeout",
        }
    }
}
