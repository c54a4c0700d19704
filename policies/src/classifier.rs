//! The classifier for discrete actions: an MLP on vector observations, or a small CNN on image
//! observations (strided 3 × 3 convolutions with ReLU, then the MLP on the flattened features).

use std::collections::HashMap;

use candle_core::{Device, Tensor, Var};
use rand::Rng;

use fleet_framework::ImageShape;
use fleet_framework::rng::FleetRng;

use crate::error::PolicyError;
use crate::mlp::{BatchedMlp, Head};

/// A stack of 3 × 3 convolutions with stride 2 and padding 1, each halving height and width
/// (rounding up), with ReLU after each.
///
/// Each convolution is one gather and one matrix product: the 3 × 3 patch of every output
/// position is gathered from the (zero-padded) input with a precomputed index (im2col), then
/// multiplied by the kernel as a `[in·9, out]` matrix. Feature maps are kept channel-last. This is
/// many times faster on the CPU than candle's direct convolution, whose backward pass is a
/// transposed convolution.
#[derive(Clone, Debug)]
pub struct ConvEncoder {
    kernels: Vec<Var>,
    biases: Vec<Var>,
    /// Per layer: for every (output position, input channel, tap), the input index to read, or
    /// the input's length for the zero padding.
    gathers: Vec<Tensor>,
    /// Per layer: length of its (unpadded) input.
    inputs: Vec<usize>,
    out_dims: usize,
}

impl ConvEncoder {
    /// Convolutions with `channels[k]` output planes each, initialised like PyTorch's `Conv2d`:
    /// U(−1/√fan_in, 1/√fan_in) with fan_in = in_channels · 9.
    pub fn new(shape: ImageShape, channels: &[usize], rng: &mut FleetRng) -> Result<Self, PolicyError> {
        let (mut c, mut h, mut w) = (shape.channels, shape.height, shape.width);
        let mut kernels = Vec::new();
        let mut biases = Vec::new();
        let mut gathers = Vec::new();
        let mut inputs = Vec::new();
        for (layer, &out) in channels.iter().enumerate() {
            let bound = 1.0 / ((c * 9) as f32).sqrt();
            let mut draw =
                |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-bound..bound)).collect() };
            kernels.push(Var::from_tensor(&Tensor::from_vec(
                draw(c * 9 * out),
                (c * 9, out),
                &Device::Cpu,
            )?)?);
            biases.push(Var::from_tensor(&Tensor::from_vec(draw(out), (1, out), &Device::Cpu)?)?);
            let (ho, wo) = (h.div_ceil(2), w.div_ceil(2));
            let len = c * h * w;
            // The image comes channel-major ([c][y][x]); later maps are channel-last ([y][x][c]).
            let at = |ch: usize, y: usize, x: usize| -> usize {
                if layer == 0 { (ch * h + y) * w + x } else { (y * w + x) * c + ch }
            };
            let mut index = Vec::with_capacity(ho * wo * c * 9);
            for oy in 0..ho {
                for ox in 0..wo {
                    for ch in 0..c {
                        for ky in 0..3 {
                            for kx in 0..3 {
                                let (y, x) = ((2 * oy + ky) as isize - 1, (2 * ox + kx) as isize - 1);
                                let inside = y >= 0 && x >= 0 && (y as usize) < h && (x as usize) < w;
                                index.push(if inside { at(ch, y as usize, x as usize) } else { len } as u32);
                            }
                        }
                    }
                }
            }
            let n = index.len();
            gathers.push(Tensor::from_vec(index, n, &Device::Cpu)?);
            inputs.push(len);
            (c, h, w) = (out, ho, wo);
        }
        Ok(Self { kernels, biases, gathers, inputs, out_dims: c * h * w })
    }

    /// Features per image.
    pub fn out_dims(&self) -> usize {
        self.out_dims
    }

    /// `[B, channels·height·width]` flattened images → `[B, out_dims]` features.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        let b = x.dim(0)?;
        let mut h = x.clone();
        for (((k, bias), gather), len) in
            self.kernels.iter().zip(&self.biases).zip(&self.gathers).zip(&self.inputs)
        {
            debug_assert_eq!(h.dim(1)?, *len);
            let padded = Tensor::cat(&[&h, &Tensor::zeros((b, 1), h.dtype(), h.device())?], 1)?;
            let taps = k.as_tensor().dim(0)?;
            let patches = padded.index_select(gather, 1)?.reshape((b * gather.dim(0)? / taps, taps))?;
            let out = patches.matmul(k.as_tensor())?.broadcast_add(bias.as_tensor())?.relu()?;
            h = out.reshape((b, ()))?;
        }
        Ok(h)
    }

    fn vars(&self) -> Vec<Var> {
        self.kernels.iter().chain(&self.biases).cloned().collect()
    }

    /// Floating-point operations of the convolutions' products for `batch` images: per layer
    /// `[B·positions, in·9] × [in·9, out]`.
    pub fn forward_flops(&self, batch: usize) -> u64 {
        let per_image: usize = self
            .kernels
            .iter()
            .zip(&self.gathers)
            .map(|(k, gather)| gather.elem_count() * k.as_tensor().dims()[1])
            .sum();
        2 * (batch * per_image) as u64
    }
}

/// Logits over the discrete actions.
#[derive(Clone, Debug)]
pub struct ClassifierNet {
    encoder: Option<ConvEncoder>,
    head: BatchedMlp,
}

impl ClassifierNet {
    /// An MLP from `observation_dims` through `hidden` to `classes` logits, behind a CNN with
    /// `conv_channels` when observations are images of `image` shape.
    pub fn new(
        observation_dims: usize,
        image: Option<ImageShape>,
        conv_channels: &[usize],
        hidden: &[usize],
        classes: usize,
        rng: &mut FleetRng,
    ) -> Result<Self, PolicyError> {
        let encoder = match image {
            Some(shape) if !conv_channels.is_empty() => Some(ConvEncoder::new(shape, conv_channels, rng)?),
            _ => None,
        };
        let mut sizes = vec![encoder.as_ref().map_or(observation_dims, ConvEncoder::out_dims)];
        sizes.extend(hidden);
        sizes.push(classes);
        Ok(Self { encoder, head: BatchedMlp::new(1, &sizes, Head::Linear, rng)? })
    }

    /// Whether a CNN reads the observations.
    pub fn is_convolutional(&self) -> bool {
        self.encoder.is_some()
    }

    /// `[B, observation_dims]` → `[B, classes]` logits.
    pub fn logits(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        let features = match &self.encoder {
            Some(encoder) => encoder.forward(x)?,
            None => x.clone(),
        };
        Ok(self.head.forward(&features)?.squeeze(0)?)
    }

    /// Floating-point operations of the products of one forward pass on `batch` observations.
    pub fn forward_flops(&self, batch: usize) -> u64 {
        self.encoder.as_ref().map_or(0, |e| e.forward_flops(batch)) + self.head.forward_flops(batch)
    }

    /// Floating-point operations of the products of a backward pass through candle's autograd,
    /// which differentiates both operands of every product: twice the forward pass's.
    pub fn backward_flops(&self, batch: usize) -> u64 {
        2 * self.forward_flops(batch)
    }

    /// The trainable variables.
    pub fn vars(&self) -> Vec<Var> {
        let mut vars = self.encoder.as_ref().map_or_else(Vec::new, ConvEncoder::vars);
        vars.extend(self.head.vars());
        vars
    }

    /// Named tensors for a safetensors file, under `prefix`.
    pub fn named_tensors(&self, prefix: &str) -> Vec<(String, Tensor)> {
        let mut out = self.head.named_tensors(prefix);
        if let Some(e) = &self.encoder {
            for (k, (w, b)) in e.kernels.iter().zip(&e.biases).enumerate() {
                out.push((format!("{prefix}.conv{k}.w"), w.as_tensor().clone()));
                out.push((format!("{prefix}.conv{k}.b"), b.as_tensor().clone()));
            }
        }
        out
    }

    /// Loads what [`ClassifierNet::named_tensors`] saved.
    pub fn load_tensors(&self, prefix: &str, tensors: &HashMap<String, Tensor>) -> Result<(), PolicyError> {
        self.head.load_tensors(prefix, tensors)?;
        if let Some(e) = &self.encoder {
            for (k, (w, b)) in e.kernels.iter().zip(&e.biases).enumerate() {
                for (name, var) in [(format!("{prefix}.conv{k}.w"), w), (format!("{prefix}.conv{k}.b"), b)] {
                    crate::weights::load_var(tensors, &name, var)?;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;

    #[test]
    fn the_encoder_halves_the_image_per_layer_and_learns_where_a_blob_is() {
        let shape = ImageShape { channels: 1, height: 16, width: 16 };
        let mut r = rng::stream(1, "cnn");
        let net = ClassifierNet::new(256, Some(shape), &[8, 16], &[32], 2, &mut r).expect("net");
        assert!(net.is_convolutional());
        assert_eq!(net.encoder.as_ref().map(ConvEncoder::out_dims), Some(16 * 4 * 4));
        // Class 0: a blob in the left half; class 1: in the right half.
        let mut data = Vec::new();
        let mut labels = Vec::new();
        for k in 0..64u32 {
            let mut img = vec![0.0f32; 256];
            let (row, col) = ((k * 7 % 14) as usize + 1, (k * 5 % 6) as usize + 1 + 8 * (k % 2) as usize);
            for (dr, dc) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                img[(row + dr - 1) * 16 + col + dc - 1] = 1.0;
            }
            data.extend(img);
            labels.push(k % 2);
        }
        let x = Tensor::from_vec(data, (64, 256), &Device::Cpu).expect("x");
        let y = Tensor::from_vec(labels, 64, &Device::Cpu).expect("y");
        let mut adam = crate::Adam::new(net.vars(), 3e-3);
        let loss = |net: &ClassifierNet| {
            candle_nn::loss::cross_entropy(&net.logits(&x).expect("logits"), &y).expect("loss")
        };
        let before = loss(&net).to_scalar::<f32>().expect("scalar");
        for _ in 0..150 {
            adam.backward_step(&loss(&net)).expect("step");
        }
        let after = loss(&net).to_scalar::<f32>().expect("scalar");
        assert!(after < 0.1 * before, "cross-entropy {before} → {after}");
    }

    #[test]
    fn the_gathered_convolution_equals_candles_direct_one() {
        let shape = ImageShape { channels: 2, height: 7, width: 6 };
        let e = ConvEncoder::new(shape, &[3, 4], &mut rng::stream(4, "conv")).expect("encoder");
        let data: Vec<f32> = (0..2 * 84).map(|v| ((v * 37 % 11) as f32 - 5.0) / 5.0).collect();
        let x = Tensor::from_vec(data, (2, 84), &Device::Cpu).expect("x");
        // The reference: NCHW convolutions with the same kernels.
        let mut h = x.reshape((2, 2, 7, 6)).expect("nchw");
        for (k, b) in e.kernels.iter().zip(&e.biases) {
            let (taps, out) = k.as_tensor().dims2().expect("2d");
            let kernel = k
                .as_tensor()
                .t()
                .expect("t")
                .reshape((out, taps / 9, 3, 3))
                .expect("kernel")
                .contiguous()
                .expect("c");
            let bias = b.as_tensor().reshape((1, out, 1, 1)).expect("bias");
            h = h
                .conv2d(&kernel, 1, 2, 1, 1)
                .expect("conv")
                .broadcast_add(&bias)
                .expect("add")
                .relu()
                .expect("relu");
        }
        let reference = h.permute((0, 2, 3, 1)).expect("nhwc").flatten_from(1).expect("flat");
        assert_eq!(reference.dims(), [2, e.out_dims()]);
        let ours = e.forward(&x).expect("forward");
        let diff = (ours - reference).expect("sub").abs().expect("abs").max_all().expect("max");
        assert!(diff.to_scalar::<f32>().expect("scalar") < 1e-5);
    }

    #[test]
    fn saved_weights_load_into_a_fresh_network() {
        let shape = ImageShape { channels: 2, height: 8, width: 8 };
        let a = ClassifierNet::new(128, Some(shape), &[4], &[8], 4, &mut rng::stream(1, "a")).expect("a");
        let b = ClassifierNet::new(128, Some(shape), &[4], &[8], 4, &mut rng::stream(2, "b")).expect("b");
        let x = Tensor::from_vec(
            (0..256).map(|v| (v % 7) as f32 / 7.0).collect::<Vec<f32>>(),
            (2, 128),
            &Device::Cpu,
        )
        .expect("x");
        let tensors: HashMap<String, Tensor> = a.named_tensors("c").into_iter().collect();
        b.load_tensors("c", &tensors).expect("load");
        let (la, lb) = (a.logits(&x).expect("a"), b.logits(&x).expect("b"));
        assert_eq!(la.to_vec2::<f32>().expect("a"), lb.to_vec2::<f32>().expect("b"));
    }
}
