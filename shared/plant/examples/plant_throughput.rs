//! Wall time of the simulated hardware (PWM + plant + sensors) per simulated second.
//!
//! `cargo run --release -p frsba-plant --example plant_throughput [max_step_s]`
//!
//! Runs a 20 s pressure sweep many times and prints ns per simulated second and the
//! real-time factor. Not a test: wall time depends on the machine and its load.

use std::time::Instant;

use frsba_plant::{Plant, PlantConfig, SensorModel};
use frsba_valve::PwmGenerator;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut config = PlantConfig::default();
    if let Some(arg) = std::env::args().nth(1) {
        config.integrator.max_step_s = arg.parse()?;
    }
    let runs = 200;
    let samples = 4000u64; // 20 s at 200 Hz
    let mut checksum = 0.0;
    let mut best_ns = f64::INFINITY;
    let mut total_ns = 0.0;
    for _ in 0..runs {
        let mut plant = Plant::new(&config)?;
        let mut sensors = SensorModel::new(
            &config.sensors,
            &frsba_sensor::SensorSheet::default(),
            &config.noise,
        )?;
        let mut pwm = PwmGenerator::new(60.0, 200.0)?;
        let start = Instant::now();
        for k in 0..samples {
            // A deterministic duty law that charges and exhausts over 0–120 kPa.
            let t = k as f64 / 200.0;
            let target = 60.0 - 55.0 * (2.0 * std::f64::consts::PI * 0.4 * t).cos();
            let u = 0.03 * (target - plant.state().pressure_kpa);
            let duty = if u > 0.0 { [u, 0.0] } else { [0.0, -u] };
            let truth = plant.advance(&pwm.window(k, duty));
            let raw = sensors.sample(&truth);
            checksum += f64::from(raw.angle_counts);
        }
        let ns = start.elapsed().as_nanos() as f64;
        best_ns = best_ns.min(ns);
        total_ns += ns;
    }
    let sim_s = samples as f64 / 200.0;
    println!(
        "max_step_s = {}: 20 s simulated in {:.3} ms (best of {runs}), mean {:.3} ms; \
         {:.0} ns per simulated second; {:.0}x real time (checksum {checksum})",
        config.integrator.max_step_s,
        best_ns / 1e6,
        total_ns / f64::from(runs) / 1e6,
        best_ns / sim_s,
        sim_s * 1e9 / best_ns,
    );
    Ok(())
}
