//! What a Python call hands the fleet for the duration of one run: the Python objects a scene's
//! `Python` environment and agent stand for, and the first exception their callbacks raised.
//!
//! A scene names `environment: Python((name: …))`; the object itself is given to the call
//! (`fleet.run(scene, environment=…)`), so it lives here, on the calling thread, while the
//! scene is checked, built and run there.

use std::cell::RefCell;

use pyo3::prelude::*;

/// The objects of one call, by role.
#[derive(Default)]
pub struct Given {
    /// The environment object (the `fleet.Environment` protocol), with its `name`.
    pub environment: Option<(String, Py<PyAny>)>,
    /// The agent object (the `fleet.Agent` protocol), with its `name`.
    pub agent: Option<(String, Py<PyAny>)>,
}

thread_local! {
    static GIVEN: RefCell<Given> = RefCell::new(Given::default());
    static RAISED: RefCell<Option<PyErr>> = const { RefCell::new(None) };
}

/// Runs `f` with `given` in place, and puts back what was there before (a call inside a
/// callback sees its own objects).
pub fn with<R>(given: Given, f: impl FnOnce() -> R) -> R {
    let before = GIVEN.with(|g| g.replace(given));
    struct Restore(Option<Given>);
    impl Drop for Restore {
        fn drop(&mut self) {
            if let Some(before) = self.0.take() {
                GIVEN.with(|g| *g.borrow_mut() = before);
            }
        }
    }
    let _restore = Restore(Some(before));
    f()
}

/// The environment object given, with its name.
pub fn environment(py: Python<'_>) -> Option<(String, Py<PyAny>)> {
    GIVEN.with(|g| g.borrow().environment.as_ref().map(|(n, o)| (n.clone(), o.clone_ref(py))))
}

/// The agent object given, with its name.
pub fn agent(py: Python<'_>) -> Option<(String, Py<PyAny>)> {
    GIVEN.with(|g| g.borrow().agent.as_ref().map(|(n, o)| (n.clone(), o.clone_ref(py))))
}

/// Keeps `error` as the call's exception unless one is kept already (the first one is the
/// cause; the rest follow from it).
pub fn raise(error: PyErr) {
    RAISED.with(|r| {
        let mut r = r.borrow_mut();
        if r.is_none() {
            *r = Some(error);
        }
    });
}

/// Whether a callback has raised since the last [`take_raised`].
pub fn has_raised() -> bool {
    RAISED.with(|r| r.borrow().is_some())
}

/// The exception kept, if any, leaving none.
pub fn take_raised() -> Option<PyErr> {
    RAISED.with(|r| r.borrow_mut().take())
}

/// A short description of the exception kept, for the run's stop message.
pub fn describe_raised() -> Option<String> {
    RAISED.with(|r| r.borrow().as_ref().map(|e| e.to_string()))
}
