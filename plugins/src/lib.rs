#![doc = include_str!("../README.md")]

pub mod arm;
pub mod ball_balance;
pub mod block_push;
pub mod cartpole;
pub mod navigation;
pub mod physics;
pub mod priority;
