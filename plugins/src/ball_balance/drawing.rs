//! How a person at a seat of `fleet serve` sees a robot of BallBalance ([`Drawable::draw`]), and
//! the keys they teleoperate it with ([`Drawable::keys`]).

use super::*;

impl Drawable for BallBalance {
    /// The plate from above (screen up is −z), the ball and its goal, and the tilt as an arrow
    /// from the centre the way the ball would roll; off the plate is the constraint.
    fn draw(&self, i: usize) -> Option<Drawing> {
        let c = &self.config;
        let half = c.plate.get() / 2.0;
        let (b, _) = self.ball(i);
        let [gx, gz] = self.goal(i);
        let [tx, tz] = self.tilt(i);
        let scale = half / c.max_tilt.get().max(1e-6);
        let view = View::new("top", [-1.15 * half, 1.15 * half], [-1.15 * half, 1.15 * half])
            .rect([0.0, 0.0], [2.3 * half, 2.3 * half], 0.0, Role::Constraint)
            .rect([0.0, 0.0], [c.plate.get(), c.plate.get()], 0.0, Role::Surface)
            .line(
                vec![[0.0, 0.0], [tx * scale, -tz * scale]],
                0.1 * c.ball_radius.get().max(0.01),
                Role::Path,
            )
            .ring([gx, -gz], c.goal_tolerance.get(), Role::Goal)
            .circle([b[0], -b[1]], c.ball_radius.get(), Role::Body);
        Some(Drawing::from(view))
    }

    /// The arrow keys tilt the plate so that the ball rolls the way they point (full rate).
    fn keys(&self) -> Vec<ActionKey> {
        vec![
            ActionKey::new("ArrowRight", "roll +x (right)", vec![1.0, 0.0]),
            ActionKey::new("ArrowLeft", "roll −x (left)", vec![-1.0, 0.0]),
            ActionKey::new("ArrowDown", "roll +z (down)", vec![0.0, 1.0]),
            ActionKey::new("ArrowUp", "roll −z (up)", vec![0.0, -1.0]),
        ]
    }
}
