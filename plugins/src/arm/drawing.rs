//! How a person at a seat of `fleet serve` sees a robot of Arm ([`Drawable::draw`]), and
//! the keys they teleoperate it with ([`Drawable::keys`]).

use super::*;

impl Drawable for Arm {
    /// The side view: table, wall, goal with its tolerance, and the three links.
    fn draw(&self, i: usize) -> Option<Drawing> {
        let c = &self.config;
        let reach: f32 = c.lengths().iter().sum();
        let [wx, ww, wh] = c.wall;
        let points = c.forward(self.angles(i));
        let view =
            View::new("side", [-reach * 1.1, reach * 1.1], [-0.1 * reach, c.base_height.get() + reach * 1.1])
                .rect([0.0, -0.05], [reach * 2.4, 0.1], 0.0, Role::Surface)
                .rect([wx, wh / 2.0], [ww, wh], 0.0, Role::Obstacle)
                .circle(self.robots[i].goal, c.goal_tolerance.get(), Role::Goal)
                .line(points.to_vec(), 2.0 * c.link_radius.get(), Role::Tool)
                .circle(points[3], c.link_radius.get() * 1.5, Role::Body);
        Some(Drawing::from(view))
    }

    /// Q/A, W/S and E/D turn the shoulder, elbow and wrist either way at full speed.
    fn keys(&self) -> Vec<ActionKey> {
        let v = self.config.max_speed.get();
        let joint = |k: usize, sign: f32| {
            let mut action = vec![0.0; 3];
            action[k] = sign * v;
            action
        };
        let names = ["shoulder", "elbow", "wrist"];
        let mut keys = Vec::new();
        for (k, (up, down)) in [("q", "a"), ("w", "s"), ("e", "d")].into_iter().enumerate() {
            keys.push(ActionKey::new(up, &format!("{} +", names[k]), joint(k, 1.0)));
            keys.push(ActionKey::new(down, &format!("{} −", names[k]), joint(k, -1.0)));
        }
        keys
    }
}
