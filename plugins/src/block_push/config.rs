//! The scene configuration of [`BlockPush`](super::BlockPush): its layout, observation, task
//! and supervisor, and their checks.

use fleet_framework::{ConfigError, NonNegative, Positive, Probability};
use std::num::NonZeroU32;

use serde::{Deserialize, Serialize};

/// What a robot observes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum BlockObservation {
    /// `[cube x, cube z, goal x, goal z]`, metres from the table's centre.
    State,
    /// A top-down image of the table, `size` × `size` pixels, two planes (cube, goal), and a
    /// third (the walls) on a table with walls.
    Image(usize),
}

/// Scene configuration of the supervisor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlockSupervisorConfig {
    /// Chance that the supervisor picks uniformly among all pushes that bring the cube closer
    /// (the equally good choices a human might make) instead of the push along the axis with the
    /// larger error.
    #[serde(default = "no_multimodality")]
    pub multimodality: Probability,
}

fn no_multimodality() -> Probability {
    Probability::try_from(0.0).expect("0 is a probability")
}

impl Default for BlockSupervisorConfig {
    fn default() -> Self {
        Self { multimodality: no_multimodality() }
    }
}

/// A wall standing on the table: an axis-aligned box, as high as the cube, fixed to the table.
/// A cube cannot pass it: a push towards it stalls when the cube's face meets the wall, and a
/// policy that keeps pushing into it makes no progress (it is not a constraint).
///
/// ```ron
/// (centre: (0.0, 0.1), size: (0.4, 0.03))
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// Centre (x, z), m from the table's centre.
    pub centre: [f32; 2],
    /// Extent along x and along z, m.
    pub size: [f32; 2],
}

impl Wall {
    /// Whether a cube of half-side `a` centred at `p` overlaps the wall grown by `margin`.
    pub fn blocks(&self, p: [f32; 2], a: f32, margin: f32) -> bool {
        (0..2).all(|k| (p[k] - self.centre[k]).abs() < self.size[k] / 2.0 + a + margin)
    }

    /// How far a cube of half-side `a` at `p` can move along the unit axis direction `d` before
    /// its face meets the wall (`f32::INFINITY` if it never does).
    pub(super) fn free_travel(&self, p: [f32; 2], d: [f32; 2], a: f32) -> f32 {
        let (along, across) = if d[0] != 0.0 { (0, 1) } else { (1, 0) };
        if (p[across] - self.centre[across]).abs() >= self.size[across] / 2.0 + a {
            return f32::INFINITY;
        }
        let sign = d[along];
        let gap = sign * (self.centre[along] - p[along]) - self.size[along] / 2.0 - a;
        if gap < -1e-4 { f32::INFINITY } else { gap.max(0.0) }
    }
}

/// What a block-pushing run counts as its `successes`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum BlockSuccesses {
    /// One per goal reached: completed tasks, at most one per episode, as the paper counts them
    /// in its simulation experiments (r ∈ {0, 1}).
    #[default]
    Completions,
    /// The paper's credit for its 4-robot physical setup (§6.3): 1 for a push that brings the
    /// cube closer to the goal, 5 for reaching it.
    Credit,
}

/// Scene configuration of the block-pushing environment: its physical layout and task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BlockPushConfig {
    /// Side of the square table, m.
    pub table: Positive<f32>,
    /// Width of the constraint band along the table's edges, m.
    pub edge_band: NonNegative<f32>,
    /// Radius of a keep-out disc at the table's centre, m: a cube whose centre enters it violates
    /// (an obstacle between starts and goals that the supervisor pushes around); 0 for none.
    pub keep_out: NonNegative<f32>,
    /// Side of the cube, m.
    pub cube_size: Positive<f32>,
    /// Mass of the cube, kg.
    pub cube_mass: Positive<f32>,
    /// Friction coefficient between cube, table and pusher.
    pub friction: NonNegative<f32>,
    /// How far one push moves the pusher against the cube, m.
    pub push_distance: Positive<f32>,
    /// Speed of the pusher, m/s.
    pub push_speed: Positive<f32>,
    /// Fresh cubes start uniformly in the centred square of this half-side, m.
    pub start_region: NonNegative<f32>,
    /// Goals are sampled uniformly in the centred square of this half-side, m.
    pub goal_region: NonNegative<f32>,
    /// The goal is reached within this distance of the cube's centre, m.
    pub goal_tolerance: Positive<f32>,
    /// Pushes per episode before a soft reset.
    pub horizon: NonZeroU32,
    /// Physics time step, s.
    pub dt: Positive<f32>,
    /// Time the cube is left to settle after each push, s.
    pub settle_time: NonNegative<f32>,
    /// What robots observe.
    pub observation: BlockObservation,
    /// Offline demonstrations are this many symmetric copies (rotations and mirror images of the
    /// table, then small shifts) of each supervisor action: the paper's 10× data augmentation.
    /// With walls, only the symmetries that keep the walls where they are, and no shift that
    /// brings a wall into reach.
    pub augmentations: NonZeroU32,
    /// The supervisor.
    pub supervisor: BlockSupervisorConfig,
    /// Standard deviation of the error in the cube's sensed position, m, drawn afresh each push
    /// for every table: what the robot's policy observes (state or image) is the cube there; the
    /// supervisor and the physics use the true position. 0: exact.
    pub observation_noise: NonNegative<f32>,
    /// Walls on the table (none by default). A state observation does not show them (they are
    /// the same on every table and in every episode, so a policy learns where they are); an
    /// image shows them in its third plane.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub walls: Vec<Wall>,
    /// What `successes` counts (completed tasks by default); the credit is the reward either way.
    pub successes: BlockSuccesses,
}

impl Default for BlockPushConfig {
    fn default() -> Self {
        Self {
            table: Positive::of(1.0),
            edge_band: NonNegative::of(0.1),
            keep_out: NonNegative::of(0.0),
            cube_size: Positive::of(0.05),
            cube_mass: Positive::of(0.1),
            friction: NonNegative::of(0.5),
            push_distance: Positive::of(0.05),
            push_speed: Positive::of(0.25),
            start_region: NonNegative::of(0.15),
            goal_region: NonNegative::of(0.3),
            goal_tolerance: Positive::of(0.05),
            horizon: NonZeroU32::new(50).expect("invariant: a positive default"),
            dt: Positive::of(1.0 / 120.0),
            settle_time: NonNegative::of(0.1),
            observation: BlockObservation::State,
            augmentations: NonZeroU32::new(10).expect("invariant: a positive default"),
            supervisor: BlockSupervisorConfig::default(),
            observation_noise: NonNegative::of(0.0),
            walls: Vec::new(),
            successes: BlockSuccesses::Completions,
        }
    }
}

impl BlockPushConfig {
    /// Checks every value and the regions' layout on the table.
    pub fn check(&self) -> Result<(), ConfigError> {
        let err = |field, message: String| Err(ConfigError::new(field, message));
        let allowed = self.table.get() / 2.0 - self.edge_band.get();
        if allowed <= self.cube_size.get() / 2.0 {
            return err("edge_band", format!("leaves no room on a {} m table", self.table.get()));
        }
        if self.goal_region.get() > allowed {
            return err(
                "goal_region",
                format!(
                    "{} m reaches outside the allowed region (half-side {allowed} m)",
                    self.goal_region.get()
                ),
            );
        }
        if self.start_region.get() > allowed {
            return err(
                "start_region",
                format!(
                    "{} m reaches outside the allowed region (half-side {allowed} m)",
                    self.start_region.get()
                ),
            );
        }
        // Starts and goals are drawn outside the keep-out disc with a cube's clearance: the
        // regions must reach beyond it.
        let clear = self.keep_out.get() + self.cube_size.get();
        if self.keep_out.get() > 0.0 && (self.start_region.get() <= clear || self.goal_region.get() <= clear)
        {
            return err(
                "keep_out",
                format!(
                    "a disc of {} m leaves no room for starts and goals: start_region and goal_region \
                     must exceed {clear} m",
                    self.keep_out.get()
                ),
            );
        }
        for (k, wall) in self.walls.iter().enumerate() {
            let field = |name: &str| format!("walls[{k}].{name}");
            if !wall.size.iter().all(|v| v.is_finite() && *v > 0.0) {
                return Err(ConfigError::new(
                    field("size"),
                    format!("must be positive, got {:?}", wall.size),
                ));
            }
            if !wall.centre.iter().all(|v| v.is_finite())
                || (0..2).any(|i| wall.centre[i].abs() + wall.size[i] / 2.0 > self.table.get() / 2.0)
            {
                return Err(ConfigError::new(
                    field("centre"),
                    format!(
                        "the wall at {:?} of {:?} reaches off the {} m table",
                        wall.centre,
                        wall.size,
                        self.table.get()
                    ),
                ));
            }
        }
        if !self.walls.is_empty() {
            // Starts and goals are drawn where no wall is: the regions must leave room for both.
            for (field, region) in
                [("start_region", self.start_region.get()), ("goal_region", self.goal_region.get())]
            {
                let free = (0..=20)
                    .flat_map(|i| (0..=20).map(move |j| (i, j)))
                    .map(|(i, j)| [region * (i as f32 / 10.0 - 1.0), region * (j as f32 / 10.0 - 1.0)])
                    .filter(|p| self.free_of_walls(*p))
                    .count();
                if free < 20 {
                    return err(
                        field,
                        format!("the walls cover nearly all of it ({free} of 441 test points free)"),
                    );
                }
            }
        }
        if self.dt.get() > 0.1 {
            return err("dt", format!("{} s is too coarse for contact (at most 0.1 s)", self.dt.get()));
        }
        if let BlockObservation::Image(size) = self.observation
            && !(8..=256).contains(&size)
        {
            return err("observation", format!("an image of {size} pixels: choose 8 to 256"));
        }
        Ok(())
    }

    /// Whether a cube centred at `p` is clear of every wall, with a push's margin of room.
    pub fn free_of_walls(&self, p: [f32; 2]) -> bool {
        let a = self.cube_size.get() / 2.0;
        self.walls.iter().all(|w| !w.blocks(p, a, self.gap()))
    }

    /// How far a cube at `p` can move along the unit axis direction `d` before it meets a wall
    /// (`f32::INFINITY` if it never does).
    pub(super) fn free_travel(&self, p: [f32; 2], d: [f32; 2]) -> f32 {
        let a = self.cube_size.get() / 2.0;
        self.walls.iter().map(|w| w.free_travel(p, d, a)).fold(f32::INFINITY, f32::min)
    }

    pub(super) fn pusher_thickness(&self) -> f32 {
        self.cube_size.get() * 0.2
    }

    pub(super) fn gap(&self) -> f32 {
        self.cube_size.get() * 0.1
    }
}
