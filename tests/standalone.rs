//! The repository stands alone: no tracked file points outside it at the sources it was
//! written from (the paper and its specification, the process-compose schema), which a clone
//! does not have. What the software implements is in docs/model.md; the schema is vendored
//! in shared/launch/tests/fixtures/.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::Command;

#[test]
fn no_tracked_file_points_outside_the_repository() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let listed = Command::new("git")
        .arg("-C")
        .arg(&root)
        .args(["ls-files", "-z"])
        .output()
        .expect("git ls-files");
    assert!(listed.status.success(), "git ls-files failed");
    // Spelt in two parts, so this file does not match itself.
    let needle = format!("{}/shared", "..");
    let mut hits = Vec::new();
    for name in listed.stdout.split(|&b| b == 0).filter(|n| !n.is_empty()) {
        let name = String::from_utf8_lossy(name).into_owned();
        let Ok(text) = std::fs::read_to_string(root.join(&name)) else {
            continue; // binary, or deleted in the work tree
        };
        for (i, line) in text.lines().enumerate() {
            if line.contains(&needle) {
                hits.push(format!("{name}:{}: {}", i + 1, line.trim()));
            }
        }
    }
    assert!(
        hits.is_empty(),
        "tracked files point at {needle}:\n{}",
        hits.join("\n")
    );
}
