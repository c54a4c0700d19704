//! Checkpoints: the weights as safetensors (`policy.safetensors`, `critics.safetensors`) and
//! the normalizer and counters as `agent.json`.

use std::path::Path;

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use super::{LearnedAgent, Policy};
use crate::error::PolicyError;
use crate::normalize::Normalizer;

/// The file a checkpoint directory holds beside the weights: the config and counters.
pub(crate) const AGENT_FILE: &str = "agent.json";

impl LearnedAgent {
    /// Writes the weights (`policy.safetensors`, `critics.safetensors`) and `agent.json`.
    pub fn save_to(&self, dir: &Path) -> Result<(), PolicyError> {
        std::fs::create_dir_all(dir)
            .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", dir.display())))?;
        let policy = match &self.policy {
            Policy::Ensemble(n) => n.named_tensors("ensemble"),
            Policy::Classifier(n) => n.named_tensors("classifier"),
        };
        save_tensors(policy, &dir.join("policy.safetensors"))?;
        let mut critics = Vec::new();
        for (name, c) in [("safety", &self.safety), ("goal", &self.goal)] {
            if let Some(c) = c {
                critics.extend(c.net.named_tensors(&format!("{name}.net")));
                critics.extend(c.target.named_tensors(&format!("{name}.target")));
            }
        }
        save_tensors(critics, &dir.join("critics.safetensors"))?;
        let state = AgentState {
            normalizer: self.normalizer.clone(),
            policy_updates: self.policy_updates,
            safety_updates: self.safety.as_ref().map_or(0, |c| c.updates),
            goal_updates: self.goal.as_ref().map_or(0, |c| c.updates),
            dataset: self.demonstrations.len(),
            model: Some(self.model()),
        };
        let json =
            serde_json::to_string_pretty(&state).map_err(|e| PolicyError::Checkpoint(e.to_string()))?;
        std::fs::write(dir.join(AGENT_FILE), json)
            .map_err(|e| PolicyError::Checkpoint(format!("agent.json: {e}")))
    }

    /// Restores weights, normalizer and counters from a [`LearnedAgent::save_to`] directory.
    pub fn load_from(&mut self, dir: &Path) -> Result<(), PolicyError> {
        // What the checkpoint was made for, before any tensor: a checkpoint of another
        // environment or network says so rather than failing on a tensor's shape.
        let text = std::fs::read_to_string(dir.join(AGENT_FILE))
            .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", dir.join(AGENT_FILE).display())))?;
        let state: AgentState =
            serde_json::from_str(&text).map_err(|e| PolicyError::Checkpoint(format!("agent.json: {e}")))?;
        let model = self.model();
        if let Some(saved) = &state.model
            && *saved != model
        {
            return Err(PolicyError::Checkpoint(format!(
                "{} was made for another environment or network: it holds a model of {saved}; the \
                 scene's agent is a model of {model}",
                dir.display()
            )));
        }
        let read = |name: &str| {
            candle_core::safetensors::load(dir.join(name), &Device::Cpu)
                .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", dir.join(name).display())))
        };
        let policy = read("policy.safetensors")?;
        match &self.policy {
            Policy::Ensemble(n) => n.load_tensors("ensemble", &policy)?,
            Policy::Classifier(n) => n.load_tensors("classifier", &policy)?,
        }
        let critics = read("critics.safetensors")?;
        for (name, c) in [("safety", &self.safety), ("goal", &self.goal)] {
            if let Some(c) = c {
                c.net.load_tensors(&format!("{name}.net"), &critics)?;
                c.target.load_tensors(&format!("{name}.target"), &critics)?;
            }
        }
        if state.normalizer.mean.len() != self.spaces.observation_dims {
            return Err(PolicyError::Checkpoint(
                "agent.json: the normalizer does not fit the observations".into(),
            ));
        }
        self.normalizer = state.normalizer;
        self.policy_updates = state.policy_updates;
        if let Some(c) = &mut self.safety {
            c.updates = state.safety_updates;
        }
        if let Some(c) = &mut self.goal {
            c.updates = state.goal_updates;
        }
        Ok(())
    }
}

#[derive(Serialize, Deserialize)]
struct AgentState {
    normalizer: Normalizer,
    policy_updates: u64,
    safety_updates: u64,
    goal_updates: u64,
    dataset: usize,
    /// What the weights fit (absent in checkpoints written before it was recorded).
    #[serde(default)]
    model: Option<Model>,
}

/// The shape of a learned agent's model: what its checkpoint's tensors fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Model {
    observations: usize,
    actions: String,
    policy: String,
    critics: Vec<String>,
}

impl std::fmt::Display for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} observations and {} ({}", self.observations, self.actions, self.policy)?;
        if !self.critics.is_empty() {
            write!(f, "; {} critic", self.critics.join(" and "))?;
        }
        write!(f, ")")
    }
}

impl LearnedAgent {
    fn model(&self) -> Model {
        let actions = match &self.spaces.action {
            fleet_framework::ActionSpace::Continuous { low, .. } => {
                format!("{} continuous actions", low.len())
            }
            fleet_framework::ActionSpace::Discrete { n } => format!("{n} discrete actions"),
        };
        let policy = match &self.policy {
            Policy::Ensemble(_) => {
                format!("an ensemble of {} networks of widths {:?}", self.config.members, self.config.hidden)
            }
            Policy::Classifier(_) => format!("a classifier of widths {:?}", self.config.hidden),
        };
        let critics = [("safety", self.safety.is_some()), ("goal", self.goal.is_some())]
            .into_iter()
            .filter(|(_, present)| *present)
            .map(|(name, _)| name.to_owned())
            .collect();
        Model { observations: self.spaces.observation_dims, actions, policy, critics }
    }
}

fn save_tensors(tensors: Vec<(String, Tensor)>, path: &Path) -> Result<(), PolicyError> {
    let map: std::collections::HashMap<String, Tensor> = tensors.into_iter().collect();
    candle_core::safetensors::save(&map, path)
        .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", path.display())))
}
