//! The TOML configuration loader: `frsba_config::from_str` (parse + validate) for each of the
//! six files, and `frsba_study::ConfigSet::load` (the checks across files) whenever a mutated
//! text is a valid file of one kind.
//!
//! Every input goes through all six parsers (a `plant.toml` mutated into something a `study.toml`
//! parser accepts is as interesting as any). Oracle: every error names the file it is about.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use frsba_config::ConfigError;
use frsba_control::ControlConfig;
use frsba_plant::PlantConfig;
use frsba_sensor::SensorSheet;
use frsba_signal::TrajectorySet;
use frsba_study::ConfigSet;
use frsba_study::config::{IdentConfig, StudyConfig};

use crate::harness::{Target, normalize};

pub const TARGET: Target = Target {
    name: "config",
    seeds,
    run,
    mutate: None,
    text: true,
    max_bytes: 1 << 16,
};

pub const FILES: [&str; 6] = [
    "plant.toml",
    "sensors.toml",
    "control.toml",
    "ident.toml",
    "trajectories.toml",
    "study.toml",
];

/// The shipped `config/`.
pub fn shipped_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

fn seeds() -> Vec<Vec<u8>> {
    FILES
        .iter()
        .filter_map(|f| std::fs::read(shipped_dir().join(f)).ok())
        .collect()
}

/// A private copy of the shipped configuration, made once per process.
fn scratch_dir() -> Option<&'static Path> {
    static DIR: OnceLock<Option<PathBuf>> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = std::env::temp_dir().join(format!("frsba-fuzz-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).ok()?;
        for f in FILES {
            std::fs::copy(shipped_dir().join(f), dir.join(f)).ok()?;
        }
        Some(dir)
    })
    .as_deref()
}

fn parse_as(kind: &str, text: &str, path: &Path) -> Result<(), ConfigError> {
    match kind {
        "plant.toml" => frsba_config::from_str::<PlantConfig>(text, path).map(drop),
        "sensors.toml" => frsba_config::from_str::<SensorSheet>(text, path).map(drop),
        "control.toml" => frsba_config::from_str::<ControlConfig>(text, path).map(drop),
        "ident.toml" => frsba_config::from_str::<IdentConfig>(text, path).map(drop),
        "trajectories.toml" => TrajectorySet::from_toml_str(text, path).map(drop),
        _ => frsba_config::from_str::<StudyConfig>(text, path).map(drop),
    }
}

fn kind_of(e: &ConfigError) -> String {
    match e {
        ConfigError::Io { .. } => "io".into(),
        ConfigError::Parse { message, .. } => format!("parse {}", normalize(message)),
        ConfigError::Invalid { invalid, .. } => format!("invalid {}", normalize(&invalid.field)),
    }
}

fn run(input: &[u8]) -> Result<String, String> {
    let Ok(text) = std::str::from_utf8(input) else {
        // The loader reads with `read_to_string`: not UTF-8 is an I/O error naming the file
        // before any parsing; nothing to fuzz past it.
        return Ok("not utf-8".into());
    };
    let mut signature = Vec::new();
    let mut valid_as = None;
    for kind in FILES {
        let path = PathBuf::from(format!("fuzz/{kind}"));
        match parse_as(kind, text, &path) {
            Ok(()) => {
                signature.push(format!("{kind} ok"));
                valid_as = Some(kind);
            }
            Err(e) => {
                let shown = e.to_string();
                if !shown.contains(&path.display().to_string()) {
                    return Err(format!(
                        "the error does not name {}: {shown}",
                        path.display()
                    ));
                }
                signature.push(format!("{kind} {}", kind_of(&e)));
            }
        }
    }
    // A valid file of one kind, with the other five shipped files: the checks across files.
    // A valid study.toml has already cost its multi-sine design (≈ 100 ms); the set designs
    // it again, so only one in eight of those goes on to the set.
    let study_again = input.iter().fold(0u8, |h, &b| h.wrapping_add(b)) % 8 == 0;
    let valid_as = valid_as.filter(|k| *k != "study.toml" || study_again);
    if let (Some(kind), Some(dir)) = (valid_as, scratch_dir()) {
        let file = dir.join(kind);
        let original = std::fs::read(shipped_dir().join(kind)).unwrap_or_default();
        if std::fs::write(&file, text).is_ok() {
            let set = ConfigSet::load(dir, None);
            let _ = std::fs::write(&file, &original);
            match set {
                Ok(_) => signature.push("set ok".into()),
                Err(e) => {
                    let shown = e.to_string();
                    if !shown.contains(&dir.display().to_string()) {
                        return Err(format!("the set's error names no file of it: {shown}"));
                    }
                    signature.push(format!("set {}", kind_of(&e)));
                }
            }
        }
    }
    Ok(signature.join("; "))
}
