//! K multilayer perceptrons evaluated as one: weights stacked `[K, in, out]`, so a forward pass
//! of all members is one batched matrix product per layer.

use candle_core::{CpuStorage, DType, Device, Storage, Tensor, Var};
use rand::Rng;

use fleet_framework::rng::FleetRng;

use crate::error::PolicyError;
use crate::kernels::{self, Activations, MemberParams};
pub use crate::kernels::{Head, Precision};

/// What [`BatchedMlp::forward_trace`] keeps for the backward pass. A trace can be reused
/// ([`BatchedMlp::forward_trace_into`]): its buffers keep their allocations.
#[derive(Clone, Debug)]
pub struct Trace {
    /// The input as given, `[K, B, in]` or `[B, in]` (contiguous).
    input: Tensor,
    /// Every layer's output after its activation, `[K, B, width]` each.
    outputs: Vec<Vec<f32>>,
    /// The network's output, `[K, B, out]`.
    output: Tensor,
}

/// The gradients of a [`BatchedMlp`]'s parameters, in the order of [`BatchedMlp::vars`]; reused
/// by [`BatchedMlp::backward_into`], which keeps its buffers.
#[derive(Clone, Debug, Default)]
pub struct Gradients {
    values: Vec<Vec<f32>>,
    /// Row blocks' shares before they are summed.
    partial: Vec<Vec<f32>>,
}

impl Gradients {
    /// One gradient per parameter, its values in row-major order.
    pub fn values(&self) -> &[Vec<f32>] {
        &self.values
    }
}

impl Default for Trace {
    /// An empty trace, before any forward pass.
    fn default() -> Self {
        let empty = Tensor::zeros(0, DType::F32, &Device::Cpu).expect("invariant: an empty tensor");
        Self { input: empty.clone(), outputs: Vec::new(), output: empty }
    }
}

impl Trace {
    /// The network's output, `[K, B, out]`.
    pub fn output(&self) -> &Tensor {
        &self.output
    }
}

/// Read access to the values of contiguous f32 CPU tensors, for as long as it lives.
pub(crate) struct Values<'a> {
    guards: Vec<(candle_core::StorageRef<'a>, std::ops::Range<usize>)>,
}

impl<'a> Values<'a> {
    pub(crate) fn of(tensors: impl IntoIterator<Item = &'a Tensor>) -> Result<Self, PolicyError> {
        let mut guards = Vec::new();
        for t in tensors {
            let (storage, layout) = t.storage_and_layout();
            let Some((start, end)) = layout.contiguous_offsets() else {
                return Err(
                    candle_core::Error::Msg("a non-contiguous tensor reached the kernels".into()).into()
                );
            };
            if !matches!(&*storage, Storage::Cpu(CpuStorage::F32(_))) {
                return Err(candle_core::Error::Msg("the kernels take f32 tensors on the CPU".into()).into());
            }
            guards.push((storage, start..end));
        }
        Ok(Self { guards })
    }

    pub(crate) fn get(&self, i: usize) -> &[f32] {
        let (storage, range) = &self.guards[i];
        match &**storage {
            Storage::Cpu(CpuStorage::F32(data)) => &data[range.clone()],
            _ => unreachable!("invariant: `Values::of` admits f32 CPU storage only"),
        }
    }
}

/// The layers' outputs of one shape of inference (members, batch, layer sizes), kept by
/// [`BatchedMlp::infer`] between calls.
type InferenceBuffers = (Vec<usize>, Vec<Vec<f32>>);

/// K MLPs of identical shape, trained and evaluated together.
#[derive(Clone, Debug)]
pub struct BatchedMlp {
    members: usize,
    weights: Vec<Var>,
    biases: Vec<Var>,
    head: Head,
    precision: Precision,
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
        Ok(Self { members, weights, biases, head, precision: Precision::F32 })
    }

    /// The same network, its kernels' products (training and [`BatchedMlp::infer`]) computed in
    /// `precision`; [`BatchedMlp::forward`] (candle's autograd) stays f32.
    pub fn with_precision(mut self, precision: Precision) -> Self {
        self.precision = precision;
        self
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

    /// A forward pass for training: the same function as [`BatchedMlp::forward`], computed by
    /// the crate's kernels (one product per member and layer, members in parallel), keeping
    /// what [`BatchedMlp::backward`] needs and recording no autograd graph.
    pub fn forward_trace(&self, x: &Tensor) -> Result<Trace, PolicyError> {
        let mut trace = Trace::default();
        self.forward_trace_into(x, &mut trace)?;
        Ok(trace)
    }

    /// [`BatchedMlp::forward_trace`] into an existing trace, reusing its buffers; returns the
    /// output, `[K, B, out]`.
    pub fn forward_trace_into(&self, x: &Tensor, trace: &mut Trace) -> Result<Tensor, PolicyError> {
        let (input, output) = self.forward_into(x, &mut trace.outputs)?;
        trace.output = output;
        trace.input = input;
        Ok(trace.output.clone())
    }

    /// Inference: every member's output for `x` (as [`BatchedMlp::forward`], without a graph).
    /// The layers' outputs go into buffers this thread keeps between calls, one set for each of
    /// the last few shapes it inferred (a policy and a critic take turns in a training step):
    /// allocating and zeroing them afresh took a twentieth of a bf16 step.
    pub fn infer(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        const SHAPES: usize = 4;
        thread_local! {
            static OUTPUTS: std::cell::RefCell<Vec<InferenceBuffers>> = const { std::cell::RefCell::new(Vec::new()) };
        }
        // The rows, next to last of the dimensions (a wrong shape is refused by the pass).
        let batch = x.dims().iter().rev().nth(1).copied().unwrap_or(0);
        let shape: Vec<usize> = [self.members, batch].into_iter().chain(self.sizes()).collect();
        OUTPUTS.with_borrow_mut(|sets| {
            let at = match sets.iter().position(|(s, _)| *s == shape) {
                Some(at) => at,
                None => {
                    if sets.len() == SHAPES {
                        sets.remove(0);
                    }
                    sets.push((shape, Vec::new()));
                    sets.len() - 1
                }
            };
            Ok(self.forward_into(x, &mut sets[at].1)?.1)
        })
    }

    /// The forward pass of `x` into `outputs` (every layer's, reusing their allocations):
    /// returns the input as read and the output, `[K, B, out]`.
    fn forward_into(&self, x: &Tensor, outputs: &mut Vec<Vec<f32>>) -> Result<(Tensor, Tensor), PolicyError> {
        let input = x.contiguous()?;
        let sizes = self.sizes();
        let members_ok = input.rank() == 2 || (input.rank() == 3 && input.dims()[0] == self.members);
        if !members_ok || input.dims()[input.rank() - 1] != sizes[0] {
            let message = format!(
                "an input of shape {:?} for {} members of {} inputs",
                input.dims(),
                self.members,
                sizes[0]
            );
            return Err(candle_core::Error::Msg(message).into());
        }
        let shared = input.rank() == 2;
        let values = Values::of(self.weights.iter().chain(&self.biases).map(Var::as_tensor).chain([&input]))?;
        let params = self.member_params(&values);
        let x_values = values.get(2 * self.weights.len());
        kernels::forward(self.kernel_shape(&sizes), &params, x_values, shared, outputs);
        drop(params);
        drop(values);
        let batch = input.dims()[input.rank() - 2];
        let last = outputs.last().expect("invariant: at least one layer").clone();
        let output = Tensor::from_vec(last, (self.members, batch, sizes[sizes.len() - 1]), &Device::Cpu)?;
        Ok((input, output))
    }

    /// The gradients of a loss with respect to every parameter, in the order of
    /// [`BatchedMlp::vars`], given `d_output` = ∂loss/∂output (`[K, B, out]`) at the output of
    /// `trace`.
    ///
    /// Written out rather than left to candle's autograd, which allocates a zero tensor and adds
    /// into it for every gradient it accumulates (the formulas are in the kernels' `backward`);
    /// a test checks the result against autograd.
    pub fn backward(&self, trace: &Trace, d_output: &Tensor) -> Result<Gradients, PolicyError> {
        let mut grads = Gradients::default();
        self.backward_into(trace, d_output, &mut grads)?;
        Ok(grads)
    }

    /// [`BatchedMlp::backward`] into existing gradient buffers, reusing their allocations.
    pub fn backward_into(
        &self,
        trace: &Trace,
        d_output: &Tensor,
        grads: &mut Gradients,
    ) -> Result<(), PolicyError> {
        if d_output.dims() != trace.output.dims() || trace.outputs.is_empty() {
            let message =
                format!("∂output has shape {:?}, the output {:?}", d_output.dims(), trace.output.dims());
            return Err(candle_core::Error::Msg(message).into());
        }
        let d_output = d_output.contiguous()?;
        let sizes = self.sizes();
        let values = Values::of(
            self.weights.iter().chain(&self.biases).map(Var::as_tensor).chain([&trace.input, &d_output]),
        )?;
        let params = self.member_params(&values);
        let layers = self.weights.len();
        let acts = Activations {
            x: values.get(2 * layers),
            shared: trace.input.rank() == 2,
            outputs: &trace.outputs,
        };
        let d = values.get(2 * layers + 1);
        kernels::backward(
            self.kernel_shape(&sizes),
            &params,
            &acts,
            d,
            &mut grads.values,
            &mut grads.partial,
        );
        Ok(())
    }

    /// Layer widths: input, hidden…, output.
    fn sizes(&self) -> Vec<usize> {
        let mut sizes = vec![self.weights[0].as_tensor().dims()[1]];
        sizes.extend(self.weights.iter().map(|w| w.as_tensor().dims()[2]));
        sizes
    }

    fn kernel_shape<'a>(&self, sizes: &'a [usize]) -> kernels::Shape<'a> {
        kernels::Shape { sizes, head: self.head, precision: self.precision }
    }

    /// Every member's parameter slices, from `values` holding the weights then the biases.
    fn member_params<'v>(&self, values: &'v Values<'_>) -> Vec<MemberParams<'v>> {
        let layers = self.weights.len();
        (0..self.members)
            .map(|k| {
                let part = |i: usize| {
                    let all = values.get(i);
                    let len = all.len() / self.members;
                    &all[k * len..(k + 1) * len]
                };
                MemberParams {
                    weights: (0..layers).map(part).collect(),
                    biases: (layers..2 * layers).map(part).collect(),
                }
            })
            .collect()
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

    /// Polyak averaging towards `source`: θ ← (1 − τ)·θ + τ·θ_source, one pass per parameter.
    pub fn soft_update(&self, source: &Self, tau: f64) -> Result<(), PolicyError> {
        let tau = tau as f32;
        for (a, b) in self.vars().iter().zip(source.vars()) {
            let values = Values::of([a.as_tensor(), b.as_tensor()])?;
            let mixed: Vec<f32> =
                values.get(0).iter().zip(values.get(1)).map(|(x, y)| (1.0 - tau) * x + tau * y).collect();
            drop(values);
            a.set(&Tensor::from_vec(mixed, a.as_tensor().shape(), &Device::Cpu)?)?;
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
            crate::weights::load_var(tensors, &name, var)?;
        }
        Ok(())
    }

    /// Multiply-accumulates of one forward pass per sample and member.
    pub fn macs_per_sample(&self) -> usize {
        self.weights.iter().map(|w| w.as_tensor().dims()[1] * w.as_tensor().dims()[2]).sum()
    }

    /// Floating-point operations of the products of a forward pass of every member on `batch`
    /// rows each (two per multiply-accumulate: one product per layer).
    pub fn forward_flops(&self, batch: usize) -> u64 {
        2 * (self.members * batch * self.macs_per_sample()) as u64
    }

    /// Floating-point operations of the products of [`BatchedMlp::backward`] after a forward
    /// pass on `batch` rows: ∂W of every layer, and ∂h of every layer but the first (the input
    /// needs no gradient).
    pub fn backward_flops(&self, batch: usize) -> u64 {
        let first = self.weights[0].as_tensor().dims()[1] * self.weights[0].as_tensor().dims()[2];
        2 * (self.members * batch * (2 * self.macs_per_sample() - first)) as u64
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

            assert_eq!(ours.values().len(), mlp.vars().len());
            for (var, g) in mlp.vars().iter().zip(ours.values()) {
                let want = grads.get(var.as_tensor()).expect("autograd has it");
                let b = want.flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("b");
                assert_eq!(g.len(), b.len());
                for (p, q) in g.iter().zip(&b) {
                    assert!((p - q).abs() <= 1e-4 * (1.0 + q.abs()), "{head:?}: {p} vs {q}");
                }
            }
            let same = (trace.output() - mlp.forward(&x).expect("fwd")).expect("d");
            assert!(
                same.abs().and_then(|t| t.max_all()).and_then(|t| t.to_scalar::<f32>()).expect("m") < 1e-5
            );
        }
    }

    #[test]
    fn bf16_gradients_are_the_f32_ones_within_bf16s_error() {
        // The written-out backward pass in bf16 against the same pass in f32, layer by layer: each
        // gradient is a product of bf16-rounded operands (inputs off by up to 2⁻⁸ of themselves,
        // errors carried from the layers above), so it agrees with f32 to a few bf16 ulps of the
        // gradient's scale, and no better than bf16 does (the arithmetic is not f32's).
        let mlp = BatchedMlp::new(2, &[6, 32, 32, 3], Head::Tanh, &mut rng::stream(9, "t")).expect("mlp");
        let half = mlp.clone().with_precision(Precision::Bf16);
        let mut r = rng::stream(10, "x");
        let x: Vec<f32> = (0..2 * 40 * 6).map(|_| r.random_range(-1.0..1.0)).collect();
        let x = Tensor::from_vec(x, (2, 40, 6), &Device::Cpu).expect("x");
        let (t32, t16) = (mlp.forward_trace(&x).expect("f32"), half.forward_trace(&x).expect("bf16"));
        let d = (t32.output() * 0.1).expect("d");
        let (g32, g16) = (mlp.backward(&t32, &d).expect("f32"), half.backward(&t16, &d).expect("bf16"));
        let mut largest = 0.0f64;
        for (a, b) in g32.values().iter().zip(g16.values()) {
            let norm = a.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>().sqrt();
            let error = a.iter().zip(b).map(|(p, q)| f64::from(p - q).powi(2)).sum::<f64>().sqrt();
            // Three layers, each product off by at most 2·2⁻⁸ of its terms' magnitude, carried
            // through the ones below it.
            let bound = 3.0 * 3.0 * 2f64.powi(-8);
            assert!(error <= bound * norm, "relative error {} above {bound}", error / norm);
            largest = largest.max(error / norm);
        }
        assert!(largest > 2f64.powi(-16), "bf16's error is there ({largest}): the products were rounded");
    }

    #[test]
    fn inputs_of_the_wrong_shape_are_refused() {
        let mlp = BatchedMlp::new(3, &[4, 8, 1], Head::Linear, &mut rng::stream(1, "t")).expect("mlp");
        for dims in [vec![5, 3], vec![2, 5, 4], vec![5], vec![1, 3, 5, 4]] {
            let n: usize = dims.iter().product();
            let x = Tensor::zeros(dims.as_slice(), DType::F32, &Device::Cpu).expect("x");
            let err = mlp.forward_trace(&x).expect_err("a wrong shape");
            assert!(err.to_string().contains("for 3 members of 4 inputs"), "{n}: {err}");
        }
        let ok = Tensor::zeros((3, 5, 4), DType::F32, &Device::Cpu).expect("x");
        assert_eq!(mlp.forward_trace(&ok).expect("fits").output().dims(), &[3, 5, 1]);
    }

    /// Inference keeps its buffers between calls, one set a shape: networks of other shapes and
    /// batches of other sizes in turn give what a fresh forward pass gives.
    #[test]
    fn inference_between_other_shapes_gives_a_fresh_passs_output() {
        let mut r = rng::stream(5, "test");
        let policy = BatchedMlp::new(5, &[2, 16, 16, 2], Head::Tanh, &mut r).expect("mlp");
        let critic = BatchedMlp::new(2, &[3, 16, 1], Head::Linear, &mut r).expect("mlp");
        let input = |rows: usize, cols: usize, r: &mut FleetRng| {
            let v: Vec<f32> = (0..rows * cols).map(|_| r.random_range(-1.0..1.0)).collect();
            Tensor::from_vec(v, (rows, cols), &Device::Cpu).expect("tensor")
        };
        let values = |t: &Tensor| t.flatten_all().expect("flat").to_vec1::<f32>().expect("values");
        for round in 0..3 {
            for (net, cols) in [(&policy, 2), (&critic, 3), (&policy, 2)] {
                for rows in [7, 3 + round] {
                    let x = input(rows, cols, &mut r);
                    let fresh = net.forward_trace(&x).expect("trace");
                    assert_eq!(values(&net.infer(&x).expect("infer")), values(fresh.output()));
                }
            }
        }
    }

    #[test]
    fn results_do_not_depend_on_the_number_of_threads() {
        // One forward pass, backward pass and Adam step of a 5-member network, in a pool of one
        // thread (the kernels run on the calling thread) and of two (members and row blocks
        // as rayon tasks): every output, gradient and updated weight must be bit-identical.
        let run = |threads: usize, precision: Precision| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            pool.install(|| {
                let mlp = BatchedMlp::new(5, &[3, 64, 64, 2], Head::Tanh, &mut rng::stream(3, "t"))
                    .expect("mlp")
                    .with_precision(precision);
                let mut r = rng::stream(4, "x");
                let x: Vec<f32> = (0..5 * 37 * 3).map(|_| r.random_range(-1.0..1.0)).collect();
                let x = Tensor::from_vec(x, (5, 37, 3), &Device::Cpu).expect("x");
                let trace = mlp.forward_trace(&x).expect("trace");
                let d_output = (trace.output() * 0.5).expect("d");
                let grads = mlp.backward(&trace, &d_output).expect("grads");
                let mut adam = crate::Adam::new(mlp.vars(), 1e-3);
                adam.step_with(grads.values()).expect("step");
                let weights: Vec<Vec<f32>> = mlp
                    .vars()
                    .iter()
                    .map(|v| v.as_tensor().flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("w"))
                    .collect();
                let output = trace.output().flatten_all().and_then(|t| t.to_vec1::<f32>()).expect("y");
                (output, grads.values().to_vec(), weights)
            })
        };
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for precision in [Precision::F32, Precision::Bf16] {
            let (one, two) = (run(1, precision), run(2, precision));
            assert_eq!(bits(&one.0), bits(&two.0), "{precision:?} outputs");
            for (a, b) in one.1.iter().zip(&two.1).chain(one.2.iter().zip(&two.2)) {
                assert_eq!(bits(a), bits(b), "{precision:?} gradients and weights");
            }
        }
        assert_ne!(run(1, Precision::F32).0, run(1, Precision::Bf16).0, "the precision is used");
    }

    #[test]
    fn the_counted_flops_are_the_products_the_kernels_run() {
        // In a pool of one thread the kernels run on the calling thread, whose products the
        // kernels' test counter adds up.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
        pool.install(|| {
            let counted = |f: &mut dyn FnMut()| {
                kernels::PRODUCT_FLOPS.with(|c| c.set(0));
                f();
                kernels::PRODUCT_FLOPS.with(std::cell::Cell::get)
            };
            let mlp = BatchedMlp::new(3, &[5, 16, 8, 2], Head::Tanh, &mut rng::stream(3, "t")).expect("mlp");
            for (x, batch) in [
                (Tensor::zeros((3, 11, 5), DType::F32, &Device::Cpu).expect("x"), 11),
                (Tensor::zeros((7, 5), DType::F32, &Device::Cpu).expect("x"), 7),
            ] {
                let mut trace = Trace::default();
                let forward = counted(&mut || {
                    mlp.forward_trace_into(&x, &mut trace).expect("trace");
                });
                assert_eq!(forward, mlp.forward_flops(batch));
                assert_eq!(forward, 2 * 3 * batch as u64 * (5 * 16 + 16 * 8 + 8 * 2));
                let d_output = trace.output().clone();
                let backward = counted(&mut || {
                    mlp.backward(&trace, &d_output).expect("grads");
                });
                assert_eq!(backward, mlp.backward_flops(batch));
            }
        });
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
