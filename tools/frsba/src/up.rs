//! `frsba up`: the main job on the pipeline, supervised from process-compose.yaml.

use anyhow::{Context as _, Result, bail};
use frsba_pipeline::local;
use frsba_study::claims::ControllerKind;
use frsba_study::outputs;
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use crate::cli::*;
use crate::output::*;

/// `process-compose.yaml` of the repository (or of the working directory).
pub(crate) fn default_compose_file() -> PathBuf {
    let here = PathBuf::from("process-compose.yaml");
    if here.is_file() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../process-compose.yaml")
}

pub(crate) fn up(args: &UpArgs) -> Result<ExitCode> {
    use frsba_launch::{StopSignal, Supervisor, Vars, install_signal_handlers};
    // Validate the configuration before any process starts: a bad file is named here.
    let configs = args.config.load()?;
    if configs.trajectories.get(&args.trajectory).is_none() {
        bail!(
            "--trajectory {}: no such trajectory (known: {})",
            args.trajectory,
            configs.trajectories.names().collect::<Vec<_>>().join(", ")
        );
    }
    if let Some(d) = args.duration_s
        && !(d.is_finite() && d > 0.0 && d <= 86_400.0)
    {
        bail!("--duration-s {d}: must be a number of seconds in (0, 86400]");
    }
    let compose = args.compose.clone().unwrap_or_else(default_compose_file);
    let loaded = frsba_launch::load(&compose)?;
    for key in &loaded.ignored {
        eprintln!(
            "frsba up: note: {}:{}: `{}` is process-compose's, ignored by frsba up",
            compose.display(),
            key.line,
            key.field
        );
    }
    // Runs killed before they could clean up (SIGKILL) left their domains in /dev/shm.
    for (stale, files) in frsba_wire::domain::sweep_stale_domains() {
        eprintln!("frsba up: removed {files} files of stale domain {stale} (its owner is gone)");
    }
    // Dropped when `up` returns, after the supervisor has reaped every process of the domain.
    let owned_domain = local::OwnedDomain::new("up");
    let domain = owned_domain.name().to_string();
    let out = args.out.clone().unwrap_or_else(default_run_dir);
    let json_path = args.json.clone().unwrap_or_else(|| out.join("run.json"));
    // The one substitution of the file: where the programs are.
    let mut vars = Vars::new();
    vars.insert(
        "FRSBA_BIN_DIR".into(),
        local::own_bin_dir().display().to_string(),
    );
    let mut plan = loaded.plan(&vars)?;
    // A Python controller is checked before anything starts: the interpreter and the module.
    let python = match &args.controller {
        UpController::Python(module) => Some(PythonController::find(module)?),
        UpController::Rust(_) => None,
    };
    if let Some(p) = &python {
        p.check_module()?;
        add_python_controller(&mut plan, p)?;
    }
    // The rig, resolved into the run directory: its relative ports are the run's own.
    let rig = match &args.rig {
        Some(path) => {
            let configs =
                frsba_study::ConfigSet::load(&args.config.dir(), args.config.plant.as_deref())?
                    .with_rig(path)?;
            let run_dir =
                std::path::absolute(&out).with_context(|| format!("--out {}", out.display()))?;
            let rig = configs.rig.resolved(&run_dir);
            if let Some(why) = rig.unsupported() {
                bail!("--rig {}: {why}", path.display());
            }
            if !rig.is_simulated() && rig.emulator.is_none() {
                plan.remove(frsba_pipeline::names::PLANT_SIM);
            }
            Some(rig)
        }
        None => None,
    };
    let run = RunEnv {
        domain: &domain,
        out: &out,
        json: &json_path,
        // Progress lines only when someone watches: pipes and CI stay quiet.
        progress: std::io::stdout().is_terminal(),
        lockstep_cpu: local::lockstep_cpu(),
    };
    // A bad --fault is named before anything is created.
    run.apply(args, &mut plan)?;
    if let Some(p) = &python {
        p.environment(&mut plan)?;
    }
    frsba_config::private::create_dir_all(&out)
        .with_context(|| format!("--out {}", out.display()))?;
    // The run's domain, for `frsba stop RUN_DIR` and for readers that join the run.
    let domain_path = out.join(crate::stop::DOMAIN_FILE);
    frsba_config::private::write(&domain_path, format!("{domain}\n"))
        .with_context(|| format!("cannot write {}", domain_path.display()))?;
    // At the start, so a reader can join the running run (python/frsba/run.py reads it).
    eprintln!(
        "frsba up: domain {domain} (run directory {})",
        out.display()
    );
    if let Some(rig) = &rig {
        let path = out.join("rig.toml");
        frsba_config::private::write(&path, rig.to_toml())
            .with_context(|| format!("cannot write {}", path.display()))?;
        plan.set_env(None, "FRSBA_RIG", &path)?;
    }
    let stop = StopSignal::new();
    let _guard = install_signal_handlers(&stop).context("install signal handlers")?;
    let log_path = out.join("launcher.log");
    let log = frsba_config::private::create_file(&log_path)
        .with_context(|| format!("cannot create {}", log_path.display()))?;
    let mut supervisor = Supervisor::new(plan)
        .with_stop_signal(stop)
        .with_log_sink(Box::new(Tee(std::io::stdout(), log)));
    let cleanup_domain = domain.clone();
    supervisor.on_all_stopped(Box::new(move || {
        let removed = frsba_pipeline::local::remove_domain_leftovers(&cleanup_domain);
        if removed > 0 {
            eprintln!("frsba up: removed {removed} stale iceoryx2 files of {cleanup_domain}");
        }
    }));
    let report = supervisor.run()?;
    eprintln!("frsba up: {}", report.summary());
    let mut code = u8::try_from(report.exit_code()).unwrap_or(1);
    match report_recording(&out, &json_path) {
        Ok(()) => {}
        Err(e) => {
            eprintln!("frsba up: recording: {e:#}");
            code = code.max(1);
        }
    }
    eprintln!("frsba up: run directory {}", out.display());
    Ok(ExitCode::from(code))
}

/// What `frsba up` decides for one run besides its arguments.
struct RunEnv<'a> {
    domain: &'a str,
    out: &'a Path,
    json: &'a Path,
    progress: bool,
    /// The CPU of the chain in lockstep.
    lockstep_cpu: usize,
}

/// Every variable the programs read (process-compose.yaml's header): the ones a run does not
/// set are removed, so that none reaches it from the shell that started `frsba up`.
const PROGRAM_VARIABLES: [&str; 19] = [
    "FRSBA_CONFIG",
    "FRSBA_PLANT",
    "FRSBA_RIG",
    "FRSBA_MODEL",
    "FRSBA_DOMAIN",
    "FRSBA_CPU",
    "FRSBA_FAULT",
    "FRSBA_OUT",
    "FRSBA_VIEWER_SPAWN",
    "FRSBA_VIEWER_CONNECT",
    "FRSBA_CONTROLLER",
    "FRSBA_TRAJECTORY",
    "FRSBA_DURATION_S",
    "FRSBA_SEED",
    "FRSBA_JSON",
    "FRSBA_CLOCK",
    "FRSBA_PROGRESS",
    // The identification controller beside a Python one (`--controller python:MODULE`).
    "FRSBA_CONTROLLER_EPISODES",
    // Where the Python controller finds the `frsba` tool (its trajectories).
    "FRSBA_BIN_DIR",
];

impl RunEnv<'_> {
    /// Hand the run's typed values to the programs, as environment variables of the plan's
    /// processes: every process gets the same ones (each program reads its own), except
    /// FRSBA_CPU (the lockstep chain's CPU, not for the sinks) and FRSBA_FAULT (`--fault
    /// PROCESS=FAULT`, that process only).
    fn apply(&self, args: &UpArgs, plan: &mut frsba_launch::Plan) -> Result<()> {
        let names: Vec<String> = plan.names().iter().map(|n| n.to_string()).collect();
        // Checked before anything is set: a bad --fault names the known processes.
        let mut faults = std::collections::BTreeMap::new();
        for spec in &args.fault {
            let (process, fault) = spec
                .split_once('=')
                .with_context(|| format!("--fault {spec}: expected PROCESS=FAULT"))?;
            if !names.iter().any(|n| n == process) {
                bail!(
                    "--fault {spec}: no process `{process}` (known: {})",
                    names.join(", ")
                );
            }
            // Its error names the fault: "--fault boom@3: expected …".
            let fault: frsba_wire::fault::Fault = fault.parse()?;
            if faults.insert(process.to_string(), fault).is_some() {
                bail!("--fault {spec}: `{process}` already has a fault (one per process)");
            }
            // The Python controller reads no FRSBA_FAULT: a fault there would silently not be.
            if let UpController::Python(module) = &args.controller
                && process == frsba_pipeline::names::CONTROLLER
            {
                bail!(
                    "--fault {spec}: the controller's slot runs python:{module}, which injects \
                     no faults (docs/faults.md); break {IDENT_CONTROLLER} or another process"
                );
            }
        }
        for key in PROGRAM_VARIABLES {
            plan.unset_env(None, key)?;
        }
        let all = None;
        plan.set_env(all, "FRSBA_CONFIG", args.config.dir())?;
        if let Some(plant) = &args.config.plant {
            plan.set_env(all, "FRSBA_PLANT", plant)?;
        }
        if let Some(model) = &args.model {
            plan.set_env(all, "FRSBA_MODEL", model)?;
        }
        plan.set_env(all, "FRSBA_DOMAIN", self.domain)?;
        plan.set_env(all, "FRSBA_OUT", self.out)?;
        // The viewer's outputs besides <out>/viewer.rrd.
        plan.set_env(all, "FRSBA_VIEWER_SPAWN", bool_value(args.spawn_viewer))?;
        if let Some(url) = &args.connect_viewer {
            plan.set_env(all, "FRSBA_VIEWER_CONNECT", url)?;
        }
        // The job.
        let controller = args.controller.episode_controller().name();
        plan.set_env(all, "FRSBA_CONTROLLER", controller)?;
        plan.set_env(all, "FRSBA_TRAJECTORY", &args.trajectory)?;
        if let Some(d) = args.duration_s {
            plan.set_env(all, "FRSBA_DURATION_S", d.to_string())?;
        }
        if let Some(seed) = args.seed {
            plan.set_env(all, "FRSBA_SEED", seed.to_string())?;
        }
        plan.set_env(all, "FRSBA_JSON", self.json)?;
        let clock = match args.clock {
            Clock::Lockstep => "lockstep",
            Clock::Realtime => "realtime",
        };
        plan.set_env(all, "FRSBA_CLOCK", clock)?;
        plan.set_env(all, "FRSBA_PROGRESS", bool_value(self.progress))?;
        // Lockstep chains run fastest on one CPU; real time leaves placement to the scheduler,
        // and the sinks always to it (they yield to the chain instead).
        if args.clock == Clock::Lockstep {
            let cpu = self.lockstep_cpu.to_string();
            let sinks = frsba_pipeline::names::SINKS;
            for name in names.iter().filter(|n| !sinks.contains(&n.as_str())) {
                plan.set_env(Some(name), "FRSBA_CPU", &cpu)?;
            }
        }
        for (process, fault) in &faults {
            plan.set_env(Some(process), "FRSBA_FAULT", fault.to_string())?;
        }
        Ok(())
    }
}

/// The controller of `frsba up`'s tracking run (`--controller`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum UpController {
    /// The Rust controller service: ARC, SMC or PID.
    Rust(ControllerArg),
    /// `python:MODULE`: `python -m MODULE` tracks in the controller's slot.
    Python(String),
}

impl UpController {
    /// The controller the orchestrator's tracking episodes name: a Python controller's say PID,
    /// so they carry the relay-tuned gains (its `[pid]` limits are control.toml's).
    fn episode_controller(&self) -> ControllerKind {
        match self {
            Self::Rust(c) => ControllerKind::from(*c),
            Self::Python(_) => ControllerKind::Pid,
        }
    }
}

/// `--controller`: arc, smc, pid or python:MODULE (a dotted Python module name).
pub(crate) fn parse_up_controller(text: &str) -> Result<UpController, String> {
    if let Some(module) = text.strip_prefix("python:") {
        let identifier = |part: &str| {
            let mut chars = part.chars();
            chars
                .next()
                .is_some_and(|c| c == '_' || c.is_ascii_alphabetic())
                && chars.all(|c| c == '_' || c.is_ascii_alphanumeric())
        };
        if !module.split('.').all(identifier) {
            return Err(format!(
                "python:{module}: not a Python module name (expected python:MODULE with MODULE \
                 dotted identifiers, e.g. python:frsba.examples.pid)"
            ));
        }
        return Ok(UpController::Python(module.to_string()));
    }
    <ControllerArg as clap::ValueEnum>::from_str(text, true)
        .map(UpController::Rust)
        .map_err(|_| format!("{text}: expected arc, smc, pid or python:MODULE"))
}

/// The process that answers the identification episodes beside a Python controller: a copy of
/// the file's controller with `FRSBA_CONTROLLER_EPISODES=identification`.
pub(crate) const IDENT_CONTROLLER: &str = "controller-ident";

/// A Python controller for the controller's slot: the interpreter and the module it runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct PythonController {
    python: PathBuf,
    module: String,
}

impl PythonController {
    /// FRSBA_PYTHON, else the venv tools/setup makes (`target/pyenv/bin/python`, beside the
    /// directory of this binary); an error names the path tried and how to get one.
    fn find(module: &str) -> Result<Self> {
        let (python, from) = match std::env::var_os("FRSBA_PYTHON") {
            Some(p) => (PathBuf::from(p), "FRSBA_PYTHON"),
            None => (
                local::own_bin_dir().join("../pyenv/bin/python"),
                "the venv of tools/setup",
            ),
        };
        Self::at(python, from, module)
    }

    fn at(python: PathBuf, from: &str, module: &str) -> Result<Self> {
        use std::os::unix::fs::PermissionsExt as _;
        let runnable = std::fs::metadata(&python)
            .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0);
        if !runnable {
            bail!(
                "--controller python:{module}: no Python interpreter at {} ({from}): run \
                 tools/setup (it makes the venv target/pyenv with the frsba package) or set \
                 FRSBA_PYTHON to one that has it",
                python.display()
            );
        }
        Ok(Self {
            python,
            module: module.to_string(),
        })
    }

    /// The module can be found by the interpreter (a typo is named before any process starts).
    fn check_module(&self) -> Result<()> {
        let out = std::process::Command::new(&self.python)
            .args(["-c", FIND_MODULE, &self.module])
            .stdin(std::process::Stdio::null())
            .output()
            .with_context(|| format!("cannot run {}", self.python.display()))?;
        if !out.status.success() {
            let why = String::from_utf8_lossy(&out.stderr);
            bail!(
                "--controller python:{}: {} cannot import it: {}",
                self.module,
                self.python.display(),
                why.trim().lines().last().unwrap_or("no reason given")
            );
        }
        Ok(())
    }

    fn program(&self) -> frsba_launch::Program {
        frsba_launch::Program::Exec {
            executable: self.python.display().to_string(),
            args: vec!["-m".into(), self.module.clone()],
        }
    }

    /// What the Python controller reads besides the run's variables: where the `frsba` tool
    /// is (for its trajectories), and stdout unbuffered (its `ready` line reaches the
    /// supervisor at once); the identification controller answers only identification.
    fn environment(&self, plan: &mut frsba_launch::Plan) -> Result<()> {
        let slot = Some(frsba_pipeline::names::CONTROLLER);
        plan.set_env(slot, "FRSBA_BIN_DIR", local::own_bin_dir())?;
        plan.set_env(slot, "PYTHONUNBUFFERED", "1")?;
        plan.set_env(
            Some(IDENT_CONTROLLER),
            "FRSBA_CONTROLLER_EPISODES",
            "identification",
        )?;
        Ok(())
    }
}

/// Exits 1 with the reason on stderr when the module named in argv[1] cannot be found.
const FIND_MODULE: &str = "import importlib.util, sys\n\
m = sys.argv[1]\n\
try:\n    spec = importlib.util.find_spec(m)\n\
except Exception as e:\n    sys.exit(f'{type(e).__name__}: {e}')\n\
sys.exit(0 if spec is not None else f'no module named {m!r}')\n";

/// Put `python` in the controller's slot, and a copy of the Rust controller beside it for the
/// identification episodes (waited for as the controller is: ident starts after both).
fn add_python_controller(plan: &mut frsba_launch::Plan, python: &PythonController) -> Result<()> {
    let slot = frsba_pipeline::names::CONTROLLER;
    if !plan.add_copy(slot, IDENT_CONTROLLER) {
        bail!("the pipeline file has no process `{slot}` (or one called `{IDENT_CONTROLLER}`)");
    }
    if !plan.set_program(slot, python.program()) {
        bail!("the pipeline file has no process `{slot}`");
    }
    Ok(())
}

fn bool_value(b: bool) -> &'static str {
    if b { "true" } else { "false" }
}

/// `runs/<UTC timestamp>/`, e.g. runs/20261212-223005.
pub(crate) fn default_run_dir() -> PathBuf {
    let stamp: String = outputs::timestamp()
        .chars()
        .filter(|c| c.is_ascii_digit() || *c == 'T')
        .map(|c| if c == 'T' { '-' } else { c })
        .collect();
    PathBuf::from("runs").join(stamp)
}

/// What the run's recording segments hold: printed, and added to the run JSON as `recording`.
pub(crate) fn report_recording(out: &Path, json_path: &Path) -> Result<()> {
    let coverage = frsba_record::replay::coverage(out)?;
    if coverage.segments.is_empty() {
        bail!("no recording.mcap in {}", out.display());
    }
    for w in &coverage.warnings {
        eprintln!("frsba up: {w}");
    }
    for s in &coverage.segments {
        eprintln!(
            "frsba up: recording {}: {} messages{}{}",
            s.file,
            s.messages,
            s.lost
                .map(|l| format!(", {l} lost"))
                .unwrap_or_else(|| ", recorder did not finish it".into()),
            if s.truncated { " (truncated)" } else { "" }
        );
    }
    for g in &coverage.gaps {
        eprintln!(
            "frsba up: recording gap: episode {} samples {}..={} ({} samples) are in no segment",
            g.episode, g.from_seq, g.to_seq, g.samples
        );
    }
    if json_path.is_file() {
        add_to_json_file(json_path, "recording", serde_json::to_value(&coverage)?)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser as _;
    use std::ffi::OsString;

    fn up_args(args: &[&str]) -> UpArgs {
        match Cli::try_parse_from(["frsba", "up"].iter().chain(args))
            .unwrap()
            .command
        {
            Command::Up(a) => a,
            other => panic!("{other:?}"),
        }
    }

    /// The repository's pipeline file, planned and given the run's environment.
    fn planned(args: &UpArgs, run: &RunEnv) -> Result<frsba_launch::Plan> {
        let loaded = frsba_launch::load(&default_compose_file())?;
        let mut plan = loaded.plan(&Default::default())?;
        run.apply(args, &mut plan)?;
        Ok(plan)
    }

    /// A process's environment changes: `Some` set, `None` removed.
    type Env = std::collections::BTreeMap<String, Option<OsString>>;

    fn env_of<'p>(plan: &'p frsba_launch::Plan, process: &str) -> &'p Env {
        &plan
            .processes()
            .iter()
            .find(|p| p.name == process)
            .unwrap()
            .environment
    }

    fn value<'e>(env: &'e Env, key: &str) -> Option<&'e std::ffi::OsStr> {
        env.get(key).and_then(|v| v.as_deref())
    }

    const CHAIN: [&str; 5] = ["plant-sim", "sensor", "valve-driver", "controller", "ident"];

    #[test]
    fn the_run_reaches_the_programs_as_typed_values() {
        let odd = "/tmp/a run/it's \"quoted\" $(x) *";
        let args = up_args(&[
            "--controller",
            "smc",
            "--trajectory",
            "T1",
            "--duration-s",
            "2.5",
            "--seed",
            "7",
            "--plant",
            odd,
            "--connect-viewer",
            "--fault",
            "sensor=kill@100",
        ]);
        let out = PathBuf::from(odd);
        let json = out.join("run.json");
        let run = RunEnv {
            domain: "frsba_up_1",
            out: &out,
            json: &json,
            progress: false,
            lockstep_cpu: 3,
        };
        let plan = planned(&args, &run).unwrap();
        for spec in plan.processes() {
            let env = &spec.environment;
            let name = spec.name.as_str();
            // No words for a shell: the programs run bare, the values are whole.
            match &spec.program {
                frsba_launch::Program::Exec { args, .. } => assert!(args.is_empty(), "{name}"),
                other => panic!("{name}: {other:?}"),
            }
            assert_eq!(value(env, "FRSBA_PLANT"), Some(odd.as_ref()), "{name}");
            assert_eq!(value(env, "FRSBA_OUT"), Some(odd.as_ref()), "{name}");
            assert_eq!(value(env, "FRSBA_DOMAIN"), Some("frsba_up_1".as_ref()));
            assert_eq!(value(env, "FRSBA_CONTROLLER"), Some("smc".as_ref()));
            assert_eq!(value(env, "FRSBA_TRAJECTORY"), Some("T1".as_ref()));
            assert_eq!(value(env, "FRSBA_DURATION_S"), Some("2.5".as_ref()));
            assert_eq!(value(env, "FRSBA_SEED"), Some("7".as_ref()));
            assert_eq!(value(env, "FRSBA_JSON"), Some(json.as_os_str()));
            assert_eq!(value(env, "FRSBA_CLOCK"), Some("lockstep".as_ref()));
            assert_eq!(value(env, "FRSBA_PROGRESS"), Some("false".as_ref()));
            assert_eq!(value(env, "FRSBA_VIEWER_SPAWN"), Some("false".as_ref()));
            assert_eq!(
                value(env, "FRSBA_VIEWER_CONNECT"),
                Some("rerun+http://127.0.0.1:9876/proxy".as_ref())
            );
            // The lockstep CPU for the chain and the job, never for a sink.
            let cpu = CHAIN.contains(&name).then_some("3".as_ref());
            assert_eq!(value(env, "FRSBA_CPU"), cpu, "{name}");
            // The fault for its process only; removed (not just unset) for the others.
            let fault = (name == "sensor").then_some("kill@100".as_ref());
            assert_eq!(value(env, "FRSBA_FAULT"), fault, "{name}");
            assert!(env.contains_key("FRSBA_FAULT"), "{name}");
        }
        assert_eq!(plan.names().len(), 7);
    }

    #[test]
    fn what_a_run_does_not_set_is_removed() {
        let out = PathBuf::from("/tmp/o");
        let json = out.join("run.json");
        let run = RunEnv {
            domain: "d",
            out: &out,
            json: &json,
            progress: true,
            lockstep_cpu: 0,
        };
        let plan = planned(&up_args(&["--clock", "realtime", "--spawn-viewer"]), &run).unwrap();
        for spec in plan.processes() {
            let env = &spec.environment;
            for key in PROGRAM_VARIABLES {
                assert!(env.contains_key(key), "{}: {key}", spec.name);
            }
            for key in [
                "FRSBA_PLANT",
                "FRSBA_RIG",
                "FRSBA_MODEL",
                "FRSBA_CPU",
                "FRSBA_FAULT",
                "FRSBA_DURATION_S",
                "FRSBA_SEED",
                "FRSBA_VIEWER_CONNECT",
            ] {
                assert_eq!(env[key], None, "{}: {key}", spec.name);
            }
            assert_eq!(value(env, "FRSBA_CLOCK"), Some("realtime".as_ref()));
            assert_eq!(value(env, "FRSBA_PROGRESS"), Some("true".as_ref()));
            assert_eq!(value(env, "FRSBA_VIEWER_SPAWN"), Some("true".as_ref()));
        }
        // The file's default run directory of the sinks gives way to the run's.
        assert_eq!(
            value(env_of(&plan, "recorder"), "FRSBA_OUT"),
            Some("/tmp/o".as_ref())
        );
    }

    #[test]
    fn a_fault_must_name_one_known_process_once() {
        let out = PathBuf::from("/tmp/o");
        let json = out.join("run.json");
        let run = RunEnv {
            domain: "d",
            out: &out,
            json: &json,
            progress: false,
            lockstep_cpu: 0,
        };
        let error = |args: &[&str]| format!("{:#}", planned(&up_args(args), &run).unwrap_err());
        assert_eq!(
            error(&["--fault", "sensr=kill@5"]),
            "--fault sensr=kill@5: no process `sensr` (known: plant-sim, recorder, sensor, \
             valve-driver, controller, viewer, ident)"
        );
        assert!(error(&["--fault", "sensor"]).contains("expected PROCESS=FAULT"));
        assert!(error(&["--fault", "sensor=boom"]).starts_with("--fault boom: expected"));
        assert!(
            error(&["--fault", "sensor=kill@5", "--fault", "sensor=exit@9"])
                .contains("`sensor` already has a fault")
        );
        // Two processes, one fault each.
        let plan = planned(
            &up_args(&["--fault", "viewer=exit-at-start", "--fault", "ident=stop@3"]),
            &run,
        )
        .unwrap();
        assert_eq!(
            value(env_of(&plan, "viewer"), "FRSBA_FAULT"),
            Some("exit-at-start".as_ref())
        );
        assert_eq!(
            value(env_of(&plan, "ident"), "FRSBA_FAULT"),
            Some("stop@3".as_ref())
        );
    }
    /// `--controller python:MODULE` puts `python -m MODULE` in the controller's slot and a copy
    /// of the Rust controller, answering identification only, beside it; ident waits for both;
    /// the episodes name PID; the Python process learns where `frsba` is; a bad module name or
    /// a missing interpreter is named before anything runs.
    #[test]
    fn a_python_controller_takes_the_controllers_slot_beside_an_identification_one() {
        let args = up_args(&["--controller", "python:frsba.examples.pid"]);
        assert_eq!(
            args.controller,
            UpController::Python("frsba.examples.pid".into())
        );
        let out = PathBuf::from("/tmp/o");
        let json = out.join("run.json");
        let run = RunEnv {
            domain: "d",
            out: &out,
            json: &json,
            progress: false,
            lockstep_cpu: 1,
        };
        let python = PythonController {
            python: "/venv/bin/python".into(),
            module: "frsba.examples.pid".into(),
        };
        let loaded = frsba_launch::load(&default_compose_file()).unwrap();
        let mut plan = loaded.plan(&Default::default()).unwrap();
        // As `up` does it: the slot first, then the run's values, then the Python ones.
        add_python_controller(&mut plan, &python).unwrap();
        run.apply(&args, &mut plan).unwrap();
        python.environment(&mut plan).unwrap();
        let names = plan.names();
        let at = |n: &str| names.iter().position(|x| *x == n).unwrap();
        assert_eq!(at(IDENT_CONTROLLER), at("controller") + 1);
        let spec = |n: &str| &plan.processes()[at(n)];
        assert_eq!(
            spec("controller").program,
            frsba_launch::Program::Exec {
                executable: "/venv/bin/python".into(),
                args: vec!["-m".into(), "frsba.examples.pid".into()],
            }
        );
        match &spec(IDENT_CONTROLLER).program {
            frsba_launch::Program::Exec { executable, args } => {
                assert!(executable.ends_with("/frsba-controller"), "{executable}");
                assert!(args.is_empty());
            }
            other => panic!("{other:?}"),
        }
        // ident starts once both controllers said `ready`.
        let ident_deps: Vec<usize> = spec("ident").depends_on.iter().map(|d| d.0).collect();
        assert!(ident_deps.contains(&at("controller")), "{ident_deps:?}");
        assert!(ident_deps.contains(&at(IDENT_CONTROLLER)), "{ident_deps:?}");
        for p in plan.processes() {
            let env = &p.environment;
            assert_eq!(
                value(env, "FRSBA_CONTROLLER"),
                Some("pid".as_ref()),
                "{}",
                p.name
            );
            let episodes = (p.name == IDENT_CONTROLLER).then_some("identification".as_ref());
            assert_eq!(
                value(env, "FRSBA_CONTROLLER_EPISODES"),
                episodes,
                "{}",
                p.name
            );
            let bin_dir = value(env, "FRSBA_BIN_DIR");
            assert_eq!(bin_dir.is_some(), p.name == "controller", "{}", p.name);
        }
        // Both controllers are on the lockstep chain's CPU.
        for n in ["controller", IDENT_CONTROLLER] {
            assert_eq!(value(&spec(n).environment, "FRSBA_CPU"), Some("1".as_ref()));
        }
        assert_eq!(
            value(&spec("controller").environment, "PYTHONUNBUFFERED"),
            Some("1".as_ref())
        );
        // A fault for the Python controller would not happen: refused by name.
        let e = planned(
            &up_args(&["--controller", "python:m", "--fault", "controller=kill@5"]),
            &run,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("--fault controller=kill@5: the controller's slot runs python:m"),
            "{e}"
        );
        // A Rust controller's run has neither the copy nor the Python variables.
        let plan = planned(&up_args(&["--controller", "pid"]), &run).unwrap();
        assert!(!plan.names().contains(&IDENT_CONTROLLER));
        assert_eq!(
            value(env_of(&plan, "controller"), "FRSBA_CONTROLLER_EPISODES"),
            None
        );
    }

    #[test]
    fn a_bad_python_controller_is_named() {
        assert_eq!(
            parse_up_controller("ARC"),
            Ok(UpController::Rust(ControllerArg::Arc))
        );
        for bad in [
            "python:",
            "python:1pid",
            "python:a..b",
            "python:a-b",
            "python:a.b ",
        ] {
            let e = parse_up_controller(bad).unwrap_err();
            assert!(e.contains("not a Python module name"), "{bad}: {e}");
        }
        assert_eq!(
            parse_up_controller("lqr").unwrap_err(),
            "lqr: expected arc, smc, pid or python:MODULE"
        );
        let e = Cli::try_parse_from(["frsba", "up", "--controller", "python:x-y"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("python:x-y: not a Python module name"), "{e}");
        let e = PythonController::at("/nonexistent/python".into(), "FRSBA_PYTHON", "m")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with(
                "--controller python:m: no Python interpreter at /nonexistent/python \
                 (FRSBA_PYTHON): run tools/setup"
            ),
            "{e}"
        );
        // An interpreter that cannot find the module says so.
        if let Ok(python) = PythonController::at("/usr/bin/python3".into(), "test", "no_such_mod") {
            let e = python.check_module().unwrap_err().to_string();
            assert!(e.contains("no module named 'no_such_mod'"), "{e}");
        }
    }
}
