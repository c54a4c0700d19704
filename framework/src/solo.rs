//! One robot of a task simulated on its own, as a robot host runs it (`fleet robots`): an
//! environment of one robot with its supervisor, each on streams of its own, so that what the
//! robot does depends on its seed and its commands alone, never on which process hosts it or on
//! the order the commands of other robots arrive in.

use crate::environment::{Environment, Moved, Spaces, Supervisor};
use crate::fleet::Batch;
use crate::rng::{self, FleetRng};

/// One simulated robot, without knowing its task's type
/// ([`EnvironmentChoice::solo`](crate::EnvironmentChoice::solo)).
pub trait SoloRobot: Send {
    /// The task's spaces.
    fn spaces(&self) -> Spaces;
    /// Writes the robot's observation.
    fn observe(&self, observation: &mut [f32]);
    /// c(s): the robot is in a constraint state.
    fn constraint(&self) -> bool;
    /// Writes the supervisor π_H's action in the robot's state, clipped to the action space.
    fn supervise(&mut self, action: &mut [f32]);
    /// Moves the robot by `action` (clipped to the action space first).
    fn step(&mut self, action: &[f32]) -> Moved;
    /// A fresh initial state (soft or hard reset alike).
    fn reset(&mut self);
}

/// The robot of an environment of one robot, with its supervisor and streams.
pub struct Solo<E: Environment> {
    env: E,
    supervisor: Box<dyn Supervisor<E>>,
    env_rng: FleetRng,
    supervisor_rng: FleetRng,
    spaces: Spaces,
    action: Batch,
    moved: [Moved; 1],
}

impl<E: Environment> Solo<E> {
    /// The robot `build` makes (an environment of one robot, from the stream it is given) with
    /// the supervisor `supervisor` makes, on the streams `environment` and `supervisor` of `seed`.
    pub fn new(
        seed: u64,
        build: impl FnOnce(&mut FleetRng) -> E,
        supervisor: impl FnOnce(&E) -> Box<dyn Supervisor<E>>,
    ) -> Self {
        let mut env_rng = rng::stream(seed, "environment");
        let env = build(&mut env_rng);
        assert_eq!(env.robots(), 1, "invariant: a solo robot's environment holds one robot");
        let supervisor = supervisor(&env);
        let spaces = env.spaces();
        let action = Batch::zeros(1, spaces.action.dims());
        Self {
            env,
            supervisor,
            env_rng,
            supervisor_rng: rng::stream(seed, "supervisor"),
            spaces,
            action,
            moved: [Moved::default()],
        }
    }
}

impl<E: Environment> SoloRobot for Solo<E> {
    fn spaces(&self) -> Spaces {
        self.spaces.clone()
    }

    fn observe(&self, observation: &mut [f32]) {
        self.env.observe(0, observation);
    }

    fn constraint(&self) -> bool {
        self.env.constraint(0)
    }

    fn supervise(&mut self, action: &mut [f32]) {
        self.supervisor.act(&self.env, 0, &mut self.supervisor_rng, action);
        self.spaces.action.clip(action);
    }

    fn step(&mut self, action: &[f32]) -> Moved {
        let row = self.action.row_mut(0);
        row.copy_from_slice(action);
        self.spaces.action.clip(row);
        self.moved = [Moved::default()];
        self.env.step(&self.action, &[true], &mut self.env_rng, &mut self.moved);
        self.moved[0]
    }

    fn reset(&mut self) {
        self.env.reset(0, &mut self.env_rng);
    }
}
