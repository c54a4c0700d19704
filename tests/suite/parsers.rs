//! The parsers never panic: the shipped scenes, sweep files and `--set` values, mutated at random
//! (tokens deleted, duplicated, swapped or replaced by values of the wrong kind, NaN, ±inf, huge
//! numbers, deep nesting, bytes that are not UTF-8), each give a result or an error that names
//! the file and where in it — never a panic. About 100,000 cases in all.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use proptest::prelude::*;
use proptest::strategy::ValueTree;

fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

/// A shipped file and its text.
struct Source {
    path: PathBuf,
    text: String,
}

fn sources(dir: &Path) -> Vec<Source> {
    let mut out: Vec<Source> = std::fs::read_dir(dir)
        .expect("scenes")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "ron"))
        .map(|path| Source { text: std::fs::read_to_string(&path).expect("scene"), path })
        .collect();
    out.sort_by(|a, b| a.path.cmp(&b.path));
    out
}

/// The fleet scenes (a user's `Custom` ones are read by their own programs).
fn scenes() -> &'static [Source] {
    static SCENES: OnceLock<Vec<Source>> = OnceLock::new();
    SCENES.get_or_init(|| {
        sources(&scenes_dir())
            .into_iter()
            .filter(|s| {
                s.text.contains("Scene(") && !s.text.contains("SandingScene(") && !s.text.contains("Custom(")
            })
            .collect()
    })
}

fn sweeps() -> &'static [Source] {
    static SWEEPS: OnceLock<Vec<Source>> = OnceLock::new();
    SWEEPS.get_or_init(|| sources(&scenes_dir().join("sweeps")))
}

/// The text's tokens as byte ranges: runs of word characters, single punctuation marks, strings.
fn tokens(text: &str) -> Vec<(usize, usize)> {
    let bytes = text.as_bytes();
    let (mut out, mut k) = (Vec::new(), 0);
    while k < bytes.len() {
        let c = bytes[k];
        let start = k;
        if c.is_ascii_whitespace() {
            k += 1;
            continue;
        }
        if c == b'"' {
            k += 1;
            while k < bytes.len() && bytes[k] != b'"' {
                k += 1;
            }
            k = (k + 1).min(bytes.len());
        } else if c.is_ascii_alphanumeric() || c == b'_' || c == b'.' || c == b'-' {
            while k < bytes.len() && (bytes[k].is_ascii_alphanumeric() || b"_.-+".contains(&bytes[k])) {
                k += 1;
            }
        } else {
            k += 1;
            while k < bytes.len() && !text.is_char_boundary(k) {
                k += 1;
            }
        }
        out.push((start, k));
    }
    out
}

/// Values of the wrong kind or out of every range.
const NASTY: &[&str] = &[
    "NaN",
    "inf",
    "-inf",
    "1e400",
    "-1e400",
    "1e-400",
    "99999999999999999999999999",
    "-9223372036854775809",
    "18446744073709551616",
    "1000000000000",
    "0",
    "-1",
    "0.5",
    "\"x\"",
    "\"\"",
    "()",
    "[]",
    "{}",
    "true",
    "None",
    "Some(1)",
    "Some(())",
    "'c'",
    "b\"x\"",
    "ÿ",
    "\u{0}",
    "/*",
    "//",
    "r#\"",
    ",",
    ":",
    "((((((((",
    "]]]]",
];

#[derive(Clone, Debug)]
enum Mutation {
    Delete(usize),
    Duplicate(usize),
    Swap(usize, usize),
    Replace(usize, usize),
    Nest(usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        any::<usize>().prop_map(Mutation::Delete),
        any::<usize>().prop_map(Mutation::Duplicate),
        (any::<usize>(), any::<usize>()).prop_map(|(a, b)| Mutation::Swap(a, b)),
        (any::<usize>(), 0..NASTY.len()).prop_map(|(a, v)| Mutation::Replace(a, v)),
        (any::<usize>(), 1usize..3000).prop_map(|(a, depth)| Mutation::Nest(a, depth)),
    ]
}

/// `text` with the mutations applied, each at a token chosen by index modulo the token count.
fn mutate(text: &str, mutations: &[Mutation]) -> String {
    let mut text = text.to_owned();
    for m in mutations {
        let tokens = tokens(&text);
        if tokens.is_empty() {
            break;
        }
        let pick = |i: usize| tokens[i % tokens.len()];
        text = match *m {
            Mutation::Delete(i) => {
                let (s, e) = pick(i);
                format!("{}{}", &text[..s], &text[e..])
            }
            Mutation::Duplicate(i) => {
                let (s, e) = pick(i);
                format!("{}{} {}", &text[..e], " ", &text[s..])
            }
            Mutation::Swap(i, j) => {
                let ((a0, a1), (b0, b1)) = (pick(i.min(j)), pick(i.max(j)));
                if a1 > b0 {
                    continue;
                }
                format!("{}{}{}{}{}", &text[..a0], &text[b0..b1], &text[a1..b0], &text[a0..a1], &text[b1..])
            }
            Mutation::Replace(i, v) => {
                let (s, e) = pick(i);
                format!("{}{}{}", &text[..s], NASTY[v], &text[e..])
            }
            Mutation::Nest(i, depth) => {
                let (s, _) = pick(i);
                format!("{}{}{}", &text[..s], "(".repeat(depth), &text[s..])
            }
        };
    }
    text
}

/// An error names the file and, for a parse error, the line and column: `file.ron:12:5: …`.
fn says_where(message: &str, file: &str) -> bool {
    let Some(rest) = message.split_once(file).map(|(_, r)| r) else { return false };
    let mut parts = rest.splitn(3, ':');
    let (_, line, column) = (parts.next(), parts.next(), parts.next());
    let numbered = line.is_some_and(|l| l.parse::<usize>().is_ok())
        && column.is_some_and(|c| c.split(':').next().is_some_and(|c| c.parse::<usize>().is_ok()));
    numbered || rest.starts_with(": field `")
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 68_000, failure_persistence: None, ..ProptestConfig::default() })]

    /// Scenes: parsed and resolved (files they name read), or an error naming the file.
    #[test]
    fn mutated_scenes_give_a_scene_or_an_error_never_a_panic(
        pick in any::<usize>(),
        mutations in prop::collection::vec(mutation(), 1..4),
    ) {
        let source = &scenes()[pick % scenes().len()];
        let text = mutate(&source.text, &mutations);
        let result = fleet_driver::scene::parse(&source.path, &text).and_then(|s| fleet_driver::scene::resolve(s, &source.path));
        if let Err(e) = result {
            let message = e.to_string();
            let file = source.path.file_name().and_then(|f| f.to_str()).expect("name");
            prop_assert!(says_where(&message, file), "{message}");
            prop_assert!(!message.contains(".?`"), "{message}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 20_000, failure_persistence: None, ..ProptestConfig::default() })]

    /// `--set` values of every kind on fields of every kind.
    #[test]
    fn overrides_of_any_value_give_a_scene_or_an_error_never_a_panic(
        path in prop::sample::select(vec![
            "seed", "fleet", "fleet.robots", "fleet.humans", "fleet.steps", "fleet.min_teleop",
            "environment", "environment.noise", "environment.horizon", "environment.map",
            "agent", "agent.members", "agent.hidden", "agent.learning_rate", "agent.batch_size",
            "agent.pretraining.demonstrations", "agent.safety_critic", "allocation",
            "allocation.warmup", "allocation.order", "allocation.uncertainty_threshold", "nothing.here",
            "fleet.robots.x", "", ".", "..",
        ]),
        value in prop_oneof![
            prop::sample::select(NASTY.to_vec()).prop_map(str::to_owned),
            any::<i64>().prop_map(|v| v.to_string()),
            any::<f64>().prop_map(|v| v.to_string()),
            "[a-zA-Z0-9(),:. \\[\\]\"-]{0,24}",
        ],
    ) {
        let scene = scenes_dir().join("navigation.ron");
        let assignment = format!("{path}={value}");
        if let Err(e) = fleet_driver::scene::load(&scene, std::slice::from_ref(&assignment)) {
            let message = e.to_string();
            prop_assert!(message.starts_with("--set ") || message.contains("navigation.ron"), "{message}");
            prop_assert!(!message.contains(".?`"), "{message}");
        }
    }
}

/// Sweep and sanding files are read from disk (a sweep names its scene relative to itself), so
/// the mutated text is written beside copies of the shipped scenes.
fn work_dir() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temp dir");
        std::fs::create_dir_all(dir.path().join("scenes/sweeps")).expect("dirs");
        for source in sources(&scenes_dir()) {
            let name = source.path.file_name().expect("name");
            std::fs::write(dir.path().join("scenes").join(name), &source.text).expect("copy");
        }
        dir
    })
    .path()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4_000, failure_persistence: None, ..ProptestConfig::default() })]

    /// Sweep files: planned (every cell's scene resolved), or an error naming the file.
    #[test]
    fn mutated_sweeps_give_a_plan_or_an_error_never_a_panic(
        pick in any::<usize>(),
        mutations in prop::collection::vec(mutation(), 1..4),
        case in any::<u64>(),
    ) {
        let source = &sweeps()[pick % sweeps().len()];
        let path = work_dir().join("scenes/sweeps").join(format!("mutated-{case}.ron"));
        std::fs::write(&path, mutate(&source.text, &mutations)).expect("write");
        let result = fleet_studies::sweep::plan(&path);
        std::fs::remove_file(&path).expect("remove");
        if let Err(e) = result {
            let message = e.to_string();
            prop_assert!(message.contains(".ron"), "{message}");
            prop_assert!(!message.contains(".?`"), "{message}");
        }
    }

    /// The sanding scene: read and checked, or an error naming the file.
    #[test]
    fn mutated_sanding_scenes_give_a_study_or_an_error_never_a_panic(
        mutations in prop::collection::vec(mutation(), 1..4),
        case in any::<u64>(),
    ) {
        let text = std::fs::read_to_string(scenes_dir().join("sanding.ron")).expect("sanding");
        let path = work_dir().join("scenes").join(format!("sanding-{case}.ron"));
        std::fs::write(&path, mutate(&text, &mutations)).expect("write");
        let result = fleet_schedule::load(&path, &[]);
        std::fs::remove_file(&path).expect("remove");
        if let Err(e) = result {
            let message = e.to_string();
            prop_assert!(says_where(&message, path.file_name().and_then(|f| f.to_str()).expect("name")), "{message}");
        }
    }

    /// Bytes that are not UTF-8 anywhere in a scene: an error naming the file.
    #[test]
    fn scenes_that_are_not_utf8_are_refused_with_the_file(
        pick in any::<usize>(),
        at in any::<usize>(),
        byte in 0x80u8..=0xff,
        case in any::<u64>(),
    ) {
        let source = &scenes()[pick % scenes().len()];
        let mut bytes = source.text.as_bytes().to_vec();
        let at = at % bytes.len();
        bytes.insert(at, byte);
        let path = work_dir().join("scenes").join(format!("bytes-{case}.ron"));
        std::fs::write(&path, &bytes).expect("write");
        let result = fleet_driver::scene::load(&path, &[]);
        std::fs::remove_file(&path).expect("remove");
        if let Err(e) = result {
            prop_assert!(e.to_string().contains(&format!("bytes-{case}.ron")), "{e}");
        }
    }
}

/// The mutations reach both outcomes: most mutated scenes are errors, some still read (a swap
/// of two numbers, a duplicated comment word), so the properties above test the parser's errors
/// and not only its happy path.
#[test]
fn the_mutations_give_errors_and_scenes_alike() {
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let strategy = (any::<usize>(), prop::collection::vec(mutation(), 1..4));
    let (mut errors, mut read, mut nested) = (0, 0, 0);
    for _ in 0..2_000 {
        let (pick, mutations) = strategy.new_tree(&mut runner).expect("case").current();
        let source = &scenes()[pick % scenes().len()];
        let text = mutate(&source.text, &mutations);
        match fleet_driver::scene::parse(&source.path, &text)
            .and_then(|s| fleet_driver::scene::resolve(s, &source.path))
        {
            Ok(_) => read += 1,
            Err(e) => {
                errors += 1;
                nested += usize::from(text.contains("((((((((((") && e.to_string().contains(':'));
            }
        }
    }
    assert!(errors > 1_000 && read > 20 && nested > 0, "{errors} errors, {read} scenes, {nested} nested");
}

/// Sizes no machine could hold are refused while the scene is read, before anything is built.
#[test]
fn absurd_sizes_are_refused_before_anything_is_allocated() {
    let scene = scenes_dir().join("navigation.ron");
    for (set, needle) in [
        ("fleet.robots=1000000000000", "fleet"),
        ("agent.members=100000000", "agent.members"),
        ("agent.hidden=[1000000000, 1000000000]", "agent.hidden"),
        ("agent.batch_size=1000000000000", "agent.batch_size"),
        ("agent.pretraining.demonstrations=1000000000000", "agent.pretraining.demonstrations"),
        ("agent.pretraining.constraint_data=1000000000000", "agent.pretraining.constraint_data"),
    ] {
        let error = fleet_driver::scene::load(&scene, &[set.to_owned()])
            .err()
            .unwrap_or_else(|| panic!("{set} was accepted"));
        let message = error.to_string();
        assert!(message.contains(needle) && message.contains("at most"), "{set}: {message}");
    }
}
