//! Confidence (eq. 8–12): a Beta prior per reference sample from the demonstration variance, the
//! posterior from the corrections observed in executions, and conf(t) from the posterior's CDF.

use serde::{Deserialize, Serialize};
use statrs::distribution::{Beta, ContinuousCDF};

use super::CorrectiveError;

/// The parameters of the prior (eq. 11) and of the confidence test (eq. 12).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConfidenceConfig {
    /// γ_p: how fast the prior turns uncertain with the demonstration variance.
    pub gamma_p: f64,
    /// σ²_MAX: the prior's variance where the demonstrations vary most; below 1/4.
    pub sigma_max_sq: f64,
    /// ε: keeps the prior well posed where the demonstrations do not vary.
    pub epsilon: f64,
    /// μ_c: the correction probability at which a robot may run unsupervised.
    pub mu_c: f64,
    /// γ_c: the required probability that p_c|t is below μ_c.
    pub gamma_c: f64,
}

impl Default for ConfidenceConfig {
    fn default() -> Self {
        Self { gamma_p: 20.0, sigma_max_sq: 0.05, epsilon: 1e-3, mu_c: 0.1, gamma_c: 0.9 }
    }
}

impl ConfidenceConfig {
    /// Checks the values; the error names the field.
    pub fn check(&self) -> Result<(), CorrectiveError> {
        let bad = |field: &str, message: &str| Err(CorrectiveError::invalid(field, message));
        if !(self.gamma_p.is_finite() && self.gamma_p > 0.0) {
            return bad("gamma_p", "must be positive");
        }
        if !(self.sigma_max_sq > 0.0 && self.sigma_max_sq < 0.25) {
            return bad("sigma_max_sq", "must be in (0, 0.25) for the Beta prior to exist");
        }
        if !(self.epsilon.is_finite() && self.epsilon > 0.0) {
            return bad("epsilon", "must be positive");
        }
        if !(self.mu_c > 0.0 && self.mu_c < 1.0) {
            return bad("mu_c", "must be a probability in (0, 1)");
        }
        if !(self.gamma_c > 0.0 && self.gamma_c < 1.0) {
            return bad("gamma_c", "must be a probability in (0, 1)");
        }
        Ok(())
    }
}

/// The prior's mean μ_t and variance σ²_t from the demonstration variance σ²_D(t) (eq. 11).
pub fn prior_moments(variance: f64, config: &ConfidenceConfig) -> (f64, f64) {
    let x = 1.0 - (-config.gamma_p * (variance + config.epsilon)).exp();
    (0.5 * x, config.sigma_max_sq * x)
}

/// The Beta prior (α_0, β_0) with mean `mean` and variance `variance` (eq. 10).
pub fn beta_prior(mean: f64, variance: f64) -> (f64, f64) {
    let k = mean * (1.0 - mean) / variance - 1.0;
    (mean * k, (1.0 - mean) * k)
}

/// The posterior Beta(α_0 + Σz, β_0 + n_e − Σz) after `corrections` in `executions` (eq. 9).
pub fn posterior(prior: (f64, f64), corrections: u32, executions: u32) -> (f64, f64) {
    (prior.0 + f64::from(corrections), prior.1 + f64::from(executions - corrections.min(executions)))
}

/// conf(t): whether P(p_c|t < μ_c) under Beta(α, β) exceeds γ_c (eq. 12).
pub fn is_confident((alpha, beta): (f64, f64), mu_c: f64, gamma_c: f64) -> bool {
    match Beta::new(alpha, beta) {
        Ok(dist) => dist.cdf(mu_c) > gamma_c,
        Err(_) => false,
    }
}

/// The corrections observed at each reference sample: z_t summarized as counts (eq. 21).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Observations {
    /// n_e at each sample: executions that were watched there.
    pub executions: Vec<u32>,
    /// Σ z_t at each sample: executions the operator corrected there.
    pub corrections: Vec<u32>,
}

impl Observations {
    /// No observations on `n` samples.
    pub fn new(n: usize) -> Self {
        Self { executions: vec![0; n], corrections: vec![0; n] }
    }

    /// Appends one execution: `Some(corrected)` where it was watched, `None` elsewhere.
    pub fn record(&mut self, observed: &[Option<bool>]) {
        for (k, z) in observed.iter().enumerate() {
            if let Some(corrected) = z {
                self.executions[k] += 1;
                self.corrections[k] += u32::from(*corrected);
            }
        }
    }
}

/// The confidence model: the prior of every reference sample.
#[derive(Clone, Debug)]
pub struct ConfidenceModel {
    /// (α_0,t, β_0,t) at each sample.
    pub prior: Vec<(f64, f64)>,
    /// The test's parameters.
    pub config: ConfidenceConfig,
}

impl ConfidenceModel {
    /// The priors from σ²_D(t) (eq. 10–11).
    pub fn new(variance: &[f64], config: ConfidenceConfig) -> Self {
        let prior = variance
            .iter()
            .map(|&v| {
                let (mean, var) = prior_moments(v, &config);
                beta_prior(mean, var)
            })
            .collect();
        Self { prior, config }
    }

    /// conf(t) at every sample given the observations (eq. 9, 12).
    pub fn confidence(&self, observations: &Observations) -> Vec<bool> {
        self.prior
            .iter()
            .zip(observations.executions.iter().zip(&observations.corrections))
            .map(|(&prior, (&n, &k))| {
                is_confident(posterior(prior, k, n), self.config.mu_c, self.config.gamma_c)
            })
            .collect()
    }
}

/// The share of samples that are high confidence.
pub fn high_confidence_fraction(conf: &[bool]) -> f64 {
    if conf.is_empty() { 0.0 } else { conf.iter().filter(|&&c| c).count() as f64 / conf.len() as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_prior_has_the_mean_and_variance_of_eq_10_and_11() {
        // μ = 0.25, σ² = 0.0125: μ(1 − μ)/σ² − 1 = 14, so α = 3.5, β = 10.5.
        let (a, b) = beta_prior(0.25, 0.0125);
        assert!((a - 3.5).abs() < 1e-12 && (b - 10.5).abs() < 1e-12, "{a} {b}");
        let mean = a / (a + b);
        let var = a * b / ((a + b).powi(2) * (a + b + 1.0));
        assert!((mean - 0.25).abs() < 1e-12 && (var - 0.0125).abs() < 1e-12);

        let config = ConfidenceConfig { gamma_p: 2.0, sigma_max_sq: 0.1, epsilon: 0.0, ..Default::default() };
        // σ²_D = ln 2 / 2: 1 − e^{−γ σ²} = 1/2, so μ_t = 1/4 and σ²_t = 0.05.
        let (m, v) = prior_moments(std::f64::consts::LN_2 / 2.0, &config);
        assert!((m - 0.25).abs() < 1e-12 && (v - 0.05).abs() < 1e-12, "{m} {v}");
        // No variance: the mean goes to ε γ / 2, near zero.
        let near_zero = ConfidenceConfig { epsilon: 1e-3, ..config };
        let (m, _) = prior_moments(0.0, &near_zero);
        assert!((m - 0.5 * (1.0 - (-2e-3f64).exp())).abs() < 1e-15);
        // Large variance: the mean goes to 1/2 and the variance to σ²_MAX.
        let (m, v) = prior_moments(1e6, &config);
        assert!((m - 0.5).abs() < 1e-12 && (v - 0.1).abs() < 1e-12);
    }

    #[test]
    fn the_posterior_adds_corrections_and_uncorrected_executions() {
        assert_eq!(posterior((1.0, 1.0), 2, 5), (3.0, 4.0));
        assert_eq!(posterior((0.5, 2.0), 0, 10), (0.5, 12.0));
        let mut obs = Observations::new(3);
        obs.record(&[Some(true), None, Some(false)]);
        obs.record(&[Some(true), Some(false), None]);
        assert_eq!(obs.executions, vec![2, 1, 1]);
        assert_eq!(obs.corrections, vec![2, 0, 0]);
    }

    #[test]
    fn confidence_follows_the_beta_cdf() {
        // Beta(1, 9): P(p < 0.1) = 1 − 0.9⁹ = 0.6126.
        assert!(is_confident((1.0, 9.0), 0.1, 0.6));
        assert!(!is_confident((1.0, 9.0), 0.1, 0.62));
        // Beta(2, 2): P(p < 0.5) = 0.5.
        assert!(is_confident((2.0, 2.0), 0.5, 0.49));
        assert!(!is_confident((2.0, 2.0), 0.5, 0.51));

        // Uncorrected executions raise confidence; corrections keep it low.
        let model = ConfidenceModel::new(&[10.0, 10.0], ConfidenceConfig::default());
        let mut obs = Observations::new(2);
        assert_eq!(model.confidence(&obs), vec![false, false]);
        for k in 0..200 {
            obs.record(&[Some(false), Some(k % 2 == 0)]);
        }
        assert_eq!(model.confidence(&obs), vec![true, false]);
        assert_eq!(high_confidence_fraction(&model.confidence(&obs)), 0.5);
    }

    #[test]
    fn no_variance_is_confident_from_the_start() {
        let model = ConfidenceModel::new(&[0.0, 1.0], ConfidenceConfig::default());
        assert_eq!(model.confidence(&Observations::new(2)), vec![true, false]);
    }
}
