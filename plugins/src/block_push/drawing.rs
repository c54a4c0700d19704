//! How a person at a seat of `fleet serve` sees a robot of BlockPush ([`Drawable::draw`]), and
//! the keys they teleoperate it with ([`Drawable::keys`]).

use super::*;

impl Drawable for BlockPush {
    /// The overhead view of the paper's setup: the table with its red band (and the keep-out
    /// disc), the goal with its tolerance, the cube as it lies. Screen up is −z, as in the
    /// overhead image (row 0 is the table's −z edge).
    fn draw(&self, i: usize) -> Option<Drawing> {
        let c = &self.config;
        let half = c.table.get() / 2.0;
        let inner = c.table.get() - 2.0 * c.edge_band.get();
        let [x, z] = self.cube(i);
        let [gx, gz] = self.goal(i);
        let s = &self.stations[i];
        let heading = self.world.of(i).bodies[s.cube].rotation() * Vector::X;
        let mut top = View::new("overhead", [-half, half], [-half, half])
            .rect([0.0, 0.0], [c.table.get(), c.table.get()], 0.0, Role::Constraint)
            .rect([0.0, 0.0], [inner, inner], 0.0, Role::Surface);
        if c.keep_out.get() > 0.0 {
            top = top.circle([0.0, 0.0], c.keep_out.get(), Role::Constraint);
        }
        for wall in &c.walls {
            top = top.rect([wall.centre[0], -wall.centre[1]], wall.size, 0.0, Role::Obstacle);
        }
        let top = top.circle([gx, -gz], c.goal_tolerance.get(), Role::Goal).rect(
            [x, -z],
            [c.cube_size.get(), c.cube_size.get()],
            (-heading.z).atan2(heading.x),
            Role::Body,
        );
        Some(Drawing::from(top))
    }

    /// The arrow keys push the cube the way they point on the overhead view.
    fn keys(&self) -> Vec<ActionKey> {
        vec![
            ActionKey::new("ArrowRight", "push +x (right)", vec![0.0]),
            ActionKey::new("ArrowLeft", "push −x (left)", vec![1.0]),
            ActionKey::new("ArrowDown", "push +z (down)", vec![2.0]),
            ActionKey::new("ArrowUp", "push −z (up)", vec![3.0]),
        ]
    }
}
