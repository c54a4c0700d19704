//! The learned agent's scene configuration and its checks.

use serde::{Deserialize, Serialize};

use fleet_framework::{NonNegative, Probability};

/// Scene configuration of [`LearnedAgent`](super::LearnedAgent).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearnedAgentConfig {
    /// K, the ensemble's members (continuous actions; a classifier is one network).
    #[serde(default = "default_members")]
    pub members: usize,
    /// Hidden layer widths.
    #[serde(default = "default_hidden")]
    pub hidden: Vec<usize>,
    /// Adam's learning rate.
    #[serde(default = "default_learning_rate")]
    pub learning_rate: NonNegative,
    /// Minibatch size of every update.
    #[serde(default = "default_batch")]
    pub batch_size: usize,
    /// Gradient steps per fleet step; −1 means one per human.
    #[serde(default = "default_updates")]
    pub updates_per_step: i64,
    /// Train online at all (`false` is Behavior Cloning: offline data only).
    #[serde(default = "yes")]
    pub online_updates: bool,
    /// The policy trains online once |D| exceeds this (default: `batch_size`).
    #[serde(default)]
    pub train_after: Option<usize>,
    /// Offline data and pretraining.
    #[serde(default)]
    pub pretraining: PretrainingConfig,
    /// The safety critic Q_risk, for the risk estimate.
    #[serde(default = "default_safety")]
    pub safety_critic: Option<CriticConfig>,
    /// The goal critic, for the goal risk (Fleet-ThriftyDAgger).
    #[serde(default)]
    pub goal_critic: Option<CriticConfig>,
    /// Transitions each critic's replay memory keeps.
    #[serde(default = "default_capacity")]
    pub replay_capacity: usize,
    /// The most pairs D keeps, the pretraining's demonstrations included (`None`: all, the
    /// paper's D). A full D replaces a uniformly drawn pair with each new one (a pair survives
    /// `capacity` newer pairs with probability about e⁻¹), so a run of any length trains in
    /// bounded memory on mostly recent pairs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset_capacity: Option<usize>,
    /// Output planes of the classifier's convolutions on image observations (each a 3 × 3
    /// convolution with stride 2); empty reads images with the MLP alone.
    #[serde(default = "default_conv")]
    pub conv_channels: Vec<usize>,
    /// The arithmetic of the ensemble's and the critics' products: `F32` (the default), `Bf16`
    /// (bf16 operands, f32 accumulation, f32 weights and Adam moments: AVX512-BF16's
    /// `VDPBF16PS` where the CPU has it, its exact emulation elsewhere, the same bytes on every
    /// CPU), or `Auto` (`Bf16` where the CPU has the instruction, else `F32`; `summary.json`
    /// says which ran). The classifier of discrete actions computes in f32 only.
    #[serde(default, skip_serializing_if = "is_f32")]
    pub precision: crate::Precision,
}

fn is_f32(precision: &crate::Precision) -> bool {
    *precision == crate::Precision::F32
}

fn default_conv() -> Vec<usize> {
    vec![16, 32]
}

/// Offline data the agent starts from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PretrainingConfig {
    /// Offline task demonstration transitions (s, π_H(s)) for D.
    pub demonstrations: usize,
    /// Gradient steps on them before the fleet starts.
    pub policy_steps: usize,
    /// Offline constraint transitions for the safety critic.
    pub constraint_data: usize,
    /// Gradient steps of each critic on its offline data.
    pub critic_steps: usize,
    /// Where the constraint transitions come from (the environment's own by default).
    #[serde(default, skip_serializing_if = "ConstraintSource::is_environment")]
    pub constraint_source: ConstraintSource,
}

impl Default for PretrainingConfig {
    fn default() -> Self {
        Self {
            demonstrations: 1000,
            policy_steps: 1000,
            constraint_data: 10_000,
            critic_steps: 1000,
            constraint_source: ConstraintSource::Environment,
        }
    }
}

/// Where the safety critic's offline constraint transitions come from. A critic judges the states
/// its data show it: random actions from fresh starts show it little of where a fleet is later in
/// its episodes, so a source that rolls out whole episodes of the fleet's own policy (or the
/// supervisor's), moved by noise, shows it the states the fleet will visit. `fleet signals` tells
/// how well a run's risk predicts its violations with either.
///
/// ```ron
/// pretraining: (demonstrations: 5000, policy_steps: 1000, constraint_data: 20000, critic_steps: 5000,
///               constraint_source: Policy((noise: 0.3))),
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum ConstraintSource {
    /// The environment's own offline constraint data (`NamedEnvironment::constraint_data`:
    /// uniformly random actions from fresh starts unless the environment says otherwise; each
    /// environment's module documents its own).
    #[default]
    Environment,
    /// The policy after its pretraining (the ensemble's mean action), each action moved by
    /// Gaussian noise of `noise` half-ranges of the action space (a random action with
    /// probability `noise` for discrete actions), over whole episodes from fresh starts.
    Policy(SourceNoise),
    /// The supervisor, with the same noise, over whole episodes from fresh starts.
    Supervisor(SourceNoise),
}

/// The noise of a [`ConstraintSource`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SourceNoise {
    /// Half-ranges of the action space (continuous), or the chance of a random action (discrete).
    pub noise: f32,
}

impl ConstraintSource {
    /// Whether it is the environment's own.
    pub fn is_environment(&self) -> bool {
        *self == ConstraintSource::Environment
    }
}

/// A twin-Q critic.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CriticConfig {
    /// Discount γ of the critic's backup.
    pub gamma: Probability,
    /// Soft target update τ after every update.
    #[serde(default = "default_tau")]
    pub tau: Probability,
    /// Share of each batch drawn from positive (violating or succeeding) transitions.
    #[serde(default)]
    pub positive_fraction: Option<Probability>,
}

fn default_members() -> usize {
    5
}
fn default_hidden() -> Vec<usize> {
    vec![256, 256]
}
fn default_learning_rate() -> NonNegative {
    NonNegative::try_from(3e-4).expect("positive")
}
fn default_batch() -> usize {
    256
}
fn default_updates() -> i64 {
    1
}
fn yes() -> bool {
    true
}
fn default_tau() -> Probability {
    Probability::try_from(0.0002).expect("a probability")
}
fn default_capacity() -> usize {
    1_000_000
}
fn default_safety() -> Option<CriticConfig> {
    Some(CriticConfig {
        gamma: Probability::try_from(0.5).expect("a probability"),
        tau: default_tau(),
        positive_fraction: None,
    })
}

impl Default for LearnedAgentConfig {
    fn default() -> Self {
        Self {
            members: default_members(),
            hidden: default_hidden(),
            learning_rate: default_learning_rate(),
            batch_size: default_batch(),
            updates_per_step: default_updates(),
            online_updates: true,
            train_after: None,
            pretraining: PretrainingConfig::default(),
            safety_critic: default_safety(),
            goal_critic: None,
            replay_capacity: default_capacity(),
            dataset_capacity: None,
            conv_channels: default_conv(),
            precision: crate::Precision::F32,
        }
    }
}

/// Upper bounds of the agent's sizes: each far above any experiment, and below what would exhaust
/// a machine's memory before the run could say so.
const MAX_MEMBERS: usize = 1_000;
const MAX_WIDTH: usize = 1 << 16;
const MAX_WEIGHTS: usize = 1 << 30;
const MAX_BATCH: usize = 1 << 20;
const MAX_OFFLINE: usize = 100_000_000;

impl LearnedAgentConfig {
    /// Checks the values a serde type cannot: returns the field and the problem.
    pub fn check(&self) -> Result<(), fleet_framework::ConfigError> {
        if self.members == 0 {
            return Err(fleet_framework::ConfigError::new("members", "must be at least 1"));
        }
        if self.batch_size == 0 {
            return Err(fleet_framework::ConfigError::new("batch_size", "must be at least 1"));
        }
        if self.conv_channels.contains(&0) {
            return Err(fleet_framework::ConfigError::new(
                "conv_channels",
                "convolutions need at least 1 output plane",
            ));
        }
        if self.hidden.contains(&0) {
            return Err(fleet_framework::ConfigError::new("hidden", "layer widths must be at least 1"));
        }
        // Sizes no machine here could hold are refused before anything is allocated.
        let at_most = |field: &str, value: usize, limit: usize, what: &str| match value > limit {
            true => Err(fleet_framework::ConfigError::new(
                field,
                format!("{value} is too large: at most {limit} ({what})"),
            )),
            false => Ok(()),
        };
        at_most("members", self.members, MAX_MEMBERS, "ensemble members")?;
        for &width in &self.hidden {
            at_most("hidden", width, MAX_WIDTH, "units in a layer")?;
        }
        let weights = self.hidden.windows(2).fold(0usize, |n, w| n.saturating_add(w[0].saturating_mul(w[1])));
        at_most(
            "hidden",
            weights.saturating_mul(self.members),
            MAX_WEIGHTS,
            "weights between hidden layers over all members",
        )?;
        at_most("batch_size", self.batch_size, MAX_BATCH, "transitions per batch")?;
        at_most(
            "pretraining.demonstrations",
            self.pretraining.demonstrations,
            MAX_OFFLINE,
            "offline transitions",
        )?;
        at_most(
            "pretraining.constraint_data",
            self.pretraining.constraint_data,
            MAX_OFFLINE,
            "offline transitions",
        )?;
        if let Some(capacity) = self.dataset_capacity {
            at_most("dataset_capacity", capacity, MAX_OFFLINE, "pairs")?;
            if capacity < self.pretraining.demonstrations {
                return Err(fleet_framework::ConfigError::new(
                    "dataset_capacity",
                    format!(
                        "{capacity} pairs cannot hold the pretraining's {} demonstrations",
                        self.pretraining.demonstrations
                    ),
                ));
            }
        }
        if self.updates_per_step < -1 {
            return Err(fleet_framework::ConfigError::new(
                "updates_per_step",
                format!("must be ≥ 0, or −1 for one per human, got {}", self.updates_per_step),
            ));
        }
        if self.pretraining.demonstrations == 0 {
            return Err(fleet_framework::ConfigError::new(
                "pretraining.demonstrations",
                "the policy needs at least one demonstration",
            ));
        }
        if let ConstraintSource::Policy(SourceNoise { noise })
        | ConstraintSource::Supervisor(SourceNoise { noise }) = self.pretraining.constraint_source
            && !(noise.is_finite() && noise >= 0.0)
        {
            return Err(fleet_framework::ConfigError::new(
                "pretraining.constraint_source",
                format!("a noise of {noise}: give a finite number ≥ 0 (half-ranges of the action space)"),
            ));
        }
        if self.safety_critic.is_some()
            && self.pretraining.constraint_data == 0
            && self.pretraining.critic_steps > 0
        {
            return Err(fleet_framework::ConfigError::new(
                "pretraining.constraint_data",
                "the safety critic pretrains on constraint data: give some, or set critic_steps: 0",
            ));
        }
        Ok(())
    }
}
