//! Where Data 1 and Data 2 lie in pressure (issue 10): over the pressures the actuator needs
//! for the comparison trajectories, read off its measured static map — not a fixed range that
//! suits one actuator only.
//!
//! [`place`] is pure: from the [`StaticMap`] of the reachability staircase
//! ([`crate::reach`]) and the comparison trajectories' angle range [θmin, θmax] it inverts the
//! map at θmin − margin and θmax + margin ([`pressure_for_angle`]: the lowest crossing of the
//! piecewise-linear map, a line through its end points beyond it, as [`crate::reach::check`]
//! does) and keeps the result within [0, `valve_safety.pressure_limit_kpa` − headroom]. With
//! `study.toml [excitation_placement] mode = "fixed"` the `[data1.signal]`/`[data2.signal]`
//! `min`/`max` are used as written ([`Placement::fixed`]).

use serde::Serialize;

use crate::StudyError;
use crate::config::{ConfigSet, ExcitationConfig, PlacementMode};
use crate::reach::{ReachReport, StaticMap, pressure_for_angle};

/// Where a placement's range came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlacementSource {
    /// Inverted from the measured static map.
    Measured,
    /// study.toml's `[data1.signal]`/`[data2.signal]` `min`/`max`.
    Fixed,
    /// The ranges a recording's excitation episodes carry.
    Recorded,
}

impl PlacementSource {
    pub fn label(self) -> &'static str {
        match self {
            Self::Measured => "measured",
            Self::Fixed => "fixed",
            Self::Recorded => "recorded",
        }
    }
}

/// What the map gave before the clamp (measured placements only).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MapInversion {
    /// The comparison trajectories' smallest and largest angle, deg.
    pub angle_range_deg: [f64; 2],
    /// Added on each side, deg (study.toml `excitation_placement.margin_deg`).
    pub margin_deg: f64,
    /// The map's pressures for θmin − margin and θmax + margin, kPa (infinite when the map
    /// gives none).
    pub map_kpa: [f64; 2],
    /// Either end lay outside the measured map (linear extrapolation).
    pub extrapolated: bool,
    /// The lowest and highest pressure allowed: 0 and the driver's limit less the headroom.
    pub floor_kpa: f64,
    pub ceiling_kpa: f64,
    /// The floor or ceiling replaced the map's value at that end.
    pub clamped: [bool; 2],
}

/// The pressure range of Data 1's and Data 2's multi-sines.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Placement {
    pub source: PlacementSource,
    /// `[min, max]` of Data 1's multi-sine, kPa gauge.
    pub data1_kpa: [f64; 2],
    /// `[min, max]` of Data 2's multi-sine, kPa gauge.
    pub data2_kpa: [f64; 2],
    /// How a measured range was found.
    pub inversion: Option<MapInversion>,
}

/// The smallest width of a placed range, kPa: below it the multi-sine excites nothing the
/// sensors resolve.
pub const MIN_WIDTH_KPA: f64 = 5.0;

/// Invert `map` over `angle_range_deg` widened by `margin_deg` on each side, within
/// [0, `ceiling_kpa`] (module docs). Pure.
pub fn place(
    map: &StaticMap,
    angle_range_deg: [f64; 2],
    margin_deg: f64,
    ceiling_kpa: f64,
) -> Result<Placement, StudyError> {
    let floor_kpa = 0.0;
    let (lo, ext_lo) = pressure_for_angle(map, angle_range_deg[0] - margin_deg);
    let (hi, ext_hi) = pressure_for_angle(map, angle_range_deg[1] + margin_deg);
    // A map that gives no pressure (it stops rising) leaves the bound at its limit.
    let clamp = |p: f64| {
        if p.is_nan() || p > ceiling_kpa {
            (ceiling_kpa, true)
        } else if p < floor_kpa {
            (floor_kpa, true)
        } else {
            (p, false)
        }
    };
    let ((p_lo, clamped_lo), (p_hi, clamped_hi)) = (clamp(lo), clamp(hi));
    // Both ends are finite after the clamp.
    if p_hi - p_lo < MIN_WIDTH_KPA {
        return Err(StudyError::Placement {
            lo_kpa: p_lo,
            hi_kpa: p_hi,
            angle_range_deg,
            margin_deg,
        });
    }
    let range = [p_lo, p_hi];
    Ok(Placement {
        source: PlacementSource::Measured,
        data1_kpa: range,
        data2_kpa: range,
        inversion: Some(MapInversion {
            angle_range_deg,
            margin_deg,
            map_kpa: [lo, hi],
            extrapolated: ext_lo || ext_hi,
            floor_kpa,
            ceiling_kpa,
            clamped: [clamped_lo, clamped_hi],
        }),
    })
}

/// The smallest and largest angle over every trajectory of `reach`.
pub fn angle_range_deg(reach: &ReachReport) -> [f64; 2] {
    reach
        .trajectories
        .iter()
        .fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], t| {
            [lo.min(t.min_angle_deg), hi.max(t.max_angle_deg)]
        })
}

impl Placement {
    /// study.toml's own ranges.
    pub fn fixed(configs: &ConfigSet) -> Self {
        let range = |d: &ExcitationConfig| [d.signal.min, d.signal.max];
        Self {
            source: PlacementSource::Fixed,
            data1_kpa: range(&configs.study.data1),
            data2_kpa: range(&configs.study.data2),
            inversion: None,
        }
    }

    /// The study's placement (study.toml `[excitation_placement]`): fixed, or [`place`] over
    /// the angle range of `reach`'s trajectories on its map.
    pub fn for_study(configs: &ConfigSet, reach: &ReachReport) -> Result<Self, StudyError> {
        let p = &configs.study.excitation_placement;
        match p.mode {
            PlacementMode::Fixed => Ok(Self::fixed(configs)),
            PlacementMode::Measured => place(
                &reach.map,
                angle_range_deg(reach),
                p.margin_deg,
                configs.study.valve_safety.pressure_limit_kpa - p.headroom_kpa,
            ),
        }
    }

    /// Data 1's configuration with this range.
    pub fn data1(&self, configs: &ConfigSet) -> ExcitationConfig {
        with_range(&configs.study.data1, self.data1_kpa)
    }

    /// Data 2's configuration with this range.
    pub fn data2(&self, configs: &ConfigSet) -> ExcitationConfig {
        with_range(&configs.study.data2, self.data2_kpa)
    }

    /// One line: the range and where it came from.
    pub fn message(&self) -> String {
        let [a, b] = self.data1_kpa;
        let range = if self.data1_kpa == self.data2_kpa {
            format!("Data 1 and Data 2 over {a:.1}–{b:.1} kPa")
        } else {
            let [c, d] = self.data2_kpa;
            format!("Data 1 over {a:.1}–{b:.1} kPa, Data 2 over {c:.1}–{d:.1} kPa")
        };
        match (self.source, &self.inversion) {
            (PlacementSource::Measured, Some(i)) => {
                let [t0, t1] = i.angle_range_deg;
                let m = i.margin_deg;
                let mut s = format!(
                    "{range}, measured: the static map at {:.1}–{:.1}° (the trajectories' \
                     {t0:.1}–{t1:.1}° ± {m}°{})",
                    t0 - m,
                    t1 + m,
                    if i.extrapolated {
                        "; extrapolated beyond the measured map"
                    } else {
                        ""
                    }
                );
                if i.clamped[0] {
                    s.push_str(&format!("; raised to the floor of {:.1} kPa", i.floor_kpa));
                }
                if i.clamped[1] {
                    s.push_str(&format!(
                        "; held at the ceiling of {:.1} kPa (valve_safety.pressure_limit_kpa \
                         less excitation_placement.headroom_kpa)",
                        i.ceiling_kpa
                    ));
                }
                s
            }
            (PlacementSource::Recorded, _) => format!("{range}, as recorded"),
            _ => format!(
                "{range}, fixed: study.toml [data1.signal]/[data2.signal] min/max \
                 (excitation_placement.mode = \"fixed\")"
            ),
        }
    }
}

/// The reachability staircase through `runner` on `seed`, its [`ReachReport`] over the
/// comparison trajectories, and the study's [`Placement`] from it (what the study's prelude
/// measures; the identification of a single run repeats it).
pub fn measure(
    runner: &mut dyn crate::runner::Runner,
    configs: &ConfigSet,
    seed: u64,
    bench: &crate::identification::ValveBench,
) -> Result<(ReachReport, Placement), StudyError> {
    let trajectories = crate::study::comparison_trajectories(configs);
    let reach = crate::reach::reach_through(runner, configs, seed, bench, &trajectories)?;
    let placement = Placement::for_study(configs, &reach)?;
    Ok((reach, placement))
}

/// `data` with its multi-sine over `range_kpa`.
pub fn with_range(data: &ExcitationConfig, range_kpa: [f64; 2]) -> ExcitationConfig {
    let mut d = data.clone();
    d.signal.min = range_kpa[0];
    d.signal.max = range_kpa[1];
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(points: &[(f64, f64)]) -> StaticMap {
        crate::reach::tests::map(points, 250.0)
    }

    /// 1 deg/kPa to 40 kPa, then 0.5 deg/kPa.
    fn kinked() -> StaticMap {
        map(&[
            (0.0, 0.0),
            (20.0, 20.0),
            (40.0, 40.0),
            (60.0, 50.0),
            (80.0, 60.0),
        ])
    }

    #[test]
    fn a_monotone_map_is_inverted_at_the_trajectories_angles_widened_by_the_margin() {
        let p = place(&kinked(), [15.0, 55.0], 2.0, 140.0).unwrap();
        // 13° → 13 kPa on the first segment; 57° → 74 kPa on the last.
        assert_eq!(p.source, PlacementSource::Measured);
        assert!((p.data1_kpa[0] - 13.0).abs() < 1e-9, "{p:?}");
        assert!((p.data1_kpa[1] - 74.0).abs() < 1e-9, "{p:?}");
        assert_eq!(p.data1_kpa, p.data2_kpa);
        let i = p.inversion.unwrap();
        assert!(!i.extrapolated && i.clamped == [false, false]);
        // A wider margin widens the range at both ends.
        let wide = place(&kinked(), [15.0, 55.0], 5.0, 140.0).unwrap();
        assert!(wide.data1_kpa[0] < p.data1_kpa[0] && wide.data1_kpa[1] > p.data1_kpa[1]);
    }

    #[test]
    fn beyond_the_map_the_range_is_extrapolated_and_clamped_at_the_floor_and_the_ceiling() {
        // 70° is beyond the map's 60°: the line through the top three points (0.5 deg/kPa)
        // gives 100 kPa.
        let p = place(&kinked(), [15.0, 68.0], 2.0, 140.0).unwrap();
        assert!((p.data1_kpa[1] - 100.0).abs() < 1e-9, "{p:?}");
        let i = p.inversion.unwrap();
        assert!(i.extrapolated && i.clamped == [false, false]);
        // 85° would need 130 kPa: above a ceiling of 120, the range stops there.
        let p = place(&kinked(), [15.0, 83.0], 2.0, 120.0).unwrap();
        assert_eq!(p.data1_kpa[1], 120.0);
        let i = p.inversion.unwrap();
        assert!((i.map_kpa[1] - 130.0).abs() < 1e-9 && i.clamped == [false, true]);
        assert!(
            p.message().contains("ceiling of 120.0 kPa"),
            "{}",
            p.message()
        );
        // Below the rest angle the map would need a vacuum: the floor is 0 kPa.
        let p = place(&kinked(), [1.0, 55.0], 2.0, 140.0).unwrap();
        assert_eq!(p.data1_kpa[0], 0.0);
        assert!(p.inversion.unwrap().map_kpa[0] < 0.0);
        // A map that stops rising gives no pressure beyond it: the ceiling.
        let flat = map(&[(0.0, 0.0), (20.0, 20.0), (40.0, 20.0), (60.0, 20.0)]);
        let p = place(&flat, [5.0, 30.0], 2.0, 140.0).unwrap();
        assert_eq!(p.data1_kpa, [3.0, 140.0]);
        // Trajectories wholly above what the rig may hold leave no range.
        let err = place(&kinked(), [100.0, 120.0], 2.0, 120.0).unwrap_err();
        assert!(
            matches!(err, StudyError::Placement { .. }),
            "{err}: {err:?}"
        );
        assert!(err.to_string().contains("98.0–122.0°"), "{err}");
    }

    #[test]
    fn a_stiffer_map_places_the_same_angles_higher() {
        let stiff = map(&[
            (0.0, 0.0),
            (30.0, 20.0),
            (60.0, 40.0),
            (90.0, 50.0),
            (120.0, 60.0),
        ]);
        let soft = place(&kinked(), [15.0, 55.0], 2.0, 140.0).unwrap();
        let hard = place(&stiff, [15.0, 55.0], 2.0, 140.0).unwrap();
        assert!(hard.data1_kpa[0] > soft.data1_kpa[0] + 5.0, "{hard:?}");
        assert!(hard.data1_kpa[1] > soft.data1_kpa[1] + 30.0, "{hard:?}");
    }

    fn configs() -> ConfigSet {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
        ConfigSet::load(&dir, None).unwrap()
    }

    #[test]
    fn fixed_mode_keeps_study_tomls_ranges_whatever_the_map() {
        let mut c = configs();
        c.study.excitation_placement.mode = PlacementMode::Fixed;
        c.study.data2.signal.max = 60.0;
        let reach = crate::reach::check(&kinked(), &[], 200.0, 150.0);
        let p = Placement::for_study(&c, &reach).unwrap();
        assert_eq!(p.source, PlacementSource::Fixed);
        assert_eq!(
            p.data1_kpa,
            [c.study.data1.signal.min, c.study.data1.signal.max]
        );
        assert_eq!(p.data2_kpa, [c.study.data2.signal.min, 60.0]);
        assert!(p.inversion.is_none());
        assert!(p.message().contains("fixed"), "{}", p.message());
        // The configurations it hands the runner are study.toml's, bit for bit.
        assert_eq!(p.data1(&c).signal, c.study.data1.signal);
        assert_eq!(p.data2(&c).signal, c.study.data2.signal);
        // Measured: the range comes from the map and the trajectories, the rest of the
        // signal from study.toml.
        c.study.excitation_placement.mode = PlacementMode::Measured;
        let t: Vec<_> = c
            .study
            .comparison
            .trajectories
            .iter()
            .map(|n| c.trajectories.get(n).unwrap().clone())
            .collect();
        let reach = crate::reach::check(&kinked(), &t, 200.0, 150.0);
        let p = Placement::for_study(&c, &reach).unwrap();
        assert_eq!(p.source, PlacementSource::Measured);
        let [t0, t1] = angle_range_deg(&reach);
        let m = c.study.excitation_placement.margin_deg;
        let i = p.inversion.unwrap();
        assert_eq!(i.angle_range_deg, [t0, t1]);
        assert_eq!(
            i.ceiling_kpa,
            150.0 - c.study.excitation_placement.headroom_kpa
        );
        assert_eq!(p.data1_kpa[0], pressure_for_angle(&kinked(), t0 - m).0);
        let d1 = p.data1(&c);
        assert_eq!(
            (d1.signal.min, d1.signal.max),
            (p.data1_kpa[0], p.data1_kpa[1])
        );
        assert_eq!(d1.signal.band_hz, c.study.data1.signal.band_hz);
        assert_eq!(d1.duration_s, c.study.data1.duration_s);
    }
}
