//! A run plan: the enabled processes of a file, substituted, resolved and in start order.
//!
//! Everything that can be decided before a process is spawned is decided here, so that the
//! supervisor's loop only carries out a fixed list: commands with variables filled in,
//! dependencies as indices of earlier processes, defaults applied.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use frsba_config::Invalid;

use crate::compose::{ComposeError, ComposeFile, Condition, Loaded};
use crate::order::start_order;
use crate::policy::RestartPolicy;
use crate::schema::join;
use crate::subst::{Vars, is_name, substitute};

/// How a process is run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Program {
    /// `sh -c command`, as process-compose runs `command`.
    Shell { command: String },
    /// A program and its arguments, without a shell.
    Exec {
        executable: String,
        args: Vec<String>,
    },
}

impl Program {
    /// The command line as a user would type it, for messages.
    pub fn display(&self) -> String {
        match self {
            Program::Shell { command } => command.clone(),
            Program::Exec { executable, args } => {
                let mut line = executable.clone();
                for arg in args {
                    line.push(' ');
                    line.push_str(arg);
                }
                line
            }
        }
    }
}

/// An exec readiness probe with its defaults applied.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProbeSpec {
    /// Run as `sh -c command`; exit status 0 is a success.
    pub command: String,
    pub working_dir: Option<PathBuf>,
    pub initial_delay_s: u64,
    pub period_s: u64,
    /// A probe still running after this long is killed and counts as a failure.
    pub timeout_s: u64,
    /// Successes in a row that make the process healthy.
    pub success_threshold: u32,
    /// Failures in a row after which the process is reported as never becoming healthy.
    pub failure_threshold: u32,
}

/// How a process is stopped: `signal` to its process group, SIGKILL after `timeout_s`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShutdownSpec {
    pub signal: i32,
    pub timeout_s: u64,
}

/// One process of the plan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcessSpec {
    pub name: String,
    pub program: Program,
    pub working_dir: Option<PathBuf>,
    /// How the child's environment differs from the supervisor's: `Some(value)` set, `None`
    /// removed. Filled from the file's `environment` entries, then the process's, then the
    /// caller's [`Plan::set_env`] and [`Plan::unset_env`] (the last one wins).
    pub environment: BTreeMap<String, Option<OsString>>,
    /// (index of an earlier process in the plan, condition).
    pub depends_on: Vec<(usize, Condition)>,
    pub readiness: Option<ProbeSpec>,
    pub ready_log_line: Option<String>,
    pub policy: RestartPolicy,
    pub shutdown: ShutdownSpec,
}

/// Why [`Plan::set_env`] or [`Plan::unset_env`] refused a change.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EnvError {
    #[error("no process `{name}` (known: {known})")]
    UnknownProcess { name: String, known: String },
    #[error("`{key}` is not a variable name")]
    BadKey { key: String },
    #[error("the value of {key} holds a NUL byte, which no environment can carry")]
    Nul { key: String },
}

/// The enabled processes in start order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Plan {
    processes: Vec<ProcessSpec>,
}

impl Plan {
    /// Build the plan of a validated file with `vars` substituted into commands, executables,
    /// arguments, working directories, environment entries and probe commands.
    pub fn new(file: &ComposeFile, vars: &Vars) -> Result<Self, Invalid> {
        let graph: BTreeMap<String, Vec<String>> = file
            .processes
            .iter()
            .filter(|(_, p)| !p.disabled)
            .map(|(name, p)| (name.clone(), p.depends_on.keys().cloned().collect()))
            .collect();
        let order = start_order(&graph).map_err(|cycle| {
            let first = cycle.0.first().cloned().unwrap_or_default();
            Invalid::new(
                format!("processes.{first}.depends_on"),
                cycle.0.join(" -> "),
                "dependency cycle",
            )
        })?;
        let index_of: BTreeMap<&str, usize> = order
            .iter()
            .enumerate()
            .map(|(i, name)| (name.as_str(), i))
            .collect();
        let mut processes = Vec::with_capacity(order.len());
        for name in &order {
            let field = join("processes", name);
            let Some(config) = file.processes.get(name) else {
                continue;
            };
            let sub = |key: &str, text: &str| {
                substitute(text, vars).map_err(|e| {
                    Invalid::new(join(&field, key), format!("{text:?}"), e.to_string())
                })
            };
            let program = match (&config.command, &config.entrypoint, &config.executable) {
                (Some(command), _, _) => Program::Shell {
                    command: sub("command", command)?,
                },
                (None, Some(entrypoint), _) if !entrypoint.is_empty() => {
                    let mut words = Vec::with_capacity(entrypoint.len());
                    for (i, word) in entrypoint.iter().enumerate() {
                        words.push(sub(&format!("entrypoint[{i}]"), word)?);
                    }
                    let executable = words.remove(0);
                    Program::Exec {
                        executable,
                        args: words,
                    }
                }
                (None, _, Some(executable)) => {
                    let mut args = Vec::with_capacity(config.args.len());
                    for (i, arg) in config.args.iter().enumerate() {
                        args.push(sub(&format!("args[{i}]"), arg)?);
                    }
                    Program::Exec {
                        executable: sub("executable", executable)?,
                        args,
                    }
                }
                (None, _, None) => {
                    return Err(Invalid::new(
                        join(&field, "command"),
                        "missing",
                        "give `command`, `entrypoint` or `executable`",
                    ));
                }
            };
            let working_dir = match &config.working_dir {
                Some(dir) => Some(PathBuf::from(sub("working_dir", dir)?)),
                None => None,
            };
            let mut environment = BTreeMap::new();
            for (key, entries) in [
                ("environment", &file.environment),
                (&*join(&field, "environment"), &config.environment),
            ] {
                for (i, entry) in entries.iter().enumerate() {
                    let entry = substitute(entry, vars).map_err(|e| {
                        Invalid::new(format!("{key}[{i}]"), format!("{entry:?}"), e.to_string())
                    })?;
                    if let Some((k, v)) = entry.split_once('=') {
                        environment.insert(k.to_string(), Some(OsString::from(v)));
                    }
                }
            }
            let mut depends_on = Vec::with_capacity(config.depends_on.len());
            for (target, dependency) in &config.depends_on {
                match index_of.get(target.as_str()) {
                    Some(&i) => depends_on.push((i, dependency.condition)),
                    None => {
                        return Err(Invalid::new(
                            format!("{field}.depends_on.{target}"),
                            target,
                            "no enabled process of that name",
                        ));
                    }
                }
            }
            let readiness = match &config.readiness_probe {
                Some(probe) => {
                    let Some(exec) = &probe.exec else {
                        return Err(Invalid::new(
                            join(&field, "readiness_probe.exec"),
                            "missing",
                            "frsba up runs `exec` readiness probes only",
                        ));
                    };
                    Some(ProbeSpec {
                        command: sub("readiness_probe.exec.command", &exec.command)?,
                        working_dir: match &exec.working_dir {
                            Some(dir) => {
                                Some(PathBuf::from(sub("readiness_probe.exec.working_dir", dir)?))
                            }
                            None => working_dir.clone(),
                        },
                        initial_delay_s: probe.initial_delay_seconds,
                        period_s: probe.period_seconds.max(1),
                        timeout_s: probe.timeout_seconds.max(1),
                        success_threshold: probe.success_threshold.max(1),
                        failure_threshold: probe.failure_threshold.max(1),
                    })
                }
                None => None,
            };
            processes.push(ProcessSpec {
                name: name.clone(),
                program,
                working_dir,
                environment,
                depends_on,
                readiness,
                ready_log_line: config.ready_log_line.clone(),
                policy: RestartPolicy {
                    restart: config.availability.restart,
                    backoff_s: config.availability.backoff_seconds,
                    max_restarts: config.availability.max_restarts,
                    exit_on_end: config.availability.exit_on_end,
                },
                shutdown: ShutdownSpec {
                    signal: config.shutdown.signal,
                    timeout_s: config.shutdown.timeout_seconds,
                },
            });
        }
        Ok(Self { processes })
    }

    /// The processes in start order.
    pub fn processes(&self) -> &[ProcessSpec] {
        &self.processes
    }

    /// Leave process `name` out of the run (a rig of real hardware has no plant-sim): the
    /// others keep their order, and a dependency on it is dropped (what it waited for is not
    /// there to wait for). False if there is no such process.
    pub fn remove(&mut self, name: &str) -> bool {
        let Some(gone) = self.processes.iter().position(|p| p.name == name) else {
            return false;
        };
        self.processes.remove(gone);
        for p in &mut self.processes {
            p.depends_on.retain(|(i, _)| *i != gone);
            for (i, _) in &mut p.depends_on {
                if *i > gone {
                    *i -= 1;
                }
            }
        }
        true
    }

    /// Run `program` as process `name` instead of the file's (`frsba up --controller
    /// python:MODULE` puts a Python controller in the controller's slot). False if there is no
    /// such process.
    pub fn set_program(&mut self, name: &str, program: Program) -> bool {
        match self.processes.iter_mut().find(|p| p.name == name) {
            Some(p) => {
                p.program = program;
                true
            }
            None => false,
        }
    }

    /// Add process `new_name`, a copy of `name` (its program, environment, dependencies,
    /// readiness and policies), right after it; every process that depends on `name` waits
    /// for the copy too. False if there is no process `name` or one called `new_name` already.
    pub fn add_copy(&mut self, name: &str, new_name: &str) -> bool {
        let Some(at) = self.processes.iter().position(|p| p.name == name) else {
            return false;
        };
        if self.processes.iter().any(|p| p.name == new_name) {
            return false;
        }
        let mut copy = self.processes[at].clone();
        copy.name = new_name.to_string();
        let copy_at = at + 1;
        self.processes.insert(copy_at, copy);
        for p in &mut self.processes[copy_at + 1..] {
            for (i, _) in &mut p.depends_on {
                if *i >= copy_at {
                    *i += 1;
                }
            }
            let on_original: Vec<Condition> = p
                .depends_on
                .iter()
                .filter(|(i, _)| *i == at)
                .map(|(_, c)| *c)
                .collect();
            p.depends_on
                .extend(on_original.into_iter().map(|c| (copy_at, c)));
        }
        true
    }

    /// Set `key` to `value` in the environment of `process` (`None`: of every process), over
    /// the inherited environment and the file's `environment` entries. The value reaches the
    /// program as it is, bytes and all: no shell, no quoting. `frsba up` hands its typed
    /// arguments to the programs this way (each program reads its variables with clap's `env`).
    pub fn set_env(
        &mut self,
        process: Option<&str>,
        key: &str,
        value: impl Into<OsString>,
    ) -> Result<(), EnvError> {
        let value = value.into();
        if value.as_encoded_bytes().contains(&0) {
            return Err(EnvError::Nul {
                key: key.to_string(),
            });
        }
        self.change_env(process, key, Some(value))
    }

    /// Remove `key` from the environment of `process` (`None`: of every process), whether it
    /// was inherited or set by the file: so that a variable a program reads cannot reach it
    /// from whatever shell started the supervisor.
    pub fn unset_env(&mut self, process: Option<&str>, key: &str) -> Result<(), EnvError> {
        self.change_env(process, key, None)
    }

    fn change_env(
        &mut self,
        process: Option<&str>,
        key: &str,
        value: Option<OsString>,
    ) -> Result<(), EnvError> {
        if !is_name(key) {
            return Err(EnvError::BadKey {
                key: key.to_string(),
            });
        }
        match process {
            None => {
                for spec in &mut self.processes {
                    spec.environment.insert(key.to_string(), value.clone());
                }
            }
            Some(name) => {
                let known = self.names().join(", ");
                let Some(spec) = self.processes.iter_mut().find(|p| p.name == name) else {
                    return Err(EnvError::UnknownProcess {
                        name: name.to_string(),
                        known,
                    });
                };
                spec.environment.insert(key.to_string(), value);
            }
        }
        Ok(())
    }

    /// Names in start order.
    pub fn names(&self) -> Vec<&str> {
        self.processes.iter().map(|p| p.name.as_str()).collect()
    }
}

impl Loaded {
    /// [`Plan::new`] with file and line on errors.
    pub fn plan(&self, vars: &Vars) -> Result<Plan, ComposeError> {
        Plan::new(&self.file, vars).map_err(|invalid| self.source.error(invalid))
    }
}

impl ProcessSpec {
    /// The program this process would run, when it can be known without running a shell:
    /// `executable`, or the first word of `command` when that word is a path (`./x`, `a/b`,
    /// `/usr/bin/x`). Bare names in a `command` are left to the shell (status 127 if missing).
    pub fn program_path(&self) -> Option<String> {
        match &self.program {
            Program::Exec { executable, .. } => Some(executable.clone()),
            Program::Shell { command } => shell_program_path(command),
        }
    }

    /// Why the program cannot be started, checked before spawning: it does not exist, is not
    /// a file, or is not executable. `None` when it looks runnable or cannot be judged.
    pub fn missing_program(&self) -> Option<String> {
        let program = self.program_path()?;
        if program.contains('/') {
            let path = match &self.working_dir {
                Some(dir) if Path::new(&program).is_relative() => dir.join(&program),
                _ => PathBuf::from(&program),
            };
            return check_executable(&path).err();
        }
        // A bare executable name (only from `executable`): search PATH like execvp.
        let search = self
            .environment
            .get("PATH")
            .cloned()
            .unwrap_or_else(|| std::env::var_os("PATH"))
            .unwrap_or_default();
        let found =
            std::env::split_paths(&search).any(|dir| check_executable(&dir.join(&program)).is_ok());
        if found {
            None
        } else {
            Some(format!("executable `{program}` not found in PATH"))
        }
    }
}

fn check_executable(path: &Path) -> Result<(), String> {
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            Err(format!("executable `{}` does not exist", path.display()))
        }
        Err(e) => Err(format!("executable `{}`: {e}", path.display())),
        Ok(meta) if !meta.is_file() => Err(format!("`{}` is not a file", path.display())),
        Ok(meta) if meta.permissions().mode() & 0o111 == 0 => {
            Err(format!("`{}` is not executable", path.display()))
        }
        Ok(_) => Ok(()),
    }
}

impl Program {
    /// The script given to `sh -c`: `exec command` when the command is one simple command that
    /// starts with a path (no operators, expansions or redirections outside quotes; quoted
    /// words are literal: anything in single quotes, no `$`, backquote or backslash in double
    /// quotes), else the command.
    ///
    /// Why: Debian's `sh` (dash) forks even for a single command, so the shell would be the
    /// process the supervisor waits for, and a service that ends cleanly on SIGTERM would be
    /// reported as "killed by SIGTERM" (the shell's death); and the service, a grandchild,
    /// would not see the supervisor die (PR_SET_PDEATHSIG watches the parent, the shell). With
    /// `exec` the service is the process itself, as with process-compose's default `bash -c`,
    /// which execs a lone command.
    pub fn shell_script(command: &str) -> String {
        let first = command.split_whitespace().next().unwrap_or_default();
        if is_simple(command) && first.contains('/') && !first.contains(['\'', '"']) {
            format!("exec {}", command.trim())
        } else {
            command.to_string()
        }
    }
}

/// One simple command: no shell syntax outside quotes but words, and quotes whose text the
/// shell takes literally.
fn is_simple(command: &str) -> bool {
    let mut quote = None;
    for c in command.chars() {
        match (quote, c) {
            (Some('\''), '\'') | (Some('"'), '"') => quote = None,
            (Some('\''), _) => {}
            (Some(_), '$' | '`' | '\\') => return false,
            (Some(_), _) => {}
            (None, '\'' | '"') => quote = Some(c),
            (
                None,
                ';' | '&' | '|' | '<' | '>' | '(' | ')' | '`' | '$' | '\\' | '*' | '?' | '[' | ']'
                | '{' | '}' | '!' | '#' | '~' | '=' | '\n',
            ) => return false,
            (None, _) => {}
        }
    }
    quote.is_none()
}

/// The first word of a shell command if it is a plain path (no expansions we cannot judge).
fn shell_program_path(command: &str) -> Option<String> {
    let mut words = ShellWords { rest: command };
    let mut word = words.next()?;
    if word == "exec" {
        word = words.next()?;
    }
    let judgeable = !word
        .chars()
        .any(|c| matches!(c, '$' | '`' | '*' | '?' | '[' | '~' | '=' | '\\'));
    (judgeable && word.contains('/')).then_some(word)
}

/// Splits the start of a shell command into words: whitespace-separated, with whole-word
/// single or double quotes removed; stops at an operator.
struct ShellWords<'a> {
    rest: &'a str,
}

impl Iterator for ShellWords<'_> {
    type Item = String;

    fn next(&mut self) -> Option<String> {
        let s = self.rest.trim_start();
        let first = s.chars().next()?;
        if matches!(first, ';' | '|' | '&' | '<' | '>' | '(' | ')') {
            return None;
        }
        if first == '\'' || first == '"' {
            let end = s[1..].find(first)? + 1;
            self.rest = &s[end + 1..];
            return Some(s[1..end].to_string());
        }
        let end = s
            .find(|c: char| {
                c.is_whitespace() || matches!(c, ';' | '|' | '&' | '<' | '>' | '(' | ')')
            })
            .unwrap_or(s.len());
        self.rest = &s[end..];
        Some(s[..end].to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compose;

    fn plan(text: &str, vars: &Vars) -> Result<Plan, ComposeError> {
        compose::from_str(text, Path::new("pc.yaml"))?.plan(vars)
    }

    const FILE: &str = r#"
environment: ["SHARED=1", "OVER=file"]
processes:
  z-last:
    command: ${BIN:-bin}/z --out ${OUT}
    environment: ["OVER=proc", "DIR=${OUT}/d"]
    depends_on:
      a-first:
        condition: process_started
    readiness_probe:
      exec:
        command: test -e ${OUT}/ready
    availability:
      restart: always
      max_restarts: 2
  a-first:
    executable: ${BIN:-bin}/a
    args: ["--x", "${OUT}"]
    working_dir: /tmp
  m-mid:
    entrypoint: ["${BIN:-bin}/m", "--out", "${OUT}/a b"]
  off:
    command: never
    disabled: true
"#;

    /// A copy comes right after its original, with its program and dependencies; whoever
    /// waited for the original waits for the copy too, and the later indices still point at
    /// the processes they named. A replaced program is the process's own.
    #[test]
    fn a_copied_process_is_waited_for_as_its_original() {
        let text = r#"
processes:
  a:
    command: a
  b:
    command: b
    ready_log_line: ready
    depends_on:
      a:
        condition: process_started
  c:
    command: c
    depends_on:
      a:
        condition: process_started
      b:
        condition: process_log_ready
"#;
        let mut plan = plan(text, &Vars::new()).unwrap();
        assert!(!plan.add_copy("nope", "x"));
        assert!(!plan.add_copy("b", "a"));
        assert!(plan.add_copy("b", "b2"));
        assert_eq!(plan.names(), ["a", "b", "b2", "c"]);
        let deps = |i: usize| plan.processes()[i].depends_on.clone();
        assert_eq!(deps(2), [(0, Condition::ProcessStarted)]);
        assert_eq!(
            deps(3),
            [
                (0, Condition::ProcessStarted),
                (1, Condition::ProcessLogReady),
                (2, Condition::ProcessLogReady)
            ]
        );
        let python = Program::Exec {
            executable: "python".into(),
            args: vec!["-m".into(), "m".into()],
        };
        assert!(plan.set_program("b", python.clone()));
        assert!(!plan.set_program("nope", python.clone()));
        assert_eq!(plan.processes()[1].program, python);
        assert_eq!(
            plan.processes()[2].program,
            Program::Shell {
                command: "b".into()
            }
        );
    }

    /// A removed process is gone with the dependencies on it; the others' point where they
    /// pointed.
    #[test]
    fn a_removed_process_takes_the_dependencies_on_it_along() {
        let text = r#"
processes:
  a:
    command: a
  b:
    command: b
    depends_on:
      a:
        condition: process_started
  c:
    command: c
    depends_on:
      a:
        condition: process_started
      b:
        condition: process_started
"#;
        let mut plan = plan(text, &Vars::new()).unwrap();
        assert!(!plan.remove("nope"));
        assert!(plan.remove("a"));
        assert_eq!(plan.names(), ["b", "c"]);
        assert!(plan.processes()[0].depends_on.is_empty());
        assert_eq!(
            plan.processes()[1].depends_on,
            [(0, Condition::ProcessStarted)]
        );
    }

    #[test]
    fn plan_orders_substitutes_and_skips_disabled() {
        let vars = Vars::from([("OUT".to_string(), "/o".to_string())]);
        let plan = plan(FILE, &vars).unwrap();
        assert_eq!(plan.names(), ["a-first", "m-mid", "z-last"]);
        let a = &plan.processes()[0];
        assert_eq!(
            a.program,
            Program::Exec {
                executable: "bin/a".into(),
                args: vec!["--x".into(), "/o".into()]
            }
        );
        assert_eq!(a.working_dir.as_deref(), Some(Path::new("/tmp")));
        // An entrypoint: the program, then its arguments, each one word whatever it holds.
        assert_eq!(
            plan.processes()[1].program,
            Program::Exec {
                executable: "bin/m".into(),
                args: vec!["--out".into(), "/o/a b".into()]
            }
        );
        let z = &plan.processes()[2];
        assert_eq!(
            z.program,
            Program::Shell {
                command: "bin/z --out /o".into()
            }
        );
        assert_eq!(z.depends_on, [(0, Condition::ProcessStarted)]);
        let env = |key: &str| z.environment[key].clone().unwrap();
        assert_eq!(env("SHARED"), "1");
        assert_eq!(env("OVER"), "proc");
        assert_eq!(env("DIR"), "/o/d");
        let probe = z.readiness.as_ref().unwrap();
        assert_eq!(probe.command, "test -e /o/ready");
        assert_eq!((probe.period_s, probe.failure_threshold), (10, 3));
        assert_eq!(z.policy.max_restarts, 2);
        assert_eq!(
            z.shutdown,
            ShutdownSpec {
                signal: 15,
                timeout_s: 10
            }
        );
    }

    #[test]
    fn typed_environment_over_the_files_entries() {
        let vars = Vars::from([("OUT".to_string(), "/o".to_string())]);
        let mut plan = plan(FILE, &vars).unwrap();
        // Every process, then one: the last change wins, over the file's entries.
        plan.set_env(None, "OVER", "caller").unwrap();
        let odd = OsString::from("/runs/it's a \"dir\"; $(x) *");
        plan.set_env(Some("z-last"), "OUT_DIR", odd.clone())
            .unwrap();
        plan.unset_env(Some("a-first"), "OVER").unwrap();
        plan.unset_env(None, "GONE").unwrap();
        let [a, _, z] = plan.processes() else {
            panic!("three processes")
        };
        assert_eq!(z.environment["OVER"].as_deref(), Some("caller".as_ref()));
        assert_eq!(z.environment["SHARED"].as_deref(), Some("1".as_ref()));
        assert_eq!(z.environment["OUT_DIR"], Some(odd));
        assert_eq!(a.environment["OVER"], None);
        assert!(!a.environment.contains_key("OUT_DIR"));
        assert!(a.environment["GONE"].is_none() && z.environment["GONE"].is_none());
        // Not UTF-8: the bytes are the value.
        use std::os::unix::ffi::OsStringExt as _;
        let bytes = OsString::from_vec(vec![b'/', 0xff, b'x']);
        plan.set_env(Some("a-first"), "RAW", bytes.clone()).unwrap();
        assert_eq!(plan.processes()[0].environment["RAW"], Some(bytes));
    }

    #[test]
    fn bad_environment_changes_are_refused() {
        let vars = Vars::from([("OUT".to_string(), "/o".to_string())]);
        let mut plan = plan(FILE, &vars).unwrap();
        let before = plan.clone();
        let unknown = plan.set_env(Some("nope"), "A", "1").unwrap_err();
        assert_eq!(
            unknown.to_string(),
            "no process `nope` (known: a-first, m-mid, z-last)"
        );
        assert!(
            plan.unset_env(Some("off"), "A").is_err(),
            "disabled: not in the plan"
        );
        for key in ["", "A=B", "1A", "A B"] {
            assert_eq!(
                plan.set_env(None, key, "1"),
                Err(EnvError::BadKey { key: key.into() })
            );
        }
        assert_eq!(
            plan.set_env(None, "A", "a\0b"),
            Err(EnvError::Nul { key: "A".into() })
        );
        assert_eq!(plan, before, "a refused change changes nothing");
    }

    #[test]
    fn an_unset_variable_names_field_and_line() {
        let message = plan(FILE, &Vars::new()).unwrap_err().to_string();
        // `a-first` comes first in start order; its args[1] is on line 18.
        assert!(
            message.starts_with("pc.yaml:18:19: field `processes.a-first.args[1]`"),
            "{message}"
        );
        assert!(message.contains("variable `OUT` is not set"), "{message}");
    }

    #[test]
    fn first_words_of_commands() {
        assert_eq!(
            shell_program_path("target/release/x --a b").as_deref(),
            Some("target/release/x")
        );
        assert_eq!(
            shell_program_path("  /bin/sh -c x").as_deref(),
            Some("/bin/sh")
        );
        assert_eq!(
            shell_program_path("exec ./run.sh").as_deref(),
            Some("./run.sh")
        );
        assert_eq!(
            shell_program_path("'/opt/my app/x' y").as_deref(),
            Some("/opt/my app/x")
        );
        assert_eq!(shell_program_path("./x;echo").as_deref(), Some("./x"));
        assert_eq!(shell_program_path("echo ready"), None);
        assert_eq!(shell_program_path("$HOME/bin/x"), None);
        assert_eq!(shell_program_path("A=1 ./x"), None);
        assert_eq!(shell_program_path("~/x"), None);
        assert_eq!(shell_program_path(""), None);
        assert_eq!(shell_program_path("(cd /tmp && ./x)"), None);
    }

    fn spec(program: Program, working_dir: Option<&str>) -> ProcessSpec {
        ProcessSpec {
            name: "p".into(),
            program,
            working_dir: working_dir.map(PathBuf::from),
            environment: BTreeMap::new(),
            depends_on: Vec::new(),
            readiness: None,
            ready_log_line: None,
            policy: RestartPolicy::default(),
            shutdown: ShutdownSpec {
                signal: 15,
                timeout_s: 1,
            },
        }
    }

    #[test]
    fn missing_programs_are_found_before_spawning() {
        let shell = |c: &str| Program::Shell { command: c.into() };
        let exec = |e: &str| Program::Exec {
            executable: e.into(),
            args: Vec::new(),
        };
        assert_eq!(spec(shell("/bin/sh -c true"), None).missing_program(), None);
        assert_eq!(spec(shell("echo hi"), None).missing_program(), None);
        let missing = spec(shell("/nonexistent/frsba-x --a"), None).missing_program();
        assert_eq!(
            missing.as_deref(),
            Some("executable `/nonexistent/frsba-x` does not exist")
        );
        assert_eq!(spec(exec("sh"), None).missing_program(), None);
        assert_eq!(
            spec(exec("no-such-program-frsba"), None)
                .missing_program()
                .as_deref(),
            Some("executable `no-such-program-frsba` not found in PATH")
        );
        // Relative to the working directory.
        assert_eq!(
            spec(shell("./sh -c x"), Some("/bin")).missing_program(),
            None
        );
        assert!(
            spec(shell("./sh"), Some("/nonexistent"))
                .missing_program()
                .is_some()
        );
        // A directory and a non-executable file.
        assert_eq!(
            spec(exec("/tmp"), None).missing_program().as_deref(),
            Some("`/tmp` is not a file")
        );
        let dir = std::env::temp_dir().join(format!("frsba-launch-plan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("data.txt");
        std::fs::write(&file, "x").unwrap();
        let message = spec(exec(file.to_str().unwrap()), None)
            .missing_program()
            .unwrap();
        assert!(message.ends_with("is not executable"), "{message}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn lone_commands_with_a_path_are_execed() {
        assert_eq!(
            Program::shell_script("target/release/frsba-sensor --config config --domain frsba"),
            "exec target/release/frsba-sensor --config config --domain frsba"
        );
        assert_eq!(Program::shell_script(" /bin/x "), "exec /bin/x");
        // Quoted words are literal: the command stays one simple command.
        for execed in ["./a --out '/tmp/my run; x'", "./a \"two words\" 'a|b'"] {
            assert_eq!(Program::shell_script(execed), format!("exec {execed}"));
        }
        for kept in [
            "sleep 5",
            "./a; ./b",
            "./a && ./b",
            "./a | ./b",
            "./a > out",
            "./a $HOME",
            "./a \"$HOME\"",
            "./a 'open",
            "./a 'it'\\''s'",
            "A=1 ./a",
            "exec ./a",
            "cd /tmp",
            "./a &",
            "./a # comment",
        ] {
            assert_eq!(Program::shell_script(kept), kept, "{kept}");
        }
    }

    #[test]
    fn program_display() {
        let p = Program::Exec {
            executable: "/bin/echo".into(),
            args: vec!["a".into(), "b".into()],
        };
        assert_eq!(p.display(), "/bin/echo a b");
    }
}
