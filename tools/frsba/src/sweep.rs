//! `frsba sweep`: the study on a family of actuators (docs/sweep.md).

use anyhow::Result;
use frsba_study::outputs;
use frsba_study::study::{Quiet, default_threads};
use frsba_study::sweep::{self, FamilyRange, SweepOptions, SweepProgress};
use std::io::IsTerminal as _;
use std::time::Instant;

use crate::cli::SweepArgs;
use crate::output::write_json_file;

/// Plants done, on a terminal only.
struct TtyProgress {
    started: Instant,
}

impl SweepProgress for TtyProgress {
    fn plant_done(&self, done: usize, total: usize) {
        eprint!(
            "\r{}   ",
            frsba_study::progress::line(
                &format!("sweep: plant {done}/{total}"),
                done as f64,
                total as f64,
                self.started.elapsed().as_secs_f64(),
            )
        );
        if done == total {
            eprintln!();
        }
    }
}

pub(crate) fn sweep(args: &SweepArgs) -> Result<()> {
    let configs = args.config.load()?;
    let options = SweepOptions {
        plants: args.plants,
        seed: args.seed,
        seeds: args.seeds,
        threads: default_threads(),
        range: FamilyRange::default(),
    };
    // The files first: a plant can be rerun even if the sweep is stopped.
    if let Some(dir) = &args.out {
        let drawn = sweep::draw(&configs.plant, &options)?;
        sweep::write_plant_files(dir, &drawn, &options, &configs.plant_path)?;
        println!(
            "sweep: wrote {} plant files into {}",
            drawn.len(),
            dir.display()
        );
    }
    let tty = TtyProgress {
        started: Instant::now(),
    };
    let progress: &dyn SweepProgress = if std::io::stderr().is_terminal() {
        &tty
    } else {
        &Quiet
    };
    let report = sweep::run_sweep(
        &configs,
        &options,
        args.out.as_deref(),
        &outputs::timestamp(),
        progress,
    )?;
    print!("{}", sweep::sweep_text(&report));
    println!(
        "sweep: {} plants × {} seeds in {:.1} s wall",
        report.plants.len(),
        options.seeds,
        report.wall_s
    );
    if let Some(path) = &args.json {
        write_json_file(path, &report)?;
        println!("sweep: wrote {}", path.display());
    }
    Ok(())
}
