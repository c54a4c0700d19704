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
    if form == Form::Text && unit {
        serializer.serialize_str(name)
    } else if named && unit {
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

/// A config read for a registered part: the part, its config and how the scene wrote it.
pub(super) type Read<K> = (Entry<K>, Box<dyn ErasedConfig>, Form);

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

/// Reads a choice of kind `K`, looking its name up in the registry in scope.
pub(super) struct ChoiceVisitor<K>(std::marker::PhantomData<fn() -> K>);

impl<K> Default for ChoiceVisitor<K> {
    fn default() -> Self {
        Self(std::marker::PhantomData)
    }
}

impl<K: Kind> ChoiceVisitor<K> {
    fn entry<E: de::Error>(&self, name: &str) -> Result<Entry<K>, E> {
        Registry::with_current(|registry| {
            // Outside a scope, a kind's built-in parts are what a scene can name.
            let builtin;
            let registry = match registry {
                Some(registry) => registry,
                None => {
                    builtin = Registry::builtin_of::<K>();
                    if builtin.names::<K>().is_empty() {
                        return Err(E::custom(format!(
                            "no {} is registered to read `{name}` with: read scenes within Registry::scope",
                            K::WHAT
                        )));
                    }
                    &builtin
                }
            };
            registry.entry::<K>(name).ok_or_else(|| {
                let names = registry.names::<K>();
                E::custom(format!(
                    "no {} is registered as `{name}`{}; registered: {}; {}",
                    K::WHAT,
                    crate::suggest::did_you_mean(name, names.iter().copied()),
                    if names.is_empty() { "none".to_owned() } else { names.join(", ") },
                    K::HINT
                ))
            })
        })
    }

    /// The variant `name`: `Custom(name: "…", config: …)` or `Name(config)`.
    fn read_variant<'de, A: VariantAccess<'de>>(self, name: &str, variant: A) -> Result<Read<K>, A::Error> {
        if name == "Custom" {
            return variant.struct_variant(&["name", "config"], CustomVisitor(self));
        }
        let entry = self.entry(name)?;
        if let Some(config) = entry.common.unit() {
            variant.unit_variant()?;
            return Ok((entry, config, Form::Named));
        }
        let config = variant.newtype_variant_seed(ReadSeed(entry.clone()))?;
        Ok((entry, config, Form::Named))
    }
}

impl<'de, K: Kind> Visitor<'de> for ChoiceVisitor<K> {
    type Value = Read<K>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if K::NAMES_AS_TEXT {
            write!(f, "a {} by name: `\"name\"` or `Custom(name: \"…\", config: (…))`", K::WHAT)
        } else {
            write!(f, "an {} by name: `Name(config)` or `Custom(name: \"…\", config: (…))`", K::WHAT)
        }
    }

    fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<Self::Value, A::Error> {
        let (Identifier(name), variant) = data.variant()?;
        self.read_variant(&name, variant)
    }

    /// `"name"` (a kind that [names parts as text](Kind::NAMES_AS_TEXT)): the part with its
    /// config's defaults.
    fn visit_str<E: de::Error>(self, name: &str) -> Result<Self::Value, E> {
        let entry = self.entry(name)?;
        let config = match entry.common.unit() {
            Some(config) => config,
            None => ReadSeed(entry.clone()).deserialize(empty_map::<E>())?,
        };
        Ok((entry, config, Form::Text))
    }

    /// `Custom(name: "…", config: …)` read as a map (a kind that names parts as text reads
    /// any value: the struct's name is not seen).
    fn visit_map<M: MapAccess<'de>>(self, map: M) -> Result<Self::Value, M::Error> {
        CustomVisitor(self).visit_map(map)
    }
}

/// A map of no entries: what reads a config as its type's defaults.
fn empty_map<E: de::Error>() -> de::value::MapDeserializer<'static, std::iter::Empty<((), ())>, E> {
    de::value::MapDeserializer::new(std::iter::empty())
}

pub(super) struct CustomVisitor<K>(pub(super) ChoiceVisitor<K>);

impl<'de, K: Kind> Visitor<'de> for CustomVisitor<K> {
    type Value = Read<K>;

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
        let entry = self.0.entry(&name)?;
        let seed = ReadSeed(entry.clone());
        let config = if let Some(config) = buffered {
            match map.next_key::<Identifier>()? {
                None => seed.deserialize(config).map_err(de::Error::custom)?,
                Some(other) => return Err(de::Error::unknown_field(&other.0, fields)),
            }
        } else {
            match map.next_key::<Identifier>()?.map(|k| k.0).as_deref() {
                Some("config") => {
                    let value = map.next_value_seed(seed)?;
                    match map.next_key::<Identifier>()? {
                        None => value,
                        Some(other) => return Err(de::Error::unknown_field(&other.0, fields)),
                    }
                }
                Some(other) => return Err(de::Error::unknown_field(other, fields)),
                // No config: the config type's own defaults, as `config: ()` would give.
                None => seed.deserialize(empty_map::<M::Error>())?,
            }
        };
        Ok((entry, config, Form::Custom))
    }
}

/// Reads the config of a registered part into its own type.
pub(super) struct ReadSeed<K: Kind>(pub(super) Entry<K>);

impl<'de, K: Kind> DeserializeSeed<'de> for ReadSeed<K> {
    type Value = Box<dyn ErasedConfig>;

    fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<Self::Value, D::Error> {
        let mut erased = <dyn erased_serde::Deserializer>::erase(deserializer);
        self.0.common.read(&mut erased).map_err(de::Error::custom)
    }
}
