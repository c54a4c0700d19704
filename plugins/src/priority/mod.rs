//! Priority functions: how the fleet ranks robots for the humans' attention.

mod constraint;
mod seeded_random;

pub use constraint::ConstraintPriority;
pub use seeded_random::{SeededRandomConfig, SeededRandomPriority};
