//! What every part a scene names shares, whatever its kind: a name, a typed config, a check and
//! warnings ([`Named`]); and what a kind of part is to the registry ([`Kind`]).

use super::*;

/// What a scene config type must be: plain serde data that can be compared and printed.
pub trait SceneConfig:
    Serialize + DeserializeOwned + Clone + PartialEq + fmt::Debug + Send + Sync + 'static
{
}

impl<T: Serialize + DeserializeOwned + Clone + PartialEq + fmt::Debug + Send + Sync + 'static> SceneConfig
    for T
{
}

/// A kind of part that scenes name: environments, agents and priority functions here, a
/// corrective study's samplers in `fleet-corrective`. A kind says what its parts are checked
/// in and what the program does with a chosen one; its parts implement [`Named`] for it and a
/// trait of the kind's own ([`NamedEnvironment`] and its kin).
pub trait Kind: Sized + 'static {
    /// What a part's config is checked in ([`Named::check`]): the scene around it.
    type Context<'a>;
    /// What the program does with a chosen part without knowing its type: one object per
    /// registered part, given the part's config (as `&dyn Any`) in each call.
    type Behaviour: ?Sized + Send + Sync;
    /// The kind in words, for messages ("environment").
    const WHAT: &'static str;
    /// How a program registers one of its own, for the message of a name nobody registered.
    const HINT: &'static str;
    /// How a choice made in code ([`Choice::new`]) is written in a scene.
    const FORM: Form;
    /// Whether a scene may name a part by a string (`"anytime"`), its config then its defaults;
    /// `Custom(name: …, config: …)` is then the only other form. The default: no, a part is
    /// named by an identifier (`Name(config)`) or `Custom(…)`.
    const NAMES_AS_TEXT: bool = false;
    /// Checks beyond the part's own [`Named::check`], on the checked config (a priority
    /// function is built for the scene's fleet, say). The default: none.
    fn validate(
        _behaviour: &Self::Behaviour,
        _config: &dyn Any,
        _context: &Self::Context<'_>,
    ) -> Result<(), ConfigError> {
        Ok(())
    }
    /// The parts a scene of this kind can name when no registry in scope has registered any
    /// (added first when a program registers one of its own). The default: none.
    fn builtin(_registry: &mut Registry) {}
}

/// How a scene wrote a choice, so that it is written back (and overridden) the same way.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Form {
    /// `Name(config)`, or the bare `Name` when the config is `()`: the config's fields are the
    /// choice's (`environment.pad`).
    Named,
    /// `Custom(name: "Name", config: (…))`: they are under `config` (`environment.config.pad`).
    Custom,
    /// `"name"`, the config being its defaults (or `()`); a config of other values is written as
    /// `Custom(…)`.
    Text,
}

impl Form {
    /// `e`, a field of the config, as the scene wrote it.
    pub(super) fn within(self, e: ConfigError) -> ConfigError {
        match self {
            Form::Named | Form::Text => e,
            Form::Custom => e.within("config"),
        }
    }
}

/// A part that scenes name, of kind `K`: its name, its config, how the config is checked in its
/// scene and what it warns of. Every part implements it beside the trait of its kind
/// ([`NamedEnvironment`], [`NamedAgent`], [`NamedPriority`]); a module's documentation
/// ([`Registry`]) shows a whole environment.
pub trait Named<K: Kind>: Sized + 'static {
    /// The name scenes use.
    const NAME: &'static str;
    /// Its scene configuration.
    type Config: SceneConfig;
    /// Checks `config` in its `scene` and resolves what it names relative to the scene's
    /// directory (a file it reads, say), returning the config that reproduces the run on its
    /// own: what a run's `scene.ron` records. Errors name the field inside the config. The
    /// default accepts every config as it is.
    fn check(config: &Self::Config, _scene: &K::Context<'_>) -> Result<Self::Config, ConfigError> {
        Ok(config.clone())
    }
    /// Settings that are valid but make a run say little (a rate far outside what trains, a
    /// budget nobody can spend), each a field inside the config and the sentence `fleet check`
    /// and `fleet run` print after `warning: `. The default has none.
    fn warnings(_config: &Self::Config, _scene: &K::Context<'_>) -> Vec<ConfigError> {
        Vec::new()
    }
}

/// A config of some part, its type erased: to compare, print, serialize and copy it.
pub(super) trait ErasedConfig: Send + Sync {
    fn as_any(&self) -> &dyn Any;
    fn serialized(&self) -> &dyn erased_serde::Serialize;
    fn debug(&self) -> &dyn fmt::Debug;
    fn boxed(&self) -> Box<dyn ErasedConfig>;
}

impl<C: SceneConfig> ErasedConfig for C {
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn serialized(&self) -> &dyn erased_serde::Serialize {
        self
    }
    fn debug(&self) -> &dyn fmt::Debug {
        self
    }
    fn boxed(&self) -> Box<dyn ErasedConfig> {
        Box::new(self.clone())
    }
}

/// What every registered part does alike, for its config erased: read it, check it, warn.
pub(super) trait Common<K: Kind>: Send + Sync {
    fn name(&self) -> &'static str;
    fn read(
        &self,
        deserializer: &mut dyn erased_serde::Deserializer<'_>,
    ) -> Result<Box<dyn ErasedConfig>, erased_serde::Error>;
    /// The config when it is `()`, which a scene writes as the bare name; `None` otherwise.
    fn unit(&self) -> Option<Box<dyn ErasedConfig>>;
    fn check(&self, config: &dyn Any, scene: &K::Context<'_>) -> Result<Box<dyn ErasedConfig>, ConfigError>;
    fn warnings(&self, config: &dyn Any, scene: &K::Context<'_>) -> Vec<ConfigError>;
}

struct CommonOf<P>(std::marker::PhantomData<fn() -> P>);

/// The config of part `P` from its erased form, for a kind's [`Behaviour`](Kind::Behaviour):
/// a behaviour registered for `P` is only ever given `P`'s own config.
pub fn config_of<K: Kind, P: Named<K>>(config: &dyn Any) -> &P::Config {
    config.downcast_ref().expect("invariant: a registered part is given its own config type")
}

impl<K: Kind, P: Named<K>> Common<K> for CommonOf<P> {
    fn name(&self) -> &'static str {
        P::NAME
    }
    fn read(
        &self,
        deserializer: &mut dyn erased_serde::Deserializer<'_>,
    ) -> Result<Box<dyn ErasedConfig>, erased_serde::Error> {
        Ok(Box::new(erased_serde::deserialize::<P::Config>(deserializer)?))
    }
    fn unit(&self) -> Option<Box<dyn ErasedConfig>> {
        (Box::new(()) as Box<dyn Any>).downcast::<P::Config>().ok().map(|c| c as Box<dyn ErasedConfig>)
    }
    fn check(&self, config: &dyn Any, scene: &K::Context<'_>) -> Result<Box<dyn ErasedConfig>, ConfigError> {
        Ok(Box::new(P::check(config_of::<K, P>(config), scene)?))
    }
    fn warnings(&self, config: &dyn Any, scene: &K::Context<'_>) -> Vec<ConfigError> {
        P::warnings(config_of::<K, P>(config), scene)
    }
}

/// A registered part: what it does alike with every other, and what its kind does with it.
pub(super) struct Entry<K: Kind> {
    pub(super) common: Arc<dyn Common<K>>,
    pub(super) behaviour: Arc<K::Behaviour>,
}

impl<K: Kind> Clone for Entry<K> {
    fn clone(&self) -> Self {
        Self { common: self.common.clone(), behaviour: self.behaviour.clone() }
    }
}

impl<K: Kind> Entry<K> {
    pub(super) fn of<P: Named<K>>(behaviour: Arc<K::Behaviour>) -> Self {
        Self { common: Arc::new(CommonOf::<P>(std::marker::PhantomData)), behaviour }
    }
}
