//! What made a run: the `fleet` version, the commit it was built from and whether the tree had
//! changes, the instruction set the learners' kernels dispatch on, and the digest of the resolved
//! scene. Every run writes it into its `summary.json` (`provenance`), so a study's cells say
//! which binary on which CPU kind produced them.

use sha2::{Digest, Sha256};

/// The commit the binary was built from (empty outside a git checkout).
pub const COMMIT: &str = env!("FLEET_COMMIT");

/// Whether the build's tree had changes to tracked files: `None` outside a git checkout.
pub fn dirty() -> Option<bool> {
    match env!("FLEET_TREE_DIRTY") {
        "true" => Some(true),
        "false" => Some(false),
        _ => None,
    }
}

/// The SHA-256 of `text` in hex: of a run's `scene.ron`, `sha256sum scene.ron` prints the same.
pub fn sha256(text: &[u8]) -> String {
    Sha256::digest(text).iter().map(|b| format!("{b:02x}")).collect()
}

/// `summary.json`'s `provenance` for a run of the resolved scene `scene_text`.
pub fn json(scene_text: &str) -> serde_json::Value {
    let features = fleet_policies::cpu::features();
    serde_json::json!({
        "fleet": env!("CARGO_PKG_VERSION"),
        "commit": (!COMMIT.is_empty()).then_some(COMMIT),
        "dirty": dirty(),
        "kernels": fleet_policies::cpu::kernel_isa(&features),
        "cpu_features": features,
        "scene_sha256": sha256(scene_text.as_bytes()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scene_digest_is_sha256() {
        // FIPS 180-2's example "abc".
        assert_eq!(sha256(b"abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
    }

    #[test]
    fn the_build_knows_its_commit() {
        let head = std::process::Command::new("git")
            .args(["rev-parse", "HEAD"])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .filter(|out| out.status.success())
            .map(|out| String::from_utf8_lossy(&out.stdout).trim().to_owned());
        match head {
            // Built from a checkout (as CI and users build it): its commit, and a dirty flag.
            Some(head) => {
                assert_eq!(COMMIT, head);
                assert!(dirty().is_some());
            }
            // From a source archive: neither, rather than a wrong one.
            None => assert!(COMMIT.is_empty() && dirty().is_none()),
        }
    }
}
