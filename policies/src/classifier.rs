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
#[derive(Clone, Debug)]
pub struct ConvEncoder {
    shape: ImageShape,
    kernels: Vec<Var>,
    biases: Vec<Var>,
    out_dims: usize,
}

impl ConvEncoder {
    /// Convolutions with `channels[k]` output planes each, initialised like PyTorch's `Conv2d`:
    /// U(−1/√fan_in, 1/√fan_in) with fan_in = in_channels · 9.
    pub fn new(shape: ImageShape, channels: &[usize], rng: &mut FleetRng) -> Result<Self, PolicyError> {
        let (mut c, mut h, mut w) = (shape.channels, shape.height, shape.width);
        let mut kernels = Vec::new();
        let mut biases = Vec::new();
        for &out in channels {
            let bound = 1.0 / ((c * 9) as f32).sqrt();
            let mut draw =
                |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-bound..bound)).collect() };
            kernels.push(Var::from_tensor(&Tensor::from_vec(
                draw(out * c * 9),
                (out, c, 3, 3),
                &Device::Cpu,
            )?)?);
            biases.push(Var::from_tensor(&Tensor::from_vec(draw(out), (1, out, 1, 1), &Device::Cpu)?)?);
            (c, h, w) = (out, h.div_ceil(2), w.div_ceil(2));
        }
        Ok(Self { shape, kernels, biases, out_dims: c * h * w })
    }

    /// Features per image.
    pub fn out_dims(&self) -> usize {
        self.out_dims
    }

    /// `[B, channels·height·width]` flattened images → `[B, out_dims]` features.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        let b = x.dim(0)?;
        let s = self.shape;
        let mut h = x.reshape((b, s.channels, s.height, s.width))?;
        for (k, bias) in self.kernels.iter().zip(&self.biases) {
            h = h.conv2d(k.as_tensor(), 1, 2, 1, 1)?.broadcast_add(bias.as_tensor())?.relu()?;
        }
        Ok(h.flatten_from(1)?)
    }

    fn vars(&self) -> Vec<Var> {
        self.kernels.iter().chain(&self.biases).cloned().collect()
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
                    let t = tensors
                        .get(&name)
                        .ok_or_else(|| PolicyError::Checkpoint(format!("missing tensor {name}")))?;
                    if t.dims() != var.as_tensor().dims() {
                        return Err(PolicyError::Checkpoint(format!(
                            "{name}: shape {:?}, the network has {:?}",
                            t.dims(),
                            var.as_tensor().dims()
                        )));
                    }
                    var.set(t)?;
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
