//! The five intersection tasks of the paper and what distinguishes them: the
//! ego's manoeuvre and the number of lanes each way on the crossing road.
use std::fmt;
use std::str::FromStr;

/// What the ego does at the junction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Manoeuvre {
    /// Turn right, merging with traffic from the left.
    Right,
    /// Turn left across the near lanes into the far lanes.
    Left,
    /// Cross straight over.
    Forward,
}

/// One of the paper's five tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Task {
    Right,
    Left,
    Left2,
    Forward,
    Challenge,
}

impl Task {
    /// All tasks, in the paper's order.
    pub const ALL: [Task; 5] = [Task::Right, Task::Left, Task::Left2, Task::Forward, Task::Challenge];

    /// The task's name as written in specs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Task::Right => "right",
            Task::Left => "left",
            Task::Left2 => "left2",
            Task::Forward => "forward",
            Task::Challenge => "challenge",
        }
    }

    /// The ego's manoeuvre.
    pub fn manoeuvre(self) -> Manoeuvre {
        match self {
            Task::Right => Manoeuvre::Right,
            Task::Left | Task::Left2 => Manoeuvre::Left,
            Task::Forward | Task::Challenge => Manoeuvre::Forward,
        }
    }

    /// Lanes in each direction of the crossing road (the paper's default).
    pub fn default_lanes(self) -> u32 {
        match self {
            Task::Right | Task::Left | Task::Forward => 1,
            Task::Left2 => 2,
            Task::Challenge => 3,
        }
    }

    /// All valid names, comma-separated, for error messages.
    pub fn valid_names() -> String {
        Task::ALL.iter().map(|t| t.name()).collect::<Vec<_>>().join(", ")
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown task name.
#[derive(Debug, thiserror::Error)]
#[error("unknown task `{name}`\n  (hint: valid tasks are {})", Task::valid_names())]
pub struct UnknownTask {
    pub name: String,
}

impl FromStr for Task {
    type Err = UnknownTask;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Task::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| UnknownTask { name: s.to_owned() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for t in Task::ALL {
            assert_eq!(t.name().parse::<Task>().unwrap(), t);
        }
    }

    #[test]
    fn unknown_task_lists_valid_ones() {
        let e = "lefty".parse::<Task>().unwrap_err().to_string();
        assert!(e.contains("lefty") && e.contains("right, left, left2, forward, challenge"), "{e}");
    }
}
