//! The robot side of a fleet: robots that run in their own processes (or on their own machines)
//! join a fleet over [zenoh](https://zenoh.io), execute what each step decides for them, and
//! report what happened.
//!
//! A robot implements [`Body`] (observe, c(s), move, reset, and optionally its own supervisor),
//! and a [`Host`] joins it to the fleet with its key and answers the fleet's commands until the
//! run is over. The messages are [`protocol`]'s; a program in another language speaks the same
//! bytes (the Python client in `robot/python/` does).
//!
//! ```no_run
//! use fleet_robot::{Body, Host, HostOptions, MoveOutcome};
//!
//! /// A robot on a line that should reach x = 1 without passing x = −1.
//! struct Slider { x: f32 }
//!
//! impl Body for Slider {
//!     fn observe(&mut self, observation: &mut Vec<f32>) { observation.clear(); observation.push(self.x); }
//!     fn constraint(&mut self) -> bool { self.x < -1.0 }
//!     fn supervise(&mut self, action: &mut [f32]) { action[0] = 0.1; }
//!     fn step(&mut self, action: &[f32]) -> MoveOutcome {
//!         self.x += action[0];
//!         let success = self.x >= 1.0;
//!         MoveOutcome { success, successes: u32::from(success), reward: f64::from(u8::from(success)) }
//!     }
//!     fn reset(&mut self) { self.x = 0.0; }
//! }
//!
//! let mut host = Host::connect("tcp/127.0.0.1:7447", "fleet", HostOptions::default())?;
//! host.robot(0, "the key of robot 0");
//! host.run(&mut |_robot, _seed| Box::new(Slider { x: 0.0 }))?;
//! # Ok::<(), fleet_robot::HostError>(())
//! ```

pub mod body;
pub mod host;
pub mod protocol;

pub use body::{Body, respond};
pub use host::{Ended, Host, HostError, HostOptions, HostReport, MakeBody, RobotTls, robot_session};
pub use protocol::{Act, Command, DecodeError, Down, MoveOutcome, Report, Start, Up};
