//! The process-compose loader of `frsba up` (`frsba_launch::from_str`: YAML with marks, the
//! schema check of every key, serde, validation) and the plan built from it (variable
//! substitution, start order).
//!
//! Oracle: every error names the file.

use std::path::{Path, PathBuf};

use frsba_launch::Vars;

use crate::harness::{Target, normalize};

pub const TARGET: Target = Target {
    name: "compose",
    seeds,
    run,
    mutate: None,
    text: true,
    max_bytes: 1 << 16,
};

const NAME: &str = "fuzz/process-compose.yaml";

pub fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../process-compose.yaml")
}

fn seeds() -> Vec<Vec<u8>> {
    std::fs::read(shipped()).into_iter().collect()
}

fn run(input: &[u8]) -> Result<String, String> {
    let Ok(text) = std::str::from_utf8(input) else {
        return Ok("not utf-8".into());
    };
    let path = Path::new(NAME);
    let named = |e: &dyn std::fmt::Display| -> Result<String, String> {
        let shown = e.to_string();
        if shown.contains(NAME) {
            // The kind of error, not where: the text after the file's name and position.
            let after = shown.rsplit_once(": ").map_or("", |(_, m)| m);
            Ok(normalize(after))
        } else {
            Err(format!("the error does not name the file: {shown}"))
        }
    };
    let loaded = match frsba_launch::from_str(text, path) {
        Ok(l) => l,
        Err(e) => return named(&e).map(|k| format!("load: {k}")),
    };
    let vars = Vars::from([
        ("FRSBA_DOMAIN".to_string(), "fuzz".to_string()),
        ("FRSBA_OUT".to_string(), "/tmp/fuzz-run".to_string()),
        ("FRSBA_BIN_DIR".to_string(), "target/release".to_string()),
    ]);
    match loaded.plan(&vars) {
        Ok(plan) => Ok(format!(
            "plan ok, {} processes, {} ignored keys",
            plan.processes().len().min(10),
            loaded.ignored.len().min(3)
        )),
        Err(e) => named(&e).map(|k| format!("plan: {k}")),
    }
}
