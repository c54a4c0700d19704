//! Adam, fused: one pass over each parameter's values per step instead of a dozen tensor
//! operations that each allocate (candle's `AdamW` does the latter).

use candle_core::{Tensor, Var, backprop::GradStore};
use rayon::prelude::*;

use crate::error::PolicyError;
use crate::kernels::flush;
use crate::mlp::Values;

/// Adam without weight decay (β₁ = 0.9, β₂ = 0.999, ε = 1e-8), as in PyTorch's default.
pub struct Adam {
    vars: Vec<Var>,
    first: Vec<Vec<f32>>,
    second: Vec<Vec<f32>>,
    learning_rate: f64,
    steps: i32,
}

/// What an [`Adam`] carries from one step to the next: the moment estimates and the step count.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct AdamState {
    first: Vec<Vec<f32>>,
    second: Vec<Vec<f32>>,
    steps: i32,
}

impl Adam {
    /// The moments and step count, for a snapshot.
    pub fn state(&self) -> AdamState {
        AdamState { first: self.first.clone(), second: self.second.clone(), steps: self.steps }
    }

    /// Restores what [`Adam::state`] returned for an optimizer of the same parameters.
    pub fn restore(&mut self, state: AdamState) -> Result<(), PolicyError> {
        let sizes = |m: &[Vec<f32>]| m.iter().map(Vec::len).collect::<Vec<_>>();
        if sizes(&state.first) != sizes(&self.first) || sizes(&state.second) != sizes(&self.second) {
            return Err(PolicyError::Checkpoint(format!(
                "the saved optimizer has moments of sizes {:?}, this one {:?}",
                sizes(&state.first),
                sizes(&self.first)
            )));
        }
        (self.first, self.second, self.steps) = (state.first, state.second, state.steps);
        Ok(())
    }

    /// An optimizer of `vars` with `learning_rate`.
    pub fn new(vars: Vec<Var>, learning_rate: f64) -> Self {
        let first = vars.iter().map(|v| vec![0.0; v.as_tensor().elem_count()]).collect();
        let second = vars.iter().map(|v| vec![0.0; v.as_tensor().elem_count()]).collect();
        Self { vars, first, second, learning_rate, steps: 0 }
    }

    /// Parameter values it updates per step.
    pub fn parameters(&self) -> u64 {
        self.first.iter().map(|m| m.len() as u64).sum()
    }

    /// Backpropagates `loss` and takes one step.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<(), PolicyError> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// One step with the gradients in `grads`.
    pub fn step(&mut self, grads: &GradStore) -> Result<(), PolicyError> {
        let mut values = Vec::with_capacity(self.vars.len());
        for v in &self.vars {
            values.push(match grads.get(v.as_tensor()) {
                Some(g) => Some(g.flatten_all()?.to_vec1::<f32>()?),
                None => None,
            });
        }
        let grads: Vec<Option<&[f32]>> = values.iter().map(|g| g.as_deref()).collect();
        self.update(&grads)
    }

    /// One step with one gradient per variable (its values in row-major order), in the order
    /// the optimizer was given them.
    pub fn step_with(&mut self, grads: &[Vec<f32>]) -> Result<(), PolicyError> {
        if grads.len() != self.vars.len() {
            let message = format!("{} gradients for {} parameters", grads.len(), self.vars.len());
            return Err(candle_core::Error::Msg(message).into());
        }
        let grads: Vec<Option<&[f32]>> = grads.iter().map(|g| Some(g.as_slice())).collect();
        self.update(&grads)
    }

    fn update(&mut self, grads: &[Option<&[f32]>]) -> Result<(), PolicyError> {
        self.steps += 1;
        let step = AdamStep {
            lr: self.learning_rate as f32,
            scale_m: 1.0 / (1.0 - B1.powi(self.steps)),
            scale_v: 1.0 / (1.0 - B2.powi(self.steps)),
        };
        for (((var, m), v), g) in self.vars.iter().zip(&mut self.first).zip(&mut self.second).zip(grads) {
            let Some(g) = g else { continue };
            if g.len() != m.len() {
                let message = format!("a gradient of {} values for a parameter of {}", g.len(), m.len());
                return Err(candle_core::Error::Msg(message).into());
            }
            let values = Values::of([var.as_tensor()])?;
            let mut theta = vec![0.0; m.len()];
            let old = values.get(0);
            if rayon::current_num_threads() > 1 && m.len() > CHUNK {
                let chunks = (
                    theta.par_chunks_mut(CHUNK),
                    old.par_chunks(CHUNK),
                    g.par_chunks(CHUNK),
                    m.par_chunks_mut(CHUNK),
                    v.par_chunks_mut(CHUNK),
                );
                chunks.into_par_iter().for_each(|(t, o, g, m, v)| step.apply(t, o, g, m, v));
            } else {
                step.apply(&mut theta, old, g, m, v);
            }
            drop(values);
            var.set(&Tensor::from_vec(theta, var.as_tensor().shape(), var.as_tensor().device())?)?;
        }
        Ok(())
    }
}

/// Adam's constants (β₁ = 0.9, β₂ = 0.999, ε = 1e-8, as PyTorch's default).
const B1: f32 = 0.9;
const B2: f32 = 0.999;
const EPS: f32 = 1e-8;
/// Values per task when the update runs on several threads.
const CHUNK: usize = 16 * 1024;

/// One step's scalars.
#[derive(Clone, Copy)]
struct AdamStep {
    lr: f32,
    scale_m: f32,
    scale_v: f32,
}

impl AdamStep {
    /// The update of one run of values: plain indexed loops over equal lengths, which the
    /// compiler vectorizes (an iterator chain collecting into a new vector did not).
    fn apply(self, theta: &mut [f32], old: &[f32], g: &[f32], m: &mut [f32], v: &mut [f32]) {
        let n = theta.len();
        let (old, g, m, v) = (&old[..n], &g[..n], &mut m[..n], &mut v[..n]);
        for i in 0..n {
            // Without flushing, the moments of parameters whose gradients vanish decay into
            // subnormal numbers, on which arithmetic is two orders of magnitude slower.
            m[i] = flush(B1 * m[i] + (1.0 - B1) * g[i]);
            v[i] = flush(B2 * v[i] + (1.0 - B2) * g[i] * g[i]);
            theta[i] = old[i] - self.lr * (m[i] * self.scale_m) / ((v[i] * self.scale_v).sqrt() + EPS);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use candle_nn::optim::{AdamW, Optimizer, ParamsAdamW};

    #[test]
    fn matches_candles_adam_without_weight_decay() {
        let start = Tensor::from_vec(vec![0.5f32, -1.0, 2.0], 3, &Device::Cpu).expect("t");
        let (a, b) = (
            Var::from_tensor(&start).expect("var"),
            Var::from_tensor(&start.copy().expect("c")).expect("var"),
        );
        let mut ours = Adam::new(vec![a.clone()], 0.01);
        let mut theirs =
            AdamW::new(vec![b.clone()], ParamsAdamW { lr: 0.01, weight_decay: 0.0, ..Default::default() })
                .expect("adam");
        for _ in 0..20 {
            ours.backward_step(&a.as_tensor().sqr().expect("sq").sum_all().expect("sum")).expect("ours");
            theirs.backward_step(&b.as_tensor().sqr().expect("sq").sum_all().expect("sum")).expect("theirs");
        }
        let (x, y) = (a.as_tensor().to_vec1::<f32>().expect("a"), b.as_tensor().to_vec1::<f32>().expect("b"));
        for (p, q) in x.iter().zip(&y) {
            assert!((p - q).abs() < 1e-5, "{x:?} vs {y:?}");
        }
    }
}
