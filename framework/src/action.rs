//! The action space an environment declares: what an action is, and how one is kept inside it.
//! The environments, the learners and the signals' measure of disagreement all read it.

/// The action space of an environment.
#[derive(Clone, Debug, PartialEq)]
pub enum ActionSpace {
    /// A box: one `[low, high]` interval per action dimension.
    Continuous {
        /// Lower bounds, per dimension.
        low: Vec<f32>,
        /// Upper bounds, per dimension.
        high: Vec<f32>,
    },
    /// `n` discrete actions, encoded as one value (the action index) in a one-column batch.
    Discrete {
        /// Number of actions.
        n: usize,
    },
}

impl ActionSpace {
    /// Columns an action takes in a batch.
    pub fn dims(&self) -> usize {
        match self {
            ActionSpace::Continuous { low, .. } => low.len(),
            ActionSpace::Discrete { .. } => 1,
        }
    }

    /// Clamps an action into the space (continuous), or to a valid index (discrete).
    pub fn clip(&self, action: &mut [f32]) {
        match self {
            ActionSpace::Continuous { low, high } => {
                for ((a, lo), hi) in action.iter_mut().zip(low).zip(high) {
                    *a = if a.is_nan() { 0.0 } else { a.clamp(*lo, *hi) };
                }
            }
            ActionSpace::Discrete { n } => {
                for a in action.iter_mut() {
                    *a = if a.is_nan() { 0.0 } else { a.round().clamp(0.0, (*n - 1) as f32) };
                }
            }
        }
    }
}
