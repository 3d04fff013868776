//! Prints the phase-search results (RPF with zero, Schroeder and searched phases) for a few seeds
//! and the cost of the two hot-path calls, `Trajectory::sample` and `IndexAccumulator::push`.
//!
//! `cargo run --release -p frsba-signal --example signal_report [config/trajectories.toml]`
//!
//! Timings are informative only (no test asserts a runtime).

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use frsba_signal::{IndexAccumulator, IndexSample, Multisine, MultisineSpec, TrajectorySet};

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    for band_hi in [1.0, 0.5] {
        // 11 and 12 are the Data 1 / Data 2 seeds of config/study.toml at the time of writing.
        for seed in [0, 1, 11, 12] {
            let spec = MultisineSpec {
                f0_hz: 0.05,
                band_hz: [0.0, band_hi],
                min: 20.0,
                max: 90.0,
                sample_hz: 200.0,
                clip_alpha: 0.9,
                iterations: 300,
                restarts: 4,
                seed,
            };
            let started = Instant::now();
            let m = Multisine::design(&spec)?;
            println!(
                "band [0, {band_hi}] Hz  N = {:2}  seed {seed}: RPF zero {:.4}  Schroeder {:.4}  searched {:.4}  ({:.0} ms)",
                m.line_count(),
                m.rpf_zero_phase(),
                m.rpf_schroeder(),
                m.rpf(),
                started.elapsed().as_secs_f64() * 1e3
            );
        }
    }

    let path = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("config/trajectories.toml"), PathBuf::from);
    let set = TrajectorySet::load(&path)?;
    let calls = 2_000_000;
    for trajectory in set.iter() {
        let started = Instant::now();
        let mut acc = 0.0;
        for k in 0..calls {
            let s = trajectory.sample(black_box(k as f64 * 5e-6));
            acc += s.angle_deg + s.jerk_dps3;
        }
        black_box(acc);
        println!(
            "{} ({}): sample {:.1} ns/call",
            trajectory.name(),
            trajectory.kind(),
            started.elapsed().as_secs_f64() * 1e9 / calls as f64
        );
        if let Some(m) = trajectory.multisine() {
            println!("    multisine N = {}, RPF {:.4}", m.line_count(), m.rpf());
        }
    }
    let mut indexes = IndexAccumulator::new(1.0);
    let started = Instant::now();
    for k in 0..calls {
        indexes.push(black_box(&IndexSample {
            time_s: k as f64 * 0.005,
            error_deg: (k % 7) as f64 * 0.1,
            duty: [(k % 5) as f64 * 0.2, 0.0],
            quasi_steady: k % 3 == 0,
        }));
    }
    black_box(indexes.finish());
    println!(
        "IndexAccumulator::push {:.1} ns/call",
        started.elapsed().as_secs_f64() * 1e9 / calls as f64
    );
    Ok(())
}
