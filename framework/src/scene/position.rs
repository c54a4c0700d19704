//! Where in a scene's text an error belongs: the override that set the field, or the field's
//! line and column.

use super::*;

/// The error for a value that parsed but failed a check after parsing: blamed on the
/// `--set` assignment that wrote the field (or a part of it) if one did, else placed at the
/// field's line and column in the file at `path` — at the list it is in, for a field inside a
/// list item (`team.groups[1].teleop`) — else named with the file alone.
pub fn place_error(path: &Path, overrides: &[String], field: String, message: String) -> SceneError {
    let overridden = overrides.iter().find(|o| {
        let set = o.split_once('=').map_or(o.as_str(), |(p, _)| p.trim());
        field == set || field.starts_with(&format!("{set}.")) || set.starts_with(&format!("{field}."))
    });
    if let Some(assignment) = overridden {
        return SceneError::Override { assignment: assignment.clone(), field, message };
    }
    let located = std::fs::read_to_string(path).ok().and_then(|text| {
        let mut at = field.as_str();
        loop {
            if let Some(found) = locate_field(&text, at) {
                return Some(found);
            }
            at = &at[..at.rfind(['.', '['])?];
        }
    });
    let path = path.to_owned();
    match located {
        Some((line, column)) => SceneError::Parse { path, line, column, field, message },
        None => SceneError::Invalid { path, field, message },
    }
}

/// Finds where the field at dotted `path` is written in RON `text`: the 1-based (line, column)
/// of its name, or `None`. Enum variant names between fields are stepped over, as in
/// [`apply_overrides`], so `environment.map` finds `map` in `environment: Navigation((map: …))`.
///
/// For checks that run after parsing (a file a field names, a value that depends on another
/// part of the scene), so their errors can point into the file too.
pub fn locate_field(text: &str, path: &str) -> Option<(usize, usize)> {
    let want: Vec<&str> = path.split('.').collect();
    // Field names by nesting depth; `None` where a depth has no field (a variant, a list).
    let mut stack: Vec<Option<&str>> = vec![None];
    let tokens = ron_text::lex(text).tokens;
    for (i, token) in tokens.iter().enumerate() {
        match token.kind {
            ron_text::Kind::Open(_) => stack.push(None),
            ron_text::Kind::Close(_) => {
                stack.pop();
                if stack.is_empty() {
                    stack.push(None);
                }
            }
            ron_text::Kind::Word
                if tokens.get(i + 1).is_some_and(|t| t.kind == ron_text::Kind::Punct(':')) =>
            {
                let depth = stack.len() - 1;
                stack[depth] = Some(token.text);
                let names: Vec<&str> = stack.iter().flatten().copied().collect();
                if names == want {
                    return Some((token.line, token.column));
                }
            }
            _ => {}
        }
    }
    None
}
