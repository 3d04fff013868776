//! Closed-loop tests of every controller against a simple averaged-model plant.
//!
//! The plant is SPEC Eqs. 9–10 with the averaged valve law v = clamp(kv(u − udz), 0, 1)
//! (optionally v = 0 below u_min, the jump the minimum-pulse rule exists for), integrated with
//! RK4 at 1 ms, the duty held over each 5 ms sample. Truth γ = (400, 28, 360, γ4, 0.09·γ4) with
//! γ4 = R·T/(SP·V), V = 60 mL, T = 293.15 K, Cf·Av = 3.5e-7 m², supply 250 kPa. It is *not*
//! the project's simulator (no PWM, no nonlinear actuator): it checks the control laws, the
//! signs, the mode logic and the numbers on the model they were designed for. It lives here, in
//! the test build only, so the controller crate does not depend on the plant crate.
//!
//! Run `cargo test -p frsba-control --release testbed -- --nocapture` to see the measured
//! numbers each test prints.

use frsba_physics::{PA_PA, R_AIR, SP, abs_pa_from_gauge_kpa, qme};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::model::ControllerModel;
use crate::model::tests::a_priori_model;
use crate::{
    Arc, ArcConfig, ControlInput, ControlOutput, Controller, Mode, ModeConfig, Pid, PidBaseConfig,
    PressureLoop, PressureLoopConfig, Reference, RelayConfig, RelayTuner, TableRule, refine,
    ziegler_nichols,
};

const TS: f64 = 0.005;
const SUBSTEPS: usize = 5; // RK4 at 1 ms

#[derive(Debug, Clone, Copy)]
struct PlantParams {
    a0: f64,
    a1: f64,
    b0: f64,
    gamma4: f64,
    kv: f64,
    udz: f64,
    /// Below this duty the valve never opens (None: the plain clamped law).
    u_min: Option<f64>,
    cf_av_m2: f64,
    temperature_k: f64,
    supply_kpa: f64,
    /// Constant offset of the measured angle: θ = x1 + d.
    offset_deg: f64,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            a0: 400.0,
            a1: 28.0,
            b0: 360.0,
            gamma4: R_AIR * 293.15 / (SP * 60e-6),
            kv: 1.0,
            udz: 0.09,
            u_min: None,
            cf_av_m2: 3.5e-7,
            temperature_k: 293.15,
            supply_kpa: 250.0,
            offset_deg: 0.0,
        }
    }
}

#[derive(Debug, Clone)]
struct Plant {
    p: PlantParams,
    /// [x1 deg, x2 deg/s, Pv kPa].
    x: [f64; 3],
}

impl Plant {
    fn new(p: PlantParams) -> Self {
        Self { p, x: [0.0; 3] }
    }

    fn opening(&self, u: f64) -> f64 {
        if self.p.u_min.is_some_and(|u_min| u < u_min) {
            return 0.0;
        }
        (self.p.kv * (u - self.p.udz)).clamp(0.0, 1.0)
    }

    fn deriv(&self, x: &[f64; 3], v: [f64; 2]) -> [f64; 3] {
        let p = &self.p;
        let chamber = abs_pa_from_gauge_kpa(x[2]);
        let q_in = qme(
            abs_pa_from_gauge_kpa(p.supply_kpa),
            chamber,
            p.cf_av_m2,
            p.temperature_k,
        );
        let q_out = qme(chamber, PA_PA, p.cf_av_m2, p.temperature_k);
        [
            x[1],
            -p.a0 * x[0] - p.a1 * x[1] + p.b0 * x[2],
            p.gamma4 * (v[0] * q_in - v[1] * q_out),
        ]
    }

    fn advance(&mut self, duty: [f64; 2]) {
        let v = [self.opening(duty[0]), self.opening(duty[1])];
        let h = TS / SUBSTEPS as f64;
        for _ in 0..SUBSTEPS {
            let x = self.x;
            let add = |a: &[f64; 3], k: &[f64; 3], s: f64| {
                [a[0] + s * k[0], a[1] + s * k[1], a[2] + s * k[2]]
            };
            let k1 = self.deriv(&x, v);
            let k2 = self.deriv(&add(&x, &k1, h / 2.0), v);
            let k3 = self.deriv(&add(&x, &k2, h / 2.0), v);
            let k4 = self.deriv(&add(&x, &k3, h), v);
            for i in 0..3 {
                self.x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
    }
}

/// Clean sensors (truth) or WT931-like noise with the sensor service's rate estimate: backward
/// difference of the measured angle through a 2nd-order Butterworth low-pass at 30 Hz.
#[derive(Debug)]
struct Sensors {
    noise: Option<(ChaCha8Rng, Normal<f64>, Normal<f64>)>,
    last_angle: Option<f64>,
    biquad: [f64; 5],
    xs: [f64; 2],
    ys: [f64; 2],
}

impl Sensors {
    fn clean() -> Self {
        Self {
            noise: None,
            last_angle: None,
            biquad: [0.0; 5],
            xs: [0.0; 2],
            ys: [0.0; 2],
        }
    }

    fn noisy(seed: u64) -> Self {
        let k = (std::f64::consts::PI * 30.0 * TS).tan();
        let norm = 1.0 / (1.0 + std::f64::consts::SQRT_2 * k + k * k);
        let b0 = k * k * norm;
        Self {
            noise: Some((
                ChaCha8Rng::seed_from_u64(seed),
                Normal::new(0.0, 0.05).unwrap(),
                Normal::new(0.0, 0.2).unwrap(),
            )),
            last_angle: None,
            biquad: [
                b0,
                2.0 * b0,
                b0,
                2.0 * (k * k - 1.0) * norm,
                (1.0 - std::f64::consts::SQRT_2 * k + k * k) * norm,
            ],
            xs: [0.0; 2],
            ys: [0.0; 2],
        }
    }

    /// (angle deg, rate deg/s, pressure kPa).
    fn measure(&mut self, plant: &Plant) -> (f64, f64, f64) {
        let angle_true = plant.x[0] + plant.p.offset_deg;
        match &mut self.noise {
            None => (angle_true, plant.x[1], plant.x[2]),
            Some((rng, angle_noise, pressure_noise)) => {
                let lsb = 180.0 / 32768.0;
                let angle = ((angle_true + angle_noise.sample(rng)) / lsb).round() * lsb;
                let pressure = plant.x[2] + pressure_noise.sample(rng);
                let diff = self.last_angle.map_or(0.0, |a| (angle - a) / TS);
                self.last_angle = Some(angle);
                let [b0, b1, b2, a1, a2] = self.biquad;
                let y = b0 * diff + b1 * self.xs[0] + b2 * self.xs[1]
                    - a1 * self.ys[0]
                    - a2 * self.ys[1];
                self.xs = [diff, self.xs[0]];
                self.ys = [y, self.ys[0]];
                (angle, y, pressure)
            }
        }
    }
}

fn t3(t: f64) -> Reference {
    let w = std::f64::consts::PI;
    Reference {
        angle_deg: 35.0 - 20.0 * (w * t).cos(),
        rate_dps: 20.0 * w * (w * t).sin(),
        accel_dps2: 20.0 * w * w * (w * t).cos(),
        jerk_dps3: -20.0 * w.powi(3) * (w * t).sin(),
    }
}

/// Steps smoothed by s(τ) = 35τ⁴ − 84τ⁵ + 70τ⁶ − 20τ⁷ over 0.5 s (SPEC §6).
fn smooth_steps(t: f64, start_deg: f64, steps: &[(f64, f64)]) -> Reference {
    const TRANSITION_S: f64 = 0.5;
    let mut r = Reference {
        angle_deg: start_deg,
        ..Reference::default()
    };
    let mut from = start_deg;
    for &(at_s, to) in steps {
        let tau = ((t - at_s) / TRANSITION_S).clamp(0.0, 1.0);
        let d = to - from;
        let inside = t > at_s && t < at_s + TRANSITION_S;
        let (t2, t3, t4) = (tau * tau, tau * tau * tau, tau * tau * tau * tau);
        r.angle_deg += d * (35.0 * t4 - 84.0 * t4 * tau + 70.0 * t4 * t2 - 20.0 * t4 * t3);
        if inside {
            let tt = TRANSITION_S;
            r.rate_dps += d / tt * (140.0 * t3 - 420.0 * t4 + 420.0 * t4 * tau - 140.0 * t4 * t2);
            r.accel_dps2 +=
                d / (tt * tt) * (420.0 * t2 - 1680.0 * t3 + 2100.0 * t4 - 840.0 * t4 * tau);
            r.jerk_dps3 +=
                d / (tt * tt * tt) * (840.0 * tau - 5040.0 * t2 + 8400.0 * t3 - 4200.0 * t4);
        }
        from = to;
    }
    r
}

fn t1(t: f64) -> Reference {
    smooth_steps(t, 20.0, &[(2.0, 40.0), (8.0, 60.0)])
}

#[derive(Debug, Default)]
struct Stats {
    rms_error_deg: f64,
    max_error_deg: f64,
    rms_duty: [f64; 2],
    samples_per_mode: [usize; 3],
    all_finite: bool,
    gamma_in_bounds: bool,
    last_gamma: [f64; 5],
}

fn run(
    controller: &mut dyn Controller,
    plant: &mut Plant,
    sensors: &mut Sensors,
    reference: impl Fn(f64) -> Reference,
    duration_s: f64,
    skip_s: f64,
    model: Option<&ControllerModel>,
) -> Stats {
    let n = (duration_s / TS).round() as usize;
    let mut stats = Stats {
        all_finite: true,
        gamma_in_bounds: true,
        ..Stats::default()
    };
    let (mut sum_e2, mut count) = (0.0, 0usize);
    let mut sum_u2 = [0.0; 2];
    for k in 0..n {
        let t = k as f64 * TS;
        let (angle, rate, pressure) = sensors.measure(plant);
        let r = reference(t);
        let out: ControlOutput = controller.step(&ControlInput {
            time_s: t,
            angle_deg: angle,
            rate_dps: rate,
            pressure_kpa: pressure,
            supply_kpa: plant.p.supply_kpa,
            reference: r,
        });
        let finite = out
            .duty
            .iter()
            .chain(out.gamma_hat.iter())
            .all(|v| v.is_finite())
            && out.desired_pressure_kpa.is_finite()
            && out.s1.is_finite()
            && out.s2.is_finite()
            && plant.x.iter().all(|v| v.is_finite());
        stats.all_finite &= finite;
        assert!(
            out.duty.iter().all(|u| (0.0..=1.0).contains(u)),
            "duty {:?}",
            out.duty
        );
        assert!(
            out.duty[0] == 0.0 || out.duty[1] == 0.0,
            "both valves driven: {:?}",
            out.duty
        );
        if let Some(m) = model {
            for j in 0..5 {
                stats.gamma_in_bounds &=
                    out.gamma_hat[j] >= m.gamma_min[j] && out.gamma_hat[j] <= m.gamma_max[j];
            }
        }
        stats.samples_per_mode[usize::from(out.mode.as_u8() - 1)] += 1;
        stats.last_gamma = out.gamma_hat;
        if t >= skip_s {
            let e = plant.x[0] + plant.p.offset_deg - r.angle_deg;
            sum_e2 += e * e;
            stats.max_error_deg = stats.max_error_deg.max(e.abs());
            for i in 0..2 {
                sum_u2[i] += out.duty[i] * out.duty[i];
            }
            count += 1;
        }
        plant.advance(out.duty);
    }
    stats.rms_error_deg = (sum_e2 / count as f64).sqrt();
    for i in 0..2 {
        stats.rms_duty[i] = (sum_u2[i] / count as f64).sqrt();
    }
    stats
}

fn report(label: &str, s: &Stats) {
    println!(
        "{label}: L2[e] {:.3}°, eM {:.3}°, L2[u] charge {:.3} exhaust {:.3}, modes C/E/H {:?}, γ̂ end {:?}",
        s.rms_error_deg,
        s.max_error_deg,
        s.rms_duty[0],
        s.rms_duty[1],
        s.samples_per_mode,
        s.last_gamma
    );
}

fn check(label: &str, s: &Stats, max_rms_deg: f64) {
    report(label, s);
    assert!(s.all_finite, "{label}: non-finite value");
    assert!(s.gamma_in_bounds, "{label}: γ̂ left Ωγ");
    assert!(
        s.rms_error_deg < max_rms_deg,
        "{label}: L2[e] {} ≥ {max_rms_deg}",
        s.rms_error_deg
    );
}

#[test]
fn arc_and_smc_track_t3() {
    let m = a_priori_model();
    for (label, mut c) in [
        (
            "ARC T3",
            Arc::new(ArcConfig::default(), m.clone(), TS).unwrap(),
        ),
        (
            "SMC T3",
            Arc::smc(ArcConfig::default(), m.clone(), TS).unwrap(),
        ),
    ] {
        let mut plant = Plant::new(PlantParams::default());
        let s = run(
            &mut c,
            &mut plant,
            &mut Sensors::clean(),
            t3,
            15.0,
            1.0,
            Some(&m),
        );
        check(label, &s, 1.5);
    }
}

/// A nominal model 15 % off the truth in a0 and b0 and 20 % in γ4: ARC adapts γ̂1 inside Ωγ.
fn mismatched_model() -> ControllerModel {
    let mut m = a_priori_model();
    m.gamma_nominal = [
        340.0,
        32.0,
        306.0,
        1.2 * m.gamma_nominal[3],
        1.2 * m.gamma_nominal[4],
    ];
    m
}

#[test]
fn arc_and_smc_track_t3_with_a_mismatched_model() {
    let m = mismatched_model();
    for (label, mut c) in [
        (
            "ARC T3 mismatched",
            Arc::new(ArcConfig::default(), m.clone(), TS).unwrap(),
        ),
        (
            "SMC T3 mismatched",
            Arc::smc(ArcConfig::default(), m.clone(), TS).unwrap(),
        ),
    ] {
        let mut plant = Plant::new(PlantParams::default());
        let s = run(
            &mut c,
            &mut plant,
            &mut Sensors::clean(),
            t3,
            15.0,
            1.0,
            Some(&m),
        );
        check(label, &s, 1.5);
    }
}

#[test]
fn arc_with_fast_adaptation_keeps_gamma_in_bounds() {
    // Γ large enough to drive γ̂ onto the bounds of Ωγ: projection must keep it there.
    let m = mismatched_model();
    let cfg = ArcConfig {
        adaptation_rate: [5.0, 0.5, 5.0, 0.0, 0.0],
        ..ArcConfig::default()
    };
    let mut arc = Arc::new(cfg, m.clone(), TS).unwrap();
    let mut plant = Plant::new(PlantParams::default());
    let s = run(
        &mut arc,
        &mut plant,
        &mut Sensors::clean(),
        t3,
        15.0,
        1.0,
        Some(&m),
    );
    report("ARC T3 fast adaptation", &s);
    assert!(s.all_finite && s.gamma_in_bounds);
    assert_ne!(s.last_gamma, m.gamma_nominal, "adaptation did not move γ̂");
}

#[test]
fn arc_uses_the_identified_offset() {
    // Plant measured angle θ = x1 + 5°. With d = 5 in the model ARC tracks as well as without an
    // offset; with d = 0 the model is wrong by a0·5° ≈ 2000 deg/s² and tracking degrades.
    let plant_p = PlantParams {
        offset_deg: 5.0,
        ..PlantParams::default()
    };
    let with = ControllerModel {
        offset_deg: 5.0,
        ..a_priori_model()
    };
    let mut arc = Arc::new(ArcConfig::default(), with.clone(), TS).unwrap();
    let s_with = run(
        &mut arc,
        &mut Plant::new(plant_p),
        &mut Sensors::clean(),
        t3,
        15.0,
        1.0,
        Some(&with),
    );
    check("ARC T3 offset 5° modelled", &s_with, 1.5);
    let mut smc_without = Arc::smc(ArcConfig::default(), a_priori_model(), TS).unwrap();
    let s_without = run(
        &mut smc_without,
        &mut Plant::new(plant_p),
        &mut Sensors::clean(),
        t3,
        15.0,
        1.0,
        None,
    );
    report("SMC T3 offset 5° ignored", &s_without);
    let mut smc_with = Arc::smc(ArcConfig::default(), with.clone(), TS).unwrap();
    let s_smc_with = run(
        &mut smc_with,
        &mut Plant::new(plant_p),
        &mut Sensors::clean(),
        t3,
        15.0,
        1.0,
        None,
    );
    report("SMC T3 offset 5° modelled", &s_smc_with);
    assert!(s_smc_with.rms_error_deg < s_without.rms_error_deg);
}

#[test]
fn arc_and_smc_track_t3_with_noisy_sensors_and_estimated_rate() {
    let m = a_priori_model();
    for (label, mut c) in [
        (
            "ARC T3 noisy",
            Arc::new(ArcConfig::default(), m.clone(), TS).unwrap(),
        ),
        (
            "SMC T3 noisy",
            Arc::smc(ArcConfig::default(), m.clone(), TS).unwrap(),
        ),
    ] {
        let mut plant = Plant::new(PlantParams::default());
        let s = run(
            &mut c,
            &mut plant,
            &mut Sensors::noisy(7),
            t3,
            15.0,
            1.0,
            Some(&m),
        );
        check(label, &s, 1.5);
    }
}

#[test]
fn minimum_pulse_rule_matters_with_a_valve_jump() {
    // Valve that never opens below u_min = 0.18: with the rule ARC still tracks.
    let plant_p = PlantParams {
        u_min: Some(0.18),
        ..PlantParams::default()
    };
    let m = a_priori_model();
    let mut arc = Arc::new(ArcConfig::default(), m.clone(), TS).unwrap();
    let s_rule = run(
        &mut arc,
        &mut Plant::new(plant_p),
        &mut Sensors::clean(),
        t1,
        15.0,
        1.0,
        Some(&m),
    );
    check("ARC T1 valve jump, min-pulse on", &s_rule, 1.0);
    let off = ArcConfig {
        min_pulse: false,
        ..ArcConfig::default()
    };
    let mut arc_off = Arc::new(off, m.clone(), TS).unwrap();
    let s_off = run(
        &mut arc_off,
        &mut Plant::new(plant_p),
        &mut Sensors::clean(),
        t1,
        15.0,
        1.0,
        Some(&m),
    );
    report("ARC T1 valve jump, min-pulse off", &s_off);
    // Without the rule small duties in (udz, u_min) give no flow and the error stalls.
    assert!(s_rule.rms_error_deg < s_off.rms_error_deg);
}

#[test]
fn arc_and_smc_track_the_step_trajectory_t1() {
    let m = a_priori_model();
    for (label, mut c) in [
        (
            "ARC T1",
            Arc::new(ArcConfig::default(), m.clone(), TS).unwrap(),
        ),
        (
            "SMC T1",
            Arc::smc(ArcConfig::default(), m.clone(), TS).unwrap(),
        ),
    ] {
        let mut plant = Plant::new(PlantParams::default());
        let s = run(
            &mut c,
            &mut plant,
            &mut Sensors::clean(),
            t1,
            15.0,
            1.0,
            Some(&m),
        );
        check(label, &s, 1.0);
        // Settled on the last plateau.
        let e_end = plant.x[0] - 60.0;
        assert!(e_end.abs() < 0.5, "{label}: final error {e_end}");
    }
}

#[test]
fn arc_with_the_table_mode_rule_tracks_t3() {
    let m = a_priori_model();
    let cfg = ArcConfig {
        mode: ModeConfig::Table(TableRule::default()),
        ..ArcConfig::default()
    };
    let mut arc = Arc::new(cfg, m.clone(), TS).unwrap();
    let mut plant = Plant::new(PlantParams::default());
    let s = run(
        &mut arc,
        &mut plant,
        &mut Sensors::clean(),
        t3,
        15.0,
        1.0,
        Some(&m),
    );
    check("ARC T3 table rule", &s, 1.5);
}

/// The pressure loop driven like the identification experiment.
fn run_pressure_loop(desired: impl Fn(f64) -> (f64, f64), duration_s: f64) -> (f64, f64, bool) {
    let m = a_priori_model();
    let mut pl = PressureLoop::new(PressureLoopConfig::default(), m, TS).unwrap();
    let mut plant = Plant::new(PlantParams::default());
    plant.x[2] = desired(0.0).0;
    let (mut sum, mut count, mut max) = (0.0, 0usize, 0.0f64);
    let mut finite = true;
    for k in 0..(duration_s / TS).round() as usize {
        let t = k as f64 * TS;
        let (pvd, rate) = desired(t);
        let out = pl.step(plant.x[2], plant.p.supply_kpa, pvd, rate);
        finite &= out.duty.iter().all(|u| u.is_finite()) && plant.x.iter().all(|v| v.is_finite());
        assert!(out.duty[0] == 0.0 || out.duty[1] == 0.0);
        if t >= 1.0 {
            let e = plant.x[2] - pvd;
            sum += e * e;
            max = max.max(e.abs());
            count += 1;
        }
        plant.advance(out.duty);
    }
    ((sum / count as f64).sqrt(), max, finite)
}

#[test]
fn pressure_loop_tracks_a_half_hertz_sine() {
    let w = std::f64::consts::PI;
    let (rms, max, finite) = run_pressure_loop(
        |t| (55.0 - 35.0 * (w * t).cos(), 35.0 * w * (w * t).sin()),
        20.0,
    );
    println!("pressure loop 0.5 Hz 20–90 kPa sine: RMS {rms:.3} kPa, max {max:.3} kPa");
    assert!(finite);
    assert!(rms < 5.0, "RMS {rms}");
}

#[test]
fn pressure_loop_tracks_a_multisine_over_one_hertz() {
    // N = 20 lines at k·0.05 Hz with Schroeder phases, scaled to span 20–90 kPa over the period.
    let n = 20usize;
    let phase = |k: usize| -std::f64::consts::PI * (k * (k - 1)) as f64 / n as f64;
    let raw = |t: f64| -> (f64, f64) {
        let mut v = 0.0;
        let mut dv = 0.0;
        for k in 1..=n {
            let w = 2.0 * std::f64::consts::PI * 0.05 * k as f64;
            v += (w * t + phase(k)).sin();
            dv += w * (w * t + phase(k)).cos();
        }
        (v, dv)
    };
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for k in 0..4000 {
        let v = raw(k as f64 * TS).0;
        lo = lo.min(v);
        hi = hi.max(v);
    }
    let scale = 70.0 / (hi - lo);
    let desired = |t: f64| {
        let (v, dv) = raw(t);
        (20.0 + (v - lo) * scale, dv * scale)
    };
    let (rms, max, finite) = run_pressure_loop(desired, 40.0);
    println!("pressure loop multi-sine [0, 1] Hz 20–90 kPa: RMS {rms:.3} kPa, max {max:.3} kPa");
    assert!(finite);
    assert!(rms < 5.0, "RMS {rms}");
}

#[test]
fn relay_tunes_a_pid_that_tracks() {
    let mut plant = Plant::new(PlantParams::default());
    let mut sensors = Sensors::clean();
    let mut tuner = RelayTuner::new(RelayConfig::default());
    let mut k = 0usize;
    while tuner.result().is_none() && !tuner.timed_out() {
        let (angle, rate, pressure) = sensors.measure(&plant);
        let out = tuner.step(&ControlInput {
            time_s: k as f64 * TS,
            angle_deg: angle,
            rate_dps: rate,
            pressure_kpa: pressure,
            supply_kpa: 250.0,
            reference: Reference::default(),
        });
        assert!(plant.x.iter().all(|v| v.is_finite()));
        plant.advance(out.duty);
        k += 1;
    }
    let r = tuner.result().expect("relay result before the timeout");
    println!(
        "relay on the testbed: Ku {:.2} %/deg, Tu {:.3} s, a {:.3}°, {} cycles, {:.2} s",
        r.ku,
        r.tu_s,
        r.amplitude_deg,
        r.cycles,
        k as f64 * TS
    );
    assert!(r.ku.is_finite() && r.ku > 0.0 && r.tu_s.is_finite() && r.tu_s > 0.0);
    let zn = ziegler_nichols(&r);
    let base = PidBaseConfig::default();
    println!("ZN gains {zn:?}");
    for (label, gains, reference, bound) in [
        (
            "PID T1 (steps refinement)",
            refine(zn, &base.refinement.steps),
            t1 as fn(f64) -> Reference,
            3.0,
        ),
        (
            "PID T3 (tracking refinement)",
            refine(zn, &base.refinement.tracking),
            t3,
            5.0,
        ),
        ("PID T3 (raw ZN)", zn, t3, 6.0),
    ] {
        let mut pid = Pid::new(base.with_gains(gains), TS).unwrap();
        let mut plant = Plant::new(PlantParams::default());
        let s = run(
            &mut pid,
            &mut plant,
            &mut Sensors::clean(),
            reference,
            15.0,
            1.0,
            None,
        );
        report(label, &s);
        assert!(s.all_finite);
        assert!(s.rms_error_deg < bound, "{label}: {}", s.rms_error_deg);
    }
}

#[test]
fn no_controller_drives_both_valves_or_goes_non_finite_on_bad_samples() {
    // Drop-outs in the middle of a run (NaN angle for a few samples) give Hold, then recovery.
    let m = a_priori_model();
    let mut arc = Arc::new(ArcConfig::default(), m.clone(), TS).unwrap();
    let mut plant = Plant::new(PlantParams::default());
    let mut sum = 0.0;
    let mut count = 0;
    for k in 0..3000 {
        let t = k as f64 * TS;
        let dropout = (1000..1010).contains(&k);
        let angle = if dropout { f64::NAN } else { plant.x[0] };
        let r = t3(t);
        let out = arc.step(&ControlInput {
            time_s: t,
            angle_deg: angle,
            rate_dps: plant.x[1],
            pressure_kpa: plant.x[2],
            supply_kpa: 250.0,
            reference: r,
        });
        if dropout {
            assert_eq!((out.mode, out.duty), (Mode::Hold, [0.0, 0.0]));
        }
        assert!(out.gamma_hat.iter().all(|g| g.is_finite()));
        if t > 7.0 {
            sum += (plant.x[0] - r.angle_deg).powi(2);
            count += 1;
        }
        plant.advance(out.duty);
    }
    let rms = (sum / f64::from(count)).sqrt();
    println!("ARC T3 after a 50 ms drop-out: L2[e] {rms:.3}° (t > 7 s)");
    assert!(rms < 1.5);
}

#[test]
fn arc_adaptation_moves_a0_to_the_truth_and_beats_smc() {
    // Only a0 wrong in the nominal model (340 or 460 vs the true 400): the static gain is off,
    // SMC keeps a large error, ARC's γ̂1 converges to the truth (its τ1 has the right sign).
    for nominal in [340.0, 460.0] {
        let mut m = a_priori_model();
        m.gamma_nominal[0] = nominal;
        let mut smc = Arc::smc(ArcConfig::default(), m.clone(), TS).unwrap();
        let s_smc = run(
            &mut smc,
            &mut Plant::new(PlantParams::default()),
            &mut Sensors::clean(),
            t3,
            15.0,
            1.0,
            Some(&m),
        );
        report(&format!("SMC T3 a0 nominal {nominal}"), &s_smc);
        for gamma1 in [0.005, 0.05] {
            let cfg = ArcConfig {
                adaptation_rate: [gamma1, 0.0, 0.0, 0.0, 0.0],
                ..ArcConfig::default()
            };
            let mut arc = Arc::new(cfg, m.clone(), TS).unwrap();
            let s = run(
                &mut arc,
                &mut Plant::new(PlantParams::default()),
                &mut Sensors::clean(),
                t3,
                15.0,
                1.0,
                Some(&m),
            );
            report(&format!("ARC T3 a0 nominal {nominal}, Γ1 {gamma1}"), &s);
            assert!(s.all_finite && s.gamma_in_bounds);
            assert!(s.rms_error_deg < s_smc.rms_error_deg);
            assert!(
                (s.last_gamma[0] - 400.0).abs() < (nominal - 400.0f64).abs() / 2.0,
                "γ̂1 {}",
                s.last_gamma[0]
            );
            if gamma1 >= 0.05 {
                assert!(
                    (s.last_gamma[0] - 400.0).abs() < 4.0,
                    "γ̂1 {}",
                    s.last_gamma[0]
                );
                assert!(s.rms_error_deg < 0.5);
            }
        }
    }
}
