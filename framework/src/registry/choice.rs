//! A scene's choice of a registered part of some kind with its typed config, and what every
//! kind does with it alike (name it, check it, compare, print, read and write it).

use super::*;

/// The part of kind `K` a scene names, with its typed config: its `environment`, its `agent`,
/// its `allocation` ([`EnvironmentChoice`], [`AgentChoice`], [`PriorityChoice`]), a corrective
/// study's sampler. What a kind does with a chosen part beyond this is in its own `impl`.
pub struct Choice<K: Kind> {
    entry: Entry<K>,
    config: Box<dyn ErasedConfig>,
    form: Form,
}

/// The environment a scene names, with its typed config.
pub type EnvironmentChoice = Choice<Environments>;

/// The agent a scene names, with its typed config.
pub type AgentChoice = Choice<Agents>;

/// The priority function a scene names (its `allocation`), built-in or a user's, with its typed
/// config.
pub type PriorityChoice = Choice<Priorities>;

impl<K: Kind> Choice<K> {
    /// Part `P` with `config` and what its kind does with it, written as the kind writes a
    /// choice made in code ([`Kind::FORM`]). A kind's own constructor ([`EnvironmentChoice::new`],
    /// say) calls this.
    pub fn of<P: Named<K>>(config: P::Config, behaviour: Arc<K::Behaviour>) -> Self {
        Self::from_parts(Entry::of::<P>(behaviour), Box::new(config), K::FORM)
    }

    pub(super) fn from_parts(entry: Entry<K>, config: Box<dyn ErasedConfig>, form: Form) -> Self {
        Self { entry, config, form }
    }

    /// The name it is registered under.
    pub fn name(&self) -> &'static str {
        self.entry.common.name()
    }

    /// The config, if the part is `P`.
    pub fn config<P: Named<K>>(&self) -> Option<&P::Config> {
        if self.name() != P::NAME {
            return None;
        }
        self.config.as_any().downcast_ref()
    }

    /// The config with its type erased, for the kind's [`Behaviour`](Kind::Behaviour) (which
    /// knows the type).
    pub fn erased_config(&self) -> &dyn Any {
        self.config.as_any()
    }

    /// What the kind does with this part ([`Kind::Behaviour`]).
    pub fn behaviour(&self) -> &K::Behaviour {
        &self.entry.behaviour
    }

    /// `e`, an error of a field inside the config, with the field as the scene wrote it (under
    /// `config` for `Custom(…)`).
    pub fn within(&self, e: ConfigError) -> ConfigError {
        self.form.within(e)
    }

    /// The config checked in its `scene` ([`Named::check`], then the kind's own checks:
    /// [`Kind::validate`]), and resolved against the scene's directory. Errors name the field as
    /// the scene wrote it (under `config` for `Custom(…)`).
    pub fn check(&self, scene: &K::Context<'_>) -> Result<Self, ConfigError> {
        let config = self.entry.common.check(self.config.as_any(), scene).map_err(|e| self.within(e))?;
        K::validate(&self.entry.behaviour, config.as_any(), scene).map_err(|e| self.within(e))?;
        Ok(Self { entry: self.entry.clone(), config, form: self.form })
    }

    /// What the part warns of in its `scene` ([`Named::warnings`]), each field as the scene
    /// wrote it (under `config` for `Custom(…)`).
    pub fn warnings(&self, scene: &K::Context<'_>) -> Vec<ConfigError> {
        let warnings = self.entry.common.warnings(self.config.as_any(), scene);
        warnings.into_iter().map(|e| self.within(e)).collect()
    }
}

impl<K: Kind> Clone for Choice<K> {
    fn clone(&self) -> Self {
        Self { entry: self.entry.clone(), config: self.config.boxed(), form: self.form }
    }
}

impl<K: Kind> PartialEq for Choice<K> {
    fn eq(&self, other: &Self) -> bool {
        // Same registered name, same config: compared as their serialized form, which is what a
        // scene is.
        self.name() == other.name()
            && serde_json::to_value(self.config.serialized()).ok()
                == serde_json::to_value(other.config.serialized()).ok()
    }
}

impl<K: Kind> fmt::Debug for Choice<K> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple(self.name()).field(self.config.debug()).finish()
    }
}

impl<K: Kind> Serialize for Choice<K> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let unit = self.config.as_any().is::<()>();
        serialize_choice(self.name(), self.form, unit, self.config.serialized(), serializer)
    }
}

impl<'de, K: Kind> Deserialize<'de> for Choice<K> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let visitor = ChoiceVisitor::<K>::default();
        let (entry, config, form) = if K::NAMES_AS_TEXT {
            deserializer.deserialize_any(visitor)?
        } else {
            deserializer.deserialize_enum(K::WHAT, &[], visitor)?
        };
        Ok(Self::from_parts(entry, config, form))
    }
}
