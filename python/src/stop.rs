//! Stopping a run from Python: an exception a callback raised, or Ctrl-C, ends the run after the
//! step under way (which is not written), as [`StopRequest`] says.

use bevy_app::{App, Update};
use bevy_ecs::prelude::*;
use fleet_framework::{FleetSystems, StopRequest};
use pyo3::prelude::*;

use crate::given;

/// Marks an app that has the system already.
#[derive(Resource)]
struct Installed;

/// Adds the check to `app`, once.
pub fn install(app: &mut App) {
    if app.world().contains_resource::<Installed>() {
        return;
    }
    app.insert_resource(Installed).add_systems(Update, stop_on_python.in_set(FleetSystems::Record));
}

/// Record: asks the run to stop when a callback raised or a signal (Ctrl-C) arrived.
fn stop_on_python(mut stop: ResMut<StopRequest>) {
    if stop.0.is_some() {
        return;
    }
    if let Some(reason) = given::describe_raised() {
        stop.0 = Some(format!("a Python callback raised: {reason}"));
        return;
    }
    if let Err(e) = Python::attach(|py| py.check_signals()) {
        let reason = e.to_string();
        given::raise(e);
        stop.0 = Some(reason);
    }
}
