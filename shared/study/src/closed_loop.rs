//! Closed-loop runs on the simulated rig: a controller tracking a trajectory, and the inner
//! pressure loop tracking a multi-sine (the identification experiment). Both log every sample
//! and feed the performance-index accumulator as they go.

use frsba_control::{ControlOutput, Controller, PressureLoop};
use frsba_sensor::Measurement;
use frsba_signal::{IndexAccumulator, IndexSample, Indexes, Multisine, Trajectory};
use serde::Serialize;

use crate::rig::SimulatedRig;

/// One control sample of a run, as logged and written to CSV.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct LogRow {
    pub time_s: f64,
    pub reference_deg: f64,
    pub angle_deg: f64,
    pub angle_true_deg: f64,
    pub rate_dps: f64,
    pub pressure_kpa: f64,
    pub pressure_true_kpa: f64,
    pub supply_kpa: f64,
    pub desired_pressure_kpa: f64,
    pub duty_charge: f64,
    pub duty_exhaust: f64,
    pub mode: u8,
    pub gamma1: f64,
    pub gamma2: f64,
    pub gamma3: f64,
    pub gamma4: f64,
    pub gamma5: f64,
}

impl LogRow {
    pub(crate) fn new(
        rig: &SimulatedRig,
        m: &Measurement,
        reference_deg: f64,
        out: &ControlOutput,
    ) -> Self {
        let truth = rig.truth();
        Self {
            time_s: m.time_s,
            reference_deg,
            angle_deg: m.angle_deg,
            angle_true_deg: truth.angle_deg,
            rate_dps: m.rate_dps,
            pressure_kpa: m.chamber_kpa,
            pressure_true_kpa: truth.pressure_kpa,
            supply_kpa: m.supply_kpa,
            desired_pressure_kpa: out.desired_pressure_kpa,
            duty_charge: out.duty[0],
            duty_exhaust: out.duty[1],
            mode: out.mode.as_u8(),
            gamma1: out.gamma_hat[0],
            gamma2: out.gamma_hat[1],
            gamma3: out.gamma_hat[2],
            gamma4: out.gamma_hat[3],
            gamma5: out.gamma_hat[4],
        }
    }
}

pub use frsba_stages::io::{control_input, reference_from, sample_count};

/// A tracking run: its log and its indexes.
#[derive(Debug, Clone)]
pub struct TrackingRun {
    pub controller: String,
    pub trajectory: String,
    pub simulated_s: f64,
    pub indexes: Indexes,
    pub log: Vec<LogRow>,
}

/// Track `trajectory` for `duration_s` with `controller` on `rig`.
pub fn track(
    rig: &mut SimulatedRig,
    controller: &mut dyn Controller,
    trajectory: &Trajectory,
    duration_s: f64,
    skip_s: f64,
    sample_hz: f64,
) -> TrackingRun {
    let n = sample_count(duration_s, sample_hz);
    let mut log = Vec::with_capacity(n);
    let mut indexes = IndexAccumulator::new(skip_s);
    for _ in 0..n {
        let m = rig.measure();
        let sample = trajectory.sample(m.time_s);
        let out = controller.step(&control_input(&m, reference_from(&sample)));
        indexes.push(&IndexSample {
            time_s: m.time_s,
            error_deg: m.angle_deg - sample.angle_deg,
            duty: out.duty,
            quasi_steady: trajectory.is_quasi_steady(m.time_s),
        });
        log.push(LogRow::new(rig, &m, sample.angle_deg, &out));
        rig.apply(out.duty, out.mode.as_u8());
    }
    TrackingRun {
        controller: controller.name().to_string(),
        trajectory: trajectory.name().to_string(),
        simulated_s: n as f64 / sample_hz,
        indexes: indexes.finish(),
        log,
    }
}

/// The inner pressure loop tracking a multi-sine desired pressure (Data 1 / Data 2, SPEC §4).
/// For `precharge_s` the loop first holds the signal's initial value (not logged), so the record
/// starts near equilibrium; the logged time starts at 0 with the record. `reference_deg` holds
/// nothing meaningful (0); the desired pressure is in `desired_pressure_kpa`.
pub fn excite(
    rig: &mut SimulatedRig,
    pressure_loop: &mut PressureLoop,
    signal: &Multisine,
    precharge_s: f64,
    duration_s: f64,
    sample_hz: f64,
) -> Vec<LogRow> {
    let n_pre = sample_count(precharge_s, sample_hz);
    let initial_kpa = signal.value(0.0);
    for _ in 0..n_pre {
        let m = rig.measure();
        let out = pressure_loop.step(m.chamber_kpa, m.supply_kpa, initial_kpa, 0.0);
        rig.apply(out.duty, out.mode.as_u8());
    }
    let n = sample_count(duration_s, sample_hz);
    let mut log = Vec::with_capacity(n);
    for i in 0..n {
        let mut m = rig.measure();
        m.time_s = i as f64 / sample_hz;
        let [pvd, pvd_rate, _, _] = signal.derivatives(m.time_s);
        let out = pressure_loop.step(m.chamber_kpa, m.supply_kpa, pvd, pvd_rate);
        log.push(LogRow::new(rig, &m, 0.0, &out));
        rig.apply(out.duty, out.mode.as_u8());
    }
    log
}
