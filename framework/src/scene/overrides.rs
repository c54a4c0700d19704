//! `--set PATH=VALUE` overrides: a value parsed from its text and written into the scene's
//! value tree at its dotted path, through enum variants and list items.

use super::*;

/// Applies `PATH=VALUE` overrides to a parsed scene; the result is deserialized again, so every
/// check a scene file gets applies to overridden values too.
pub fn apply_overrides<S: DeserializeOwned + Serialize>(
    scene: S,
    overrides: &[String],
) -> Result<S, SceneError> {
    if overrides.is_empty() {
        return Ok(scene);
    }
    let mut tree = serde_json::to_value(&scene).expect("invariant: scenes serialize to a value tree");
    let mut paths = Vec::with_capacity(overrides.len());
    // Fields the scene did not have: (path, assignment, why it may be no field).
    let mut added: Vec<(&str, &String, String)> = Vec::new();
    for assignment in overrides {
        let error = |field: &str, message: String| SceneError::Override {
            assignment: assignment.clone(),
            field: field.to_owned(),
            message,
        };
        let (path, raw) = assignment
            .split_once('=')
            .ok_or_else(|| error("", "expected PATH=VALUE, e.g. fleet.humans=1".into()))?;
        let path = path.trim();
        if path.is_empty() {
            return Err(error("", "the path before `=` is empty".into()));
        }
        let parsed = parse_value(raw.trim());
        // A field the scene leaves out while unset (`None`, an empty list: not written) can
        // still be set, at any depth; whether it is a field at all is known only when the
        // scene is read back.
        let (slot, absent) = locate_for_set(&mut tree, path).map_err(|m| error(path, m))?;
        // A text field takes its text without quotes too (`environment.listen=tcp/…:7448`):
        // what does not read as a value is that text. (A unit variant is a text too, and a
        // value that reads, `Steady(x: 0.1)`, stays the value it reads as.)
        let value = match (parsed, &*slot) {
            (Err(_), Value::String(_)) => Value::String(raw.trim().to_owned()),
            (parsed, _) => parsed.map_err(|m| error(path, m))?,
        };
        *slot = value;
        if let Some(no_field) = absent {
            added.push((path, assignment, no_field));
        }
        paths.push(path);
    }
    // All overrides apply together (`robots` may be raised before `humans`); an error names the
    // overrides that touch the offending field. A field added above that the scene's types do not
    // have is refused, whether they say so (`deny_unknown_fields`) or would ignore it.
    let refuse_added = |(path, assignment, no_field): &(&str, &String, String)| SceneError::Override {
        assignment: (*assignment).clone(),
        field: (*path).to_owned(),
        message: no_field.clone(),
    };
    let mut ignored = Vec::new();
    let mut note_ignored = |p: serde_ignored::Path| ignored.push(without_variants(&p.to_string()));
    let read =
        serde_path_to_error::deserialize::<_, S>(serde_ignored::Deserializer::new(tree, &mut note_ignored));
    if let Some(unknown) = added.iter().find(|(path, ..)| ignored.iter().any(|i| i == path)) {
        return Err(refuse_added(unknown));
    }
    read.map_err(|e| {
        let field = field_path(e.path());
        // serde names an unknown field's struct, or the field itself.
        let plain = without_variants(&field);
        let names_added = |path: &&str| {
            *path == plain || path.rsplit_once('.').map_or(plain.is_empty(), |(parent, _)| parent == plain)
        };
        if e.inner().to_string().starts_with("unknown field")
            && let Some(unknown) = added.iter().find(|(path, ..)| names_added(path))
        {
            return refuse_added(unknown);
        }
        let related = |p: &str| {
            field.is_empty()
                || p == field
                || p.starts_with(&format!("{field}."))
                || field.starts_with(&format!("{p}."))
        };
        let mut blamed: Vec<&str> =
            overrides.iter().zip(&paths).filter(|(_, p)| related(p)).map(|(o, _)| o.as_str()).collect();
        if blamed.is_empty() {
            blamed = overrides.iter().map(String::as_str).collect();
        }
        SceneError::Override {
            assignment: blamed.join(" --set "),
            field,
            message: crate::suggest::reworded(&plain_types(&e.into_inner().to_string())),
        }
    })
}

/// The value of a scene's field at a dotted `--set` path (variants stepped through), as JSON.
pub fn value_at<S: Serialize>(scene: &S, path: &str) -> Result<Value, crate::ConfigError> {
    let mut tree = serde_json::to_value(scene).expect("invariant: scenes serialize to a value tree");
    locate(&mut tree, path).map(|v| v.take()).map_err(|message| crate::ConfigError::new(path, message))
}

/// The dotted path of a field, without enum variant names, as `--set` takes it; a `?` where
/// the parser knew only the parent stays (the syntax errors name the field from the text).
pub(super) fn field_path(path: &serde_path_to_error::Path) -> String {
    let p = path.to_string();
    if p == "." {
        return String::new();
    }
    p.split('.').filter(|s| !s.starts_with(|c: char| c.is_ascii_uppercase())).collect::<Vec<_>>().join(".")
}

/// A dotted path as `serde_ignored` prints it (`.` for the root, `?` for `Some` and newtype
/// wrappers, type-named segments for variants), as `--set` spells it.
pub(super) fn without_variants(path: &str) -> String {
    path.split('.')
        .filter(|s| !s.is_empty() && *s != "?" && !s.starts_with(|c: char| c.is_ascii_uppercase()))
        .collect::<Vec<_>>()
        .join(".")
}

/// Like [`locate`], for a value about to be set: a last segment the scene does not have is
/// added to its struct, with what to say should it turn out to be no field.
pub(super) fn locate_for_set<'a>(
    tree: &'a mut Value,
    path: &str,
) -> Result<(&'a mut Value, Option<String>), String> {
    let (parent, walked, last) = match path.rsplit_once('.') {
        Some((walked, last)) => (locate(tree, walked)?, walked, last),
        None => (tree, "", path),
    };
    let node = through_variants(parent, last);
    let absent = match &*node {
        Value::Object(map) if !last.is_empty() && !map.contains_key(last) => {
            Some(no_field(walked, last, map))
        }
        _ => None,
    };
    match (node, absent) {
        (Value::Object(map), Some(no_field)) => {
            Ok((map.entry(last.to_owned()).or_insert(Value::Null), Some(no_field)))
        }
        (node, _) => step_into(node, last, walked).map(|v| (v, None)),
    }
}

/// Finds the value at a dotted path. Enum variants are stepped through, so `environment.map`
/// reaches the field `map` of `environment: Navigation((map: …))`.
pub(super) fn locate<'a>(tree: &'a mut Value, path: &str) -> Result<&'a mut Value, String> {
    let mut node = tree;
    let mut walked = String::new();
    for segment in path.split('.') {
        if segment.is_empty() {
            return Err(format!("empty segment in path `{path}`"));
        }
        node = step_into(node, segment, &walked)?;
        if !walked.is_empty() {
            walked.push('.');
        }
        walked.push_str(segment);
    }
    Ok(node)
}

/// What is said of a field `segment` that the struct at `walked` does not have.
pub(super) fn no_field(walked: &str, segment: &str, map: &serde_json::Map<String, Value>) -> String {
    let known: Vec<&str> = map.keys().map(String::as_str).collect();
    crate::suggest::unknown_field(&here(walked), segment, &known)
}

pub(super) fn here(walked: &str) -> String {
    if walked.is_empty() { "the scene".to_owned() } else { format!("`{walked}`") }
}

/// Steps through externally tagged enum variants (one key, named like a type, not `segment`
/// itself) to the value they hold.
pub(super) fn through_variants<'a>(node: &'a mut Value, segment: &str) -> &'a mut Value {
    let is_variant = |v: &Value| {
        v.as_object().is_some_and(|m| {
            m.len() == 1 && m.keys().all(|k| k != segment && k.starts_with(|c: char| c.is_ascii_uppercase()))
        })
    };
    let mut node = node;
    while is_variant(node) {
        node = node.as_object_mut().and_then(|m| m.values_mut().next()).expect("checked: one entry");
    }
    node
}

pub(super) fn step_into<'a>(
    node: &'a mut Value,
    segment: &str,
    walked: &str,
) -> Result<&'a mut Value, String> {
    let here = here(walked);
    match through_variants(node, segment) {
        Value::Object(map) => {
            if map.contains_key(segment) {
                Ok(map.get_mut(segment).expect("checked: key exists"))
            } else {
                Err(no_field(walked, segment, map))
            }
        }
        Value::Array(items) => {
            let len = items.len();
            let k: usize = segment
                .parse()
                .map_err(|_| format!("{here} is a list: index it with a number, not `{segment}`"))?;
            items.get_mut(k).ok_or_else(|| format!("index {k} is out of range: {here} has {len} items"))
        }
        _ => Err(format!("{here} is a single value and has no field `{segment}`")),
    }
}

/// Reads an override's value: RON data (numbers, booleans, strings, lists, structs), a bare
/// identifier for a unit variant (`Idle`), or `Variant(…)` for a variant with content.
pub(super) fn parse_value(raw: &str) -> Result<Value, String> {
    if raw.is_empty() {
        return Err("the value after `=` is empty".into());
    }
    let lexed = ron_text::lex(raw);
    let mut parser = ValueParser { tokens: &lexed.tokens, next: 0, raw, depth: 0 };
    let value = parser.value()?;
    if let Some(extra) = parser.tokens.get(parser.next) {
        return Err(format!("`{raw}` is not a valid value: `{}` after its end", extra.text));
    }
    Ok(value)
}

/// A `--set` value as the JSON tree the scene serializes to, enum variants by name at any depth
/// (`Some(Fixed(9))`, `[(humans: 2, teleop: Noise(0.5))]`), as RON writes them.
pub(super) struct ValueParser<'t, 'a> {
    tokens: &'t [ron_text::Token<'a>],
    next: usize,
    raw: &'a str,
    /// Brackets open around the value being read.
    depth: usize,
}

/// The deepest nesting of brackets a value may have (as RON's own parser allows): deeper ones
/// are refused rather than read by a recursion that could exhaust the stack.
pub(super) const MAX_DEPTH: usize = 128;

impl ValueParser<'_, '_> {
    fn invalid(&self, why: &str) -> String {
        format!("`{}` is not a valid value: {why}", self.raw)
    }

    fn peek(&self) -> Option<ron_text::Kind> {
        self.tokens.get(self.next).map(|t| t.kind)
    }

    fn expect(&mut self, kind: ron_text::Kind, what: &str) -> Result<(), String> {
        if self.peek() == Some(kind) {
            self.next += 1;
            Ok(())
        } else {
            Err(self.invalid(&format!("expected {what}")))
        }
    }

    fn value(&mut self) -> Result<Value, String> {
        if self.depth >= MAX_DEPTH {
            return Err(self.invalid(&format!("brackets nest deeper than {MAX_DEPTH} levels")));
        }
        self.depth += 1;
        let value = self.value_inside();
        self.depth -= 1;
        value
    }

    fn value_inside(&mut self) -> Result<Value, String> {
        use ron_text::Kind;
        let token = *self.tokens.get(self.next).ok_or_else(|| self.invalid("a value is missing"))?;
        self.next += 1;
        match token.kind {
            Kind::Open('[') => {
                let mut items = Vec::new();
                while self.peek() != Some(Kind::Close(']')) {
                    items.push(self.value()?);
                    if self.peek() != Some(Kind::Close(']')) {
                        self.expect(Kind::Punct(','), "`,` or `]`")?;
                    }
                }
                self.next += 1;
                Ok(Value::Array(items))
            }
            Kind::Open('{') => {
                let mut map = serde_json::Map::new();
                while self.peek() != Some(Kind::Close('}')) {
                    let key = match self.value()? {
                        Value::String(key) => key,
                        other => return Err(self.invalid(&format!("map keys must be names, got {other}"))),
                    };
                    self.expect(Kind::Punct(':'), "`:` after a map key")?;
                    map.insert(key, self.value()?);
                    if self.peek() != Some(Kind::Close('}')) {
                        self.expect(Kind::Punct(','), "`,` or `}`")?;
                    }
                }
                self.next += 1;
                Ok(Value::Object(map))
            }
            Kind::Open('(') => self.group(),
            Kind::Word if self.peek() == Some(Kind::Open('(')) => {
                // `Some(x)` is x; any other `Name(…)` is the variant `Name` holding what is inside.
                self.next += 1;
                let inner = self.group()?;
                if token.text == "Some" {
                    Ok(inner)
                } else {
                    Ok(Value::Object([(token.text.to_owned(), inner)].into_iter().collect()))
                }
            }
            Kind::Word => match token.text {
                "true" => Ok(Value::Bool(true)),
                "false" => Ok(Value::Bool(false)),
                "None" => Ok(Value::Null),
                word if word.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_')
                    && !matches!(word, "inf" | "NaN") =>
                {
                    // A unit variant, by name.
                    Ok(Value::String(word.to_owned()))
                }
                word => {
                    let value: ron::Value =
                        ron::from_str(word).map_err(|e| self.invalid(&e.code.to_string()))?;
                    ron_to_json(value)
                }
            },
            Kind::Str => {
                let text: String =
                    ron::from_str(token.text).map_err(|e| self.invalid(&e.code.to_string()))?;
                Ok(Value::String(text))
            }
            Kind::Open(c) | Kind::Close(c) | Kind::Punct(c) => {
                Err(self.invalid(&format!("unexpected `{c}`")))
            }
        }
    }

    /// After a `(`: a struct's named fields (an object), one value (itself: a newtype variant's
    /// content, or a value in brackets), several (an array), or none (unit).
    fn group(&mut self) -> Result<Value, String> {
        use ron_text::Kind;
        let named = self.peek() == Some(Kind::Word)
            && self.tokens.get(self.next + 1).map(|t| t.kind) == Some(Kind::Punct(':'));
        let mut fields = serde_json::Map::new();
        let mut items = Vec::new();
        while self.peek() != Some(Kind::Close(')')) {
            if named {
                let name =
                    self.tokens.get(self.next).filter(|t| t.kind == Kind::Word).map(|t| t.text.to_owned());
                let name = name.ok_or_else(|| self.invalid("expected a field name"))?;
                self.next += 1;
                self.expect(Kind::Punct(':'), &format!("`:` after `{name}`"))?;
                fields.insert(name, self.value()?);
            } else {
                items.push(self.value()?);
            }
            if self.peek() != Some(Kind::Close(')')) {
                self.expect(Kind::Punct(','), "`,` or `)`")?;
            }
        }
        self.next += 1;
        Ok(match (named, items.len()) {
            (true, _) => Value::Object(fields),
            (false, 0) => Value::Null,
            (false, 1) => items.pop().expect("one item"),
            (false, _) => Value::Array(items),
        })
    }
}

pub(super) fn ron_to_json(value: ron::Value) -> Result<Value, String> {
    Ok(match value {
        ron::Value::Bool(b) => Value::Bool(b),
        ron::Value::Char(c) => Value::String(c.to_string()),
        ron::Value::String(s) => Value::String(s),
        ron::Value::Unit | ron::Value::Option(None) => Value::Null,
        ron::Value::Option(Some(v)) => ron_to_json(*v)?,
        ron::Value::Seq(items) => Value::Array(items.into_iter().map(ron_to_json).collect::<Result<_, _>>()?),
        ron::Value::Map(map) => {
            let mut out = serde_json::Map::new();
            for (k, v) in map {
                let key = match k {
                    ron::Value::String(s) => s,
                    other => return Err(format!("map keys must be names, got {other:?}")),
                };
                out.insert(key, ron_to_json(v)?);
            }
            Value::Object(out)
        }
        ron::Value::Number(n) => {
            let json = match n {
                ron::value::Number::F32(f) => serde_json::Number::from_f64(f64::from(f.get())),
                ron::value::Number::F64(f) => serde_json::Number::from_f64(f.get()),
                other => {
                    let text = ron::to_string(&other).map_err(|e| e.to_string())?;
                    serde_json::from_str::<serde_json::Number>(&text).ok()
                }
            };
            Value::Number(json.ok_or_else(|| "numbers must be finite".to_owned())?)
        }
        ron::Value::Bytes(_) => return Err("byte strings are not scene values".into()),
    })
}
