//! `frsba study`: the paper's whole study, with progress on a terminal.

use anyhow::{Result, bail};
use frsba_pipeline::local;
use frsba_study::StudyError;
use frsba_study::report::{self, StudyJson};
use frsba_study::runner::{InProcess, Runner, RunnerFactory};
use frsba_study::study::{Prelude, Progress, default_threads, run_seeds};
use frsba_study::{identification, outputs};
use std::io::IsTerminal as _;
use std::time::Instant;

use crate::cli::*;
use crate::output::*;

/// A run's progress on one terminal line (the caller checks it is a terminal).
pub(crate) fn tty_progress() -> frsba_orchestrator::orchestrator::ProgressFn {
    frsba_orchestrator::orchestrator::ProgressFn(Box::new(|what, done_s, total_s, elapsed_s| {
        eprint!(
            "\r{}   ",
            frsba_study::progress::line(what, done_s, total_s, elapsed_s)
        );
        if done_s >= total_s {
            eprintln!();
        }
    }))
}

/// Seeds done, on a terminal only: pipes and CI stay quiet.
pub(crate) struct TtyProgress {
    pub(crate) started: Instant,
    /// Simulated seconds per seed (Data 1, Data 2 with their precharges, 3 controllers × the
    /// trajectories; the relay, which ends when it has its result, is not counted).
    pub(crate) per_seed_s: f64,
}

impl Progress for TtyProgress {
    fn seed_done(&self, done: usize, total: usize) {
        let line = frsba_study::progress::line(
            &format!("study: seed {done}/{total}"),
            done as f64 * self.per_seed_s,
            total as f64 * self.per_seed_s,
            self.started.elapsed().as_secs_f64(),
        );
        eprint!("\r{line}   ");
        if done == total {
            eprintln!();
        }
    }
}

pub(crate) fn study(args: &StudyArgs) -> Result<()> {
    let configs = args.config.load()?;
    let seeds = args.seeds.unwrap_or(configs.study.comparison.seeds);
    let study_cfg = &configs.study;
    let tracking_s: f64 = study_cfg
        .comparison
        .trajectories
        .iter()
        .filter_map(|n| configs.trajectories.get(n))
        .map(frsba_signal::Trajectory::duration_s)
        .sum();
    let tty = TtyProgress {
        started: Instant::now(),
        per_seed_s: study_cfg.data1.duration_s
            + study_cfg.data2.duration_s
            + 2.0 * identification::PRECHARGE_S
            + 3.0 * tracking_s,
    };
    let quiet = frsba_study::study::Quiet;
    let progress: &dyn Progress = if std::io::stderr().is_terminal() {
        &tty
    } else {
        &quiet
    };
    let created = outputs::timestamp();
    if args.clock == Clock::Realtime && args.transport == Transport::InProcess {
        bail!("--clock realtime needs --transport ipc (in-process runs are lockstep)");
    }
    let spec = frsba_orchestrator::runner::IpcRunnerSpec {
        bin_dir: local::own_bin_dir(),
        config_dir: args.config.dir(),
        plant: args.config.plant.clone(),
        sample_hz: configs.study.timing.sample_hz,
        realtime: args.clock == Clock::Realtime,
    };
    let in_process = |_: usize| -> Result<Box<dyn Runner>, StudyError> {
        Ok(Box::new(InProcess::new(configs.plant.clone())))
    };
    let over_ipc = |t: usize| spec.start(t);
    let make_runner: &RunnerFactory = match args.transport {
        Transport::InProcess => &in_process,
        Transport::Ipc => &over_ipc,
    };
    let started = Instant::now();
    // What the actuator can reach is said before anything runs; an unreachable trajectory is
    // skipped, not run into the valve driver's limit.
    let prelude = Prelude::measure(&configs, make_runner(0)?.as_mut())?;
    print!("{}", report::reach_text(&prelude.reach));
    print!("{}", report::placement_text(&prelude.placement));
    let mut result = run_seeds(
        &configs,
        prelude,
        seeds,
        default_threads(),
        &created,
        progress,
        make_runner,
    )?;
    result.wall_s = started.elapsed().as_secs_f64();
    print!("{}", report::failures_text(&result));
    if result.seeds.is_empty() {
        bail!(
            "every one of the {} seeds failed (listed above): no model to compare the \
             controllers with",
            result.seeds_run()
        );
    }
    println!("{}", report::table_i(&result));
    println!("{}", report::table_iii(&result, &configs));
    println!("{}", report::table_iv(&result));
    print!("{}", report::claims_text(&result));
    println!(
        "study: {} of {} seeds succeeded, in {:.1} s wall",
        result.seeds.len(),
        result.seeds_run(),
        result.wall_s
    );
    let json = StudyJson::new(&result)?;
    if let Some(dir) = &args.out {
        outputs::write_study(dir, &result, &json)?;
        println!("study: wrote {}", dir.display());
    }
    if let Some(path) = &args.json {
        write_json_file(path, &json)?;
    }
    Ok(())
}
