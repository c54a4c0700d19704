//! The safety and goal critics: twin Q networks with sigmoid outputs trained by TD targets
//! from their own target copies, the risk critic pessimistic (the max of the twins), the goal
//! critic the min.

use candle_core::{DType, Tensor};

use fleet_framework::prelude::*;
use fleet_framework::{Probability, rng::FleetRng};

use super::config::{CriticConfig, LearnedAgentConfig};
use super::{LearnedAgent, tensor};
use crate::adam::Adam;
use crate::error::PolicyError;
use crate::memory::{Sample, Transitions};
use crate::mlp::{BatchedMlp, Gradients, Head, Trace};

/// Which value a critic estimates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum CriticKind {
    /// P(constraint violation): labels c(s′), the max of the twins (pessimistic about safety).
    Risk,
    /// P(reaching the goal): success labels, the min of the twins.
    Goal,
}

/// Twin Q networks with sigmoid outputs and their target copies.
pub(super) struct Critic {
    pub(super) kind: CriticKind,
    pub(super) net: BatchedMlp,
    pub(super) target: BatchedMlp,
    pub(super) optimizer: Adam,
    pub(super) gamma: f64,
    pub(super) tau: f64,
    pub(super) positive_fraction: Option<f64>,
    pub(super) memory: Transitions,
    pub(super) updates: u64,
    pub(super) sample: Sample,
    /// The update's forward pass and gradients, kept between updates for their buffers.
    pub(super) trace: Trace,
    pub(super) grads: Gradients,
}

impl Critic {
    /// Twin networks for `spaces` with the agent's hidden sizes and learning rate; the target a
    /// copy of the net.
    pub(super) fn new(
        c: &CriticConfig,
        kind: CriticKind,
        config: &LearnedAgentConfig,
        spaces: &Spaces,
        rng: &mut FleetRng,
    ) -> Result<Self, PolicyError> {
        let o = spaces.observation_dims;
        let a_dims = spaces.action.dims();
        let (input, out) = match &spaces.action {
            ActionSpace::Continuous { low, .. } => (o + low.len(), 1),
            ActionSpace::Discrete { n } => (o, *n),
        };
        let mut sizes = vec![input];
        sizes.extend(&config.hidden);
        sizes.push(out);
        let net = BatchedMlp::new(2, &sizes, Head::Sigmoid, rng)?.with_precision(config.precision);
        let target = BatchedMlp::new(2, &sizes, Head::Sigmoid, rng)?.with_precision(config.precision);
        target.copy_from(&net)?;
        Ok(Self {
            kind,
            optimizer: Adam::new(net.vars(), config.learning_rate.get()),
            net,
            target,
            gamma: c.gamma.get(),
            tau: c.tau.get(),
            positive_fraction: c.positive_fraction.map(Probability::get),
            memory: Transitions::new(o, a_dims, config.replay_capacity),
            updates: 0,
            sample: Sample::default(),
            trace: Trace::default(),
            grads: Gradients::default(),
        })
    }
}

/// Action indices as `[1, B, n]` one-hot rows, to pick (and route gradients to) the taken
/// action's Q-value out of a discrete critic's `[2, B, n]` outputs.
fn one_hot_actions(indices: &[f32], n: usize) -> Result<Tensor, PolicyError> {
    let mut data = vec![0.0f32; indices.len() * n];
    for (row, &a) in indices.iter().enumerate() {
        data[row * n + (a.round().max(0.0) as usize).min(n - 1)] = 1.0;
    }
    tensor(data, (1, indices.len(), n))
}

impl LearnedAgent {
    /// One update of each critic that has data.
    pub(super) fn critic_steps(&mut self) -> Result<bool, PolicyError> {
        let mut any = false;
        for which in [CriticKind::Risk, CriticKind::Goal] {
            let Some(mut critic) = (match which {
                CriticKind::Risk => self.safety.take(),
                CriticKind::Goal => self.goal.take(),
            }) else {
                continue;
            };
            let result = self.critic_step(&mut critic);
            match which {
                CriticKind::Risk => self.safety = Some(critic),
                CriticKind::Goal => self.goal = Some(critic),
            }
            any |= result?;
        }
        Ok(any)
    }

    fn critic_step(&mut self, critic: &mut Critic) -> Result<bool, PolicyError> {
        if critic.memory.is_empty() {
            return Ok(false);
        }
        let batch = self.config.batch_size.min(critic.memory.len());
        let mut sample = std::mem::take(&mut critic.sample);
        critic.memory.sample(batch, critic.positive_fraction, &mut self.rng, &mut sample);
        let o = self.spaces.observation_dims;
        let mut s = Vec::new();
        self.normalizer.apply(&sample.observations, &mut s);
        let mut s2 = Vec::new();
        self.normalizer.apply(&sample.next_observations, &mut s2);
        let s = tensor(s, (batch, o))?;
        let s2 = tensor(s2, (batch, o))?;
        let a = tensor(self.normalize_actions(&sample.actions), (batch, self.spaces.action.dims()))?;
        let labels = tensor(sample.labels.clone(), (batch, 1))?;
        let masks = tensor(sample.masks.clone(), (batch, 1))?;
        let next_action = self.policy_actions(&s2)?.detach();
        let next_q = self.q_values(&critic.target, &s2, &next_action)?; // [2, B, 1]
        let next_q = match critic.kind {
            CriticKind::Risk => next_q.max(0)?,
            CriticKind::Goal => next_q.min(0)?,
        };
        let target = (labels + (masks * critic.gamma)?.mul(&next_q)?)?.detach();
        // Loss: the sum over both twins of their mean squared error, i.e. 2 · the mean over
        // [2, B, 1]; its gradient 4·(Q − target)/(2B) enters the written-out backward pass at
        // the taken action's output.
        let (output, taken) = match &self.spaces.action {
            ActionSpace::Continuous { .. } => {
                (critic.net.forward_trace_into(&Tensor::cat(&[&s, &a], 1)?, &mut critic.trace)?, None)
            }
            ActionSpace::Discrete { n } => {
                let one_hot = one_hot_actions(&sample.actions, *n)?;
                (critic.net.forward_trace_into(&s, &mut critic.trace)?, Some(one_hot))
            }
        };
        let q = match &taken {
            None => output,
            Some(one_hot) => output.broadcast_mul(one_hot)?.sum_keepdim(2)?,
        };
        let diff = q.broadcast_sub(&target.unsqueeze(0)?)?;
        let d_q = (&diff * (4.0 / diff.elem_count() as f64))?;
        let d_output = match &taken {
            None => d_q,
            Some(one_hot) => one_hot.broadcast_mul(&d_q)?,
        };
        critic.net.backward_into(&critic.trace, &d_output, &mut critic.grads)?;
        critic.optimizer.step_with(critic.grads.values())?;
        self.work.critic_inference += self.policy_forward_flops(batch) + critic.target.forward_flops(batch);
        self.work.critic_forward += critic.net.forward_flops(batch);
        self.work.critic_backward += critic.net.backward_flops(batch);
        self.work.optimizer_parameters += critic.optimizer.parameters();
        critic.target.soft_update(&critic.net, critic.tau)?;
        critic.updates += 1;
        critic.sample = sample;
        Ok(true)
    }

    /// Floating-point operations of the products of one inference of the policy on `batch` rows.
    fn policy_forward_flops(&self, batch: usize) -> u64 {
        match &self.policy {
            super::Policy::Ensemble(net) => net.forward_flops(batch),
            super::Policy::Classifier(net) => net.forward_flops(batch),
        }
    }

    /// Both twins' Q(s, a), `[2, B, 1]`.
    fn q_values(&self, net: &BatchedMlp, s: &Tensor, a: &Tensor) -> Result<Tensor, PolicyError> {
        Ok(match &self.spaces.action {
            ActionSpace::Continuous { .. } => net.infer(&Tensor::cat(&[s, a], 1)?)?,
            ActionSpace::Discrete { .. } => {
                let q = net.infer(s)?; // [2, B, n]
                let (_, b, _) = q.dims3()?;
                let idx =
                    a.to_dtype(DType::U32)?.reshape((1, b, 1))?.broadcast_as((2, b, 1))?.contiguous()?;
                q.gather(&idx, 2)?
            }
        })
    }

    /// The critic's value of (s, a) for every robot: max (risk) or min (goal) of the twins.
    pub(super) fn critic_value(
        &self,
        critic: &Critic,
        s: &Tensor,
        a: &Tensor,
    ) -> Result<Vec<f32>, PolicyError> {
        let q = self.q_values(&critic.net, s, a)?;
        let v = match critic.kind {
            CriticKind::Risk => q.max(0)?,
            CriticKind::Goal => q.min(0)?,
        };
        Ok(v.flatten_all()?.to_vec1::<f32>()?)
    }
}
