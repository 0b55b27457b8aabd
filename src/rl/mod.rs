//! Learning: the paper's Q-network, the replay of n-step returns, the DQN
//! loop, greedy evaluation, and checkpoints that resume exactly.
pub mod checkpoint;
pub mod dqn;
pub mod inference;
pub mod network;
pub mod replay;
pub mod rmsprop;
pub mod train;
