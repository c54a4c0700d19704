//! One robot's part of a schedule: its execution warp, its offset, and where it runs low
//! confidence in global time; the leaf that the margin check and the scheduler both read.

/// One robot's execution warp ψ_E, by its gradient on the reference samples.
#[derive(Clone, Debug, PartialEq)]
pub struct Execution {
    /// ψ̇_E at each reference sample.
    pub gradients: Vec<f64>,
    /// ψ_E at the start of each sample, and |ψ_E| last.
    pub boundaries: Vec<f64>,
}

impl Execution {
    /// The execution with these gradients.
    pub fn new(gradients: Vec<f64>) -> Self {
        let mut boundaries = Vec::with_capacity(gradients.len() + 1);
        let mut t = 0.0;
        boundaries.push(t);
        for g in &gradients {
            t += g;
            boundaries.push(t);
        }
        Self { gradients, boundaries }
    }

    /// |ψ_E|, the duration in samples.
    pub fn length(&self) -> f64 {
        self.boundaries.last().copied().unwrap_or(0.0)
    }

    /// The reference sample the execution is at, `local` samples after its start.
    pub fn sample_at(&self, local: f64) -> usize {
        let k = self.boundaries.partition_point(|&b| b <= local);
        k.saturating_sub(1).min(self.gradients.len().saturating_sub(1))
    }

    /// ψ_E⁻¹(local): the reference time at `local` samples after the start.
    pub fn inverse(&self, local: f64) -> f64 {
        let k = self.sample_at(local);
        let g = self.gradients.get(k).copied().unwrap_or(1.0);
        (k as f64 + (local - self.boundaries[k]) / g).clamp(0.0, self.gradients.len() as f64)
    }
}

/// One robot of a schedule, with what it needs to answer eq. 15–17 at a global time.
#[derive(Clone, Copy, Debug)]
pub struct RobotPlan<'a> {
    /// Its execution warp.
    pub execution: &'a Execution,
    /// τ_i, its start.
    pub offset: f64,
    /// conf at each reference sample.
    pub conf: &'a [bool],
    /// ψ̇^min at each reference sample.
    pub gradient_min: &'a [f64],
    /// ψ̇^max at each reference sample.
    pub gradient_max: &'a [f64],
}

impl RobotPlan<'_> {
    /// Whether the robot is running at global time `t`.
    pub fn is_running(&self, t: f64) -> bool {
        t >= self.offset && t <= self.offset + self.execution.length()
    }

    /// t_E(t), the reference time at global time `t` (eq. 15).
    pub fn reference_time(&self, t: f64) -> f64 {
        if t < self.offset {
            0.0
        } else {
            self.execution.inverse((t - self.offset).min(self.execution.length()))
        }
    }

    /// The reference sample at global time `t`, while running.
    pub fn sample(&self, t: f64) -> Option<usize> {
        self.is_running(t).then(|| self.execution.sample_at(t - self.offset))
    }

    /// conf_i(t): the confidence at the reference time, high when not running (eq. 16).
    pub fn conf(&self, t: f64) -> bool {
        self.sample(t).is_none_or(|k| self.conf[k])
    }

    /// The robot's low-confidence regions in global time, each `[start, end)`: where its
    /// execution warp places the runs of consecutive low-confidence reference samples. A sample
    /// lasts its gradient ψ̇_E, which may be shorter than Δt_s, so a region can lie between two
    /// grid steps.
    pub fn low_regions(&self) -> Vec<(f64, f64)> {
        let b = &self.execution.boundaries;
        let mut regions = Vec::new();
        let mut start = None;
        for (k, &c) in self.conf.iter().enumerate().take(self.execution.gradients.len()) {
            match (c, start) {
                (false, None) => start = Some(k),
                (true, Some(s)) => {
                    regions.push((self.offset + b[s], self.offset + b[k]));
                    start = None;
                }
                _ => {}
            }
        }
        if let Some(s) = start {
            regions.push((self.offset + b[s], self.offset + self.execution.length()));
        }
        regions
    }

    /// ψ̇^S and ψ̇^F at global time `t` (eq. 17).
    pub fn rates(&self, t: f64) -> Rates {
        match self.sample(t) {
            Some(k) => Rates::of(self.execution.gradients[k], self.gradient_min[k], self.gradient_max[k]),
            None => Rates::IDLE,
        }
    }
}

/// How much faster (F ≥ 1) and slower (S ≤ 1) than scheduled a robot can move (eq. 17).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rates {
    /// ψ̇^S = ψ̇_E / ψ̇^max.
    pub slower: f64,
    /// ψ̇^F = ψ̇_E / ψ̇^min.
    pub faster: f64,
}

impl Rates {
    /// The rates of a scheduled gradient within the demonstrated bounds (eq. 17).
    pub fn of(scheduled: f64, min: f64, max: f64) -> Self {
        Self { slower: scheduled / max, faster: scheduled / min }
    }

    /// A robot that is not running: no adaptation.
    pub const IDLE: Rates = Rates { slower: 1.0, faster: 1.0 };
}

/// A low-confidence region of one robot in global time, `[start, end)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LowRegion {
    /// The robot.
    pub robot: usize,
    /// Where its first low-confidence sample begins.
    pub start: f64,
    /// Where its last low-confidence sample ends.
    pub end: f64,
}

/// The low-confidence regions of all `plans`, ordered by start (then by robot).
pub fn regions_of(plans: &[RobotPlan<'_>]) -> Vec<LowRegion> {
    let mut regions: Vec<LowRegion> = plans
        .iter()
        .enumerate()
        .flat_map(|(robot, p)| {
            p.low_regions().into_iter().map(move |(start, end)| LowRegion { robot, start, end })
        })
        .collect();
    regions.sort_by(|a, b| a.start.total_cmp(&b.start).then(a.robot.cmp(&b.robot)));
    regions
}
