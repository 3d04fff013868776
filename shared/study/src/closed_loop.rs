//! Closed-loop runs on the simulated rig: a controller tracking a trajectory, and the inner
//! pressure loop tracking a multi-sine (the identification experiment). Both run the
//! controller stage one period at a time ([`SimulatedRig::period`], the order every transport
//! follows), log every sample and feed the performance-index accumulator as they go.

use frsba_control::{ControlOutput, PressureLoop};
use frsba_plant::TruthState;
use frsba_sensor::Measurement;
use frsba_signal::{IndexAccumulator, IndexSample, Indexes, Multisine, Trajectory};
use frsba_stages::ControllerStage;
use frsba_stages::rig::Period;
use serde::Serialize;

use crate::rig::SimulatedRig;

/// One control sample of a run, as logged and written to CSV.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct LogRow {
    pub time_s: f64,
    pub reference_deg: f64,
    pub angle_deg: f64,
    /// The plant's true angle: known on the simulator only (empty in the CSV on hardware).
    pub angle_true_deg: Option<f64>,
    pub rate_dps: f64,
    pub pressure_kpa: f64,
    /// The plant's true chamber pressure: the simulator's only, as `angle_true_deg`.
    pub pressure_true_kpa: Option<f64>,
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
        truth: &TruthState,
        m: &Measurement,
        reference_deg: f64,
        out: &ControlOutput,
    ) -> Self {
        Self {
            time_s: m.time_s,
            reference_deg,
            angle_deg: m.angle_deg,
            angle_true_deg: Some(truth.angle_deg),
            rate_dps: m.rate_dps,
            pressure_kpa: m.chamber_kpa,
            pressure_true_kpa: Some(truth.pressure_kpa),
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

impl LogRow {
    /// The row of one period.
    pub(crate) fn of(p: &Period, reference_deg: f64) -> Self {
        Self::new(&p.truth, &p.measurement, reference_deg, &p.output)
    }
}

/// Track `trajectory` for `duration_s` on `rig` with `controller` (a stage tracking that
/// trajectory: [`ControllerStage::tracking`]).
pub fn track(
    rig: &mut SimulatedRig,
    controller: &mut ControllerStage,
    trajectory: &Trajectory,
    duration_s: f64,
    skip_s: f64,
    sample_hz: f64,
) -> TrackingRun {
    let n = sample_count(duration_s, sample_hz);
    let mut log = Vec::with_capacity(n);
    let mut indexes = IndexAccumulator::new(skip_s);
    for _ in 0..n {
        let p = rig.period(controller);
        let m = &p.measurement;
        indexes.push(&IndexSample {
            time_s: m.time_s,
            error_deg: m.angle_deg - p.reference.angle_deg,
            duty: p.output.duty,
            quasi_steady: trajectory.is_quasi_steady(m.time_s),
        });
        log.push(LogRow::of(&p, p.reference.angle_deg));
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
    pressure_loop: PressureLoop,
    signal: Multisine,
    precharge_s: f64,
    duration_s: f64,
    configs: &crate::config::ConfigSet,
) -> Vec<LogRow> {
    let sample_hz = configs.study.timing.sample_hz;
    let n_pre = sample_count(precharge_s, sample_hz);
    let mut stage = ControllerStage::exciting(pressure_loop, signal, n_pre as u64, configs);
    for _ in 0..n_pre {
        rig.period(&mut stage);
    }
    let n = sample_count(duration_s, sample_hz);
    let mut log = Vec::with_capacity(n);
    for i in 0..n {
        let mut p = rig.period(&mut stage);
        p.measurement.time_s = i as f64 / sample_hz;
        log.push(LogRow::of(&p, 0.0));
    }
    log
}
