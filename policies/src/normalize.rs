//! Input normalization: per-dimension mean and standard deviation of the offline data, kept
//! with the checkpoint so a loaded agent sees inputs exactly as it was trained on them.

use serde::{Deserialize, Serialize};

/// (x − mean) / std per dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Mean per dimension.
    pub mean: Vec<f32>,
    /// Standard deviation per dimension (at least 1e-6).
    pub std: Vec<f32>,
}

impl Normalizer {
    /// The identity on `dims` dimensions.
    pub fn identity(dims: usize) -> Self {
        Self { mean: vec![0.0; dims], std: vec![1.0; dims] }
    }

    /// Statistics of `data`, row-major with `dims` columns; the identity when empty.
    pub fn fit(data: &[f32], dims: usize) -> Self {
        let rows = data.len() / dims.max(1);
        if rows == 0 {
            return Self::identity(dims);
        }
        let mut mean = vec![0.0f64; dims];
        for row in data.chunks_exact(dims) {
            for (m, x) in mean.iter_mut().zip(row) {
                *m += f64::from(*x);
            }
        }
        mean.iter_mut().for_each(|m| *m /= rows as f64);
        let mut var = vec![0.0f64; dims];
        for row in data.chunks_exact(dims) {
            for ((v, m), x) in var.iter_mut().zip(&mean).zip(row) {
                *v += (f64::from(*x) - m).powi(2);
            }
        }
        Self {
            mean: mean.iter().map(|m| *m as f32).collect(),
            std: var.iter().map(|v| ((v / rows as f64).sqrt() as f32).max(1e-6)).collect(),
        }
    }

    /// Normalizes row-major `data` into `out`.
    pub fn apply(&self, data: &[f32], out: &mut Vec<f32>) {
        out.clear();
        let dims = self.mean.len();
        for row in data.chunks_exact(dims) {
            out.extend(row.iter().zip(&self.mean).zip(&self.std).map(|((x, m), s)| (x - m) / s));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fitted_data_has_zero_mean_and_unit_variance() {
        let data = [1.0f32, 10.0, 3.0, 30.0, 5.0, 50.0];
        let n = Normalizer::fit(&data, 2);
        let mut out = Vec::new();
        n.apply(&data, &mut out);
        let mean0 = (out[0] + out[2] + out[4]) / 3.0;
        let var1 = (out[1].powi(2) + out[3].powi(2) + out[5].powi(2)) / 3.0;
        assert!(mean0.abs() < 1e-6 && (var1 - 1.0).abs() < 1e-5, "{out:?}");
        assert_eq!(Normalizer::fit(&[], 3), Normalizer::identity(3));
    }
}
