#![doc = include_str!("../README.md")]

pub mod corrective;
pub mod navigation;
pub mod priority;
