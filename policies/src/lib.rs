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
pub use learned::{
    ConstraintSource, CriticConfig, LearnedAgent, LearnedAgentConfig, PretrainingConfig, SourceNoise,
};
pub use memory::{Demonstrations, Sample, Transitions};
pub use mlp::{BatchedMlp, Gradients, Head, Precision, Trace};

/// The kernel of bf16 products: which one runs (the AVX512-BF16 instruction or its exact
/// emulation) and the arithmetic both compute. Both operands are rounded as [`bf16::to_bf16`]
/// rounds them; the inner dimension is read in pairs (the last padded with a zero when it is
/// odd), and every element of a product is one chain of [`bf16::dot_pair`] over the pairs in order,
/// from 0 (or from the destination's value when accumulating): the same bits whichever kernel
/// runs, on every CPU.
pub mod bf16 {
    pub use crate::kernels::bf16::{
        Bf16Kernel, dot_pair, has_instruction, instruction_agrees, kernel, set_kernel, to_bf16,
    };
}
pub use normalize::Normalizer;
