//! The learning agent of Fleet-DAgger: a bootstrapped ensemble (continuous actions) or a
//! classifier (discrete actions) trained on the human dataset D, with a safety critic Q_risk
//! and, optionally, a goal critic, as in Hoque et al. §4.2 and §6.

use std::path::Path;

use candle_core::{D, DType, Device, Tensor};

use fleet_framework::prelude::*;
use fleet_framework::{CheckpointError, LearnerWork, StepView, TrainReport, rng};

use crate::adam::Adam;
use crate::classifier::ClassifierNet;
use crate::error::PolicyError;
use crate::memory::Demonstrations;
use crate::mlp::{BatchedMlp, Gradients, Head, Trace};
use crate::normalize::Normalizer;

mod checkpoint;
mod config;
mod critic;
mod state;

pub use config::{ConstraintSource, CriticConfig, LearnedAgentConfig, PretrainingConfig, SourceNoise};
use critic::{Critic, CriticKind};

/// The policy network(s).
enum Policy {
    /// K bootstrapped MLPs with tanh outputs in normalized action space.
    Ensemble(BatchedMlp),
    /// One network (an MLP, or a CNN and an MLP on images) with a logit per discrete action.
    Classifier(ClassifierNet),
}

/// The learning agent: ensemble or classifier policy, safety and goal critics, D, and training.
pub struct LearnedAgent {
    config: LearnedAgentConfig,
    spaces: Spaces,
    humans: usize,
    normalizer: Normalizer,
    policy: Policy,
    optimizer: Adam,
    safety: Option<Critic>,
    goal: Option<Critic>,
    demonstrations: Demonstrations,
    rng: FleetRng,
    policy_updates: u64,
    last_loss: Option<f32>,
    /// Member outputs of the last `act`, `[K, N, A]` in normalized action space (ensemble), or
    /// softmax probabilities `[N, n]` (classifier).
    cache: Vec<f32>,
    /// The observations `cache` was computed for.
    cached_observations: Vec<f32>,
    scratch_obs: Vec<f32>,
    scratch_act: Vec<f32>,
    /// The policy update's forward pass and gradients, kept between updates for their buffers.
    policy_trace: Trace,
    policy_grads: Gradients,
    /// The products' arithmetic so far (not saved: a measurement of this process).
    work: LearnerWork,
}

fn tensor(data: Vec<f32>, shape: impl Into<candle_core::Shape>) -> Result<Tensor, PolicyError> {
    Ok(Tensor::from_vec(data, shape, &Device::Cpu)?)
}

impl LearnedAgent {
    /// A new agent for `spaces`, pretrained on `demonstrations` (task) and `constraint_data`.
    /// `humans` is M, for `updates_per_step: -1`.
    pub fn new(
        config: LearnedAgentConfig,
        spaces: Spaces,
        humans: usize,
        demonstrations: &[Transition],
        constraint_data: &[Transition],
        rng: FleetRng,
    ) -> Result<Self, PolicyError> {
        Self::with_progress(config, spaces, humans, demonstrations, constraint_data, rng, None)
    }

    /// [`LearnedAgent::new`], reporting the pretraining's progress to `progress` as
    /// `("policy", done, total)` and then `("critics", done, total)`.
    pub fn with_progress(
        config: LearnedAgentConfig,
        spaces: Spaces,
        humans: usize,
        demonstrations: &[Transition],
        constraint_data: &[Transition],
        mut rng: FleetRng,
        progress: Option<&fleet_framework::PretrainingProgress<'_>>,
    ) -> Result<Self, PolicyError> {
        config.check().map_err(|e| PolicyError::Config(format!("{}: {}", e.field, e.message)))?;
        let mut config = config;
        // `Auto` is chosen here, once: the classifier of discrete actions computes in f32 only.
        config.precision = match (&spaces.action, config.precision) {
            (ActionSpace::Discrete { .. }, crate::Precision::Auto) => crate::Precision::F32,
            (_, precision) => precision.resolve(),
        };
        let precision = precision_name(config.precision);
        let o = spaces.observation_dims;
        let mut sizes = vec![o];
        sizes.extend(&config.hidden);
        let (policy, members) = match &spaces.action {
            ActionSpace::Continuous { low, .. } => {
                sizes.push(low.len());
                let net = BatchedMlp::new(config.members, &sizes, Head::Tanh, &mut rng)?;
                (Policy::Ensemble(net.with_precision(config.precision)), config.members)
            }
            ActionSpace::Discrete { n } => {
                let net =
                    ClassifierNet::new(o, spaces.image, &config.conv_channels, &config.hidden, *n, &mut rng)?;
                (Policy::Classifier(net), 1)
            }
        };
        let vars = match &policy {
            Policy::Ensemble(n) => n.vars(),
            Policy::Classifier(n) => n.vars(),
        };
        let optimizer = Adam::new(vars, config.learning_rate.get());
        let mut offline_obs: Vec<f32> =
            demonstrations.iter().flat_map(|t| t.observation.iter().copied()).collect();
        offline_obs.extend(constraint_data.iter().flat_map(|t| t.observation.iter().copied()));
        // Pixels are already in [0, 1], and a CNN needs every pixel scaled alike.
        let normalizer =
            if spaces.image.is_some() { Normalizer::identity(o) } else { Normalizer::fit(&offline_obs, o) };

        let a_dims = spaces.action.dims();
        let safety = config
            .safety_critic
            .as_ref()
            .map(|c| Critic::new(c, CriticKind::Risk, &config, &spaces, &mut rng))
            .transpose()?;
        let goal = config
            .goal_critic
            .as_ref()
            .map(|c| Critic::new(c, CriticKind::Goal, &config, &spaces, &mut rng))
            .transpose()?;

        let mut agent = Self {
            demonstrations: Demonstrations::new(o, a_dims, members).with_capacity(config.dataset_capacity),
            config,
            spaces,
            humans,
            normalizer,
            policy,
            optimizer,
            safety,
            goal,
            rng,
            policy_updates: 0,
            last_loss: None,
            cache: Vec::new(),
            cached_observations: Vec::new(),
            scratch_obs: Vec::new(),
            scratch_act: Vec::new(),
            policy_trace: Trace::default(),
            policy_grads: Gradients::default(),
            work: LearnerWork { precision, ..LearnerWork::default() },
        };
        agent.pretrain(demonstrations, constraint_data, progress.unwrap_or(&|_, _, _| {}))?;
        Ok(agent)
    }

    fn pretrain(
        &mut self,
        demonstrations: &[Transition],
        constraint_data: &[Transition],
        progress: &fleet_framework::PretrainingProgress<'_>,
    ) -> Result<(), PolicyError> {
        let pairs = demonstrations.iter().map(|t| (t.observation.clone(), t.action.clone()));
        self.demonstrations.pretrain_fill(pairs, &mut self.rng);
        // Without offline pairs there is nothing to take a step on (a step on none is a no-op).
        let policy_steps =
            if self.demonstrations.is_empty() { 0 } else { self.config.pretraining.policy_steps };
        for k in 0..policy_steps {
            self.policy_step()?;
            progress("policy", k + 1, policy_steps);
        }
        if let Some(critic) = &mut self.goal {
            for t in demonstrations {
                critic.memory.push(&t.observation, &t.action, t.success, &t.next_observation, t.done);
            }
        }
        self.pretrain_critics(constraint_data, progress)
    }

    /// The safety critic's offline data joins its memory, then both critics take their
    /// pretraining steps.
    fn pretrain_critics(
        &mut self,
        constraint_data: &[Transition],
        progress: &fleet_framework::PretrainingProgress<'_>,
    ) -> Result<(), PolicyError> {
        if let Some(critic) = &mut self.safety {
            for t in constraint_data {
                critic.memory.push(&t.observation, &t.action, t.constraint, &t.next_observation, t.done);
            }
        }
        // A critic with an empty memory takes no step (a step on none is a no-op).
        let fed = |c: &Option<critic::Critic>| c.as_ref().is_some_and(|c| !c.memory.is_empty());
        let critic_steps =
            if fed(&self.safety) || fed(&self.goal) { self.config.pretraining.critic_steps } else { 0 };
        for k in 0..critic_steps {
            self.critic_steps()?;
            progress("critics", k + 1, critic_steps);
        }
        Ok(())
    }

    /// |D|, the human dataset (offline demonstrations and teleop pairs).
    pub fn dataset_len(&self) -> usize {
        self.demonstrations.len()
    }

    /// The safety critic's memory: its transitions and how many of them are violations (`None`
    /// without a safety critic).
    pub fn safety_memory(&self) -> Option<(usize, usize)> {
        self.safety.as_ref().map(|c| (c.memory.len(), c.memory.positives()))
    }

    /// Whether the policy reads observations with a CNN (a classifier on image observations).
    pub fn is_convolutional(&self) -> bool {
        matches!(&self.policy, Policy::Classifier(net) if net.is_convolutional())
    }

    /// Gradient steps the policy has taken.
    pub fn policy_updates(&self) -> u64 {
        self.policy_updates
    }

    /// Mean squared error (ensemble, normalized actions) or cross-entropy (classifier) of the
    /// policy on all of D.
    pub fn dataset_loss(&self) -> Result<f32, PolicyError> {
        let n = self.demonstrations.len();
        let mut obs = Vec::new();
        self.normalizer.apply(self.demonstrations.observations(), &mut obs);
        let x = tensor(obs, (n, self.spaces.observation_dims))?;
        let loss = match &self.policy {
            Policy::Ensemble(net) => {
                let y = tensor(
                    self.normalize_actions(self.demonstrations.actions()),
                    (n, self.spaces.action.dims()),
                )?;
                let pred = net.infer(&x)?;
                pred.broadcast_sub(&y.unsqueeze(0)?)?.sqr()?.mean_all()?
            }
            Policy::Classifier(net) => {
                let logits = net.logits(&x)?;
                let labels = self.labels(self.demonstrations.actions())?;
                candle_nn::loss::cross_entropy(&logits, &labels)?
            }
        };
        Ok(loss.to_scalar::<f32>()?)
    }

    fn normalize_actions(&self, actions: &[f32]) -> Vec<f32> {
        match &self.spaces.action {
            ActionSpace::Continuous { low, high } => actions
                .chunks_exact(low.len())
                .flat_map(|a| {
                    a.iter().zip(low.iter().zip(high)).map(|(x, (l, h))| {
                        let (mid, half) = ((h + l) / 2.0, ((h - l) / 2.0).max(1e-6));
                        ((x - mid) / half).clamp(-1.0, 1.0)
                    })
                })
                .collect(),
            ActionSpace::Discrete { .. } => actions.to_vec(),
        }
    }

    fn labels(&self, actions: &[f32]) -> Result<Tensor, PolicyError> {
        let labels: Vec<u32> = actions.iter().map(|a| a.round().max(0.0) as u32).collect();
        let n = labels.len();
        Ok(Tensor::from_vec(labels, n, &Device::Cpu)?)
    }

    /// One gradient step of the policy on D (each ensemble member on its own bootstrap).
    fn policy_step(&mut self) -> Result<(), PolicyError> {
        let n = self.demonstrations.len();
        if n == 0 {
            return Ok(());
        }
        let batch = self.config.batch_size.min(n);
        let o = self.spaces.observation_dims;
        let (mut obs, mut act) =
            (std::mem::take(&mut self.scratch_obs), std::mem::take(&mut self.scratch_act));
        let loss = match &self.policy {
            Policy::Ensemble(net) => {
                let k = net.members();
                self.demonstrations.sample_members(batch, &mut self.rng, &mut obs, &mut act);
                let mut normalized = Vec::with_capacity(obs.len());
                self.normalizer.apply(&obs, &mut normalized);
                let x = tensor(normalized, (k, batch, o))?;
                let y = tensor(self.normalize_actions(&act), (k, batch, self.spaces.action.dims()))?;
                // Mean squared error; its gradient 2·(ŷ − y)/n goes through the written-out
                // backward pass.
                let output = net.forward_trace_into(&x, &mut self.policy_trace)?;
                let diff = (&output - &y)?;
                let loss = diff.sqr()?.mean_all()?;
                let d_output = (diff * (2.0 / output.elem_count() as f64))?;
                net.backward_into(&self.policy_trace, &d_output, &mut self.policy_grads)?;
                self.optimizer.step_with(self.policy_grads.values())?;
                self.work.policy_forward += net.forward_flops(batch);
                self.work.policy_backward += net.backward_flops(batch);
                self.work.optimizer_parameters += self.optimizer.parameters();
                self.finish_policy_step(loss, obs, act)?;
                return Ok(());
            }
            Policy::Classifier(net) => {
                self.demonstrations.sample(batch, &mut self.rng, &mut obs, &mut act);
                let mut normalized = Vec::with_capacity(obs.len());
                self.normalizer.apply(&obs, &mut normalized);
                let x = tensor(normalized, (batch, o))?;
                let logits = net.logits(&x)?;
                self.work.policy_forward += net.forward_flops(batch);
                self.work.policy_backward += net.backward_flops(batch);
                candle_nn::loss::cross_entropy(&logits, &self.labels(&act)?)?
            }
        };
        self.optimizer.backward_step(&loss)?;
        self.work.optimizer_parameters += self.optimizer.parameters();
        self.finish_policy_step(loss, obs, act)
    }

    fn finish_policy_step(&mut self, loss: Tensor, obs: Vec<f32>, act: Vec<f32>) -> Result<(), PolicyError> {
        self.last_loss = Some(loss.to_scalar::<f32>()?);
        self.policy_updates += 1;
        self.scratch_obs = obs;
        self.scratch_act = act;
        Ok(())
    }

    /// π(s) in normalized action space for a batch of normalized observations `[B, o]`
    /// (ensemble mean, or one-hot argmax index for a classifier).
    fn policy_actions(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        Ok(match &self.policy {
            Policy::Ensemble(net) => net.infer(x)?.mean(0)?,
            Policy::Classifier(net) => {
                net.logits(x)?.argmax(D::Minus1)?.to_dtype(DType::F32)?.unsqueeze(1)?
            }
        })
    }

    fn observations_tensor(&self, observations: &Batch) -> Result<Tensor, PolicyError> {
        let mut normalized = Vec::with_capacity(observations.as_slice().len());
        self.normalizer.apply(observations.as_slice(), &mut normalized);
        tensor(normalized, (observations.rows(), observations.cols()))
    }

    fn try_act(&mut self, observations: &Batch, actions: &mut Batch) -> Result<(), PolicyError> {
        self.cached_observations.clear();
        self.cached_observations.extend_from_slice(observations.as_slice());
        let x = self.observations_tensor(observations)?;
        let n = observations.rows();
        match &self.policy {
            Policy::Ensemble(net) => {
                let out = net.infer(&x)?; // [K, N, A]
                self.work.policy_inference += net.forward_flops(n);
                self.cache = out.flatten_all()?.to_vec1::<f32>()?;
                let (k, a) = (net.members(), self.spaces.action.dims());
                let ActionSpace::Continuous { low, high } = &self.spaces.action else {
                    unreachable!("an ensemble acts in a continuous space")
                };
                for i in 0..n {
                    let row = actions.row_mut(i);
                    for d in 0..a {
                        let mean = (0..k).map(|m| self.cache[(m * n + i) * a + d]).sum::<f32>() / k as f32;
                        let (mid, half) = ((high[d] + low[d]) / 2.0, (high[d] - low[d]) / 2.0);
                        row[d] = mid + half * mean;
                    }
                }
            }
            Policy::Classifier(net) => {
                let logits = net.logits(&x)?;
                self.work.policy_inference += net.forward_flops(n);
                let probs = candle_nn::ops::softmax_last_dim(&logits)?;
                self.cache = probs.flatten_all()?.to_vec1::<f32>()?;
                let classes = self.cache.len() / n.max(1);
                for i in 0..n {
                    let p = &self.cache[i * classes..(i + 1) * classes];
                    let best = p.iter().enumerate().fold(0, |b, (j, v)| if *v > p[b] { j } else { b });
                    actions.row_mut(i)[0] = best as f32;
                }
            }
        }
        Ok(())
    }

    fn try_estimate(
        &mut self,
        observations: &Batch,
        actions: &Batch,
        metrics: &mut [RobotMetrics],
    ) -> Result<(), PolicyError> {
        let n = observations.rows();
        if self.cached_observations != observations.as_slice() {
            // Not the batch `act` saw (the fleet loop always calls `act` first): compute anew.
            let mut scratch = Batch::zeros(n, self.spaces.action.dims());
            self.try_act(observations, &mut scratch)?;
        }
        match &self.policy {
            Policy::Ensemble(net) => {
                let (k, a) = (net.members(), self.spaces.action.dims());
                // Variance over members of the normalized outputs = variance of the actions
                // divided by the largest possible one, ((high − low)/2)².
                for (i, m) in metrics.iter_mut().enumerate().take(n) {
                    let mut total = 0.0f32;
                    for d in 0..a {
                        let member = |j: usize| self.cache[(j * n + i) * a + d];
                        let mean = (0..k).map(member).sum::<f32>() / k as f32;
                        total += (0..k).map(|j| (member(j) - mean).powi(2)).sum::<f32>() / k as f32;
                    }
                    m.uncertainty = total / a as f32;
                }
            }
            Policy::Classifier(_) => {
                let classes = self.cache.len() / n.max(1);
                for (i, m) in metrics.iter_mut().enumerate().take(n) {
                    let p = &self.cache[i * classes..(i + 1) * classes];
                    m.uncertainty = -p.iter().filter(|x| **x > 0.0).map(|x| x * x.ln()).sum::<f32>();
                }
            }
        }
        if self.safety.is_none() && self.goal.is_none() {
            return Ok(());
        }
        let s = self.observations_tensor(observations)?;
        let a = tensor(self.normalize_actions(actions.as_slice()), (n, actions.cols()))?;
        if let Some(critic) = &self.safety {
            for (m, r) in metrics.iter_mut().zip(self.critic_value(critic, &s, &a)?) {
                m.risk = r;
            }
            self.work.critic_inference += critic.net.forward_flops(n);
        }
        if let Some(critic) = &self.goal {
            for (m, g) in metrics.iter_mut().zip(self.critic_value(critic, &s, &a)?) {
                m.goal_risk = 1.0 - g;
            }
            self.work.critic_inference += critic.net.forward_flops(n);
        }
        Ok(())
    }

    fn try_train(&mut self) -> Result<TrainReport, PolicyError> {
        if !self.config.online_updates {
            return Ok(TrainReport::default());
        }
        let updates = if self.config.updates_per_step < 0 {
            self.humans
        } else {
            self.config.updates_per_step as usize
        };
        let gate = self.config.train_after.unwrap_or(self.config.batch_size);
        let mut report = TrainReport::default();
        let mut losses = 0.0f32;
        for _ in 0..updates {
            if self.demonstrations.len() > gate {
                self.policy_step()?;
                report.updates += 1;
                losses += self.last_loss.unwrap_or(0.0);
            }
            let critic_ready =
                |c: &Option<Critic>| c.as_ref().is_some_and(|c| c.memory.len() >= self.config.batch_size);
            if (critic_ready(&self.safety) || critic_ready(&self.goal)) && self.critic_steps()? {
                report.critic_updates += 1;
            }
        }
        if report.updates > 0 {
            report.policy_loss = Some(losses / report.updates as f32);
        }
        Ok(report)
    }
}

fn fail(what: &str, e: PolicyError) -> ! {
    panic!("the learned agent failed to {what}: {e}")
}

impl Agent for LearnedAgent {
    fn act(&mut self, observations: &Batch, actions: &mut Batch) {
        self.try_act(observations, actions).unwrap_or_else(|e| fail("act", e));
    }

    fn estimate(&mut self, observations: &Batch, actions: &Batch, metrics: &mut [RobotMetrics]) {
        self.try_estimate(observations, actions, metrics).unwrap_or_else(|e| fail("estimate", e));
    }

    fn observe_step(&mut self, step: StepView<'_>) {
        let t = step.transitions;
        for (k, &i) in t.robots.iter().enumerate() {
            let (s, a, s2) = (step.observations.row(i), step.actions.row(i), step.next_observations.row(i));
            if let Some(c) = &mut self.safety {
                c.memory.push(s, a, t.constraint[k], s2, t.done[k]);
            }
            if let Some(c) = &mut self.goal {
                c.memory.push(s, a, t.success[k], s2, t.done[k]);
            }
            if t.teleop[k] {
                self.demonstrations.push(s, a, &mut self.rng);
            }
        }
    }

    fn train(&mut self, _t: u64) -> TrainReport {
        self.try_train().unwrap_or_else(|e| fail("train", e))
    }

    fn save(&self, dir: &Path) -> Result<(), CheckpointError> {
        self.save_to(dir).map_err(CheckpointError::new)
    }

    fn load(&mut self, dir: &Path) -> Result<(), CheckpointError> {
        self.load_from(dir).map_err(CheckpointError::new)
    }

    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        self.full_state().map_err(StateError::from)
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        self.restore_full_state(state).map_err(StateError::from)
    }

    fn work(&self) -> Option<LearnerWork> {
        Some(self.work)
    }
}

/// `precision` as a scene names it.
fn precision_name(precision: crate::Precision) -> &'static str {
    match precision {
        crate::Precision::F32 => "F32",
        crate::Precision::Bf16 => "Bf16",
        crate::Precision::Auto => "Auto",
    }
}

impl Named<Agents> for LearnedAgent {
    const NAME: &'static str = "Learned";
    type Config = LearnedAgentConfig;

    fn check(
        config: &LearnedAgentConfig,
        _scene: &fleet_framework::SceneContext<'_>,
    ) -> Result<LearnedAgentConfig, fleet_framework::ConfigError> {
        config.check().map(|()| config.clone())
    }

    /// Adam's steps are about the learning rate in size: far above the usual 1e-4–1e-3 the
    /// weights jump and the policy and critics diverge rather than learn. `Bf16` on a CPU
    /// without AVX512-BF16 is emulated: the same bytes, more slowly, by a factor measured here.
    fn warnings(
        config: &LearnedAgentConfig,
        _scene: &fleet_framework::SceneContext<'_>,
    ) -> Vec<fleet_framework::ConfigError> {
        let mut warnings = Vec::new();
        let lr = config.learning_rate.get();
        if lr > 0.1 {
            let default = LearnedAgentConfig::default().learning_rate.get();
            warnings.push(fleet_framework::ConfigError::new(
                "learning_rate",
                format!(
                    "{lr} is far above what Adam trains with (1e-4 to 1e-3; the default is {default}): the \
                     networks are likely to diverge rather than learn"
                ),
            ));
        }
        if config.precision == crate::Precision::Bf16
            && crate::bf16::kernel() == crate::bf16::Bf16Kernel::Emulated
        {
            let why = if !crate::bf16::has_instruction() {
                "this CPU has no AVX512-BF16"
            } else if !crate::bf16::instruction_agrees() {
                "this CPU's VDPBF16PS does not compute what the emulation does"
            } else {
                "FLEET_BF16=emulated asks for the emulation"
            };
            let measured = crate::cpu::calibration();
            warnings.push(fleet_framework::ConfigError::new(
                "precision",
                format!(
                    "Bf16 is emulated ({why}): the same bytes as on a CPU with the instruction, its products \
                     {:.1} times as slow as F32's here (measured on a 256 × 256 × 256 product)",
                    measured.emulated_slowdown()
                ),
            ));
        }
        warnings
    }
}

impl NamedAgent for LearnedAgent {
    /// It pretrains; it estimates goal risk with a goal critic; a checkpoint holds `agent.json`
    /// beside the weights.
    fn capabilities(config: &LearnedAgentConfig) -> fleet_framework::AgentCapabilities {
        fleet_framework::AgentCapabilities {
            pretrains: true,
            goal_risk: config.goal_critic.is_some(),
            checkpoint_file: Some(checkpoint::AGENT_FILE),
        }
    }

    /// Offline demonstrations (stream `offline-demonstrations`) and, with a safety critic,
    /// constraint data (`offline-constraints`) from the environment, then pretraining unless
    /// `context.pretrain` is false; the agent's own stream is `agent`.
    fn from_config(
        config: &LearnedAgentConfig,
        context: fleet_framework::AgentContext<'_>,
    ) -> Result<Self, fleet_framework::ConfigError> {
        let mut config = config.clone();
        if config.precision == crate::Precision::Bf16
            && matches!(context.environment.spaces().action, ActionSpace::Discrete { .. })
        {
            return Err(fleet_framework::ConfigError::new(
                "precision",
                format!(
                    "{:?} is for continuous actions: the classifier of discrete actions computes in F32 only",
                    config.precision
                ),
            ));
        }
        if !context.pretrain {
            config.pretraining.policy_steps = 0;
            config.pretraining.critic_steps = 0;
        }
        let demos = context.offline.demonstrations(
            config.pretraining.demonstrations,
            &mut rng::stream(context.seed, "offline-demonstrations"),
        );
        let error = |e: PolicyError| fleet_framework::ConfigError::new("", e.to_string());
        let wanted = if config.safety_critic.is_some() { config.pretraining.constraint_data } else { 0 };
        let mut offline_rng = rng::stream(context.seed, "offline-constraints");
        let constraint_data = match config.pretraining.constraint_source {
            _ if wanted == 0 => Vec::new(),
            ConstraintSource::Environment => context.offline.constraint_data(wanted, &mut offline_rng),
            ConstraintSource::Supervisor(SourceNoise { noise }) => {
                context.offline.supervised(wanted, &mut offline_rng, noise)
            }
            ConstraintSource::Policy(SourceNoise { noise }) => {
                // The policy pretrains first; its rollouts are the critics' data.
                let critic_steps = config.pretraining.critic_steps;
                let mut first = config.clone();
                first.pretraining.critic_steps = 0;
                let mut agent = LearnedAgent::with_progress(
                    first,
                    context.environment.spaces(),
                    context.fleet.humans,
                    &demos,
                    &[],
                    rng::stream(context.seed, "agent"),
                    context.progress,
                )
                .map_err(error)?;
                agent.config.pretraining.critic_steps = critic_steps;
                let space = context.environment.spaces().action;
                let mut policy = |observations: &Batch, rng: &mut FleetRng, actions: &mut Batch| {
                    agent.act(observations, actions);
                    for i in 0..actions.rows() {
                        fleet_framework::perturb(&space, noise, rng, actions.row_mut(i));
                    }
                };
                let data = context.offline.roll_out(wanted, &mut offline_rng, &mut policy);
                agent.pretrain_critics(&data, context.progress.unwrap_or(&|_, _, _| {})).map_err(error)?;
                return Ok(agent);
            }
        };
        LearnedAgent::with_progress(
            config,
            context.environment.spaces(),
            context.fleet.humans,
            &demos,
            &constraint_data,
            rng::stream(context.seed, "agent"),
            context.progress,
        )
        .map_err(error)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;
    use fleet_framework::{NonNegative, Probability};
    use rand::Rng;

    fn small(members: usize) -> LearnedAgentConfig {
        LearnedAgentConfig {
            members,
            hidden: vec![32, 32],
            learning_rate: NonNegative::try_from(3e-3).expect("valid"),
            batch_size: 64,
            pretraining: PretrainingConfig {
                demonstrations: 1,
                policy_steps: 400,
                constraint_data: 1,
                critic_steps: 600,
                constraint_source: ConstraintSource::Environment,
            },
            ..LearnedAgentConfig::default()
        }
    }

    fn transition(s: [f32; 2], a: f32, label: bool) -> Transition {
        Transition {
            observation: s.to_vec(),
            action: vec![a],
            next_observation: s.to_vec(),
            reward: 0.0,
            constraint: label,
            success: label,
            done: true,
        }
    }

    fn quadrant(s: [f32; 2]) -> f32 {
        f32::from(u8::from(s[0] > 0.0) + 2 * u8::from(s[1] > 0.0))
    }

    #[test]
    fn pretraining_reports_each_phase_to_its_end_and_watching_changes_nothing() {
        let mut r = rng::stream(7, "data");
        let demos: Vec<Transition> = (0..200)
            .map(|_| {
                let s = [r.random_range(-1.0..1.0), r.random_range(-1.0..1.0)];
                transition(s, s[0] - s[1], false)
            })
            .collect();
        let spaces = Spaces {
            observation_dims: 2,
            image: None,
            action: ActionSpace::Continuous { low: vec![-2.0], high: vec![2.0] },
        };
        let mut config = small(2);
        config.pretraining.policy_steps = 30;
        config.pretraining.critic_steps = 20;
        let reports = std::sync::Mutex::new(Vec::new());
        let progress = |phase: &str, done: usize, total: usize| {
            reports.lock().expect("reports").push((phase.to_owned(), done, total));
        };
        let build = |progress: Option<&fleet_framework::PretrainingProgress<'_>>| {
            LearnedAgent::with_progress(
                config.clone(),
                spaces.clone(),
                1,
                &demos,
                &demos,
                rng::stream(8, "agent"),
                progress,
            )
            .expect("agent")
        };
        let mut watched = build(Some(&progress));
        let reports = reports.into_inner().expect("reports");
        assert_eq!(reports.len(), 50, "one report per step");
        assert_eq!(reports[0], ("policy".to_owned(), 1, 30));
        assert_eq!(reports[29], ("policy".to_owned(), 30, 30));
        assert_eq!(reports[49], ("critics".to_owned(), 20, 20));
        let mut unwatched = build(None);
        let mut obs = Batch::zeros(3, 2);
        obs.as_mut_slice().copy_from_slice(&[0.1, 0.2, -0.5, 0.4, 0.9, -0.3]);
        let (mut a, mut b) = (Batch::zeros(3, 1), Batch::zeros(3, 1));
        watched.act(&obs, &mut a);
        unwatched.act(&obs, &mut b);
        assert_eq!(a.as_slice(), b.as_slice(), "the same weights, bit for bit");
    }

    #[test]
    fn a_classifier_learns_discrete_actions_with_entropy_as_uncertainty_and_a_per_action_critic() {
        let mut r = rng::stream(4, "data");
        let points: Vec<[f32; 2]> =
            (0..600).map(|_| [r.random_range(-1.0..1.0), r.random_range(-1.0..1.0)]).collect();
        let demos: Vec<Transition> = points.iter().map(|&s| transition(s, quadrant(s), false)).collect();
        // Action 3 always violates, the others never.
        let constraint: Vec<Transition> =
            points.iter().enumerate().map(|(k, &s)| transition(s, (k % 4) as f32, k % 4 == 3)).collect();
        let spaces = Spaces { observation_dims: 2, image: None, action: ActionSpace::Discrete { n: 4 } };
        let mut agent = LearnedAgent::new(small(1), spaces, 1, &demos, &constraint, rng::stream(5, "agent"))
            .expect("agent");

        let test: Vec<[f32; 2]> =
            vec![[0.6, 0.6], [-0.6, 0.5], [0.5, -0.7], [-0.5, -0.5], [0.02, 0.01], [-0.01, 0.02]];
        let mut obs = Batch::zeros(test.len(), 2);
        for (i, s) in test.iter().enumerate() {
            obs.row_mut(i).copy_from_slice(s);
        }
        let mut actions = Batch::zeros(test.len(), 1);
        agent.act(&obs, &mut actions);
        for (i, s) in test.iter().enumerate().take(4) {
            assert_eq!(actions.row(i)[0], quadrant(*s), "quadrant of {s:?}");
        }
        let mut metrics = vec![RobotMetrics::default(); test.len()];
        agent.estimate(&obs, &actions, &mut metrics);
        let centre = metrics[..4].iter().map(|m| m.uncertainty).fold(0.0f32, f32::max);
        let border = metrics[4..].iter().map(|m| m.uncertainty).fold(f32::INFINITY, f32::min);
        assert!(border > centre, "entropy at the borders {border} vs quadrant centres {centre}");

        let mut violating = Batch::zeros(test.len(), 1);
        violating.as_mut_slice().fill(3.0);
        let mut safe = Batch::zeros(test.len(), 1);
        safe.as_mut_slice().fill(1.0);
        let (mut m3, mut m1) = (metrics.clone(), metrics);
        agent.estimate(&obs, &violating, &mut m3);
        agent.estimate(&obs, &safe, &mut m1);
        for (a, b) in m3.iter().zip(&m1) {
            assert!(a.risk > b.risk + 0.3, "Q_risk(s, 3) = {} vs Q_risk(s, 1) = {}", a.risk, b.risk);
        }
    }

    #[test]
    fn the_goal_critic_gives_lower_goal_risk_where_success_is_near() {
        // 1-D task: x ∈ [0, 1], success when the next state passes 0.9.
        let mut r = rng::stream(6, "data");
        let demos: Vec<Transition> = (0..800)
            .map(|_| {
                let x: f32 = r.random_range(0.0..1.0);
                let next = (x + 0.1).min(1.0);
                Transition {
                    observation: vec![x],
                    action: vec![1.0],
                    next_observation: vec![next],
                    reward: 0.0,
                    constraint: false,
                    success: next > 0.9,
                    done: next > 0.9,
                }
            })
            .collect();
        let spaces = Spaces {
            observation_dims: 1,
            image: None,
            action: ActionSpace::Continuous { low: vec![-1.0], high: vec![1.0] },
        };
        let config = LearnedAgentConfig {
            safety_critic: None,
            goal_critic: Some(CriticConfig {
                gamma: Probability::try_from(0.9).expect("p"),
                tau: Probability::try_from(0.05).expect("p"),
                positive_fraction: None,
            }),
            ..small(2)
        };
        let mut agent =
            LearnedAgent::new(config, spaces, 1, &demos, &[], rng::stream(7, "agent")).expect("agent");
        let mut obs = Batch::zeros(2, 1);
        obs.as_mut_slice().copy_from_slice(&[0.85, 0.05]);
        let mut actions = Batch::zeros(2, 1);
        agent.act(&obs, &mut actions);
        let mut metrics = vec![RobotMetrics::default(); 2];
        agent.estimate(&obs, &actions, &mut metrics);
        assert!(
            metrics[0].goal_risk + 0.2 < metrics[1].goal_risk,
            "goal risk near {} vs far {}",
            metrics[0].goal_risk,
            metrics[1].goal_risk
        );
        assert_eq!(metrics[0].risk, 0.0, "no safety critic, no risk");
    }

    #[test]
    fn an_ensemble_and_critic_in_bf16_learn_as_in_f32() {
        let mut r = rng::stream(7, "data");
        let demos: Vec<Transition> = (0..300)
            .map(|_| {
                let s = [r.random_range(-1.0..1.0), r.random_range(-1.0..1.0)];
                transition(s, 0.5 * (s[0] - s[1]), s[0] > 0.5)
            })
            .collect();
        let spaces = Spaces {
            observation_dims: 2,
            image: None,
            action: ActionSpace::Continuous { low: vec![-2.0], high: vec![2.0] },
        };
        let build = |precision: crate::Precision| {
            let config = LearnedAgentConfig { precision, ..small(3) };
            LearnedAgent::new(config, spaces.clone(), 1, &demos, &demos, rng::stream(8, "agent"))
                .expect("agent")
        };
        let (mut full, mut half) = (build(crate::Precision::F32), build(crate::Precision::Bf16));
        let (l32, l16) = (full.dataset_loss().expect("loss"), half.dataset_loss().expect("loss"));
        assert!(l32 < 0.01 && l16 < 0.01, "both fit the demonstrations: f32 {l32}, bf16 {l16}");
        let mut obs = Batch::zeros(2, 2);
        obs.as_mut_slice().copy_from_slice(&[0.9, 0.0, -0.9, 0.0]);
        let (mut a, mut b) = (Batch::zeros(2, 1), Batch::zeros(2, 1));
        full.act(&obs, &mut a);
        half.act(&obs, &mut b);
        assert_ne!(a.as_slice(), b.as_slice(), "the arithmetic differs");
        let mut metrics = vec![RobotMetrics::default(); 2];
        half.estimate(&obs, &b, &mut metrics);
        assert!(
            metrics[0].risk > metrics[1].risk + 0.3,
            "the bf16 critic learned where violations are: {metrics:?}"
        );
    }

    #[test]
    fn bad_configs_are_named() {
        let bad = |c: LearnedAgentConfig| c.check().expect_err("invalid").field;
        assert_eq!(bad(LearnedAgentConfig { members: 0, ..Default::default() }), "members");
        assert_eq!(
            bad(LearnedAgentConfig { updates_per_step: -2, ..Default::default() }),
            "updates_per_step"
        );
        assert_eq!(bad(LearnedAgentConfig { hidden: vec![64, 0], ..Default::default() }), "hidden");
        // D must hold at least the pretraining's demonstrations (1,000 by default).
        assert_eq!(
            bad(LearnedAgentConfig { dataset_capacity: Some(999), ..Default::default() }),
            "dataset_capacity"
        );
        assert!(LearnedAgentConfig { dataset_capacity: Some(1000), ..Default::default() }.check().is_ok());
    }
}
