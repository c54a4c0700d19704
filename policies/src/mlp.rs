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

/// What [`BatchedMlp::forward_trace`] keeps for the backward pass.
#[derive(Clone, Debug)]
pub struct Trace {
    /// Every layer's input, `[K, B, in]`.
    inputs: Vec<Tensor>,
    /// The output after the head, `[K, B, out]`.
    output: Tensor,
}

impl Trace {
    /// The network's output, `[K, B, out]`.
    pub fn output(&self) -> &Tensor {
        &self.output
    }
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

    /// `x` as every member's input, `[K, B, in]`.
    fn members_input(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        Ok(if x.rank() == 2 {
            let (b, d) = x.dims2()?;
            x.unsqueeze(0)?.broadcast_as((self.members, b, d))?.contiguous()?
        } else {
            x.clone()
        })
    }

    fn apply_head(&self, z: Tensor) -> Result<Tensor, PolicyError> {
        Ok(match self.head {
            Head::Linear => z,
            Head::Tanh => z.tanh()?,
            Head::Sigmoid => candle_nn::ops::sigmoid(&z)?,
        })
    }

    /// Forward pass of every member: `x` is `[K, B, in]`, or `[B, in]` to feed all members the
    /// same batch; the result is `[K, B, out]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        let mut h = self.members_input(x)?;
        let last = self.weights.len() - 1;
        // The bias enters as a product with a column of ones, `[K, B, 1] × [K, 1, out]`, rather
        // than a broadcast add: its gradient is then one matrix product (onesᵀ · ∂z) instead of
        // candle's strided sum over the batch axis, which took 15% of a training step.
        let (k_members, batch) = (h.dims()[0], h.dims()[1]);
        let ones = Tensor::ones((k_members, batch, 1), DType::F32, h.device())?;
        for (k, (w, b)) in self.weights.iter().zip(&self.biases).enumerate() {
            h = (h.matmul(w.as_tensor())? + ones.matmul(b.as_tensor())?)?;
            if k < last {
                h = h.relu()?;
            }
        }
        self.apply_head(h)
    }

    /// A forward pass for training: like [`BatchedMlp::forward`], keeping what
    /// [`BatchedMlp::backward`] needs (every layer's input) and recording no autograd graph.
    pub fn forward_trace(&self, x: &Tensor) -> Result<Trace, PolicyError> {
        let mut h = self.members_input(x)?;
        let (k_members, batch) = (h.dims()[0], h.dims()[1]);
        let ones = Tensor::ones((k_members, batch, 1), DType::F32, h.device())?;
        let last = self.weights.len() - 1;
        let mut inputs = Vec::with_capacity(self.weights.len());
        for (k, (w, b)) in self.weights.iter().zip(&self.biases).enumerate() {
            let z = (h.matmul(&w.as_tensor().detach())? + ones.matmul(&b.as_tensor().detach())?)?;
            inputs.push(h);
            h = if k < last { z.relu()? } else { z };
        }
        Ok(Trace { inputs, output: self.apply_head(h)? })
    }

    /// The gradients of a loss with respect to every parameter, in the order of
    /// [`BatchedMlp::vars`], given `d_output` = ∂loss/∂output (`[K, B, out]`) at the output of
    /// `trace`.
    ///
    /// Written out rather than left to candle's autograd, which allocates a zero tensor and adds
    /// into it for every gradient it accumulates: for z = h·W + 1·b and h′ = relu(z),
    /// ∂W = hᵀ·∂z, ∂b = 1ᵀ·∂z, ∂h = ∂z·Wᵀ and ∂z = ∂h′ ⊙ [h′ > 0]; the heads' derivatives are
    /// 1 − y² (tanh) and y(1 − y) (sigmoid). A test checks the result against autograd.
    pub fn backward(&self, trace: &Trace, d_output: &Tensor) -> Result<Vec<Tensor>, PolicyError> {
        let y = &trace.output;
        let mut dz = match self.head {
            Head::Linear => d_output.clone(),
            Head::Tanh => (d_output * y.sqr()?.affine(-1.0, 1.0)?)?,
            Head::Sigmoid => (d_output * (y * y.affine(-1.0, 1.0)?)?)?,
        };
        let (k_members, batch) = (y.dims()[0], y.dims()[1]);
        let ones = Tensor::ones((k_members, 1, batch), DType::F32, y.device())?;
        let layers = self.weights.len();
        let mut weight_grads = vec![None; layers];
        let mut bias_grads = vec![None; layers];
        for l in (0..layers).rev() {
            let h = &trace.inputs[l];
            weight_grads[l] = Some(h.transpose(1, 2)?.matmul(&dz)?);
            bias_grads[l] = Some(ones.matmul(&dz)?);
            if l > 0 {
                let dh = dz.matmul(&self.weights[l].as_tensor().detach().transpose(1, 2)?)?;
                // h is relu(z) ≥ 0, so sign(h) is relu′(z).
                dz = (dh * h.sign()?)?;
            }
        }
        Ok(weight_grads.into_iter().chain(bias_grads).flatten().collect())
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
    fn the_written_out_backward_pass_equals_autograd() {
        for (head, shared) in [(Head::Tanh, false), (Head::Sigmoid, true), (Head::Linear, false)] {
            let mlp = BatchedMlp::new(3, &[4, 16, 8, 2], head, &mut rng::stream(7, "t")).expect("mlp");
            let mut r = rng::stream(8, "x");
            let mut draw = |n: usize| -> Vec<f32> { (0..n).map(|_| r.random_range(-2.0..2.0)).collect() };
            let x = if shared {
                Tensor::from_vec(draw(5 * 4), (5, 4), &Device::Cpu)
            } else {
                Tensor::from_vec(draw(3 * 5 * 4), (3, 5, 4), &Device::Cpu)
            }
            .expect("x");
            let target = Tensor::from_vec(draw(3 * 5 * 2), (3, 5, 2), &Device::Cpu).expect("target");

            let loss = (mlp.forward(&x).expect("fwd") - &target).expect("d").sqr().expect("sq").sum_all();
            let grads = loss.expect("loss").backward().expect("backward");
            let trace = mlp.forward_trace(&x).expect("trace");
            let d_output = ((trace.output() - &target).expect("d") * 2.0).expect("scale");
            let ours = mlp.backward(&trace, &d_output).expect("ours");

            assert_eq!(ours.len(), mlp.vars().len());
            for (var, g) in mlp.vars().iter().zip(&ours) {
                let want = grads.get(var.as_tensor()).expect("autograd has it");
                assert_eq!(g.dims(), want.dims());
                let (a, b) = (
                    g.flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("a"),
                    want.flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("b"),
                );
                for (p, q) in a.iter().zip(&b) {
                    assert!((p - q).abs() <= 1e-4 * (1.0 + q.abs()), "{head:?}: {p} vs {q}");
                }
            }
            let same = (trace.output() - mlp.forward(&x).expect("fwd")).expect("d");
            assert!(
                same.abs().and_then(|t| t.max_all()).and_then(|t| t.to_scalar::<f32>()).expect("m") < 1e-6
            );
        }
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
