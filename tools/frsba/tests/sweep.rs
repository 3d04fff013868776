//! `frsba sweep` and what it tells `frsba study` end to end: the plant files it writes load
//! back and rerun, its JSON has the documented shape, and a plant that cannot reach a
//! trajectory is said so before the study runs, naming the trajectory, angle and pressure.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo_config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

fn frsba(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_frsba"))
        .args(args)
        .output()
        .expect("run frsba")
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// A directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("frsba-sweep-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn a_sweep_writes_its_plants_and_json_and_a_plant_reruns_with_study() {
    let tmp = TempDir::new("plants");
    let (plants, json) = (tmp.0.join("plants"), tmp.0.join("sweep.json"));
    let config = repo_config();
    let out = frsba(&[
        "sweep",
        "--config",
        config.to_str().unwrap(),
        "--plants",
        "2",
        "--seeds",
        "1",
        "--out",
        plants.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let printed = text(&out);
    for part in ["SWEEP  2 plants", "CLAIMS", "FITS", "plant-01", "plant-02"] {
        assert!(printed.contains(part), "`{part}` not in:\n{printed}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["options"]["plants"], 2);
    let listed = v["plants"].as_array().unwrap();
    assert_eq!(listed.len(), 2);
    let counted = ["plants_completed", "plants_unreachable", "plants_failed"]
        .iter()
        .map(|k| v[k].as_u64().unwrap())
        .sum::<u64>();
    assert_eq!(counted, 2, "every plant counted once");
    for (i, p) in listed.iter().enumerate() {
        assert_eq!(p["number"], i as u64 + 1);
        assert!(p["outcome"]["status"].is_string());
        assert!(p["params"]["a0"].is_number() && p["drawn"]["config"].is_object());
    }
    assert!(v["claim_shares"].is_array() && v["worst"].is_array());
    // The drawn plant reruns as a study of its own.
    let file = plants.join("plant-01.toml");
    let out = frsba(&[
        "study",
        "--config",
        config.to_str().unwrap(),
        "--plant",
        file.to_str().unwrap(),
        "--seeds",
        "1",
    ]);
    assert!(out.status.success(), "{}", text(&out));
    assert!(text(&out).contains("REACH"), "{}", text(&out));
}

/// The stiff, weak actuator of the kind (a0/b0 = 3.5 kPa/deg): every trajectory needs
/// more than the valve driver's 150 kPa. The study says so first, names each one, and runs
/// only the identification.
#[test]
fn study_on_an_actuator_that_cannot_reach_the_trajectories_says_so_and_skips_them() {
    let tmp = TempDir::new("weak");
    let plant = tmp.0.join("plant.toml");
    let base = std::fs::read_to_string(repo_config().join("plant.toml")).unwrap();
    let weak = base
        .replacen("a0 = 400.0", "a0 = 700.0", 1)
        .replacen("b0 = 360.0", "b0 = 200.0", 1);
    assert_ne!(
        weak, base,
        "plant.toml must spell a0 = 400.0 and b0 = 360.0"
    );
    std::fs::write(&plant, weak).unwrap();
    let json = tmp.0.join("study.json");
    let out = frsba(&[
        "study",
        "--config",
        repo_config().to_str().unwrap(),
        "--plant",
        plant.to_str().unwrap(),
        "--seeds",
        "1",
        "--json",
        json.to_str().unwrap(),
    ]);
    let printed = text(&out);
    assert!(out.status.success(), "{printed}");
    let reach_at = printed.find("REACH").unwrap();
    assert!(
        reach_at < printed.find("TABLE I").unwrap(),
        "said before anything else:\n{printed}"
    );
    for part in [
        "T2 needs 65.0°",
        "pressure_limit_kpa = 150",
        "skipped",
        "not judged on T2: unreachable",
    ] {
        assert!(printed.contains(part), "`{part}` not in:\n{printed}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let reach = v["reach"]["trajectories"].as_array().unwrap();
    assert!(
        reach
            .iter()
            .all(|t| t["unreachable"]["limit"] == "driver_limit")
    );
    assert_eq!(v["table_iv"].as_array().unwrap().len(), 0);
    assert_eq!(v["seeds_failed"], 0);
}
