//! Coordinated shared autonomy: one operator corrects two robots that are scheduled so that only
//! one of them may need a correction at a time (Hagenow et al., "Coordinated Multi-Robot Shared
//! Autonomy Based on Scheduling and Demonstrations").
//!
//! The method, and where each equation lives:
//!
//! | Paper | What | Here |
//! |---|---|---|
//! | eq. 1, §III | demonstrations of the sanding task | [`demonstrations::demonstrations`] |
//! | eq. 2–3 | monotonic time warps, weighted loss | [`warping::dtw_path`], [`warping::weighted_loss`], [`warping::align`] |
//! | §II-B1 | mean behaviour μ̂(t) | [`warping::TaskModel::learn`] |
//! | eq. 4–5 | augmented state, mean warp gradient | [`warping::TaskModel::augmented_mean`] |
//! | eq. 6 | demonstration variance σ²_D(t) | [`warping::TaskModel::variance`] |
//! | eq. 7 | bounded PCA correction, final command | [`warping::CorrectionDirection`], [`warping::TaskModel::command`] |
//! | eq. 9 | Beta posterior | [`confidence::posterior`] |
//! | eq. 10–11 | Beta prior from the variance | [`confidence::beta_prior`], [`confidence::prior_moments`] |
//! | eq. 12 | conf(t) from the Beta CDF (statrs) | [`confidence::is_confident`] |
//! | eq. 13 | T_total | [`schedule::Schedule::total_time`] |
//! | eq. 14 | ψ̇^min, ψ̇^max | [`warping::TaskModel::gradient_min`], [`warping::TaskModel::gradient_max`] |
//! | eq. 15–16 | global time, conf_i(t) | [`schedule::RobotPlan::reference_time`], [`schedule::RobotPlan::conf`] |
//! | eq. 17 | ψ̇^F, ψ̇^S | [`margins::Rates::of`] |
//! | eq. 18 | response of the other robot | [`margins::response`] |
//! | Alg. 1 | both robots high confidence | [`margins::high_confidence`] |
//! | Alg. 2 | SUFFICIENT_MARGINS, CHECK_MARGIN | [`margins::sufficient_margins`], [`margins::check_margin`] |
//! | eq. 19–20, §II-C | constraints, anytime sampling, fall-backs | [`schedule::Schedule::is_feasible`], [`schedule::optimize`] |
//! | eq. 21 | append executions and corrections | [`confidence::Observations::record`], [`warping::TaskModel::append_execution`] |
//! | §III | the simulated study | [`study::run_trial`], [`execution::execute_pair`] |
//!
//! Time is counted in samples of the reference demonstration's sample period Δt_s.
//!
//! In the ECS ([`ticks`]), robots and operators are entities with components (progress along
//! the execution, low confidence, the robot an operator is at); the task model, the
//! observations, the confidence and the schedule are resources; each `app.update()` is one
//! control tick of Δt_s, in the sets of [`CorrectiveSystems`]. Corrections are [`Correction`]
//! messages, from the simulated operator of the paper's study, the [`adversary`], or from
//! outside (a person, a real robot's interface); [`ScheduleChosen`] and [`RoundFinished`] tell
//! others what happened. The sampler is a [`sampler::ScheduleSampler`], a part of kind
//! [`sampler::Samplers`] that a scene chooses from the framework's registry like an environment
//! (the paper's `"anytime"` sampler, `"sequencing"`, `"serial"`, or a user's own). The numerical core is plain functions the systems call; [`study::run_trial`]
//! drives the ticks and [`study::run_trial_batch`] is the paper's loop without the ECS, the
//! reference the plugin is tested against.
//!
//! Interpretation choices:
//! - Eq. 21 moves the mean behaviour μ̂ with every execution; the warp statistics (eq. 5, 14)
//!   and the prior's variance stay those of the demonstrations, so a schedule that was feasible
//!   stays feasible as high-confidence samples only grow (§II-C).
//! - Corrections are observed only where the robot was low confidence (the operator watches
//!   nothing else), so a high-confidence sample never turns low again.
//! - The robots' times t_i are continuous (a correction moves a robot by a fraction of Δt_s),
//!   so the low-confidence regions of eq. 19 and Algorithm 2 are taken in continuous global
//!   time, from the execution warps ([`schedule::regions_of`]): a region begins where its first
//!   low-confidence sample begins and ends where its last one ends. Sampled on the grid t_n, a
//!   low sample with ψ̇_E < 1 can lie between two grid steps, and an execution that passes
//!   through it while the other robot is low overlaps although eq. 20 and SUFFICIENT_MARGINS
//!   saw nothing. T_p and T_c of CHECK_MARGIN are those exact bounds, and "max(conf) = 1" of
//!   eq. 20 is required at every global time, which implies it on the grid.
//! - In Algorithm 2 a low-confidence region also ends and the next starts where the low robot
//!   changes without a gap (adjacent regions are adjacent in the order of their starts); a
//!   region that ends before both robots run needs no margin (the second robot's start shifts
//!   with the first robot's deviation).
//!
//! More robots and operators ([`coordination`]): the paper's real-time strategy and
//! Algorithm 2 are for two robots and one operator ([`coordination::Coordination::Paired`]).
//! For any N robots and M ≤ N operators, with a switching time between robots,
//! [`coordination::Coordination::Clock`] lets every high-confidence robot track a common clock;
//! deviations then depend on each robot's own corrections only, so a per-robot worst-case reach
//! is sound for the fleet and a roster of operators over the robots' low-confidence windows is
//! the proof of feasibility (the module doc says why pairwise worst cases do not compose).

pub mod adversary;
pub mod confidence;
pub mod coordination;
pub mod demonstrations;
pub mod driver;
pub mod execution;
pub mod margins;
pub mod paint;
pub mod plan;
pub mod protocol;
pub mod sampler;
pub mod schedule;
pub mod session;
pub mod study;
pub mod ticks;
pub mod view;
pub mod warping;

pub use execution::OperatorModel;
pub use ticks::{
    ActiveSchedule, Attending, ConfidenceState, Correction, CorrectivePlugin, CorrectiveSystems, Corrector,
    CorrectorInUse, CurrentWorkpiece, ExecutionRecord, ExternalInput, Operator, PairLog, Progress, Round,
    RoundFinished, ScheduleChosen, ScheduledRobot, TickLog, TickRow,
};

/// Why a corrective-autonomy configuration was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CorrectiveError {
    /// A value is out of its range: the field, relative to its configuration, and what is wrong.
    #[error("{0}")]
    Invalid(#[from] fleet_framework::ConfigError),
}

impl CorrectiveError {
    pub(crate) fn invalid(field: &str, message: &str) -> Self {
        Self::Invalid(fleet_framework::ConfigError::new(field, message))
    }

    /// The same error seen from the configuration that holds this one at `parent`.
    pub fn within(self, parent: &str) -> Self {
        let Self::Invalid(e) = self;
        Self::Invalid(e.within(parent))
    }
}
