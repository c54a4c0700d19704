//! `fleet sweep` and `fleet plot`: the smoke sweep end to end, resuming, located errors that write
//! nothing, plots of run directories, and every sweep file of `scenes/sweeps/` checked.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fleet(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fleet")).args(args).current_dir(cwd).output().expect("fleet runs")
}

fn ok(out: &Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn sweeps() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/sweeps")
}

fn smoke() -> String {
    sweeps().join("smoke.ron").display().to_string()
}

/// The PNG signature and the IHDR chunk's width and height.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).expect("png");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{} is not a PNG", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    let word = |k: usize| u32::from_be_bytes([bytes[k], bytes[k + 1], bytes[k + 2], bytes[k + 3]]);
    (word(16), word(20))
}

/// Checks that `path` is well-formed XML (tags nest and close) with an `<svg>` root, and returns
/// its text.
fn svg_text(path: &Path) -> String {
    let text = std::fs::read_to_string(path).expect("svg");
    let mut stack: Vec<String> = Vec::new();
    let mut root = None;
    let mut rest = text.as_str();
    while let Some(open) = rest.find('<') {
        let close = rest[open..].find('>').expect("every tag closes") + open;
        let tag = &rest[open + 1..close];
        rest = &rest[close + 1..];
        if tag.starts_with('?') || tag.starts_with('!') {
            continue;
        }
        let name: String =
            tag.trim_start_matches('/').chars().take_while(|c| !c.is_whitespace() && *c != '/').collect();
        if tag.starts_with('/') {
            assert_eq!(stack.pop().as_deref(), Some(name.as_str()), "mismatched </{name}>");
        } else {
            root.get_or_insert_with(|| name.clone());
            if !tag.ends_with('/') {
                stack.push(name);
            }
        }
    }
    assert!(stack.is_empty(), "unclosed tags: {stack:?}");
    assert_eq!(root.as_deref(), Some("svg"));
    text
}

fn mtime(path: &Path) -> std::time::SystemTime {
    std::fs::metadata(path).and_then(|m| m.modified()).expect("mtime")
}

#[test]
fn the_smoke_sweep_runs_aggregates_plots_skips_and_resumes_to_the_same_bytes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("smoke");
    let out_arg = out.display().to_string();
    let first = ok(&fleet(&["sweep", &smoke(), "--out", &out_arg, "--jobs", "2"], dir.path()));
    assert!(first.contains("8 cells run, 0 skipped"), "{first}");

    // The manifest lists every cell with its group, overrides and resolved scene.
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).expect("manifest"))
            .expect("json");
    let cells = manifest["cells"].as_array().expect("cells");
    assert_eq!(cells.len(), 8);
    assert_eq!(manifest["groups"].as_array().expect("groups").len(), 4);
    for cell in cells {
        let id = cell["id"].as_str().expect("id");
        assert!(
            cell["overrides"]
                .as_array()
                .expect("overrides")
                .iter()
                .any(|o| o.as_str() == Some("fleet.robots=10"))
        );
        for file in ["scene.ron", "metrics.csv", "summary.json"] {
            assert!(out.join("cells").join(id).join(file).is_file(), "{id}/{file}");
        }
    }

    // aggregate.csv: a row per group and timestep, mean and std of every metric.
    let aggregate = std::fs::read_to_string(out.join("aggregate.csv")).expect("aggregate");
    let header = aggregate.lines().next().expect("header");
    assert!(header.starts_with("group,t,runs,successes_mean,successes_std,"), "{header}");
    assert!(header.ends_with("rohe_mean,rohe_std,waiting_time_mean,waiting_time_std"), "{header}");
    assert_eq!(aggregate.lines().count(), 1 + 4 * 400);
    assert!(aggregate.lines().nth(1).expect("row").starts_with("\"C.U.R., M=1\",0,2,"));

    // summary.md: the final metrics, mean ± std, a row per group in the file's order.
    let summary = std::fs::read_to_string(out.join("summary.md")).expect("summary");
    let rows: Vec<&str> = summary
        .lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| group") && !l.starts_with("| ---"))
        .collect();
    assert_eq!(rows.len(), 4, "{summary}");
    assert!(rows[0].starts_with("| C.U.R., M=1 | 2 | 399 |") && rows[0].contains(" ± "), "{summary}");
    assert!(rows[3].starts_with("| Random, M=3 |"), "{summary}");

    // The plots.
    assert_eq!(png_size(&out.join("plot.png")).0, 1200);
    let svg = svg_text(&out.join("plot.svg"));
    for text in
        ["Cumulative successes", "Cumulative hard resets", "Cumulative idle time", "Return on human effort"]
    {
        assert!(svg.contains(text), "{text} missing from the SVG");
    }
    assert!(svg.contains("Random, M=3"), "the legend names the groups");

    // A second invocation runs nothing: the cells' files are untouched.
    let summaries: Vec<PathBuf> = cells
        .iter()
        .map(|c| out.join("cells").join(c["id"].as_str().expect("id")).join("summary.json"))
        .collect();
    let before: Vec<_> = summaries.iter().map(|p| mtime(p)).collect();
    // One cell's scene as an older `fleet` wrote it, before a field with a default existed: the
    // same scene, so the cell stands (and its file is brought up to date).
    let aged = out.join("cells").join(cells[2]["id"].as_str().expect("id")).join("scene.ron");
    let current = std::fs::read_to_string(&aged).expect("scene");
    assert!(current.contains("checkpoint_every: 0,"), "{current}");
    let older = current.replace("    checkpoint_every: 0,\n", "");
    assert_ne!(older, current);
    std::fs::write(&aged, older).expect("write");
    let second = ok(&fleet(&["sweep", &smoke(), "--out", &out_arg], dir.path()));
    assert!(second.contains("0 cells run, 8 skipped"), "{second}");
    assert_eq!(before, summaries.iter().map(|p| mtime(p)).collect::<Vec<_>>());
    assert_eq!(std::fs::read_to_string(&aged).expect("scene"), current);
    assert_eq!(std::fs::read_to_string(out.join("aggregate.csv")).expect("aggregate"), aggregate);

    // An interrupted sweep: one cell crashed mid-run (no summary, a leftover `.incomplete`), the
    // aggregate was never written. The rerun runs that cell alone and gives the same bytes.
    let crashed = out.join("cells").join(cells[5]["id"].as_str().expect("id"));
    std::fs::remove_file(crashed.join("summary.json")).expect("remove summary");
    let leftover = crashed.with_file_name(format!("{}.incomplete", cells[5]["id"].as_str().expect("id")));
    std::fs::create_dir_all(&leftover).expect("leftover");
    std::fs::write(leftover.join("metrics.csv"), "t,successes\n0,1\n").expect("partial");
    std::fs::remove_file(out.join("aggregate.csv")).expect("remove aggregate");
    std::fs::remove_file(out.join("summary.md")).expect("remove summary.md");
    let third = ok(&fleet(&["sweep", &smoke(), "--out", &out_arg], dir.path()));
    assert!(third.contains("1 cells run, 7 skipped"), "{third}");
    assert!(!leftover.exists(), "the rerun replaced the half-run cell");
    assert_eq!(std::fs::read_to_string(out.join("aggregate.csv")).expect("aggregate"), aggregate);
    assert_eq!(std::fs::read_to_string(out.join("summary.md")).expect("summary"), summary);

    // `fleet plot` on the sweep's output, with other metrics.
    let fig = dir.path().join("fig.svg").display().to_string();
    let former = fleet(
        &["plot", &out_arg, "--metric", "human_actions", "--metric", "switches", "--out", &fig],
        dir.path(),
    );
    assert!(former.status.success());
    // A file name is the former meaning of --out, kept for one release with a note.
    assert!(String::from_utf8_lossy(&former.stderr).contains("note: --out is now the folder"));
    let svg = svg_text(&dir.path().join("fig.svg"));
    assert!(svg.contains("Cumulative human effort") && !svg.contains("Cumulative successes"));
    png_size(&dir.path().join("fig.png"));
}

/// The final `human_actions` of a cell, from its `metrics.csv`.
fn final_human_actions(cell_dir: &Path) -> f64 {
    let text = std::fs::read_to_string(cell_dir.join("metrics.csv")).expect("metrics");
    let last = text.lines().last().expect("rows");
    last.split(',').nth(5).expect("human_actions").parse().expect("a number")
}

/// `tests/fixtures/derived.ron`, copied into `dir` (its base scene named by absolute path).
fn derived_sweep(dir: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(root.join("tests/fixtures/derived.ron")).expect("fixture").replace(
        "\"../../scenes/navigation_cur.ron\"",
        &format!("\"{}\"", root.join("scenes/navigation_cur.ron").display()),
    );
    let path = dir.join("derived.ron");
    std::fs::write(&path, text).expect("write sweep");
    path
}

/// The smoke sweep, run into `dir/s` with two cells at a time; returns that directory.
fn finished_smoke(dir: &Path) -> PathBuf {
    let out = dir.join("s");
    ok(&fleet(&["sweep", &smoke(), "--out", &out.display().to_string(), "--jobs", "2"], dir));
    out
}

/// Random's budget and Behavior Cloning's extra offline data are C.U.R.'s mean human actions over
/// the sweep's seeds, derived after its cells ran, written into the dependent cells' scenes and
/// the manifest; a resumed sweep derives the same values.
#[test]
fn derived_budgets_come_from_the_reference_cells_and_resume_to_the_same_values() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = derived_sweep(dir.path());
    let sweep_arg = sweep.display().to_string();
    let check = ok(&fleet(&["sweep", &sweep_arg, "--check"], dir.path()));
    assert!(
        check.contains("\"Random\": allocation.budget = the mean `human_actions` of \"C.U.R.\" (2 seeds)"),
        "{check}"
    );
    assert!(check.contains("agent.pretraining.demonstrations = 200 + the mean"), "{check}");

    let out = dir.path().join("out");
    let out_arg = out.display().to_string();
    let first = fleet(&["sweep", &sweep_arg, "--out", &out_arg, "--jobs", "2"], dir.path());
    ok(&first);
    // C.U.R.'s cells run first; the others start only once both have finished.
    let log = String::from_utf8_lossy(&first.stderr);
    let at = |what: &str| log.find(what).unwrap_or_else(|| panic!("no `{what}` in {log}"));
    let reference_done = at("finished 00-c-u-r-s1").max(at("finished 00-c-u-r-s2"));
    assert!(at("started  01-random-s1") > reference_done, "{log}");
    assert!(at("started  02-behavior-cloning-s1") > reference_done, "{log}");
    let manifest_text = std::fs::read_to_string(out.join("manifest.json")).expect("manifest");
    let manifest: serde_json::Value = serde_json::from_str(&manifest_text).expect("json");
    let cells = manifest["cells"].as_array().expect("cells");
    let dir_of = |k: usize| out.join("cells").join(cells[k]["id"].as_str().expect("id"));
    let mean = (final_human_actions(&dir_of(0)) + final_human_actions(&dir_of(1))) / 2.0;
    assert!(mean > 0.0, "C.U.R. asked for help");
    let derived = manifest["derived"].as_array().expect("derived");
    assert_eq!(derived.len(), 2);
    assert_eq!(derived[0]["value"].as_f64(), Some(mean.round()));
    assert_eq!(derived[1]["value"].as_f64(), Some(200.0 + mean.round()));

    // Each dependent cell's resolved scene holds the value, so it runs alone.
    let scene =
        |k: usize| fleet_driver::scene::load(&dir_of(k).join("scene.ron"), &[]).expect("cell scene").scene;
    for k in [2, 3] {
        let allocation = scene(k).allocation;
        let c = allocation.config::<fleet_plugins::priority::BudgetRandomPriority>();
        assert_eq!(c.map(|c| c.budget.get()), Some(mean.round()), "cell {k}: {allocation:?}");
    }
    for k in [4, 5] {
        let scene = scene(k);
        let learned = scene.agent.config::<fleet_policies::LearnedAgent>().expect("a learned agent");
        assert_eq!(learned.pretraining.demonstrations as f64, 200.0 + mean.round());
    }
    // No ROHE for Behavior Cloning in the summary table.
    let summary = std::fs::read_to_string(out.join("summary.md")).expect("summary");
    let bc = summary.lines().find(|l| l.starts_with("| Behavior Cloning |")).expect("BC row");
    assert_eq!(bc.split('|').nth(11).map(str::trim), Some("–"), "{summary}");

    // Interrupted: a reference cell and a dependent cell lost their outputs. The rerun derives
    // the same values and writes the same manifest and scenes.
    let scenes_before: Vec<String> =
        (0..6).map(|k| std::fs::read_to_string(dir_of(k).join("scene.ron")).expect("scene")).collect();
    std::fs::remove_file(dir_of(1).join("summary.json")).expect("remove");
    std::fs::remove_dir_all(dir_of(4)).expect("remove");
    let again = ok(&fleet(&["sweep", &sweep_arg, "--out", &out_arg], dir.path()));
    assert!(again.contains("2 cells run, 4 skipped"), "{again}");
    assert_eq!(std::fs::read_to_string(out.join("manifest.json")).expect("manifest"), manifest_text);
    for (k, before) in scenes_before.iter().enumerate() {
        assert_eq!(&std::fs::read_to_string(dir_of(k).join("scene.ron")).expect("scene"), before, "cell {k}");
    }
}

/// C.U.R. with three warmups (the paper's T/10, and 0 and a shorter one) as groups of one sweep:
/// each runs with its own t_W, and Random's budget still comes from the one group it names.
#[test]
fn warmups_are_groups_of_one_sweep_and_the_budget_comes_from_the_named_one() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = derived_sweep(dir.path());
    let text = std::fs::read_to_string(&sweep).expect("sweep").replace(
        "uncertainty_threshold: 0.0, warmup: 10))),",
        "uncertainty_threshold: 0.0, warmup: 10))),
        (name: \"C.U.R. t_W=0\", allocation: Cur((order: \"CUR\", uncertainty_threshold: 0.0, warmup: 0))),
        (name: \"C.U.R. t_W=3\", allocation: Cur((order: \"CUR\", uncertainty_threshold: 0.0, warmup: 3))),",
    );
    assert!(text.contains("C.U.R. t_W=0"), "the fixture's C.U.R. preset changed");
    std::fs::write(&sweep, text).expect("write");
    let out = dir.path().join("out");
    ok(&fleet(
        &["sweep", &sweep.display().to_string(), "--out", &out.display().to_string(), "--jobs", "2"],
        dir.path(),
    ));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).expect("manifest"))
            .expect("json");
    let groups: Vec<&str> =
        manifest["groups"].as_array().expect("groups").iter().filter_map(|g| g.as_str()).collect();
    assert_eq!(groups, ["C.U.R.", "C.U.R. t_W=0", "C.U.R. t_W=3", "Random", "Behavior Cloning"]);
    let cells = manifest["cells"].as_array().expect("cells");
    let dir_of = |k: usize| out.join("cells").join(cells[k]["id"].as_str().expect("id"));
    let warmup = |k: usize| {
        let scene = fleet_driver::scene::load(&dir_of(k).join("scene.ron"), &[]).expect("cell scene").scene;
        scene.allocation.config::<fleet_plugins::priority::CurPriority>().map(|c| c.warmup)
    };
    assert_eq!([0, 1, 2, 3, 4, 5].map(warmup), [Some(10), Some(10), Some(0), Some(0), Some(3), Some(3)]);
    let mean = (final_human_actions(&dir_of(0)) + final_human_actions(&dir_of(1))) / 2.0;
    assert_eq!(manifest["derived"][0]["from"], "C.U.R.");
    assert_eq!(manifest["derived"][0]["value"].as_f64(), Some(mean.round()));
    let budget = fleet_driver::scene::load(&dir_of(6).join("scene.ron"), &[]).expect("Random's scene").scene;
    let random =
        budget.allocation.config::<fleet_plugins::priority::BudgetRandomPriority>().map(|c| c.budget.get());
    assert_eq!(random, Some(mean.round()), "Random's first cell runs with C.U.R.'s budget");
}

#[test]
fn a_derive_naming_no_preset_is_rejected_with_its_position() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = derived_sweep(dir.path());
    let text =
        std::fs::read_to_string(&sweep).expect("sweep").replace("from: \"C.U.R.\")]", "from: \"CUR\")]");
    std::fs::write(&sweep, text).expect("write");
    let out = fleet(&["sweep", &sweep.display().to_string(), "--check"], dir.path());
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("derived.ron:") && stderr.contains("no preset \"CUR\""), "{stderr}");
}

/// A sweep writes into its own directory (and resumes there), not into one holding something
/// else, unless told `--force`.
#[test]
fn a_sweep_refuses_a_directory_that_is_not_its_own_unless_forced() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::create_dir_all(dir.path().join("run")).expect("dir");
    std::fs::write(dir.path().join("run/summary.json"), "{}").expect("a run's summary");
    std::fs::create_dir_all(dir.path().join("other")).expect("dir");
    std::fs::write(dir.path().join("other/manifest.json"), r#"{"sweep": "navigation_main"}"#)
        .expect("manifest");
    for (out, what) in
        [("run", "a finished run"), ("other", "the output of another sweep (`navigation_main`)")]
    {
        let o = fleet(&["sweep", &smoke(), "--out", out], dir.path());
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "the sweep wrote into {out}");
        assert!(stderr.contains(&format!("{out}: {what} is already there; give --force")), "{stderr}");
        assert!(!dir.path().join(out).join("cells").exists(), "{out} was written into");
    }
    let o = fleet(&["sweep", &smoke(), "--out", "other", "--force", "--jobs", "2"], dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.path().join("other/aggregate.csv").is_file());
    let manifest = std::fs::read_to_string(dir.path().join("other/manifest.json")).expect("manifest");
    assert!(manifest.contains("\"sweep\": \"smoke\""), "{manifest}");
}

/// A cell stopped midway (a crash, Ctrl-C) continues from its saved state when the sweep runs
/// again: with its state damaged the cell fails naming it, with its state intact it ends as the
/// uninterrupted cell did.
#[test]
fn a_sweep_resumes_a_cell_stopped_midway_from_its_saved_state() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = finished_smoke(dir.path());
    let out_arg = out.display().to_string();
    let id = "03-random-m-3-s2";
    let cell = out.join("cells").join(id);
    let whole = std::fs::read(cell.join("metrics.csv")).expect("metrics");
    let aggregate = std::fs::read(out.join("aggregate.csv")).expect("aggregate");
    std::fs::copy(cell.join("scene.ron"), dir.path().join("cell.ron")).expect("scene");
    std::fs::remove_dir_all(&cell).expect("remove the cell");
    let crashed = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["run", "cell.ron", "--out", &cell.display().to_string(), "--quiet"])
        .env("FLEET_FAILPOINT", "after-step:150")
        .current_dir(dir.path())
        .output()
        .expect("fleet runs");
    assert!(!crashed.status.success());
    let state = out.join("cells").join(format!("{id}.incomplete")).join("state.bin");
    let good = std::fs::read(&state).expect("a state was saved");
    let mut bad = good.clone();
    bad[good.len() / 2] ^= 1;
    std::fs::write(&state, &bad).expect("damage");
    let failed = fleet(&["sweep", &smoke(), "--out", &out_arg, "--jobs", "2"], dir.path());
    let stderr = String::from_utf8_lossy(&failed.stderr);
    assert!(!failed.status.success(), "the damaged state was not read");
    assert!(
        stderr.contains(&format!("cells/{id}"))
            && stderr.contains("state.bin")
            && stderr.contains("checksum"),
        "{stderr}"
    );
    std::fs::write(&state, &good).expect("repair");
    let report = ok(&fleet(&["sweep", &smoke(), "--out", &out_arg, "--jobs", "2"], dir.path()));
    assert!(report.contains("1 cells run, 7 skipped"), "{report}");
    assert_eq!(std::fs::read(cell.join("metrics.csv")).expect("metrics"), whole);
    assert_eq!(std::fs::read(out.join("aggregate.csv")).expect("aggregate"), aggregate);
}

#[test]
fn a_cell_runs_alone_from_its_manifest_scene_to_the_same_metrics() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = finished_smoke(dir.path());
    let id = "03-random-m-3-s2";
    ok(&fleet(&["run", &format!("cells/{id}/scene.ron"), "--out", "alone", "--quiet"], &out));
    assert_eq!(
        std::fs::read(out.join("cells").join(id).join("metrics.csv")).expect("cell"),
        std::fs::read(out.join("alone/metrics.csv")).expect("alone")
    );
}

#[test]
fn bad_sweep_files_are_rejected_with_their_position_and_write_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::copy(sweeps().join("../navigation.ron"), dir.path().join("navigation.ron")).expect("scene");
    let good = std::fs::read_to_string(sweeps().join("smoke.ron"))
        .expect("smoke")
        .replace("\"../navigation.ron\"", "\"navigation.ron\"");
    let cases: Vec<(&str, String, Vec<&str>)> = vec![
        ("typo.ron", good.replace("seeds:", "sedes:"), vec!["typo.ron:6:", "sedes"]),
        (
            "axis.ron",
            good.replace("values: [1, 3]", "values: [1, 30]"),
            vec!["axis.ron:17:", "axis `fleet.humans` = 30", "must not exceed"],
        ),
        (
            "preset.ron",
            good.replace("order: \"CUR\"", "order: \"CXR\""),
            vec!["preset.ron:13:", "preset `C.U.R.`", "X"],
        ),
        ("type.ron", good.replace("threshold: 0.6", "threshold: 1.6"), vec!["type.ron:14:", "threshold"]),
        (
            "path.ron",
            good.replace("\"fleet.humans\"", "\"fleet.humanz\""),
            vec!["path.ron:17:", "axis `fleet.humanz`", "no field `humanz`"],
        ),
        ("scene.ron", good.replace("\"navigation.ron\"", "\"missing.ron\""), vec!["scene.ron:5:", "`scene`"]),
        ("seeds.ron", good.replace("seeds: [1, 2]", "seeds: [1, 1]"), vec!["seeds.ron:6:", "listed twice"]),
        (
            "custom.ron",
            good.replace(
                "allocation: Random((threshold: 0.6))",
                "allocation: Custom(name: \"nobody\", config: ())",
            ),
            vec!["custom.ron:14:", "no priority function is registered as `nobody`", "Registry::priority"],
        ),
        (
            "slurm.ron",
            good.replace("seeds: [1, 2],", "seeds: [1, 2],\n    slurm: (time: \"1:00\\nrm -rf /\"),"),
            vec!["slurm.ron:7:", "field `slurm.time`", "\"1:00\\nrm -rf /\" is not one word"],
        ),
        (
            "slurm_typo.ron",
            good.replace("seeds: [1, 2],", "seeds: [1, 2],\n    slurm: (cpu: 2),"),
            vec!["slurm_typo.ron:7:", "`slurm.cpu`"],
        ),
        (
            "texts.ron",
            good.replace("values: [1, 3]", "values: [1, 3], texts: [\"1\"]"),
            vec!["texts.ron:17:", "`values` or `texts`, not both"],
        ),
        (
            "slurm_arg.ron",
            good.replace("seeds: [1, 2],", "seeds: [1, 2],\n    slurm: (args: [\"partition=batch\"]),"),
            vec!["slurm_arg.ron:7:", "field `slurm.args`", "not one sbatch option"],
        ),
    ];
    for (name, text, expected) in cases {
        std::fs::write(dir.path().join(name), text).expect("write");
        let out = fleet(&["sweep", name, "--out", "out"], dir.path());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name} was accepted");
        for e in expected {
            assert!(stderr.contains(e), "{name}: `{e}` missing from: {stderr}");
        }
        assert!(!dir.path().join("out").exists() && !dir.path().join("runs").exists(), "{name} wrote output");
        let check = fleet(&["sweep", name, "--check"], dir.path());
        assert!(!check.status.success(), "{name} passed --check");
    }
}

/// A cell whose run fails (here: a file stands where its run writes its outputs) ends alone: the
/// other cells finish, the sweep names the failed cell, writes no aggregate, and exits non-zero.
#[test]
fn a_failing_cell_ends_alone_and_fails_the_sweep() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::copy(sweeps().join("../navigation.ron"), dir.path().join("navigation.ron")).expect("scene");
    let text = std::fs::read_to_string(sweeps().join("smoke.ron"))
        .expect("smoke")
        .replace("\"../navigation.ron\"", "\"navigation.ron\"");
    std::fs::write(dir.path().join("failing.ron"), text).expect("write");
    std::fs::create_dir_all(dir.path().join("out/cells")).expect("cells");
    std::fs::write(dir.path().join("out/cells/02-random-m-1-s1.incomplete"), "in the way").expect("block");
    // `--force`: the directory holds the blocker and no manifest yet.
    let out = fleet(&["sweep", "failing.ron", "--out", "out", "--jobs", "2", "--force"], dir.path());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("1 of 8 cells failed") && stderr.contains("cells/02-random-m-1-s1"), "{stderr}");
    assert!(stderr.contains("02-random-m-1-s1.incomplete"), "{stderr}");
    assert!(dir.path().join("out/cells/00-c-u-r-m-1-s1/summary.json").is_file());
    assert!(dir.path().join("out/cells/03-random-m-3-s2/summary.json").is_file());
    assert!(!dir.path().join("out/cells/02-random-m-1-s1/summary.json").exists());
    assert!(!dir.path().join("out/aggregate.csv").exists());
}

#[test]
fn every_sweep_file_resolves_all_its_cells() {
    let mut files: Vec<PathBuf> = std::fs::read_dir(sweeps())
        .expect("scenes/sweeps")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "ron"))
        .collect();
    files.sort();
    assert!(files.len() >= 6, "{files:?}");
    for file in files {
        let plan = fleet_studies::sweep::plan(&file).unwrap_or_else(|e| panic!("{e}"));
        assert!(!plan.cells.is_empty(), "{}", file.display());
        let ids: std::collections::BTreeSet<&str> = plan.cells.iter().map(|c| c.id.as_str()).collect();
        assert_eq!(ids.len(), plan.cells.len(), "{}: cell ids are unique", file.display());
    }
}

#[test]
fn an_axis_of_texts_sets_values_that_hold_variants() {
    let file = sweeps().join("assumptions_latency.ron");
    let plan = fleet_studies::sweep::plan(&file).unwrap_or_else(|e| panic!("{e}"));
    let latencies: std::collections::BTreeSet<String> =
        plan.cells.iter().map(|c| format!("{:?}", c.scene.scene.latency)).collect();
    assert_eq!(latencies.len(), 3, "{latencies:?}");
    assert!(latencies.contains("None") && latencies.contains("Some(Fixed(5))"), "{latencies:?}");
}

#[test]
fn the_readme_sweep_example_resolves() {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).expect("readme");
    let start = readme.find("\nSweep(").expect("a sweep example") + 1;
    let end = readme[start..].find("\n)\n").expect("its end") + start + 3;
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::copy(sweeps().join("../navigation_cur.ron"), dir.path().join("navigation_cur.ron"))
        .expect("scene");
    std::fs::create_dir(dir.path().join("sweeps")).expect("dir");
    let path = dir.path().join("sweeps/example.ron");
    std::fs::write(&path, &readme[start..end]).expect("write");
    let plan = fleet_studies::sweep::plan(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!((plan.groups.len(), plan.cells.len()), (6, 18));
    assert_eq!(plan.groups[4], "BC, M=5");
}

const SCENE: &str = "Scene(
    seed: 1,
    fleet: (robots: 8, humans: 2, min_teleop: 3, hard_reset: 2, steps: 100),
    environment: Navigation(()),
    agent: Expert((noise: 1.0)),
    allocation: Random((threshold: 0.6)),
)
";

#[test]
fn plot_groups_run_directories_that_differ_only_in_the_seed() {
    let dir = tempfile::tempdir().expect("temp dir");
    std::fs::write(dir.path().join("good.ron"), SCENE).expect("scene");
    for args in [
        vec!["run", "good.ron", "--quiet", "--seed", "1"],
        vec!["run", "good.ron", "--quiet", "--seed", "2"],
        vec![
            "run",
            "good.ron",
            "--quiet",
            "--seed",
            "1",
            "--set",
            "fleet.humans=1",
            "--out",
            "runs/one-human-1",
        ],
    ] {
        ok(&fleet(&args, dir.path()));
    }
    let out =
        ok(&fleet(&["plot", "runs/good-1", "runs/good-2", "runs/one-human-1", "--out", "fig"], dir.path()));
    assert!(out.contains("fig/plot.svg") && out.contains("fig/plot.png"), "--out is a folder: {out}");
    let svg = svg_text(&dir.path().join("fig/plot.svg"));
    // plotters writes each text on its own line.
    assert!(svg.contains("\ngood\n") && svg.contains("\none-human\n"), "two groups in the legend");
    assert!(!svg.contains("\ngood (2)\n"), "the two seeds of `good` are one group");
    assert_eq!(png_size(&dir.path().join("fig/plot.png")).0, 1200);
    // The default metrics are `fleet compare`'s, completed resets among them.
    assert!(svg.contains("Cumulative completed resets"), "the default metrics are compare's");

    // A single run plots into its own directory, again and again.
    ok(&fleet(&["plot", "runs/good-1"], dir.path()));
    ok(&fleet(&["plot", "runs/good-1"], dir.path()));
    png_size(&dir.path().join("runs/good-1/plot.png"));

    // What was drawn or compared from other folders is not replaced without --force.
    let before = std::fs::read(dir.path().join("fig/plot.svg")).expect("plot");
    let again = fleet(&["plot", "runs/good-1", "runs/one-human-1", "--out", "fig"], dir.path());
    assert!(!again.status.success(), "a plot of other folders is not replaced");
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(stderr.contains("fig/plot.svg is already there") && stderr.contains("--force"), "{stderr}");
    assert_eq!(std::fs::read(dir.path().join("fig/plot.svg")).expect("plot"), before, "left as it was");
    ok(&fleet(&["plot", "runs/good-1", "runs/one-human-1", "--out", "fig", "--force"], dir.path()));
    assert_ne!(
        std::fs::read(dir.path().join("fig/plot.svg")).expect("plot"),
        before,
        "replaced with --force"
    );
    ok(&fleet(&["compare", "runs/good-1", "runs/one-human-1", "-q"], dir.path()));
    let twice = fleet(&["compare", "runs/good-1", "runs/one-human-1", "-q"], dir.path());
    assert!(
        !twice.status.success()
            && String::from_utf8_lossy(&twice.stderr).contains("runs/good-1/compare.md is already there"),
        "{}",
        String::from_utf8_lossy(&twice.stderr)
    );
    ok(&fleet(&["compare", "runs/good-1", "runs/one-human-1", "-q", "--force"], dir.path()));
    // A folder's own comparison is written again from it without a word.
    ok(&fleet(&["compare", "runs/good-2", "-q"], dir.path()));
    ok(&fleet(&["compare", "runs/good-2", "-q"], dir.path()));

    let bad = fleet(&["plot", "runs/good-1", "--metric", "speed"], dir.path());
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("unknown metric `speed`"));
    let none = fleet(&["plot", "good.ron"], dir.path());
    assert!(!none.status.success() && String::from_utf8_lossy(&none.stderr).contains("neither"));
}

fn fleet_env(args: &[&str], cwd: &Path, env: &[(&str, &str)]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_fleet"));
    command.args(args).current_dir(cwd).env_remove("SLURM_ARRAY_TASK_ID").env_remove("JOB_COMPLETION_INDEX");
    for (name, value) in env {
        command.env(name, value);
    }
    command.output().expect("fleet runs")
}

/// `fleet sweep DIR --cell I`, the unit of work of a cluster's array task: a finished cell is
/// left alone, a missing one runs, one stopped midway resumes, each to the bytes of the whole
/// sweep; the index may come from SLURM_ARRAY_TASK_ID; a bad index or a bare DIR is refused.
#[test]
fn a_cell_of_a_sweep_directory_runs_by_its_index_once_and_resumes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = finished_smoke(dir.path());
    let out_arg = out.display().to_string();
    let id = "03-random-m-3-s2";
    let cell = out.join("cells").join(id);
    let whole = std::fs::read(cell.join("metrics.csv")).expect("metrics");
    let summary_time = mtime(&cell.join("summary.json"));

    // Finished: nothing to do, nothing written.
    let again = ok(&fleet_env(&["sweep", &out_arg, "--cell", "7"], dir.path(), &[]));
    assert!(again.contains(&format!("cells/{id}: finished before, nothing to do")), "{again}");
    assert_eq!(mtime(&cell.join("summary.json")), summary_time);

    // Lost: runs again, by id as well as by index, to the same bytes.
    std::fs::remove_dir_all(&cell).expect("remove");
    let ran = ok(&fleet_env(&["sweep", &out_arg, "--cell", id], dir.path(), &[]));
    assert!(ran.contains(&format!("cells/{id}: finished")), "{ran}");
    assert_eq!(std::fs::read(cell.join("metrics.csv")).expect("metrics"), whole);

    // Stopped midway: the task is killed after a state was saved; run again, it resumes.
    std::fs::remove_dir_all(&cell).expect("remove");
    let crashed = fleet_env(
        &["sweep", &out_arg],
        dir.path(),
        &[("SLURM_ARRAY_TASK_ID", "7"), ("FLEET_FAILPOINT", "after-step:150")],
    );
    assert!(!crashed.status.success(), "the failpoint did not stop the cell");
    assert!(out.join("cells").join(format!("{id}.incomplete/state.bin")).is_file());
    let resumed = fleet_env(&["sweep", &out_arg], dir.path(), &[("SLURM_ARRAY_TASK_ID", "7")]);
    ok(&resumed);
    let log = String::from_utf8_lossy(&resumed.stderr);
    assert!(log.contains(&format!("resumed  {id} from its saved state")), "{log}");
    assert_eq!(std::fs::read(cell.join("metrics.csv")).expect("metrics"), whole);

    for (args, expected) in [
        (vec!["sweep", &out_arg, "--cell", "8"], "has no cell 8: its 8 cells are 0 to 7"),
        (vec!["sweep", &out_arg, "--cell", "no-such-cell"], "has no cell no-such-cell"),
        (
            vec!["sweep", &out_arg],
            "say what to do with it: --cell I, --status, --collect or --resubmit-failed",
        ),
        (vec!["sweep", &smoke(), "--cell", "1"], "take a sweep's output directory, not a file"),
        (vec!["sweep", &dir.path().display().to_string(), "--cell", "1"], "not a sweep's output directory"),
    ] {
        let o = fleet_env(&args, dir.path(), &[]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && stderr.contains(expected), "{args:?}: {stderr}");
    }
}

/// `--collect` aggregates the finished cells alone: with every cell finished, the local engine's
/// bytes; with one missing, it says so and its group has one run fewer.
#[test]
fn collect_aggregates_the_finished_cells_to_the_local_engines_bytes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = finished_smoke(dir.path());
    let out_arg = out.display().to_string();
    let files = ["aggregate.csv", "summary.md", "plot.svg", "plot.png", "compare.md", "compare.json"];
    let local: Vec<Vec<u8>> = files.iter().map(|f| std::fs::read(out.join(f)).expect("output")).collect();
    for f in files {
        std::fs::remove_file(out.join(f)).expect("remove");
    }
    let collected = ok(&fleet_env(&["sweep", &out_arg, "--collect"], dir.path(), &[]));
    assert!(collected.contains("8 of 8 cells collected"), "{collected}");
    for (f, bytes) in files.iter().zip(&local) {
        assert_eq!(&std::fs::read(out.join(f)).expect("collected"), bytes, "{f}");
    }
    std::fs::remove_file(out.join("cells/03-random-m-3-s2/summary.json")).expect("remove");
    let partial = ok(&fleet_env(&["sweep", &out_arg, "--collect"], dir.path(), &[]));
    assert!(
        partial.contains("7 of 8 cells collected") && partial.contains("left out: 03-random-m-3-s2"),
        "{partial}"
    );
    let summary = std::fs::read_to_string(out.join("summary.md")).expect("summary");
    assert!(summary.lines().any(|l| l.starts_with("| Random, M=3 | 1 |")), "{summary}");
}

/// A dependent cell run by index before its reference cells have finished is refused, naming
/// them; nothing is run or derived.
#[test]
fn a_dependent_cell_waits_for_its_reference_cells() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = derived_sweep(dir.path());
    let out = dir.path().join("out");
    let out_arg = out.display().to_string();
    ok(&fleet(&["sweep", &sweep.display().to_string(), "--out", &out_arg, "--jobs", "2"], dir.path()));
    // As before derivation: no values, a reference cell unfinished, the dependent cells not run.
    let text = std::fs::read_to_string(out.join("manifest.json")).expect("manifest");
    let mut manifest: serde_json::Value = serde_json::from_str(&text).expect("json");
    for d in manifest["derived"].as_array_mut().expect("derived") {
        d["value"] = serde_json::Value::Null;
    }
    // The derived override is the last of each dependent cell's.
    for c in manifest["cells"].as_array_mut().expect("cells") {
        if c["group"] != 0 {
            c["overrides"].as_array_mut().expect("overrides").pop();
        }
    }
    std::fs::write(out.join("manifest.json"), serde_json::to_string_pretty(&manifest).expect("json"))
        .expect("write");
    std::fs::remove_file(out.join("cells/00-c-u-r-s2/summary.json")).expect("remove");
    std::fs::remove_dir_all(out.join("cells/01-random-s1")).expect("remove");
    let o = fleet_env(&["sweep", &out_arg, "--cell", "2"], dir.path(), &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "the dependent cell ran");
    assert!(
        stderr.contains("derived from \"C.U.R.\"") && stderr.contains("not all finished: 00-c-u-r-s2"),
        "{stderr}"
    );
    assert!(!out.join("cells/01-random-s1").exists());
    let after: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).expect("manifest"))
            .expect("json");
    assert!(after["derived"][0]["value"].is_null());
}

/// The contract any other scheduler uses: `--prepare` writes the directory and runs nothing,
/// `--cell I` for every cell (the dependent ones deriving their values first), `--collect` —
/// and every output is the local engine's, byte for byte.
#[test]
fn a_prepared_directory_run_cell_by_cell_gives_the_local_engines_outputs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = derived_sweep(dir.path()).display().to_string();
    let out = dir.path().join("cells-by-hand");
    let out_arg = out.display().to_string();
    let prepared = ok(&fleet_env(&["sweep", &sweep, "--prepare", "--out", &out_arg], dir.path(), &[]));
    assert!(prepared.contains("6 cells, none run; run each with `fleet sweep"), "{prepared}");
    assert!(!out.join("cells/00-c-u-r-s1/metrics.csv").exists(), "--prepare ran a cell");
    ok(&fleet_env(&["sweep", &out_arg, "--cell", "0"], dir.path(), &[]));
    // Prepared again after a cell finished: the count says so.
    let again = ok(&fleet_env(&["sweep", &sweep, "--prepare", "--out", &out_arg], dir.path(), &[]));
    assert!(again.contains("6 cells, 1 finished, 5 to run;"), "{again}");
    for i in 1..6 {
        ok(&fleet_env(&["sweep", &out_arg, "--cell", &i.to_string()], dir.path(), &[]));
    }
    ok(&fleet_env(&["sweep", &out_arg, "--collect"], dir.path(), &[]));

    let local = dir.path().join("local");
    ok(&fleet(&["sweep", &sweep, "--out", &local.display().to_string(), "--jobs", "2"], dir.path()));
    let manifest = std::fs::read_to_string(local.join("manifest.json")).expect("manifest");
    assert_eq!(std::fs::read_to_string(out.join("manifest.json")).expect("manifest"), manifest);
    let manifest: serde_json::Value = serde_json::from_str(&manifest).expect("json");
    for cell in manifest["cells"].as_array().expect("cells") {
        let id = cell["id"].as_str().expect("id");
        for file in ["scene.ron", "metrics.csv"] {
            assert!(
                std::fs::read(out.join("cells").join(id).join(file)).expect("by hand")
                    == std::fs::read(local.join("cells").join(id).join(file)).expect("local"),
                "cells/{id}/{file}"
            );
        }
    }
    for file in ["aggregate.csv", "summary.md", "plot.svg"] {
        assert!(
            std::fs::read(out.join(file)).expect("by hand")
                == std::fs::read(local.join(file)).expect("local"),
            "{file}"
        );
    }
}

/// `--engine slurm` where Slurm's commands are missing says so and writes nothing.
#[test]
fn the_slurm_engine_without_sbatch_says_so_and_writes_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let empty = dir.path().join("no-slurm");
    std::fs::create_dir_all(&empty).expect("dir");
    let o = fleet_env(
        &["sweep", &smoke(), "--engine", "slurm", "--out", "out"],
        dir.path(),
        &[("PATH", &empty.display().to_string())],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "submitted without sbatch");
    assert!(stderr.contains("`sbatch` is not on this machine's PATH"), "{stderr}");
    assert!(!dir.path().join("out").exists(), "the output directory was written");
}

/// A sweep of learners: two presets and two seeds of a tiny learned navigation fleet.
fn learned_sweep(dir: &Path) -> PathBuf {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let text = format!(
        r#"Sweep(
    scene: "{}",
    seeds: [1, 2],
    set: [
        "fleet.robots=10",
        "fleet.humans=2",
        "fleet.steps=40",
        "agent=Learned((members: 3, hidden: [24, 24], batch_size: 32, train_after: 0, pretraining: (demonstrations: 200, policy_steps: 25, constraint_data: 400, critic_steps: 25)))",
    ],
    presets: [
        (name: "C.U.R.", allocation: Cur((order: "CUR", uncertainty_threshold: 0.05, risk_threshold: 0.5, warmup: 4))),
        (name: "Random", allocation: Random((threshold: 0.6))),
    ],
)
"#,
        scene.display()
    );
    let path = dir.join("learned.ron");
    std::fs::write(&path, text).expect("write sweep");
    path
}

/// Every output of a run that must not depend on where its pretraining came from.
fn same_outputs(a: &Path, b: &Path) {
    for file in ["metrics.csv", "human_data.bin", "checkpoints/final/policy.safetensors"] {
        let read =
            |dir: &Path| std::fs::read(dir.join(file)).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        assert!(read(a) == read(b), "{file} differs between {} and {}", a.display(), b.display());
    }
}

#[test]
fn cells_that_share_a_seed_and_an_agent_pretrain_once_to_the_same_bytes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = learned_sweep(dir.path());
    ok(&fleet(&["sweep", &sweep.display().to_string(), "--out", "out", "--jobs", "2"], dir.path()));
    let out = dir.path().join("out");
    // One pretraining per seed, shared by both presets (which run at once and take turns).
    let mut stored: Vec<String> = std::fs::read_dir(out.join("pretrained"))
        .expect("a store")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|name| name.ends_with(".state"))
        .collect();
    stored.sort();
    assert_eq!(stored.len(), 2, "{stored:?}");
    // Each cell is what the same scene gives when it pretrains on its own.
    let cells: Vec<PathBuf> =
        std::fs::read_dir(out.join("cells")).expect("cells").flatten().map(|e| e.path()).collect();
    assert_eq!(cells.len(), 4);
    for cell in &cells {
        let scene = cell.join("scene.ron").display().to_string();
        let alone = dir.path().join(format!("alone-{}", cell.file_name().expect("a name").to_string_lossy()));
        ok(&fleet(&["run", &scene, "--out", &alone.display().to_string(), "--quiet"], dir.path()));
        same_outputs(cell, &alone);
    }
    // A damaged stored pretraining is computed again, replaced, and changes nothing.
    let first = out.join("pretrained").join(&stored[0]);
    let mut bytes = std::fs::read(&first).expect("stored");
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x55;
    std::fs::write(&first, &bytes).expect("damage");
    for cell in &cells {
        let scene = cell.join("scene.ron").display().to_string();
        let again = dir.path().join(format!("again-{}", cell.file_name().expect("a name").to_string_lossy()));
        let store = out.join("pretrained").display().to_string();
        ok(&fleet(
            &["run", &scene, "--out", &again.display().to_string(), "--pretrained", &store, "--quiet"],
            dir.path(),
        ));
        same_outputs(cell, &again);
    }
    assert_ne!(std::fs::read(&first).expect("stored"), bytes, "the damaged file was replaced");
}

/// The smoke sweep with claims: one that the cells decide, one against itself.
fn claimed_sweep(dir: &Path, claims: &str) -> PathBuf {
    let text = std::fs::read_to_string(sweeps().join("smoke.ron")).expect("smoke");
    let text = text.replace("\"../navigation.ron\"", &format!("{:?}", sweeps().join("../navigation.ron")));
    let body = text.trim_end().strip_suffix(')').expect("a sweep ends with )");
    let path = dir.join("claimed.ron");
    std::fs::write(&path, format!("{body}    claims: [{claims}],\n)\n")).expect("write");
    path
}

/// `fleet compare` over a sweep with claims: every group and pair with intervals, the claims read
/// by their intervals into claims.json and compare.md, the same bytes again; a claim naming no
/// group is refused by the sweep with its position.
#[test]
fn compare_reads_a_sweeps_claims_from_its_cells_with_intervals() {
    let dir = tempfile::tempdir().expect("temp dir");
    let claims = r#"
        (text: "C.U.R. has fewer violations with 3 humans", group: "C.U.R., M=3", metric: "violations", side: Lower, than: ["Random, M=3"]),
        (text: "Three humans help more than one", group: "Random, M=3", metric: "human_actions", side: Higher, than: ["Random, M=1"]),
    "#;
    let sweep = claimed_sweep(dir.path(), claims);
    ok(&fleet(&["sweep", &sweep.display().to_string(), "--out", "s", "--jobs", "2"], dir.path()));
    let manifest = std::fs::read_to_string(dir.path().join("s/manifest.json")).expect("manifest");
    assert!(manifest.contains("Three humans help more than one"), "the claims travel with the cells");
    let stdout = ok(&fleet(&["compare", "s"], dir.path()));
    assert!(stdout.contains("| claim | verdict |") && stdout.contains("## `rohe` at t = 399"), "{stdout}");
    let claims: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("s/claims.json")).expect("claims"))
            .expect("json");
    let readings = claims["claims"].as_array().expect("claims");
    assert_eq!(readings.len(), 2);
    for reading in readings {
        // The verdict follows from the intervals written beside it.
        let lower = reading["claim"]["side"] == "Lower";
        let sides: Vec<(f64, f64)> = reading["against"]
            .as_array()
            .expect("against")
            .iter()
            .map(|p| {
                let (lo, hi) = (
                    p["difference_interval"]["lo"].as_f64().expect("lo"),
                    p["difference_interval"]["hi"].as_f64().expect("hi"),
                );
                if lower { (-hi, -lo) } else { (lo, hi) }
            })
            .collect();
        let expected = if sides.iter().all(|&(lo, _)| lo > 0.0) {
            "holds"
        } else if sides.iter().any(|&(_, hi)| hi < 0.0) {
            "does_not_hold"
        } else {
            "inconclusive"
        };
        assert_eq!(reading["verdict"], expected, "{reading}");
    }
    // With three humans, Random's humans act more than one human can: every seed, every resample.
    assert_eq!(readings[1]["verdict"], "holds", "{}", readings[1]);
    let compared = std::fs::read(dir.path().join("s/compare.json")).expect("compare.json");
    ok(&fleet(&["compare", "s", "-q"], dir.path()));
    assert_eq!(
        std::fs::read(dir.path().join("s/compare.json")).expect("again"),
        compared,
        "seeded: same bytes"
    );
    let md = std::fs::read_to_string(dir.path().join("s/compare.md")).expect("compare.md");
    // Its unit, and two seeds a group: weak.
    assert!(
        md.contains(
            "Three humans help more than one (t = 399; robot-steps with a human) | **holds** (weak: 2 runs)"
        ),
        "{md}"
    );
    assert!(md.contains("here the exact bootstrap"), "{md}");
    // The claims of studies as one table, from their claims.json.
    let table = ok(&fleet(&["compare", "--table", "s"], dir.path()));
    let row = table
        .lines()
        .find(|l| l.starts_with("| Three humans help more than one |"))
        .expect("the claim's row");
    assert!(
        row.contains("| holds, weak (2 runs) (vs Random, M=1: ")
            && row.ends_with("robot-steps with a human) |"),
        "{table}"
    );
    let missing = fleet(&["compare", "--table", "."], dir.path());
    assert!(!missing.status.success() && String::from_utf8_lossy(&missing.stderr).contains("claims.json"));

    // A claim about a group the sweep does not have: refused, naming it and where it is.
    let bad = claimed_sweep(
        dir.path(),
        r#"(text: "Thrifty wins", group: "Thrifty", metric: "successes", side: Higher),"#,
    );
    let out = fleet(&["sweep", &bad.display().to_string(), "--out", "t"], dir.path());
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("claimed.ron:") && stderr.contains("no group `Thrifty`"), "{stderr}");
    assert!(!dir.path().join("t").exists(), "nothing written");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for entry in std::fs::read_dir(from).expect("read dir") {
        let entry = entry.expect("entry");
        let target = to.join(entry.file_name());
        if entry.file_type().expect("type").is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), &target).expect("copy");
        }
    }
}

/// The committed smoke study (`results/smoke`, made by `fleet sweep scenes/sweeps/smoke.ron --out
/// results/smoke`) is what this binary writes, cell for cell; a changed byte in a copy of it is
/// found and named by file, row and column, and the verification fails.
#[test]
fn verify_reproduces_the_committed_smoke_study_and_names_a_changed_byte() {
    let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("results/smoke");
    let dir = tempfile::tempdir().expect("temp dir");
    let copy = dir.path().join("smoke");
    copy_dir(&committed, &copy);
    let stdout = ok(&fleet(&["sweep", "smoke", "--verify"], dir.path()));
    assert!(stdout.contains("smoke: 8 cells re-run, every output the same"), "{stdout}");
    let chosen = ok(&fleet(&["sweep", "smoke", "--verify", "--pick", "3", "--pick-seed", "2"], dir.path()));
    assert_eq!(chosen.lines().filter(|l| l.ends_with(": reproduced")).count(), 3, "{chosen}");
    // The former names pick the same cells, with a note that names the new ones.
    let former = fleet(&["sweep", "smoke", "--verify", "--cells", "3", "--seed", "2"], dir.path());
    assert_eq!(String::from_utf8_lossy(&former.stdout), chosen);
    let notes = String::from_utf8_lossy(&former.stderr);
    assert!(
        notes.contains("--cells is now --pick") && notes.contains("--seed is now --pick-seed"),
        "{notes}"
    );

    // Cells named by id or index, and one more at random beside them.
    let named = ok(&fleet(
        &["sweep", "smoke", "--verify", "--cell", "03-random-m-3-s1", "--cell", "1", "--pick", "1"],
        dir.path(),
    ));
    let ids: Vec<&str> = named.lines().filter_map(|l| l.strip_suffix(": reproduced")).collect();
    assert_eq!(ids.len(), 3, "{named}");
    assert!(ids.contains(&"cells/03-random-m-3-s1") && ids.contains(&"cells/00-c-u-r-m-1-s2"), "{named}");
    let unknown = fleet(&["sweep", "smoke", "--verify", "--cell", "09-random-m-9-s1"], dir.path());
    assert!(!unknown.status.success());
    assert!(String::from_utf8_lossy(&unknown.stderr).contains("no cell 09-random-m-9-s1"));

    // One successes count of one cell, one higher.
    let metrics = copy.join("cells/02-random-m-1-s2/metrics.csv");
    let text = std::fs::read_to_string(&metrics).expect("metrics");
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let mut row: Vec<String> = lines[11].split(',').map(str::to_owned).collect();
    row[1] = (row[1].parse::<u64>().expect("successes") + 1).to_string();
    lines[11] = row.join(",");
    std::fs::write(&metrics, lines.join("\n") + "\n").expect("write");
    let out = fleet(&["sweep", "smoke", "--verify"], dir.path());
    assert!(!out.status.success(), "a changed cell fails the verification");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("cells/02-random-m-1-s2: differs: metrics.csv: row 11 (t = 10), column successes:"),
        "{stdout}"
    );
    assert!(stdout.contains("cells/00-c-u-r-m-1-s1: reproduced"), "{stdout}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("1 of 8 cells re-run differ"));
}

/// The tables people read are checked too: a figure changed in a study's `summary.md` (or any
/// file written from its cells) is found by file and line, though every cell reproduces.
#[test]
fn verify_writes_the_derived_files_again_and_names_a_changed_figure() {
    let committed = Path::new(env!("CARGO_MANIFEST_DIR")).join("results/smoke");
    let dir = tempfile::tempdir().expect("temp dir");
    let copy = dir.path().join("smoke");
    copy_dir(&committed, &copy);
    let stdout = ok(&fleet(&["sweep", "smoke", "--verify", "--pick", "1"], dir.path()));
    for name in fleet_studies::sweep::DERIVED_FILES.iter().filter(|n| committed.join(n).is_file()) {
        assert!(
            stdout.contains(&format!("{name}: written again from the cells, the same")),
            "{name}: {stdout}"
        );
    }
    // A comparison of its own metrics and seed is written again with them.
    ok(&fleet(
        &["compare", "smoke", "--metric", "successes", "--metric", "switches", "--bootstrap-seed", "7"],
        dir.path(),
    ));
    let stdout = ok(&fleet(&["sweep", "smoke", "--verify", "--pick", "1"], dir.path()));
    assert!(stdout.contains("compare.md: written again from the cells, the same"), "{stdout}");
    let summary = copy.join("summary.md");
    let text = std::fs::read_to_string(&summary).expect("summary");
    let (line, row) =
        text.lines().enumerate().find(|(_, l)| l.starts_with("| C.U.R.")).expect("a C.U.R. row");
    let cells: Vec<&str> = row.split('|').collect();
    // Its successes, 20.0 made 920.0.
    let changed = row.replacen(cells[4], &format!(" 9{}", cells[4].trim_start()), 1);
    std::fs::write(&summary, text.replacen(row, &changed, 1)).expect("write");
    let out = fleet(&["sweep", "smoke", "--verify", "--pick", "1"], dir.path());
    assert!(!out.status.success(), "a changed summary fails the verification");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains(": reproduced"), "{stdout}");
    assert!(stdout.contains(&format!("differs: summary.md: line {}, column", line + 1)), "{stdout}");
    assert!(stdout.contains("aggregate.csv: written again from the cells, the same"), "{stdout}");
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("1 of its derived files differ from what its cells give"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `--set` on a sweep file applies to every cell after the file's own overrides: a study shrunk
/// from the command line, each cell's scene and manifest entry saying so; a bad value is refused
/// naming the command line, and a sweep's output directory refuses it.
#[test]
fn a_sweep_takes_set_for_every_cell() {
    let dir = tempfile::tempdir().expect("temp dir");
    let stdout =
        ok(&fleet(&["sweep", &smoke(), "--out", "s", "--jobs", "2", "--set", "fleet.steps=50"], dir.path()));
    assert!(stdout.contains("8 cells run"), "{stdout}");
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("s/manifest.json")).expect("manifest"))
            .expect("json");
    for cell in manifest["cells"].as_array().expect("cells") {
        let overrides: Vec<&str> = cell["overrides"]
            .as_array()
            .expect("overrides")
            .iter()
            .map(|o| o.as_str().expect("text"))
            .collect();
        assert_eq!(overrides[overrides.len() - 2..], ["fleet.steps=50", &format!("seed={}", cell["seed"])]);
        let id = cell["id"].as_str().expect("id");
        let metrics = std::fs::read_to_string(dir.path().join("s/cells").join(id).join("metrics.csv"))
            .expect("metrics");
        assert_eq!(metrics.lines().count(), 51, "{id}: 50 steps and the header");
    }
    let bad = fleet(&["sweep", &smoke(), "--out", "t", "--set", "fleet.humans=500"], dir.path());
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && stderr.contains("the command line's `--set`"), "{stderr}");
    assert!(!dir.path().join("t").exists(), "nothing written");
    let on_dir = fleet(&["sweep", "s", "--status", "--set", "fleet.steps=5"], dir.path());
    assert!(
        !on_dir.status.success()
            && String::from_utf8_lossy(&on_dir.stderr).contains("--set and --steps are for a sweep file")
    );
    // `--steps` is `--set fleet.steps=…` for every cell.
    ok(&fleet(&["sweep", &smoke(), "--out", "u", "--steps", "20", "-q"], dir.path()));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("u/manifest.json")).expect("manifest"))
            .expect("json");
    for cell in manifest["cells"].as_array().expect("cells") {
        let id = cell["id"].as_str().expect("id");
        let metrics = std::fs::read_to_string(dir.path().join("u/cells").join(id).join("metrics.csv"))
            .expect("metrics");
        assert_eq!(metrics.lines().count(), 21, "{id}: 20 steps and the header");
    }
}

/// A study whose claims were read by `fleet compare --claims` while its manifest names none
/// (written before manifests kept them) keeps its claim readings through `--collect`.
#[test]
fn collecting_a_study_whose_manifest_names_no_claims_keeps_its_claim_readings() {
    let dir = tempfile::tempdir().expect("temp dir");
    // The committed smoke study (its manifest names no claims), its claims read from a sweep
    // file as `fleet compare DIR --claims SWEEP.ron` reads them for such a study.
    let study = dir.path().join("smoke");
    copy_dir(&Path::new(env!("CARGO_MANIFEST_DIR")).join("results/smoke"), &study);
    let sweep = claimed_sweep(
        dir.path(),
        r#"(text: "Three humans help more than one", group: "Random, M=3", metric: "human_actions", side: Higher, than: ["Random, M=1"]),"#,
    );
    ok(&fleet(&["compare", "smoke", "--claims", &sweep.display().to_string()], dir.path()));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(study.join("manifest.json")).expect("manifest"))
            .expect("json");
    assert!(
        manifest["claims"].as_array().is_none_or(|c| c.is_empty()),
        "the fixture's manifest names claims"
    );
    let before = std::fs::read(study.join("compare.md")).expect("compare.md");
    assert!(String::from_utf8_lossy(&before).contains("| claim | verdict |"));
    let out = fleet(&["sweep", &study.display().to_string(), "--collect"], dir.path());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("are kept as they are"));
    assert_eq!(
        std::fs::read(study.join("compare.md")).expect("compare.md"),
        before,
        "the claims were dropped"
    );
}
