//! Conversions between the cores' types and the wire types (field by field; no transmutes).

use frsba_control::{BenchRunConfig, ControlOutput, ControllerModel, Reference};
use frsba_plant::TruthState;
use frsba_sensor::{Measurement, RawReadings};
use frsba_valve::{CoilEdge, CoilSchedule, MAX_EDGES_PER_VALVE};
use frsba_wire::{
    CoilSample, CommandSample, EpisodeSample, Header, MAX_EDGES, MeasurementSample, ModelWire,
    RawSample, SourceId, TruthSample,
};

const _: () = assert!(MAX_EDGES == MAX_EDGES_PER_VALVE);

/// The header of sample `k` of `episode` at `sample_hz`.
pub fn header(k: u64, episode: u64, sample_hz: f64, source: SourceId) -> Header {
    Header {
        seq: k,
        sample_time_ns: (k as f64 / sample_hz * 1e9).round() as u64,
        episode,
        source_id: source as u32,
        source_pid: 0,
        stamp_ns: frsba_wire::monotonic_ns(),
        pub_seq: 0,
    }
}

pub fn raw_to_wire(header: Header, r: &RawReadings) -> RawSample {
    RawSample {
        header,
        time_s: r.time_s,
        angle_counts: r.angle_counts,
        chamber_pressure_counts: r.chamber_pressure_counts,
        supply_pressure_counts: r.supply_pressure_counts,
        _pad: 0,
    }
}

pub fn raw_from_wire(s: &RawSample) -> RawReadings {
    RawReadings {
        time_s: s.time_s,
        angle_counts: s.angle_counts,
        chamber_pressure_counts: s.chamber_pressure_counts,
        supply_pressure_counts: s.supply_pressure_counts,
    }
}

pub fn truth_to_wire(header: Header, t: &TruthState) -> TruthSample {
    TruthSample {
        header,
        time_s: t.time_s,
        angle_deg: t.angle_deg,
        rate_dps: t.rate_dps,
        pressure_kpa: t.pressure_kpa,
        supply_kpa: t.supply_kpa,
        mass_flow_kg_s: t.mass_flow_kg_s,
        valve_open: t.valve_open.map(u8::from),
        _pad: [0; 2],
        deadline_misses: 0,
    }
}

pub fn measurement_to_wire(header: Header, m: &Measurement) -> MeasurementSample {
    MeasurementSample {
        header,
        time_s: m.time_s,
        angle_deg: m.angle_deg,
        rate_dps: m.rate_dps,
        chamber_kpa: m.chamber_kpa,
        supply_kpa: m.supply_kpa,
    }
}

pub fn measurement_from_wire(s: &MeasurementSample) -> Measurement {
    Measurement {
        time_s: s.time_s,
        angle_deg: s.angle_deg,
        rate_dps: s.rate_dps,
        chamber_kpa: s.chamber_kpa,
        supply_kpa: s.supply_kpa,
    }
}

pub fn command_to_wire(
    header: Header,
    measurement_seq: u64,
    out: &ControlOutput,
    reference: &Reference,
) -> CommandSample {
    CommandSample {
        header,
        measurement_seq,
        duty: out.duty,
        desired_pressure_kpa: out.desired_pressure_kpa,
        s1: out.s1,
        s2: out.s2,
        gamma_hat: out.gamma_hat,
        reference: [
            reference.angle_deg,
            reference.rate_dps,
            reference.accel_dps2,
            reference.jerk_dps3,
        ],
        mode: out.mode.as_u8(),
        _pad: [0; 7],
    }
}

pub fn coils_to_wire(
    header: Header,
    s: &CoilSchedule,
    applied_duty: [f64; 2],
    safety: u8,
) -> CoilSample {
    let mut w = CoilSample {
        header,
        t_start_s: s.t_start_s,
        t_end_s: s.t_end_s,
        initial_on: s.initial_on.map(u8::from),
        n_edges: s.n_edges,
        applied_duty,
        safety_state: safety,
        ..CoilSample::default()
    };
    for v in 0..2 {
        for (i, e) in s.edges[v].iter().enumerate() {
            w.edge_time_s[v][i] = e.time_s;
            w.edge_on[v][i] = u8::from(e.on);
        }
    }
    w
}

pub fn coils_from_wire(w: &CoilSample) -> CoilSchedule {
    let mut s = CoilSchedule::constant(
        w.t_start_s,
        w.t_end_s,
        [w.initial_on[0] != 0, w.initial_on[1] != 0],
    );
    for v in 0..2 {
        for i in 0..MAX_EDGES {
            s.edges[v][i] = CoilEdge {
                time_s: w.edge_time_s[v][i],
                on: w.edge_on[v][i] != 0,
            };
        }
    }
    s.n_edges = w.n_edges;
    s
}

pub fn model_to_wire(m: &ControllerModel) -> ModelWire {
    ModelWire {
        gamma_nominal: m.gamma_nominal,
        gamma_min: m.gamma_min,
        gamma_max: m.gamma_max,
        offset_deg: m.offset_deg,
        udz: m.udz,
        u_min: m.u_min,
        u_sat: m.u_sat,
        charge_kappa_kpa_m2_kg: m.charge_kappa_kpa_m2_kg,
        exhaust_kappa_kpa_m2_kg: m.exhaust_kappa_kpa_m2_kg,
        temperature_k: m.temperature_k,
    }
}

pub fn model_from_wire(w: &ModelWire) -> ControllerModel {
    ControllerModel {
        gamma_nominal: w.gamma_nominal,
        gamma_min: w.gamma_min,
        gamma_max: w.gamma_max,
        offset_deg: w.offset_deg,
        udz: w.udz,
        u_min: w.u_min,
        u_sat: w.u_sat,
        charge_kappa_kpa_m2_kg: w.charge_kappa_kpa_m2_kg,
        exhaust_kappa_kpa_m2_kg: w.exhaust_kappa_kpa_m2_kg,
        temperature_k: w.temperature_k,
    }
}

/// A bench run's settings into a bench episode's fields.
pub fn bench_to_wire(e: &mut EpisodeSample, run: &BenchRunConfig) {
    e.bench_valve = run.valve as u8;
    e.bench_start_kpa = run.start_kpa;
    e.bench_duty = run.duty;
    e.bench_span_kpa = run.span_kpa;
    e.bench_hold_samples = run.hold_samples;
    e.bench_period_samples = run.period_samples;
    e.bench_max_blocks = run.max_blocks;
    e.bench_reach_timeout_samples = run.reach_timeout_samples;
}

/// The bench run a bench episode names (validated by `frsba_control::BenchRun::new`).
pub fn bench_from_wire(e: &EpisodeSample) -> BenchRunConfig {
    BenchRunConfig {
        valve: usize::from(e.bench_valve),
        start_kpa: e.bench_start_kpa,
        duty: e.bench_duty,
        hold_samples: e.bench_hold_samples,
        period_samples: e.bench_period_samples,
        span_kpa: e.bench_span_kpa,
        max_blocks: e.bench_max_blocks,
        reach_timeout_samples: e.bench_reach_timeout_samples,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use frsba_valve::PwmGenerator;

    #[test]
    fn a_bench_run_round_trips_through_its_episode() {
        let run = BenchRunConfig {
            valve: 1,
            start_kpa: 70.0,
            duty: 0.37,
            hold_samples: 100,
            period_samples: 10,
            span_kpa: 10.0,
            max_blocks: 10,
            reach_timeout_samples: 1000,
        };
        let mut e = EpisodeSample::default();
        bench_to_wire(&mut e, &run);
        assert_eq!(bench_from_wire(&e), run);
    }

    #[test]
    fn coil_schedule_round_trips_bit_for_bit() {
        let mut pwm = PwmGenerator::new(60.0, 200.0).unwrap();
        for k in 0..50 {
            let s = pwm.window(k, [0.37, 0.0]);
            let back = coils_from_wire(&coils_to_wire(
                header(k, 1, 200.0, SourceId::ValveDriver),
                &s,
                [0.37, 0.0],
                0,
            ));
            assert_eq!(back, s);
        }
    }

    #[test]
    fn header_time_is_k_times_ts() {
        assert_eq!(
            header(200, 1, 200.0, SourceId::PlantSim).sample_time_ns,
            1_000_000_000
        );
        assert_eq!(
            header(3, 1, 200.0, SourceId::PlantSim).sample_time_ns,
            15_000_000
        );
    }
}
