#![doc = include_str!("../README.md")]

/// Robots a physical environment simulates side by side while it rolls out offline data (its
/// supervisor's demonstrations, its constraint data); fewer when fewer transitions are asked
/// for. The rollouts draw from their random streams robot by robot, so another number gives
/// every run other offline data.
pub const OFFLINE_ROBOTS: usize = 32;

pub mod arm;
pub mod ball_balance;
pub mod block_push;
pub mod cartpole;
pub mod navigation;
pub mod physics;
pub mod priority;
