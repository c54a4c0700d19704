//! Priority functions: how the fleet ranks robots for the humans' attention.

mod budget;
mod cur;
mod named;
mod random;
mod thrifty;

pub use budget::{BudgetRandomConfig, BudgetRandomPriority};
pub use cur::{Component, CurConfig, CurPriority, parse_order};
pub use named::{BehaviorCloning, CurNoWarmup, Ensemble, EnsembleConfig, register};
pub use random::{RandomConfig, RandomPriority};
pub use thrifty::{RunningStats, ThriftyConfig, ThriftyPriority};
