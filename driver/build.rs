//! Records the commit the `fleet` binary (and every program built on this crate) is built from, and whether the working tree had changes
//! to tracked files, for the provenance every run writes into its `summary.json`. A build
//! outside a git checkout (a source archive) records neither.

use std::path::Path;
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_default();
    // Tracked files only: untracked outputs (runs/, results' scratch) do not make a build dirty.
    let dirty = match git(&["status", "--porcelain", "--untracked-files=no"]) {
        Some(changes) if !commit.is_empty() => {
            if changes.is_empty() {
                "false"
            } else {
                "true"
            }
        }
        _ => "",
    };
    println!("cargo:rustc-env=FLEET_COMMIT={commit}");
    println!("cargo:rustc-env=FLEET_TREE_DIRTY={dirty}");
    // Again when the commit moves or a tracked file changes (cargo watches these recursively).
    if let Some(git_dir) = git(&["rev-parse", "--git-dir"]) {
        for name in ["HEAD", "index", "refs/heads", "packed-refs"] {
            let path = Path::new(&git_dir).join(name);
            if path.exists() {
                println!("cargo:rerun-if-changed={}", path.display());
            }
        }
    }
    // The workspace's folders, from this crate's (`driver/`).
    for dir in [
        "../src",
        "../driver/src",
        "../studies",
        "../servers",
        "../schedule",
        "../corrective",
        "../framework",
        "../plugins",
        "../policies",
        "../robot/src",
        "../benches",
        "../tests",
        "../examples",
        "../scenes",
        "../Cargo.toml",
        "../Cargo.lock",
    ] {
        if Path::new(dir).exists() {
            println!("cargo:rerun-if-changed={dir}");
        }
    }
}
