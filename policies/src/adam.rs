//! Adam, fused: one pass over each parameter's values per step instead of a dozen tensor
//! operations that each allocate (candle's `AdamW` does the latter).

use candle_core::{Tensor, Var, backprop::GradStore};

use crate::error::PolicyError;

/// Adam without weight decay (β₁ = 0.9, β₂ = 0.999, ε = 1e-8), as in PyTorch's default.
pub struct Adam {
    vars: Vec<Var>,
    first: Vec<Vec<f32>>,
    second: Vec<Vec<f32>>,
    learning_rate: f64,
    steps: i32,
}

impl Adam {
    /// An optimizer of `vars` with `learning_rate`.
    pub fn new(vars: Vec<Var>, learning_rate: f64) -> Self {
        let first = vars.iter().map(|v| vec![0.0; v.as_tensor().elem_count()]).collect();
        let second = vars.iter().map(|v| vec![0.0; v.as_tensor().elem_count()]).collect();
        Self { vars, first, second, learning_rate, steps: 0 }
    }

    /// Backpropagates `loss` and takes one step.
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<(), PolicyError> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// One step with the gradients in `grads`.
    pub fn step(&mut self, grads: &GradStore) -> Result<(), PolicyError> {
        let grads: Vec<Option<Tensor>> =
            self.vars.iter().map(|v| grads.get(v.as_tensor()).cloned()).collect();
        self.update(&grads)
    }

    /// One step with one gradient per variable, in the order the optimizer was given them.
    pub fn step_with(&mut self, grads: &[Tensor]) -> Result<(), PolicyError> {
        if grads.len() != self.vars.len() {
            let message = format!("{} gradients for {} parameters", grads.len(), self.vars.len());
            return Err(candle_core::Error::Msg(message).into());
        }
        let grads: Vec<Option<Tensor>> = grads.iter().cloned().map(Some).collect();
        self.update(&grads)
    }

    fn update(&mut self, grads: &[Option<Tensor>]) -> Result<(), PolicyError> {
        const B1: f32 = 0.9;
        const B2: f32 = 0.999;
        const EPS: f32 = 1e-8;
        self.steps += 1;
        let scale_m = 1.0 / (1.0 - B1.powi(self.steps));
        let scale_v = 1.0 / (1.0 - B2.powi(self.steps));
        let lr = self.learning_rate as f32;
        for (((var, m), v), g) in self.vars.iter().zip(&mut self.first).zip(&mut self.second).zip(grads) {
            let Some(g) = g else { continue };
            let g = g.flatten_all()?.to_vec1::<f32>()?;
            let mut theta = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            for k in 0..theta.len() {
                m[k] = B1 * m[k] + (1.0 - B1) * g[k];
                v[k] = B2 * v[k] + (1.0 - B2) * g[k] * g[k];
                theta[k] -= lr * (m[k] * scale_m) / ((v[k] * scale_v).sqrt() + EPS);
            }
            var.set(&Tensor::from_vec(theta, var.as_tensor().shape(), var.as_tensor().device())?)?;
        }
        Ok(())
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
