//! What an agent trains and is evaluated on: one of the paper's five SUMO
//! intersection tasks (the ego's manoeuvre and the lanes each way on the
//! crossing road), or a recorded intersection; how each is named and
//! identified. Opening one as an `Env` is the engine's (`xfer::sim::open`).
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::recording::{Recording, RecordingError};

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

/// One of the paper's five SUMO tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SumoTask {
    Right,
    Left,
    Left2,
    Forward,
    Challenge,
}

impl SumoTask {
    /// All tasks, in the paper's order.
    pub const ALL: [SumoTask; 5] = [
        SumoTask::Right,
        SumoTask::Left,
        SumoTask::Left2,
        SumoTask::Forward,
        SumoTask::Challenge,
    ];

    /// The task's name as written in specs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            SumoTask::Right => "right",
            SumoTask::Left => "left",
            SumoTask::Left2 => "left2",
            SumoTask::Forward => "forward",
            SumoTask::Challenge => "challenge",
        }
    }

    /// The ego's manoeuvre.
    pub fn manoeuvre(self) -> Manoeuvre {
        match self {
            SumoTask::Right => Manoeuvre::Right,
            SumoTask::Left | SumoTask::Left2 => Manoeuvre::Left,
            SumoTask::Forward | SumoTask::Challenge => Manoeuvre::Forward,
        }
    }

    /// Lanes in each direction of the crossing road (the paper's default).
    pub fn default_lanes(self) -> u32 {
        match self {
            SumoTask::Right | SumoTask::Left | SumoTask::Forward => 1,
            SumoTask::Left2 => 2,
            SumoTask::Challenge => 3,
        }
    }

    /// All valid names, comma-separated, for error messages.
    pub fn valid_names() -> String {
        SumoTask::ALL
            .iter()
            .map(|t| t.name())
            .collect::<Vec<_>>()
            .join(", ")
    }
}

impl fmt::Display for SumoTask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown task name.
#[derive(Debug, thiserror::Error)]
#[error("unknown task `{name}`\n  (hint: valid tasks are {}, or the path of a recording's intersection .yaml file)", SumoTask::valid_names())]
pub struct UnknownTask {
    pub name: String,
}

impl FromStr for SumoTask {
    type Err = UnknownTask;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        SumoTask::ALL
            .into_iter()
            .find(|t| t.name() == s)
            .ok_or_else(|| UnknownTask { name: s.to_owned() })
    }
}

/// A recorded intersection as a task: its name, its intersection file and
/// the content hash that identifies it.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct RecordedTask {
    pub name: String,
    pub file: PathBuf,
    pub sha256: String,
}

/// A task: simulated or recorded.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    Sumo(SumoTask),
    Recorded(RecordedTask),
}

/// A task given on the command line that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error(transparent)]
    Unknown(#[from] UnknownTask),
    #[error(transparent)]
    Recording(#[from] RecordingError),
}

impl From<SumoTask> for Task {
    fn from(t: SumoTask) -> Task {
        Task::Sumo(t)
    }
}

impl Task {
    /// The five SUMO tasks, in the paper's order.
    pub fn all_sumo() -> Vec<Task> {
        SumoTask::ALL.into_iter().map(Task::Sumo).collect()
    }

    /// The name in specs, the store and reports.
    pub fn name(&self) -> &str {
        match self {
            Task::Sumo(t) => t.name(),
            Task::Recorded(r) => &r.name,
        }
    }

    /// What identifies the task in run ids and checkpoints: the SUMO task's
    /// name, or the recording's name and content hash. Both matter: the
    /// store and the reports show the name, so a renamed recording is a new
    /// task, and an edited one is too.
    pub fn key(&self) -> String {
        match self {
            Task::Sumo(t) => t.name().to_owned(),
            Task::Recorded(r) => format!("recording:{}:{}", r.name, r.sha256),
        }
    }

    /// The SUMO task, if this is one.
    pub fn sumo(&self) -> Option<SumoTask> {
        match self {
            Task::Sumo(t) => Some(*t),
            Task::Recorded(_) => None,
        }
    }

    /// Loads the recording at `file` (checking all of it) as a task called `name`.
    pub fn recording(name: &str, file: &Path) -> Result<(Task, Recording), RecordingError> {
        let r = Recording::load(file)?;
        let task = Task::Recorded(RecordedTask {
            name: name.to_owned(),
            file: file.to_owned(),
            sha256: r.sha256.clone(),
        });
        Ok((task, r))
    }

    /// A task named on the command line: one of the five names, or the path
    /// of a recording's intersection file (named after its stem).
    pub fn from_cli(s: &str) -> Result<Task, TaskError> {
        Ok(Task::from_cli_loaded(s)?.0)
    }

    /// As `from_cli`, with the recording it loaded and checked where the
    /// task is one (what the Gymnasium package bounds its speed channel by).
    pub fn from_cli_loaded(s: &str) -> Result<(Task, Option<Recording>), TaskError> {
        if let Ok(t) = s.parse::<SumoTask>() {
            return Ok((Task::Sumo(t), None));
        }
        let path = Path::new(s);
        if path.exists() || s.ends_with(".yaml") || s.ends_with(".yml") {
            let name = path
                .file_stem()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned();
            let (task, recording) = Task::recording(&name, path)?;
            return Ok((task, Some(recording)));
        }
        Err(UnknownTask { name: s.to_owned() }.into())
    }
}

impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for t in SumoTask::ALL {
            assert_eq!(t.name().parse::<SumoTask>().unwrap(), t);
        }
    }

    #[test]
    fn unknown_task_lists_valid_ones() {
        let e = "lefty".parse::<SumoTask>().unwrap_err().to_string();
        assert!(
            e.contains("lefty") && e.contains("right, left, left2, forward, challenge"),
            "{e}"
        );
    }
}
