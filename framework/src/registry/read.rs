//! Reading and writing a choice as a scene holds it: `Name(config)` or
//! `Custom(name: "…", config: (…))`, the config read straight into its registered type.

use super::*;

/// As the scene wrote it: `Name(config)` (when the name is a RON identifier), or
/// `Custom(name: "…", config: …)`.
pub(super) fn serialize_choice<S: Serializer>(
    name: &'static str,
    form: Form,
    unit: bool,
    config: &dyn erased_serde::Serialize,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    let named = form == Form::Named && is_identifier(name) && name != "Custom";
    if named && unit {
        serializer.serialize_unit_variant("Choice", 0, name)
    } else if named {
        serializer.serialize_newtype_variant("Choice", 0, name, config)
    } else {
        let mut variant = serializer.serialize_struct_variant("Choice", 0, "Custom", 2)?;
        variant.serialize_field("name", name)?;
        variant.serialize_field("config", config)?;
        variant.end()
    }
}

pub(super) fn is_identifier(s: &str) -> bool {
    s.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_')
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// Reads a config of the type registered under a name.
pub(super) trait Reader<T: ?Sized>: Send + Sync {
    fn read(
        &self,
        deserializer: &mut dyn erased_serde::Deserializer<'_>,
    ) -> Result<Box<T>, erased_serde::Error>;
    /// The choice when its config is `()`, which a scene writes as the bare name
    /// (`allocation: BehaviorCloning`); `None` for a config with values.
    fn unit(&self) -> Option<Box<T>>;
}

/// `()` as a value of the config type `C`, if `C` is `()`.
pub(super) fn unit_config<C: SceneConfig>() -> Option<C> {
    (Box::new(()) as Box<dyn Any>).downcast::<C>().ok().map(|c| *c)
}

pub(super) struct ReadEnvironment<E>(pub(super) std::marker::PhantomData<fn() -> E>);

pub(super) struct ReadAgent<A>(pub(super) std::marker::PhantomData<fn() -> A>);

pub(super) struct ReadPriority<P>(pub(super) std::marker::PhantomData<fn() -> P>);

impl<P: NamedPriority> Reader<dyn PrioritySetup> for ReadPriority<P> {
    fn read(
        &self,
        deserializer: &mut dyn erased_serde::Deserializer<'_>,
    ) -> Result<Box<dyn PrioritySetup>, erased_serde::Error> {
        Ok(Box::new(PriorityOf::<P>(erased_serde::deserialize(deserializer)?)))
    }
    fn unit(&self) -> Option<Box<dyn PrioritySetup>> {
        unit_config::<P::Config>().map(|c| Box::new(PriorityOf::<P>(c)) as Box<dyn PrioritySetup>)
    }
}

impl<E: NamedEnvironment> Reader<dyn EnvironmentSetup> for ReadEnvironment<E> {
    fn read(
        &self,
        deserializer: &mut dyn erased_serde::Deserializer<'_>,
    ) -> Result<Box<dyn EnvironmentSetup>, erased_serde::Error> {
        Ok(Box::new(EnvironmentOf::<E>(erased_serde::deserialize(deserializer)?)))
    }
    fn unit(&self) -> Option<Box<dyn EnvironmentSetup>> {
        unit_config::<E::Config>().map(|c| Box::new(EnvironmentOf::<E>(c)) as Box<dyn EnvironmentSetup>)
    }
}

impl<A: NamedAgent> Reader<dyn AgentSetup> for ReadAgent<A> {
    fn read(
        &self,
        deserializer: &mut dyn erased_serde::Deserializer<'_>,
    ) -> Result<Box<dyn AgentSetup>, erased_serde::Error> {
        Ok(Box::new(AgentOf::<A>(erased_serde::deserialize(deserializer)?)))
    }
    fn unit(&self) -> Option<Box<dyn AgentSetup>> {
        unit_config::<A::Config>().map(|c| Box::new(AgentOf::<A>(c)) as Box<dyn AgentSetup>)
    }
}

pub(super) type SharedReader<T> = Arc<dyn Reader<T>>;

pub(super) type Table<T> = BTreeMap<&'static str, SharedReader<T>>;

/// A variant or field name, read as an identifier (RON writes them unquoted).
pub(super) struct Identifier(pub(super) String);

impl<'de> Deserialize<'de> for Identifier {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct IdentifierVisitor;
        impl Visitor<'_> for IdentifierVisitor {
            type Value = Identifier;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "a name")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Identifier, E> {
                Ok(Identifier(v.to_owned()))
            }
        }
        deserializer.deserialize_identifier(IdentifierVisitor)
    }
}

pub(super) struct ChoiceVisitor<T: ?Sized + 'static> {
    pub(super) what: &'static str,
    pub(super) hint: &'static str,
    pub(super) table: fn(&Registry, &str) -> Option<SharedReader<T>>,
    pub(super) names: fn(&Registry) -> Vec<&'static str>,
}

impl<T: ?Sized + 'static> ChoiceVisitor<T> {
    fn reader<E: de::Error>(&self, name: &str) -> Result<SharedReader<T>, E> {
        Registry::with_current(|registry| {
            let Some(registry) = registry else {
                return Err(E::custom(format!(
                    "no {} is registered to read `{name}` with: read scenes within Registry::scope",
                    self.what
                )));
            };
            (self.table)(registry, name).ok_or_else(|| {
                let names = (self.names)(registry);
                E::custom(format!(
                    "no {} is registered as `{name}`{}; registered: {}; {}",
                    self.what,
                    crate::suggest::did_you_mean(name, names.iter().copied()),
                    if names.is_empty() { "none".to_owned() } else { names.join(", ") },
                    self.hint
                ))
            })
        })
    }
}

impl<T: ?Sized + 'static> ChoiceVisitor<T> {
    /// The variant `name`: `Custom(name: "…", config: …)` or `Name(config)`.
    fn read_variant<'de, A: VariantAccess<'de>>(
        self,
        name: &str,
        variant: A,
    ) -> Result<(Box<T>, Form), A::Error> {
        if name == "Custom" {
            return Ok((variant.struct_variant(&["name", "config"], CustomVisitor(self))?, Form::Custom));
        }
        let reader = self.reader(name)?;
        if let Some(choice) = reader.unit() {
            variant.unit_variant()?;
            return Ok((choice, Form::Named));
        }
        Ok((variant.newtype_variant_seed(ReadSeed(reader))?, Form::Named))
    }
}

impl<'de, T: ?Sized + 'static> Visitor<'de> for ChoiceVisitor<T> {
    type Value = (Box<T>, Form);

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "an {} by name: `Name(config)` or `Custom(name: \"…\", config: (…))`", self.what)
    }

    fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<Self::Value, A::Error> {
        let (Identifier(name), variant) = data.variant()?;
        self.read_variant(&name, variant)
    }
}

pub(super) struct CustomVisitor<T: ?Sized + 'static>(pub(super) ChoiceVisitor<T>);

impl<'de, T: ?Sized + 'static> Visitor<'de> for CustomVisitor<T> {
    type Value = Box<T>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "`Custom(name: \"…\", config: (…))`")
    }

    fn visit_map<M: MapAccess<'de>>(self, mut map: M) -> Result<Self::Value, M::Error> {
        let fields = &["name", "config"];
        let mut buffered = None;
        let name: String = loop {
            match map.next_key::<Identifier>()?.map(|k| k.0).as_deref() {
                Some("name") => break map.next_value()?,
                // Value trees with sorted keys (an override's) put `config` first: it is kept
                // until the name says which type reads it. A scene file writes `name` first.
                Some("config") if buffered.is_none() => {
                    buffered = Some(map.next_value::<serde_json::Value>()?)
                }
                Some(other) => return Err(de::Error::unknown_field(other, fields)),
                None => return Err(de::Error::missing_field("name")),
            }
        };
        let reader = self.0.reader(&name)?;
        if let Some(config) = buffered {
            return match map.next_key::<Identifier>()? {
                None => ReadSeed(reader).deserialize(config).map_err(de::Error::custom),
                Some(other) => Err(de::Error::unknown_field(&other.0, fields)),
            };
        }
        match map.next_key::<Identifier>()?.map(|k| k.0).as_deref() {
            Some("config") => {
                let value = map.next_value_seed(ReadSeed(reader))?;
                match map.next_key::<Identifier>()? {
                    None => Ok(value),
                    Some(other) => Err(de::Error::unknown_field(&other.0, fields)),
                }
            }
            Some(other) => Err(de::Error::unknown_field(other, fields)),
            // No config: the config type's own defaults, as `config: ()` would give.
            None => ReadSeed(reader)
                .deserialize(de::value::MapDeserializer::<_, M::Error>::new(std::iter::empty::<((), ())>())),
        }
    }
}

pub(super) struct ReadSeed<T: ?Sized + 'static>(pub(super) SharedReader<T>);

impl<'de, T: ?Sized + 'static> DeserializeSeed<'de> for ReadSeed<T> {
    type Value = Box<T>;

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<Self::Value, D::Error> {
        let mut erased = <dyn erased_serde::Deserializer>::erase(deserializer);
        self.0.read(&mut erased).map_err(de::Error::custom)
    }
}
