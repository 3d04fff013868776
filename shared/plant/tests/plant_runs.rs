//! Whole-run tests of the plant: integration accuracy against an independent fine reference,
//! determinism, and conservation laws.

#![allow(clippy::unwrap_used)]

use frsba_physics::{PA_PA, R_AIR, SP};
use frsba_plant::model::{ANGLE, MASS_CHARGE, MASS_EXHAUST, PRESSURE, StateVector, TruthModel};
use frsba_plant::{Plant, PlantConfig, RawReadings, SensorModel, TruthState};
use frsba_valve::{CoilSchedule, PwmGenerator};

const SAMPLE_HZ: f64 = 200.0;
const CARRIER_HZ: f64 = 60.0;
const N_SAMPLES: u64 = 4000; // 20 s

/// Deterministic uniform numbers in [0, 1) (SplitMix64).
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A 20 s duty sequence that sweeps the chamber over 0–120 kPa, alternating charging and
/// exhausting with a duty that changes every sample, sometimes opening both valves. It is
/// designed once by a proportional pressure loop on a planning plant and then replayed open
/// loop, so the plant under test and the reference see exactly the same coil schedules.
fn excitation() -> Vec<CoilSchedule> {
    let config = PlantConfig::default();
    let mut plant = Plant::new(&config).unwrap();
    let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
    let mut rng = SplitMix(2020);
    let mut schedules = Vec::with_capacity(N_SAMPLES as usize);
    for k in 0..N_SAMPLES {
        let t = k as f64 / SAMPLE_HZ;
        let w = 2.0 * std::f64::consts::PI;
        let target = 62.0 - 60.0 * (w * 0.3 * t).cos() + 10.0 * (w * 1.7 * t).sin();
        let u = 0.03 * (target - plant.state().pressure_kpa) + 0.7 * (rng.next() - 0.5);
        let mut duty = if u > 0.0 { [u, 0.0] } else { [0.0, -u] };
        if rng.next() < 0.1 {
            let other = usize::from(u > 0.0);
            duty[other] = rng.next();
        }
        let schedule = pwm.window(k, duty);
        plant.advance(&schedule);
        schedules.push(schedule);
    }
    schedules
}

/// Valve open intervals from the coil edges, by interval algebra (independent of the
/// plant's state machine): a coil on over [a, b) opens the valve over [a + t_open,
/// b + t_close) if a + t_open ≤ b; a coil coming on before the previous close keeps the valve
/// open until its own b + t_close.
fn open_intervals(
    schedules: &[CoilSchedule],
    valve: usize,
    t_open: f64,
    t_close: f64,
) -> Vec<(f64, f64)> {
    let mut coil_on = Vec::new();
    let mut on_since: Option<f64> = None;
    for s in schedules {
        for e in s.valve_edges(valve) {
            match (e.on, on_since) {
                (true, None) => on_since = Some(e.time_s),
                (false, Some(a)) => {
                    coil_on.push((a, e.time_s));
                    on_since = None;
                }
                _ => panic!("edges must alternate"),
            }
        }
    }
    if let Some(a) = on_since {
        coil_on.push((a, f64::INFINITY));
    }
    let mut open: Vec<(f64, f64)> = Vec::new();
    for (a, b) in coil_on {
        if let Some(last) = open.last_mut()
            && a < last.1
        {
            last.1 = b + t_close;
            continue;
        }
        if a + t_open <= b {
            open.push((a + t_open, b + t_close));
        }
    }
    open
}

/// Fixed-step RK4 at ≤ `step_s` with steps aligned to every coil edge, every valve
/// transition and every sample instant; returns the state at each sample end.
fn reference(config: &PlantConfig, schedules: &[CoilSchedule], step_s: f64) -> Vec<StateVector> {
    let model = TruthModel::new(config);
    let (t_open, t_close) = (config.valves.t_open_s, config.valves.t_close_s);
    let intervals = [
        open_intervals(schedules, 0, t_open, t_close),
        open_intervals(schedules, 1, t_open, t_close),
    ];
    let mut breaks: Vec<f64> = schedules.iter().map(|s| s.t_end_s).collect();
    for s in schedules {
        for v in 0..2 {
            breaks.extend(s.valve_edges(v).iter().map(|e| e.time_s));
        }
    }
    let t_final = schedules.last().unwrap().t_end_s;
    for list in &intervals {
        for &(a, b) in list {
            breaks.extend([a, b].into_iter().filter(|&t| t < t_final));
        }
    }
    breaks.push(0.0);
    breaks.sort_by(f64::total_cmp);
    breaks.dedup();

    let is_open = |v: usize, t: f64| intervals[v].iter().any(|&(a, b)| a <= t && t < b);
    let mut x = [0.0; 7];
    let mut out = Vec::with_capacity(schedules.len());
    let mut next_sample = 0;
    for pair in breaks.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let open = [is_open(0, a), is_open(1, a)];
        let len = b - a;
        if len > 1e-12 {
            let n = (len / step_s).ceil();
            let h = len / n;
            for i in 0..n as u64 {
                x = model.rk4_step(a + i as f64 * h, &x, h, open);
            }
        }
        while next_sample < schedules.len() && schedules[next_sample].t_end_s <= b {
            out.push(x);
            next_sample += 1;
        }
    }
    out
}

/// Full-duty bang-bang between charging and exhausting every 0.4 s: the fastest motion the
/// valves can produce (a stress case for the Dahl and pressure dynamics).
fn bang_bang() -> Vec<CoilSchedule> {
    let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
    (0..N_SAMPLES)
        .map(|k| {
            let duty = if (k / 80) % 2 == 0 {
                [1.0, 0.0]
            } else {
                [0.0, 1.0]
            };
            pwm.window(k, duty)
        })
        .collect()
}

#[test]
fn bang_bang_run_matches_fine_reference() {
    let config = PlantConfig::default();
    let schedules = bang_bang();
    let mut plant = Plant::new(&config).unwrap();
    let truth: Vec<TruthState> = schedules.iter().map(|s| plant.advance(s)).collect();
    let reference = reference(&config, &schedules, 1e-5);
    let (mut angle_err, mut pressure_err) = (0.0f64, 0.0f64);
    for (t, r) in truth.iter().zip(&reference) {
        angle_err = angle_err.max((t.angle_deg - r[ANGLE]).abs());
        pressure_err = pressure_err.max((t.pressure_kpa - r[PRESSURE]).abs());
    }
    let rate_max = truth.iter().map(|t| t.rate_dps.abs()).fold(0.0, f64::max);
    let p_max = truth
        .iter()
        .map(|t| t.pressure_kpa)
        .fold(f64::MIN, f64::max);
    println!(
        "bang-bang: |rate| up to {rate_max:.0} deg/s, pressure up to {p_max:.0} kPa: max |angle \
         error| = {angle_err:.3e} deg, max |pressure error| = {pressure_err:.3e} kPa"
    );
    assert!(rate_max > 300.0, "{rate_max}");
    assert!(angle_err < 1e-3, "angle error {angle_err} deg");
    assert!(pressure_err < 1e-2, "pressure error {pressure_err} kPa");
}

#[test]
fn twenty_second_run_matches_fine_reference() {
    let config = PlantConfig::default();
    let schedules = excitation();
    let mut plant = Plant::new(&config).unwrap();
    let truth: Vec<TruthState> = schedules.iter().map(|s| plant.advance(s)).collect();

    let p_max = truth
        .iter()
        .map(|t| t.pressure_kpa)
        .fold(f64::MIN, f64::max);
    let p_min = truth
        .iter()
        .map(|t| t.pressure_kpa)
        .fold(f64::MAX, f64::min);
    let open_share =
        |v: usize| truth.iter().filter(|t| t.valve_open[v]).count() as f64 / truth.len() as f64;
    assert!(p_max > 110.0 && p_max < 140.0, "max pressure {p_max}");
    assert!(p_min < 5.0, "min pressure {p_min}");
    assert!(
        open_share(0) > 0.1 && open_share(1) > 0.1,
        "{} {}",
        open_share(0),
        open_share(1)
    );

    let reference = reference(&config, &schedules, 1e-5);
    assert_eq!(reference.len(), truth.len());
    let max_errors = |truth: &[TruthState]| {
        let (mut angle_err, mut pressure_err) = (0.0f64, 0.0f64);
        for (t, r) in truth.iter().zip(&reference) {
            angle_err = angle_err.max((t.angle_deg - r[ANGLE]).abs());
            pressure_err = pressure_err.max((t.pressure_kpa - r[PRESSURE]).abs());
        }
        (angle_err, pressure_err)
    };
    let angle_range = truth.iter().map(|t| t.angle_deg).fold(f64::MIN, f64::max);
    let rate_max = truth.iter().map(|t| t.rate_dps.abs()).fold(0.0, f64::max);
    println!(
        "excitation: pressure {p_min:.1}..{p_max:.1} kPa, angle up to {angle_range:.1} deg, \
         |rate| up to {rate_max:.0} deg/s, valves open {:.0} % / {:.0} % of samples",
        100.0 * open_share(0),
        100.0 * open_share(1)
    );
    // The error of other step limits, for the record (the default is asserted below).
    for max_step_s in [0.0005, 0.001, 0.005] {
        let mut c = config.clone();
        c.integrator.max_step_s = max_step_s;
        let mut p = Plant::new(&c).unwrap();
        let run: Vec<TruthState> = schedules.iter().map(|s| p.advance(s)).collect();
        let (a, pr) = max_errors(&run);
        println!(
            "max_step_s = {max_step_s}: max |angle error| = {a:.3e} deg, max |pressure error| = {pr:.3e} kPa"
        );
    }
    let (angle_err, pressure_err) = max_errors(&truth);
    println!(
        "max_step_s = {} (default): max |angle error| = {angle_err:.3e} deg, max |pressure error| = \
         {pressure_err:.3e} kPa",
        config.integrator.max_step_s
    );
    assert!(angle_err < 1e-3, "angle error {angle_err} deg");
    assert!(pressure_err < 1e-2, "pressure error {pressure_err} kPa");
    // The reference's valve timing agrees with the plant's: same air passed (to the
    // integration error).
    let last = reference.last().unwrap();
    let t = truth.last().unwrap();
    for (v, idx) in [(0, MASS_CHARGE), (1, MASS_EXHAUST)] {
        let rel = (t.mass_total_kg[v] - last[idx]).abs() / last[idx];
        assert!(
            rel < 1e-5,
            "valve {v}: {} vs {}",
            t.mass_total_kg[v],
            last[idx]
        );
    }
}

fn full_run(config: &PlantConfig) -> (Vec<TruthState>, Vec<RawReadings>) {
    let mut plant = Plant::new(config).unwrap();
    let mut sensors = SensorModel::new(
        &config.sensors,
        &frsba_sensor::SensorSheet::default(),
        &config.noise,
    )
    .unwrap();
    let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
    let mut truth = Vec::new();
    let mut raw = Vec::new();
    for k in 0..2000u64 {
        let t = k as f64 / SAMPLE_HZ;
        let duty = if (t * 0.5).fract() < 0.5 {
            [0.6, 0.0]
        } else {
            [0.0, 0.7]
        };
        let state = plant.advance(&pwm.window(k, duty));
        raw.push(sensors.sample(&state));
        truth.push(state);
    }
    (truth, raw)
}

fn bits(t: &TruthState) -> Vec<u64> {
    let mut v = vec![
        t.time_s.to_bits(),
        t.angle_deg.to_bits(),
        t.rate_dps.to_bits(),
        t.pressure_kpa.to_bits(),
        t.supply_kpa.to_bits(),
        t.hysteresis.to_bits(),
        t.maxwell_z.to_bits(),
        u64::from(t.valve_open[0]),
        u64::from(t.valve_open[1]),
    ];
    v.extend(
        t.mass_flow_kg_s
            .iter()
            .chain(&t.mass_total_kg)
            .map(|x| x.to_bits()),
    );
    v
}

#[test]
fn same_config_and_seed_give_bit_identical_runs() {
    let config = PlantConfig::default();
    let (truth_a, raw_a) = full_run(&config);
    let (truth_b, raw_b) = full_run(&config);
    assert_eq!(raw_a, raw_b);
    for (a, b) in truth_a.iter().zip(&truth_b) {
        assert_eq!(bits(a), bits(b));
    }
    let mut other = config.clone();
    other.noise.seed = 2;
    let (truth_c, raw_c) = full_run(&other);
    assert_ne!(raw_a, raw_c);
    // The seed drives only the sensors: the truth is the same.
    for (a, c) in truth_a.iter().zip(&truth_c) {
        assert_eq!(bits(a), bits(c));
    }
}

#[test]
fn rest_stays_at_rest() {
    let config = PlantConfig::default();
    let mut plant = Plant::new(&config).unwrap();
    let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
    for k in 0..400 {
        let s = plant.advance(&pwm.window(k, [0.0, 0.0]));
        assert_eq!(s.angle_deg, 0.0);
        assert_eq!(s.pressure_kpa, 0.0);
        assert_eq!(s.valve_open, [false, false]);
    }
    assert_eq!(plant.state().time_s, 2.0);
}

fn chamber_air_kg(model: &TruthModel, t: &TruthState, temperature_k: f64) -> f64 {
    (SP * t.pressure_kpa + PA_PA) * model.volume_m3(t.angle_deg) / (R_AIR * temperature_k)
}

#[test]
fn air_in_chamber_equals_air_passed_by_the_valves() {
    // Mass balance of the pressure equation with the moving wall: P·V/(R·T) changes exactly
    // by what the valves passed.
    let config = PlantConfig::default();
    let schedules = excitation();
    let mut plant = Plant::new(&config).unwrap();
    let temperature_k = config.chamber.temperature_k;
    let m0 = chamber_air_kg(plant.model(), plant.state(), temperature_k);
    for (k, s) in schedules.iter().enumerate() {
        let t = plant.advance(s);
        if k % 100 == 99 {
            let m = chamber_air_kg(plant.model(), &t, temperature_k);
            let passed = t.mass_total_kg[0] - t.mass_total_kg[1];
            assert!(
                (m - m0 - passed).abs() < 1e-9 * m0,
                "t {}: chamber {m} vs {m0} + {passed}",
                t.time_s
            );
        }
    }
}

#[test]
fn linear_plant_settles_at_the_static_gain() {
    // Paper model (Eq. 4): θ∞ = b0/a0 · Pv = 0.9 deg/kPa with both valves closed.
    let config = PlantConfig::default().linear().without_noise();
    let mut plant = Plant::new(&config).unwrap();
    let mut pwm = PwmGenerator::new(CARRIER_HZ, SAMPLE_HZ).unwrap();
    let mut last = *plant.state();
    for k in 0..1200 {
        let duty = if k < 20 { [0.6, 0.0] } else { [0.0, 0.0] };
        last = plant.advance(&pwm.window(k, duty));
    }
    assert!(last.pressure_kpa > 20.0, "{}", last.pressure_kpa);
    assert!(
        (last.angle_deg - 0.9 * last.pressure_kpa).abs() < 1e-6,
        "{last:?}"
    );
    assert_eq!(last.supply_kpa, 250.0);
}
