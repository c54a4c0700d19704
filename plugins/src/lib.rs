#![doc = include_str!("../README.md")]

pub mod navigation;
pub mod priority;
