//! Time warping of demonstrations (eq. 2–3) and the task model built on it: the mean behaviour
//! μ̂(t), the warp gradients and their mean, minimum and maximum (eq. 5, 14), the demonstration
//! variance σ²_D(t) (eq. 6) and the admissible corrections (eq. 4, 7).
//!
//! The warps are found by dynamic time warping: eq. 3 on the sample grid is solved to its global
//! optimum by dynamic programming, the path is monotonic by construction, and the cost is linear
//! in each demonstration's length per reference sample. The paper uses a parametric optimizer
//! (GDTW), whose benefit is a smooth warp; here the optimal path is smoothed instead (the
//! midpoint of the samples matched to each reference sample, then a centred moving average),
//! which gives usable gradients at a fraction of the cost and with no tuning of a solver.

use super::demonstrations::{Demonstration, Phase, State};

/// Weights of the diagonal matrices W (eq. 3) and W⁺ (eq. 6).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WarpWeights {
    /// Weight of the position (per m²).
    pub position: f64,
    /// Weight of the force (per N²).
    pub force: f64,
    /// Weight of the tool state.
    pub tool: f64,
    /// Weight of the warp gradient in W⁺.
    pub warp_gradient: f64,
}

impl Default for WarpWeights {
    fn default() -> Self {
        // Alignment follows the path (position, tool); force differs with the paint, which is what
        // the variance should show rather than what the warp should hide.
        Self { position: 100.0, force: 0.001, tool: 1.0, warp_gradient: 1.0 }
    }
}

impl WarpWeights {
    /// The diagonal of W.
    pub fn state(&self) -> State {
        [self.position, self.force, self.tool]
    }

    /// The diagonal of W⁺.
    pub fn augmented(&self) -> [f64; 4] {
        [self.position, self.force, self.tool, self.warp_gradient]
    }
}

/// The weighted loss L(e) = eᵀ W e of eq. 3.
pub fn weighted_loss(a: &[f64], b: &[f64], weights: &[f64]) -> f64 {
    a.iter().zip(b).zip(weights).map(|((x, y), w)| w * (x - y) * (x - y)).sum()
}

/// The optimal monotonic alignment of `other` to `reference` under eq. 3 on the sample grid:
/// pairs (reference index, other index) from (0, 0) to the two ends.
pub fn dtw_path<S: AsRef<[f64]>>(reference: &[S], other: &[S], weights: &[f64]) -> Vec<(usize, usize)> {
    let (n, m) = (reference.len(), other.len());
    if n == 0 || m == 0 {
        return Vec::new();
    }
    let mut cost = vec![f64::INFINITY; n * m];
    for i in 0..n {
        for j in 0..m {
            let here = weighted_loss(reference[i].as_ref(), other[j].as_ref(), weights);
            let best = if i == 0 && j == 0 {
                0.0
            } else {
                let diag = if i > 0 && j > 0 { cost[(i - 1) * m + j - 1] } else { f64::INFINITY };
                let up = if i > 0 { cost[(i - 1) * m + j] } else { f64::INFINITY };
                let left = if j > 0 { cost[i * m + j - 1] } else { f64::INFINITY };
                diag.min(up).min(left)
            };
            cost[i * m + j] = here + best;
        }
    }
    let (mut i, mut j) = (n - 1, m - 1);
    let mut path = vec![(i, j)];
    while i > 0 || j > 0 {
        let diag = if i > 0 && j > 0 { cost[(i - 1) * m + j - 1] } else { f64::INFINITY };
        let up = if i > 0 { cost[(i - 1) * m + j] } else { f64::INFINITY };
        let left = if j > 0 { cost[i * m + j - 1] } else { f64::INFINITY };
        if diag <= up && diag <= left {
            i -= 1;
            j -= 1;
        } else if up <= left {
            i -= 1;
        } else {
            j -= 1;
        }
        path.push((i, j));
    }
    path.reverse();
    path
}

/// The warp ψ(t) at each reference sample from a DTW path: the midpoint of the samples matched to
/// it, smoothed by a centred moving average of `2 · half_window + 1` samples, kept increasing.
pub fn warp_from_path(path: &[(usize, usize)], n: usize, half_window: usize) -> Vec<f64> {
    let mut lo = vec![usize::MAX; n];
    let mut hi = vec![0usize; n];
    for &(i, j) in path {
        lo[i] = lo[i].min(j);
        hi[i] = hi[i].max(j);
    }
    let raw: Vec<f64> = (0..n).map(|i| (lo[i] + hi[i]) as f64 / 2.0).collect();
    let mut warp: Vec<f64> = (0..n)
        .map(|i| {
            let h = half_window.min(i).min(n - 1 - i);
            raw[i - h..=i + h].iter().sum::<f64>() / (2 * h + 1) as f64
        })
        .collect();
    for i in 1..n {
        warp[i] = warp[i].max(warp[i - 1]);
    }
    warp
}

/// The smallest warp gradient kept: a demonstration never stands still.
pub const MIN_GRADIENT: f64 = 0.05;

/// The warp gradient ψ̇(t) at each sample, by central differences (one-sided at the ends).
pub fn warp_gradient(warp: &[f64]) -> Vec<f64> {
    let n = warp.len();
    (0..n)
        .map(|i| {
            let g = match (i, n) {
                (_, 0 | 1) => 1.0,
                (0, _) => warp[1] - warp[0],
                (i, n) if i == n - 1 => warp[i] - warp[i - 1],
                (i, _) => (warp[i + 1] - warp[i - 1]) / 2.0,
            };
            g.max(MIN_GRADIENT)
        })
        .collect()
}

/// The value of a sampled signal at fractional index `s`, linearly interpolated, clamped at the ends.
pub fn interpolate(states: &[State], s: f64) -> State {
    let last = states.len() - 1;
    let s = s.clamp(0.0, last as f64);
    let k = (s.floor() as usize).min(last);
    let f = s - k as f64;
    let a = states[k];
    let b = states[(k + 1).min(last)];
    [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])]
}

/// One demonstration aligned to the reference: its warp and the warp's gradient at every
/// reference sample, and its state there, x_i(ψ_i(t)).
#[derive(Clone, Debug)]
pub struct AlignedDemonstration {
    /// ψ_{D_i}(t).
    pub warp: Vec<f64>,
    /// ψ̇_{D_i}(t).
    pub gradient: Vec<f64>,
    /// x_i(ψ_{D_i}(t)).
    pub states: Vec<State>,
}

/// Aligns every demonstration to the first (eq. 2–3); the first gets the identity warp.
pub fn align(
    demonstrations: &[Demonstration],
    weights: &WarpWeights,
    half_window: usize,
) -> Vec<AlignedDemonstration> {
    let Some(reference) = demonstrations.first() else { return Vec::new() };
    let n = reference.len();
    let w = weights.state();
    demonstrations
        .iter()
        .enumerate()
        .map(|(k, demo)| {
            let warp = if k == 0 {
                (0..n).map(|i| i as f64).collect()
            } else {
                warp_from_path(&dtw_path(&reference.states, &demo.states, &w), n, half_window)
            };
            let gradient = warp_gradient(&warp);
            let states = warp.iter().map(|&s| interpolate(&demo.states, s)).collect();
            AlignedDemonstration { warp, gradient, states }
        })
        .collect()
}

/// The admissible correction at one reference sample (eq. 7): the first principal direction of
/// the augmented, mean-removed demonstrations, scaled so the warp gradient stays within the
/// demonstrated bounds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CorrectionDirection {
    /// The direction in the augmented state [position, force, tool, ψ̇], oriented so a positive
    /// input presses harder.
    pub direction: [f64; 4],
    /// Largest multiple of `direction` a full positive input applies.
    pub up: f64,
    /// Largest multiple of `direction` a full negative input applies.
    pub down: f64,
}

impl CorrectionDirection {
    /// δx⁺(u, t) for an input `u` in [-1, 1].
    pub fn correction(&self, u: f64) -> [f64; 4] {
        let u = u.clamp(-1.0, 1.0);
        let scale = if u >= 0.0 { u * self.up } else { u * self.down };
        self.direction.map(|d| d * scale)
    }
}

/// The first eigenvector and eigenvalue of a symmetric 4×4 matrix (Jacobi rotations).
pub fn principal_direction(matrix: [[f64; 4]; 4]) -> ([f64; 4], f64) {
    let mut a = matrix;
    let mut v = [[0.0; 4]; 4];
    for (k, row) in v.iter_mut().enumerate() {
        row[k] = 1.0;
    }
    for _ in 0..50 {
        let off: f64 = (0..4)
            .flat_map(|p| (0..4).map(move |q| (p, q)))
            .filter(|(p, q)| p != q)
            .map(|(p, q)| a[p][q] * a[p][q])
            .sum();
        if off < 1e-30 {
            break;
        }
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                let (rp, rq) = (a[p], a[q]);
                for k in 0..4 {
                    a[p][k] = c * rp[k] - s * rq[k];
                    a[q][k] = s * rp[k] + c * rq[k];
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let best = (0..4).max_by(|&x, &y| a[x][x].total_cmp(&a[y][y])).unwrap_or(0);
    ([v[0][best], v[1][best], v[2][best], v[3][best]], a[best][best].max(0.0))
}

/// The task model learned from the demonstrations, on the reference demonstration's samples.
#[derive(Clone, Debug)]
pub struct TaskModel {
    /// μ̂(t).
    pub mean: Vec<State>,
    /// How many behaviours (demonstrations, then executions, eq. 21) the mean averages.
    pub mean_count: usize,
    /// ψ̇_D(t), the mean warp gradient (eq. 5).
    pub gradient_mean: Vec<f64>,
    /// ψ̇^min(t) (eq. 14).
    pub gradient_min: Vec<f64>,
    /// ψ̇^max(t) (eq. 14).
    pub gradient_max: Vec<f64>,
    /// σ²_D(t) (eq. 6).
    pub variance: Vec<f64>,
    /// The admissible correction at each sample.
    pub corrections: Vec<CorrectionDirection>,
    /// The reference demonstration's phase at each sample.
    pub phases: Vec<Phase>,
    /// The reference demonstration's position at each sample.
    pub positions: Vec<f64>,
}

impl TaskModel {
    /// Aligns the demonstrations to the first and builds the model; `correction_scale` is the
    /// largest correction in standard deviations of the first principal component.
    pub fn learn(
        demonstrations: &[Demonstration],
        weights: &WarpWeights,
        half_window: usize,
        correction_scale: f64,
    ) -> Self {
        let aligned = align(demonstrations, weights, half_window);
        let n = aligned.first().map_or(0, |a| a.warp.len());
        let nd = aligned.len() as f64;
        let w = weights.augmented();
        let mut model = TaskModel {
            mean: Vec::with_capacity(n),
            mean_count: aligned.len(),
            gradient_mean: Vec::with_capacity(n),
            gradient_min: Vec::with_capacity(n),
            gradient_max: Vec::with_capacity(n),
            variance: Vec::with_capacity(n),
            corrections: Vec::with_capacity(n),
            phases: demonstrations.first().map(|d| d.phases.clone()).unwrap_or_default(),
            positions: demonstrations
                .first()
                .map(|d| d.states.iter().map(|s| s[0]).collect())
                .unwrap_or_default(),
        };
        for t in 0..n {
            let augmented: Vec<[f64; 4]> = aligned
                .iter()
                .map(|a| [a.states[t][0], a.states[t][1], a.states[t][2], a.gradient[t]])
                .collect();
            let mut mean = [0.0; 4];
            for x in &augmented {
                for k in 0..4 {
                    mean[k] += x[k] / nd;
                }
            }
            let (lo, hi) =
                augmented.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), x| (lo.min(x[3]), hi.max(x[3])));
            mean[3] = mean[3].clamp(lo, hi);
            // Eq. 6 and the weighted covariance whose first principal component is the correction.
            let mut cov = [[0.0; 4]; 4];
            let mut variance = 0.0;
            for x in &augmented {
                let e: [f64; 4] = std::array::from_fn(|k| (x[k] - mean[k]) * w[k].sqrt());
                variance += e.iter().map(|v| v * v).sum::<f64>() / (nd - 1.0);
                for p in 0..4 {
                    for q in 0..4 {
                        cov[p][q] += e[p] * e[q] / (nd - 1.0);
                    }
                }
            }
            let (v, lambda) = principal_direction(cov);
            let mut direction: [f64; 4] = std::array::from_fn(|k| v[k] / w[k].sqrt());
            if direction[1] < 0.0 {
                direction = direction.map(|d| -d);
            }
            let base = correction_scale * lambda.sqrt();
            let (up, down) = if direction[3].abs() < 1e-12 {
                (base, base)
            } else if direction[3] > 0.0 {
                (base.min((hi - mean[3]) / direction[3]), base.min((mean[3] - lo) / direction[3]))
            } else {
                (base.min((mean[3] - lo) / -direction[3]), base.min((hi - mean[3]) / -direction[3]))
            };
            model.mean.push([mean[0], mean[1], mean[2]]);
            model.gradient_mean.push(mean[3]);
            model.gradient_min.push(lo);
            model.gradient_max.push(hi);
            model.variance.push(variance);
            model.corrections.push(CorrectionDirection { direction, up: up.max(0.0), down: down.max(0.0) });
        }
        model
    }

    /// Reference samples.
    pub fn len(&self) -> usize {
        self.mean.len()
    }

    /// Whether the model has no samples.
    pub fn is_empty(&self) -> bool {
        self.mean.is_empty()
    }

    /// μ̂⁺(t) = [μ̂(t), ψ̇_D(t)] (eq. 5).
    pub fn augmented_mean(&self, t: usize) -> [f64; 4] {
        let m = self.mean[t];
        [m[0], m[1], m[2], self.gradient_mean[t]]
    }

    /// The final command x_f⁺(u, t) = μ̂⁺(t) + δx⁺(u, t) (eq. 7).
    pub fn command(&self, t: usize, u: f64) -> [f64; 4] {
        let mean = self.augmented_mean(t);
        let delta = self.corrections[t].correction(u);
        std::array::from_fn(|k| mean[k] + delta[k])
    }

    /// Adds an executed behaviour, sampled on the reference grid, to the mean (eq. 21).
    pub fn append_execution(&mut self, states: &[State]) {
        let count = self.mean_count as f64;
        for (mean, x) in self.mean.iter_mut().zip(states) {
            for k in 0..3 {
                mean[k] = (mean[k] * count + x[k]) / (count + 1.0);
            }
        }
        self.mean_count += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signal(t: f64) -> [f64; 3] {
        let u = t / 300.0;
        [(2.0 * std::f64::consts::PI * 3.0 * u).sin(), (2.0 * std::f64::consts::PI * 2.0 * u).cos(), u]
    }

    #[test]
    fn time_warping_recovers_a_known_warp() {
        let n = 300;
        // ψ(t) = 1.2 t + 20 sin(2π t / 300): the gradient swings between 0.78 and 1.62.
        let psi = |t: f64| 1.2 * t + 20.0 * (2.0 * std::f64::consts::PI * t / 300.0).sin();
        let dpsi = |t: f64| {
            1.2 + 20.0 * 2.0 * std::f64::consts::PI / 300.0 * (2.0 * std::f64::consts::PI * t / 300.0).cos()
        };
        let inverse = |s: f64| {
            let (mut lo, mut hi) = (0.0, n as f64);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if psi(mid) < s { lo = mid } else { hi = mid }
            }
            0.5 * (lo + hi)
        };
        let reference: Vec<[f64; 3]> = (0..n).map(|t| signal(t as f64)).collect();
        let m = psi((n - 1) as f64).floor() as usize + 1;
        let warped: Vec<[f64; 3]> = (0..m).map(|s| signal(inverse(s as f64))).collect();
        let path = dtw_path(&reference, &warped, &[1.0, 1.0, 1.0]);
        let warp = warp_from_path(&path, n, 3);
        let gradient = warp_gradient(&warp);
        for t in 5..n - 5 {
            assert!((warp[t] - psi(t as f64)).abs() < 1.5, "ψ({t}) = {} vs {}", warp[t], psi(t as f64));
            assert!(
                (gradient[t] - dpsi(t as f64)).abs() < 0.25,
                "ψ̇({t}) = {} vs {}",
                gradient[t],
                dpsi(t as f64)
            );
        }
        // Without warping the signals disagree: the test can fail.
        assert!((0..n).any(|t| (t as f64 - psi(t as f64)).abs() > 10.0));
    }

    #[test]
    fn the_principal_direction_of_a_known_matrix() {
        let (v, lambda) = principal_direction([
            [2.0, 1.0, 0.0, 0.0],
            [1.0, 2.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 0.5],
        ]);
        assert!((lambda - 3.0).abs() < 1e-9);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        assert!((v[0].abs() - s).abs() < 1e-9 && (v[1].abs() - s).abs() < 1e-9 && v[0] * v[1] > 0.0, "{v:?}");
    }

    #[test]
    fn corrections_stay_within_the_demonstrated_warp_gradients() {
        use crate::demonstrations::{SandingTaskConfig, demonstrations};
        let config = SandingTaskConfig { sample_rate: 4.0, ..Default::default() };
        let demos = demonstrations(&config, &mut fleet_framework::rng::stream(3, "d"));
        let model = TaskModel::learn(&demos, &WarpWeights::default(), 2, 2.0);
        assert_eq!(model.len(), demos[0].len());
        let mut pressed = 0;
        for t in 0..model.len() {
            assert!(
                model.gradient_min[t] <= model.gradient_mean[t]
                    && model.gradient_mean[t] <= model.gradient_max[t]
            );
            for u in [-1.0, -0.5, 0.5, 1.0] {
                let g = model.command(t, u)[3];
                assert!(
                    g >= model.gradient_min[t] - 1e-9 && g <= model.gradient_max[t] + 1e-9,
                    "t {t} u {u}: {g}"
                );
            }
            if matches!(model.phases[t], Phase::Pass(0..3))
                && model.command(t, 1.0)[1] > model.mean[t][1] + 1.0
            {
                pressed += 1;
            }
        }
        // Where paint varies, a positive input presses harder.
        assert!(pressed > model.len() / 10, "{pressed}");
    }
}
