//! The learned agent's whole state for a snapshot (`fleet_framework::snapshot`): beyond what a
//! checkpoint keeps (weights, normalizer, counters), the optimizers' moments and step counts, D
//! with its bootstrap indices, the critics' replay memories, the random stream and the last
//! loss, so that a resumed run trains exactly as the uninterrupted one.

use std::collections::HashMap;

use candle_core::{Device, Tensor};
use fleet_framework::StateError;
use fleet_framework::rng::FleetRng;
use serde::{Deserialize, Serialize};

use super::critic::Critic;
use super::{LearnedAgent, Policy};
use crate::adam::AdamState;
use crate::error::PolicyError;
use crate::memory::{Demonstrations, Transitions};
use crate::normalize::Normalizer;

/// Named tensors as shapes and values.
#[derive(Serialize, Deserialize)]
struct Tensors(Vec<(String, Vec<usize>, Vec<f32>)>);

impl Tensors {
    fn of(named: Vec<(String, Tensor)>) -> Result<Self, PolicyError> {
        let mut out = Vec::with_capacity(named.len());
        for (name, t) in named {
            out.push((name, t.dims().to_vec(), t.flatten_all()?.to_vec1::<f32>()?));
        }
        Ok(Self(out))
    }

    fn into_map(self) -> Result<HashMap<String, Tensor>, PolicyError> {
        let mut map = HashMap::with_capacity(self.0.len());
        for (name, dims, values) in self.0 {
            map.insert(name, Tensor::from_vec(values, dims, &Device::Cpu)?);
        }
        Ok(map)
    }
}

/// A critic's state; saved from references (`M = &Transitions`: the replay memory, the largest
/// part of a state, is not copied), read back owned.
#[derive(Serialize, Deserialize)]
struct CriticState<M> {
    tensors: Tensors,
    optimizer: AdamState,
    updates: u64,
    memory: M,
}

/// The agent's state, saved from references and read back owned, as [`CriticState`].
#[derive(Serialize, Deserialize)]
struct AgentState<M, D, N, R> {
    policy: Tensors,
    optimizer: AdamState,
    safety: Option<CriticState<M>>,
    goal: Option<CriticState<M>>,
    demonstrations: D,
    normalizer: N,
    rng: R,
    policy_updates: u64,
    last_loss: Option<f32>,
}

type Owned = AgentState<Transitions, Demonstrations, Normalizer, FleetRng>;

fn critic_state(c: &Critic) -> Result<CriticState<&Transitions>, PolicyError> {
    let mut named = c.net.named_tensors("net");
    named.extend(c.target.named_tensors("target"));
    Ok(CriticState {
        tensors: Tensors::of(named)?,
        optimizer: c.optimizer.state(),
        updates: c.updates,
        memory: &c.memory,
    })
}

fn restore_critic(c: &mut Critic, s: CriticState<Transitions>) -> Result<(), PolicyError> {
    let map = s.tensors.into_map()?;
    c.net.load_tensors("net", &map)?;
    c.target.load_tensors("target", &map)?;
    c.optimizer.restore(s.optimizer)?;
    c.memory.restore(s.memory)?;
    c.updates = s.updates;
    Ok(())
}

impl LearnedAgent {
    /// Encodes the whole state.
    pub(crate) fn full_state(&self) -> Result<Vec<u8>, PolicyError> {
        let policy = match &self.policy {
            Policy::Ensemble(n) => n.named_tensors("policy"),
            Policy::Classifier(n) => n.named_tensors("policy"),
        };
        let state = AgentState {
            policy: Tensors::of(policy)?,
            optimizer: self.optimizer.state(),
            safety: self.safety.as_ref().map(critic_state).transpose()?,
            goal: self.goal.as_ref().map(critic_state).transpose()?,
            demonstrations: &self.demonstrations,
            normalizer: &self.normalizer,
            rng: &self.rng,
            policy_updates: self.policy_updates,
            last_loss: self.last_loss,
        };
        Ok(fleet_framework::snapshot::encode(&state))
    }

    /// Restores what [`LearnedAgent::full_state`] wrote into an agent of the same config.
    pub(crate) fn restore_full_state(&mut self, bytes: &[u8]) -> Result<(), PolicyError> {
        let s: Owned = fleet_framework::snapshot::decode(bytes)?;
        let mismatch = |what: &str| StateError::Mismatch(format!("the saved agent has {what} than this one"));
        if s.safety.is_some() != self.safety.is_some() || s.goal.is_some() != self.goal.is_some() {
            return Err(mismatch("other critics").into());
        }
        if s.normalizer.mean.len() != self.spaces.observation_dims {
            return Err(mismatch("another number of observations").into());
        }
        let map = s.policy.into_map()?;
        match &self.policy {
            Policy::Ensemble(n) => n.load_tensors("policy", &map)?,
            Policy::Classifier(n) => n.load_tensors("policy", &map)?,
        }
        self.optimizer.restore(s.optimizer)?;
        if let (Some(c), Some(saved)) = (&mut self.safety, s.safety) {
            restore_critic(c, saved)?;
        }
        if let (Some(c), Some(saved)) = (&mut self.goal, s.goal) {
            restore_critic(c, saved)?;
        }
        self.demonstrations.restore(s.demonstrations)?;
        self.normalizer = s.normalizer;
        self.rng = s.rng;
        self.policy_updates = s.policy_updates;
        self.last_loss = s.last_loss;
        // Computed from the observations of the step being acted on; refreshed by `act`.
        self.cached_observations.clear();
        Ok(())
    }
}
