//! Replay memories: flat, row-major storage of transitions, sampled with the agent's seeded
//! generator.

use rand::Rng;

use fleet_framework::rng::FleetRng;

use crate::error::PolicyError;

/// A ring buffer of (s, a, label, s′, mask) transitions. The label and the done flag are kept as
/// one byte per transition (bits `LABEL` and `DONE`), not two `f32`s: at 100 robots over
/// 10,000 steps the memory holds about a million transitions.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Transitions {
    observation_dims: usize,
    action_dims: usize,
    capacity: usize,
    len: usize,
    next: usize,
    observations: Vec<f32>,
    actions: Vec<f32>,
    flags: Vec<u8>,
    next_observations: Vec<f32>,
    positives: usize,
}

const LABEL: u8 = 1;
const DONE: u8 = 2;

/// A sampled batch, row-major, ready to become tensors.
#[derive(Clone, Debug, Default)]
pub struct Sample {
    /// `[B, observation_dims]`.
    pub observations: Vec<f32>,
    /// `[B, action_dims]`.
    pub actions: Vec<f32>,
    /// `[B]`: c(s′) or success.
    pub labels: Vec<f32>,
    /// `[B, observation_dims]`.
    pub next_observations: Vec<f32>,
    /// `[B]`: 1 − done.
    pub masks: Vec<f32>,
    /// B.
    pub len: usize,
}

impl Transitions {
    /// Takes over a saved memory of the same dimensions and capacity (for a snapshot).
    pub fn restore(&mut self, saved: Transitions) -> Result<(), PolicyError> {
        let shape = |t: &Transitions| (t.observation_dims, t.action_dims, t.capacity);
        if shape(&saved) != shape(self) {
            return Err(PolicyError::Checkpoint(format!(
                "the saved replay memory holds (observations, actions, capacity) {:?}, this one {:?}",
                shape(&saved),
                shape(self)
            )));
        }
        *self = saved;
        Ok(())
    }

    /// An empty memory holding at most `capacity` transitions (the oldest are overwritten).
    pub fn new(observation_dims: usize, action_dims: usize, capacity: usize) -> Self {
        Self {
            observation_dims,
            action_dims,
            capacity: capacity.max(1),
            len: 0,
            next: 0,
            observations: Vec::new(),
            actions: Vec::new(),
            flags: Vec::new(),
            next_observations: Vec::new(),
            positives: 0,
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Stored transitions with a positive label.
    pub fn positives(&self) -> usize {
        self.positives
    }

    /// Adds one transition.
    pub fn push(&mut self, observation: &[f32], action: &[f32], label: bool, next: &[f32], done: bool) {
        let (o, a) = (self.observation_dims, self.action_dims);
        let flags = if label { LABEL } else { 0 } | if done { DONE } else { 0 };
        if self.len < self.capacity {
            self.observations.extend_from_slice(observation);
            self.actions.extend_from_slice(action);
            self.flags.push(flags);
            self.next_observations.extend_from_slice(next);
            self.len += 1;
        } else {
            let k = self.next;
            if self.flags[k] & LABEL != 0 {
                self.positives -= 1;
            }
            self.observations[k * o..(k + 1) * o].copy_from_slice(observation);
            self.actions[k * a..(k + 1) * a].copy_from_slice(action);
            self.flags[k] = flags;
            self.next_observations[k * o..(k + 1) * o].copy_from_slice(next);
        }
        if label {
            self.positives += 1;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// Draws `batch` transitions uniformly with replacement; with `positive_fraction`, that share
    /// of the batch is drawn from the positive transitions (when there are any).
    pub fn sample(&self, batch: usize, positive_fraction: Option<f64>, rng: &mut FleetRng, out: &mut Sample) {
        out.observations.clear();
        out.actions.clear();
        out.labels.clear();
        out.next_observations.clear();
        out.masks.clear();
        out.len = 0;
        if self.len == 0 {
            return;
        }
        let positives = match positive_fraction {
            Some(f) if self.positives > 0 => ((batch as f64) * f).round() as usize,
            _ => 0,
        };
        for k in 0..batch {
            let i = if k < positives { self.random_positive(rng) } else { rng.random_range(0..self.len) };
            self.copy_row(i, out);
        }
    }

    fn random_positive(&self, rng: &mut FleetRng) -> usize {
        // Rejection sampling: fine while positives are not vanishingly rare; otherwise scan.
        for _ in 0..64 {
            let i = rng.random_range(0..self.len);
            if self.flags[i] & LABEL != 0 {
                return i;
            }
        }
        let k = rng.random_range(0..self.positives);
        self.flags.iter().enumerate().filter(|(_, f)| **f & LABEL != 0).nth(k).map_or(0, |(i, _)| i)
    }

    fn copy_row(&self, i: usize, out: &mut Sample) {
        let (o, a) = (self.observation_dims, self.action_dims);
        out.observations.extend_from_slice(&self.observations[i * o..(i + 1) * o]);
        out.actions.extend_from_slice(&self.actions[i * a..(i + 1) * a]);
        let flags = self.flags[i];
        out.labels.push(if flags & LABEL != 0 { 1.0 } else { 0.0 });
        out.next_observations.extend_from_slice(&self.next_observations[i * o..(i + 1) * o]);
        out.masks.push(if flags & DONE != 0 { 0.0 } else { 1.0 });
        out.len += 1;
    }
}

/// The human dataset D of (s, π_H(s)) pairs, and the K bootstrap buffers of the ensemble, which
/// hold indices into D.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Demonstrations {
    observation_dims: usize,
    action_dims: usize,
    observations: Vec<f32>,
    actions: Vec<f32>,
    bootstraps: Vec<Vec<u32>>,
    /// The most pairs D keeps (`None`: all of them). The scene's, so not part of a saved state.
    #[serde(skip)]
    capacity: Option<usize>,
}

impl Demonstrations {
    /// Takes over a saved D of the same dimensions and ensemble size (for a snapshot).
    pub fn restore(&mut self, saved: Demonstrations) -> Result<(), PolicyError> {
        let shape = |d: &Demonstrations| (d.observation_dims, d.action_dims, d.bootstraps.len());
        if shape(&saved) != shape(self) {
            return Err(PolicyError::Checkpoint(format!(
                "the saved D holds (observations, actions, members) {:?}, this one {:?}",
                shape(&saved),
                shape(self)
            )));
        }
        let capacity = self.capacity;
        *self = Demonstrations { capacity, ..saved };
        Ok(())
    }

    /// An empty D for `members` bootstrap buffers, keeping all pairs it is given.
    pub fn new(observation_dims: usize, action_dims: usize, members: usize) -> Self {
        Self {
            observation_dims,
            action_dims,
            observations: Vec::new(),
            actions: Vec::new(),
            bootstraps: vec![Vec::new(); members],
            capacity: None,
        }
    }

    /// D bounded to `capacity` pairs (`None`: unbounded): once full, each new pair replaces one
    /// drawn uniformly at random, so a pair stays with probability (1 − 1/capacity) per newer
    /// pair (about e⁻¹ after `capacity` of them): D holds mostly recent pairs and a tail of older
    /// ones, and its memory stays flat however long the run.
    pub fn with_capacity(self, capacity: Option<usize>) -> Self {
        Self { capacity: capacity.map(|c| c.max(1)), ..self }
    }

    /// |D|.
    pub fn len(&self) -> usize {
        self.actions.len() / self.action_dims.max(1)
    }

    /// Whether D is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of entries in member `k`'s bootstrap buffer.
    pub fn bootstrap_len(&self, k: usize) -> usize {
        self.bootstraps[k].len()
    }

    /// Adds offline pairs and fills each member's buffer with |D| draws with replacement.
    pub fn pretrain_fill(
        &mut self,
        pairs: impl IntoIterator<Item = (Vec<f32>, Vec<f32>)>,
        rng: &mut FleetRng,
    ) {
        for (o, a) in pairs {
            self.observations.extend_from_slice(&o);
            self.actions.extend_from_slice(&a);
        }
        let n = self.len();
        for buffer in &mut self.bootstraps {
            buffer.clear();
            buffer.extend((0..n).map(|_| rng.random_range(0..n) as u32));
        }
    }

    /// Adds one human pair; every member's buffer gets one uniform draw from D. A full D (its
    /// capacity reached) overwrites a uniformly drawn pair instead, and the buffers, whose draws
    /// of that pair now stand for the new one, stay as they are.
    pub fn push(&mut self, observation: &[f32], action: &[f32], rng: &mut FleetRng) {
        if let Some(capacity) = self.capacity
            && self.len() >= capacity
        {
            let k = rng.random_range(0..self.len());
            let (o, a) = (self.observation_dims, self.action_dims);
            self.observations[k * o..(k + 1) * o].copy_from_slice(observation);
            self.actions[k * a..(k + 1) * a].copy_from_slice(action);
            return;
        }
        self.observations.extend_from_slice(observation);
        self.actions.extend_from_slice(action);
        let n = self.len();
        for buffer in &mut self.bootstraps {
            buffer.push(rng.random_range(0..n) as u32);
        }
    }

    /// Pair `i` of D.
    pub fn pair(&self, i: usize) -> (&[f32], &[f32]) {
        let (o, a) = (self.observation_dims, self.action_dims);
        (&self.observations[i * o..(i + 1) * o], &self.actions[i * a..(i + 1) * a])
    }

    /// `batch` pairs for each member from its own buffer, stacked `[K, B, ·]`.
    pub fn sample_members(
        &self,
        batch: usize,
        rng: &mut FleetRng,
        observations: &mut Vec<f32>,
        actions: &mut Vec<f32>,
    ) {
        let mut indices = Vec::with_capacity(batch * self.bootstraps.len());
        for b in &self.bootstraps {
            indices.extend((0..batch).map(|_| b[rng.random_range(0..b.len())] as usize));
        }
        self.gather(indices, observations, actions);
    }

    fn gather(
        &self,
        indices: impl IntoIterator<Item = usize>,
        observations: &mut Vec<f32>,
        actions: &mut Vec<f32>,
    ) {
        observations.clear();
        actions.clear();
        for i in indices {
            let (o, a) = self.pair(i);
            observations.extend_from_slice(o);
            actions.extend_from_slice(a);
        }
    }

    /// `batch` pairs drawn uniformly from D.
    pub fn sample(
        &self,
        batch: usize,
        rng: &mut FleetRng,
        observations: &mut Vec<f32>,
        actions: &mut Vec<f32>,
    ) {
        let n = self.len();
        let indices: Vec<usize> = (0..batch).map(|_| rng.random_range(0..n)).collect();
        self.gather(indices, observations, actions);
    }

    /// All observations of D, row-major.
    pub fn observations(&self) -> &[f32] {
        &self.observations
    }

    /// All actions of D, row-major.
    pub fn actions(&self) -> &[f32] {
        &self.actions
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fleet_framework::rng;

    #[test]
    fn a_full_ring_overwrites_the_oldest_and_keeps_positive_counts() {
        let mut m = Transitions::new(1, 1, 3);
        for k in 0..5 {
            m.push(&[k as f32], &[0.0], k % 2 == 0, &[k as f32 + 1.0], false);
        }
        assert_eq!((m.len(), m.positives()), (3, 2));
        let mut s = Sample::default();
        m.sample(200, None, &mut rng::stream(1, "t"), &mut s);
        assert!(s.observations.iter().all(|o| (2.0..=4.0).contains(o)), "only the newest three remain");
        m.sample(100, Some(1.0), &mut rng::stream(1, "t"), &mut s);
        assert!(s.labels.iter().all(|l| *l == 1.0));
    }

    #[test]
    fn every_row_of_a_sample_keeps_its_own_label_and_mask() {
        // Observation k: labelled when k % 3 == 0, done when k % 2 == 0.
        let mut m = Transitions::new(1, 1, 12);
        for k in 0..12 {
            m.push(&[k as f32], &[-(k as f32)], k % 3 == 0, &[k as f32 + 0.5], k % 2 == 0);
        }
        let mut s = Sample::default();
        m.sample(300, None, &mut rng::stream(2, "t"), &mut s);
        let mut seen = std::collections::BTreeSet::new();
        for r in 0..s.len {
            let k = s.observations[r] as usize;
            seen.insert(k);
            assert_eq!(s.actions[r], -(k as f32));
            assert_eq!(s.next_observations[r], k as f32 + 0.5);
            assert_eq!(s.labels[r], if k.is_multiple_of(3) { 1.0 } else { 0.0 }, "label of {k}");
            assert_eq!(s.masks[r], if k.is_multiple_of(2) { 0.0 } else { 1.0 }, "mask of {k}");
        }
        assert_eq!(seen.len(), 12, "300 draws reach every stored row");
    }

    #[test]
    fn bootstraps_draw_from_d_with_replacement() {
        let mut d = Demonstrations::new(1, 1, 4);
        let mut r = rng::stream(3, "t");
        d.pretrain_fill((0..50).map(|i| (vec![i as f32], vec![0.0])), &mut r);
        assert!((0..4).all(|k| d.bootstrap_len(k) == 50));
        let distinct: std::collections::BTreeSet<u32> = d.bootstraps[0].iter().copied().collect();
        assert!(
            distinct.len() < 50 && distinct.len() > 20,
            "a bootstrap repeats some pairs: {}",
            distinct.len()
        );
        assert_ne!(d.bootstraps[0], d.bootstraps[1]);
        d.push(&[99.0], &[1.0], &mut r);
        assert_eq!((d.len(), d.bootstrap_len(2)), (51, 51));
    }

    #[test]
    fn a_bounded_d_stays_at_its_capacity_and_keeps_a_sample_of_old_and_new_pairs() {
        let mut d = Demonstrations::new(1, 1, 3).with_capacity(Some(100));
        let mut r = rng::stream(4, "t");
        d.pretrain_fill((0..60).map(|i| (vec![i as f32], vec![i as f32])), &mut r);
        for i in 60..10_000 {
            d.push(&[i as f32], &[i as f32], &mut r);
        }
        assert_eq!(d.len(), 100);
        assert!((0..3).all(|k| d.bootstrap_len(k) == 100 && d.bootstraps[k].iter().all(|&j| j < 100)));
        // Each pair is whole (its action the observation's twin) and distinct.
        let kept: std::collections::BTreeSet<u32> = (0..100)
            .map(|i| {
                let (o, a) = d.pair(i);
                assert_eq!(o, a);
                o[0] as u32
            })
            .collect();
        assert_eq!(kept.len(), 100);
        // Mostly recent pairs, and some older than the last 100 (a pair survives each later push
        // with probability 0.99).
        assert!(kept.contains(&9_999), "the newest pair is in D");
        assert!(kept.iter().filter(|&&k| k < 9_800).count() >= 3, "{kept:?}");
        // The capacity is the scene's: a restored D keeps this one's.
        let mut other = Demonstrations::new(1, 1, 3).with_capacity(Some(100));
        other.restore(d.clone()).expect("same shape");
        other.push(&[-1.0], &[-1.0], &mut r);
        assert_eq!(other.len(), 100);
    }
}
