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
    let quote = |p: &Path| format!("'{}'", p.display().to_string().replace('\'', "'\\''"));
    let mut job = format!(
        "--controller {} --trajectory {}",
        ControllerKind::from(args.controller).name(),
        args.trajectory
    );
    if let Some(d) = args.duration_s {
        job.push_str(&format!(" --duration-s {d}"));
    }
    if let Some(s) = args.seed {
        job.push_str(&format!(" --seed {s}"));
    }
    let out = args.out.clone().unwrap_or_else(default_run_dir);
    frsba_config::private::create_dir_all(&out)
        .with_context(|| format!("--out {}", out.display()))?;
    let json_path = args.json.clone().unwrap_or_else(|| out.join("run.json"));
    // Progress lines only when someone watches: pipes and CI stay quiet.
    if std::io::stdout().is_terminal() {
        job.push_str(" --progress");
    }
    job.push_str(&format!(" --out {}", quote(&out)));
    job.push_str(&format!(" --json {}", quote(&json_path)));
    // Lockstep chains run fastest on one CPU; real time leaves placement to the scheduler.
    let mut service_args = match args.clock {
        Clock::Lockstep => {
            job.push_str(" --clock lockstep");
            format!("--cpu {}", local::lockstep_cpu())
        }
        Clock::Realtime => {
            job.push_str(" --clock realtime");
            String::new()
        }
    };
    let mut sink_args = String::new();
    if let Some(p) = &args.config.plant {
        service_args.push_str(&format!(" --plant {}", quote(p)));
        sink_args.push_str(&format!("--plant {}", quote(p)));
    }
    let service_args = service_args.trim().to_string();
    let mut vars = Vars::new();
    vars.insert(
        "FRSBA_BIN_DIR".into(),
        local::own_bin_dir().display().to_string(),
    );
    vars.insert(
        "FRSBA_CONFIG".into(),
        args.config.dir().display().to_string(),
    );
    vars.insert("FRSBA_DOMAIN".into(), domain.clone());
    vars.insert("FRSBA_SERVICE_ARGS".into(), service_args);
    vars.insert("FRSBA_JOB_ARGS".into(), job);
    vars.insert("FRSBA_OUT".into(), out.display().to_string());
    vars.insert("FRSBA_SINK_ARGS".into(), sink_args);
    let mut viewer_args = Vec::new();
    if args.spawn_viewer {
        viewer_args.push("--spawn".to_string());
    }
    if let Some(url) = &args.connect_viewer {
        viewer_args.push(format!("--connect {}", quote(Path::new(url))));
    }
    vars.insert("FRSBA_VIEWER_ARGS".into(), viewer_args.join(" "));
    let mut plan = loaded.plan(&vars)?;
    for spec in &args.fault {
        let (process, fault) = spec
            .split_once('=')
            .with_context(|| format!("--fault {spec}: expected PROCESS=FAULT"))?;
        let fault: frsba_wire::fault::Fault = fault.parse()?;
        plan.append_args(process, &["--fault".into(), fault.to_string()])
            .map_err(|e| anyhow::anyhow!("--fault {spec}: {e}"))?;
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
