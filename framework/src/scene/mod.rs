//! Loading scenes: RON files with errors that name the file, line, column and field, and
//! `--set PATH=VALUE` overrides applied to the parsed value.
//!
//! A scene type is any `serde` type; put `#[serde(deny_unknown_fields)]` on every struct and enum
//! of it so a typo is an error, and validate values in `try_from` conversions so bad values are
//! rejected with the position of the field.

mod overrides;
mod position;

use overrides::*;
pub use overrides::{apply_overrides, value_at};
pub use position::{locate_field, place_error};

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::ron_text;

/// Why a scene was rejected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SceneError {
    /// The file could not be read.
    Read {
        /// The scene file.
        path: PathBuf,
        /// The operating system's reason.
        reason: String,
    },
    /// The file is not a valid scene.
    Parse {
        /// The scene file.
        path: PathBuf,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// Dotted path of the field, empty at the top level.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// An override is malformed or makes the scene invalid.
    Override {
        /// The `PATH=VALUE` as given.
        assignment: String,
        /// Dotted path of the offending field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A value is well-formed but not usable (checked after parsing, e.g. a file it names).
    Invalid {
        /// The scene file.
        path: PathBuf,
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        message: String,
    },
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SceneError::Read { path, reason } => {
                write!(f, "cannot read scene {}: {reason}", path.display())
            }
            SceneError::Parse { path, line, column, field, message } => {
                write!(f, "{}:{line}:{column}: ", path.display())?;
                if !field.is_empty() {
                    write!(f, "field `{field}`: ")?;
                }
                write!(f, "{message}")
            }
            SceneError::Override { assignment, field, message } => {
                write!(f, "--set {assignment}: ")?;
                if !field.is_empty() {
                    write!(f, "field `{field}`: ")?;
                }
                write!(f, "{message}")
            }
            SceneError::Invalid { path, field, message } => {
                write!(f, "{}: field `{field}`: {message}", path.display())
            }
        }
    }
}

impl std::error::Error for SceneError {}

/// Reads and parses the scene at `path`, then applies `overrides` (`PATH=VALUE` each).
pub fn load<S: DeserializeOwned + Serialize>(path: &Path, overrides: &[String]) -> Result<S, SceneError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| SceneError::Read { path: path.to_owned(), reason: e.to_string() })?;
    let scene = parse(path, &text)?;
    apply_overrides(scene, overrides)
}

/// Parses scene `text` (read from `path`, for the messages).
pub fn parse<S: DeserializeOwned>(path: &Path, text: &str) -> Result<S, SceneError> {
    let spanned = |e: ron::error::SpannedError, field: String| {
        let lexed = ron_text::lex(text);
        let (mut line, mut column) = (e.span.start.line, e.span.start.col);
        // The parser stops after the comments it skipped: the mistake is at the next token.
        let next = lexed.at_token(lexed.offset(line, column)).copied();
        if let Some(token) = next {
            (line, column) = (token.line, token.column);
        }
        let (mut field, message) = explain(&e.code, text, &lexed, (line, column), field);
        // A struct's own check ("`hard_reset` must be at least 1") fails at its closing bracket:
        // point at the field it names, inside that struct.
        if let Some(key) = checked_field(&lexed, &message, (line, column)) {
            (line, column) = (key.line, key.column);
            field = if field.is_empty() { key.text.to_owned() } else { format!("{field}.{}", key.text) };
        }
        SceneError::Parse { path: path.to_owned(), line, column, field, message }
    };
    // `Some(…)` may be left out: `train_after: 0` reads as `Some(0)`.
    let options = ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME);
    let mut de =
        ron::Deserializer::from_str_with_options(text, &options).map_err(|e| spanned(e, String::new()))?;
    let value = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let field = field_path(e.path());
        let code = e.into_inner();
        spanned(de.span_error(code), field)
    })?;
    de.end().map_err(|code| spanned(de.span_error(code), String::new()))?;
    Ok(value)
}

/// The key token of the field a struct's check names at the start of its `message`
/// (``"`hard_reset` must be …"``), where the error sits at that struct's closing bracket and the
/// struct writes the field.
fn checked_field<'a>(
    lexed: &ron_text::Lexed<'a>,
    message: &str,
    (line, column): (usize, usize),
) -> Option<ron_text::Token<'a>> {
    let name = message.strip_prefix('`')?.split_once('`')?.0;
    if name.is_empty() || !name.chars().all(|c| c.is_alphanumeric() || c == '_') {
        return None;
    }
    let offset = lexed.offset(line, column);
    let at = lexed.tokens.iter().position(|t| t.start >= offset)?;
    if !matches!(lexed.tokens[at].kind, ron_text::Kind::Close(_)) {
        return None;
    }
    let open = *lexed.open_at(offset).last()?;
    // The struct's own keys: depth 0 inside it, followed by `:`.
    let mut depth = 0usize;
    for i in open + 1..at {
        match lexed.tokens[i].kind {
            ron_text::Kind::Open(_) => depth += 1,
            ron_text::Kind::Close(_) => depth = depth.saturating_sub(1),
            ron_text::Kind::Word
                if depth == 0
                    && lexed.tokens[i].text == name
                    && lexed.tokens.get(i + 1).is_some_and(|t| t.kind == ron_text::Kind::Punct(':')) =>
            {
                return Some(lexed.tokens[i]);
            }
            _ => {}
        }
    }
    None
}

/// The syntax error `code` at `line`:`column` of `text`, in the words of the scene: the value at
/// fault quoted and what the field takes, the field's own name where the parser only knew its
/// parent (`fleet.?` for `robots: 100.5`).
fn explain(
    code: &ron::Error,
    text: &str,
    lexed: &ron_text::Lexed<'_>,
    (line, column): (usize, usize),
    field: String,
) -> (String, String) {
    let line_text = text.lines().nth(line.saturating_sub(1)).unwrap_or_default();
    let chars: Vec<char> = line_text.chars().collect();
    let at = column.saturating_sub(1).min(chars.len());
    let delimiter = |c: &char| c.is_whitespace() || ",()[]:".contains(*c);
    // The token at the position, or the one just before it.
    let (mut start, mut end) = (at, at);
    while start > 0 && !delimiter(&chars[start - 1]) {
        start -= 1;
    }
    while end < chars.len() && !delimiter(&chars[end]) {
        end += 1;
    }
    let token: String = chars[start..end].iter().collect();
    // The key before the token (`robots` of `robots: 100.5`).
    let before: String = chars[..start].iter().collect();
    let key = before
        .trim_end()
        .strip_suffix(':')
        .map(|b| {
            b.trim_end().chars().rev().take_while(|c| c.is_alphanumeric() || *c == '_').collect::<String>()
        })
        .map(|k| k.chars().rev().collect::<String>())
        .filter(|k| !k.is_empty());
    let parent = field.trim_end_matches('?').trim_end_matches('.').to_owned();
    let with_key = |key: &Option<String>| match (key, field.ends_with('?')) {
        (Some(k), true) if parent.is_empty() => k.clone(),
        (Some(k), true) => format!("{parent}.{k}"),
        _ => parent.clone(),
    };
    let number = |t: &str| t.parse::<f64>().is_ok();
    // By the message, not the variant: a config read through a registered type (an
    // environment's, an agent's) carries the parser's error as its text.
    let message = code.to_string();
    match message.as_str() {
        "Expected comma" if number(&token) && token.contains('.') => (
            with_key(&key),
            format!(
                "`{token}` is not a whole number, which this field takes (e.g. `{}`)",
                token.split('.').next().unwrap_or("1")
            ),
        ),
        "Expected comma" if !token.is_empty() => (
            with_key(&key),
            format!("expected `,` or a closing `)` before `{token}`: is a comma or a bracket missing?"),
        ),
        "Expected comma" => {
            // At the end of the file: a bracket opened earlier is still open.
            let open = lexed.open_at(lexed.offset(line, column)).first().map(|&i| lexed.describe_open(i));
            let open = open.map(|o| format!(" ({o} is still open)")).unwrap_or_default();
            (
                with_key(&key),
                format!("expected `,` or a closing `)` here{open}: is a comma or a bracket missing before?"),
            )
        }
        m if m.starts_with("Expected ") && m != "Expected comma" && !m.starts_with("Expected closing") => {
            // The value itself where the parser points at the space before it.
            let (token, end) = match token.is_empty() {
                false => (token.clone(), end),
                true => {
                    let from = (at..chars.len()).find(|&i| !chars[i].is_whitespace()).unwrap_or(chars.len());
                    let to = (from..chars.len()).find(|&i| delimiter(&chars[i])).unwrap_or(chars.len());
                    (chars[from..to].iter().collect::<String>(), to)
                }
            };
            let what = match m.trim_start_matches("Expected ") {
                "integer" => "a whole number".to_owned(),
                "float" => "a number".to_owned(),
                "boolean" => "`true` or `false`".to_owned(),
                "string" => "a string in double quotes".to_owned(),
                other => other.to_owned(),
            };
            // A field's name where a list takes its next value: the list's `]` is missing.
            let offset = lexed.offset(line, column);
            let list = lexed.open_at(offset).last().copied().filter(|&i| {
                lexed.tokens[i].kind == ron_text::Kind::Open('[') && lexed.tokens[i].line < line
            });
            let is_key = chars[end..].iter().find(|c| !c.is_whitespace()) == Some(&':');
            match list {
                Some(i) if is_key => {
                    let list_field = parent.rsplit_once('[').map_or(parent.as_str(), |(f, _)| f).to_owned();
                    (
                        list_field,
                        format!(
                            "`{token}` is a field where the list takes its next value: a `]` is missing before it ({} is still open)",
                            lexed.describe_open(i)
                        ),
                    )
                }
                _ if token.is_empty() => (with_key(&key), plain_types(&without_type_names(m))),
                _ => {
                    let unquoted = token.trim_matches('"');
                    let hint = if token.starts_with('"') && number(unquoted) {
                        format!(" (write it without quotes: `{unquoted}`)")
                    } else {
                        String::new()
                    };
                    (with_key(&key), format!("expected {what}, found `{token}`{hint}"))
                }
            }
        }
        "Integer is out of bounds" => {
            (with_key(&key), format!("`{token}` is out of range: this field takes a whole number from 0 up"))
        }
        m if m.starts_with("Invalid digit") => {
            (with_key(&key), format!("`{token}` is not a number: this field takes a whole number"))
        }
        "Unexpected end of RON" => {
            (parent, "the file ends before every `(` or `[` is closed: a `)` or `]` is missing".to_owned())
        }
        m if m.starts_with("Expected closing") => {
            let close = m.trim_start_matches("Expected closing ").trim_matches('`');
            let offset = lexed.offset(line, column);
            let open = lexed.open_at(offset).last().map(|&i| lexed.describe_open(i));
            let before = if token.is_empty() { String::new() } else { format!(" before `{token}`") };
            let open = open.map(|o| format!(": {o} is still open")).unwrap_or_default();
            (
                parent,
                format!(
                    "expected a closing `{close}`{before}{open}; is a `{close}` missing here or earlier?"
                ),
            )
        }
        m if m.starts_with("Unexpected field named") => {
            let message = unknown_field_message(&parent, &without_type_names(m));
            // A field written where its struct's bracket is still open, at the indentation of
            // that bracket's line or further out: most likely the bracket was not closed.
            let offset = lexed.offset(line, column);
            let hint = lexed.open_at(offset).last().copied().filter(|&i| {
                let open = &lexed.tokens[i];
                open.line < line && lexed.indent(line) <= lexed.indent(open.line)
            });
            match hint {
                Some(i) => (
                    parent,
                    format!(
                        "{message}; if `{token}` belongs further out, a `)` is missing before it: {} is still open",
                        lexed.describe_open(i)
                    ),
                ),
                None => (parent, message),
            }
        }
        _ => (parent, crate::suggest::reworded(&plain_types(&without_type_names(&message)))),
    }
}

/// The parser's ``Unexpected field named `humns`, expected one of `robots`, `humans`, … instead``
/// in the words `--set` uses for the same mistake ([`crate::suggest::unknown_field`]), with the
/// nearest field suggested; any other message as it is.
fn unknown_field_message(parent: &str, message: &str) -> String {
    let quoted: Vec<&str> = message.split('`').skip(1).step_by(2).collect();
    let Some((&field, known)) = quoted.split_first() else { return message.to_owned() };
    // The path may end with the unknown field itself: what does not have it is the struct.
    let parent = parent.strip_suffix(field).map_or(parent, |p| p.trim_end_matches('.'));
    let here = if parent.is_empty() { "the scene".to_owned() } else { format!("`{parent}`") };
    if known.is_empty() {
        return format!("{here} has no field `{field}`: it takes no fields");
    }
    crate::suggest::unknown_field(&here, field, known)
}

/// A parser message without the Rust type it names: ``Unexpected field named `x` in
/// `FleetConfig`, …`` → ``Unexpected field named `x`, …`` (the field's path says where).
fn without_type_names(message: &str) -> String {
    let mut out = message.to_owned();
    for marker in [" in enum `", " in `"] {
        while let Some(start) = out.find(marker) {
            let name_start = start + marker.len();
            let Some(len) = out[name_start..].find('`') else { break };
            let name = &out[name_start..name_start + len];
            if !name.chars().next().is_some_and(char::is_uppercase) {
                break;
            }
            out.replace_range(start..name_start + len + 1, "");
        }
    }
    out
}

/// A serde message with its Rust type names in the scene's words: `expected i64` → `expected a
/// whole number`, `expected struct RawFleetConfig` → `expected a struct `(…)` (FleetConfig)`.
fn plain_types(message: &str) -> String {
    let mut out = message.to_owned();
    for (rust, plain) in [
        ("expected i64", "expected a whole number"),
        ("expected u64", "expected a whole number from 0 up"),
        ("expected u32", "expected a whole number from 0 up"),
        ("expected usize", "expected a whole number from 0 up"),
        ("expected f64", "expected a number"),
        ("expected f32", "expected a number"),
        ("expected a boolean", "expected `true` or `false`"),
    ] {
        if let Some(rest) = out.strip_suffix(rust) {
            out = format!("{rest}{plain}");
        }
    }
    if let Some((head, name)) = out.rsplit_once("expected struct ") {
        let name = name.strip_prefix("Raw").unwrap_or(name);
        out = format!("{head}expected a struct `(…)` ({name})");
    }
    out
}

/// Writes a scene as RON that [`parse`] reads back to the same value.
pub fn to_ron<S: Serialize>(scene: &S) -> String {
    let config = ron::ser::PrettyConfig::new().struct_names(true);
    let mut text = ron::ser::to_string_pretty(scene, config).expect("invariant: scenes serialize to RON");
    text.push('\n');
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Demo {
        seed: u64,
        fleet: crate::FleetConfig,
        kind: Kind,
        weights: Vec<f64>,
        #[serde(default)]
        loose: Loose,
        #[serde(default)]
        label: String,
    }

    /// Without `deny_unknown_fields`: serde would ignore a misspelt field here.
    #[derive(Debug, Default, PartialEq, Serialize, Deserialize)]
    struct Loose {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        limit: Option<f64>,
    }

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    enum Kind {
        Plain,
        Tuned(Tuned),
        Named { gain: f64 },
    }

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Tuned {
        gain: f64,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        extras: Vec<f64>,
    }

    const TEXT: &str = "Demo(\n  seed: 1,\n  fleet: (robots: 10, humans: 2, min_teleop: 5, hard_reset: 5, steps: 100),\n  kind: Tuned((gain: 0.5)),\n  weights: [1.0, 2.0],\n)\n";

    fn demo() -> Demo {
        parse(Path::new("demo.ron"), TEXT).expect("valid")
    }

    #[test]
    fn parses_and_round_trips() {
        let d = demo();
        assert_eq!(d.kind, Kind::Tuned(Tuned { gain: 0.5, extras: vec![] }));
        let again: Demo = parse(Path::new("x.ron"), &to_ron(&d)).expect("round trip");
        assert_eq!(again, d);
    }

    #[test]
    fn a_typo_names_file_line_column_and_field() {
        let bad = TEXT.replace("gain", "gian");
        let err = parse::<Demo>(Path::new("demo.ron"), &bad).expect_err("typo").to_string();
        assert!(err.starts_with("demo.ron:4:"), "{err}");
        assert!(err.contains("gian"), "{err}");
    }

    #[test]
    fn a_bad_value_names_its_field_and_line() {
        let bad = TEXT.replace("humans: 2", "humans: 20");
        match parse::<Demo>(Path::new("demo.ron"), &bad).expect_err("too many humans") {
            SceneError::Parse { line, field, message, .. } => {
                assert_eq!(line, 3);
                assert_eq!(field, "fleet.humans", "the field the struct's check names");
                assert!(message.contains("must not exceed"), "{message}");
            }
            other => panic!("{other:?}"),
        }
        let bad = TEXT.replace("seed: 1", "seed: \"one\"");
        let err = parse::<Demo>(Path::new("demo.ron"), &bad).expect_err("wrong type").to_string();
        assert!(err.starts_with("demo.ron:2:") && err.contains("seed"), "{err}");
    }

    #[test]
    fn fields_are_located_through_variants_comments_and_strings() {
        let text = "// seed: in a comment\nDemo(\n  seed: 1,\n  note: \"kind: not here\",\n  kind: Tuned((\n      gain: 0.5)),\n)";
        assert_eq!(locate_field(text, "seed"), Some((3, 3)));
        assert_eq!(locate_field(text, "kind"), Some((5, 3)));
        assert_eq!(locate_field(text, "kind.gain"), Some((6, 7)));
        assert_eq!(locate_field(text, "gain"), None);
        assert_eq!(locate_field(text, "kind.missing"), None);
    }

    #[test]
    fn trailing_text_is_rejected() {
        assert!(parse::<Demo>(Path::new("demo.ron"), &format!("{TEXT} junk")).is_err());
    }

    #[test]
    fn overrides_set_fields_through_variants_and_lists() {
        let set = |s: &[&str]| apply_overrides(demo(), &s.iter().map(|s| s.to_string()).collect::<Vec<_>>());
        let d = set(&["fleet.humans=1", "kind.gain=2", "weights.1=7.5", "seed=9"]).expect("valid");
        assert_eq!((d.fleet.humans, d.seed, d.weights[1]), (1, 9, 7.5));
        assert_eq!(d.kind, Kind::Tuned(Tuned { gain: 2.0, extras: vec![] }));
        assert_eq!(set(&["kind=Plain"]).expect("unit variant").kind, Kind::Plain);
        // A text field takes its text with or without quotes.
        assert_eq!(set(&["label=tcp/127.0.0.1:7448"]).expect("bare text").label, "tcp/127.0.0.1:7448");
        assert_eq!(set(&["label=\"a b\""]).expect("quoted text").label, "a b");
        assert!(set(&["seed=tcp/1:2"]).is_err(), "a number field still refuses text");
        // A unit variant (a text in the tree) takes a variant with content.
        assert_eq!(
            set(&["kind=Plain", "kind=Named(gain: 4.0)"]).expect("variant").kind,
            Kind::Named { gain: 4.0 }
        );
        assert_eq!(set(&["kind=Named(gain: 4.0)"]).expect("struct variant").kind, Kind::Named { gain: 4.0 });
        assert_eq!(
            set(&["kind=Tuned((gain: 3.0))"]).expect("variant").kind,
            Kind::Tuned(Tuned { gain: 3.0, extras: vec![] })
        );
    }

    #[test]
    fn override_values_keep_variants_at_any_depth() {
        let json = |raw: &str| parse_value(raw).map(|v| v.to_string());
        assert_eq!(json("Some(Fixed(9))").as_deref(), Ok(r#"{"Fixed":9}"#));
        assert_eq!(
            json(
                "(groups: [(humans: 2, teleop: Noise(0.5), shift: Some((on: 5, off: 1)))], matching: InOrder)"
            )
            .as_deref(),
            Ok(
                r#"{"groups":[{"humans":2,"shift":{"off":1,"on":5},"teleop":{"Noise":0.5}}],"matching":"InOrder"}"#
            )
        );
        assert_eq!(
            json("[1, -2.5, \"a, b\", None, true, (3, 4), ()]").as_deref(),
            Ok(r#"[1,-2.5,"a, b",null,true,[3,4],null]"#)
        );
        assert_eq!(
            json("Custom(name: \"x\", config: ())").as_deref(),
            Ok(r#"{"Custom":{"config":null,"name":"x"}}"#)
        );
        assert_eq!(json("{\"k\": 1}").as_deref(), Ok(r#"{"k":1}"#));
        for bad in ["(a: 1", "[1, 2", "Fixed(9))", "(a 1)", "inf", "[1 2]"] {
            assert!(parse_value(bad).is_err(), "{bad} is refused");
        }
        // Deep nesting is refused with a message, not read until the stack runs out (a thread
        // with a small stack would overflow at a few hundred levels without the limit).
        let deep = |levels: usize| format!("{}1{}", "(".repeat(levels), ")".repeat(levels));
        assert_eq!(json(&deep(100)).as_deref(), Ok("1"));
        let refused = std::thread::Builder::new()
            .stack_size(1024 * 1024)
            .spawn(move || parse_value(&deep(100_000)))
            .expect("thread")
            .join()
            .expect("no overflow");
        assert!(refused.expect_err("too deep").contains("deeper than 128 levels"));
    }

    #[test]
    fn overrides_set_fields_the_scene_leaves_out_at_any_depth() {
        let set = |s: &[&str]| apply_overrides(demo(), &s.iter().map(|s| s.to_string()).collect::<Vec<_>>());
        let d = set(&["kind.extras=[1.5, 2]", "loose.limit=3"]).expect("known fields, left out");
        assert_eq!(d.kind, Kind::Tuned(Tuned { gain: 0.5, extras: vec![1.5, 2.0] }));
        assert_eq!(d.loose.limit, Some(3.0));
        let msg = |s: &str| set(&[s]).expect_err(s).to_string();
        // Misspelt: refused by the struct's own check, or found ignored when read back.
        for (typo, field) in [("kind.extraz=[1]", "extraz"), ("loose.limt=3", "limt"), ("seeed=2", "seeed")] {
            let m = msg(typo);
            assert!(m.contains(&format!("has no field `{field}`")), "{typo}: {m}");
        }
        assert!(msg("loose.limt=3").contains("`loose`"), "{}", msg("loose.limt=3"));
        // Only the last segment may be new: a left-out list is set whole.
        assert!(msg("kind.extras.0=1").contains("has no field `extras`"), "{}", msg("kind.extras.0=1"));
        assert!(msg("loose.deep.limit=1").contains("has no field `deep`"), "{}", msg("loose.deep.limit=1"));
        // A known field left out still gets its value checked.
        assert!(msg("kind.extras=5").contains("kind.extras"), "{}", msg("kind.extras=5"));
    }

    #[test]
    fn bad_overrides_are_rejected_with_the_field() {
        let set = |s: &str| apply_overrides(demo(), &[s.to_string()]).expect_err(s);
        let msg = |s: &str| set(s).to_string();
        assert!(msg("fleet.humanz=1").contains("has no field `humanz`"), "{}", msg("fleet.humanz=1"));
        assert!(msg("fleet.humans=11").contains("must not exceed"));
        assert!(msg("fleet.humans=x").contains("fleet"), "{}", msg("fleet.humans=x"));
        assert!(msg("weights.5=1").contains("out of range"));
        assert!(msg("fleet").contains("PATH=VALUE"));
        assert!(msg("seed=").contains("empty"));
        assert!(msg("kind=Fancy").contains("Fancy"), "{}", msg("kind=Fancy"));
    }
}
