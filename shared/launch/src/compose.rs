//! The subset of process-compose's file format that `frsba up` acts on, and its loader.
//!
//! The structs hold only the keys we give a meaning to and use `deny_unknown_fields`; the
//! loader ([`load`]) first checks every key of the file against process-compose's schema
//! ([`crate::schema`]): unknown keys are errors with file and line, keys that process-compose
//! knows but we do not act on become [`IgnoredKey`] warnings and are dropped before serde sees
//! them. Every error names the file, the line and the dotted field.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use frsba_config::{Invalid, Validate};
use serde::{Deserialize, Serialize};

use crate::order::start_order;
use crate::policy::Restart;
use crate::schema::{self, IgnoredKey, UnknownKey};
use crate::subst::is_name;
use crate::yaml::{self, Mark, Node};

/// A process-compose file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComposeFile {
    /// Format version, `"0.5"` for current process-compose.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<String>,
    /// Project name (informational).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// `KEY=VALUE` entries given to every process (a process's own entries win).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub environment: Vec<String>,
    /// The processes by name.
    pub processes: BTreeMap<String, ProcessConfig>,
}

/// One process.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    /// Informational.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// A disabled process is not started.
    #[serde(default)]
    pub disabled: bool,
    /// A shell command, run as `sh -c command` (exactly one of `command`, `entrypoint` and
    /// `executable`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<String>,
    /// A program and its arguments, `[program, arg, …]`, run without a shell: process-compose's
    /// own way to run a program without one, so a file meant for both tools uses this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entrypoint: Option<Vec<String>>,
    /// A program run without a shell, with `args`. Only `frsba up` runs these as written:
    /// process-compose derives its `executable` and `args` from `command` or `entrypoint` and
    /// overwrites what the file gives (it would run its shell with `args`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub executable: Option<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub args: Vec<String>,
    /// Directory to run in (relative paths are relative to the supervisor's directory).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub working_dir: Option<String>,
    /// `KEY=VALUE` entries added to the inherited environment.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub environment: Vec<String>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub depends_on: BTreeMap<String, Dependency>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub readiness_probe: Option<Probe>,
    /// The process is log-ready once a line of its stdout or stderr contains this text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ready_log_line: Option<String>,
    #[serde(default)]
    pub availability: Availability,
    #[serde(default)]
    pub shutdown: Shutdown,
}

/// `depends_on.<name>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Dependency {
    pub condition: Condition,
}

/// When a dependency lets its dependent start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Condition {
    /// The dependency was spawned.
    ProcessStarted,
    /// Its readiness probe succeeded `success_threshold` times in a row.
    ProcessHealthy,
    /// A line of its output contained its `ready_log_line`.
    ProcessLogReady,
    /// It ended (any status) and will not be restarted.
    ProcessCompleted,
    /// It ended with status 0 and will not be restarted.
    ProcessCompletedSuccessfully,
}

impl fmt::Display for Condition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Condition::ProcessStarted => "process_started",
            Condition::ProcessHealthy => "process_healthy",
            Condition::ProcessLogReady => "process_log_ready",
            Condition::ProcessCompleted => "process_completed",
            Condition::ProcessCompletedSuccessfully => "process_completed_successfully",
        })
    }
}

/// `readiness_probe` (only `exec` probes are supported).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Probe {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exec: Option<ExecProbe>,
    #[serde(default)]
    pub initial_delay_seconds: u64,
    #[serde(default = "default_period_seconds")]
    pub period_seconds: u64,
    #[serde(default = "default_probe_timeout_seconds")]
    pub timeout_seconds: u64,
    #[serde(default = "default_success_threshold")]
    pub success_threshold: u32,
    #[serde(default = "default_failure_threshold")]
    pub failure_threshold: u32,
}

/// `readiness_probe.exec`: a shell command whose exit status 0 means ready.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExecProbe {
    pub command: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub working_dir: Option<String>,
}

/// `availability`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Availability {
    #[serde(default)]
    pub restart: Restart,
    #[serde(default = "default_backoff_seconds")]
    pub backoff_seconds: u64,
    /// 0: no limit.
    #[serde(default)]
    pub max_restarts: u32,
    #[serde(default)]
    pub exit_on_end: bool,
}

impl Default for Availability {
    fn default() -> Self {
        Self {
            restart: Restart::No,
            backoff_seconds: default_backoff_seconds(),
            max_restarts: 0,
            exit_on_end: false,
        }
    }
}

/// `shutdown`: the signal sent to the process group, then SIGKILL after the timeout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shutdown {
    #[serde(default = "default_signal")]
    pub signal: i32,
    #[serde(default = "default_shutdown_timeout_seconds")]
    pub timeout_seconds: u64,
}

impl Default for Shutdown {
    fn default() -> Self {
        Self {
            signal: default_signal(),
            timeout_seconds: default_shutdown_timeout_seconds(),
        }
    }
}

fn default_period_seconds() -> u64 {
    10
}
fn default_probe_timeout_seconds() -> u64 {
    1
}
fn default_success_threshold() -> u32 {
    1
}
fn default_failure_threshold() -> u32 {
    3
}
fn default_backoff_seconds() -> u64 {
    1
}
fn default_signal() -> i32 {
    15
}
fn default_shutdown_timeout_seconds() -> u64 {
    10
}

/// Process names are used in log prefixes and dotted field paths.
fn valid_process_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

fn check_environment(field: &str, entries: &[String]) -> Result<(), Invalid> {
    for (i, entry) in entries.iter().enumerate() {
        let valid = entry.split_once('=').is_some_and(|(key, _)| is_name(key));
        if !valid {
            return Err(Invalid::new(
                format!("{field}[{i}]"),
                format!("{entry:?}"),
                "must be KEY=VALUE with KEY a variable name",
            ));
        }
    }
    Ok(())
}

impl Validate for Probe {
    fn validate(&self) -> Result<(), Invalid> {
        match &self.exec {
            None => {
                return Err(Invalid::new(
                    "exec",
                    "missing",
                    "frsba up runs `exec` readiness probes only (http_get is not supported)",
                ));
            }
            Some(exec) if exec.command.trim().is_empty() => {
                return Err(Invalid::new(
                    "exec.command",
                    "\"\"",
                    "must be a shell command",
                ));
            }
            Some(_) => {}
        }
        for (field, value) in [
            ("period_seconds", self.period_seconds),
            ("timeout_seconds", self.timeout_seconds),
            ("success_threshold", u64::from(self.success_threshold)),
            ("failure_threshold", u64::from(self.failure_threshold)),
        ] {
            if value == 0 {
                return Err(Invalid::new(field, value, "must be at least 1"));
            }
        }
        Ok(())
    }
}

impl Validate for Shutdown {
    fn validate(&self) -> Result<(), Invalid> {
        if nix::sys::signal::Signal::try_from(self.signal).is_err() {
            return Err(Invalid::new(
                "signal",
                self.signal,
                "must be a signal number (15 = SIGTERM, 2 = SIGINT)",
            ));
        }
        Ok(())
    }
}

impl Validate for ProcessConfig {
    fn validate(&self) -> Result<(), Invalid> {
        const ONE_OF: &str = "give one of `command` (run by sh -c), `entrypoint` ([program, \
                              args…], no shell) and `executable` with `args`";
        let given: Vec<&str> = [
            ("command", self.command.is_some()),
            ("entrypoint", self.entrypoint.is_some()),
            ("executable", self.executable.is_some()),
        ]
        .into_iter()
        .filter_map(|(key, set)| set.then_some(key))
        .collect();
        match given[..] {
            [] => return Err(Invalid::new("command", "missing", ONE_OF)),
            [first, second, ..] => {
                return Err(Invalid::new(
                    second,
                    format!("set together with {first}"),
                    ONE_OF,
                ));
            }
            [_] => {}
        }
        if let Some(command) = &self.command
            && command.trim().is_empty()
        {
            return Err(Invalid::new("command", "\"\"", "must not be empty"));
        }
        if let Some(entrypoint) = &self.entrypoint {
            match entrypoint.first() {
                None => {
                    return Err(Invalid::new(
                        "entrypoint",
                        "[]",
                        "must name the program first",
                    ));
                }
                Some(program) if program.is_empty() => {
                    return Err(Invalid::new("entrypoint[0]", "\"\"", "must not be empty"));
                }
                Some(_) => {}
            }
        }
        if self.executable.as_deref() == Some("") {
            return Err(Invalid::new("executable", "\"\"", "must not be empty"));
        }
        if self.executable.is_none() && !self.args.is_empty() {
            let instead = if self.command.is_some() {
                "put them into `command` instead"
            } else {
                "put them into `entrypoint` after the program instead"
            };
            return Err(Invalid::new(
                "args",
                format!("{:?}", self.args),
                format!("`args` go with `executable`; {instead}"),
            ));
        }
        if self.working_dir.as_deref() == Some("") {
            return Err(Invalid::new("working_dir", "\"\"", "must not be empty"));
        }
        check_environment("environment", &self.environment)?;
        if self.ready_log_line.as_deref() == Some("") {
            return Err(Invalid::new(
                "ready_log_line",
                "\"\"",
                "must not be empty (every line would match)",
            ));
        }
        if let Some(probe) = &self.readiness_probe {
            probe.validate().map_err(|e| e.within("readiness_probe"))?;
        }
        self.shutdown.validate().map_err(|e| e.within("shutdown"))?;
        Ok(())
    }
}

impl Validate for ComposeFile {
    fn validate(&self) -> Result<(), Invalid> {
        if self.processes.is_empty() {
            return Err(Invalid::new(
                "processes",
                "{}",
                "must name at least one process",
            ));
        }
        check_environment("environment", &self.environment)?;
        for (name, process) in &self.processes {
            let field = schema::join("processes", name);
            if !valid_process_name(name) {
                return Err(Invalid::new(
                    field,
                    format!("{name:?}"),
                    "process names use letters, digits, '-' and '_'",
                ));
            }
            process.validate().map_err(|e| e.within(&field))?;
            for (target, dependency) in &process.depends_on {
                let dep_field = format!("{field}.depends_on.{target}");
                let Some(other) = self.processes.get(target) else {
                    return Err(Invalid::new(
                        dep_field,
                        target,
                        format!(
                            "no process `{target}` in this file (processes: {})",
                            self.processes
                                .keys()
                                .cloned()
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ));
                };
                if target == name {
                    return Err(Invalid::new(
                        dep_field,
                        target,
                        "a process cannot wait on itself",
                    ));
                }
                if other.disabled && !process.disabled {
                    return Err(Invalid::new(
                        dep_field,
                        target,
                        format!("`{target}` is disabled, so `{name}` would wait for ever"),
                    ));
                }
                match dependency.condition {
                    Condition::ProcessHealthy if other.readiness_probe.is_none() => {
                        return Err(Invalid::new(
                            format!("{dep_field}.condition"),
                            dependency.condition,
                            format!("`{target}` has no readiness_probe"),
                        ));
                    }
                    Condition::ProcessLogReady if other.ready_log_line.is_none() => {
                        return Err(Invalid::new(
                            format!("{dep_field}.condition"),
                            dependency.condition,
                            format!("`{target}` has no ready_log_line"),
                        ));
                    }
                    _ => {}
                }
            }
        }
        let graph = self
            .processes
            .iter()
            .map(|(name, p)| (name.clone(), p.depends_on.keys().cloned().collect()))
            .collect();
        if let Err(cycle) = start_order(&graph) {
            let first = cycle.0.first().cloned().unwrap_or_default();
            return Err(Invalid::new(
                format!("processes.{first}.depends_on"),
                cycle.0.join(" -> "),
                "dependency cycle",
            ));
        }
        Ok(())
    }
}

/// Where each field of a loaded file was written, to put lines on errors found after parsing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SourceMap {
    path: PathBuf,
    marks: BTreeMap<String, Mark>,
}

impl SourceMap {
    fn build(path: &Path, root: &Node) -> Self {
        fn walk(node: &Node, field: &str, marks: &mut BTreeMap<String, Mark>) {
            match node {
                Node::Scalar { .. } => {}
                Node::Seq { items, .. } => {
                    for (i, item) in items.iter().enumerate() {
                        let item_field = format!("{field}[{i}]");
                        marks.insert(item_field.clone(), item.mark());
                        walk(item, &item_field, marks);
                    }
                }
                Node::Map { entries, .. } => {
                    for entry in entries {
                        let key_field = schema::join(field, &entry.key);
                        let mark = match &entry.value {
                            // Point at the value when it is on the key's line, else at the key.
                            value if value.mark().line == entry.key_mark.line => value.mark(),
                            _ => entry.key_mark,
                        };
                        marks.insert(key_field.clone(), mark);
                        walk(&entry.value, &key_field, marks);
                    }
                }
            }
        }
        let mut marks = BTreeMap::new();
        walk(root, "", &mut marks);
        Self {
            path: path.to_path_buf(),
            marks,
        }
    }

    /// The file this map describes.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Line and column of `field`, or of its nearest written parent; (1, 1) if none is.
    pub fn locate(&self, field: &str) -> (usize, usize) {
        let mut candidate = field;
        loop {
            if let Some(mark) = self.marks.get(candidate) {
                return (mark.line, mark.column);
            }
            match candidate.rfind(['.', '[']) {
                Some(i) => candidate = &candidate[..i],
                None => return (1, 1),
            }
        }
    }

    /// Attach file and line to a validation failure.
    pub fn error(&self, invalid: Invalid) -> ComposeError {
        let (line, column) = self.locate(&invalid.field);
        ComposeError::Invalid {
            path: self.path.clone(),
            line,
            column,
            invalid,
        }
    }
}

/// Why a process-compose file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ComposeError {
    #[error("{}: cannot read", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}:{line}:{column}: YAML syntax: {message}", path.display())]
    Syntax {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{}", unknown_keys_message(path, keys))]
    UnknownKeys {
        path: PathBuf,
        keys: Vec<UnknownKey>,
    },
    #[error("{}:{line}:{column}: field `{field}`: {message}", path.display())]
    Field {
        path: PathBuf,
        line: usize,
        column: usize,
        field: String,
        message: String,
    },
    #[error("{}:{line}:{column}: {invalid}", path.display())]
    Invalid {
        path: PathBuf,
        line: usize,
        column: usize,
        invalid: Invalid,
    },
}

fn unknown_keys_message(path: &Path, keys: &[UnknownKey]) -> String {
    let mut lines = Vec::with_capacity(keys.len());
    for key in keys {
        let hint = key
            .suggestion
            .as_ref()
            .map(|s| format!("; did you mean `{s}`?"))
            .unwrap_or_default();
        lines.push(format!(
            "{}:{}:{}: unknown key `{}` (not in process-compose's schema){hint}",
            path.display(),
            key.line,
            key.column,
            key.field
        ));
    }
    lines.join("\n")
}

/// A parsed, checked and validated file.
#[derive(Debug, Clone)]
pub struct Loaded {
    pub file: ComposeFile,
    /// Keys that process-compose knows and `frsba up` ignores (worth printing as notes).
    pub ignored: Vec<IgnoredKey>,
    pub source: SourceMap,
}

/// Read, parse, check and validate a process-compose file.
pub fn load(path: &Path) -> Result<Loaded, ComposeError> {
    let text = std::fs::read_to_string(path).map_err(|source| ComposeError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    from_str(&text, path)
}

/// Parse, check and validate process-compose YAML; `path` names the source in errors.
pub fn from_str(text: &str, path: &Path) -> Result<Loaded, ComposeError> {
    let root = yaml::parse(text).map_err(|e| ComposeError::Syntax {
        path: path.to_path_buf(),
        line: e.mark.line,
        column: e.mark.column,
        message: e.message,
    })?;
    let checked = schema::check(&root).map_err(|e| ComposeError::Field {
        path: path.to_path_buf(),
        line: e.mark.line,
        column: e.mark.column,
        field: e.field,
        message: e.message,
    })?;
    if !checked.unknown.is_empty() {
        return Err(ComposeError::UnknownKeys {
            path: path.to_path_buf(),
            keys: checked.unknown,
        });
    }
    let source = SourceMap::build(path, &root);
    let file: ComposeFile = serde_path_to_error::deserialize(checked.json).map_err(|e| {
        let field = path_to_field(e.path());
        let (line, column) = source.locate(&field);
        ComposeError::Field {
            path: path.to_path_buf(),
            line,
            column,
            field: if field.is_empty() { ".".into() } else { field },
            message: e.into_inner().to_string(),
        }
    })?;
    file.validate().map_err(|invalid| source.error(invalid))?;
    Ok(Loaded {
        file,
        ignored: checked.ignored,
        source,
    })
}

fn path_to_field(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut field = String::new();
    for segment in path.iter() {
        match segment {
            Segment::Seq { index } => field.push_str(&format!("[{index}]")),
            Segment::Map { key } => {
                if !field.is_empty() {
                    field.push('.');
                }
                field.push_str(key);
            }
            Segment::Enum { .. } | Segment::Unknown => {}
        }
    }
    field
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Loaded, ComposeError> {
        from_str(text, Path::new("pc.yaml"))
    }

    const GOOD: &str = r#"version: "0.5"
processes:
  a:
    command: echo a
    ready_log_line: ready
  b:
    executable: /bin/echo
    args: [b]
    depends_on:
      a:
        condition: process_log_ready
    availability:
      restart: on_failure
      backoff_seconds: 2
      max_restarts: 5
    shutdown:
      signal: 2
      timeout_seconds: 3
"#;

    #[test]
    fn a_good_file_loads_with_defaults() {
        let loaded = parse(GOOD).unwrap();
        let file = loaded.file;
        assert_eq!(file.version.as_deref(), Some("0.5"));
        let a = &file.processes["a"];
        assert_eq!(a.command.as_deref(), Some("echo a"));
        assert_eq!(a.availability, Availability::default());
        assert_eq!(a.shutdown.signal, 15);
        assert_eq!(a.shutdown.timeout_seconds, 10);
        let b = &file.processes["b"];
        assert_eq!(b.args, ["b"]);
        assert_eq!(b.depends_on["a"].condition, Condition::ProcessLogReady);
        assert_eq!(b.availability.restart, Restart::OnFailure);
        assert_eq!(b.availability.backoff_seconds, 2);
        assert_eq!(b.availability.max_restarts, 5);
        assert_eq!(b.shutdown.signal, 2);
        assert!(loaded.ignored.is_empty());
    }

    #[test]
    fn probe_defaults_follow_process_compose() {
        let text = "processes:\n  a:\n    command: x\n    readiness_probe:\n      exec:\n        command: test -e f\n";
        let probe = parse(text).unwrap().file.processes["a"]
            .readiness_probe
            .clone()
            .unwrap();
        assert_eq!(probe.initial_delay_seconds, 0);
        assert_eq!(probe.period_seconds, 10);
        assert_eq!(probe.timeout_seconds, 1);
        assert_eq!(probe.success_threshold, 1);
        assert_eq!(probe.failure_threshold, 3);
    }

    #[test]
    fn a_bad_enum_value_names_file_line_and_field() {
        let text = GOOD.replace("restart: on_failure", "restart: sometimes");
        let error = parse(&text).unwrap_err();
        let message = error.to_string();
        assert!(
            message.starts_with("pc.yaml:13:16: field `processes.b.availability.restart`"),
            "{message}"
        );
        assert!(message.contains("unknown variant `sometimes`"), "{message}");
    }

    #[test]
    fn a_misspelt_key_is_an_error_with_its_line() {
        let text = GOOD.replace("ready_log_line", "ready_log_lnie");
        let message = parse(&text).unwrap_err().to_string();
        assert_eq!(
            message,
            "pc.yaml:5:5: unknown key `processes.a.ready_log_lnie` (not in process-compose's schema); did you mean `ready_log_line`?"
        );
    }

    #[test]
    fn a_missing_dependency_is_named() {
        let text = GOOD.replace("      a:\n        condition", "      x:\n        condition");
        let error = parse(&text).unwrap_err();
        let ComposeError::Invalid { line, invalid, .. } = &error else {
            panic!("{error}");
        };
        assert_eq!(invalid.field, "processes.b.depends_on.x");
        assert_eq!(*line, 10);
        assert!(invalid.reason.contains("no process `x`"), "{error}");
    }

    #[test]
    fn a_cycle_is_named() {
        let text = "processes:\n  a:\n    command: x\n    depends_on:\n      b:\n        condition: process_started\n  b:\n    command: y\n    depends_on:\n      a:\n        condition: process_started\n";
        let message = parse(text).unwrap_err().to_string();
        assert_eq!(
            message,
            "pc.yaml:4:5: field `processes.a.depends_on` = a -> b -> a: dependency cycle"
        );
    }

    #[test]
    fn conditions_need_what_they_wait_for() {
        let text = GOOD.replace("    ready_log_line: ready\n", "");
        let message = parse(&text).unwrap_err().to_string();
        assert!(message.contains("`a` has no ready_log_line"), "{message}");
        assert!(message.starts_with("pc.yaml:10:20:"), "{message}");
    }

    #[test]
    fn command_xor_executable() {
        let text = "processes:\n  a:\n    command: x\n    executable: y\n";
        let message = parse(text).unwrap_err().to_string();
        assert!(message.contains("processes.a.executable"), "{message}");
        let text = "processes:\n  a:\n    working_dir: /tmp\n";
        let message = parse(text).unwrap_err().to_string();
        assert!(
            message.contains("`processes.a.command` = missing"),
            "{message}"
        );
        assert!(message.starts_with("pc.yaml:2:3:"), "{message}");
    }

    #[test]
    fn entrypoint_is_a_program_and_its_arguments() {
        let text = "processes:\n  a:\n    entrypoint: [/bin/echo, 'two words', \"it's\"]\n";
        let loaded = parse(text).unwrap();
        assert!(loaded.ignored.is_empty(), "{:?}", loaded.ignored);
        assert_eq!(
            loaded.file.processes["a"].entrypoint.as_deref(),
            Some(&["/bin/echo".to_string(), "two words".into(), "it's".into()][..])
        );
        for (text, field, reason) in [
            (
                "processes:\n  a:\n    command: x\n    entrypoint: [y]\n",
                "processes.a.entrypoint",
                "set together with command",
            ),
            (
                "processes:\n  a:\n    entrypoint: [y]\n    executable: y\n",
                "processes.a.executable",
                "set together with entrypoint",
            ),
            (
                "processes:\n  a:\n    entrypoint: []\n",
                "processes.a.entrypoint",
                "must name the program first",
            ),
            (
                "processes:\n  a:\n    entrypoint: ['']\n",
                "processes.a.entrypoint[0]",
                "must not be empty",
            ),
            (
                "processes:\n  a:\n    entrypoint: [y]\n    args: [z]\n",
                "processes.a.args",
                "after the program",
            ),
        ] {
            let message = parse(text).unwrap_err().to_string();
            assert!(message.contains(&format!("`{field}`")), "{message}");
            assert!(message.contains(reason), "{message}");
        }
    }

    #[test]
    fn environment_entries_are_checked() {
        let text =
            "processes:\n  a:\n    command: x\n    environment:\n      - A=1\n      - oops\n";
        let message = parse(text).unwrap_err().to_string();
        assert!(message.starts_with("pc.yaml:6:9:"), "{message}");
        assert!(message.contains("processes.a.environment[1]"), "{message}");
    }

    #[test]
    fn bad_signal_and_probe_values() {
        let text = "processes:\n  a:\n    command: x\n    shutdown:\n      signal: 99\n";
        let message = parse(text).unwrap_err().to_string();
        assert!(
            message.contains("processes.a.shutdown.signal` = 99"),
            "{message}"
        );
        let text = "processes:\n  a:\n    command: x\n    readiness_probe:\n      period_seconds: 0\n      exec:\n        command: true\n";
        let message = parse(text).unwrap_err().to_string();
        assert!(
            message.contains("processes.a.readiness_probe.period_seconds` = 0"),
            "{message}"
        );
        let text = "processes:\n  a:\n    command: x\n    readiness_probe:\n      http_get:\n        port: \"8080\"\n";
        let message = parse(text).unwrap_err().to_string();
        assert!(message.contains("http_get is not supported"), "{message}");
    }

    #[test]
    fn negative_counts_are_rejected_with_their_line() {
        let text = "processes:\n  a:\n    command: x\n    availability:\n      max_restarts: -1\n";
        let message = parse(text).unwrap_err().to_string();
        assert!(
            message.starts_with("pc.yaml:5:21: field `processes.a.availability.max_restarts`"),
            "{message}"
        );
    }

    #[test]
    fn missing_condition_is_an_error() {
        let text = "processes:\n  a:\n    command: x\n  b:\n    command: y\n    depends_on:\n      a: {}\n";
        let message = parse(text).unwrap_err().to_string();
        assert!(message.contains("processes.b.depends_on.a"), "{message}");
        assert!(message.contains("missing field `condition`"), "{message}");
    }

    #[test]
    fn syntax_errors_name_the_line() {
        let message = parse("processes:\n  a: [1,\n").unwrap_err().to_string();
        assert!(message.starts_with("pc.yaml:"), "{message}");
        assert!(message.contains("YAML syntax"), "{message}");
    }

    #[test]
    fn io_errors_name_the_file() {
        let message = load(Path::new("/nonexistent/pc.yaml"))
            .unwrap_err()
            .to_string();
        assert!(
            message.starts_with("/nonexistent/pc.yaml: cannot read"),
            "{message}"
        );
    }

    #[test]
    fn round_trip_through_serde() {
        let file = parse(GOOD).unwrap().file;
        let json = serde_json::to_value(&file).unwrap();
        let back: ComposeFile = serde_json::from_value(json).unwrap();
        assert_eq!(back, file);
    }
}
