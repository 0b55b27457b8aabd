//! Learning: the paper's Q-network, the replay of n-step returns, the DQN
//! loop, greedy evaluation, checkpoints that resume exactly, and the
//! numeric signature that decides whether two machines compute the same bits.
pub mod checkpoint;
pub mod dqn;
pub mod inference;
pub mod network;
pub mod numerics;
pub mod replay;
pub mod rmsprop;
pub mod schedule;
pub mod train;
