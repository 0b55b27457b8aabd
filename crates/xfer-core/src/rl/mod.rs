//! Learning's settings, as the spec and the job files carry them: the DQN's
//! hyperparameters (`config`), the learning-curve schedules (`schedule`),
//! a learning-curve point (`curve`), the checkpoint files' envelope, names
//! and resume route (`checkpoint_file`) and the numeric signature that decides whether two machines compute the
//! same bits (`numerics`). The learning itself is the engine's (`xfer::rl`).
pub mod checkpoint_file;
pub mod config;
pub mod curve;
pub mod numerics;
pub mod schedule;
