//! Priority functions: how the fleet ranks robots for the humans' attention.

mod constraint;
mod cur;
mod seeded_random;

pub use constraint::ConstraintPriority;
pub use cur::{Component, CurConfig, CurPriority, parse_order};
pub use seeded_random::{SeededRandomConfig, SeededRandomPriority};
