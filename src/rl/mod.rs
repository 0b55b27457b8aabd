//! Learning: the paper's Q-network, its decision path and its gradient in
//! Rust (or on tch), the replay buffer of n-step returns, the DQN loop,
//! greedy evaluation, RMSProp, checkpoints that resume exactly, and training
//! runs. The settings — hyperparameters
//! (`config`), learning-curve schedules (`schedule`), a curve point
//! (`curve`) and the numeric
//! signature that decides whether two machines compute the same bits
//! (`numerics`) — are plain data that the spec and the planner read too, so
//! they are owned by `xfer_core::rl` and re-exported here.
//!
//! The modules import one way, each only from those before it here: `arch`
//! (sizes, names, the typed layouts), `isa`, `replay`; `layout` (the one
//! conversion between the layouts); `inference`, `rmsprop`, `tch_net`;
//! `backprop`; `network`; `backend`; `dqn`; `checkpoint`; `train`.
pub use xfer_core::rl::{checkpoint_file, config, curve, numerics, schedule};

pub mod arch;
pub mod backend;
pub mod backprop;
pub mod checkpoint;
pub mod dqn;
pub mod inference;
pub mod isa;
pub mod layout;
pub mod network;
pub mod replay;
pub mod rmsprop;
pub mod tch_net;
pub mod train;
