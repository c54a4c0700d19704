//! K multilayer perceptrons evaluated as one: weights stacked `[K, in, out]`, so a forward pass
//! of all members is one batched matrix product per layer.

use candle_core::{DType, Device, Tensor, Var};
use rand::Rng;

use fleet_framework::rng::FleetRng;

use crate::error::PolicyError;

/// The activation after the last layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Head {
    /// Raw outputs (logits, or values fed to a loss that applies its own squashing).
    Linear,
    /// `tanh`, for actions in [−1, 1].
    Tanh,
    /// The logistic sigmoid, for probabilities.
    Sigmoid,
}

/// K MLPs of identical shape, trained and evaluated together.
#[derive(Clone, Debug)]
pub struct BatchedMlp {
    members: usize,
    weights: Vec<Var>,
    biases: Vec<Var>,
    head: Head,
}

impl BatchedMlp {
    /// `members` MLPs with layer sizes `sizes` (input, hidden…, output), ReLU between layers,
    /// initialised like PyTorch's `Linear`: U(−1/√fan_in, 1/√fan_in) for weights and biases,
    /// drawn from `rng`.
    pub fn new(members: usize, sizes: &[usize], head: Head, rng: &mut FleetRng) -> Result<Self, PolicyError> {
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for pair in sizes.windows(2) {
            let (fan_in, fan_out) = (pair[0], pair[1]);
            let bound = 1.0 / (fan_in as f32).sqrt();
            let mut draw =
                |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-bound..bound)).collect() };
            let w =
                Tensor::from_vec(draw(members * fan_in * fan_out), (members, fan_in, fan_out), &Device::Cpu)?;
            let b = Tensor::from_vec(draw(members * fan_out), (members, 1, fan_out), &Device::Cpu)?;
            weights.push(Var::from_tensor(&w)?);
            biases.push(Var::from_tensor(&b)?);
        }
        Ok(Self { members, weights, biases, head })
    }

    /// Number of members K.
    pub fn members(&self) -> usize {
        self.members
    }

    /// Forward pass of every member: `x` is `[K, B, in]`, or `[B, in]` to feed all members the
    /// same batch; the result is `[K, B, out]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        let mut h = if x.rank() == 2 {
            let (b, d) = x.dims2()?;
            x.unsqueeze(0)?.broadcast_as((self.members, b, d))?.contiguous()?
        } else {
            x.clone()
        };
        let last = self.weights.len() - 1;
        for (k, (w, b)) in self.weights.iter().zip(&self.biases).enumerate() {
            h = h.matmul(w.as_tensor())?.broadcast_add(b.as_tensor())?;
            if k < last {
                h = h.relu()?;
            }
        }
        Ok(match self.head {
            Head::Linear => h,
            Head::Tanh => h.tanh()?,
            Head::Sigmoid => candle_nn::ops::sigmoid(&h)?,
        })
    }

    /// The trainable variables, for an optimizer.
    pub fn vars(&self) -> Vec<Var> {
        self.weights.iter().chain(&self.biases).cloned().collect()
    }

    /// Copies every parameter of `other` (same shape) into this one.
    pub fn copy_from(&self, other: &Self) -> Result<(), PolicyError> {
        for (a, b) in self.vars().iter().zip(other.vars()) {
            a.set(&b.as_tensor().copy()?)?;
        }
        Ok(())
    }

    /// Polyak averaging towards `source`: θ ← (1 − τ)·θ + τ·θ_source.
    pub fn soft_update(&self, source: &Self, tau: f64) -> Result<(), PolicyError> {
        for (a, b) in self.vars().iter().zip(source.vars()) {
            let mixed = ((a.as_tensor() * (1.0 - tau))? + (b.as_tensor() * tau)?)?;
            a.set(&mixed)?;
        }
        Ok(())
    }

    /// Named tensors for a safetensors file, under `prefix`.
    pub fn named_tensors(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let w =
            self.weights.iter().enumerate().map(|(k, v)| (format!("{prefix}.w{k}"), v.as_tensor().clone()));
        let b =
            self.biases.iter().enumerate().map(|(k, v)| (format!("{prefix}.b{k}"), v.as_tensor().clone()));
        w.chain(b).collect()
    }

    /// Loads what [`BatchedMlp::named_tensors`] saved.
    pub fn load_tensors(
        &self,
        prefix: &str,
        tensors: &std::collections::HashMap<String, Tensor>,
    ) -> Result<(), PolicyError> {
        for (name, var) in self
            .weights
            .iter()
            .enumerate()
            .map(|(k, v)| (format!("{prefix}.w{k}"), v))
            .chain(self.biases.iter().enumerate().map(|(k, v)| (format!("{prefix}.b{k}"), v)))
        {
            let t = tensors
                .get(&name)
                .ok_or_else(|| PolicyError::Checkpoint(format!("missing tensor `{name}`")))?;
            if t.dims() != var.as_tensor().dims() {
                return Err(PolicyError::Checkpoint(format!(
                    "tensor `{name}` has shape {:?}, the model expects {:?}",
                    t.dims(),
                    var.as_tensor().dims()
                )));
            }
            var.set(&t.to_dtype(DType::F32)?)?;
        }
        Ok(())
    }

    /// Multiply-accumulates of one forward pass per sample and member.
    pub fn macs_per_sample(&self) -> usize {
        self.weights.iter().map(|w| w.as_tensor().dims()[1] * w.as_tensor().dims()[2]).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;

    #[test]
    fn members_differ_and_a_shared_batch_broadcasts() {
        let mlp = BatchedMlp::new(3, &[2, 8, 1], Head::Linear, &mut rng::stream(1, "t")).expect("mlp");
        let x = Tensor::from_vec(vec![0.5f32, -1.0, 2.0, 0.25], (2, 2), &Device::Cpu).expect("x");
        let y = mlp.forward(&x).expect("forward");
        assert_eq!(y.dims(), &[3, 2, 1]);
        let v: Vec<f32> = y.flatten_all().expect("flat").to_vec1().expect("vec");
        assert!(v[0] != v[2] && v[2] != v[4], "members are initialised independently: {v:?}");
    }

    #[test]
    fn soft_update_moves_towards_the_source() {
        let a = BatchedMlp::new(1, &[1, 1], Head::Linear, &mut rng::stream(1, "a")).expect("a");
        let b = BatchedMlp::new(1, &[1, 1], Head::Linear, &mut rng::stream(2, "b")).expect("b");
        let get = |m: &BatchedMlp| {
            m.vars()[0].as_tensor().flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("w")[0]
        };
        let (wa, wb) = (get(&a), get(&b));
        a.soft_update(&b, 0.25).expect("update");
        assert!((get(&a) - (0.75 * wa + 0.25 * wb)).abs() < 1e-6);
        a.copy_from(&b).expect("copy");
        assert_eq!(get(&a), wb);
    }
}
