//! Can this actuator reach the trajectories? Decided before anything runs, from measurement.
//!
//! A lab does not know its actuator's truth, so reachability comes from a **static map**: the
//! angle the actuator settles at for a held chamber pressure, measured with the rig's own
//! sensors. [`check`] is a pure function over such a map: for every trajectory it finds the
//! pressure the trajectory's largest (and smallest) angle needs and says whether the rig can
//! hold it — below the measured supply, and below the valve driver's pressure limit
//! (`study.toml [valve_safety] pressure_limit_kpa`, above which the driver cuts the charging
//! valve whatever the controller asks).
//!
//! The map comes from [`measure_static_map`]: a slow staircase of the existing inner pressure
//! loop (the identification's Data 1 loop, [`frsba_control::PressureLoop`], on the a-priori
//! model) on the simulated rig — hold each level, average the measured pressure and angle over
//! the end of the hold. Another source (a quasi-static sweep in the identification) can build a
//! [`StaticMap`] from its own samples and use the same [`check`].
//!
//! What the check does not know: the needed pressure is the **static** one; tracking needs a
//! little more (a1·θ̇d + θ̈d over b0: on the default plant at T3's peak rate 20π deg/s,
//! 28·20π/360 ≈ 4.9 kPa), and the up-going branch of the staircase is used (hysteresis makes
//! it the higher-pressure one).
//! Beyond the map's largest angle the pressure is extrapolated linearly from its top three
//! points; a stiffening spring curves the true map upward there, so the extrapolation
//! understates the need — a trajectory it calls reachable may still not be, but (up to the map's
//! noise) not the reverse: the truth's spring is convex in θ everywhere.

use frsba_control::ControllerModel;
use frsba_sensor::Measurement;
use frsba_signal::Trajectory;
use serde::Serialize;

use crate::StudyError;
use crate::closed_loop::sample_count;
use crate::config::ConfigSet;
use crate::rig::SimulatedRig;
use frsba_plant::PlantConfig;
use frsba_stages::{ControllerStage, StaircaseLevels};

/// One measured point of the static map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StaticPoint {
    /// Held chamber pressure, kPa gauge (measured mean).
    pub pressure_kpa: f64,
    /// Settled angle, deg (measured mean).
    pub angle_deg: f64,
}

/// Pressure → angle, measured; points in increasing pressure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StaticMap {
    pub points: Vec<StaticPoint>,
    /// Mean measured supply pressure, kPa gauge.
    pub supply_kpa: f64,
    /// The staircase stopped early because a level was not reached (the supply could not hold
    /// it): the desired level, kPa.
    pub unreached_level_kpa: Option<f64>,
}

/// Why a trajectory cannot be tracked on this actuator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "limit", rename_all = "snake_case")]
pub enum Limit {
    /// The angle needs more pressure than the supply gives.
    Supply { supply_kpa: f64 },
    /// The angle needs more than the valve driver lets the chamber hold.
    DriverLimit { pressure_limit_kpa: f64 },
    /// The angle lies below the actuator's rest angle (it would need a vacuum).
    BelowAtmosphere,
    /// The map stops growing with pressure: no pressure it shows gives the angle.
    NotMonotone,
}

/// What one trajectory needs of the actuator.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrajectoryReach {
    pub trajectory: String,
    /// The trajectory's smallest and largest angle, deg.
    pub min_angle_deg: f64,
    pub max_angle_deg: f64,
    /// The static pressure those angles need, kPa gauge (infinite when the map gives none).
    pub min_pressure_kpa: f64,
    pub max_pressure_kpa: f64,
    /// A needed pressure lies outside the measured map (extrapolated).
    pub extrapolated: bool,
    /// The highest pressure the rig can hold: min(measured supply, driver limit), kPa.
    pub ceiling_kpa: f64,
    /// `None`: reachable.
    pub unreachable: Option<Limit>,
}

impl TrajectoryReach {
    pub fn is_reachable(&self) -> bool {
        self.unreachable.is_none()
    }

    /// The one-line verdict the study and the sweep print.
    pub fn message(&self) -> String {
        let extra = if self.extrapolated {
            " (static; extrapolated beyond the measured map)"
        } else {
            " (static, from the measured map)"
        };
        let (angle, pressure) = match self.unreachable {
            Some(Limit::BelowAtmosphere) => (self.min_angle_deg, self.min_pressure_kpa),
            _ => (self.max_angle_deg, self.max_pressure_kpa),
        };
        let needs = if pressure.is_finite() {
            format!(
                "{} needs {angle:.1}° → {pressure:.1} kPa{extra}",
                self.trajectory
            )
        } else {
            format!(
                "{} needs {angle:.1}°, which no measured pressure gives",
                self.trajectory
            )
        };
        match self.unreachable {
            None => format!(
                "{needs}: reachable, {:.1} kPa below the ceiling of {:.1} kPa",
                self.ceiling_kpa - self.max_pressure_kpa,
                self.ceiling_kpa
            ),
            Some(Limit::Supply { supply_kpa }) => {
                format!("{needs}: above the supply, {supply_kpa:.1} kPa measured")
            }
            Some(Limit::DriverLimit { pressure_limit_kpa }) => format!(
                "{needs}: above the valve driver's pressure limit, study.toml \
                 [valve_safety] pressure_limit_kpa = {pressure_limit_kpa} kPa"
            ),
            Some(Limit::BelowAtmosphere) => {
                format!("{needs}: below atmospheric pressure (under the rest angle)")
            }
            Some(Limit::NotMonotone) => {
                format!("{needs}: the measured angle stops growing with pressure")
            }
        }
    }
}

/// Every trajectory of a study against one map.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReachReport {
    pub map: StaticMap,
    pub pressure_limit_kpa: f64,
    pub trajectories: Vec<TrajectoryReach>,
}

impl ReachReport {
    pub fn unreachable(&self) -> impl Iterator<Item = &TrajectoryReach> {
        self.trajectories.iter().filter(|t| !t.is_reachable())
    }

    pub fn all_reachable(&self) -> bool {
        self.unreachable().next().is_none()
    }

    /// Whether the trajectory named `name` is reachable (an unchecked one counts as reachable).
    pub fn reachable(&self, name: &str) -> bool {
        self.trajectories
            .iter()
            .find(|t| t.trajectory.eq_ignore_ascii_case(name))
            .is_none_or(TrajectoryReach::is_reachable)
    }
}

/// The smallest and largest angle of `trajectory`, sampled at `sample_hz` over its duration.
pub fn angle_span_deg(trajectory: &Trajectory, sample_hz: f64) -> [f64; 2] {
    let n = sample_count(trajectory.duration_s(), sample_hz).max(1);
    (0..=n)
        .map(|k| trajectory.sample(k as f64 / sample_hz).angle_deg)
        .fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], a| {
            [lo.min(a), hi.max(a)]
        })
}

/// Points used for a linear extrapolation at either end of the map.
const EXTRAPOLATION_POINTS: usize = 3;

/// Least-squares slope dθ/dP and the point (P̄, θ̄) of `points`.
fn line(points: &[StaticPoint]) -> (f64, StaticPoint) {
    let n = points.len() as f64;
    let pm = points.iter().map(|p| p.pressure_kpa).sum::<f64>() / n;
    let am = points.iter().map(|p| p.angle_deg).sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for p in points {
        sxy += (p.pressure_kpa - pm) * (p.angle_deg - am);
        sxx += (p.pressure_kpa - pm).powi(2);
    }
    let slope = if sxx > 0.0 { sxy / sxx } else { f64::NAN };
    (
        slope,
        StaticPoint {
            pressure_kpa: pm,
            angle_deg: am,
        },
    )
}

/// The static pressure that gives `angle_deg` on `map`, and whether it was extrapolated:
/// the lowest crossing of the piecewise-linear map, else a line through the map's end
/// (`f64::INFINITY` when that line does not rise).
pub fn pressure_for_angle(map: &StaticMap, angle_deg: f64) -> (f64, bool) {
    let pts = &map.points;
    if pts.is_empty() {
        return (f64::INFINITY, true);
    }
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (lo, hi) = (a.angle_deg.min(b.angle_deg), a.angle_deg.max(b.angle_deg));
        if lo <= angle_deg && angle_deg <= hi {
            if b.angle_deg == a.angle_deg {
                return (a.pressure_kpa, false);
            }
            let s = (angle_deg - a.angle_deg) / (b.angle_deg - a.angle_deg);
            return (
                a.pressure_kpa + s * (b.pressure_kpa - a.pressure_kpa),
                false,
            );
        }
    }
    let below = pts.iter().all(|p| angle_deg < p.angle_deg);
    let end = if below {
        &pts[..EXTRAPOLATION_POINTS.min(pts.len())]
    } else {
        &pts[pts.len() - EXTRAPOLATION_POINTS.min(pts.len())..]
    };
    let (slope, mid) = line(end);
    if !(slope.is_finite() && slope > 0.0) {
        return (f64::INFINITY, true);
    }
    (mid.pressure_kpa + (angle_deg - mid.angle_deg) / slope, true)
}

/// Check every trajectory against `map` and the valve driver's `pressure_limit_kpa` (pure).
pub fn check(
    map: &StaticMap,
    trajectories: &[Trajectory],
    sample_hz: f64,
    pressure_limit_kpa: f64,
) -> ReachReport {
    let ceiling_kpa = map.supply_kpa.min(pressure_limit_kpa);
    let trajectories = trajectories
        .iter()
        .map(|t| {
            let [min_angle_deg, max_angle_deg] = angle_span_deg(t, sample_hz);
            let (min_pressure_kpa, ext_lo) = pressure_for_angle(map, min_angle_deg);
            let (max_pressure_kpa, ext_hi) = pressure_for_angle(map, max_angle_deg);
            let unreachable = if !max_pressure_kpa.is_finite() || !min_pressure_kpa.is_finite() {
                Some(Limit::NotMonotone)
            } else if min_pressure_kpa < 0.0 {
                Some(Limit::BelowAtmosphere)
            } else if max_pressure_kpa > ceiling_kpa {
                // The lower of the two is the one that binds.
                Some(if map.supply_kpa <= pressure_limit_kpa {
                    Limit::Supply {
                        supply_kpa: map.supply_kpa,
                    }
                } else {
                    Limit::DriverLimit { pressure_limit_kpa }
                })
            } else {
                None
            };
            TrajectoryReach {
                trajectory: t.name().to_string(),
                min_angle_deg,
                max_angle_deg,
                min_pressure_kpa,
                max_pressure_kpa,
                extrapolated: ext_lo || ext_hi,
                ceiling_kpa,
                unreachable,
            }
        })
        .collect();
    ReachReport {
        map: map.clone(),
        pressure_limit_kpa,
        trajectories,
    }
}

/// The staircase that measures the static map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Staircase {
    /// Pressure between two levels, kPa; the first level is 0 kPa (the exhaust open).
    pub step_kpa: f64,
    /// Highest level, kPa gauge.
    pub top_kpa: f64,
    /// Time each level is held, s.
    pub hold_s: f64,
    /// The end of the hold that is averaged, s.
    pub average_s: f64,
    /// A level whose mean pressure stays further than this below it was not reached (the
    /// supply cannot hold it): the staircase ends there, kPa.
    pub reach_tolerance_kpa: f64,
    /// The staircase ends once the angle passes this (the trajectories' admissible range:
    /// no need to bend the actuator further), deg.
    pub stop_angle_deg: f64,
}

impl Staircase {
    /// Levels every 10 kPa from 0 up to the valve driver's release pressure (the highest the
    /// driver lets the chamber hold without cutting the charge and venting), 3 s each (the
    /// pressure loop's K2 = 20 s⁻¹ is a 50 ms time constant; the slowest actuator of the
    /// family's range, a0 = 200 s⁻², a1 = 40 s⁻¹, has its slow pole near a0/a1 = 5 s⁻¹, 0.2 s;
    /// the viscoelastic creep's τ is 0.5 s: 2 s leave each below e⁻⁴), the last second
    /// averaged; a level more than 2 kPa short is not reached; stop beyond the trajectories'
    /// largest admissible angle.
    pub fn for_study(configs: &ConfigSet) -> Self {
        Self {
            step_kpa: 10.0,
            top_kpa: configs.study.valve_safety.pressure_release_kpa,
            hold_s: 3.0,
            average_s: 1.0,
            reach_tolerance_kpa: 2.0,
            stop_angle_deg: configs.trajectories.angle_range_deg()[1],
        }
    }

    /// The levels, kPa: 0, step, 2·step, … ≤ top.
    pub fn levels_kpa(&self) -> Vec<f64> {
        if !(self.step_kpa > 0.0 && self.top_kpa.is_finite()) {
            return vec![0.0];
        }
        let n = (self.top_kpa / self.step_kpa + 1e-9).floor().max(0.0) as usize;
        (0..=n).map(|i| i as f64 * self.step_kpa).collect()
    }
}

/// The static map collected sample by sample from the staircase's measurements — what the
/// in-process staircase ([`measure_static_map`]) and the orchestrator (the staircase episode
/// over the pipeline) both use, so both give the same map: each level's mean pressure and
/// angle over the end of its hold, the supply's mean over those samples, and the two rules
/// that end the staircase early (a level not reached, an angle past the trajectories').
#[derive(Debug, Clone)]
pub struct StaircaseCollector {
    staircase: Staircase,
    levels: Vec<f64>,
    hold: usize,
    average: usize,
    /// The level running, and the sample within its hold.
    level: usize,
    i: usize,
    p_sum: f64,
    a_sum: f64,
    supply_sum: f64,
    supply_n: usize,
    points: Vec<StaticPoint>,
    unreached_level_kpa: Option<f64>,
    done: bool,
}

impl StaircaseCollector {
    pub fn new(staircase: &Staircase, sample_hz: f64) -> Self {
        let hold = sample_count(staircase.hold_s, sample_hz).max(1);
        Self {
            staircase: *staircase,
            levels: staircase.levels_kpa(),
            hold,
            average: sample_count(staircase.average_s, sample_hz).clamp(1, hold),
            level: 0,
            i: 0,
            p_sum: 0.0,
            a_sum: 0.0,
            supply_sum: 0.0,
            supply_n: 0,
            points: Vec::new(),
            unreached_level_kpa: None,
            done: false,
        }
    }

    /// What the controller stage holds: the levels and their hold, in samples.
    pub fn levels(&self) -> StaircaseLevels {
        let n = self.levels.len() as u64;
        StaircaseLevels {
            // One level (0 kPa) whatever the step: `Staircase::levels_kpa`'s answer to a
            // step that gives no second level.
            step_kpa: if n > 1 { self.staircase.step_kpa } else { 0.0 },
            levels: n,
            hold_samples: self.hold as u64,
        }
    }

    /// The staircase is over (every level held, or ended early).
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The measurement of the staircase's next sample (0, 1, … in order); true while the
    /// staircase goes on. A level whose means are not finite is an error.
    pub fn push(&mut self, m: &Measurement) -> Result<bool, StudyError> {
        if self.done {
            return Ok(false);
        }
        if self.i >= self.hold - self.average {
            self.p_sum += m.chamber_kpa;
            self.a_sum += m.angle_deg;
            self.supply_sum += m.supply_kpa;
            self.supply_n += 1;
        }
        self.i += 1;
        if self.i < self.hold {
            return Ok(true);
        }
        let level = self.levels[self.level];
        let point = StaticPoint {
            pressure_kpa: self.p_sum / self.average as f64,
            angle_deg: self.a_sum / self.average as f64,
        };
        if !(point.pressure_kpa.is_finite() && point.angle_deg.is_finite()) {
            self.done = true;
            return Err(StudyError::NonFiniteSample {
                record: "reachability staircase",
            });
        }
        self.points.push(point);
        (self.p_sum, self.a_sum, self.i) = (0.0, 0.0, 0);
        self.level += 1;
        if point.pressure_kpa < level - self.staircase.reach_tolerance_kpa {
            self.unreached_level_kpa = Some(level);
            self.done = true;
        } else if point.angle_deg > self.staircase.stop_angle_deg || self.level == self.levels.len()
        {
            self.done = true;
        }
        Ok(!self.done)
    }

    /// The measured map.
    pub fn finish(self) -> StaticMap {
        StaticMap {
            points: self.points,
            supply_kpa: self.supply_sum / self.supply_n.max(1) as f64,
            unreached_level_kpa: self.unreached_level_kpa,
        }
    }
}

/// Measure the static map of `plant` with the pressure loop on `model` (the identification's
/// a-priori model) holding each level of `staircase` in turn (the controller stage of a
/// staircase episode), on a fresh simulated rig; only the rig's measurements are used
/// ([`StaircaseCollector`], module docs).
pub fn measure_static_map(
    configs: &ConfigSet,
    plant: &PlantConfig,
    model: &ControllerModel,
    staircase: &Staircase,
) -> Result<StaticMap, StudyError> {
    let mut rig = SimulatedRig::of(plant, configs)?;
    let mut collector = StaircaseCollector::new(staircase, configs.study.timing.sample_hz);
    let mut stage = ControllerStage::staircase(configs, model, collector.levels())?;
    while collector.push(&rig.period(&mut stage).measurement)? {}
    Ok(collector.finish())
}

/// The study's check: the staircase on `plant` with the pressure loop on the a-priori model of
/// the measured valve compensation, then [`check`] of `trajectories` against the driver's
/// limit.
pub fn reach_of(
    configs: &ConfigSet,
    plant: &PlantConfig,
    bench: &crate::identification::ValveBench,
    trajectories: &[Trajectory],
) -> Result<ReachReport, StudyError> {
    let model = crate::identification::prior_model(bench);
    let map = measure_static_map(configs, plant, &model, &Staircase::for_study(configs))?;
    Ok(check(
        &map,
        trajectories,
        configs.study.timing.sample_hz,
        configs.study.valve_safety.pressure_limit_kpa,
    ))
}

/// The study's check through `runner` (the hardware; `seed` the noise seed of its simulated
/// sensors): the staircase with the pressure loop on the a-priori model of the measured valve
/// compensation, then [`check`] of `trajectories` against the driver's limit.
pub fn reach_through(
    runner: &mut dyn crate::runner::Runner,
    configs: &ConfigSet,
    seed: u64,
    bench: &crate::identification::ValveBench,
    trajectories: &[Trajectory],
) -> Result<ReachReport, StudyError> {
    let model = crate::identification::prior_model(bench);
    let map = runner.static_map(configs, seed, &model, &Staircase::for_study(configs))?;
    Ok(check(
        &map,
        trajectories,
        configs.study.timing.sample_hz,
        configs.study.valve_safety.pressure_limit_kpa,
    ))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::path::Path;

    /// A measured map of (pressure kPa, angle deg) points.
    pub(crate) fn map(points: &[(f64, f64)], supply_kpa: f64) -> StaticMap {
        StaticMap {
            points: points
                .iter()
                .map(|&(pressure_kpa, angle_deg)| StaticPoint {
                    pressure_kpa,
                    angle_deg,
                })
                .collect(),
            supply_kpa,
            unreached_level_kpa: None,
        }
    }

    fn configs() -> ConfigSet {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        ConfigSet::load(&dir, None).unwrap()
    }

    fn trajectories(c: &ConfigSet) -> Vec<Trajectory> {
        c.study
            .comparison
            .trajectories
            .iter()
            .map(|n| c.trajectories.get(n).unwrap().clone())
            .collect()
    }

    #[test]
    fn pressure_interpolates_inside_and_extrapolates_outside_the_map() {
        // 0.5 deg/kPa up to 40 kPa, then 0.25 deg/kPa.
        let m = map(
            &[
                (0.0, 0.0),
                (20.0, 10.0),
                (40.0, 20.0),
                (60.0, 25.0),
                (80.0, 30.0),
            ],
            250.0,
        );
        assert_eq!(pressure_for_angle(&m, 15.0), (30.0, false));
        assert_eq!(pressure_for_angle(&m, 27.5), (70.0, false));
        // Beyond: the line through the top three points, 0.25 deg/kPa.
        let (p, ext) = pressure_for_angle(&m, 40.0);
        assert!(ext && (p - 120.0).abs() < 1e-9, "{p}");
        // Below the rest angle: the line through the first three points reaches −10 kPa.
        let (p, ext) = pressure_for_angle(&m, -5.0);
        assert!(ext && (p + 10.0).abs() < 1e-9, "{p}");
        // A map that stops rising gives no pressure beyond it.
        let flat = map(
            &[(0.0, 0.0), (20.0, 10.0), (40.0, 10.0), (60.0, 10.0)],
            250.0,
        );
        assert_eq!(pressure_for_angle(&flat, 12.0).0, f64::INFINITY);
    }

    #[test]
    fn check_names_the_trajectory_the_angle_the_pressure_and_the_limit() {
        let c = configs();
        let t = trajectories(&c);
        // 0.5 deg/kPa: T2's 65° needs 130 kPa, under the driver's 150 kPa: all reachable.
        let linear = |slope: f64, supply: f64| {
            let pts: Vec<(f64, f64)> = (0..=14)
                .map(|i| (10.0 * f64::from(i), slope * 10.0 * f64::from(i)))
                .collect();
            map(&pts, supply)
        };
        let r = check(&linear(0.5, 250.0), &t, 200.0, 150.0);
        assert!(r.all_reachable(), "{:?}", r.trajectories);
        let t2 = r
            .trajectories
            .iter()
            .find(|x| x.trajectory == "T2")
            .unwrap();
        assert!((t2.max_angle_deg - 65.0).abs() < 1e-9);
        assert!((t2.max_pressure_kpa - 130.0).abs() < 1e-6);
        assert!(!t2.extrapolated);
        // 0.3 deg/kPa, measured to 42°: T1 (60°) needs 200 kPa, T2 (65°) 216.7 kPa, T3 (55°)
        // 183.3 kPa, T4 (60°) 200 kPa — every one above the driver's limit.
        let r = check(&linear(0.3, 250.0), &t, 200.0, 150.0);
        assert_eq!(r.unreachable().count(), 4);
        let t2 = r
            .trajectories
            .iter()
            .find(|x| x.trajectory == "T2")
            .unwrap();
        assert!((t2.max_pressure_kpa - 65.0 / 0.3).abs() < 1e-6);
        assert!(t2.extrapolated);
        let msg = t2.message();
        for part in [
            "T2",
            "65.0°",
            "216.7 kPa",
            "pressure_limit_kpa = 150",
            "extrapolated",
        ] {
            assert!(msg.contains(part), "`{part}` not in: {msg}");
        }
        assert!(!r.reachable("t2") && r.reachable("T9"));
        // A low supply is the limit when it is below the driver's.
        let r = check(&linear(0.5, 120.0), &t, 200.0, 150.0);
        let t2 = r
            .trajectories
            .iter()
            .find(|x| x.trajectory == "T2")
            .unwrap();
        assert_eq!(t2.unreachable, Some(Limit::Supply { supply_kpa: 120.0 }));
        assert!(t2.message().contains("above the supply, 120.0 kPa"));
        let t3 = r
            .trajectories
            .iter()
            .find(|x| x.trajectory == "T3")
            .unwrap();
        assert!(t3.is_reachable(), "T3's 55° needs 110 kPa");
    }

    #[test]
    fn the_staircase_measures_the_default_plant_as_reachable_and_a_stiff_one_not() {
        let c = configs();
        let t = trajectories(&c);
        let bench = crate::identification::valve_bench_of(&c).unwrap();
        let r = reach_of(&c, &c.plant, &bench, &t).unwrap();
        let pts = &r.map.points;
        assert!(pts.len() >= 5, "{pts:?}");
        assert!(
            pts.windows(2).all(|w| w[1].angle_deg > w[0].angle_deg),
            "{pts:?}"
        );
        assert!(r.all_reachable(), "{:?}", r.trajectories);
        // T2's 65° on the default plant (0.9 deg/kPa static, softer below 35°): 60–80 kPa.
        let t2 = r
            .trajectories
            .iter()
            .find(|x| x.trajectory == "T2")
            .unwrap();
        assert!(
            (60.0..80.0).contains(&t2.max_pressure_kpa),
            "{}",
            t2.max_pressure_kpa
        );
        assert!(
            (r.map.supply_kpa - 250.0).abs() < 2.0,
            "{}",
            r.map.supply_kpa
        );
        // Stiff and weak (a0/b0 = 3.5): 65° needs ≈ 220 kPa.
        let mut stiff = c.plant.clone();
        stiff.actuator.a0 = 700.0;
        stiff.actuator.b0 = 200.0;
        let r = reach_of(&c, &stiff, &bench, &t).unwrap();
        let t2 = r
            .trajectories
            .iter()
            .find(|x| x.trajectory == "T2")
            .unwrap();
        assert_eq!(
            t2.unreachable,
            Some(Limit::DriverLimit {
                pressure_limit_kpa: 150.0
            })
        );
        assert!(t2.extrapolated && t2.max_pressure_kpa > 180.0, "{t2:?}");
        // A supply below a level ends the staircase there.
        let mut low = c.plant.clone();
        low.supply.pressure_kpa = 95.0;
        low.actuator.a0 = 700.0;
        low.actuator.b0 = 200.0;
        let r = reach_of(&c, &low, &bench, &t).unwrap();
        assert!(r.map.unreached_level_kpa.is_some(), "{:?}", r.map);
        let t2 = r
            .trajectories
            .iter()
            .find(|x| x.trajectory == "T2")
            .unwrap();
        assert!(
            matches!(t2.unreachable, Some(Limit::Supply { .. })),
            "{t2:?}"
        );
    }
}
