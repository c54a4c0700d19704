//! How a person at a seat of `fleet serve` sees a robot of Cartpole ([`Drawable::draw`]), and
//! the keys they teleoperate it with ([`Drawable::keys`]).

use super::*;

impl Drawable for Cartpole {
    /// The side view: the rail with its ends (leaving it violates), the cart and the pole as it
    /// stands (true state), and the angle limit either side.
    fn draw(&self, i: usize) -> Option<Drawing> {
        let c = &self.config;
        let [x, _, theta, _] = self.state(i);
        let (l, rail) = (c.pole_length.get(), c.rail.get());
        let width = rail + 0.3 * l.max(0.5);
        let cart = [0.4 * l.max(0.25), 0.2 * l.max(0.25)];
        let limit = |sign: f32| {
            vec![
                [x, cart[1]],
                [x + sign * l * c.angle_limit.get().sin(), cart[1] + l * c.angle_limit.get().cos()],
            ]
        };
        let view = View::new("side", [-width, width], [-0.3 * l, 1.4 * l + cart[1]])
            .rect([0.0, -0.05 * l], [2.0 * width, 0.1 * l], 0.0, Role::Constraint)
            .rect([0.0, -0.05 * l], [2.0 * rail, 0.1 * l], 0.0, Role::Surface)
            .line(limit(-1.0), 0.01 * l, Role::Constraint)
            .line(limit(1.0), 0.01 * l, Role::Constraint)
            .rect([x, cart[1] / 2.0], cart, 0.0, Role::Body)
            .line(vec![[x, cart[1]], [x + l * theta.sin(), cart[1] + l * theta.cos()]], 0.04 * l, Role::Tool);
        Some(Drawing::from(view))
    }

    /// The arrow keys push the cart left or right with the largest force.
    fn keys(&self) -> Vec<ActionKey> {
        vec![
            ActionKey::new("ArrowRight", "push right", vec![1.0]),
            ActionKey::new("ArrowLeft", "push left", vec![-1.0]),
        ]
    }
}
