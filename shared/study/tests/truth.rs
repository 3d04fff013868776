//! Nothing from the truth: identification and control see the plant only through the runner
//! (the hardware), never through the configuration set's plant. The configuration the
//! identification and the controllers get has every section of the plant poisoned — NaN
//! numbers, effects switched the other way, another noise seed — while only the runner holds
//! the real plant; the valve bench, the identification, the relay and tracking runs must come
//! out bit for bit as with the real configuration.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::path::Path;

use frsba_plant::PlantConfig;
use frsba_study::ConfigSet;
use frsba_study::claims::ControllerKind;
use frsba_study::identification::{identify_plant_with, valve_bench};
use frsba_study::runner::{InProcess, Runner};

fn configs() -> ConfigSet {
    ConfigSet::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config"),
        None,
    )
    .unwrap()
}

/// The plant with every number NaN, every switch flipped and another seed.
fn poisoned(real: &PlantConfig) -> PlantConfig {
    let nan = f64::NAN;
    let mut p = real.clone();
    let a = &mut p.actuator;
    (a.a0, a.a1, a.b0) = (nan, nan, nan);
    a.stiffening.enabled = !a.stiffening.enabled;
    (a.stiffening.cs, a.stiffening.theta_c_deg) = (nan, nan);
    a.hysteresis.enabled = !a.hysteresis.enabled;
    (a.hysteresis.theta_h_deg, a.hysteresis.theta_w_deg) = (nan, nan);
    a.viscoelastic.enabled = !a.viscoelastic.enabled;
    (a.viscoelastic.beta, a.viscoelastic.tau_s) = (nan, nan);
    let ch = &mut p.chamber;
    (ch.volume_ml, ch.temperature_k) = (nan, nan);
    ch.volume_growth.enabled = !ch.volume_growth.enabled;
    ch.volume_growth.cv = nan;
    let v = &mut p.valves;
    (
        v.charge_cf_av_m2,
        v.exhaust_cf_av_m2,
        v.t_open_s,
        v.t_close_s,
    ) = (nan, nan, nan, nan);
    let s = &mut p.supply;
    (s.pressure_kpa, s.ripple_kpa, s.ripple_hz) = (nan, nan, nan);
    p.sensors.inclinometer.noise_deg = nan;
    p.sensors.chamber_pressure.noise_kpa = nan;
    p.sensors.supply_pressure.noise_kpa = nan;
    p.noise.enabled = !p.noise.enabled;
    p.noise.seed = real.noise.seed.wrapping_add(977);
    p.integrator.max_step_s = nan;
    p.integrator.min_segment_s = nan;
    p
}

fn bits(x: &[f64]) -> Vec<u64> {
    x.iter().map(|v| v.to_bits()).collect()
}

/// What one pass produces, with every float as bits.
#[derive(Debug, PartialEq)]
struct Pass {
    bench: Vec<u64>,
    /// The staircase's static map and the excitation's placed ranges.
    placement: Vec<u64>,
    model_file: String,
    model: Vec<u64>,
    relay: Vec<u64>,
    runs: Vec<Vec<u64>>,
}

fn pass(configs: &ConfigSet, hardware: &PlantConfig) -> Pass {
    let seed = 5;
    let mut runner = InProcess::new(hardware.clone());
    let bench = valve_bench(&mut runner, configs, seed).unwrap();
    let (reach, placement) =
        frsba_study::placement::measure(&mut runner, configs, seed, &bench).unwrap();
    let id = identify_plant_with(&mut runner, configs, seed, &bench, &placement, "test").unwrap();
    let tuning = runner.relay(configs, seed).unwrap();
    let t3 = configs.trajectories.get("T3").unwrap();
    let runs = ControllerKind::ALL
        .iter()
        .map(|&kind| {
            let run = runner
                .track(kind, configs, seed, &id.model, &tuning, t3, 4.0)
                .unwrap();
            run.log
                .iter()
                .flat_map(|r| [r.angle_deg, r.pressure_kpa, r.duty_charge, r.duty_exhaust])
                .map(f64::to_bits)
                .collect()
        })
        .collect();
    let mut bench_numbers: Vec<f64> = bench
        .curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.1))
        .collect();
    let p = &bench.pneumatic;
    bench_numbers.extend([
        p.charge.nominal,
        p.charge.min,
        p.exhaust.nominal,
        p.exhaust.max,
    ]);
    let m = &id.model;
    let mut model: Vec<f64> = [m.gamma_nominal, m.gamma_min, m.gamma_max].concat();
    model.extend([
        m.udz,
        m.u_min,
        m.u_sat,
        m.charge_kappa_kpa_m2_kg,
        m.exhaust_kappa_kpa_m2_kg,
    ]);
    let mut placed: Vec<f64> = reach
        .map
        .points
        .iter()
        .flat_map(|p| [p.pressure_kpa, p.angle_deg])
        .collect();
    placed.extend(placement.data1_kpa);
    placed.extend(placement.data2_kpa);
    Pass {
        bench: bits(&bench_numbers),
        placement: bits(&placed),
        model_file: toml::to_string(&id.model_file).unwrap(),
        model: bits(&model),
        relay: bits(&[tuning.result.ku, tuning.result.tu_s]),
        runs,
    }
}

#[test]
fn identification_and_control_read_nothing_of_the_plants_configuration() {
    let real = configs();
    let mut blind = real.clone();
    blind.plant = poisoned(&real.plant);
    // The poison is lethal: a rig built from it cannot even start.
    assert!(
        InProcess::new(blind.plant.clone())
            .relay(&blind, 1)
            .is_err()
    );
    let a = pass(&real, &real.plant);
    let b = pass(&blind, &real.plant);
    assert_eq!(a.bench, b.bench, "valve bench");
    assert_eq!(
        a.placement, b.placement,
        "static map and excitation placement"
    );
    assert_eq!(a.model_file, b.model_file, "model file");
    assert_eq!(a.model, b.model, "controller model");
    assert_eq!(a.relay, b.relay, "relay");
    assert_eq!(a.runs, b.runs, "tracking");
}
