//! Opening a task as an `Env` — a SUMO task starts this process's one SUMO
//! simulation, a recording is read again and must be unchanged — and
//! `SimError`, what opening, recording or playing a task can fail with.
//! This is the one place that knows both simulators; the `Env` contract
//! knows neither.
use super::env::{Env, EnvError};
use super::params::{ParamsError, SimParams};
use super::recorded::{RecordedError, RecordedIntersection};
use super::recording::{Recording, RecordingError};
use super::sumo::{Intersection, IntersectionError};
use super::task::{RecordedTask, Task};

/// Errors of the simulation layer, each from where it arose.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Intersection(#[from] IntersectionError),
    #[error(transparent)]
    Recorded(#[from] RecordedError),
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error(transparent)]
    Params(#[from] ParamsError),
    #[error(transparent)]
    Env(#[from] EnvError),
}

impl SimError {
    /// Whether what was given is at fault (parameters, options, a
    /// recording), not the run: exit code 2 rather than 1.
    pub fn is_bad_input(&self) -> bool {
        match self {
            SimError::Recording(RecordingError::Write { .. }) => false,
            SimError::Params(_)
            | SimError::Recording(_)
            | SimError::Recorded(_)
            | SimError::Intersection(IntersectionError::Params(_)) => true,
            SimError::Intersection(_) | SimError::Env(_) => false,
        }
    }
}

/// Opens `task`'s environment under `params`.
pub fn open(task: &Task, params: SimParams) -> Result<Box<dyn Env>, SimError> {
    Ok(match task {
        Task::Sumo(t) => Box::new(Intersection::new(*t, params)?),
        Task::Recorded(r) => Box::new(open_recorded(r, params)?),
    })
}

/// Opens a recorded task as itself, for what only a recording has (its tracks).
pub fn open_recorded(
    task: &RecordedTask,
    params: SimParams,
) -> Result<RecordedIntersection, SimError> {
    Ok(RecordedIntersection::new(
        &Recording::load_expecting(&task.file, &task.sha256)?,
        params,
    )?)
}
