//! What a robot does with the fleet's commands: the rules every robot follows, whatever it is.

use crate::protocol::{Act, Command, MoveOutcome, Report, Start};

/// A robot, as the fleet commands it. Implement it for your robot (or its simulation) and hand
/// it to a [`Host`](crate::Host).
pub trait Body {
    /// Writes the robot's observation (as many values as the fleet's observation space has).
    fn observe(&mut self, observation: &mut Vec<f32>);
    /// c(s): the robot is in a constraint state (a collision, a fall, out of bounds).
    fn constraint(&mut self) -> bool;
    /// Teleoperation by the supervisor on the robot's side: writes the action it executes now.
    /// A robot without one (its humans teleoperate through the fleet) leaves `action` as it is.
    fn supervise(&mut self, action: &mut [f32]);
    /// Executes `action` for one step and says what it earned.
    fn step(&mut self, action: &[f32]) -> MoveOutcome;
    /// Puts the robot into a fresh initial state (the end of an episode, or a human's hard reset).
    fn reset(&mut self);
}

/// Carries out `command` on `body` and says what happened, by the fleet's rules: a robot that
/// moves and does not violate a constraint is reset when it succeeded or its horizon is over; a
/// finished hard reset resets it whatever it did. `action_dims` is the size of a supervised
/// action.
pub fn respond(body: &mut dyn Body, command: &Command, action_dims: usize) -> Report {
    let (moved, executed) = match &command.act {
        Act::Hold => (None, None),
        Act::Move(action) => (Some(body.step(action)), None),
        Act::Supervise => {
            let mut action = vec![0.0; action_dims];
            body.supervise(&mut action);
            (Some(body.step(&action)), Some(action))
        }
    };
    let mut next = Vec::new();
    body.observe(&mut next);
    let next_constraint = body.constraint();
    let soft = moved.is_some_and(|m| !next_constraint && (m.success || command.horizon));
    let reset = (soft || command.hard_reset).then(|| {
        body.reset();
        let mut observation = Vec::new();
        body.observe(&mut observation);
        Start { observation, constraint: body.constraint() }
    });
    Report { session: command.session, step: command.step, moved, executed, next, next_constraint, reset }
}
