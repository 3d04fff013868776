//! The repository's `process-compose.yaml`: valid for process-compose's upstream schema, and
//! loaded by `frsba up` into the pipeline plan the issue asks for.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use frsba_launch::{Condition, Restart, Vars};
use serde_json::Value;
use yaml_rust2::{Yaml, YamlLoader};

fn repo_file() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../process-compose.yaml")
}

fn upstream_schema() -> Value {
    // Vendored from process-compose's repository (tests/fixtures/README.md).
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/process-compose-schema.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// YAML → JSON with yaml-rust2's own loader (independent of the crate's tree and typing).
fn json_of(yaml: &Yaml) -> Value {
    match yaml {
        Yaml::Real(text) => text
            .parse::<f64>()
            .ok()
            .and_then(serde_json::Number::from_f64)
            .map_or(Value::Null, Value::Number),
        Yaml::Integer(i) => Value::from(*i),
        Yaml::String(s) => Value::String(s.clone()),
        Yaml::Boolean(b) => Value::Bool(*b),
        Yaml::Array(items) => Value::Array(items.iter().map(json_of).collect()),
        Yaml::Hash(map) => Value::Object(
            map.iter()
                .map(|(k, v)| {
                    let key = match k {
                        Yaml::String(s) => s.clone(),
                        other => panic!("non-string key {other:?}"),
                    };
                    (key, json_of(v))
                })
                .collect(),
        ),
        Yaml::Null => Value::Null,
        other => panic!("unexpected YAML node {other:?}"),
    }
}

fn pipeline_json() -> Value {
    let text = std::fs::read_to_string(repo_file()).unwrap();
    let docs = YamlLoader::load_from_str(&text).unwrap();
    assert_eq!(docs.len(), 1);
    json_of(&docs[0])
}

#[test]
fn pipeline_file_validates_against_the_upstream_schema() {
    let schema = upstream_schema();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let instance = pipeline_json();
    let errors: Vec<String> = validator
        .iter_errors(&instance)
        .map(|e| format!("{}: {e}", e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "{errors:#?}");
}

#[test]
fn the_validator_does_reject_schema_violations() {
    // So that the test above cannot pass by validating nothing.
    let schema = upstream_schema();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let mut bad = pipeline_json();
    bad["processes"]["controller"]["availability"]["restart"] = Value::from("sometimes");
    assert!(!validator.is_valid(&bad));
    let mut bad = pipeline_json();
    bad["processes"]["ident"]["shutdown"]["signal"] = Value::from("TERM");
    assert!(!validator.is_valid(&bad));
    let mut bad = pipeline_json();
    bad.as_object_mut().unwrap().remove("processes");
    assert!(!validator.is_valid(&bad));
}

#[test]
fn pipeline_file_loads_into_the_pipeline_plan() {
    let loaded = frsba_launch::load(&repo_file()).unwrap();
    assert!(loaded.ignored.is_empty(), "{:?}", loaded.ignored);
    assert_eq!(loaded.file.version.as_deref(), Some("0.5"));
    let plan = loaded.plan(&Vars::new()).unwrap();
    assert_eq!(
        plan.names(),
        [
            "plant-sim",
            "recorder",
            "sensor",
            "valve-driver",
            "controller",
            "viewer",
            "ident"
        ]
    );
    for spec in plan.processes() {
        assert_eq!(
            spec.ready_log_line.as_deref(),
            Some("ready"),
            "{}",
            spec.name
        );
        // The sinks get longer to finish their files.
        let timeout = match spec.name.as_str() {
            "recorder" => 10,
            "viewer" => 20,
            _ => 5,
        };
        assert_eq!(
            (spec.shutdown.signal, spec.shutdown.timeout_s),
            (15, timeout)
        );
        // FRSBA_SERVICE_ARGS (and ident's FRSBA_JOB_ARGS, the sinks' FRSBA_VIEWER_ARGS and
        // FRSBA_SINK_ARGS) default to nothing; the sinks write to FRSBA_OUT's default.
        let sink = if matches!(spec.name.as_str(), "recorder" | "viewer") {
            " --out runs/process-compose"
        } else {
            ""
        };
        assert_eq!(
            spec.program
                .display()
                .split_whitespace()
                .collect::<Vec<_>>()
                .join(" "),
            format!(
                "target/release/frsba-{} --config config --domain frsba{sink}",
                spec.name
            )
        );
        assert!(
            spec.depends_on
                .iter()
                .all(|&(_, c)| c == Condition::ProcessLogReady)
        );
    }
    let by_name = |name: &str| {
        plan.processes()
            .iter()
            .find(|p| p.name == name)
            .unwrap()
            .clone()
    };
    let deps = |name: &str| -> Vec<String> {
        by_name(name)
            .depends_on
            .iter()
            .map(|&(i, _)| plan.processes()[i].name.clone())
            .collect()
    };
    assert!(deps("plant-sim").is_empty());
    assert_eq!(deps("sensor"), ["plant-sim"]);
    assert_eq!(deps("valve-driver"), ["plant-sim"]);
    assert_eq!(deps("controller"), ["sensor", "valve-driver"]);
    assert_eq!(deps("ident"), ["controller", "recorder", "viewer"]);
    assert!(deps("recorder").is_empty() && deps("viewer").is_empty());

    // The control chain's stateless stages come back after 1 s, at most 5 times; the sinks at
    // once; the valve driver always.
    for name in ["controller", "sensor"] {
        let p = by_name(name).policy;
        assert_eq!(p.restart, Restart::OnFailure, "{name}");
        assert_eq!((p.backoff_s, p.max_restarts), (1, 5), "{name}");
    }
    for name in ["recorder", "viewer"] {
        let p = by_name(name).policy;
        assert_eq!(p.restart, Restart::OnFailure, "{name}");
        assert_eq!((p.backoff_s, p.max_restarts), (0, 5), "{name}");
    }
    assert_eq!(by_name("valve-driver").policy.restart, Restart::OnFailure);
    for name in ["plant-sim", "ident"] {
        assert_eq!(
            by_name(name).policy.restart,
            Restart::ExitOnFailure,
            "{name}"
        );
    }
    assert!(by_name("ident").policy.exit_on_end);
    assert_eq!(
        plan.processes()
            .iter()
            .filter(|p| p.policy.exit_on_end)
            .count(),
        1
    );
}

#[test]
fn pipeline_variables_are_substituted() {
    let loaded = frsba_launch::load(&repo_file()).unwrap();
    let vars = Vars::from([
        ("FRSBA_BIN_DIR".to_string(), "/opt/frsba/bin".to_string()),
        ("FRSBA_CONFIG".to_string(), "/etc/frsba".to_string()),
        ("FRSBA_DOMAIN".to_string(), "test-7".to_string()),
        ("FRSBA_SERVICE_ARGS".to_string(), "--cpu 1".to_string()),
    ]);
    let plan = loaded.plan(&vars).unwrap();
    assert_eq!(
        plan.processes()[0].program.display(),
        "/opt/frsba/bin/frsba-plant-sim --config /etc/frsba --domain test-7 --cpu 1"
    );
    assert_eq!(
        plan.processes()[0].program_path().as_deref(),
        Some("/opt/frsba/bin/frsba-plant-sim")
    );
}
