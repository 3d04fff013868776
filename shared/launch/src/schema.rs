//! The key names and value types of process-compose's schema, and the pass that checks a parsed
//! file against them.
//!
//! Why a table in code and not the JSON schema itself: `frsba up` must not depend on a file
//! that only the tests need, and the upstream schema does not forbid unknown keys
//! (`additionalProperties` is open), so validating against it would let a misspelt
//! `availabilty:` through. The table below lists every property of every `$defs` entry of
//! `process-compose-schema.json`, vendored in `tests/fixtures/` (test
//! `schema_table_matches_upstream_schema` compares the two key by key and type by type). Keys
//! in the table that `frsba up` acts on are marked `acted`;
//! the others are accepted, type-checked, reported as warnings and dropped. Keys not in the
//! table are errors with their line and, when one is close, the key that was probably meant.
//!
//! The same pass converts the tree to JSON in the schema's types: a plain scalar where the
//! schema wants a string stays the string that was written (`version: 0.5` is `"0.5"`), as in
//! process-compose's Go YAML decoder.

use serde_json::Value;

use crate::yaml::{Mark, Node, Scalar};

/// The type of a property's value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    Str,
    Int,
    Bool,
    StrList,
    IntList,
    /// An object with free keys and string values.
    StrMap,
    /// A `$ref` to one of [`DEFS`].
    Def(&'static str),
    /// An array of a `$ref`.
    ListOf(&'static str),
}

#[derive(Debug)]
pub(crate) enum Shape {
    Object(&'static [Prop]),
    /// An object with free keys, each value of this kind.
    MapOf(Kind),
    ListOf(Kind),
    Any,
}

#[derive(Debug)]
pub(crate) struct Prop {
    pub name: &'static str,
    pub kind: Kind,
    /// `frsba up` gives this key a meaning (else it is accepted, warned about and ignored).
    pub acted: bool,
}

#[derive(Debug)]
pub(crate) struct Def {
    pub name: &'static str,
    pub shape: Shape,
}

const fn p(name: &'static str, kind: Kind, acted: bool) -> Prop {
    Prop { name, kind, acted }
}

use Kind::{Bool, Int, IntList, Str, StrList, StrMap};

/// The root definition of a process-compose file.
pub(crate) const ROOT: &str = "Project";

/// Every `$defs` entry of the upstream schema.
pub(crate) static DEFS: &[Def] = &[
    Def {
        name: "DependsOnConfig",
        shape: Shape::MapOf(Kind::Def("ProcessDependency")),
    },
    Def {
        name: "EnvCmd",
        shape: Shape::MapOf(Str),
    },
    Def {
        name: "Environment",
        shape: Shape::ListOf(Str),
    },
    Def {
        name: "ExecProbe",
        shape: Shape::Object(&[p("command", Str, true), p("working_dir", Str, true)]),
    },
    Def {
        name: "HttpProbe",
        shape: Shape::Object(&[
            p("host", Str, false),
            p("path", Str, false),
            p("scheme", Str, false),
            p("port", Str, false),
            p("num_port", Int, false),
            p("headers", StrMap, false),
            p("status_code", Int, false),
        ]),
    },
    Def {
        name: "LogRotationConfig",
        shape: Shape::Object(&[
            p("directory", Str, false),
            p("filename", Str, false),
            p("max_size_mb", Int, false),
            p("max_backups", Int, false),
            p("max_age_days", Int, false),
            p("compress", Bool, false),
        ]),
    },
    Def {
        name: "LoggerConfig",
        shape: Shape::Object(&[
            p("rotation", Kind::Def("LogRotationConfig"), false),
            p("fields_order", StrList, false),
            p("disable_json", Bool, false),
            p("timestamp_format", Str, false),
            p("no_color", Bool, false),
            p("no_metadata", Bool, false),
            p("add_timestamp", Bool, false),
            p("flush_each_line", Bool, false),
        ]),
    },
    Def {
        name: "MCPArgument",
        shape: Shape::Object(&[
            p("name", Str, false),
            p("type", Str, false),
            p("description", Str, false),
            p("required", Bool, false),
            p("default", Str, false),
        ]),
    },
    Def {
        name: "MCPProcessConfig",
        shape: Shape::Object(&[
            p("type", Str, false),
            p("arguments", Kind::ListOf("MCPArgument"), false),
            p("timeout", Str, false),
        ]),
    },
    Def {
        name: "MCPServerConfig",
        shape: Shape::Object(&[
            p("host", Str, false),
            p("port", Int, false),
            p("transport", Str, false),
            p("timeout", Str, false),
            p("expose_control_tools", Bool, false),
            p("trusted_hosts", StrList, false),
        ]),
    },
    Def {
        name: "Namespaces",
        shape: Shape::Any,
    },
    Def {
        name: "Probe",
        shape: Shape::Object(&[
            p("exec", Kind::Def("ExecProbe"), true),
            p("http_get", Kind::Def("HttpProbe"), false),
            p("initial_delay_seconds", Int, true),
            p("period_seconds", Int, true),
            p("timeout_seconds", Int, true),
            p("success_threshold", Int, true),
            p("failure_threshold", Int, true),
        ]),
    },
    Def {
        name: "ProcessConfig",
        shape: Shape::Object(&[
            p("name", Str, false),
            p("extends", Str, false),
            p("disabled", Bool, true),
            p("is_daemon", Bool, false),
            p("command", Str, true),
            p("entrypoint", StrList, true),
            p("log_location", Str, false),
            p("log_configuration", Kind::Def("LoggerConfig"), false),
            p("environment", Kind::Def("Environment"), true),
            p("env_file", Str, false),
            p("availability", Kind::Def("RestartPolicyConfig"), true),
            p("depends_on", Kind::Def("DependsOnConfig"), true),
            p("liveness_probe", Kind::Def("Probe"), false),
            p("readiness_probe", Kind::Def("Probe"), true),
            p("ready_log_line", Str, true),
            p("shutdown", Kind::Def("ShutDownParams"), true),
            p("disable_ansi_colors", Bool, false),
            p("working_dir", Str, true),
            p("namespace", Kind::Def("Namespaces"), false),
            p("replicas", Int, false),
            p("description", Str, true),
            p("vars", Kind::Def("Vars"), false),
            p("is_foreground", Bool, false),
            p("is_tty", Bool, false),
            p("is_elevated", Bool, false),
            p("is_interactive", Bool, false),
            p("launch_timeout_seconds", Int, false),
            p("is_disabled", Str, false),
            p("is_dotenv_disabled", Bool, false),
            p("original_config", Str, false),
            p("replica_num", Int, false),
            p("replica_name", Str, false),
            p("executable", Str, true),
            p("args", StrList, true),
            p("schedule", Kind::Def("ScheduleConfig"), false),
            p("watch", Kind::Def("WatchConfig"), false),
            p("mcp", Kind::Def("MCPProcessConfig"), false),
            p("truncate_log", Bool, false),
            p("is_template_disabled", Bool, false),
            p("monitor_for", Str, false),
            p("monitor_silence_threshold", Int, false),
            p("success_exit_codes", IntList, false),
        ]),
    },
    Def {
        name: "ProcessDependency",
        shape: Shape::Object(&[p("condition", Str, true)]),
    },
    Def {
        name: "Processes",
        shape: Shape::MapOf(Kind::Def("ProcessConfig")),
    },
    Def {
        name: "Project",
        shape: Shape::Object(&[
            p("version", Str, true),
            p("name", Str, true),
            p("log_location", Str, false),
            p("log_level", Str, false),
            p("log_length", Int, false),
            p("log_configuration", Kind::Def("LoggerConfig"), false),
            p("log_format", Str, false),
            p("processes", Kind::Def("Processes"), true),
            p("environment", Kind::Def("Environment"), true),
            p("shell", Kind::Def("ShellConfig"), false),
            p("is_strict", Bool, false),
            p("vars", Kind::Def("Vars"), false),
            p("disable_env_expansion", Bool, false),
            p("is_tui_disabled", Bool, false),
            p("extends", Str, false),
            p("env_cmds", Kind::Def("EnvCmd"), false),
            p("ordered_shutdown", Bool, false),
            p("file_names", StrList, false),
            p("env_file_names", StrList, false),
            p("dot_env_vars", StrMap, false),
            p("mcp_server", Kind::Def("MCPServerConfig"), false),
        ]),
    },
    Def {
        name: "RestartPolicyConfig",
        shape: Shape::Object(&[
            p("restart", Str, true),
            p("backoff_seconds", Int, true),
            p("max_restarts", Int, true),
            p("exit_on_end", Bool, true),
            p("exit_on_skipped", Bool, false),
        ]),
    },
    Def {
        name: "ScheduleConfig",
        shape: Shape::Object(&[
            p("cron", Str, false),
            p("timezone", Str, false),
            p("interval", Str, false),
            p("run_on_start", Bool, false),
            p("max_concurrent", Int, false),
        ]),
    },
    Def {
        name: "ShellConfig",
        shape: Shape::Object(&[
            p("shell_command", Str, false),
            p("shell_argument", Str, false),
            p("elevated_shell_command", Str, false),
            p("elevated_shell_argument", Str, false),
        ]),
    },
    Def {
        name: "ShutDownParams",
        shape: Shape::Object(&[
            p("command", Str, false),
            p("timeout_seconds", Int, true),
            p("signal", Int, true),
            p("parent_only", Bool, false),
            p("send_keys", Str, false),
        ]),
    },
    Def {
        name: "Vars",
        shape: Shape::Any,
    },
    Def {
        name: "WatchConfig",
        shape: Shape::Object(&[
            p("paths", Kind::ListOf("WatchPath"), false),
            p("cascade", Bool, false),
            p("debounce", Str, false),
            p("max_entries", Int, false),
            p("buffer_size", Int, false),
            p("disable_default_excludes", Bool, false),
        ]),
    },
    Def {
        name: "WatchPath",
        shape: Shape::Object(&[
            p("path", Str, false),
            p("include", StrList, false),
            p("exclude", StrList, false),
        ]),
    },
];

pub(crate) fn def(name: &str) -> Option<&'static Def> {
    DEFS.iter().find(|d| d.name == name)
}

/// A key that process-compose's schema does not know.
#[derive(Debug, Clone, PartialEq)]
pub struct UnknownKey {
    /// Dotted path of the key, e.g. `processes.controller.availabilty`.
    pub field: String,
    pub line: usize,
    pub column: usize,
    /// The closest key the schema knows at that place, if one is close.
    pub suggestion: Option<String>,
}

/// A key that process-compose knows but `frsba up` does not act on.
#[derive(Debug, Clone, PartialEq)]
pub struct IgnoredKey {
    pub field: String,
    pub line: usize,
    pub column: usize,
}

/// A value of the wrong type for the schema.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TypeError {
    pub field: String,
    pub mark: Mark,
    pub message: String,
}

/// The result of checking a tree against the schema.
#[derive(Debug)]
pub(crate) struct Checked {
    /// The keys we act on, in the schema's types, keys with null values left out.
    pub json: Value,
    pub unknown: Vec<UnknownKey>,
    pub ignored: Vec<IgnoredKey>,
}

/// Check `root` against the schema's [`ROOT`] definition.
pub(crate) fn check(root: &Node) -> Result<Checked, TypeError> {
    let mut walker = Walker {
        unknown: Vec::new(),
        ignored: Vec::new(),
    };
    let json = walker.convert(root, Kind::Def(ROOT), "", false)?;
    Ok(Checked {
        json,
        unknown: walker.unknown,
        ignored: walker.ignored,
    })
}

/// Join a dotted path.
pub(crate) fn join(parent: &str, key: &str) -> String {
    if parent.is_empty() {
        key.to_string()
    } else {
        format!("{parent}.{key}")
    }
}

struct Walker {
    unknown: Vec<UnknownKey>,
    ignored: Vec<IgnoredKey>,
}

impl Walker {
    fn convert(
        &mut self,
        node: &Node,
        kind: Kind,
        path: &str,
        in_ignored: bool,
    ) -> Result<Value, TypeError> {
        let mismatch = |expected: &str| TypeError {
            field: path.to_string(),
            mark: node.mark(),
            message: format!("expected {expected}, found {}", node.kind_name()),
        };
        if let Node::Scalar { .. } = node
            && node.resolve() == Scalar::Null
        {
            return Ok(Value::Null);
        }
        match kind {
            Kind::Str => match node {
                Node::Scalar { text, .. } => Ok(Value::String(text.clone())),
                _ => Err(mismatch("a string")),
            },
            Kind::Int => match node.resolve() {
                Scalar::Int(i) if matches!(node, Node::Scalar { .. }) => Ok(Value::from(i)),
                _ => Err(mismatch("an integer")),
            },
            Kind::Bool => match node.resolve() {
                Scalar::Bool(b) if matches!(node, Node::Scalar { .. }) => Ok(Value::Bool(b)),
                _ => Err(mismatch("a boolean")),
            },
            Kind::StrList => self.list(node, Kind::Str, path, in_ignored),
            Kind::IntList => self.list(node, Kind::Int, path, in_ignored),
            Kind::ListOf(name) => self.list(node, Kind::Def(name), path, in_ignored),
            Kind::StrMap => self.map_of(node, Kind::Str, path, in_ignored),
            Kind::Def(name) => {
                let Some(def) = def(name) else {
                    return Err(TypeError {
                        field: path.to_string(),
                        mark: node.mark(),
                        message: format!("internal: schema definition `{name}` missing"),
                    });
                };
                match &def.shape {
                    Shape::Any => Ok(node.to_json()),
                    Shape::ListOf(item) => self.list(node, *item, path, in_ignored),
                    Shape::MapOf(value) => self.map_of(node, *value, path, in_ignored),
                    Shape::Object(props) => self.object(node, props, path, in_ignored),
                }
            }
        }
    }

    fn list(
        &mut self,
        node: &Node,
        item: Kind,
        path: &str,
        in_ignored: bool,
    ) -> Result<Value, TypeError> {
        let Node::Seq { items, .. } = node else {
            return Err(TypeError {
                field: path.to_string(),
                mark: node.mark(),
                message: format!("expected a list, found {}", node.kind_name()),
            });
        };
        let mut out = Vec::with_capacity(items.len());
        for (i, element) in items.iter().enumerate() {
            out.push(self.convert(element, item, &format!("{path}[{i}]"), in_ignored)?);
        }
        Ok(Value::Array(out))
    }

    fn map_of(
        &mut self,
        node: &Node,
        value: Kind,
        path: &str,
        in_ignored: bool,
    ) -> Result<Value, TypeError> {
        let Node::Map { entries, .. } = node else {
            return Err(TypeError {
                field: path.to_string(),
                mark: node.mark(),
                message: format!("expected a mapping, found {}", node.kind_name()),
            });
        };
        let mut out = serde_json::Map::new();
        for entry in entries {
            let converted =
                self.convert(&entry.value, value, &join(path, &entry.key), in_ignored)?;
            out.insert(entry.key.clone(), converted);
        }
        Ok(Value::Object(out))
    }

    fn object(
        &mut self,
        node: &Node,
        props: &'static [Prop],
        path: &str,
        in_ignored: bool,
    ) -> Result<Value, TypeError> {
        let Node::Map { entries, .. } = node else {
            return Err(TypeError {
                field: path.to_string(),
                mark: node.mark(),
                message: format!("expected a mapping, found {}", node.kind_name()),
            });
        };
        let mut out = serde_json::Map::new();
        for entry in entries {
            let field = join(path, &entry.key);
            let Some(prop) = props.iter().find(|p| p.name == entry.key) else {
                self.unknown.push(UnknownKey {
                    field,
                    line: entry.key_mark.line,
                    column: entry.key_mark.column,
                    suggestion: closest(&entry.key, props.iter().map(|p| p.name)),
                });
                continue;
            };
            let ignored_here = in_ignored || !prop.acted;
            if !prop.acted && !in_ignored {
                self.ignored.push(IgnoredKey {
                    field: field.clone(),
                    line: entry.key_mark.line,
                    column: entry.key_mark.column,
                });
            }
            let converted = self.convert(&entry.value, prop.kind, &field, ignored_here)?;
            if !ignored_here && !converted.is_null() {
                out.insert(entry.key.clone(), converted);
            }
        }
        Ok(Value::Object(out))
    }
}

/// The candidate within edit distance 2 (or a third of the key's length, if larger) of `key`.
fn closest<'a>(key: &str, candidates: impl Iterator<Item = &'a str>) -> Option<String> {
    let limit = (key.chars().count() / 3).max(2);
    candidates
        .map(|c| (edit_distance(key, c), c))
        .filter(|(d, _)| *d <= limit)
        .min()
        .map(|(_, c)| c.to_string())
}

/// Levenshtein distance over chars.
pub(crate) fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut previous: Vec<usize> = (0..=b.len()).collect();
    let mut current = vec![0; b.len() + 1];
    for (i, ca) in a.chars().enumerate() {
        current[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let substitute = previous[j] + usize::from(ca != *cb);
            current[j + 1] = substitute.min(previous[j + 1] + 1).min(current[j] + 1);
        }
        std::mem::swap(&mut previous, &mut current);
    }
    previous[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::yaml;

    /// The upstream schema, vendored (tests/fixtures/README.md).
    fn upstream_schema() -> serde_json::Value {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/process-compose-schema.json"
        );
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
        serde_json::from_str(&text).unwrap()
    }

    /// Our kind for a schema node (a property or an item or an additionalProperties value).
    fn kind_of(node: &serde_json::Value) -> Kind {
        if let Some(reference) = node.get("$ref").and_then(|r| r.as_str()) {
            let name = reference.trim_start_matches("#/$defs/");
            return Kind::Def(def(name).map_or("?", |d| d.name));
        }
        match node.get("type").and_then(|t| t.as_str()) {
            Some("string") => Kind::Str,
            Some("integer") => Kind::Int,
            Some("boolean") => Kind::Bool,
            Some("array") => match kind_of(&node["items"]) {
                Kind::Str => Kind::StrList,
                Kind::Int => Kind::IntList,
                Kind::Def(name) => Kind::ListOf(name),
                other => panic!("unexpected array items {other:?}"),
            },
            Some("object") if node.get("additionalProperties").is_some() => {
                match kind_of(&node["additionalProperties"]) {
                    Kind::Str => Kind::StrMap,
                    other => panic!("unexpected map values {other:?}"),
                }
            }
            other => panic!("unexpected schema type {other:?} in {node}"),
        }
    }

    #[test]
    fn schema_table_matches_upstream_schema() {
        let schema = upstream_schema();
        assert_eq!(schema["$ref"], format!("#/$defs/{ROOT}"));
        let defs = schema["$defs"].as_object().unwrap();
        let upstream_names: Vec<&str> = defs.keys().map(String::as_str).collect();
        let mut ours: Vec<&str> = DEFS.iter().map(|d| d.name).collect();
        ours.sort_unstable();
        let mut upstream_sorted = upstream_names.clone();
        upstream_sorted.sort_unstable();
        assert_eq!(ours, upstream_sorted, "definition names differ");
        for (name, node) in defs {
            let ours = def(name).unwrap();
            match (&ours.shape, node.get("properties")) {
                (Shape::Object(props), Some(properties)) => {
                    let properties = properties.as_object().unwrap();
                    let mut our_keys: Vec<&str> = props.iter().map(|p| p.name).collect();
                    let mut their_keys: Vec<&str> = properties.keys().map(String::as_str).collect();
                    our_keys.sort_unstable();
                    their_keys.sort_unstable();
                    assert_eq!(our_keys, their_keys, "properties of {name}");
                    for prop in *props {
                        assert_eq!(
                            prop.kind,
                            kind_of(&properties[prop.name]),
                            "type of {name}.{}",
                            prop.name
                        );
                    }
                }
                (Shape::MapOf(kind), None) => {
                    assert_eq!(node["type"], "object", "{name}");
                    assert_eq!(*kind, kind_of(&node["additionalProperties"]), "{name}");
                }
                (Shape::ListOf(kind), None) => {
                    assert_eq!(node["type"], "array", "{name}");
                    assert_eq!(*kind, kind_of(&node["items"]), "{name}");
                }
                (Shape::Any, None) => {
                    assert!(
                        node.get("additionalProperties").is_none() && node.get("items").is_none(),
                        "{name} has structure the table does not check"
                    );
                }
                (shape, properties) => {
                    panic!("{name}: table shape {shape:?}, upstream properties {properties:?}")
                }
            }
        }
    }

    #[test]
    fn every_acted_key_is_in_the_typed_model() {
        // The typed model denies unknown fields, so a key marked `acted` that it lacks would be
        // rejected at load time; loading one file that sets every acted key proves they agree.
        let text = r#"
version: "0.5"
name: n
environment: ["A=1"]
processes:
  a:
    description: d
    disabled: false
    command: x
    working_dir: /tmp
    environment: ["B=2"]
    ready_log_line: ready
    readiness_probe:
      exec: { command: "true", working_dir: /tmp }
      initial_delay_seconds: 0
      period_seconds: 1
      timeout_seconds: 1
      success_threshold: 1
      failure_threshold: 1
    availability: { restart: "no", backoff_seconds: 1, max_restarts: 0, exit_on_end: true }
    shutdown: { signal: 15, timeout_seconds: 1 }
  b:
    executable: /bin/true
    args: []
    depends_on:
      a: { condition: process_started }
  c:
    entrypoint: [/bin/true, x]
"#;
        let loaded = crate::compose::from_str(text, std::path::Path::new("all.yaml")).unwrap();
        assert!(loaded.ignored.is_empty(), "{:?}", loaded.ignored);
        let acted: usize = DEFS
            .iter()
            .map(|d| match &d.shape {
                Shape::Object(props) => props.iter().filter(|p| p.acted).count(),
                _ => 0,
            })
            .sum();
        // Project 4, ProcessConfig 13, Probe 6, ExecProbe 2, ProcessDependency 1,
        // RestartPolicyConfig 4, ShutDownParams 2.
        assert_eq!(acted, 32);
    }

    #[test]
    fn edit_distance_by_hand() {
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("availabilty", "availability"), 1);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("same", "same"), 0);
    }

    #[test]
    fn every_ref_in_the_table_exists() {
        fn check_kind(kind: Kind) {
            match kind {
                Kind::Def(name) | Kind::ListOf(name) => {
                    assert!(def(name).is_some(), "missing def {name}")
                }
                _ => {}
            }
        }
        for d in DEFS {
            match &d.shape {
                Shape::Object(props) => props.iter().for_each(|p| check_kind(p.kind)),
                Shape::MapOf(k) | Shape::ListOf(k) => check_kind(*k),
                Shape::Any => {}
            }
        }
        assert!(def(ROOT).is_some());
    }

    #[test]
    fn unknown_keys_are_listed_with_line_and_suggestion() {
        let text = "processes:\n  a:\n    command: x\n    availabilty:\n      restart: no\n    bogus_key: 1\n";
        let checked = check(&yaml::parse(text).unwrap()).unwrap();
        assert_eq!(checked.unknown.len(), 2);
        assert_eq!(checked.unknown[0].field, "processes.a.availabilty");
        assert_eq!(checked.unknown[0].line, 4);
        assert_eq!(checked.unknown[0].column, 5);
        assert_eq!(
            checked.unknown[0].suggestion.as_deref(),
            Some("availability")
        );
        assert_eq!(checked.unknown[1].field, "processes.a.bogus_key");
        assert_eq!(checked.unknown[1].line, 6);
        assert_eq!(checked.unknown[1].suggestion, None);
    }

    #[test]
    fn known_keys_we_ignore_are_warned_and_dropped() {
        let text = "log_level: debug\nprocesses:\n  a:\n    command: x\n    liveness_probe:\n      exec:\n        command: true\n    replicas: 2\n";
        let checked = check(&yaml::parse(text).unwrap()).unwrap();
        assert!(checked.unknown.is_empty());
        let fields: Vec<_> = checked.ignored.iter().map(|k| k.field.as_str()).collect();
        assert_eq!(
            fields,
            [
                "log_level",
                "processes.a.liveness_probe",
                "processes.a.replicas"
            ]
        );
        assert_eq!(
            checked.json,
            serde_json::json!({"processes": {"a": {"command": "x"}}})
        );
    }

    #[test]
    fn unknown_keys_inside_ignored_sections_are_still_reported() {
        let text = "processes:\n  a:\n    command: x\n    liveness_probe:\n      exce: {}\n";
        let checked = check(&yaml::parse(text).unwrap()).unwrap();
        assert_eq!(checked.unknown.len(), 1);
        assert_eq!(checked.unknown[0].field, "processes.a.liveness_probe.exce");
        assert_eq!(checked.unknown[0].suggestion.as_deref(), Some("exec"));
    }

    #[test]
    fn scalars_take_the_schema_type() {
        let text = "version: 0.5\nprocesses:\n  a:\n    command: 123\n    availability:\n      max_restarts: 3\n      exit_on_end: true\n";
        let checked = check(&yaml::parse(text).unwrap()).unwrap();
        assert_eq!(checked.json["version"], "0.5");
        assert_eq!(checked.json["processes"]["a"]["command"], "123");
        assert_eq!(
            checked.json["processes"]["a"]["availability"],
            serde_json::json!({"max_restarts": 3, "exit_on_end": true})
        );
    }

    #[test]
    fn wrong_types_name_the_field_and_line() {
        let text =
            "processes:\n  a:\n    command: x\n    availability:\n      max_restarts: lots\n";
        let error = check(&yaml::parse(text).unwrap()).unwrap_err();
        assert_eq!(error.field, "processes.a.availability.max_restarts");
        assert_eq!(error.mark.line, 5);
        assert!(error.message.contains("expected an integer"), "{error:?}");

        let text = "processes:\n  a:\n    environment: A=1\n";
        let error = check(&yaml::parse(text).unwrap()).unwrap_err();
        assert_eq!(error.field, "processes.a.environment");
        assert!(error.message.contains("expected a list"), "{error:?}");
    }

    #[test]
    fn null_values_are_left_out() {
        let text = "processes:\n  a:\n    command: x\n    depends_on:\n";
        let checked = check(&yaml::parse(text).unwrap()).unwrap();
        assert_eq!(
            checked.json,
            serde_json::json!({"processes": {"a": {"command": "x"}}})
        );
    }
}
