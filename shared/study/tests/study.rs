//! The study's end-to-end properties on the simulated plant: identification recovers a linear
//! truth, runs are deterministic, and the default study reproduces the paper's fits and claims.
#![allow(clippy::unwrap_used)] // Tests panic on failure by design.

use std::path::Path;

use frsba_physics::{R_AIR, SP};
use frsba_plant::PlantConfig;
use frsba_study::ConfigSet;
use frsba_study::claims::ControllerKind;
use frsba_study::identification::{ValveBench, identify_plant, valve_bench};
use frsba_study::report::StudyJson;
use frsba_study::runner::InProcess;
use frsba_study::study::{Quiet, plant_with_seed, run_study, tracking_run};
use frsba_study::tuning::relay_tuning;

fn configs() -> ConfigSet {
    ConfigSet::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config"),
        None,
    )
    .unwrap()
}

/// The valve bench on `plant` (a linear one): κ of each valve within `tolerance` of
/// R·T·Cf·Av/(Sp·V) and inside its interval; kv, udz, u_min, u_sat as the valve delays give
/// them (kv = 1, udz = (t_open − t_close)/T, u_min = t_open/T, u_sat = 1 − t_close/T).
fn check_bench(c: &ConfigSet, plant: &PlantConfig, tolerance: f64) -> ValveBench {
    let s = &c.study;
    let bench = valve_bench(&mut InProcess::new(plant.clone()), c, 1).unwrap();
    let rt_over_spv = R_AIR * plant.chamber.temperature_k / (SP * plant.chamber.volume_ml * 1e-6);
    let valves = &plant.valves;
    for (name, k, cf_av) in [
        ("charge", &bench.pneumatic.charge, valves.charge_cf_av_m2),
        ("exhaust", &bench.pneumatic.exhaust, valves.exhaust_cf_av_m2),
    ] {
        let truth = rt_over_spv * cf_av;
        assert!(
            (k.nominal - truth).abs() < tolerance * truth,
            "{name} κ {} not within {tolerance} of {truth}",
            k.nominal
        );
        assert!(
            k.min <= truth && truth <= k.max,
            "{name} κ interval [{}, {}] misses {truth}",
            k.min,
            k.max
        );
    }
    let comp = &bench.compensation;
    let period = 1.0 / s.timing.carrier_hz;
    let (t_open, t_close) = (valves.t_open_s, valves.t_close_s);
    let udz_truth = (t_open - t_close) / period;
    let step = s.valve_bench.duty_step;
    assert!((comp.kv.mean - 1.0).abs() < 0.05, "kv {}", comp.kv.mean);
    assert!(
        (comp.udz.mean - udz_truth).abs() < 0.05 * udz_truth,
        "udz {}",
        comp.udz.mean
    );
    assert!(
        (comp.u_min.mean - t_open / period).abs() <= step + 1e-9,
        "u_min {}",
        comp.u_min.mean
    );
    assert!(
        (comp.u_sat.mean - (1.0 - t_close / period)).abs() <= step + 1e-9,
        "u_sat {}",
        comp.u_sat.mean
    );
    bench
}

/// Every nonlinear switch and the noise off: what the bench measures of the valves through
/// the sensors is the truth, the lumped gains within 3 % (measured: < 0.1 %) and inside
/// their intervals.
#[test]
fn noise_free_linear_plant_gives_the_valves_truth_inside_the_intervals() {
    let c = configs();
    let plant = c.plant.linear().without_noise();
    let bench = check_bench(&c, &plant, 0.03);
    // The identification writes them into the model file as measured.
    let id = identify_plant(&c, &plant, &bench, "test").unwrap();
    let p = &id.model_file.pneumatic;
    assert_eq!(
        p.charge_kappa_kpa_m2_kg.nominal,
        bench.pneumatic.charge.nominal
    );
    assert_eq!(p.exhaust_kappa_kpa_m2_kg.max, bench.pneumatic.exhaust.max);
    assert_eq!(
        id.model.charge_kappa_kpa_m2_kg,
        bench.pneumatic.charge.nominal
    );
}

#[test]
fn linear_plant_with_noise_is_recovered_inside_the_intervals() {
    let c = configs();
    let linear = c.plant.linear();
    assert!(linear.noise.enabled, "noise stays on");
    let bench = check_bench(&c, &linear, 0.03);
    for seed in [1, 2, 3] {
        let plant = plant_with_seed(&linear, seed);
        let id = identify_plant(&c, &plant, &bench, "test").unwrap();
        let e = &id.estimate;
        let a = &linear.actuator;
        for (name, interval, truth) in [
            ("a0", &e.a0, a.a0),
            ("a1", &e.a1, a.a1),
            ("b0", &e.b0, a.b0),
        ] {
            assert!(
                interval.contains(truth),
                "seed {seed}: {name} {interval:?} misses {truth}"
            );
            assert!(
                (interval.value - truth).abs() < 0.02 * truth,
                "seed {seed}: {name} = {} not within 2 % of {truth}",
                interval.value
            );
        }
        assert!(id.fit_data1_validation_pct > 99.0);
    }
}

#[test]
fn the_same_seed_gives_the_same_run_bit_for_bit() {
    let c = configs();
    let plant = plant_with_seed(&c.plant, 7);
    let bench = valve_bench(&mut InProcess::new(c.plant.clone()), &c, 7).unwrap();
    let id = identify_plant(&c, &plant, &bench, "test").unwrap();
    let tuning = relay_tuning(&c, &plant).unwrap();
    let t1 = c.trajectories.get("T1").unwrap();
    for kind in ControllerKind::ALL {
        let a = tracking_run(kind, &c, &plant, &id.model, &tuning, t1, 5.0).unwrap();
        let b = tracking_run(kind, &c, &plant, &id.model, &tuning, t1, 5.0).unwrap();
        assert_eq!(a.indexes, b.indexes);
        assert!(
            a.log
                .iter()
                .zip(&b.log)
                .all(|(x, y)| x.angle_deg.to_bits() == y.angle_deg.to_bits())
        );
    }
    let other = plant_with_seed(&c.plant, 8);
    let a = tracking_run(ControllerKind::Arc, &c, &plant, &id.model, &tuning, t1, 5.0).unwrap();
    let b = tracking_run(ControllerKind::Arc, &c, &other, &id.model, &tuning, t1, 5.0).unwrap();
    assert_ne!(a.indexes, b.indexes, "the seed must matter");
}

/// The default study over 20 seeds: the paper's fits and every claim the issue requires.
#[test]
fn default_study_reproduces_the_papers_fits_and_claims() {
    let c = configs();
    let r = run_study(&c, 20, "test", &Quiet).unwrap();
    let json = StudyJson::new(&r).unwrap();
    let id = &json.identification;
    assert!(
        id.fit_data1_validation_pct_min >= 88.44,
        "{}",
        id.fit_data1_validation_pct_min
    );
    assert!(id.fit_data2_pct_min >= 89.82, "{}", id.fit_data2_pct_min);
    assert_eq!(json.table_iv.len(), 12);
    let holds = |claim: &str| {
        json.claims
            .iter()
            .find(|c| c.claim == claim)
            .unwrap_or_else(|| panic!("no claim `{claim}`"))
            .holds
    };
    for t in ["T1", "T2", "T3", "T4"] {
        assert!(
            holds(&format!("ARC < SMC < PID in L2[e] on {t}")),
            "L2[e] on {t}"
        );
    }
    for t in ["T1", "T2"] {
        assert!(holds(&format!("ARC < SMC < PID in eM on {t}")), "eM on {t}");
        assert!(
            holds(&format!("ARC best in L2[qess] on {t}")),
            "L2[qess] on {t}"
        );
        assert!(holds(&format!("ARC best in qessM on {t}")), "qessM on {t}");
    }
}

#[test]
fn study_json_has_the_documented_shape() {
    let c = configs();
    let r = run_study(&c, 2, "test", &Quiet).unwrap();
    let v = serde_json::to_value(StudyJson::new(&r).unwrap()).unwrap();
    assert_eq!(v["seeds"], 2);
    for key in ["a0", "a1", "b0"] {
        for part in ["value", "ci_low", "ci_high"] {
            assert!(v["identification"][key][part].is_number(), "{key}.{part}");
        }
    }
    for key in ["fit_data1_validation_pct", "fit_data2_pct", "kv", "udz"] {
        assert!(v["identification"][key].is_number(), "{key}");
    }
    let row = &v["table_iv"][0];
    for key in ["controller", "trajectory", "simulated_s", "indexes"] {
        assert!(!row[key].is_null(), "table_iv[0].{key}");
    }
    for claim in v["claims"].as_array().unwrap() {
        assert!(claim["claim"].is_string() && claim["holds"].is_boolean());
        assert!(claim["share_of_runs"].as_f64().unwrap() <= 1.0);
    }
}

/// Issue 10: Data 1 and Data 2 follow the actuator. On an actuator 1.5× stiffer (a0) the
/// staircase measures a map that needs more pressure for the same angles, so the placed range
/// moves up at both ends, and the identification's desired pressure spans it; with
/// `mode = "fixed"` both actuators get study.toml's range.
#[test]
fn a_stiffer_actuator_gets_its_excitation_placed_higher() {
    use frsba_study::config::PlacementMode;
    use frsba_study::placement::PlacementSource;
    use frsba_study::study::Prelude;

    let c = configs();
    let mut stiff = c.clone();
    stiff.plant.actuator.a0 *= 1.5;
    let measure = |c: &ConfigSet| {
        Prelude::measure(c, &mut InProcess::new(c.plant.clone()))
            .unwrap()
            .placement
    };
    let (soft, hard) = (measure(&c), measure(&stiff));
    assert_eq!(soft.source, PlacementSource::Measured);
    assert_eq!(hard.source, PlacementSource::Measured);
    // The default plant: close to the 10–75 kPa that was hand-placed for it.
    assert!((8.0..13.0).contains(&soft.data1_kpa[0]), "{soft:?}");
    assert!((68.0..80.0).contains(&soft.data1_kpa[1]), "{soft:?}");
    assert!(hard.data1_kpa[0] > soft.data1_kpa[0] + 2.0, "{hard:?}");
    assert!(hard.data1_kpa[1] > soft.data1_kpa[1] + 20.0, "{hard:?}");
    assert!(hard.data1_kpa[1] < c.study.valve_safety.pressure_limit_kpa);

    // The identification runs over the placed range: the multi-sine's desired pressure fills it.
    let plant = plant_with_seed(&stiff.plant, 1);
    let bench = valve_bench(&mut InProcess::new(plant.clone()), &stiff, 1).unwrap();
    let id = identify_plant(&stiff, &plant, &bench, "test").unwrap();
    assert_eq!(id.placement.data1_kpa, hard.data1_kpa);
    for (data, range) in [(&id.data1, hard.data1_kpa), (&id.data2, hard.data2_kpa)] {
        let desired = data.log.iter().map(|r| r.desired_pressure_kpa);
        let lo = desired.clone().fold(f64::INFINITY, f64::min);
        let hi = desired.fold(f64::NEG_INFINITY, f64::max);
        assert!(
            (lo - range[0]).abs() < 0.5 && (hi - range[1]).abs() < 0.5,
            "{lo}–{hi}"
        );
    }

    let fixed = |c: &ConfigSet| {
        let mut c = c.clone();
        c.study.excitation_placement.mode = PlacementMode::Fixed;
        measure(&c)
    };
    let (a, b) = (fixed(&c), fixed(&stiff));
    assert_eq!(a.source, PlacementSource::Fixed);
    let written = [c.study.data1.signal.min, c.study.data1.signal.max];
    assert_eq!((a.data1_kpa, b.data1_kpa), (written, written));
}
