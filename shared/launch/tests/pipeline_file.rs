//! The repository's `process-compose.yaml`: valid for process-compose's upstream schema, and
//! loaded by `frsba up` into the pipeline plan the issue asks for: bare programs, whose
//! run-specific values come through the environment.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;
use std::ffi::{OsStr, OsString};
use std::os::unix::ffi::{OsStrExt as _, OsStringExt as _};
use std::os::unix::fs::PermissionsExt as _;
use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{SharedLog, TempDir, Watchdog, alive, pids_in};
use frsba_launch::{Condition, Program, Restart, StopSignal, Supervisor, Vars};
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
        // No shell and no words to split: the bare program; the run's values come through
        // the environment (the programs' defaults without it), the sinks' run directory
        // defaults to runs/process-compose.
        assert_eq!(
            spec.program,
            Program::Exec {
                executable: format!("target/release/frsba-{}", spec.name),
                args: Vec::new(),
            },
            "{}",
            spec.name
        );
        let mut environment = BTreeMap::new();
        if matches!(spec.name.as_str(), "recorder" | "viewer") {
            environment.insert(
                "FRSBA_OUT".to_string(),
                Some(OsString::from("runs/process-compose")),
            );
        }
        assert_eq!(spec.environment, environment, "{}", spec.name);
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
    // A path is one argv element, whatever it holds.
    let bin = r#"/opt/my frsba/it's "bin" $(x) *"#;
    let vars = Vars::from([
        ("FRSBA_BIN_DIR".to_string(), bin.to_string()),
        ("FRSBA_OUT".to_string(), "/runs/a b".to_string()),
    ]);
    let plan = loaded.plan(&vars).unwrap();
    for spec in plan.processes() {
        let executable = format!("{bin}/frsba-{}", spec.name);
        assert_eq!(spec.program_path().as_deref(), Some(executable.as_str()));
        assert_eq!(
            spec.program,
            Program::Exec {
                executable,
                args: Vec::new()
            }
        );
    }
    let recorder = plan.processes().iter().find(|p| p.name == "recorder");
    assert_eq!(
        recorder.unwrap().environment["FRSBA_OUT"].as_deref(),
        Some(OsStr::new("/runs/a b"))
    );
}

/// What a fake program of the pipeline saw, each entry exactly (from /proc, NUL-separated).
struct Seen {
    argv: Vec<Vec<u8>>,
    env: BTreeMap<Vec<u8>, Vec<u8>>,
}

fn seen(dir: &Path, program: &str) -> Seen {
    let read = |what: &str| {
        let path = dir.join(format!("{program}.{what}"));
        std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    };
    let entries = |bytes: Vec<u8>| -> Vec<Vec<u8>> {
        bytes
            .split(|&b| b == 0)
            .filter(|e| !e.is_empty())
            .map(<[u8]>::to_vec)
            .collect()
    };
    let environment = entries(read("environ"))
        .into_iter()
        .filter_map(|entry| {
            let eq = entry.iter().position(|&b| b == b'=')?;
            Some((entry[..eq].to_vec(), entry[eq + 1..].to_vec()))
        })
        .collect();
    Seen {
        argv: entries(read("cmdline")),
        env: environment,
    }
}

/// The repository's file under the supervisor, with every program replaced by a script that
/// records what it got: the programs run bare from a directory whose path has spaces and
/// quotes, and the typed values of `Plan::set_env` arrive byte for byte, per process.
#[test]
fn the_pipeline_runs_bare_programs_with_typed_environments() {
    let root = TempDir::new("pipeline-env");
    let bin = root.file(r#"bin dir/it's "here" $(x)"#);
    std::fs::create_dir_all(&bin).unwrap();
    // sh's own argv and environment are what the supervisor passed to the program.
    let script = r#"#!/bin/sh
here=$(dirname "$0")
name=$(basename "$0")
echo $$ > "$here/$name.pid"
cat /proc/$$/cmdline > "$here/$name.cmdline"
cat /proc/$$/environ > "$here/$name.environ"
echo ready
if [ "$name" = frsba-ident ]; then exit 0; fi
trap 'exit 0' TERM
while :; do sleep 0.05; done
"#;
    let loaded = frsba_launch::load(&repo_file()).unwrap();
    let names: Vec<String> = loaded.file.processes.keys().cloned().collect();
    for name in &names {
        let path = bin.join(format!("frsba-{name}"));
        std::fs::write(&path, script).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let vars = Vars::from([(
        "FRSBA_BIN_DIR".to_string(),
        bin.to_str().unwrap().to_string(),
    )]);
    let mut plan = loaded.plan(&vars).unwrap();
    let odd = OsString::from_vec(b"/runs/it's a \"run\"; $(rm -rf x) * \xff".to_vec());
    plan.set_env(None, "FRSBA_OUT", odd.clone()).unwrap();
    plan.set_env(None, "FRSBA_DOMAIN", "frsba_test_7").unwrap();
    plan.set_env(Some("sensor"), "FRSBA_FAULT", "kill@5")
        .unwrap();
    plan.unset_env(None, "FRSBA_PLANT").unwrap();
    // A variable the test inherited (cargo sets it), removed for one process.
    let inherited = std::env::var_os("CARGO_PKG_NAME").map(|_| "CARGO_PKG_NAME");
    if let Some(key) = inherited {
        plan.unset_env(Some("plant-sim"), key).unwrap();
    }

    let log = SharedLog::default();
    let stop = StopSignal::new();
    let watchdog = Watchdog::start(Duration::from_secs(60), stop.clone(), bin.clone());
    let report = Supervisor::new(plan)
        .with_log_sink(Box::new(log.clone()))
        .with_stop_signal(stop)
        .run();
    watchdog.finish();
    let report = report.unwrap_or_else(|e| panic!("{e}\n{}", log.text()));
    assert_eq!(
        report.exit_code(),
        0,
        "{}\n{}",
        report.summary(),
        log.text()
    );

    for name in &names {
        let program = format!("frsba-{name}");
        let Seen { argv, env } = seen(&bin, &program);
        // sh, the script's path as one word, nothing else.
        let path = bin.join(&program);
        assert_eq!(argv.len(), 2, "{name}: {argv:?}");
        assert_eq!(argv[1], path.as_os_str().as_bytes(), "{name}");
        let get = |key: &str| env.get(key.as_bytes()).map(Vec::as_slice);
        // The caller's value over the file's default (the sinks' runs/process-compose).
        assert_eq!(get("FRSBA_OUT"), Some(odd.as_bytes()), "{name}");
        assert_eq!(get("FRSBA_DOMAIN"), Some(&b"frsba_test_7"[..]), "{name}");
        let fault = (name == "sensor").then_some(&b"kill@5"[..]);
        assert_eq!(get("FRSBA_FAULT"), fault, "{name}");
        assert_eq!(get("FRSBA_PLANT"), None, "{name}");
        assert_eq!(get("FRSBA_RESTARTS"), Some(&b"0"[..]), "{name}");
        if let Some(key) = inherited {
            assert_eq!(get(key).is_none(), name == "plant-sim", "{name}: {key}");
        }
    }
    for pid in pids_in(&bin) {
        assert!(!alive(pid), "pid {pid} is still there after the run");
    }
}
