//! Full-state snapshots of a fleet app: everything a step depends on, so a run resumed from one
//! continues exactly as the uninterrupted run does.
//!
//! A snapshot is a list of named parts. Each plugin registers the parts it owns with
//! [`StateAppExt::add_state_part`]: the core its clock, robot columns, interventions, metrics and
//! dataset D; [`EnvironmentPlugin`](crate::EnvironmentPlugin) the environment, the supervisor
//! and their random streams; [`AgentPlugin`](crate::AgentPlugin) the agent;
//! [`PriorityPlugin`](crate::PriorityPlugin) the priority function and its stream. The plugins ask
//! the parts' own types for their state ([`Environment::save_state`](crate::Environment::save_state)
//! and its counterparts on [`Supervisor`](crate::Supervisor), [`Agent`](crate::Agent) and
//! [`PriorityFunction`](crate::PriorityFunction)); a type that does not implement them makes the
//! run not resumable, said as such, never resumed wrong. An environment whose robots run
//! elsewhere (`fleet-remote`) saves what the fleet knows of them: its robots cannot be put back
//! where they were, so a resumed run of it continues the fleet, its robots beginning new
//! episodes, and says so.
//!
//! Parts are encoded with [`encode`] (postcard, exact for every float) and read back with
//! [`decode`]; the file that holds them is written by the program that drives the app
//! (`fleet run` writes `state.bin`, atomically).

use bevy_app::App;
use bevy_ecs::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;

/// Saves one part of the world's state, or says why it cannot.
pub type SaveState = fn(&World) -> Result<Vec<u8>, StateError>;
/// Restores one part from what [`SaveState`] wrote.
pub type RestoreState = fn(&mut World, &[u8]) -> Result<(), StateError>;

/// Why a type's state cannot be saved or restored: what `save_state` and `restore_state` of
/// [`Environment`](crate::Environment), [`Supervisor`](crate::Supervisor),
/// [`Agent`](crate::Agent) and [`PriorityFunction`](crate::PriorityFunction) return.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateError {
    /// The type keeps no state for snapshots (the traits' default, naming the method): runs
    /// with it cannot be resumed.
    #[error("it does not implement {0}")]
    NotImplemented(&'static str),
    /// The bytes do not decode as the state ([`decode`] says where).
    #[error("{0}")]
    Decode(String),
    /// The bytes decode but are not this instance's state: saved by one built from another
    /// config (`10 robots' positions for 8 robots`).
    #[error("{0}")]
    Mismatch(String),
    /// What one named holder of a part (`the environment Cartpole`) said when asked to save.
    #[error("{what} cannot save its state: {source}")]
    Save {
        /// Who was asked.
        what: String,
        /// What it said.
        source: Box<StateError>,
    },
}

/// One named part of a snapshot.
#[derive(Clone, Copy, Debug)]
pub struct StatePart {
    /// The part's name, unique in the app (`fleet`, `environment`, `agent`, `priority`, …).
    pub name: &'static str,
    /// Encodes the part.
    pub save: SaveState,
    /// Decodes the part into a freshly built app.
    pub restore: RestoreState,
}

/// The parts the app's plugins registered, in registration order.
#[derive(Resource, Clone, Debug, Default)]
pub struct StateParts(pub Vec<StatePart>);

/// Registering a part of the state.
pub trait StateAppExt {
    /// Adds a part to the app's snapshots. Every plugin that keeps state across steps registers
    /// what it keeps, so that resuming from a snapshot continues the run exactly.
    fn add_state_part(&mut self, name: &'static str, save: SaveState, restore: RestoreState) -> &mut Self;
}

impl StateAppExt for App {
    fn add_state_part(&mut self, name: &'static str, save: SaveState, restore: RestoreState) -> &mut Self {
        let mut parts = self.world_mut().get_resource_or_init::<StateParts>();
        assert!(
            parts.0.iter().all(|p| p.name != name),
            "invariant: the state part `{name}` is registered once"
        );
        parts.0.push(StatePart { name, save, restore });
        self
    }
}

/// Why a snapshot could not be taken or restored.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SnapshotError {
    /// A part cannot save its state: the run cannot be resumed.
    #[error("{source}")]
    NotResumable {
        /// The part.
        part: String,
        /// Which type cannot, and why.
        source: StateError,
    },
    /// The snapshot lacks a part the app has, or has one it lacks: made by another program or
    /// for another scene.
    #[error("the snapshot's parts ({found}) are not this run's ({expected})")]
    Parts {
        /// The parts in the snapshot.
        found: String,
        /// The parts of the app.
        expected: String,
    },
    /// A part's bytes do not decode.
    #[error("the snapshot's {part} does not read: {source}")]
    Corrupt {
        /// The part.
        part: String,
        /// What failed.
        source: StateError,
    },
}

/// Saves every registered part of the world, in registration order.
pub fn save(world: &World) -> Result<Vec<(String, Vec<u8>)>, SnapshotError> {
    let Some(parts) = world.get_resource::<StateParts>() else { return Ok(Vec::new()) };
    parts
        .0
        .iter()
        .map(|part| {
            (part.save)(world)
                .map(|bytes| (part.name.to_owned(), bytes))
                .map_err(|source| SnapshotError::NotResumable { part: part.name.to_owned(), source })
        })
        .collect()
}

/// Restores a snapshot [`save`] took into a world built from the same scene: the parts must be
/// exactly the app's.
pub fn restore(world: &mut World, snapshot: &[(String, Vec<u8>)]) -> Result<(), SnapshotError> {
    let parts = world.get_resource::<StateParts>().cloned().unwrap_or_default();
    let names = |it: &mut dyn Iterator<Item = &str>| it.collect::<Vec<_>>().join(", ");
    let expected = names(&mut parts.0.iter().map(|p| p.name));
    let found = names(&mut snapshot.iter().map(|(n, _)| n.as_str()));
    if expected != found {
        return Err(SnapshotError::Parts { found, expected });
    }
    for (part, (_, bytes)) in parts.0.iter().zip(snapshot) {
        (part.restore)(world, bytes)
            .map_err(|source| SnapshotError::Corrupt { part: part.name.to_owned(), source })?;
    }
    Ok(())
}

/// Saves the one part named `name` (a run's `agent`, say), to be restored into another app of
/// the same scene with [`restore_part`].
pub fn save_part(world: &World, name: &str) -> Result<Vec<u8>, SnapshotError> {
    let part = find_part(world, name)?;
    (part.save)(world).map_err(|source| SnapshotError::NotResumable { part: part.name.to_owned(), source })
}

/// Restores what [`save_part`] saved, leaving the other parts as they are.
pub fn restore_part(world: &mut World, name: &str, bytes: &[u8]) -> Result<(), SnapshotError> {
    let part = find_part(world, name)?;
    (part.restore)(world, bytes)
        .map_err(|source| SnapshotError::Corrupt { part: part.name.to_owned(), source })
}

fn find_part(world: &World, name: &str) -> Result<StatePart, SnapshotError> {
    let parts = world.get_resource::<StateParts>().cloned().unwrap_or_default();
    let names = parts.0.iter().map(|p| p.name).collect::<Vec<_>>().join(", ");
    parts
        .0
        .into_iter()
        .find(|p| p.name == name)
        .ok_or(SnapshotError::Parts { found: name.to_owned(), expected: names })
}

/// Encodes a part's state: compact, and exact for every value (floats bit for bit).
pub fn encode<T: Serialize + ?Sized>(value: &T) -> Vec<u8> {
    postcard::to_stdvec(value).expect("invariant: a state encodes to bytes")
}

/// [`encode`] into `writer`, without the bytes in memory; returns the writer.
pub fn encode_to<T: Serialize + ?Sized, W: std::io::Write>(value: &T, writer: W) -> std::io::Result<W> {
    postcard::to_io(value, writer).map_err(std::io::Error::other)
}

/// A part made of a type's own state and the random stream it draws from, as one part's bytes;
/// `what` names it where it cannot save (`the environment Cartpole`).
pub(crate) fn save_with_stream(
    what: &str,
    state: Result<Vec<u8>, StateError>,
    rng: &crate::rng::FleetRng,
) -> Result<Vec<u8>, StateError> {
    let state = state.map_err(|e| StateError::saving(what, e))?;
    Ok(encode(&(state, rng)))
}

/// Reads what [`save_with_stream`] wrote: the type's own state goes to `restore`, the stream
/// into `rng`.
pub(crate) fn restore_with_stream(
    bytes: &[u8],
    restore: impl FnOnce(&[u8]) -> Result<(), StateError>,
    rng: &mut crate::rng::FleetRng,
) -> Result<(), StateError> {
    let (state, stream): (Vec<u8>, crate::rng::FleetRng) = decode(bytes)?;
    restore(&state)?;
    *rng = stream;
    Ok(())
}

/// A type's name without its path or parameters, for messages: `Cartpole`, `LearnedAgent`.
pub(crate) fn type_label<T: ?Sized>() -> &'static str {
    let name = std::any::type_name::<T>();
    name.split('<').next().unwrap_or(name).rsplit("::").next().unwrap_or(name)
}

/// Decodes what [`encode`] wrote; an error says what did not read.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, StateError> {
    postcard::from_bytes(bytes).map_err(|e| StateError::Decode(e.to_string()))
}

impl StateError {
    /// `source`, as said by `what` (`the agent LearnedAgent`) when asked to save.
    pub fn saving(what: impl Into<String>, source: StateError) -> Self {
        StateError::Save { what: what.into(), source: Box::new(source) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Resource, Default)]
    struct Counter(u64);

    fn app() -> App {
        let mut app = App::new();
        app.init_resource::<Counter>().add_state_part(
            "counter",
            |w| Ok(encode(&w.resource::<Counter>().0)),
            |w, b| {
                w.resource_mut::<Counter>().0 = decode(b)?;
                Ok(())
            },
        );
        app
    }

    #[test]
    fn a_snapshot_restores_its_parts_and_refuses_others() {
        let mut a = app();
        a.world_mut().resource_mut::<Counter>().0 = 41;
        let snapshot = save(a.world()).expect("save");
        let mut b = app();
        restore(b.world_mut(), &snapshot).expect("restore");
        assert_eq!(b.world().resource::<Counter>().0, 41);

        let other = vec![("elsewhere".to_owned(), Vec::new())];
        let e = restore(b.world_mut(), &other).expect_err("other parts");
        assert_eq!(e.to_string(), "the snapshot's parts (elsewhere) are not this run's (counter)");
        let truncated = vec![("counter".to_owned(), Vec::new())];
        let e = restore(b.world_mut(), &truncated).expect_err("no bytes");
        assert!(
            matches!(&e, SnapshotError::Corrupt { part, source: StateError::Decode(_) } if part == "counter"),
            "{e:?}"
        );
    }

    #[test]
    fn a_part_that_cannot_save_is_named_with_its_reason() {
        let mut app = App::new();
        app.add_state_part(
            "holder",
            |_| Err(StateError::saving("the holder", StateError::NotImplemented("Holder::save_state"))),
            |_, _| Ok(()),
        );
        let e = save(app.world()).expect_err("cannot save");
        assert_eq!(
            e.to_string(),
            "the holder cannot save its state: it does not implement Holder::save_state"
        );
        let SnapshotError::NotResumable { part, source: StateError::Save { source, .. } } = e else {
            panic!("{e:?}")
        };
        assert_eq!((part.as_str(), *source), ("holder", StateError::NotImplemented("Holder::save_state")));
    }

    #[test]
    fn floats_survive_bit_for_bit() {
        let values = [0.1f64, -0.0, f64::MIN_POSITIVE, 1e308, f64::NAN, 1.0 / 3.0];
        let back: Vec<f64> = decode(&encode(&values.to_vec())).expect("decode");
        for (a, b) in values.iter().zip(&back) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }
}
