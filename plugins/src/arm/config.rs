//! The scene configuration of [`Arm`](super::Arm) and its checks.

use fleet_framework::{ConfigError, NonNegative, Positive};
use std::num::NonZeroU32;

use serde::{Deserialize, Serialize};

/// Scene configuration of the arm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmConfig {
    /// The three links' lengths, base to end effector, in metres.
    pub links: [Positive<f32>; 3],
    /// Radius of the links' capsules.
    pub link_radius: Positive<f32>,
    /// Height of the first joint above the table.
    pub base_height: NonNegative<f32>,
    /// Joint limits in radians: q1 in [low, high] from the table's +x, q2 and q3 in ±`bend`.
    pub shoulder_limits: [f32; 2],
    /// The elbow and wrist bend at most this far either way.
    pub bend: Positive<f32>,
    /// The wall: x of its centre, its width and height, in metres from the base.
    pub wall: [f32; 3],
    /// Goals are drawn in this box beyond the wall: `[x low, x high, y low, y high]`.
    pub goal_region: [f32; 4],
    /// The end effector succeeds within this distance of the goal.
    pub goal_tolerance: Positive<f32>,
    /// The largest joint speed an action asks for, rad/s.
    pub max_speed: Positive<f32>,
    /// The motors' largest torque.
    pub motor_force: Positive<f32>,
    /// Physics steps per fleet step.
    pub substeps: NonZeroU32,
    /// Physics time step, s.
    pub dt: Positive<f32>,
    /// Steps after which an episode ends.
    pub horizon: NonZeroU32,
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            links: [0.4, 0.35, 0.25].map(Positive::of),
            link_radius: Positive::of(0.025),
            base_height: NonNegative::of(0.05),
            shoulder_limits: [0.15, 2.95],
            bend: Positive::of(2.6),
            wall: [0.3, 0.06, 0.3],
            goal_region: [0.45, 0.75, 0.06, 0.25],
            goal_tolerance: Positive::of(0.04),
            max_speed: Positive::of(1.5),
            motor_force: Positive::of(200.0),
            substeps: NonZeroU32::new(6).expect("invariant: a positive default"),
            dt: Positive::of(1.0 / 60.0),
            horizon: NonZeroU32::new(150).expect("invariant: a positive default"),
        }
    }
}

impl ArmConfig {
    /// The three links' lengths, base to end effector, in metres.
    pub fn lengths(&self) -> [f32; 3] {
        self.links.map(Positive::get)
    }

    /// Checks every value's range.
    pub fn check(&self) -> Result<(), ConfigError> {
        let [low, high] = self.shoulder_limits;
        if !(low.is_finite() && high.is_finite() && low < high) {
            return Err(ConfigError::new("shoulder_limits", "must be [low, high] with low < high"));
        }
        let [wx, ww, wh] = self.wall;
        if !(wx.is_finite() && ww > 0.0 && wh > 0.0) {
            return Err(ConfigError::new("wall", "must be [x, width > 0, height > 0]"));
        }
        let [x0, x1, y0, y1] = self.goal_region;
        if !(x0 < x1 && y0 < y1 && y0 > self.link_radius.get()) {
            return Err(ConfigError::new(
                "goal_region",
                "must be [x low < x high, y low < y high], above the table",
            ));
        }
        let reach: f32 = self.lengths().iter().sum();
        let far = (x1.max(x0.abs()).powi(2) + (y1 - self.base_height.get()).powi(2)).sqrt();
        if far >= reach {
            return Err(ConfigError::new("goal_region", format!("reaches {far:.2} m, the arm {reach:.2} m")));
        }
        Ok(())
    }

    /// The joints' limits, `[low, high]` each.
    pub fn limits(&self) -> [[f32; 2]; 3] {
        [self.shoulder_limits, [-self.bend.get(), self.bend.get()], [-self.bend.get(), self.bend.get()]]
    }

    /// The joints' positions and the end effector's, in the base's x–y plane (metres from the
    /// base on the table), for joint angles `q`.
    pub fn forward(&self, q: [f32; 3]) -> [[f32; 2]; 4] {
        let mut points = [[0.0, self.base_height.get()]; 4];
        let mut angle = 0.0;
        for k in 0..3 {
            angle += q[k];
            points[k + 1] = [
                points[k][0] + self.links[k].get() * angle.cos(),
                points[k][1] + self.links[k].get() * angle.sin(),
            ];
        }
        points
    }
}
