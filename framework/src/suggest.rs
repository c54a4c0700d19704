//! "Did you mean": the valid name nearest a misspelt one, as cargo and clap offer it, and the one
//! wording every unknown field and variant is reported in, from a scene file or from `--set`.

/// The edit distance (insertions, deletions, substitutions and swaps of neighbours) between `a`
/// and `b`, compared without regard to case.
pub fn distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.to_lowercase().chars().collect();
    let b: Vec<char> = b.to_lowercase().chars().collect();
    let mut rows = vec![vec![0usize; b.len() + 1]; a.len() + 1];
    for (i, row) in rows.iter_mut().enumerate() {
        row[0] = i;
    }
    for (j, cell) in rows[0].iter_mut().enumerate() {
        *cell = j;
    }
    for i in 1..=a.len() {
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut d = (rows[i - 1][j] + 1).min(rows[i][j - 1] + 1).min(rows[i - 1][j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                d = d.min(rows[i - 2][j - 2] + 1);
            }
            rows[i][j] = d;
        }
    }
    rows[a.len()][b.len()]
}

/// The candidate nearest `word`, if one is near enough to be what was meant: within a third of
/// the word's length (at least one edit), the first of equally near ones.
pub fn nearest<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let limit = (word.chars().count() / 3).max(1);
    candidates
        .into_iter()
        .map(|c| (distance(word, c), c))
        .filter(|&(d, _)| d <= limit)
        .min_by_key(|&(d, _)| d)
        .map(|(_, c)| c)
}

/// ` (did you mean `humans`?)` for the candidate nearest `word`, or nothing.
pub fn did_you_mean<'a>(word: &str, candidates: impl IntoIterator<Item = &'a str>) -> String {
    nearest(word, candidates).map(|n| format!(" (did you mean `{n}`?)")).unwrap_or_default()
}

/// What is said of a field `field` that `here` (`the scene`, or a field's path in backticks)
/// does not have, from a file and from `--set` alike: ``… has no field `humns` (did you mean
/// `humans`?); its fields are: hard_reset, humans, …`` (sorted).
pub fn unknown_field(here: &str, field: &str, known: &[&str]) -> String {
    let mut sorted = known.to_vec();
    sorted.sort_unstable();
    format!(
        "{here} has no field `{field}`{}; its fields are: {}",
        did_you_mean(field, known.iter().copied()),
        sorted.join(", ")
    )
}

/// What is said of a variant `variant` that is not one of `known`, from a file and from `--set`
/// alike.
pub fn unknown_variant(variant: &str, known: &[&str]) -> String {
    format!(
        "no variant `{variant}`{}; it is one of: {}",
        did_you_mean(variant, known.iter().copied()),
        known.join(", ")
    )
}

/// A parser's message of an unknown variant — serde's ``unknown variant `Credt`, expected
/// `Completions` or `Credit` `` from `--set`, RON's ``Unexpected enum variant named `Credt`,
/// expected either `Completions` or `Credit` instead`` from a file — in the one wording of
/// [`unknown_variant`]; any other message as it is.
pub fn reworded(message: &str) -> String {
    let is_variant = ["unknown variant `", "Unexpected enum variant named `", "Unexpected variant named `"]
        .iter()
        .any(|start| message.starts_with(start));
    if !is_variant {
        return message.to_owned();
    }
    let quoted: Vec<&str> = message.split('`').skip(1).step_by(2).collect();
    match quoted.split_first() {
        Some((&variant, known)) if !known.is_empty() => unknown_variant(variant, known),
        _ => message.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_name_is_suggested_and_a_far_one_is_not() {
        assert_eq!(distance("humns", "humans"), 1);
        assert_eq!(distance("hmuans", "humans"), 1, "a swap of neighbours is one edit");
        assert_eq!(distance("Navigaton", "navigation"), 1, "case does not count");
        let fields = ["robots", "humans", "min_teleop", "hard_reset", "steps"];
        assert_eq!(nearest("humns", fields), Some("humans"));
        assert_eq!(nearest("min_telop", fields), Some("min_teleop"));
        assert_eq!(nearest("step", fields), Some("steps"));
        assert_eq!(nearest("warmup", fields), None);
        assert_eq!(nearest("xy", fields), None);
        assert_eq!(
            unknown_field("`fleet`", "humns", &fields),
            "`fleet` has no field `humns` (did you mean `humans`?); its fields are: hard_reset, humans, min_teleop, robots, steps"
        );
        assert_eq!(
            unknown_variant("Credt", &["Completions", "Credit"]),
            "no variant `Credt` (did you mean `Credit`?); it is one of: Completions, Credit"
        );
        assert_eq!(
            unknown_variant("Zzz", &["Completions", "Credit"]),
            "no variant `Zzz`; it is one of: Completions, Credit"
        );
        let said = "no variant `Credt` (did you mean `Credit`?); it is one of: Completions, Credit";
        assert_eq!(reworded("unknown variant `Credt`, expected `Completions` or `Credit`"), said);
        assert_eq!(
            reworded(
                "Unexpected enum variant named `Credt`, expected either `Completions` or `Credit` instead"
            ),
            said
        );
        assert_eq!(reworded("expected a number"), "expected a number");
    }
}
