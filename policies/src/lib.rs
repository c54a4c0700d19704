#![doc = include_str!("../README.md")]

mod adam;
mod classifier;
pub mod cpu;
mod error;
pub mod fixed;
mod kernels;
mod learned;
mod memory;
mod mlp;
mod normalize;
mod weights;

pub use adam::Adam;
pub use classifier::{ClassifierNet, ConvEncoder};
pub use error::PolicyError;
pub use learned::{CriticConfig, LearnedAgent, LearnedAgentConfig, PretrainingConfig};
pub use memory::{Demonstrations, Sample, Transitions};
pub use mlp::{BatchedMlp, Gradients, Head, Precision, Trace};
pub use normalize::Normalizer;
